//! The actor role: rolls out search episodes with a policy.
//!
//! For now actors run locally — evaluating a policy over a split is an actor's work done in
//! process. The distributed actor (weights from the learner, reconstructions from diffusion
//! workers, trajectories out over Zenoh) builds on the same rollout.
//!
//! # Layout
//! - [`rollout`]: one episode, start to finish.
//! - [`eval`]: ANT and success ratio over many episodes, with 95% confidence intervals.

pub mod eval;
pub mod rollout;
