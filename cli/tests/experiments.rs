//! `diffvas experiment NAME --quick` as a user runs it: the table on stdout, the JSON, markdown
//! and figure beside, numbers that obey what the policies are, and trained planners cached.
// Process-level: built and run with `--features process-tests` (`.ci/run` runs them all).
#![cfg(feature = "process-tests")]

use std::{
    path::Path,
    process::{Command, Output},
};

use serde_json::Value;

/// Runs `diffvas experiment <args> --quick` with results and cache in `dir`; its JSON.
fn experiment(dir: &Path, args: &[&str]) -> (Output, Value) {
    let out = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
        .arg("experiment")
        .args(args)
        .args(["--quick", "--actors", "1", "--out", dir.to_str().unwrap()])
        .args(["--cache", dir.join("cache").to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "experiment {args:?} failed:\n{stderr}");
    let grid = args.iter().position(|a| *a == "--grid").map(|i| format!("-{}", args[i + 1])).unwrap_or_default();
    let stem = format!("{}{grid}-quick", args[0]);
    for ext in ["md", "png"] {
        assert!(dir.join(format!("{stem}.{ext}")).exists(), "{stem}.{ext} written");
    }
    let json = std::fs::read_to_string(dir.join(format!("{stem}.json"))).unwrap();
    (out, serde_json::from_str(&json).unwrap())
}

/// Every row's ANT by policy.
fn ants(row: &Value) -> Vec<(String, f64)> {
    row["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["policy"].as_str().unwrap().to_string(), c["ant"].as_f64().unwrap()))
        .collect()
}

fn ant(row: &Value, policy: &str) -> f64 {
    ants(row).into_iter().find(|(p, _)| p == policy).unwrap_or_else(|| panic!("{policy} in {row}")).1
}

fn sections(json: &Value) -> &Vec<Value> {
    json["sections"].as_array().unwrap()
}

#[test]
fn single_runs_the_whole_ladder_and_the_oracle_bounds_it() {
    let dir = tempfile::tempdir().unwrap();
    let (out, json) = experiment(dir.path(), &["single", "--episodes", "24"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("### ship, 5x5, uniform cost") && stdout.contains("diffvas / no-cgm"), "{stdout}");
    assert_eq!(sections(&json).len(), 4, "ship and plane, uniform and manhattan");
    for s in sections(&json) {
        let manhattan = s["title"].as_str().unwrap().contains("manhattan");
        for row in s["rows"].as_array().unwrap() {
            let names: Vec<String> = ants(row).into_iter().map(|(p, _)| p).collect();
            assert_eq!(
                names,
                ["random", "prior", "terrain", "oracle", "no-cgm", "diffvas", "greedy-cgm", "fullview"],
                "every rung, in the ladder's order"
            );
            let budget = row["x"].as_f64().unwrap();
            for c in row["cells"].as_array().unwrap() {
                let path = c["path"].as_f64().unwrap();
                // Under manhattan cost the first query costs 1 and the path the rest of the budget.
                assert!(!manhattan || path <= budget - 1.0 + 1e-9, "{} flew {path} at B = {budget}", c["policy"]);
                assert_eq!(c["episodes"].as_u64(), Some(24));
            }
            if !manhattan {
                // With uniform cost the oracle's B queries are the B best cells.
                let best = ant(row, "oracle");
                assert!(ants(row).iter().all(|(_, a)| *a <= best + 1e-9), "oracle bounds {row}");
            }
        }
    }
    let ship = &sections(&json)[0]["rows"][0];
    assert!(ant(ship, "fullview") > ant(ship, "random") + 0.5, "fullview finds ships: {ship}");
}

#[test]
fn single_on_8x8_searches_with_the_8x8_planners_and_their_cgm() {
    let dir = tempfile::tempdir().unwrap();
    let (_, json) = experiment(dir.path(), &["single", "--grid", "8x8", "--episodes", "12"]);
    assert_eq!(sections(&json).len(), 4, "ship and plane, uniform and manhattan");
    for s in sections(&json) {
        assert!(s["title"].as_str().unwrap().contains("8x8"), "{}", s["title"]);
        let budgets: Vec<f64> = s["rows"].as_array().unwrap().iter().map(|r| r["x"].as_f64().unwrap()).collect();
        assert_eq!(budgets, [12.0, 15.0], "the 8 × 8 budgets");
        for row in s["rows"].as_array().unwrap() {
            let names: Vec<String> = ants(row).into_iter().map(|(p, _)| p).collect();
            assert_eq!(names, EIGHT_BY_EIGHT_LADDER, "the baselines and every shipped 8 × 8 rung");
        }
    }
}

/// The policies of `single`'s 8 × 8 rows: the baselines, then the rungs `models/8x8/planner` ships.
const EIGHT_BY_EIGHT_LADDER: [&str; 8] =
    ["random", "prior", "terrain", "oracle", "no-cgm", "diffvas", "greedy-cgm", "fullview"];

#[test]
fn noise_leaves_an_outcome_blind_policy_unchanged_and_caches_its_planners() {
    let dir = tempfile::tempdir().unwrap();
    let (_, json) = experiment(dir.path(), &["noise", "--episodes", "16"]);
    assert_eq!(sections(&json).len(), 2, "false negatives and false positives");
    for s in sections(&json) {
        let rows = s["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 2, "rates 0 and 0.3");
        // Random never reads an outcome and ANT counts true targets: noise cannot move it.
        assert_eq!(ant(&rows[0], "random"), ant(&rows[1], "random"));
        let names: Vec<String> = ants(&rows[1]).into_iter().map(|(p, _)| p).collect();
        assert!(names.contains(&"diffvas-noise-trained".to_string()) && names.contains(&"tta-greedy-cgm".to_string()));
    }
    // Both planners were trained (tiny), each in its own cache entry; a rerun trains nothing.
    assert_eq!(std::fs::read_dir(dir.path().join("cache")).unwrap().count(), 2);
    let (out, _) = experiment(dir.path(), &["noise", "--episodes", "4"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.matches("trained planner found in the cache").count(), 2, "{stderr}");
    assert!(!stderr.contains("training a planner"), "{stderr}");
}

#[test]
fn multi_and_tta_run_their_lineups() {
    let dir = tempfile::tempdir().unwrap();
    let (_, multi) = experiment(dir.path(), &["multi", "--episodes", "16"]);
    let titles: Vec<&str> = sections(&multi).iter().map(|s| s["title"].as_str().unwrap()).collect();
    assert_eq!(titles, ["ship + harbor", "plane + helicopter"]);
    for s in sections(&multi) {
        let row = &s["rows"][0];
        let best = ant(row, "oracle");
        assert!(ants(row).iter().all(|(_, a)| *a <= best + 1e-9), "oracle bounds {row}");
    }
    let (_, tta) = experiment(dir.path(), &["tta", "--episodes", "16"]);
    let row = &sections(&tta)[0]["rows"][0];
    assert!(row["cells"].as_array().unwrap().iter().all(|c| c["episodes"] == 16), "{row}");
    let names: Vec<String> = ants(row).into_iter().map(|(p, _)| p).collect();
    assert_eq!(names, ["random", "prior", "tta-no-cgm", "no-cgm", "tta-greedy-cgm", "greedy-cgm", "diffvas"]);
}

/// On a DOTA-format folder written by `world export` (a real folder's format, no real data
/// needed): the ladder of each representation on the folder's test split and on the world's,
/// the same models under two names giving the same numbers.
#[test]
fn sim_to_real_runs_each_representation_on_the_folder_and_the_world() {
    let dir = tempfile::tempdir().unwrap();
    let dota = dir.path().join("dota");
    let export = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .args(["world", "export", "--images", "6", "--size", "512", "--scene-px", "256", "--world-seed", "3"])
        .arg("--dota")
        .arg(&dota)
        .output()
        .unwrap();
    assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));
    let dota = dota.to_str().unwrap();
    let refused = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
        .args(["experiment", "sim-to-real", "--quick"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&refused.stderr).contains("give --dota DIR"), "{refused:?}");
    let args = ["sim-to-real", "--dota", dota, "--tile", "256", "--episodes", "8", "--representation", "again=models"];
    let (_, json) = experiment(dir.path(), &args);
    let titles: Vec<&str> = sections(&json).iter().map(|s| s["title"].as_str().unwrap()).collect();
    let real = format!("real, {dota} test split");
    assert_eq!(
        titles,
        [
            format!("plane, {real}"),
            "plane, world test split".into(),
            format!("large-vehicle, {real}"),
            "large-vehicle, world test split".into()
        ]
    );
    for s in sections(&json) {
        for row in s["rows"].as_array().unwrap() {
            let names: Vec<String> = ants(row).into_iter().map(|(p, _)| p).collect();
            let rungs = ["no-cgm", "diffvas", "greedy-cgm", "fullview"];
            let expected: Vec<String> = ["random", "prior", "oracle"]
                .into_iter()
                .map(String::from)
                .chain(["shipped", "again"].iter().flat_map(|r| rungs.map(|rung| format!("{r}-{rung}"))))
                .collect();
            assert_eq!(names, expected);
            let best = ant(row, "oracle");
            assert!(ants(row).iter().all(|(_, a)| *a <= best + 1e-9), "oracle bounds {row}");
            for rung in rungs {
                assert_eq!(ant(row, &format!("shipped-{rung}")), ant(row, &format!("again-{rung}")), "{row}");
            }
        }
        let ratios: Vec<String> =
            s["ratios"].as_array().unwrap().iter().map(|r| r[0].as_str().unwrap().into()).collect();
        assert_eq!(ratios, ["shipped-diffvas", "shipped-fullview", "again-diffvas", "again-fullview"]);
    }
    assert!(json["notes"].to_string().contains("real test scenes hold one"), "{}", json["notes"]);
}

#[test]
fn zero_shot_and_ablation_train_their_variants_at_one_budget() {
    let dir = tempfile::tempdir().unwrap();
    let (_, zero) = experiment(dir.path(), &["zero-shot", "--episodes", "8"]);
    let ship = &sections(&zero)[0];
    assert!(ship["title"].as_str().unwrap().starts_with("ship (never trained on"), "{ship}");
    let labels: Vec<&str> = ship["rows"].as_array().unwrap().iter().map(|r| r["label"].as_str().unwrap()).collect();
    // The paraphrase and the description are in no table: they need a MiniLM model, else they
    // are named as skipped.
    let minilm = std::env::var_os("DIFFVAS_MINILM_DIR").is_some();
    assert_eq!(labels[..2], ["\"ship\"", "\"boat\""]);
    assert_eq!(labels.len(), if minilm { 4 } else { 2 });
    let notes = zero["notes"].to_string();
    assert!(minilm || (notes.contains("a large cargo ship") && notes.contains("a boat on open water")), "{notes}");
    assert!(ship["rows"][0]["x"].is_null(), "names are not a quantity: the chart draws them as bar groups");
    // --replot redraws the same table and a figure from the JSON alone.
    let md = dir.path().join("zero-shot-quick.md");
    let table = std::fs::read_to_string(&md).unwrap();
    std::fs::remove_file(&md).unwrap();
    std::fs::remove_file(dir.path().join("zero-shot-quick.png")).unwrap();
    let (replotted, _) = experiment(dir.path(), &["zero-shot", "--replot"]);
    assert_eq!(std::fs::read_to_string(&md).unwrap(), table);
    assert!(String::from_utf8_lossy(&replotted.stdout).contains(&table));
    let (_, ablation) = experiment(dir.path(), &["ablation", "--episodes", "8"]);
    let row = &sections(&ablation)[0]["rows"][0];
    let names: Vec<String> = ants(row).into_iter().map(|(p, _)| p).collect();
    assert_eq!(names, ["random", "AS", "AS+GR", "AS+LU", "AS+GR+LU", "AS, no CGM inputs"]);
    // Seven tiny planners (zero-shot's three, ablation's five), each trained its episodes: the
    // ablation's AS run is the same configuration as zero-shot's every-category run, so it came
    // from the cache.
    let trained: Vec<_> = std::fs::read_dir(dir.path().join("cache")).unwrap().filter_map(|e| e.ok()).collect();
    assert_eq!(trained.len(), 7);
    for e in trained {
        let meta: Value =
            serde_json::from_str(&std::fs::read_to_string(e.path().join("policy/learner.json")).unwrap()).unwrap();
        assert!(meta["episodes"].as_u64().unwrap() >= 200, "{}", e.path().display());
    }
}

#[test]
fn an_episode_is_drawn_one_row_per_query_and_animated_one_frame_per_query() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &Path, extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_diffvas"))
            .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
            .args(["episode", "--seed", "2100", "--target", "ship", "--budget", "4", "--zoom", "2", "--out"])
            .arg(out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let png = dir.path().join("ep.png");
    let said = run(&png, &[]);
    assert!(said.contains("in 4 queries"), "{said}");
    let img = image::open(&png).unwrap();
    // 80-px scenes at zoom 2: a row per query and one for the truth, each 160 + 8 px, under a
    // header of one text line.
    let header = img.height().checked_sub(5 * 168).unwrap_or_else(|| panic!("height {}", img.height()));
    assert!((10..40).contains(&header), "height {}", img.height());
    let gif = dir.path().join("ep.gif");
    run(&gif, &["--gif"]);
    let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(std::fs::File::open(&gif).unwrap()));
    let frames = image::AnimationDecoder::into_frames(decoder.unwrap()).count();
    assert_eq!(frames, 5, "a frame per query and the truth");
}
