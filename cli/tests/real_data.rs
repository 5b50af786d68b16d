//! `diffvas eval` on real DOTA folders as users have them: the devkit's split output, tiles
//! that do not divide the image, a misspelt target, and `--policy all` (the prior fitted on
//! the folder's own train images).

use std::{path::Path, process::Command};

fn diffvas(dir: &Path, args: &[&str]) -> std::process::Output {
    // Decoded images are cached beside the data, not in the user's ~/.cache.
    let cache = std::env::temp_dir().join(format!("diffvas-test-cache-{}", std::process::id()));
    Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
        .env("DIFFVAS_CACHE_DIR", cache)
        .args(args)
        .args(["--dota", dir.to_str().unwrap()])
        .output()
        .unwrap()
}

/// The six real DOTA images (`DIFFVAS_DOTA_SAMPLE`, else `shared/` beside the checkout).
fn dota_sample() -> std::path::PathBuf {
    std::env::var_os("DIFFVAS_DOTA_SAMPLE")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dota-sample"))
}

/// A folder as `ImgSplit` writes it: patches named `NAME__1__X___Y`, objects it cut flagged 2.
fn devkit_split_folder(dir: &Path) {
    std::fs::create_dir_all(dir.join("images")).unwrap();
    std::fs::create_dir_all(dir.join("labelTxt")).unwrap();
    for k in 0..6 {
        let name = format!("P0001__1__{}___0", k * 100);
        image::RgbImage::from_pixel(160, 160, image::Rgb([40, 60, 80]))
            .save(dir.join(format!("images/{name}.png")))
            .unwrap();
        let labels =
            "imagesource:GoogleEarth\ngsd:0.1\n10 10 40 10 40 40 10 40 ship 0\n140 10 170 10 170 40 140 40 ship 2\n";
        std::fs::write(dir.join(format!("labelTxt/{name}.txt")), labels).unwrap();
    }
}

