//! The learner role: PPO updates of the target-conditioned policy from the actors'
//! trajectories, versioned weights out, checkpoints, val evaluations.
//!
//! # Layout
//! - [`ppo`]: GAE and the clipped PPO update.
//! - [`trainer`]: the thread that turns trajectories into updates and checkpoints.
//! - [`service`]: the learner process over Zenoh.

pub mod ppo;
pub mod service;
pub mod trainer;
