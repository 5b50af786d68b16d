//! Test doubles for the planner's tests: a deterministic stub reconstructor (no CGM in this
//! crate) and a tiny untrained policy.

use diffvas_common::{
    GridSpec,
    msg::{
        ReconRequest, Reconstruction,
        validate::{self, Validated},
    },
    nn::{
        device,
        tcpm::{TcpmConfig, feature_width},
    },
    reconstruct::{ReconError, Reconstruct},
};

use crate::current_policy::CurrentPolicy;

/// Latent width of the stub and the tiny policy.
pub const LATENT: usize = 4;

/// Features per cell the tiny policy reads.
pub const FEATURES: usize = feature_width(LATENT, false);

/// Reconstructions that depend only on what was observed, so tests can recompute them:
/// with k cells observed, cell c's uncertainty is [`StubRecon::uncertainty`] and the decoded
/// image is one grey level, [`StubRecon::grey`].
pub struct StubRecon;

impl StubRecon {
    /// Uncertainty of cell `c` with `k` cells observed.
    pub fn uncertainty(c: usize, k: usize) -> f32 {
        0.01 * (c + 1) as f32 + 0.001 * k as f32
    }

    /// Grey level of the decoded image with `k` cells observed.
    pub fn grey(k: usize) -> u8 {
        (40 + 25 * k).min(255) as u8
    }

    fn one(req: &ReconRequest) -> Reconstruction {
        let (n, d, k) = (req.grid.cells(), req.latent_dim as usize, req.observed.len());
        let px = req.cell_px as usize;
        Reconstruction {
            latent_dim: req.latent_dim,
            latents: (0..n * d).map(|i| ((i + k) % 7) as f32 / 7.0).collect(),
            uncertainty: (0..n).map(|c| Self::uncertainty(c, k)).collect(),
            rgb: req.decode.then(|| vec![Self::grey(k); n * px * px * 3]),
            samples: if req.return_samples {
                (0..req.samples as usize * n * d).map(|i| ((i + k) % 5) as f32 / 5.0).collect()
            } else {
                Vec::new()
            },
        }
    }
}

impl Reconstruct for StubRecon {
    async fn reconstruct_all(&self, requests: Vec<ReconRequest>) -> Result<Vec<Validated<Reconstruction>>, ReconError> {
        Ok(requests.iter().map(|r| validate::reconstruction(r, Self::one(r))).collect::<Result<_, _>>()?)
    }
}

/// An untrained tiny policy for `grid` and text embeddings of width `text_dim`, as `version`,
/// with seeded weights.
pub fn tiny_policy(grid: GridSpec, text_dim: usize, version: u64) -> CurrentPolicy {
    let dev = device::cpu();
    dev.seed(11);
    let cfg = tiny_config(grid, text_dim);
    CurrentPolicy::fixed(cfg.init(&dev), cfg, version, &dev)
}

/// The tiny policy's network.
pub fn tiny_config(grid: GridSpec, text_dim: usize) -> TcpmConfig {
    TcpmConfig::new(grid.cells(), FEATURES).with_text_dim(text_dim).with_d_model(16)
}
