//! Neural models (burn 0.22, device chosen at run time): the CGM's patch autoencoder and latent
//! denoiser, its sampler, the planner's policy network, the noise schedule, and checkpoints.
//!
//! # Layout
//! - `autoencoder`: per-cell patch ↔ latent.
//! - `denoiser`: transformer over the grid of cell latents.
//! - `schedule`: cosine noise schedule, DDIM time steps.
//! - `cgm`: the sampler that turns observed patches into a reconstruction with uncertainty.
//! - `checkpoint`: atomic save and checked load of a CGM.
//! - `block`: the transformer block both networks stack.
//! - `tcpm`: the target-conditioned planning module (policy and value network).
//! - `device`: which burn device to run on.

pub mod autoencoder;
pub mod block;
pub mod cgm;
pub mod checkpoint;
pub mod denoiser;
pub mod device;
pub mod schedule;
pub mod tcpm;
