//! Uniformly random legal queries.

use rand::RngCore;

use super::{SearchPolicy, best_legal};
use diffvas_common::env::SearchEnv;

/// Queries a uniformly random legal cell.
#[derive(Debug, Default)]
pub struct RandomPolicy;

impl SearchPolicy for RandomPolicy {
    fn name(&self) -> &str {
        "random"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        best_legal(&vec![0.0; env.scene().grid.cells()], env, rng)
    }
}
