//! `diffvas bench recon`: reconstruction speed of the default CGM architecture for each sampler
//! (weights do not change timing, so a freshly initialised model is used), measured side by side
//! with the machine's GEMM speed in the same backend, and the Zenoh round trip through a worker.

use std::{
    path::Path,
    time::{Duration, Instant},
};

use crate::json::write_json;
use anyhow::Result;
use burn::{
    optim::{AdamConfig, GradientsParams},
    prelude::*,
    tensor::Distribution,
};
use diffvas_common::{
    GridSpec,
    keys::Keys,
    msg::{ObservedPatch, ReconRequest},
    nn::device::DeviceChoice,
    transport::{Endpoints, ReconClient, listening_locators, open},
};
use diffvas_diffusion_worker::{
    batch_size::{TIMED_OBSERVED, synthetic_requests},
    cgm::{Cgm, Sampler, autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig},
    service::{WorkerConfig, run},
};
use serde::Serialize;

const SAMPLES: usize = 4;
/// Batched throughput is measured with this many concurrent requests.
const BATCH: usize = 32;

/// One sampler's speed.
#[derive(Serialize)]
struct SamplerSpeed {
    sampler: String,
    steps: usize,
    batch1_ms: f64,
    batched_per_s: f64,
    /// The best requests/s at any batch size measured, and that size (an accelerator's knee
    /// lies far past the CPU's batch of 32).
    best_per_s: f64,
    best_batch: usize,
    /// Model FLOP/s at batch 32 over measured GEMM FLOP/s.
    gemm_fraction: f64,
    /// (batch, requests/s) at every batch size measured.
    per_batch: Vec<(usize, f64)>,
}

/// What `--json` writes: the default (distilled) sampler's figures at the top level, every
/// sampler's beside them.
#[derive(Serialize)]
struct ReconBench {
    /// Where it ran (`--device`).
    device: String,
    sampler: String,
    steps: usize,
    batch1_ms: f64,
    batched_per_s: f64,
    best_per_s: f64,
    best_batch: usize,
    gemm_gflops: f64,
    gemm_fraction: f64,
    zenoh_overhead: f64,
    samplers: Vec<SamplerSpeed>,
    /// One denoiser training step (forward, backward, Adam) at the training batch, 128 scenes.
    denoiser_step_ms: f64,
    /// The distilled sampler and an autoencoder training step at each patch resolution.
    resolutions: Vec<ResolutionCost>,
}

/// What a resolution costs (issue 29): the CGM's architecture with `cell_px`-pixel patches.
#[derive(Serialize)]
struct ResolutionCost {
    cell_px: usize,
    /// Distilled sampler, one request (3 observed cells).
    batch1_ms: f64,
    /// Distilled sampler, requests/s at batch 32.
    batched_per_s: f64,
    /// One autoencoder training step (forward and backward) at the training batch, 128 patches.
    ae_step_ms: f64,
}

/// Patch resolutions the bench compares.
const RESOLUTIONS: [usize; 3] = [16, 32, 64];

/// Each of [`RESOLUTIONS`] side by side: reconstruction (only the observed patches' encoding
/// grows with the pixels; the denoiser works on latents) and autoencoder training.
fn resolution_costs(grid: GridSpec, dn: &DenoiserConfig, dev: &Device) -> Result<Vec<ResolutionCost>> {
    let train_dev = dev.clone().autodiff();
    let mut out = Vec::new();
    for px in RESOLUTIONS {
        let ae = PatchAutoencoderConfig::new().with_patch_px(px);
        let mut cgm = Cgm::untrained(grid, &ae, dn, dev);
        cgm.set_sampler(Sampler::Distilled)?;
        let time = |batch: usize, reps: usize| {
            let reqs = synthetic_requests(grid, px, batch, TIMED_OBSERVED);
            median(reps, || {
                std::hint::black_box(cgm.reconstruct(&reqs, SAMPLES));
            })
            .as_secs_f64()
        };
        let (one, many) = (time(1, 21), time(BATCH, 7));
        let model = ae.init(&train_dev);
        let x = Tensor::<4>::random([128, 3, px, px], Distribution::Default, &train_dev);
        let step = median(5, || {
            let loss = (model.decode(model.encode(x.clone())) - x.clone()).powi_scalar(2).mean();
            std::hint::black_box(loss.backward());
            train_dev.sync().expect("the device runs the step");
        });
        let cost = ResolutionCost {
            cell_px: px,
            batch1_ms: one * 1e3,
            batched_per_s: BATCH as f64 / many,
            ae_step_ms: step.as_secs_f64() * 1e3,
        };
        println!(
            "{px:>4} px a cell: {:>7.2} ms at batch 1, {:>8.1} requests/s at batch {BATCH}, autoencoder step {:>8.1} ms",
            cost.batch1_ms, cost.batched_per_s, cost.ae_step_ms
        );
        out.push(cost);
    }
    Ok(out)
}

