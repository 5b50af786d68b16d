//! The networks both the actor and the learner run (burn 0.22, device chosen at run time).
//!
//! # Layout
//! - `tcpm`: the target-conditioned planning module (policy and value network) and the width
//!   of its per-cell input.
//! - `block`: the transformer block it stacks (the worker's denoiser stacks it too).
//! - `device`: which burn device to run on.

pub mod block;
pub mod device;
pub mod tcpm;
