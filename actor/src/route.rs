//! Choosing a query by the route it starts, for searchers that rank cells by a score: expected
//! hits, or for the PPO planners in evaluation the policy's probabilities.
//!
//! Under uniform cost the greedy rule (query the likeliest legal cell) is what a belief-driven
//! searcher should do: every query costs the same, and the likeliest cell teaches the most. Under
//! Manhattan cost it is myopic: it flies four cells to a 0.5 while four 0.4s lie on the way. So
//! there each legal cell is valued by the best *route* starting there — the most expected hits
//! a sequence of queries can collect with the budget left, on the current belief (receding
//! horizon: the belief is refreshed after every query and the route planned again). Finding it is
//! an orienteering problem; a branch-and-bound search over routes (bounded by the best scores
//! the remaining budget could still buy, each query costing at least 1) finds it, up to
//! [`NODES_PER_DECISION`].

use diffvas_common::{GridSpec, env::CostModel, env::Observation};

/// Search nodes expanded per decision; past it the best routes found so far stand (a start not
/// searched by then is worth its own score). Far more than small grids need (the tests' 4 × 4
/// searches match brute force); on 8 × 8 at B = 18 it is what bounds a decision's work.
pub const NODES_PER_DECISION: usize = 5_000;

/// Route values closer than this are ties.
const TIE: f32 = 1e-6;

/// Where the searcher is and what it may still spend: what a route depends on.
#[derive(Clone, Debug, PartialEq)]
pub struct Travel {
    /// The grid.
    pub grid: GridSpec,
    /// What a query costs.
    pub cost: CostModel,
    /// Previous query.
    pub last: Option<usize>,
    /// Budget left.
    pub remaining: u32,
    /// Cells queried so far (never worth a second query).
    pub queried: Vec<bool>,
}

impl Travel {
    /// The travel state of an episode.
    pub fn of(obs: &Observation<'_>) -> Self {
        Travel {
            grid: obs.grid,
            cost: obs.cost,
            last: obs.last,
            remaining: obs.remaining,
            queried: obs.queried.to_vec(),
        }
    }
}

/// What to rank the legal cells by, given per-cell `scores` (≥ 0): under uniform
/// cost the scores themselves; under Manhattan cost each legal cell's score plus the most the
/// rest of a route from it can add. Start cells shown unable to reach the best get −∞ (only the
/// best matters); so do illegal ones.
pub fn route_values(scores: &[f32], legal: &[bool], travel: &Travel) -> Vec<f32> {
    if travel.cost == CostModel::Uniform {
        return scores.to_vec();
    }
    let n = scores.len();
    let mut best = f32::NEG_INFINITY;
    let mut search = Search::new(scores, travel.grid, &travel.queried, best, NODES_PER_DECISION);
    let mut values = vec![f32::NEG_INFINITY; n];
    // Likeliest starts first: their routes set the bar the others must clear.
    let mut starts: Vec<usize> = (0..n).filter(|&c| legal[c]).collect();
    starts.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    for c in starts {
        let left = travel.remaining.saturating_sub(travel.cost.cost(travel.grid, travel.last, c));
        // Routes within TIE of the best are still searched: callers break ties at random.
        let bar = best - TIE;
        search.best = bar;
        search.visited[c] = true;
        search.extend(c, left, scores[c]);
        search.visited[c] = travel.queried[c];
        if search.best > bar {
            values[c] = search.best;
            best = best.max(search.best);
        }
    }
    values
}

/// Per cell, the best route on `scores` beginning there (the cell, then the cells flown to;
/// empty where not legal): what a rollout under travel cost draws its start by
/// ([`diffvas_common::nn::routed`]). Each start is searched to an equal share of
/// [`NODES_PER_DECISION`], none pruned by another's route: every start's probability needs
/// its own.
pub fn start_routes(scores: &[f32], legal: &[bool], travel: &Travel) -> Vec<Vec<usize>> {
    let starts = legal.iter().filter(|&&l| l).count();
    let share = (NODES_PER_DECISION / starts.max(1)).max(1);
    // One search for every start, as in `route_values`: the cells are ranked once.
    let mut search = Search::new(scores, travel.grid, &travel.queried, 0.0, 0);
    (0..scores.len())
        .map(|c| {
            if !legal[c] {
                return Vec::new();
            }
            let left = travel.remaining.saturating_sub(travel.cost.cost(travel.grid, travel.last, c));
            search.best = 0.0;
            search.best_route.clear();
            search.most_nodes = search.nodes + share;
            search.visited[c] = true;
            search.extend(c, left, 0.0);
            search.visited[c] = travel.queried[c];
            let mut route = vec![c];
            route.extend(&search.best_route);
            route
        })
        .collect()
}