/// Median wall time of `reps` runs of `f` (after one warm-up run).
fn median(reps: usize, mut f: impl FnMut()) -> Duration {
    f();
    let mut t: Vec<Duration> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed()
        })
        .collect();
    t.sort();
    t[reps / 2]
}

/// Best f32 GEMM rate over a few square sizes, FLOP/s.
fn gemm_flops(dev: &Device) -> f64 {
    [256usize, 512, 1024]
        .iter()
        .map(|&n| {
            let a = Tensor::<2>::random([n, n], Distribution::Default, dev);
            let b = Tensor::<2>::random([n, n], Distribution::Default, dev);
            let t = median(5, || {
                let c = a.clone().matmul(b.clone());
                std::hint::black_box(c.into_data());
            });
            2.0 * (n * n * n) as f64 / t.as_secs_f64()
        })
        .fold(0.0, f64::max)
}

/// Multiply-adds ×2 of one denoiser forward for one row (one sample of one request).
fn denoiser_flops(cells: usize, latent: usize, d: usize, layers: usize) -> f64 {
    let (n, d) = (cells as f64, d as f64);
    let input = n * (2.0 * latent as f64 + 1.0) * d;
    let time = 2.0 * d * d;
    let block = 4.0 * n * d * d + 2.0 * n * n * d + 8.0 * n * d * d;
    let output = n * d * latent as f64;
    2.0 * (input + time + layers as f64 * block + output)
}

/// Batch sizes timed: the CPU's range, and on an accelerator sizes that can fill it; none
/// above `largest`.
fn batch_sizes(device: DeviceChoice, largest: Option<usize>) -> Vec<usize> {
    let mut sizes = vec![1, 4, 16, BATCH];
    if device.is_accelerator() {
        sizes.extend([128, 512, 2048]);
    }
    sizes.retain(|&b| b <= largest.unwrap_or(usize::MAX).max(BATCH));
    sizes
}

/// One denoiser training step of the default CGM (128 scenes, a random third of cells
/// observed), median of 5 after a warm-up.
fn denoiser_step(grid: GridSpec, dn: &DenoiserConfig, dev: &Device) -> Duration {
    let train_dev = dev.clone().autodiff();
    let mut model = dn.init(&train_dev);
    let mut optim = AdamConfig::new().init();
    let (b, n, d) = (128, grid.cells(), dn.latent_dim);
    let random = |width: usize| Tensor::<3>::random([b, n, width], Distribution::Normal(0.0, 1.0), &train_dev);
    let (noisy, observed, target) = (random(d), random(d), random(d));
    let mask = Tensor::<3>::random([b, n, 1], Distribution::Bernoulli(0.33), &train_dev);
    let time = Tensor::<1>::random([b], Distribution::Uniform(0.0, 1.0), &train_dev);
    median(5, || {
        let pred = model.forward(noisy.clone(), observed.clone(), mask.clone(), time.clone());
        let loss = (pred - target.clone()).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-4, model.clone(), grads);
        // A GPU returns before its queue has run: the step is timed to its end.
        train_dev.sync().expect("the device runs the step");
    })
}

