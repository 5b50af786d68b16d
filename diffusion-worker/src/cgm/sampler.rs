//! The conditional generative module (CGM): from the patches seen so far, reconstruct the
//! whole scene as a grid of cell latents, with a per-cell uncertainty from S samples.
//!
//! The denoiser predicts v (Salimans & Ho 2022), which stays well conditioned at every noise
//! level, so few-step sampling is stable. Sampling is DDIM (η = 0): observed cells are *held*
//! (after every step their noisy latent is reset to the true latent noised to the current
//! level, and the final output carries their true latent exactly). A [`Sampler`] picks the
//! network and the step count: the trained denoiser in several DDIM steps, or the distilled
//! student, trained so that its single step lands where the denoiser's chain does. All
//! requests of a batch, times S samples, run as one network forward per step.

use burn::prelude::*;
use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::{
    autoencoder::{PatchAutoencoder, PatchAutoencoderConfig, patch_tensor},
    denoiser::{Denoiser, DenoiserConfig},
    noise,
    schedule::{TRAIN_STEPS, alpha_bar, ddim_timesteps},
};
use diffvas_common::{grid::GridSpec, record::to_vec};

/// Bound on the predicted clean latent during sampling, in whitened units.
const X0_CLIP: f32 = 4.0;

/// Per-dimension statistics that whiten latents to unit variance, which the diffusion
/// schedule assumes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatentNorm {
    /// Mean per latent dimension.
    pub mean: Vec<f32>,
    /// Standard deviation per latent dimension.
    pub std: Vec<f32>,
}

impl LatentNorm {
    /// Statistics of `latents` (`[count][dim]` flattened).
    pub fn fit(latents: &[f32], dim: usize) -> Self {
        let n = (latents.len() / dim).max(1) as f32;
        let mut mean = vec![0f32; dim];
        for row in latents.chunks(dim) {
            mean.iter_mut().zip(row).for_each(|(m, v)| *m += v / n);
        }
        let mut var = vec![0f32; dim];
        for row in latents.chunks(dim) {
            var.iter_mut().zip(row.iter().zip(&mean)).for_each(|(s, (v, m))| *s += (v - m) * (v - m) / n);
        }
        LatentNorm { mean, std: var.into_iter().map(|v| v.sqrt().max(1e-4)).collect() }
    }

    /// Whitened latents as a tensor of the same shape.
    ///
    /// # Shapes
    /// `[B, D]` → `[B, D]`.
    pub fn whiten(&self, x: Tensor<2>) -> Tensor<2> {
        let (m, s) = self.tensors(&x.device());
        (x - m) / s
    }

    /// [`Self::whiten`] on the host, for `[count][dim]` flattened values.
    pub fn whiten_values(&self, x: &[f32]) -> Vec<f32> {
        let d = self.mean.len();
        x.iter().enumerate().map(|(i, v)| (v - self.mean[i % d]) / self.std[i % d]).collect()
    }

    /// Inverse of [`Self::whiten`].
    pub fn unwhiten(&self, x: Tensor<2>) -> Tensor<2> {
        let (m, s) = self.tensors(&x.device());
        x * s + m
    }

    fn tensors(&self, device: &Device) -> (Tensor<2>, Tensor<2>) {
        let d = self.mean.len();
        (
            Tensor::<1>::from_floats(self.mean.as_slice(), device).reshape([1, d]),
            Tensor::<1>::from_floats(self.std.as_slice(), device).reshape([1, d]),
        )
    }
}

/// One reconstruction request, in process.
#[derive(Clone, Debug)]
pub struct ReconInput {
    /// Observed cells and their RGB patches (`patch_px² × 3` bytes, row-major).
    pub observed: Vec<(usize, Vec<u8>)>,
    /// Seed of its diffusion noise ([`super::noise`]).
    pub seed: u64,
}

/// One reconstruction.
#[derive(Clone, Debug)]
pub struct ReconOutput {
    /// Mean reconstructed latent per cell (whitened), `[cell][latent_dim]` flattened.
    pub latents: Vec<f32>,
    /// Per-cell spread of the samples (mean over latent dimensions of the std).
    pub uncertainty: Vec<f32>,
    /// Every sample's latents (whitened), `[sample][cell][latent_dim]` flattened.
    pub samples: Vec<f32>,
}

