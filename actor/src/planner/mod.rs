//! The planner's side of an episode: what the policy sees and how it decides. The network
//! itself is `diffvas_common::nn::tcpm`, shared with the learner.
//!
//! # Layout
//! - `features`: per-cell policy inputs from an observation and a reconstruction.
//! - `decide`: batched action choice, with the product of per-category distributions for
//!   multi-target search (the paper's Algorithm 1).
//! - `adapt`: a presence head refitted online to an episode's outcomes (test-time adaptation).

pub mod adapt;
pub mod decide;
pub mod features;

pub use adapt::AdaptiveHead;
pub use decide::{Decision, Mode, PlannerInput, Route, decide, decide_adaptive, scores};
pub use features::cell_features;
