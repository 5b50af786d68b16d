//! CGM training on a tiny config: losses fall, checkpoints are whole, resume continues, and a
//! damaged checkpoint is an error naming the file.

use diffvas_common::nn::device;
use diffvas_diffusion_worker::{
    cgm::{ReconInput, Sampler, checkpoint::Phase, load_cgm, read_meta},
    training::{CgmTrainingConfig, train_cgm},
};

/// burn's device seed is process-wide: two trainings in parallel threads would draw from one
/// random stream in a racing order, so each test holds this while it trains, and a seeded
/// run is the same run every time.
static SEEDED: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn tiny() -> CgmTrainingConfig {
    CgmTrainingConfig {
        world_scenes: 40,
        pool_scenes: 20,
        fresh_per_step: 2,
        rows: 3,
        cols: 3,
        cell_px: 8,
        latent_dim: 4,
        ae_channels: 8,
        ae_steps: 60,
        ae_batch: 32,
        ae_lr: 3e-3,
        d_model: 16,
        layers: 1,
        heads: 2,
        dn_steps: 80,
        dn_batch: 32,
        dn_lr: 2e-3,
        distill_steps: 40,
        distill_batch: 32,
        distill_lr: 2e-3,
        teacher_steps: 4,
        checkpoint_every: 10,
        ..CgmTrainingConfig::default()
    }
}

#[test]
fn tiny_training_learns_checkpoints_and_resumes() {
    let _seeded = SEEDED.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny();
    let report = train_cgm(&cfg, dir.path(), false, &device::cpu_autodiff()).unwrap();
    let (ae_first, ae_last) = report.ae_loss.unwrap();
    println!("autoencoder loss {ae_first:.4} → {ae_last:.4}; denoiser {:?}", report.dn_loss);
    assert!(ae_last < 0.8 * ae_first, "autoencoder loss did not fall: {ae_first} → {ae_last}");
    let (dn_first, dn_last) = report.dn_loss.unwrap();
    assert!(dn_last.is_finite() && dn_last < dn_first, "denoiser loss did not fall: {dn_first} → {dn_last}");
    // The student starts as the denoiser (its one step is the posterior mean) and learns to
    // land where the teacher's chain does.
    let (st_first, st_last) = report.distill_loss.unwrap();
    assert!(st_last < 0.9 * st_first, "student loss did not fall: {st_first} → {st_last}");
    let meta = read_meta(dir.path()).unwrap();
    assert_eq!(
        (meta.phase, meta.autoencoder_steps, meta.denoiser_steps, meta.student_steps),
        (Phase::Done, 60, 80, 40)
    );
    assert_eq!(report.checkpoint, "cgm-a60-d80-s40");

    // A new run refuses to overwrite it; a resume with a higher target trains on, and a
    // further-trained denoiser gets a new student.
    assert!(train_cgm(&cfg, dir.path(), false, &device::cpu_autodiff()).is_err());
    let more = CgmTrainingConfig { dn_steps: 90, ..cfg.clone() };
    let resumed = train_cgm(&more, dir.path(), true, &device::cpu_autodiff()).unwrap();
    assert!(resumed.ae_loss.is_none(), "the autoencoder is not retrained");
    assert!(resumed.distill_loss.is_some(), "the stale student is distilled again");
    let meta = read_meta(dir.path()).unwrap();
    assert_eq!((meta.denoiser_steps, meta.student_steps), (90, 40));

    let (mut cgm, meta) = load_cgm(dir.path(), &device::cpu()).unwrap();
    assert_eq!(meta.id, "cgm-a60-d90-s40");
    assert_eq!(cgm.grid.cells(), 9);
    let input = [ReconInput { observed: vec![(4, vec![90; 8 * 8 * 3])], seed: 1 }];
    cgm.set_sampler(Sampler::Distilled).unwrap();
    let out = cgm.reconstruct(&input, 3).remove(0);
    assert!(out.uncertainty.iter().enumerate().all(|(c, &u)| (c == 4) == (u < 1e-6)), "{:?}", out.uncertainty);
    // With the posterior mean as the grid, the observed cell still carries its own latent, and
    // the unobserved ones are not the samples' average.
    cgm.set_sampler(Sampler::DistilledMean).unwrap();
    let with_mean = cgm.reconstruct(&input, 3).remove(0);
    let d = cgm.latent_dim;
    assert_eq!(with_mean.latents[4 * d..5 * d], out.latents[4 * d..5 * d]);
    let samples_mean: Vec<f32> =
        (0..9 * d).map(|j| with_mean.samples.chunks(9 * d).map(|s| s[j]).sum::<f32>() / 3.0).collect();
    assert!(with_mean.latents.iter().zip(&samples_mean).any(|(a, b)| (a - b).abs() > 1e-4));

    // Without a student the distilled sampler is refused, by name.
    let none = tempfile::tempdir().unwrap();
    train_cgm(
        &CgmTrainingConfig { ae_steps: 5, dn_steps: 5, distill_steps: 0, ..cfg },
        none.path(),
        false,
        &device::cpu_autodiff(),
    )
    .unwrap();
    let (mut plain, _) = load_cgm(none.path(), &device::cpu()).unwrap();
    assert!(plain.student.is_none());
    let e = plain.set_sampler(Sampler::Distilled).unwrap_err().to_string();
    assert!(e.contains("student") && e.contains("--sampler ddim"), "{e}");
}