/// The best route on `scores` for a searcher at `from` with `budget` to spend, `visited` cells
/// never worth a second query: its cells in order (not `from`), or past `nodes` search nodes
/// the best found by then.
pub fn best_route(
    scores: &[f32],
    grid: GridSpec,
    from: usize,
    budget: u32,
    visited: &[bool],
    nodes: usize,
) -> Vec<usize> {
    let mut search = Search::new(scores, grid, visited, 0.0, nodes);
    search.extend(from, budget, 0.0);
    search.best_route
}

/// Branch and bound over routes, one start cell at a time.
struct Search<'a> {
    scores: &'a [f32],
    grid: GridSpec,
    /// Unqueried cells with a positive score, best first.
    by_score: Vec<usize>,
    /// Queried, or on the route being extended.
    visited: Vec<bool>,
    /// Best route total found from the current start, or the bar it must clear.
    best: f32,
    /// Nodes expanded in this decision.
    nodes: usize,
    /// Nodes it may expand.
    most_nodes: usize,
    /// The route being extended, after its start.
    route: Vec<usize>,
    /// The route that set `best` (empty while only a bar was set).
    best_route: Vec<usize>,
}

impl<'a> Search<'a> {
    /// A search on `scores` past the `visited` cells, its bar `best`, at most `most_nodes` deep.
    fn new(scores: &'a [f32], grid: GridSpec, visited: &[bool], best: f32, most_nodes: usize) -> Self {
        let mut by_score: Vec<usize> = (0..scores.len()).filter(|&c| !visited[c] && scores[c] > 0.0).collect();
        by_score.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
        let (visited, route, best_route) = (visited.to_vec(), Vec::new(), Vec::new());
        Search { scores, grid, by_score, visited, best, nodes: 0, most_nodes, route, best_route }
    }

    /// Most the next `budget` queries could add: the best unvisited scores, one per unit.
    fn bound(&self, budget: u32) -> f32 {
        self.by_score.iter().filter(|&&c| !self.visited[c]).take(budget as usize).map(|&c| self.scores[c]).sum()
    }

