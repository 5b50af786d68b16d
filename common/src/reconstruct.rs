//! The one way the actor asks for reconstructions, whoever makes them: diffusion workers over
//! Zenoh ([`crate::transport::ReconClient`]) or a CGM in this process (the worker crate's
//! `LocalCgm`, wired in by the CLI). Either way each reply is checked against its request
//! ([`crate::msg::validate::reconstruction`]) before the actor sees it.

use std::future::Future;

use crate::msg::{
    ReconRequest, Reconstruction,
    validate::{Refusal, Validated},
};

/// A source of reconstructions.
pub trait Reconstruct: Send + Sync {
    /// Reconstructs every request, in order; every reply was checked against its request.
    fn reconstruct_all(
        &self,
        requests: Vec<ReconRequest>,
    ) -> impl Future<Output = Result<Vec<Validated<Reconstruction>>, ReconError>> + Send;
}

/// Why a reconstruction did not come back.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReconError {
    /// No diffusion worker is alive.
    #[error("no diffusion worker is alive")]
    NoWorker,
    /// Every attempt timed out, hit a dead worker, was refused or got a reply that did not fit.
    #[error("no usable reply after {attempts} attempts (workers tried: {tried:?}; last: {last})")]
    Exhausted {
        /// Attempts made.
        attempts: usize,
        /// Workers tried, in order.
        tried: Vec<String>,
        /// Why the last attempt failed.
        last: String,
    },
    /// An in-process reconstruction did not fit its request.
    #[error(transparent)]
    Refused(#[from] Refusal),
    /// The transport failed locally (what failed, in words: this trait knows no transport).
    #[error("{0}")]
    Transport(String),
    /// The request's task was cancelled (the runtime is shutting down).
    #[error("reconstruction cancelled: {0}")]
    Cancelled(String),
}
