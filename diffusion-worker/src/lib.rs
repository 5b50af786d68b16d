//! The diffusion-worker role: serves reconstructions from the conditional generative module
//! (CGM) to actors over Zenoh, merging concurrent requests into batches; and trains the CGM.
//!
//! # Layout
//! - [`service`]: the worker process — queryable, dynamic batcher, stats, liveliness, shutdown.
//! - [`training`]: `diffvas train-cgm` — autoencoder then denoiser, checkpoints, resume.
//! - [`quality`]: reconstruction quality against simple references.
//! - [`picture`]: `diffvas reconstruct` — observed | samples | uncertainty | truth.

pub mod picture;
pub mod quality;
pub mod service;
pub mod training;
