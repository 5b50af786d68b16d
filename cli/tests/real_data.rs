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
    let sample = std::env::var_os("DIFFVAS_DOTA_SAMPLE")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dota-sample"));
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