/// How a reconstruction is sampled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampler {
    /// DDIM with the trained denoiser: `steps` network evaluations per sample.
    Ddim {
        /// Network evaluations per sample.
        steps: usize,
    },
    /// The distilled student: one network evaluation per sample.
    Distilled,
    /// The student's samples for the spread, and the denoiser's one-step posterior mean (the
    /// MSE-optimal guess, one more evaluation per request) as the reconstructed grid.
    DistilledMean,
}

impl Sampler {
    /// Network evaluations per sample.
    pub fn steps(self) -> usize {
        match self {
            Sampler::Ddim { steps } => steps.max(1),
            Sampler::Distilled | Sampler::DistilledMean => 1,
        }
    }
}

impl std::fmt::Display for Sampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Sampler::Ddim { steps } => write!(f, "ddim-{steps}"),
            Sampler::Distilled => f.write_str("distilled"),
            Sampler::DistilledMean => f.write_str("distilled-mean"),
        }
    }
}

/// A sampler the loaded CGM cannot run.
#[derive(Debug, thiserror::Error)]
#[error(
    "this CGM has no distilled student (train one with `diffvas train-cgm --resume --distill-steps N`); use --sampler ddim"
)]
pub struct NoStudent;

/// The trained CGM, ready to sample.
#[derive(Debug)]
pub struct Cgm {
    /// Per-cell patch codec.
    pub autoencoder: PatchAutoencoder,
    /// Latent-grid denoiser; none where no denoiser step was trained (an autoencoder only, which
    /// reconstructs only requests that observe every cell: what the full view sends).
    pub denoiser: Option<Denoiser>,
    /// The one-step student distilled from `denoiser`, where trained.
    pub student: Option<Denoiser>,
    /// Latent whitening.
    pub norm: LatentNorm,
    /// Grid the denoiser was trained for.
    pub grid: GridSpec,
    /// Patch side in pixels.
    pub patch_px: usize,
    /// Latent width.
    pub latent_dim: usize,
    /// Device the models live on.
    pub device: Device,
    /// How [`Self::reconstruct`] samples; set through [`Self::set_sampler`].
    pub(crate) sampler: Sampler,
}

impl Cgm {
    /// A CGM with freshly initialised weights (a student included) and identity whitening: for
    /// benchmarks (timing does not depend on the weights) and service tests. It samples by DDIM
    /// in 10 steps.
    pub fn untrained(
        grid: GridSpec,
        autoencoder: &PatchAutoencoderConfig,
        denoiser: &DenoiserConfig,
        device: &Device,
    ) -> Self {
        let d = autoencoder.latent_dim;
        Cgm {
            autoencoder: autoencoder.init(device),
            denoiser: Some(denoiser.init(device)),
            student: Some(denoiser.init(device)),
            norm: LatentNorm { mean: vec![0.0; d], std: vec![1.0; d] },
            grid,
            patch_px: autoencoder.patch_px,
            latent_dim: d,
            device: device.clone(),
            sampler: Sampler::Ddim { steps: 10 },
        }
    }

    /// How reconstructions are sampled.
    pub fn sampler(&self) -> Sampler {
        self.sampler
    }

    /// Whether it has no denoiser: it encodes what it is shown and reconstructs nothing unseen.
    pub fn autoencoder_only(&self) -> bool {
        self.denoiser.is_none()
    }

    /// How it reconstructs, for logs and stats: its sampler, or `none` for an autoencoder only
    /// (it samples nothing).
    pub fn sampling(&self) -> String {
        if self.autoencoder_only() { "none (autoencoder only)".into() } else { self.sampler.to_string() }
    }

    /// Samples by `sampler` from now on; the distilled one needs a student.
    pub fn set_sampler(&mut self, sampler: Sampler) -> Result<(), NoStudent> {
        if matches!(sampler, Sampler::Distilled | Sampler::DistilledMean) && self.student.is_none() {
            return Err(NoStudent);
        }
        self.sampler = sampler;
        Ok(())
    }

