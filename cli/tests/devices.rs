//! The GPU path, checked without a GPU: the CGM's sampler and one PPO update run on burn's wgpu
//! backend (in CI, Mesa's lavapipe, a software Vulkan device: `.ci/run` installs it) from the
//! same weights, seeds and inputs as on the CPU, and must agree with it.
//!
//! They cannot agree bit for bit: the two backends sum in different orders (tiled GPU kernels
//! against Flex's gemm), so each float op differs in its last bits. The tolerances are set far
//! above what that reorder gives and far below what a real fault gives (a wrong kernel, a lost
//! mask or a stale weight moves values by their own scale, ~1): reconstructed latents, of unit
//! scale, within 1e-3 (measured on lavapipe: at most 2.2e-5 with the student, 1.1e-5 after ten
//! DDIM steps); the network after one PPO update within 1e-3 of how far the update moved it
//! (measured: logits 1.0e-6 apart after moving 0.59). Adam's first step moves every weight by
//! about its learning rate whatever its gradient's size, so a weight whose gradient is ~0
//! could step either way on either device: the check is relative to the update, not absolute.
//!
//! Those two run only in a build with `--features wgpu`
//! (`cargo test -p diffvas-cli --features wgpu --test devices`); a build without it checks
//! instead that asking for the device names the feature that builds it.

