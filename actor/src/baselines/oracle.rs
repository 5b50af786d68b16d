//! The label-reading upper bound.

use rand::RngCore;

use super::{SearchPolicy, best_legal};
use diffvas_common::env::SearchEnv;

/// Reads the labels: queries the legal cell with the most target hits, the cheaper one on ties.
#[derive(Debug, Default)]
pub struct OraclePolicy;

impl SearchPolicy for OraclePolicy {
    fn name(&self) -> &str {
        "oracle"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        let n = env.scene().grid.cells();
        let scores: Vec<f32> = (0..n)
            .map(|c| {
                let hits = (0..env.targets().len()).filter(|&k| env.is_target(k, c)).count();
                // Hits dominate; among equal hits a cheaper cell keeps more budget for later.
                hits as f32 * 1000.0 - env.query_cost(c) as f32
            })
            .collect();
        best_legal(&scores, &env.legal(), rng)
    }
}