#[test]
fn devkit_split_folders_load_and_an_unknown_target_is_named() {
    let dir = tempfile::tempdir().unwrap();
    devkit_split_folder(dir.path());
    let out =
        diffvas(dir.path(), &["eval", "--policy", "random", "--target", "ship", "--episodes", "4", "--budgets", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("random"));

    let out =
        diffvas(dir.path(), &["eval", "--policy", "random", "--target", "shipp", "--episodes", "4", "--budgets", "2"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("shipp in none of them") && err.contains("did you mean ship?"),
        "{err}"
    );
}

#[test]
fn a_folder_whose_test_third_holds_none_of_the_final_tables_categories_is_refused_before_training() {
    // Six source images by name: ships in the first four (train and val), planes in the last
    // two (the test third), so a table of ships would be empty.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    std::fs::create_dir_all(dir.path().join("labelTxt")).unwrap();
    for k in 1..=6 {
        let category = if k <= 4 { "ship" } else { "plane" };
        image::RgbImage::from_pixel(160, 160, image::Rgb([40, 60, 80]))
            .save(dir.path().join(format!("images/P000{k}.png")))
            .unwrap();
        std::fs::write(
            dir.path().join(format!("labelTxt/P000{k}.txt")),
            format!("10 10 40 10 40 40 10 40 {category} 0\n"),
        )
        .unwrap();
    }
    let config = dir.path().join("ships.toml");
    std::fs::write(&config, "[schedule]\neval_categories = [\"ship\"]\n").unwrap();
    let run = dir.path().join("run");
    let out = diffvas(dir.path(), &["train", "--config", config.to_str().unwrap(), "--out", run.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("holds none of ship: the final table would be empty") && err.contains("plane"), "{err}");
    assert!(!run.exists(), "refused before anything was written");
}

#[test]
#[ignore = "needs the DOTA sample (DIFFVAS_DOTA_SAMPLE or ../shared/data/dota-sample); .ci/run runs it"]
fn dota_sample_evaluates_every_rung_that_applies_on_its_test_images() {
    let sample = dota_sample();
    let out = diffvas(
        &sample,
        &["eval", "--policy", "all", "--target", "plane", "--episodes", "20", "--budgets", "5", "--tile", "512"],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for rung in ["random", "prior", "oracle", "diffvas"] {
        assert!(stdout.lines().any(|l| l.trim_start().starts_with(rung)), "{rung} missing:\n{stdout}");
    }
    assert!(!stdout.contains("terrain"), "the terrain baseline needs terrain maps:\n{stdout}");
}

#[test]
#[ignore = "needs the DOTA sample (DIFFVAS_DOTA_SAMPLE or ../shared/data/dota-sample); .ci/run runs it"]
fn dota_sample_trains_a_cgm_that_the_planners_then_search_real_images_with() {
    let sample = dota_sample();
    let dir = tempfile::tempdir().unwrap();
    let (cgm, config) = (dir.path().join("cgm"), dir.path().join("tiny.json"));
    // The shipped planners' shapes (5 × 5 grid, 12-wide latents), a tiny network, a few steps.
    std::fs::write(
        &config,
        r#"{"pool_scenes": 64, "ae_steps": 30, "ae_batch": 64, "ae_channels": 8, "d_model": 16, "layers": 1,
            "heads": 2, "dn_steps": 30, "dn_batch": 16, "distill_steps": 10, "distill_batch": 16,
            "teacher_steps": 2, "checkpoint_every": 1000}"#,
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .args(["train-cgm", "--tile", "512", "--out", cgm.to_str().unwrap(), "--config", config.to_str().unwrap()])
        .args(["--dota", sample.to_str().unwrap()])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("training on the real train images"), "{log}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cgm.join("cgm.json")).unwrap()).unwrap();
    assert_eq!(meta["training"]["tile"], 512, "the checkpoint records its data");
    assert!(meta["training"]["dota"].as_str().unwrap().ends_with("dota-sample"), "{}", meta["training"]);

    let out = diffvas(
        &sample,
        &["eval", "--policy", "random,diffvas", "--cgm", cgm.to_str().unwrap(), "--target", "plane", "--tile", "512"]
            .into_iter()
            .chain(["--episodes", "20", "--budgets", "5"])
            .collect::<Vec<_>>(),
    );
    let out = (out.status.success(), String::from_utf8_lossy(&out.stdout).to_string(), out.stderr);
    assert!(out.0, "{}", String::from_utf8_lossy(&out.2));
    assert!(out.1.lines().any(|l| l.starts_with("diffvas")), "{}", out.1);

    // A planner trained on the same images with that CGM, its val curve on their val sixth,
    // then the test table.
    let (run, train_config) = (dir.path().join("run"), dir.path().join("tiny.toml"));
    std::fs::write(
        &train_config,
        "[episodes]\nconcurrent = 4\nrecon_samples = 2\n[ppo]\nsteps_per_update = 48\nminibatch = 24\nepochs = 1\n\
         [schedule]\ntotal_episodes = 120\neval_every = 2\neval_episodes = 10\ncheckpoint_every = 1\n\
         eval_categories = [\"plane\", \"ship\", \"windmill-free-category\"]\n",
    )
    .unwrap();
    let bad = diffvas(&sample, &["train", "--tile", "512", "--config", train_config.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("windmill-free-category") && err.contains("DOTA class"), "{err}");
    let toml = std::fs::read_to_string(&train_config).unwrap().replace(", \"windmill-free-category\"", "");
    std::fs::write(&train_config, toml).unwrap();
    let out = diffvas(
        &sample,
        &["train", "--tile", "512", "--cgm", cgm.to_str().unwrap(), "--config", train_config.to_str().unwrap()]
            .into_iter()
            .chain(["--actors", "1", "--out", run.to_str().unwrap(), "--eval-episodes", "10", "--budgets", "5"])
            .collect::<Vec<_>>(),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("policy/learner.json")).unwrap()).unwrap();
    assert!(meta["episodes"].as_u64().unwrap() >= 120, "{}", meta["episodes"]);
    assert!(meta["train"]["episodes"]["dota"].as_str().unwrap().ends_with("dota-sample"));
    let actor_log = std::fs::read_to_string(run.join("logs/actor-0.log")).unwrap();
    assert!(actor_log.contains("actor rolling out") && !actor_log.contains("panicked"), "{actor_log}");
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("results.json")).unwrap()).unwrap();
    let policies: Vec<&str> = results.as_array().unwrap().iter().map(|r| r["policy"].as_str().unwrap()).collect();
    assert!(policies.contains(&"diffvas") && policies.contains(&"random"), "{policies:?}\n{stdout}");
}

/// An xView folder as released: one GeoJSON, the images in `train_images/`.
fn xview_folder(dir: &Path) {
    std::fs::create_dir_all(dir.join("train_images")).unwrap();
    let mut features = Vec::new();
    for k in 0..6 {
        let img = image::RgbImage::from_fn(160, 160, |x, y| image::Rgb([(x + 10 * k) as u8, y as u8, 60]));
        img.save(dir.join(format!("train_images/{}.tif", 100 + k))).unwrap();
        // A small car (type 18) in the top-left cell of a 5 × 5 grid and a vessel (40) lower right.
        for (id, bounds) in [(18, "4,4,20,20"), (40, "130,130,150,150")] {
            features.push(format!(
                r#"{{"type":"Feature","properties":{{"image_id":"{}.tif","type_id":{id},"bounds_imcoords":"{bounds}"}}}}"#,
                100 + k
            ));
        }
    }
    let geojson = format!(r#"{{"type":"FeatureCollection","features":[{}]}}"#, features.join(","));
    std::fs::write(dir.join("xView_train.geojson"), geojson).unwrap();
}

#[test]
fn an_xview_folder_is_searched_and_trains_a_cgm() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("xview");
    xview_folder(&data);
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_diffvas"))
            .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
            .env("DIFFVAS_CACHE_DIR", dir.path().join("cache"))
            .args(args)
            .args(["--xview", data.to_str().unwrap()])
            .output()
            .unwrap();
        let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "{args:?}: {text}");
        text
    };
    let eval =
        ["eval", "--policy", "random,prior,oracle", "--target", "small car", "--episodes", "10", "--budgets", "3"];
    let said = run(&eval);
    // Two test images (the last third), each with its car in one cell: the oracle finds it.
    let oracle = said.lines().find(|l| l.trim_start().starts_with("oracle")).unwrap_or_else(|| panic!("{said}"));
    let ant: f64 = oracle.split_whitespace().nth(3).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{said}"));
    assert_eq!(ant, 1.0, "one car per image, found by the oracle's first query: {said}");
    assert!(run(&eval).contains("read decoded images from the cache"), "a second run decodes nothing");
    let cgm = dir.path().join("cgm");
    let config = dir.path().join("tiny.json");
    std::fs::write(
        &config,
        r#"{"pool_scenes": 16, "ae_steps": 10, "ae_batch": 16, "ae_channels": 8, "d_model": 16, "layers": 1,
            "heads": 2, "dn_steps": 10, "dn_batch": 8, "distill_steps": 0, "checkpoint_every": 1000}"#,
    )
    .unwrap();
    let said = run(&["train-cgm", "--out", cgm.to_str().unwrap(), "--config", config.to_str().unwrap()]);
    assert!(said.contains("training on the real train images"), "{said}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cgm.join("cgm.json")).unwrap()).unwrap();
    assert!(meta["training"]["xview"].as_str().unwrap().ends_with("xview"), "{}", meta["training"]);
}

#[test]
fn train_print_config_decodes_no_image() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("dota");
    devkit_split_folder(&data);
    let cache = dir.path().join("cache");
    let out = Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
        .env("DIFFVAS_CACHE_DIR", &cache)
        .args(["train", "--print-config", "--dota", data.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("dota = "), "the configuration is printed");
    assert!(!cache.exists(), "nothing was decoded into the cache");
}