    /// Whitened latents of RGB patches.
    ///
    /// # Shapes
    /// `patches.len()` patches of `patch_px² × 3` bytes → `[count, latent_dim]`.
    pub fn encode_patches(&self, patches: &[&[u8]]) -> Tensor<2> {
        self.norm.whiten(self.autoencoder.encode(patch_tensor(patches, self.patch_px, &self.device)))
    }

    /// RGB image of a latent grid (whitened, `[cell][latent_dim]` flattened).
    pub fn decode_grid(&self, latents: &[f32]) -> RgbImage {
        self.decode_grids(&[latents]).remove(0)
    }

    /// RGB images of several latent grids, decoded as one batch.
    pub fn decode_grids(&self, grids: &[&[f32]]) -> Vec<RgbImage> {
        let (n, d, p) = (self.grid.cells(), self.latent_dim, self.patch_px);
        if grids.is_empty() {
            return Vec::new();
        }
        let all: Vec<f32> = grids.iter().flat_map(|g| g.iter().copied()).collect();
        let z = Tensor::<2>::from_data(TensorData::new(all, [grids.len() * n, d]), &self.device);
        let rgb = to_vec(self.autoencoder.decode(self.norm.unwhiten(z))); // [R·N, 3, P, P]
        rgb.chunks(n * 3 * p * p)
            .map(|one| {
                let mut img = RgbImage::new((self.grid.cols * p) as u32, (self.grid.rows * p) as u32);
                for cell in 0..n {
                    let (r, c) = self.grid.row_col(cell);
                    for y in 0..p {
                        for x in 0..p {
                            let px = std::array::from_fn(|ch| {
                                (one[((cell * 3 + ch) * p + y) * p + x] * 255.0).round() as u8
                            });
                            img.put_pixel((c * p + x) as u32, (r * p + y) as u32, image::Rgb(px));
                        }
                    }
                }
                img
            })
            .collect()
    }

