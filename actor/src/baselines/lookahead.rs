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
//! Under Manhattan cost the rest of the budget buys a route, not any `R − 1` cells: a cell is
//! worth its expected hits plus the best route from it on the belief after its reply, with what
//! flying there leaves ([`best_route`]) — the routed `posterior` with its first query valued for
//! what it teaches.

use std::collections::HashMap;

use rand::RngCore;

use super::{PosteriorPolicy, SearchPolicy, best_of};
use crate::route::best_route;
use diffvas_common::env::{CostModel, SearchEnv};

/// Scenes carrying less posterior probability than this are left out of the look-ahead: their
/// replies change no value measurably, and before the first query every scene has weight.
const NEGLIGIBLE: f32 = 1e-6;

/// Route-search nodes per decision under Manhattan cost, shared by every (start, reply) pair:
/// what bounds a decision's work on 8 × 8, where a decision has thousands of such routes to
/// plan; a search cut short keeps the best route found, the first it finds being the greedy
/// one.
const ROUTE_NODES_PER_DECISION: usize = 500_000;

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

    /// Per cell, its expected hits plus the expected worth of what the rest of the budget buys
    /// after its reply (the best `remaining − 1` other legal cells, or under Manhattan cost the
    /// best route from it); cells not legal get their expected hits.
    pub fn values(&self, env: &SearchEnv) -> Vec<f32> {
        let belief = self.bank.belief(env);
        let n = belief.cells;
        let mut values = belief.expected_hits();
        let obs = env.observation();
        let rest = obs.remaining.saturating_sub(1) as usize;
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
        let starts = legal.iter().filter(|&&l| l).count();
        for c in (0..n).filter(|&c| legal[c]) {
            // The replies a query of `c` can give (its land uses, its outcome per category), each
            // with the probability-weighted hits of every cell in the scenes that give it — in
            // two halves of the bank, so that under uniform cost the cells one half ranks best
            // are valued by the other: the best of a few scenes' hits would otherwise look better
            // than it is, most for the queries whose replies split the bank finest.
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
            values[c] += match obs.cost {
                CostModel::Uniform => {
                    let open: Vec<usize> = (0..n).filter(|&o| legal[o] && o != c).collect();
                    replies
                        .values()
                        .map(|[a, b]| worth_of_best(a, b, &open, rest) + worth_of_best(b, a, &open, rest))
                        .sum::<f32>()
                }
                // The route is valued on the scenes it was planned on, as the routed `posterior`
                // values its own: planned on one half and valued by the other it undervalues the
                // replies that split the bank finest — measured, ship at B = 5 / 7 / 10 on 500
                // episodes: 0.79 / 1.27 / 1.53 so, 0.84 / 1.31 / 1.83 valued on the reply's scenes.
                CostModel::Manhattan => {
                    let mut visited = obs.queried.to_vec();
                    visited[c] = true;
                    let left = obs.remaining - obs.cost.cost(obs.grid, obs.last, c);
                    let nodes = (ROUTE_NODES_PER_DECISION / starts / replies.len().max(1)).max(1);
                    let worth_of_route = |[a, b]: &[Vec<f32>; 2]| {
                        let both: Vec<f32> = a.iter().zip(b).map(|(x, y)| x + y).collect();
                        best_route(&both, obs.grid, c, left, &visited, nodes).iter().map(|&o| both[o]).sum::<f32>()
                    };
                    replies.values().map(worth_of_route).sum()
                }
            };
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
        // The values already hold the rest of the budget's worth: they are not routed again.
        best_of(&self.values(env), &env.legal(), rng)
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
