//! The Bayesian reference: the belief a perfect scene model would hold about the world, given
//! what the search has seen, if what a revealed patch shows is which land uses cover a tenth of
//! its cell or more.
//!
//! The posterior over scenes is approximated by a bank of scenes drawn from the generator
//! itself (the train stream), each weighted by how well it agrees with the episode so far: a
//! factor [`MISMATCH`] for every land use a revealed cell shows and the banked cell does not
//! (or the other way round), and [`OUTCOME_MISMATCHES`] such factors for every query outcome it
//! would not have given. The searcher queries the legal cell with the most
//! expected hits under those weights — the greedy planner on the exact belief, which is what
//! `greedy-cgm` approximates with the CGM's reconstruction (pixels say more than a set of
//! land uses, so the CGM's inputs are richer than this reference's observations).

use std::{borrow::Borrow, collections::BTreeMap};

use rand::RngCore;

use super::{SearchPolicy, best_legal};
use diffvas_common::{
    category::Category,
    env::SearchEnv,
    scene::GriddedScene,
    world::{World, terrain::TERRAIN_CLASSES},
};

// One bit per terrain class.
const _: () = assert!(TERRAIN_CLASSES <= 16);

/// Share of a cell a land use must cover to count as shown by its patch.
const SHOWN: f32 = 0.1;

/// Weight factor of a disagreement: small enough that agreeing scenes dominate, non-zero so
/// that an episode no banked scene matches exactly still has a belief.
const MISMATCH: f32 = 0.02;

/// Disagreements a wrong query outcome counts as: so many that a scene contradicting an
/// outcome has no weight (it underflows) while any banked scene agrees with them all. Outcomes
/// are what the searcher knows for sure; a land use read off a patch is a coarse summary.
const OUTCOME_MISMATCHES: usize = 64;

/// Most train-stream scenes drawn per banked one.
const MAX_DRAWS: u64 = 20;

/// Greedy search on the belief a bank of generated scenes gives (see the module's docs).
#[derive(Debug, Clone, Default)]
pub struct PosteriorPolicy {
    cells: usize,
    /// Land uses shown per banked scene and cell, `[scene][cell]` ([`land_uses`]).
    classes: Vec<u16>,
    /// Per category, whether each banked scene's cell is a target cell, `[scene][cell]`.
    targets: BTreeMap<Category, Vec<bool>>,
}

impl PosteriorPolicy {
    /// Banks `scenes` (which must carry terrain maps and share one grid) for `categories`; only
    /// their land uses and target cells are kept, so a generated stream is never held whole.
    ///
    /// # Panics
    /// If a scene has no terrain map or another grid (a caller bug: the bank is generated).
    pub fn fit(scenes: impl IntoIterator<Item = impl Borrow<GriddedScene>>, categories: &[Category]) -> Self {
        let mut bank = PosteriorPolicy::default();
        for scene in scenes {
            let scene = scene.borrow();
            let n = scene.grid.cells();
            assert!(bank.cells == 0 || bank.cells == n, "one grid for the whole bank");
            bank.cells = n;
            let terrain = scene.terrain.as_ref().expect("banked scenes carry terrain maps");
            bank.classes.extend(terrain.iter().map(land_uses));
            for cat in categories {
                bank.targets.entry(cat.clone()).or_default().extend(scene.targets(cat));
            }
        }
        bank
    }