    /// Reconstructs every request with `samples` samples each, as one batch of
    /// `requests × samples` rows, by [`Self::sampler`].
    ///
    /// # Panics
    /// With no denoiser, if a request leaves a cell unobserved ([`crate::serve::shape`] refuses
    /// those before they get here).
    pub fn reconstruct(&self, requests: &[ReconInput], samples: usize) -> Vec<ReconOutput> {
        let (n, d) = (self.grid.cells(), self.latent_dim);
        let (r, s) = (requests.len(), samples.max(1));
        if r == 0 {
            return Vec::new();
        }
        let rows = r * s;
        // Observed latents and mask per request, then repeated for each sample.
        let patches: Vec<&[u8]> = requests.iter().flat_map(|q| q.observed.iter().map(|(_, p)| p.as_slice())).collect();
        let encoded = if patches.is_empty() { Vec::new() } else { to_vec(self.encode_patches(&patches)) };
        let mut obs = vec![0f32; r * n * d];
        let mut mask = vec![0f32; r * n];
        let mut k = 0;
        for (i, q) in requests.iter().enumerate() {
            for (cell, _) in &q.observed {
                obs[(i * n + cell) * d..][..d].copy_from_slice(&encoded[k * d..][..d]);
                mask[i * n + cell] = 1.0;
                k += 1;
            }
        }
        // With every cell observed, sampling ends where it starts: its last step holds the
        // observed latents. The full view asks only such requests; skip the network for them.
        if mask.iter().all(|&m| m == 1.0) {
            return obs
                .chunks(n * d)
                .map(|o| ReconOutput { latents: o.to_vec(), uncertainty: vec![0.0; n], samples: o.repeat(s) })
                .collect();
        }
        let denoiser = self.denoiser.as_ref().expect("an autoencoder-only CGM is asked only fully observed requests");
        let repeat = |v: &[f32], width: usize| -> Vec<f32> {
            v.chunks(n * width).flat_map(|one| std::iter::repeat_n(one, s).flatten().copied()).collect()
        };
        let on_device = |v: Vec<f32>, rows: usize, width: usize| {
            Tensor::<3>::from_data(TensorData::new(v, [rows, n, width]), &self.device)
        };
        // Each request's `per_request` rows of noise from its seed, one stream per use.
        let seeds: Vec<u64> = requests.iter().map(|q| q.seed).collect();
        let noise = |per_request: usize, stream: noise::Stream| {
            on_device(noise::seeded(&seeds, per_request * n * d, stream), r * per_request, d)
        };
        // One step from pure noise is the posterior mean: one row per request.
        let posterior_mean = (self.sampler == Sampler::DistilledMean).then(|| {
            let (o, m) = (on_device(obs.clone(), r, d), on_device(mask.clone(), r, 1));
            to_vec(ddim(denoiser, noise(1, noise::Stream::MeanStart), o, m, || unreachable!("one step"), 1))
        });
        let (obs, mask) = (on_device(repeat(&obs, d), rows, d), on_device(repeat(&mask, 1), rows, 1));
        let net = match (self.sampler, &self.student) {
            (Sampler::Ddim { .. }, _) => denoiser,
            (Sampler::Distilled | Sampler::DistilledMean, Some(student)) => student,
            (_, None) => unreachable!("set_sampler admits the distilled samplers only with a student"),
        };
        let x = ddim(
            net,
            noise(s, noise::Stream::Start),
            obs,
            mask,
            || noise(s, noise::Stream::Held),
            self.sampler.steps(),
        );
        let all = to_vec(x); // [R·S, N, D]
        (0..r)
            .map(|i| {
                let block = &all[i * s * n * d..(i + 1) * s * n * d];
                let mut mean = vec![0f32; n * d];
                for one in block.chunks(n * d) {
                    mean.iter_mut().zip(one).for_each(|(m, v)| *m += v / s as f32);
                }
                let uncertainty = (0..n)
                    .map(|c| {
                        let var: f32 = (0..d)
                            .map(|j| {
                                block.chunks(n * d).map(|one| (one[c * d + j] - mean[c * d + j]).powi(2)).sum::<f32>()
                                    / s as f32
                            })
                            .sum::<f32>()
                            / d as f32;
                        var.sqrt()
                    })
                    .collect();
                let latents = posterior_mean.as_ref().map_or(mean, |pm| pm[i * n * d..(i + 1) * n * d].to_vec());
                ReconOutput { latents, uncertainty, samples: block.to_vec() }
            })
            .collect()
    }
}