pub fn run_bench(json: Option<&Path>, device: DeviceChoice, largest_batch: Option<usize>) -> Result<()> {
    let dev = device.open()?;
    let grid = GridSpec::new(5, 5);
    let ae = PatchAutoencoderConfig::new();
    let dn = DenoiserConfig::new(grid.cells(), ae.latent_dim);
    let mut cgm = Cgm::untrained(grid, &ae, &dn, &dev);
    let gemm = gemm_flops(&dev);
    let per_step = denoiser_flops(grid.cells(), ae.latent_dim, dn.d_model, dn.layers) * SAMPLES as f64;
    println!(
        "default CGM on {device}: 5x5 grid, latent {}, d_model {}, {} blocks; S = {SAMPLES} samples per request",
        ae.latent_dim, dn.d_model, dn.layers
    );
    println!(
        "f32 GEMM (best of 256/512/1024): {:.1} GFLOP/s; denoiser work per request and step: {:.3} GFLOP",
        gemm / 1e9,
        per_step / 1e9
    );
    println!(
        "{:>10} {:>6} {:>12} {:>12} {:>12} {:>8}",
        "sampler", "batch", "ms/batch", "ms/request", "requests/s", "of GEMM"
    );
    let mut speeds = Vec::new();
    for sampler in [Sampler::Ddim { steps: 10 }, Sampler::Ddim { steps: 2 }, Sampler::DistilledMean, Sampler::Distilled]
    {
        cgm.set_sampler(sampler)?;
        // distilled-mean runs one more row per request: the posterior mean's.
        let mean_row = if sampler == Sampler::DistilledMean { per_step / SAMPLES as f64 } else { 0.0 };
        let per_request = per_step * sampler.steps() as f64 + mean_row;
        let mut speed = SamplerSpeed {
            sampler: sampler.to_string(),
            steps: sampler.steps(),
            batch1_ms: 0.0,
            batched_per_s: 0.0,
            best_per_s: 0.0,
            best_batch: 1,
            gemm_fraction: 0.0,
            per_batch: Vec::new(),
        };
        for batch in batch_sizes(device, largest_batch) {
            let reqs = synthetic_requests(grid, ae.patch_px, batch, TIMED_OBSERVED);
            let t = median(if batch == 1 { 21 } else { 7 }, || {
                std::hint::black_box(cgm.reconstruct(&reqs, SAMPLES));
            });
            let ms = t.as_secs_f64() * 1e3;
            let rps = batch as f64 / t.as_secs_f64();
            let of_gemm = rps * per_request / gemm;
            println!(
                "{:>10} {batch:>6} {ms:>12.2} {:>12.2} {rps:>12.1} {:>7.1}%",
                speed.sampler,
                ms / batch as f64,
                100.0 * of_gemm
            );
            speed.per_batch.push((batch, rps));
            if batch == 1 {
                speed.batch1_ms = ms;
            }
            if batch == BATCH {
                (speed.batched_per_s, speed.gemm_fraction) = (rps, of_gemm);
            }
            if rps > speed.best_per_s {
                (speed.best_per_s, speed.best_batch) = (rps, batch);
            }
        }
        speeds.push(speed);
    }
    let default = speeds.pop().expect("the distilled sampler was measured last");
    let zenoh_ms = zenoh_round_trip(cgm, grid, ae.patch_px)?;
    let overhead = (zenoh_ms - default.batch1_ms) / zenoh_ms;
    println!(
        "batch 1 ({}) through a worker over loopback Zenoh: {zenoh_ms:.2} ms vs {:.2} ms in process: overhead {:.2} ms ({:.1}% of the request)",
        default.sampler,
        default.batch1_ms,
        zenoh_ms - default.batch1_ms,
        100.0 * overhead
    );
    println!("{}: best {:.1} requests/s, at batch {}", default.sampler, default.best_per_s, default.best_batch);
    let ddim = &speeds[0];
    println!(
        "distilled vs {}: {:.1}x requests/s at batch {BATCH}, {:.1}x faster at batch 1",
        ddim.sampler,
        default.batched_per_s / ddim.batched_per_s,
        ddim.batch1_ms / default.batch1_ms
    );
    println!("patch resolution (distilled sampler; autoencoder training at 128 patches a step):");
    let resolutions = resolution_costs(grid, &dn, &dev)?;
    let denoiser_step_ms = denoiser_step(grid, &dn, &dev).as_secs_f64() * 1e3;
    println!(
        "denoiser training step (128 scenes, Adam): {denoiser_step_ms:.1} ms ({:.2} steps/s)",
        1e3 / denoiser_step_ms
    );
    let (base, top) = (&resolutions[0], &resolutions[resolutions.len() - 1]);
    println!(
        "{} px vs {} px: {:.1}x the batched reconstruction time, {:.1}x the autoencoder step",
        top.cell_px,
        base.cell_px,
        base.batched_per_s / top.batched_per_s,
        top.ae_step_ms / base.ae_step_ms
    );
    if let Some(path) = json {
        let out = ReconBench {
            device: device.to_string(),
            sampler: default.sampler.clone(),
            steps: default.steps,
            batch1_ms: default.batch1_ms,
            batched_per_s: default.batched_per_s,
            best_per_s: default.best_per_s,
            best_batch: default.best_batch,
            gemm_gflops: gemm / 1e9,
            gemm_fraction: default.gemm_fraction,
            zenoh_overhead: overhead,
            samplers: speeds.into_iter().chain([default]).collect(),
            denoiser_step_ms,
            resolutions,
        };
        write_json(path, &out)?;
    }
    Ok(())
}

