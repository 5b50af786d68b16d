//! The planner side of DiffVAS: what the policy sees, how it decides, how it is trained and
//! saved. The network itself is [`crate::model::tcpm`].
//!
//! # Layout
//! - `features`: per-cell policy inputs from an observation and a reconstruction.
//! - `decide`: batched action choice, with the product of per-category distributions for
//!   multi-target search (the paper's Algorithm 1).
//! - `config`: the training configuration (PPO, reward weights, episodes, processes).
//! - `checkpoint`: atomic policy checkpoints the learner resumes from and `eval` loads.

pub mod checkpoint;
pub mod config;
pub mod decide;
pub mod features;

pub use config::{RewardWeights, TrainConfig};
pub use decide::{Decision, Mode, PlannerInput, decide};
pub use features::{cell_features, feature_width};
