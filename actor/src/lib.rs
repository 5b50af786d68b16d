//! The actor role: rolls out search episodes, for training (`diffvas actor`) and evaluation
//! (`diffvas evaluator`, `diffvas eval`); reconstructions come through `Reconstruct`.
//! # Layout
//! - [`service`]: the actor process over Zenoh — weights in, trajectories out.
//! - [`evaluator`]: the evaluator process — val-split ANT of each policy version, published.
//! - [`lockstep`]: many episodes of the learned planner stepped together, with the rewards.
//! - [`concurrency`]: how many of them are in flight, tuned to the measured rate.
//! - [`planner`]: the policy's per-cell inputs and its (multi-target) decisions.
//! - [`route`]: under Manhattan cost, a cell valued by the best route it starts.
//! - [`rung`]: how each learned rung of the ladder searches with its network.
//! - [`current_policy`]: the network in use, following the learner's weights after checks.
//! - [`sampler`]: training episodes (scene, present category, budget).
//! - [`synonyms`]: the other names training searches a category by (text augmentation).
//! - [`eval`], [`rollout`], [`baselines`]: ANT with 95% CIs; one episode; the baseline searchers.
#![deny(missing_docs)]

pub mod baselines;
pub mod concurrency;
pub mod current_policy;
pub mod eval;
pub mod evaluator;
pub mod lockstep;
pub mod planner;
pub mod rollout;
pub mod route;
pub mod rung;
pub mod sampler;
pub mod service;
pub mod synonyms;
#[cfg(test)]
mod test_support;
