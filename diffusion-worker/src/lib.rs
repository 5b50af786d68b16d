//! The diffusion-worker role: owns the conditional generative module (CGM), serves its
//! reconstructions to actors over Zenoh, merging concurrent requests into batches, and trains it.
//!
//! # Layout
//! - [`cgm`]: the model — autoencoder, denoiser, schedule, sampler, checkpoints.
//! - [`serve`]: the one place a request becomes a reply (checked against the model).
//! - [`service`]: the worker process — queryable, dynamic batcher, stats, liveliness.
//! - [`batch_size`]: the batcher's largest batch, measured on the worker's own model and CPU.
//! - [`local`]: the CGM in process behind the actor's `Reconstruct` trait.
//! - [`training`]: `diffvas train-cgm` — autoencoder, denoiser, then the distilled one-step
//!   student; checkpoints, resume.
//! - [`quality`], [`picture`]: reconstruction quality against references; `diffvas reconstruct`.
#![deny(missing_docs)]

pub mod batch_size;
pub mod cgm;
pub mod local;
pub mod picture;
pub mod quality;
pub mod serve;
pub mod service;
pub mod training;
