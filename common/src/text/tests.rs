use super::*;
use crate::category::{DOTA_CATEGORIES, WORLD_CATEGORIES, XVIEW_CLASSES};

#[test]
fn embedded_table_covers_every_class_with_unit_vectors() {
    let enc = TargetEncoder::table_only();
    assert_eq!(enc.dim(), MINILM_DIM);
    for name in WORLD_CATEGORIES.iter().chain(DOTA_CATEGORIES).chain(XVIEW_CLASSES.iter().map(|(_, n)| n)) {
        let v = enc.embed(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let norm: f32 = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-3, "{name}: norm {norm}");
    }
    // Spellings of one category share one embedding.
    assert_eq!(enc.embed("Large-Vehicle").unwrap(), enc.embed("large vehicle").unwrap());
}

/// Zero-shot search relies on related names landing near each other. Prints each synonym's
/// neighbourhood among the world's categories and checks the related one ranks in the top two
/// (MiniLM puts "boat" a hair nearer "harbor", 0.605, than "ship", 0.595).
#[test]
fn related_names_land_near_each_other() {
    let enc = TargetEncoder::table_only();
    let world: Vec<(String, Vec<f32>)> =
        WORLD_CATEGORIES.iter().map(|c| (c.to_string(), enc.embed(c).unwrap())).collect();
    for (query, expected) in [
        ("helicopter", "plane"),
        ("boat", "ship"),
        ("vessel", "ship"),
        ("airplane", "plane"),
        ("car", "small-vehicle"),
        ("oil tank", "storage-tank"),
        ("pool", "swimming-pool"),
        ("traffic circle", "roundabout"),
    ] {
        let q = enc.embed(query).unwrap();
        let mut ranked: Vec<(f32, &str)> =
            world.iter().filter(|(n, _)| n != query).map(|(n, v)| (cosine(&q, v), n.as_str())).collect();
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
        let shown: Vec<String> = ranked.iter().take(3).map(|(s, n)| format!("{n} {s:.3}")).collect();
        println!("{query:>14} → {}", shown.join(", "));
        assert!(ranked[..2].iter().any(|(_, n)| *n == expected), "{query}: {expected} not in the top two");
    }
    let heli = enc.embed("helicopter").unwrap();
    assert!(cosine(&heli, &enc.embed("plane").unwrap()) > cosine(&heli, &enc.embed("swimming pool").unwrap()) + 0.2);
}

#[test]
fn unknown_text_without_a_model_says_how_to_add_it() {
    let enc = TargetEncoder::table_only();
    let e = enc.embed("hot air balloon").unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("hot air balloon") && msg.contains(MODEL_DIR_ENV) && msg.contains("tools/text_names.txt"),
        "{msg}"
    );
}

#[test]
fn malformed_tables_and_model_dirs_are_errors() {
    assert!(EmbeddingTable::from_json("{").is_err());
    let short = r#"{"model":"m","dim":3,"entries":{"ship":[1.0,0.0]}}"#;
    assert!(EmbeddingTable::from_json(short).unwrap_err().to_string().contains("\"ship\" has 2 values"));
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("vocab.txt"), "[CLS]\n[SEP]\n[UNK]\n").unwrap();
    std::fs::write(dir.path().join("model.safetensors"), b"truncated").unwrap();
    let e = TargetEncoder::with_model(dir.path()).err().expect("a truncated model is an error");
    assert!(e.to_string().contains("model.safetensors"), "{e}");
}

/// Reference embeddings from an implementation independent of ours (`tools/minilm_reference.py`:
/// Hugging Face's tokenizer and a NumPy BertModel with sentence-transformers' pooling).
fn reference() -> BTreeMap<String, Vec<f32>> {
    let v: serde_json::Value = serde_json::from_str(include_str!("minilm_reference.json")).unwrap();
    serde_json::from_value(v["embeddings"].clone()).unwrap()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// The embedded table (what every run uses) agrees with the reference implementation.
#[test]
fn the_embedded_table_matches_the_reference_implementation() {
    let table = EmbeddingTable::embedded();
    let reference = reference();
    let mut checked = 0;
    for (name, r) in &reference {
        if let Some(t) = table.entries.get(name) {
            assert_eq!(t.len(), r.len());
            assert!(max_abs_diff(t, r) < 1e-4, "{name}: {}", max_abs_diff(t, r));
            checked += 1;
        }
    }
    assert!(checked >= 4, "only {checked} reference names are in the table");
}

/// With the real model (`DIFFVAS_MINILM_DIR`, which `.ci/run` sets up): the Rust encoder
/// reproduces the reference implementation, also on text that is not in the table.
#[test]
#[ignore = "needs the MiniLM model (DIFFVAS_MINILM_DIR; tools/make_text_table.sh --fetch-only); .ci/run runs it"]
fn rust_minilm_reproduces_the_reference_implementation() {
    let dir = std::env::var_os(MODEL_DIR_ENV).expect("DIFFVAS_MINILM_DIR names the model directory");
    let model = MiniLm::load(std::path::Path::new(&dir)).expect("model loads");
    for (text, r) in reference() {
        let e = model.embed(&text);
        assert!(max_abs_diff(&e, &r) < 1e-4 && cosine(&e, &r) > 0.99999, "{text}: {}", max_abs_diff(&e, &r));
    }
    let enc = TargetEncoder::with_model(std::path::Path::new(&dir)).unwrap();
    assert_eq!(enc.embed("hot air balloon").unwrap().len(), MINILM_DIM);
    let near = enc.neighbours("cargo ship", 3).unwrap();
    assert!(near.iter().any(|(n, _)| n.contains("ship") || n.contains("vessel")), "{near:?}");
}
