//! Search policies: the trait every searcher implements, and the baselines.
//!
//! | policy | reads | role |
//! |---|---|---|
//! | `random` | legal cells | lower reference |
//! | `prior` | per-category cell frequencies of the train split | position prior |
//! | `terrain` | the scene's terrain map (not its objects) + train-split terrain rates | shows the world has searchable structure |
//! | `oracle` | the scene's labels | upper bound: ANT = min(B, #targets) under uniform cost |
//! | `posterior` | the land uses of revealed cells + outcomes, weighed against a bank of generated scenes | the exact belief, searched greedily: what a perfect CGM would let `greedy-cgm` do |
//! | `lookahead` | the same belief | searched one query ahead (under Manhattan cost: one query, then the best route): what valuing a reply's information adds to it |
//!
//! Score-based baselines query the legal cell with the highest score (ties broken at random;
//! under Manhattan cost the cell starting the best route on the scores, [`crate::route`]); with
//! several targets, a cell's score is the sum over categories (expected hits).

mod lookahead;
mod oracle;
mod posterior;
mod prior;
mod random;
mod terrain;

use std::{fmt, str::FromStr};

use rand::{RngCore, seq::IndexedRandom};

pub use lookahead::LookaheadPolicy;
pub use oracle::OraclePolicy;
pub use posterior::PosteriorPolicy;
pub use prior::PriorPolicy;
pub use random::RandomPolicy;
pub use terrain::TerrainPolicy;

use crate::route::{Travel, route_values};
use diffvas_common::{category::Category, env::SearchEnv, scene::GriddedScene, world::World};

/// A searcher: picks the next cell to query.
pub trait SearchPolicy {
    /// Name for tables and logs.
    fn name(&self) -> &str;

    /// The next cell to query. Called only while `env` has a legal query; must return one.
    fn choose(&mut self, env: &SearchEnv, rng: &mut dyn RngCore) -> usize;
}

/// The baselines, by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Baseline {
    /// [`RandomPolicy`].
    Random,
    /// [`PriorPolicy`].
    Prior,
    /// [`TerrainPolicy`].
    Terrain,
    /// [`OraclePolicy`].
    Oracle,
    /// [`PosteriorPolicy`]: asked for by name only (it generates its bank first).
    Posterior,
    /// [`LookaheadPolicy`]: asked for by name only, like `posterior`.
    Lookahead,
}

/// Scenes holding the target that the `posterior` baseline banks.
pub const POSTERIOR_BANK: u64 = 50_000;

impl Baseline {
    /// The baselines of the ladder (`--policy all`), weakest first.
    pub const ALL: [Baseline; 4] = [Baseline::Random, Baseline::Prior, Baseline::Terrain, Baseline::Oracle];

    /// Every baseline, by name.
    const NAMED: [Baseline; 6] = [
        Baseline::Random,
        Baseline::Prior,
        Baseline::Terrain,
        Baseline::Oracle,
        Baseline::Posterior,
        Baseline::Lookahead,
    ];

    /// Whether the baseline is fitted on the train split.
    pub fn needs_fit(self) -> bool {
        matches!(self, Baseline::Prior | Baseline::Terrain)
    }

    /// The policy for `targets`: `prior` and `terrain` fitted on `fit` (the train split),
    /// `posterior` and `lookahead` on [`POSTERIOR_BANK`] scenes of `world`'s train stream (world
    /// scenes only).
    pub fn policy(
        self,
        fit: &[GriddedScene],
        world: Option<&World>,
        targets: &[Category],
    ) -> Result<Box<dyn SearchPolicy>, String> {
        let bank = || {
            let world =
                world.ok_or(format!("the {self} baseline draws scenes from the embedded world; not with real data"))?;
            Ok::<_, String>(PosteriorPolicy::from_world(world, POSTERIOR_BANK, targets))
        };
        Ok(match self {
            Baseline::Random => Box::new(RandomPolicy),
            Baseline::Prior => Box::new(PriorPolicy::fit(fit, targets)),
            Baseline::Terrain => Box::new(TerrainPolicy::fit(fit, targets)),
            Baseline::Oracle => Box::new(OraclePolicy),
            Baseline::Posterior => Box::new(bank()?),
            Baseline::Lookahead => Box::new(LookaheadPolicy::new(bank()?)),
        })
    }
}

impl fmt::Display for Baseline {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Baseline::Random => "random",
            Baseline::Prior => "prior",
            Baseline::Terrain => "terrain",
            Baseline::Oracle => "oracle",
            Baseline::Posterior => "posterior",
            Baseline::Lookahead => "lookahead",
        })
    }
}

impl FromStr for Baseline {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Baseline::NAMED
            .into_iter()
            .find(|b| b.to_string() == s)
            .ok_or_else(|| format!("policy {s:?} is not one of random, prior, terrain, oracle, posterior, lookahead"))
    }
}

/// The legal cell with the highest score (under Manhattan cost: starting the best route,
/// [`route_values`]), ties broken uniformly at random.
pub(crate) fn best_legal(scores: &[f32], env: &SearchEnv, rng: &mut dyn RngCore) -> usize {
    let legal = env.legal();
    best_of(&route_values(scores, &legal, &Travel::of(&env.observation())), &legal, rng)
}

/// The `legal` cell with the highest of `scores`, ties broken uniformly at random.
fn best_of(scores: &[f32], legal: &[bool], rng: &mut dyn RngCore) -> usize {
    let best = scores.iter().zip(legal).filter(|(_, l)| **l).map(|(s, _)| *s).fold(f32::NEG_INFINITY, f32::max);
    let ties: Vec<usize> = (0..scores.len()).filter(|&c| legal[c] && scores[c] >= best - 1e-6).collect();
    *ties.choose(rng).expect("best_legal needs a legal cell")
}

#[cfg(test)]
mod tests;
