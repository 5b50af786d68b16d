//! The learner role: collects trajectories from actors, runs PPO updates of the
//! target-conditioned planning module (TCPM) and publishes versioned weights.
//!
//! Not built yet: the policy and the distributed trainer arrive with the planner issue. The
//! crate exists so the workspace has the shape of the design card, and `diffvas learner` says
//! so instead of pretending to train.

/// What `diffvas learner` answers until the learner exists.
pub const NOT_YET: &str = "the learner (TCPM + PPO over Zenoh) is not built yet; `diffvas eval` runs the baselines";
