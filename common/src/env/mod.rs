//! TC-POVAS: target-conditioned, partially observable visual active search.
//!
//! A searcher has a budget B over the N cells of a [`GriddedScene`]. It sees nothing at first;
//! each query reveals that cell's patch and, for each target category in the episode's target
//! set Z, whether the cell holds one (+1 hit / −1 miss). The reward of a query is the number of
//! categories of Z for which the queried cell is a *true* target cell — with one target, the
//! number of new target cells found; summed over an episode, that is ANT's per-episode count.
//!
//! Rules:
//! - a query may go to any cell not yet queried whose cost fits the remaining budget
//!   ([`CostModel`]); anything else is refused with a [`QueryError`] and changes nothing;
//! - the episode ends when no legal query is left (budget spent, or every cell too far/queried);
//! - [`EnvOptions::detector_noise`] flips reported outcomes (false negatives/positives); rewards
//!   still count true targets, so ANT measures what was really found;
//! - [`EnvOptions::reveal_path`] also reveals the patches of cells flown over between two queries
//!   (rows first, then columns); they stay queryable and their labels stay hidden.
//!
//! # Layout
//! - `cost`: the uniform and Manhattan cost models.
//! - `episode`: [`SearchEnv`], its observation and step results.

mod cost;
mod episode;

pub use cost::CostModel;
pub use episode::{DetectorNoise, EnvOptions, Observation, QueryError, SearchEnv, Step};

#[cfg(test)]
mod tests;