#[cfg(not(feature = "wgpu"))]
#[test]
fn a_device_the_build_lacks_is_refused_at_start_naming_the_feature() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for args in [
        &["bench", "recon", "--device", "wgpu"][..],
        &["diffusion-worker", "--device", "wgpu", "--max-batch", "4"],
        &["train-cgm", "--device", "wgpu", "--out", "/nonexistent/never-written"],
    ] {
        let out =
            std::process::Command::new(env!("CARGO_BIN_EXE_diffvas")).current_dir(&root).args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains("--device wgpu") && stderr.contains("--features wgpu"), "{args:?}: {stderr}");
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_diffvas"))
        .args(["bench", "recon", "--device", "tpu"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected cpu, wgpu, cuda or cuda:N"));
}

#[cfg(feature = "wgpu")]
mod on_wgpu {
    use std::path::PathBuf;

    use burn::{module::Module, prelude::*};
    use diffvas_common::{
        config::{PpoConfig, TrainConfig},
        msg::{Trajectory, TrajectoryStep},
        nn::{device::DeviceChoice, tcpm::Tcpm},
        record::{load_module_bytes, module_bytes, to_vec},
    };
    use diffvas_diffusion_worker::{
        batch_size::{TIMED_OBSERVED, synthetic_requests},
        cgm::{Sampler, load_cgm},
    };
    use diffvas_learner::ppo::{Batch, Ppo};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Largest absolute gap between two equally long lists.
    fn gap(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    fn wgpu() -> Device {
        DeviceChoice::Wgpu.open().expect("a wgpu adapter (on a machine without a GPU: apt install mesa-vulkan-drivers)")
    }

    fn shipped_cgm() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/cgm")
    }

    #[test]
    fn the_cgm_reconstructs_on_wgpu_what_it_reconstructs_on_the_cpu() {
        let (mut on_cpu, meta) = load_cgm(&shipped_cgm(), &DeviceChoice::Cpu.open().unwrap()).unwrap();
        let (mut on_gpu, _) = load_cgm(&shipped_cgm(), &wgpu()).unwrap();
        let requests = synthetic_requests(meta.grid, meta.autoencoder.patch_px, 6, TIMED_OBSERVED);
        // The student's one step, and ten DDIM steps, where the gaps of each step add up.
        for (sampler, tolerance) in [(Sampler::Distilled, 1e-3), (Sampler::Ddim { steps: 10 }, 1e-3)] {
            on_cpu.set_sampler(sampler).unwrap();
            on_gpu.set_sampler(sampler).unwrap();
            let (a, b) = (on_cpu.reconstruct(&requests, 4), on_gpu.reconstruct(&requests, 4));
            for (x, y) in a.iter().zip(&b) {
                let g = gap(&x.samples, &y.samples);
                eprintln!("{sampler}: samples differ by {g}");
                assert!(g < tolerance, "{sampler}: samples differ by {g} (tolerance {tolerance})");
                assert!(gap(&x.uncertainty, &y.uncertainty) < tolerance, "{sampler}: uncertainty");
            }
            // The samples differ between seeds by far more than between devices: the check sees
            // a reconstruction, not noise around zero.
            let spread = gap(&a[0].samples, &a[1].samples);
            assert!(spread > 100.0 * tolerance, "{sampler}: two requests differ by only {spread}");
        }
    }

    /// `count` one-step-per-cell episodes of the default network's shape, random but seeded.
    fn trajectories(count: usize, cells: usize, features: usize, text_dim: usize) -> Vec<Trajectory> {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        (0..count)
            .map(|_| {
                let steps = (0..5)
                    .map(|k| TrajectoryStep {
                        inputs: (0..cells * features).map(|_| rng.random_range(-1.0..1.0)).collect(),
                        legal: (0..cells).map(|c| c != k).collect(),
                        action: rng.random_range(5..cells) as u16,
                        log_prob: -(cells as f32).ln(),
                        value: rng.random_range(0.0..1.0),
                        reward: if rng.random_bool(0.3) { 1.0 } else { 0.0 },
                        done: k == 4,
                        routed: None,
                    })
                    .collect();
                Trajectory {
                    actor: "actor-0".into(),
                    policy_version: 0,
                    targets: vec!["ship".into()],
                    target_embedding: (0..text_dim).map(|_| rng.random_range(-0.1..0.1)).collect(),
                    budget: 5,
                    found: 1,
                    target_cells: (0..cells).map(|_| rng.random_bool(0.2)).collect(),
                    steps,
                }
            })
            .collect()
    }

    /// The network's logits on a fixed probe input, computed on the CPU (so that only the weights
    /// differ between the two updated networks, not the device that reads them).
    fn probe_logits(model: &Tcpm, cells: usize, features: usize, text_dim: usize) -> Vec<f32> {
        let cpu = DeviceChoice::Cpu.open().unwrap();
        let model = model.valid().to_device(&cpu);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut values = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
        let x = Tensor::<3>::from_data(TensorData::new(values(2 * cells * features), [2, cells, features]), &cpu);
        let text = Tensor::<2>::from_data(TensorData::new(values(2 * text_dim), [2, text_dim]), &cpu);
        let illegal = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; 2 * cells], [2, cells]), &cpu);
        to_vec(model.forward(x, text, illegal).logits)
    }

    #[test]
    fn one_ppo_update_on_wgpu_is_the_update_on_the_cpu() {
        let train = TrainConfig::default();
        let (cells, latent_dim, text_dim) = (train.world().grid.cells(), 12, 384);
        let model_cfg = train.tcpm(cells, latent_dim, text_dim);
        let features = model_cfg.features;
        let cpu = DeviceChoice::Cpu.open_autodiff().unwrap();
        let gpu = wgpu().autodiff();
        cpu.seed(7);
        let start = model_cfg.init(&cpu);
        let mut batch = Batch::default();
        for t in trajectories(16, cells, features, text_dim) {
            batch.push(&t, train.ppo.gamma, train.ppo.gae_lambda);
        }
        let shape = (cells, features, text_dim);
        // One epoch of two minibatches: each kernel the update uses runs (a software device is
        // slow, and more of the same steps would check nothing more).
        let ppo = PpoConfig { epochs: 1, minibatch: 40, ..train.ppo.clone() };
        let mut on_cpu = Ppo::new(start.clone(), shape, &ppo, None, &cpu).unwrap();
        // The same weights as the learner sends them: a record, loaded into a network made on
        // the device (its parameters leaves of the device's graph).
        let start_on_gpu = load_module_bytes(model_cfg.init(&gpu), module_bytes(&start)).unwrap();
        let mut on_gpu = Ppo::new(start_on_gpu, shape, &ppo, None, &gpu).unwrap();
        let (a, b) = (on_cpu.update(&batch), on_gpu.update(&batch));
        for (name, x, y) in [
            ("policy loss", a.policy_loss, b.policy_loss),
            ("value loss", a.value_loss, b.value_loss),
            ("entropy", a.entropy, b.entropy),
            ("presence loss", a.presence_loss, b.presence_loss),
        ] {
            assert!((x - y).abs() <= 1e-3 * x.abs().max(1e-2), "{name}: {x} on the CPU, {y} on wgpu");
        }
        let before = probe_logits(&start, cells, features, text_dim);
        let (after_cpu, after_gpu) = (
            probe_logits(&on_cpu.model, cells, features, text_dim),
            probe_logits(&on_gpu.model, cells, features, text_dim),
        );
        let (moved, apart) = (gap(&before, &after_cpu), gap(&after_cpu, &after_gpu));
        eprintln!("PPO: the update moved the logits by {moved}; CPU and wgpu differ by {apart}");
        assert!(apart < 1e-3 * moved, "the updated networks differ by {apart}; the update moved the logits by {moved}");
    }
}
