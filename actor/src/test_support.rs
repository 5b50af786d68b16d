//! Tiny untrained models for tests that run the learned planner end to end.

use diffvas_common::{
    GridSpec,
    model::{autoencoder::PatchAutoencoderConfig, cgm::Cgm, denoiser::DenoiserConfig, device, tcpm::TcpmConfig},
    planner::feature_width,
};

use crate::{current_policy::CurrentPolicy, recon::Reconstructor};

/// Latent width of the tiny CGM.
const LATENT: usize = 4;

/// An untrained tiny CGM for `grid`, sampled in process with `steps` DDIM steps.
pub fn tiny_recon(grid: GridSpec, steps: usize) -> Reconstructor {
    let ae = PatchAutoencoderConfig::new().with_latent_dim(LATENT).with_channels(8);
    let dn = DenoiserConfig::new(grid.cells(), LATENT).with_d_model(16).with_layers(1).with_heads(2);
    Reconstructor::Local(Box::new(Cgm::untrained(grid, &ae, &dn, &device::cpu())), steps)
}

/// An untrained tiny policy for `grid` and text embeddings of width `text_dim`, as `version`.
pub fn tiny_policy(grid: GridSpec, text_dim: usize, version: u64) -> CurrentPolicy {
    let dev = device::cpu();
    let cfg = TcpmConfig::new(grid.cells(), feature_width(LATENT)).with_text_dim(text_dim).with_d_model(16);
    CurrentPolicy::fixed(cfg.init(&dev), cfg, version, &dev)
}

/// Features per cell the tiny models use.
pub const FEATURES: usize = feature_width(LATENT);
