//! `diffvas bench recon`: reconstruction speed of the default CGM architecture (weights do not
//! change timing, so a freshly initialised model is used), measured side by side with the
//! machine's GEMM speed in the same backend, and the Zenoh round trip through a worker.

use std::time::{Duration, Instant};

use anyhow::Result;
use burn::prelude::*;
use diffvas_common::{
    GridSpec,
    keys::Keys,
    msg::{ObservedPatch, ReconRequest},
    nn::device,
    transport::{Endpoints, ReconClient, listening_locators, open},
};
use diffvas_diffusion_worker::{
    cgm::{Cgm, ReconInput, autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig},
    service::{WorkerConfig, run},
};

const SAMPLES: usize = 4;
const STEPS: usize = 10;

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
            let a = Tensor::<2>::random([n, n], burn::tensor::Distribution::Default, dev);
            let b = Tensor::<2>::random([n, n], burn::tensor::Distribution::Default, dev);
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

fn requests(grid: GridSpec, px: usize, count: usize) -> Vec<ReconInput> {
    (0..count)
        .map(|i| ReconInput {
            observed: (0..3).map(|k| ((i + 7 * k) % grid.cells(), vec![(i * 37 + k) as u8; px * px * 3])).collect(),
        })
        .collect()
}

pub fn run_bench() -> Result<()> {
    let dev = device::cpu();
    let grid = GridSpec::new(5, 5);
    let ae = PatchAutoencoderConfig::new();
    let dn = DenoiserConfig::new(grid.cells(), ae.latent_dim);
    let cgm = Cgm::untrained(grid, &ae, &dn, &dev);
    let gemm = gemm_flops(&dev);
    let per_request = denoiser_flops(grid.cells(), ae.latent_dim, dn.d_model, dn.layers) * (SAMPLES * STEPS) as f64;
    println!(
        "default CGM: 5x5 grid, latent {}, d_model {}, {} blocks; S = {SAMPLES}, {STEPS} DDIM steps",
        ae.latent_dim, dn.d_model, dn.layers
    );
    println!(
        "f32 GEMM (best of 256/512/1024): {:.1} GFLOP/s; denoiser work per request: {:.3} GFLOP",
        gemm / 1e9,
        per_request / 1e9
    );
    println!("{:>6} {:>14} {:>14} {:>12} {:>10}", "batch", "ms/batch", "ms/request", "requests/s", "of GEMM");
    let mut single_ms = 0.0;
    for batch in [1usize, 4, 16, 32] {
        let reqs = requests(grid, ae.patch_px, batch);
        let t = median(if batch == 1 { 21 } else { 7 }, || {
            std::hint::black_box(cgm.reconstruct(&reqs, SAMPLES, STEPS));
        });
        let ms = t.as_secs_f64() * 1e3;
        if batch == 1 {
            single_ms = ms;
        }
        let rps = batch as f64 / t.as_secs_f64();
        println!(
            "{batch:>6} {ms:>14.2} {:>14.2} {rps:>12.1} {:>9.1}%",
            ms / batch as f64,
            100.0 * rps * per_request / gemm
        );
    }
    let zenoh_ms = zenoh_round_trip(cgm, grid, ae.patch_px)?;
    println!(
        "batch 1 through a worker over loopback Zenoh: {zenoh_ms:.2} ms vs {single_ms:.2} ms in process: overhead {:.2} ms ({:.1}%)",
        zenoh_ms - single_ms,
        100.0 * (zenoh_ms - single_ms) / single_ms
    );
    Ok(())
}

/// Median round trip of one request through a worker (max_batch 1, no batching wait).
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
            steps: STEPS,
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
            latent_dim: cgm_latent as u16,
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