/// The DDIM chain (η = 0) of `net` from pure noise `x`, with observed cells held: their latent
/// is reset after every step to the observed one noised to that step's level by one draw of
/// `hold_noise`, and is exact at the end. The draw is made only if a step ends short of clean
/// latents: a one-step chain (the distilled samplers) needs none.
///
/// # Shapes
/// `x`, `obs`, `hold_noise()`: `[B, N, D]`; `mask`: `[B, N, 1]` (1 where observed) → `[B, N, D]`.
pub(crate) fn ddim(
    net: &Denoiser,
    mut x: Tensor<3>,
    obs: Tensor<3>,
    mask: Tensor<3>,
    hold_noise: impl FnOnce() -> Tensor<3>,
    steps: usize,
) -> Tensor<3> {
    let rows = x.dims()[0];
    let keep = mask.ones_like() - mask.clone();
    let ts = ddim_timesteps(steps);
    let hold_noise = std::cell::LazyCell::new(hold_noise);
    for (i, &t) in ts.iter().enumerate() {
        let ab = alpha_bar(t);
        let ab_next = ts.get(i + 1).map_or(1.0, |&tn| alpha_bar(tn));
        let tt = Tensor::<1>::full([rows], t as f32 / TRAIN_STEPS as f32, &x.device());
        // v-prediction: v = √ᾱ·ε − √(1−ᾱ)·z₀, so x̂₀ = √ᾱ·x − √(1−ᾱ)·v and ε̂ = √(1−ᾱ)·x + √ᾱ·v.
        let v = net.forward(x.clone(), obs.clone(), mask.clone(), tt);
        let (sa, sb) = (ab.sqrt(), (1.0 - ab).sqrt());
        // Whitened latents live within a few units of 0; clipping x̂₀ there keeps the first,
        // noisiest steps from throwing samples far off.
        let x0 = (x.clone().mul_scalar(sa) - v.clone().mul_scalar(sb)).clamp(-X0_CLIP, X0_CLIP);
        let eps = x.mul_scalar(sb) + v.mul_scalar(sa);
        let next = x0.mul_scalar(ab_next.sqrt()) + eps.mul_scalar((1.0 - ab_next).sqrt());
        let held = if ab_next < 1.0 {
            obs.clone().mul_scalar(ab_next.sqrt()) + (*hold_noise).clone().mul_scalar((1.0 - ab_next).sqrt())
        } else {
            obs.clone()
        };
        x = next * keep.clone() + held * mask.clone();
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cgm::{autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig};

    /// A CGM of 8-px patches and 4-dimensional latents, untrained: sampling's mechanics, fast.
    fn small_untrained(grid: GridSpec) -> Cgm {
        let ae = PatchAutoencoderConfig::new().with_patch_px(8).with_latent_dim(4).with_channels(8);
        let dn = DenoiserConfig::new(grid.cells(), 4).with_d_model(16).with_layers(1).with_heads(2);
        Cgm::untrained(grid, &ae, &dn, &diffvas_common::nn::device::cpu())
    }

    #[test]
    fn a_reconstruction_depends_on_its_seed_not_on_what_it_is_batched_with() {
        let mut cgm = small_untrained(GridSpec::new(3, 3));
        cgm.set_sampler(Sampler::Ddim { steps: 3 }).unwrap();
        let input = |seed: u64, cell: usize| ReconInput { observed: vec![(cell, vec![60; 8 * 8 * 3])], seed };
        let alone = cgm.reconstruct(&[input(7, 4)], 3).remove(0);
        let batched = cgm.reconstruct(&[input(1, 0), input(7, 4), input(2, 8)], 3).remove(1);
        for (a, b) in alone.samples.iter().zip(&batched.samples) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
        assert_eq!(cgm.reconstruct(&[input(7, 4)], 3)[0].samples, alone.samples, "the same seed, the same samples");
        let other = cgm.reconstruct(&[input(8, 4)], 3).remove(0);
        assert!(other.samples.iter().zip(&alone.samples).any(|(a, b)| (a - b).abs() > 1e-3), "another seed differs");
    }

    #[test]
    fn a_request_that_observes_every_cell_is_its_own_reconstruction() {
        let mut cgm = small_untrained(GridSpec::new(2, 2));
        let patch = |cell: usize| vec![(40 * cell + 20) as u8; 8 * 8 * 3];
        let full = ReconInput { observed: (0..4).map(|c| (c, patch(c))).collect(), seed: 3 };
        let patches: Vec<Vec<u8>> = (0..4).map(patch).collect();
        let truth = to_vec(cgm.encode_patches(&patches.iter().map(Vec::as_slice).collect::<Vec<_>>()));
        for sampler in [Sampler::Ddim { steps: 3 }, Sampler::Distilled, Sampler::DistilledMean] {
            cgm.set_sampler(sampler).unwrap();
            let out = cgm.reconstruct(std::slice::from_ref(&full), 3).remove(0);
            assert_eq!(out.latents, truth, "{sampler:?}: the latents are the observed ones");
            assert_eq!(out.uncertainty, vec![0.0; 4], "{sampler:?}: nothing is uncertain");
            assert_eq!(out.samples, truth.repeat(3), "{sampler:?}: every sample is the scene");
        }
        // A batch with a request that leaves a cell unseen samples that one, and still returns
        // the full request's latents (the last step holds them).
        let partial = ReconInput { observed: vec![(0, patch(0))], seed: 4 };
        let mixed = cgm.reconstruct(&[full.clone(), partial], 3);
        for (a, b) in mixed[0].latents.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(mixed[1].uncertainty[1..].iter().all(|&u| u > 0.0), "unseen cells are sampled");
        // With no denoiser at all, the full request still returns its latents.
        let encoder = Cgm { denoiser: None, student: None, ..cgm };
        assert_eq!(encoder.reconstruct(std::slice::from_ref(&full), 2)[0].latents, truth);
    }
}
