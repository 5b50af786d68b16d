//! The learner role: PPO updates of the target-conditioned policy from the actors'
//! trajectories; versioned weights out; checkpoints. Validation episodes are the evaluator's
//! (actor crate); the learner only records their results.
//!
//! # Layout
//! - [`service`]: the learner process over Zenoh — trajectories in, weights out.
//! - [`trainer`]: the thread that checks trajectories and turns them into updates.
//! - [`ppo`]: GAE and the clipped PPO update (CleanRL's `ppo.py`).
//! - [`checkpoint`]: atomic policy checkpoints the learner resumes from and `eval` loads.
//! - [`best`]: the best validated version, kept beside the last.
//! - [`metrics_log`]: `metrics.jsonl`, one line per update and evaluation.
#![deny(missing_docs)]

pub mod best;
pub mod checkpoint;
pub mod metrics_log;
pub mod ppo;
pub mod service;
pub mod trainer;
