//! The networks both the actor and the learner run (burn 0.22, device chosen at run time).
//!
//! # Layout
//! - `tcpm`: the target-conditioned planning module (policy and value network) and the width
//!   of its per-cell input.
//! - `routed`: under travel cost, the training policy's draw of a first cell by the route it
//!   begins, as the actor draws it and the learner recomputes it.
//! - `block`: the transformer block it stacks (the worker's denoiser stacks it too).
//! - `device`: which burn device to run on.
//! - [`size_within`]: the range check every network's configured sizes go through.

pub mod block;
pub mod device;
pub mod routed;
pub mod tcpm;

/// `Ok` when the size `name = v` lies in `range`, else a message naming both: configured sizes
/// are checked before a layer is built from them, so a bad one is an error, not a panic.
pub fn size_within(name: &str, v: usize, range: std::ops::RangeInclusive<usize>) -> Result<(), String> {
    if range.contains(&v) { Ok(()) } else { Err(format!("{name} = {v} outside {}..={}", range.start(), range.end())) }
}