#[test]
fn damaged_checkpoints_are_errors_naming_the_file() {
    let _seeded = SEEDED.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    train_cgm(&CgmTrainingConfig { ae_steps: 10, dn_steps: 10, ..tiny() }, dir.path(), false, &device::cpu_autodiff())
        .unwrap();
    let bpk = dir.path().join("denoiser.bpk");
    let bytes = std::fs::read(&bpk).unwrap();
    // One flipped bit in the middle of the weights: a checksum error, not other weights.
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x04;
    std::fs::write(&bpk, &flipped).unwrap();
    let e = load_cgm(dir.path(), &device::cpu()).unwrap_err().to_string();
    assert!(e.contains("denoiser.bpk") && e.contains("checksum mismatch"), "{e}");
    std::fs::write(&bpk, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_cgm(dir.path(), &device::cpu()).unwrap_err().to_string();
    assert!(e.contains("denoiser.bpk"), "{e}");
    // Sizes no layer can be built with are refused by name.
    let json = std::fs::read_to_string(dir.path().join("cgm.json")).unwrap();
    std::fs::write(dir.path().join("cgm.json"), json.replace("\"heads\": 2", "\"heads\": 0")).unwrap();
    let e = load_cgm(dir.path(), &device::cpu()).unwrap_err().to_string();
    assert!(e.contains("cgm.json") && e.contains("denoiser.heads = 0"), "{e}");
    let bad = CgmTrainingConfig { d_model: 15, ..tiny() };
    let e = train_cgm(&bad, &dir.path().join("new"), false, &device::cpu_autodiff()).unwrap_err().to_string();
    assert!(e.contains("d_model = 15"), "{e}");
    std::fs::write(dir.path().join("cgm.json"), "{ not json").unwrap();
    let e = load_cgm(dir.path(), &device::cpu()).unwrap_err().to_string();
    assert!(e.contains("cgm.json"), "{e}");
    // The other files are untouched.
    assert!(dir.path().join("autoencoder.bpk").metadata().unwrap().len() > 0);
}

/// A run with no denoiser steps is an autoencoder only: served, it answers the requests that
/// observe every cell (what the full view sends) and refuses the rest by name; stripped of its
/// untrained denoiser it still loads; resumed with denoiser steps it becomes a whole CGM.
#[test]
fn an_autoencoder_only_checkpoint_serves_fully_observed_requests_alone() {
    use diffvas_common::{
        msg::{ObservedPatch, ReconRequest, validate},
        record::to_vec,
    };
    use diffvas_diffusion_worker::serve::{answer, shape};

    let _seeded = SEEDED.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let cfg = CgmTrainingConfig { ae_steps: 10, dn_steps: 0, distill_steps: 0, ..tiny() };
    train_cgm(&cfg, dir.path(), false, &device::cpu_autodiff()).unwrap();
    assert!(read_meta(dir.path()).unwrap().autoencoder_only());
    let (cgm, _) = load_cgm(dir.path(), &device::cpu()).unwrap();
    assert!(cgm.denoiser.is_none() && cgm.student.is_none());
    assert_eq!(cgm.sampling(), "none (autoencoder only)", "what its stats and logs say it samples");
    let patch = |cell: u16| ObservedPatch { cell, rgb: vec![(30 * cell) as u8; 8 * 8 * 3] };
    let request = |cells: std::ops::Range<u16>| ReconRequest {
        request_id: 1,
        grid: cgm.grid,
        cell_px: 8,
        observed: cells.map(patch).collect(),
        samples: 2,
        decode: false,
        return_samples: false,
        latent_dim: 4,
        seed: 0,
    };
    let e = validate::recon_request(request(0..3), &shape(&cgm)).unwrap_err().to_string();
    assert!(e.contains("3 of 9 cells observed") && e.contains("autoencoder only"), "{e}");
    let full = validate::recon_request(request(0..9), &shape(&cgm)).unwrap();
    let rec = answer(&cgm, std::slice::from_ref(&full)).remove(0);
    let patches: Vec<Vec<u8>> = full.observed.iter().map(|o| o.rgb.clone()).collect();
    let truth = to_vec(cgm.encode_patches(&patches.iter().map(Vec::as_slice).collect::<Vec<_>>()));
    assert_eq!(rec.latents, truth, "every cell's latent is its patch's code");
    assert_eq!(rec.uncertainty, vec![0.0; 9]);

    // Without the untrained denoiser's file (and its checksum) it loads the same.
    std::fs::remove_file(dir.path().join("denoiser.bpk")).unwrap();
    let json = std::fs::read_to_string(dir.path().join("cgm.json")).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(&json).unwrap();
    meta["checksums"].as_object_mut().unwrap().remove("denoiser.bpk");
    std::fs::write(dir.path().join("cgm.json"), serde_json::to_vec(&meta).unwrap()).unwrap();
    assert!(load_cgm(dir.path(), &device::cpu()).unwrap().0.denoiser.is_none());

    // Denoiser steps make it a whole CGM that answers what it is not shown.
    train_cgm(&CgmTrainingConfig { dn_steps: 10, ..cfg }, dir.path(), true, &device::cpu_autodiff()).unwrap();
    let (whole, meta) = load_cgm(dir.path(), &device::cpu()).unwrap();
    assert_eq!(meta.denoiser_steps, 10);
    assert!(whole.denoiser.is_some());
    assert!(validate::recon_request(request(0..3), &shape(&whole)).is_ok());
}
