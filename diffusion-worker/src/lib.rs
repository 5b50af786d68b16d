//! The diffusion-worker role: serves batched reconstructions from the conditional generative
//! module (CGM) to actors over Zenoh.
//!
//! Not built yet: it arrives with the reconstruction issue. The crate exists now so the
//! workspace has the shape of the design card.

/// What `diffvas-diffusion-worker` prints until the worker exists.
pub const NOT_YET: &str = "the diffusion worker (CGM over Zenoh) is not built yet; `diffvas eval` runs the baselines";
