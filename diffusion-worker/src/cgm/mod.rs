//! The conditional generative module (CGM), owned by the diffusion worker: it reconstructs
//! the unseen scene from the patches seen so far (spread over samples = uncertainty).
//!
//! # Layout
//! - `autoencoder`: per-cell patch ↔ latent.
//! - `denoiser`: transformer over the grid of cell latents.
//! - `schedule`: cosine noise schedule, DDIM time steps.
//! - `noise`: the diffusion noise, drawn from each request's seed.
//! - `sampler`: [`Cgm`], observed patches → a reconstruction with uncertainty, by a [`Sampler`].
//! - `checkpoint`: atomic save and checked load of a CGM.

pub mod autoencoder;
pub mod checkpoint;
pub mod denoiser;
pub mod noise;
pub mod sampler;
pub mod schedule;

pub use checkpoint::{CgmMeta, load_cgm, read_meta};
pub use sampler::{Cgm, NoStudent, ReconInput, ReconOutput, Sampler};
