//! The exact belief searched one query ahead: a cell is worth its expected hits *and* what its
//! reply teaches. `posterior` queries the likeliest cell; this reference asks, for each legal
//! cell, what the best `R − 1` other cells would be worth once that cell's patch and outcome
//! are seen (`R` the queries left), averaged over the replies the belief expects — so a query
//! that settles where the targets are can beat a likelier one that settles nothing. It is the
//! one-step look-ahead (knowledge-gradient) policy on the same bank of scenes; past one query
//! it assumes the belief stops changing, so it is still not the optimal searcher. Replies are
//! told apart exactly (the same land uses, the same outcomes), which is sharper than the
//! belief's own update (a land use off counts [`MISMATCH`](super::posterior) against a scene).
//!
//! Under uniform cost only: under Manhattan cost the value of the rest is a route, not the
//! best `R − 1` cells, and it routes on the expected hits as `posterior` does.

use std::collections::HashMap;

use rand::RngCore;

use super::{PosteriorPolicy, SearchPolicy, best_legal};
use diffvas_common::env::{CostModel, SearchEnv};

/// Scenes carrying less posterior probability than this are left out of the look-ahead: their
/// replies change no value measurably, and before the first query every scene has weight.
const NEGLIGIBLE: f32 = 1e-6;

/// One-query look-ahead on [`PosteriorPolicy`]'s belief (see the module's docs).
#[derive(Debug, Clone)]
pub struct LookaheadPolicy {
    bank: PosteriorPolicy,
}

impl LookaheadPolicy {
    /// Looks ahead on `bank`'s belief.
    pub fn new(bank: PosteriorPolicy) -> Self {
        LookaheadPolicy { bank }
    }

    /// Per cell, its expected hits plus the expected worth of the best `remaining − 1` other
    /// legal cells after its reply; cells not legal get their expected hits.
    pub fn values(&self, env: &SearchEnv) -> Vec<f32> {
        let belief = self.bank.belief(env);
        let n = belief.cells;
        let mut values = belief.expected_hits();
        let rest = env.observation().remaining.saturating_sub(1) as usize;
        let legal = env.legal();
        if rest == 0 {
            return values;
        }
        let live: Vec<(usize, f32)> =
            belief.weights.iter().copied().enumerate().filter(|&(_, w)| w > NEGLIGIBLE).collect();
        // Per live scene, its targets per cell over the searched categories.
        let rows: Vec<Vec<u8>> = live
            .iter()
            .map(|&(m, _)| (0..n).map(|c| belief.searched.iter().map(|t| u8::from(t[m * n + c])).sum()).collect())
            .collect();
        for c in (0..n).filter(|&c| legal[c]) {
            // The replies a query of `c` can give (its land uses, its outcome per category), each
            // with the probability-weighted hits of every cell in the scenes that give it — in
            // two halves of the bank, so that the cells one half ranks best are valued by the
            // other: the best of a few scenes' hits would otherwise look better than it is, most
            // for the queries whose replies split the bank finest.
            let mut replies: HashMap<(u16, u32), [Vec<f32>; 2]> = HashMap::new();
            for (&(m, w), row) in live.iter().zip(&rows) {
                let outcome =
                    belief.searched.iter().enumerate().fold(0u32, |bits, (k, t)| bits | u32::from(t[m * n + c]) << k);
                let halves =
                    replies.entry((belief.classes[m * n + c], outcome)).or_insert_with(|| [vec![0.0; n], vec![0.0; n]]);
                for (h, &r) in halves[m % 2].iter_mut().zip(row) {
                    *h += w * f32::from(r);
                }
            }
            let open: Vec<usize> = (0..n).filter(|&o| legal[o] && o != c).collect();
            let after: f32 = replies
                .values()
                .map(|[a, b]| worth_of_best(a, b, &open, rest) + worth_of_best(b, a, &open, rest))
                .sum();
            values[c] += after;
        }
        values
    }
}

/// What the `k` cells of `open` that `rank` scores highest are worth by `worth`.
fn worth_of_best(rank: &[f32], worth: &[f32], open: &[usize], k: usize) -> f32 {
    let mut open = open.to_vec();
    open.sort_unstable_by(|&a, &b| rank[b].total_cmp(&rank[a]));
    open.iter().take(k).map(|&c| worth[c]).sum()
}

impl SearchPolicy for LookaheadPolicy {
    fn name(&self) -> &str {
        "lookahead"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        match env.observation().cost {
            CostModel::Uniform => best_legal(&self.values(env), env, rng),
            CostModel::Manhattan => best_legal(&self.bank.expected_hits(env), env, rng),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::worth_of_best;

    #[test]
    fn the_best_cells_of_one_ranking_are_valued_by_the_other() {
        let rank = [0.9, 0.5, 0.7, 0.1, 0.6];
        let worth = [0.1, 0.2, 0.3, 0.4, 0.5];
        assert!((worth_of_best(&rank, &worth, &[0, 1, 2, 3], 2) - 0.4).abs() < 1e-6);
        assert!((worth_of_best(&rank, &worth, &[1, 3, 4], 5) - 1.1).abs() < 1e-6);
    }
}
