//! The worker's largest batch, from its own measured speed rather than a constant: before it
//! serves, the worker times batched reconstructions at growing batch sizes on its own model
//! and CPU and caps batches at the smallest size that reaches nearly the best throughput.
//! Past that knee a bigger batch only makes its first request wait longer; below it the
//! worker leaves throughput unused. The same model is 7× faster with the distilled sampler
//! than with 10 DDIM steps, and machines differ, so no one constant fits. An accelerator's knee
//! lies far past a CPU's: there, while the largest size tried is still the fastest, the next
//! doubling is tried too, up to [`LARGEST`].

use std::time::{Duration, Instant};

use diffvas_common::{config::EpisodeConfig, grid::GridSpec, nn::device::DeviceChoice};

use crate::cgm::{Cgm, ReconInput};

/// Batch sizes tried, in requests.
pub const SIZES: [usize; 7] = [1, 2, 4, 8, 16, 32, 64];

/// The largest batch calibration tries (a GPU filled by the default CGM at batch 2,048 does
/// not need more, and a bigger batch makes its first request wait for the whole).
pub const LARGEST: usize = 4096;

/// Share of the best throughput the chosen size must reach.
pub const KNEE: f64 = 0.9;

/// How fast one batch size ran.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchSpeed {
    /// Requests per batch.
    pub batch: usize,
    /// Requests answered per second.
    pub per_s: f64,
}

/// Cells a timed request observes: a few, as early in an episode (the denoiser's work does not
/// depend on how many).
pub const TIMED_OBSERVED: usize = 3;

/// `count` synthetic requests, each observing `observed` cells (all of them at most) of flat
/// colour (what the timing needs: real shapes, any content).
pub fn synthetic_requests(grid: GridSpec, px: usize, count: usize, observed: usize) -> Vec<ReconInput> {
    let n = grid.cells();
    (0..count)
        .map(|i| ReconInput {
            observed: (0..observed.min(n)).map(|k| ((i + k) % n, vec![(i * 37 + k) as u8; px * px * 3])).collect(),
            seed: i as u64,
        })
        .collect()
}

/// Times `cgm` at each of `sizes` (the best of `reps` runs each, the sizes taken in turn so
/// that a moment of load elsewhere does not fall on one size alone), sampling as actors ask
/// by default (`episodes.recon_samples`).
pub fn measure(cgm: &Cgm, sizes: &[usize], reps: usize) -> Vec<BatchSpeed> {
    let samples = usize::from(EpisodeConfig::default().recon_samples);
    // An autoencoder-only CGM answers only requests that observe every cell.
    let observed = if cgm.autoencoder_only() { cgm.grid.cells() } else { TIMED_OBSERVED };
    let requests = |count: usize| synthetic_requests(cgm.grid, cgm.patch_px, count, observed);
    // The first forward allocates and warms caches: untimed, or it would pass for batch 1's cost.
    std::hint::black_box(cgm.reconstruct(&requests(1), samples));
    let inputs: Vec<Vec<ReconInput>> = sizes.iter().map(|&batch| requests(batch)).collect();
    let mut best = vec![Duration::MAX; sizes.len()];
    for _ in 0..reps.max(1) {
        for (b, input) in best.iter_mut().zip(&inputs) {
            let t = Instant::now();
            std::hint::black_box(cgm.reconstruct(input, samples));
            *b = (*b).min(t.elapsed());
        }
    }
    sizes
        .iter()
        .zip(best)
        .map(|(&batch, t)| BatchSpeed { batch, per_s: batch as f64 / t.as_secs_f64().max(1e-9) })
        .collect()
}

/// The smallest measured batch whose throughput is at least `fraction` of the best one's.
pub fn knee(speeds: &[BatchSpeed], fraction: f64) -> usize {
    let best = speeds.iter().map(|s| s.per_s).fold(0.0, f64::max);
    speeds.iter().filter(|s| s.per_s >= fraction * best).map(|s| s.batch).min().unwrap_or(1)
}