/// Median round trip of one request through a worker (max_batch 1, no batching wait), sampling
/// as `cgm` does.
fn zenoh_round_trip(cgm: Cgm, grid: GridSpec, px: usize) -> Result<f64> {
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let cgm_latent = cgm.latent_dim;
    rt.block_on(async move {
        let keys = Keys::new("bench")?;
        let worker_session = open(&Endpoints::loopback_listener()).await?;
        let locators = listening_locators(&worker_session).await;
        let cfg = WorkerConfig {
            id: "bench-worker".into(),
            keys: keys.clone(),
            max_batch: 1,
            max_wait: Duration::ZERO,
            queue: 16,
            checkpoint: "untrained".into(),
        };
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let ws = worker_session.clone();
        let worker = tokio::spawn(async move {
            run(ws, cfg, cgm, async {
                let _ = stopped.await;
            })
            .await
        });
        let session = open(&Endpoints::connecting_to(&locators)).await?;
        let client = ReconClient::new(&session, &keys, Duration::from_secs(10)).await?;
        anyhow::ensure!(client.wait_for_workers(1, Duration::from_secs(10)).await == 1, "bench worker did not come up");
        let req = ReconRequest {
            request_id: 0,
            grid,
            cell_px: px as u16,
            observed: (0..3).map(|k| ObservedPatch { cell: (7 * k) as u16, rgb: vec![k as u8; px * px * 3] }).collect(),
            samples: SAMPLES as u8,
            decode: false,
            return_samples: false,
            latent_dim: cgm_latent as u16,
            seed: 0,
        };
        let mut times = Vec::new();
        for i in 0..22 {
            let s = Instant::now();
            client.reconstruct(&ReconRequest { request_id: i, ..req.clone() }).await?;
            if i > 0 {
                times.push(s.elapsed());
            }
        }
        times.sort();
        let _ = stop.send(());
        worker.await??;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        worker_session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(times[times.len() / 2].as_secs_f64() * 1e3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_accelerator_is_timed_at_batches_that_can_fill_it() {
        assert_eq!(batch_sizes(DeviceChoice::Cpu, None), [1, 4, 16, 32]);
        assert_eq!(batch_sizes(DeviceChoice::Cuda(0), None), [1, 4, 16, 32, 128, 512, 2048]);
        assert_eq!(batch_sizes(DeviceChoice::Wgpu, Some(512)), [1, 4, 16, 32, 128, 512]);
        // The batched figure (at 32) is always measured.
        assert_eq!(batch_sizes(DeviceChoice::Wgpu, Some(8)), [1, 4, 16, 32]);
    }
}