    /// Banks `scenes` scenes of `world`'s train stream (disjoint from its val and test scenes)
    /// that hold a target, as searched scenes do; generated on every core, and at most
    /// [`MAX_DRAWS`] per banked scene drawn (a category the world rarely shows banks fewer).
    pub fn from_world(world: &World, scenes: u64, categories: &[Category]) -> Self {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
        let parts: Vec<PosteriorPolicy> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    s.spawn(move || {
                        let share = (t + 1) * scenes / threads - t * scenes / threads;
                        let holding_a_target = (0..share * MAX_DRAWS)
                            .map(|j| world.gridded_train(j * threads + t))
                            .filter(|scene| categories.iter().any(|cat| scene.targets(cat).contains(&true)))
                            .take(share as usize);
                        PosteriorPolicy::fit(holding_a_target, categories)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("a bank thread")).collect()
        });
        let mut bank = PosteriorPolicy::default();
        for part in parts {
            bank.cells = bank.cells.max(part.cells);
            bank.classes.extend(part.classes);
            for (cat, t) in part.targets {
                bank.targets.entry(cat).or_default().extend(t);
            }
        }
        tracing::info!(scenes = bank.len(), "posterior bank generated");
        bank
    }

    /// Scenes in the bank.
    pub(crate) fn len(&self) -> usize {
        self.classes.len().checked_div(self.cells).unwrap_or(0)
    }

    /// Per cell, the expected hits over the categories of `env` under the bank's posterior.
    pub fn expected_hits(&self, env: &SearchEnv) -> Vec<f32> {
        self.belief(env).expected_hits()
    }

    /// The bank weighed against what `env` has seen so far.
    pub(super) fn belief(&self, env: &SearchEnv) -> Belief<'_> {
        let n = self.cells;
        let obs = env.observation();
        let seen: Vec<(usize, u16)> = match &env.scene().terrain {
            Some(terrain) => (0..n).filter(|&c| obs.revealed[c]).map(|c| (c, land_uses(&terrain[c]))).collect(),
            None => Vec::new(),
        };
        // The categories searched that the bank holds (with their index in the episode), and
        // their outcomes so far.
        let searched: Vec<(usize, &[bool])> = env
            .targets()
            .iter()
            .enumerate()
            .filter_map(|(k, cat)| Some((k, self.targets.get(cat)?.as_slice())))
            .collect();
        let outcomes: Vec<(&[bool], usize, bool)> = searched
            .iter()
            .flat_map(|&(k, targets)| {
                (0..n).filter_map(move |c| match obs.outcomes[k * n + c] {
                    0 => None,
                    o => Some((targets, c, o > 0)),
                })
            })
            .collect();
        let disagreements: Vec<usize> = (0..self.len())
            .map(|m| {
                let classes = &self.classes[m * n..(m + 1) * n];
                seen.iter().map(|&(c, shown)| (classes[c] ^ shown).count_ones() as usize).sum::<usize>()
                    + OUTCOME_MISMATCHES
                        * outcomes.iter().filter(|&&(targets, c, hit)| targets[m * n + c] != hit).count()
            })
            .collect();
        // Relative to the closest banked scene, so that long episodes do not underflow.
        let closest = disagreements.iter().copied().min().unwrap_or(0);
        let mut weights: Vec<f32> = disagreements.iter().map(|&d| MISMATCH.powi((d - closest) as i32)).collect();
        let total: f32 = weights.iter().sum();
        weights.iter_mut().for_each(|w| *w /= total.max(f32::MIN_POSITIVE));
        Belief { cells: n, classes: &self.classes, weights, searched: searched.into_iter().map(|(_, t)| t).collect() }
    }
}

/// The posterior over the banked scenes given one episode's observations.
pub(super) struct Belief<'b> {
    pub(super) cells: usize,
    /// Land uses per banked scene and cell, `[scene][cell]`.
    pub(super) classes: &'b [u16],
    /// Per banked scene, its posterior probability (they sum to 1).
    pub(super) weights: Vec<f32>,
    /// Per searched category the bank holds, its target cells `[scene][cell]`.
    pub(super) searched: Vec<&'b [bool]>,
}

impl Belief<'_> {
    /// Per cell, the expected hits over the searched categories.
    pub(super) fn expected_hits(&self) -> Vec<f32> {
        let n = self.cells;
        let mut hits = vec![0f32; n];
        for targets in &self.searched {
            // Most scenes contradict an outcome once a few queries are made: their weight is 0.
            for (m, &w) in self.weights.iter().enumerate().filter(|(_, w)| **w > 0.0) {
                for (h, &t) in hits.iter_mut().zip(&targets[m * n..(m + 1) * n]) {
                    if t {
                        *h += w;
                    }
                }
            }
        }
        hits
    }
}

/// The land uses covering at least [`SHOWN`] of a cell, one bit per terrain class.
fn land_uses(fractions: &[f32; TERRAIN_CLASSES]) -> u16 {
    fractions.iter().enumerate().filter(|(_, f)| **f >= SHOWN).fold(0, |bits, (t, _)| bits | 1 << t)
}

impl SearchPolicy for PosteriorPolicy {
    fn name(&self) -> &str {
        "posterior"
    }

    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
        best_legal(&self.expected_hits(env), env, rng)
    }
}
