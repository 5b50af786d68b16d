//! One episode, start to finish.

use diffvas_common::env::SearchEnv;
use rand::RngCore;

use crate::baselines::SearchPolicy;

/// What happened in one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeResult {
    /// Target hits (the episode's contribution to ANT).
    pub found: u32,
    /// Each query and whether it hit any target.
    pub queries: Vec<(usize, bool)>,
}

/// Lets `policy` query until no legal query is left.
///
/// # Panics
/// If the policy returns an illegal cell: that is a bug in the policy, not bad input.
pub fn run_episode(policy: &mut dyn SearchPolicy, env: &mut SearchEnv, rng: &mut dyn RngCore) -> EpisodeResult {
    let mut queries = Vec::new();
    while !env.done() {
        let cell = policy.choose(env, rng);
        let step = env.step(cell).unwrap_or_else(|e| panic!("policy {} chose an illegal cell: {e}", policy.name()));
        queries.push((cell, step.reward > 0));
    }
    EpisodeResult { found: env.found(), queries }
}