    /// Extends the route ending at `at` (worth `total`) with `budget` left.
    fn extend(&mut self, at: usize, budget: u32, total: f32) {
        if total > self.best {
            self.best = total;
            self.best_route.clone_from(&self.route);
        }
        if budget == 0 || self.nodes >= self.most_nodes {
            return;
        }
        // Visited cells are restored after each child, so the bound holds for the whole loop.
        let bound = self.bound(budget);
        if total + bound <= self.best {
            return;
        }
        self.nodes += 1;
        for i in 0..self.by_score.len() {
            let next = self.by_score[i];
            let cost = self.grid.manhattan(at, next).max(1);
            if self.visited[next] || cost > budget {
                continue;
            }
            self.visited[next] = true;
            self.route.push(next);
            self.extend(next, budget - cost, total + self.scores[next]);
            self.route.pop();
            self.visited[next] = false;
            if total + bound <= self.best {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn travel(grid: GridSpec, cost: CostModel, last: Option<usize>, remaining: u32) -> Travel {
        Travel { grid, cost, last, remaining, queried: vec![false; grid.cells()] }
    }

    /// Every route from `start`, by brute force: the most its cells' scores can sum to.
    fn brute_force(scores: &[f32], t: &Travel, at: usize, budget: u32, seen: &mut Vec<bool>) -> f32 {
        let mut best = 0.0f32;
        for next in 0..scores.len() {
            let cost = t.grid.manhattan(at, next).max(1);
            if !seen[next] && cost <= budget {
                seen[next] = true;
                best = best.max(scores[next] + brute_force(scores, t, next, budget - cost, seen));
                seen[next] = false;
            }
        }
        best
    }

    #[test]
    fn uniform_cost_ranks_by_the_scores_themselves() {
        let scores = [0.1, 0.9, 0.3, 0.0];
        let t = travel(GridSpec::new(2, 2), CostModel::Uniform, Some(0), 3);
        assert_eq!(route_values(&scores, &[false, true, true, true], &t), scores.to_vec());
    }

    #[test]
    fn a_near_cluster_beats_a_far_single_cell() {
        // One row of five cells, the searcher at cell 0 with 4 to spend: greedy flies to the 0.5
        // at the far end (one query); the route collects the three 0.4s on the way instead.
        let scores = [0.0, 0.4, 0.4, 0.4, 0.5];
        let mut t = travel(GridSpec::new(1, 5), CostModel::Manhattan, Some(0), 4);
        t.queried[0] = true;
        let v = route_values(&scores, &[false, true, true, true, true], &t);
        assert!((v[1] - 1.7).abs() < 1e-6, "0.4 + 0.4 + 0.4 + 0.5 from cell 1: {v:?}");
        assert!(v[4] < v[1], "the far cell alone is worth less: {v:?}");
    }

    #[test]
    fn the_best_route_is_the_one_brute_force_values_most() {
        let grid = GridSpec::new(4, 4);
        let scores: Vec<f32> = (0..16).map(|i| ((i * 7919) % 13) as f32 / 13.0).collect();
        let t = travel(grid, CostModel::Manhattan, Some(5), 6);
        for (from, budget) in [(5, 6), (0, 4), (15, 7), (9, 1), (9, 0)] {
            let mut seen = vec![false; 16];
            seen[from] = true;
            let route = best_route(&scores, grid, from, budget, &seen, NODES_PER_DECISION);
            let mut path = vec![from];
            path.extend(&route);
            assert!(grid.path_length(&path) <= budget, "{route:?} overspends {budget}");
            let worth: f32 = route.iter().map(|&c| scores[c]).sum();
            let exact = brute_force(&scores, &t, from, budget, &mut seen);
            assert!((worth - exact).abs() < 1e-5, "from {from} with {budget}: {route:?} worth {worth}, best {exact}");
        }
    }

    #[test]
    fn every_legal_start_gets_its_own_best_route() {
        // The row of `a_near_cluster_beats_a_far_single_cell`: the far cell, pruned there, gets
        // its route here too.
        let scores = [0.0, 0.4, 0.4, 0.4, 0.5];
        let mut t = travel(GridSpec::new(1, 5), CostModel::Manhattan, Some(0), 4);
        t.queried[0] = true;
        let legal = [false, true, true, true, true];
        let routes = start_routes(&scores, &legal, &t);
        assert_eq!(routes, vec![vec![], vec![1, 2, 3, 4], vec![2, 3, 4], vec![3, 4], vec![4]]);
        let values = route_values(&scores, &legal, &t);
        let worth = |r: &Vec<usize>| r.iter().map(|&c| scores[c]).sum::<f32>();
        assert!((worth(&routes[1]) - values[1]).abs() < 1e-6, "the best start's route is the one routed");
    }

    #[test]
    fn route_values_match_brute_force() {
        // A 4 × 4 belief with no pattern, every start cell, several budgets and positions.
        let grid = GridSpec::new(4, 4);
        let scores: Vec<f32> = (0..16).map(|i| ((i * 7919) % 13) as f32 / 13.0).collect();
        for (last, remaining) in [(None, 4), (Some(5), 5), (Some(0), 6), (Some(15), 3)] {
            let mut t = travel(grid, CostModel::Manhattan, last, remaining);
            if let Some(l) = last {
                t.queried[l] = true;
            }
            let legal: Vec<bool> = (0..16).map(|c| !t.queried[c] && t.cost.cost(grid, last, c) <= remaining).collect();
            let values = route_values(&scores, &legal, &t);
            let exact: Vec<f32> = (0..16)
                .map(|c| {
                    if !legal[c] {
                        return f32::NEG_INFINITY;
                    }
                    let mut seen = t.queried.clone();
                    seen[c] = true;
                    scores[c] + brute_force(&scores, &t, c, remaining - t.cost.cost(grid, last, c), &mut seen)
                })
                .collect();
            let best = exact.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let chosen = (0..16).max_by(|&a, &b| values[a].total_cmp(&values[b])).unwrap();
            assert!((values[chosen] - best).abs() < 1e-5, "{last:?}/{remaining}: {values:?} vs {exact:?}");
            for c in 0..16 {
                // A value is exact, or −∞ where the cell was shown unable to win.
                assert!(values[c] == f32::NEG_INFINITY || (values[c] - exact[c]).abs() < 1e-5, "cell {c}");
            }
        }
    }
}