/// The next size to try after `speeds`: double the largest while it is still the fastest by
/// more than the knee's margin (throughput still growing), up to [`LARGEST`].
pub fn next_size(speeds: &[BatchSpeed]) -> Option<usize> {
    let largest = speeds.iter().max_by_key(|s| s.batch)?;
    let rest = speeds.iter().filter(|s| s.batch != largest.batch).map(|s| s.per_s).fold(0.0, f64::max);
    (largest.batch < LARGEST && largest.per_s * KNEE > rest).then_some(largest.batch * 2)
}

/// Measures `cgm` on `device` (five passes over the sizes, then on an accelerator larger ones
/// while throughput still grows) and picks its largest batch; logs the table it chose from.
pub fn calibrate(cgm: &Cgm, device: DeviceChoice) -> usize {
    let mut speeds = measure(cgm, &SIZES, 5);
    while device.is_accelerator()
        && let Some(size) = next_size(&speeds)
    {
        speeds.extend(measure(cgm, &[size], 3));
    }
    let chosen = knee(&speeds, KNEE);
    let table: Vec<String> = speeds.iter().map(|s| format!("{}: {:.0}/s", s.batch, s.per_s)).collect();
    tracing::info!(%device, max_batch = chosen, speeds = %table.join(", "), "largest batch measured");
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cgm::{autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig};

    fn speeds(per_s: &[f64]) -> Vec<BatchSpeed> {
        SIZES.iter().zip(per_s).map(|(&batch, &per_s)| BatchSpeed { batch, per_s }).collect()
    }

    #[test]
    fn the_knee_is_the_smallest_batch_near_the_best_throughput() {
        // Saturating at 16 (400/s), a little slower again at 64.
        let s = speeds(&[60.0, 110.0, 200.0, 330.0, 380.0, 400.0, 390.0]);
        assert_eq!(knee(&s, 0.9), 16);
        assert_eq!(knee(&s, 0.99), 32);
        assert_eq!(knee(&s, 0.0), 1);
        // A model that batching does not speed up keeps batches small.
        assert_eq!(knee(&speeds(&[100.0, 98.0, 97.0, 99.0, 95.0, 96.0, 94.0]), 0.9), 1);
        assert_eq!(knee(&[], 0.9), 1);
    }

    #[test]
    fn sizes_grow_past_the_cpu_range_only_while_throughput_still_grows() {
        // A CPU: saturated by 16, nothing more to try.
        assert_eq!(next_size(&speeds(&[60.0, 110.0, 200.0, 330.0, 380.0, 400.0, 390.0])), None);
        // A GPU: 64 is still far faster than 32, so 128 is tried, and so on while it pays.
        let mut gpu = speeds(&[50.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0]);
        assert_eq!(next_size(&gpu), Some(128));
        gpu.push(BatchSpeed { batch: 128, per_s: 6000.0 });
        assert_eq!(next_size(&gpu), Some(256));
        gpu.push(BatchSpeed { batch: 256, per_s: 6300.0 });
        assert_eq!(next_size(&gpu), None, "within 10% of 128: saturated");
        assert_eq!(knee(&gpu, KNEE), 128);
        // Never past the cap.
        let capped = [BatchSpeed { batch: 1, per_s: 1.0 }, BatchSpeed { batch: LARGEST, per_s: 1e6 }];
        assert_eq!(next_size(&capped), None);
        assert_eq!(next_size(&[]), None);
    }

    #[test]
    fn measuring_a_model_times_every_size() {
        let grid = GridSpec::new(3, 3);
        let ae = PatchAutoencoderConfig::new().with_patch_px(8).with_latent_dim(4).with_channels(8);
        let dn = DenoiserConfig::new(grid.cells(), 4).with_d_model(16).with_layers(1).with_heads(2);
        let cgm = Cgm::untrained(grid, &ae, &dn, &diffvas_common::nn::device::cpu());
        let speeds = measure(&cgm, &[1, 4], 1);
        assert_eq!(speeds.iter().map(|s| s.batch).collect::<Vec<_>>(), vec![1, 4]);
        assert!(speeds.iter().all(|s| s.per_s.is_finite() && s.per_s > 0.0));
    }
}
