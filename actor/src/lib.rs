//! The actor role: rolls out search episodes with a policy.
//!
//! # Layout
//! - [`rollout`]: one episode of a [`diffvas_common::policy::SearchPolicy`], start to finish.
//! - [`lockstep`]: many episodes of the learned planner stepped together, with the rewards.
//! - [`recon`]: reconstructions from diffusion workers or an in-process CGM.
//! - [`current_policy`]: the network in use, following the learner's weights.
//! - [`sampler`]: training episodes (scene, present category, budget).
//! - [`service`]: the actor process over Zenoh.
//! - [`eval`]: ANT and success ratio over many episodes, with 95% confidence intervals.

pub mod current_policy;
pub mod eval;
pub mod lockstep;
pub mod recon;
pub mod rollout;
pub mod sampler;
pub mod service;
#[cfg(test)]
mod test_support;
