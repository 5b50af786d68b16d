//! Neural models (burn 0.22, device chosen at run time): the CGM's patch autoencoder and latent
//! denoiser, its sampler, the noise schedule, and checkpoints.
//!
//! # Layout
//! - `autoencoder`: per-cell patch ↔ latent.
//! - `denoiser`: transformer over the grid of cell latents.
//! - `schedule`: cosine noise schedule, DDIM time steps.
//! - `cgm`: the sampler that turns observed patches into a reconstruction with uncertainty.
//! - `checkpoint`: atomic save and checked load of a CGM.
//! - `device`: which burn device to run on.

pub mod autoencoder;
pub mod cgm;
pub mod checkpoint;
pub mod denoiser;
pub mod device;
pub mod schedule;
