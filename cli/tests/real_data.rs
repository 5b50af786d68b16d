//! `diffvas eval` on real DOTA folders as users have them: the devkit's split output, tiles
//! that do not divide the image, a misspelt target, and `--policy all` (the prior fitted on
//! the folder's own train images).

use std::{path::Path, process::Command};

fn diffvas(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .current_dir(format!("{}/..", env!("CARGO_MANIFEST_DIR")))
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
    assert!(!out.status.success() && err.contains("shipp in none of them") && err.contains("ship"), "{err}");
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
    assert!(log.contains("training on DOTA's train images"), "{log}");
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
