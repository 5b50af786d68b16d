//! The label-reading upper bound.

use rand::RngCore;

use super::{SearchPolicy, best_legal};
use diffvas_common::env::SearchEnv;

/// Reads the labels: queries the legal cell with the most target hits (under Manhattan cost: the
/// start of the route with the most, [`crate::route`]).
#[derive(Debug, Default)]
pub struct OraclePolicy;

impl SearchPolicy for OraclePolicy {
    fn name(&self) -> &str {
        "oracle"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        let n = env.scene().grid.cells();
        let hits: Vec<f32> =
            (0..n).map(|c| (0..env.targets().len()).filter(|&k| env.is_target(k, c)).count() as f32).collect();
        best_legal(&hits, env, rng)
    }
}
