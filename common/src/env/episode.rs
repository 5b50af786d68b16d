//! One search episode over a gridded scene.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::CostModel;
use crate::{category::Category, grid::GridSpec, scene::GriddedScene};

/// Rates at which the detector misreports a query's outcome.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectorNoise {
    /// Probability a target cell is reported as a miss.
    pub false_negative: f64,
    /// Probability an empty cell is reported as a hit.
    pub false_positive: f64,
}

/// Episode options beyond the paper's defaults; all off by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnvOptions {
    /// Misreport query outcomes at these rates.
    pub detector_noise: Option<DetectorNoise>,
    /// Reveal the patches of cells flown over between queries.
    pub reveal_path: bool,
}

/// Why a query was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum QueryError {
    /// The cell index is not on the grid.
    #[error("cell {cell} is outside the {grid} grid")]
    OutOfGrid {
        /// Requested cell.
        cell: usize,
        /// The episode's grid.
        grid: GridSpec,
    },
    /// The cell was queried before.
    #[error("cell {0} was already queried")]
    AlreadyQueried(usize),
    /// The query costs more than what is left.
    #[error("cell {cell} costs {cost} but only {remaining} of the budget is left")]
    Unaffordable {
        /// Requested cell.
        cell: usize,
        /// Its cost.
        cost: u32,
        /// Budget left.
        remaining: u32,
    },
}

/// The result of one accepted query.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Number of target categories the cell truly holds.
    pub reward: u32,
    /// Budget spent.
    pub cost: u32,
    /// Reported outcome per target category (+1 hit, −1 miss), after detector noise.
    pub outcome: Vec<i8>,
    /// Whether no legal query is left.
    pub done: bool,
}

/// What the searcher knows: the basis of every policy's input.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// The grid.
    pub grid: GridSpec,
    /// Cells whose patch has been seen (queried, or flown over with `reveal_path`).
    pub revealed: &'a [bool],
    /// Cells queried so far.
    pub queried: &'a [bool],
    /// Reported outcomes, `[target][cell]` flattened: +1 hit, −1 miss, 0 not queried.
    pub outcomes: &'a [i8],
    /// Budget left.
    pub remaining: u32,
    /// Initial budget.
    pub budget: u32,
    /// Previous query.
    pub last: Option<usize>,
    /// What a query costs.
    pub cost: CostModel,
}

/// A TC-POVAS episode (rules in the module doc of [`crate::env`]).
pub struct SearchEnv {
    /// Shared: evaluations run many episodes over one scene, training one episode per scene.
    scene: Arc<GriddedScene>,
    targets: Vec<Category>,
    cost: CostModel,
    options: EnvOptions,
    /// `[target][cell]` truth.
    truth: Vec<Vec<bool>>,
    revealed: Vec<bool>,
    queried: Vec<bool>,
    outcomes: Vec<i8>,
    budget: u32,
    remaining: u32,
    last: Option<usize>,
    found: u32,
    history: Vec<usize>,
    rng: ChaCha8Rng,
}

impl SearchEnv {
    /// Starts an episode searching `scene` for `targets` with `budget`; `seed` drives detector noise.
    pub fn new(
        scene: Arc<GriddedScene>,
        targets: &[Category],
        budget: u32,
        cost: CostModel,
        options: EnvOptions,
        seed: u64,
    ) -> Self {
        let n = scene.grid.cells();
        SearchEnv {
            truth: targets.iter().map(|t| scene.targets(t)).collect(),
            scene,
            targets: targets.to_vec(),
            cost,
            options,
            revealed: vec![false; n],
            queried: vec![false; n],
            outcomes: vec![0; n * targets.len()],
            budget,
            remaining: budget,
            last: None,
            found: 0,
            history: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The scene being searched. Only baselines that are *meant* to cheat (`terrain` reads its
    /// terrain map, `oracle` its labels) look at it; learned policies see [`Self::observation`].
    pub fn scene(&self) -> &GriddedScene {
        &self.scene
    }

    /// The target set Z.
    pub fn targets(&self) -> &[Category] {
        &self.targets
    }

    /// The current observation.
    pub fn observation(&self) -> Observation<'_> {
        Observation {
            grid: self.scene.grid,
            revealed: &self.revealed,
            queried: &self.queried,
            outcomes: &self.outcomes,
            remaining: self.remaining,
            budget: self.budget,
            last: self.last,
            cost: self.cost,
        }
    }

    /// Cost of querying `cell` now.
    pub fn query_cost(&self, cell: usize) -> u32 {
        self.cost.cost(self.scene.grid, self.last, cell)
    }

    /// Which cells may be queried now.
    pub fn legal(&self) -> Vec<bool> {
        (0..self.scene.grid.cells()).map(|c| !self.queried[c] && self.query_cost(c) <= self.remaining).collect()
    }

    /// Whether no legal query is left.
    pub fn done(&self) -> bool {
        !self.legal().contains(&true)
    }

    /// Target hits so far (the episode's ANT count).
    pub fn found(&self) -> u32 {
        self.found
    }

    /// Queried cells, in order.
    pub fn history(&self) -> &[usize] {
        &self.history
    }

    /// Whether `cell` truly holds target `k`.
    pub fn is_target(&self, k: usize, cell: usize) -> bool {
        self.truth[k][cell]
    }

    /// Queries `cell`. A refused query changes nothing.
    pub fn step(&mut self, cell: usize) -> Result<Step, QueryError> {
        let grid = self.scene.grid;
        if cell >= grid.cells() {
            return Err(QueryError::OutOfGrid { cell, grid });
        }
        if self.queried[cell] {
            return Err(QueryError::AlreadyQueried(cell));
        }
        let cost = self.query_cost(cell);
        if cost > self.remaining {
            return Err(QueryError::Unaffordable { cell, cost, remaining: self.remaining });
        }
        if self.options.reveal_path
            && let Some(prev) = self.last
        {
            for c in grid.path_between(prev, cell) {
                self.revealed[c] = true;
            }
        }
        self.remaining -= cost;
        self.queried[cell] = true;
        self.revealed[cell] = true;
        self.last = Some(cell);
        self.history.push(cell);
        let mut reward = 0;
        let mut outcome = Vec::with_capacity(self.targets.len());
        for k in 0..self.targets.len() {
            let hit = self.truth[k][cell];
            reward += u32::from(hit);
            let reported = match self.options.detector_noise {
                Some(n) if hit => !self.rng.random_bool(n.false_negative),
                Some(n) => self.rng.random_bool(n.false_positive),
                None => hit,
            };
            let o = if reported { 1 } else { -1 };
            self.outcomes[k * grid.cells() + cell] = o;
            outcome.push(o);
        }
        self.found += reward;
        Ok(Step { reward, cost, outcome, done: self.done() })
    }
}
