//! Checks of decoded messages against what the receiver expects. A decoded message is only
//! well formed; these say whether it *fits*: shapes, finite numbers, legal actions, versions
//! inside a window of what the receiver knows. Each check takes the message and gives it back
//! as a [`Validated`] one, or a [`Refusal`] naming what did not match, which the receiver logs,
//! counts and survives.
//!
//! Only this module makes a [`Validated`]: the code that uses a message takes a `Validated<M>`,
//! and the endpoints hand out nothing else, so an unchecked message cannot reach it.
//!
//! ```compile_fail,E0423
//! use diffvas_common::msg::{Evaluation, validate::Validated};
//! fn record(e: Validated<Evaluation>) -> u64 { e.version }
//! let e = Evaluation {
//!     evaluator: "evaluator-0".into(),
//!     version: 3,
//!     episodes: 100,
//!     budget: 5,
//!     episodes_per_category: 10,
//!     categories: vec!["ship".into()],
//!     ant: vec![1.0],
//!     ant_ci95: vec![0.1],
//! };
//! record(Validated(e)); // error: the field is private to `validate`
//! ```

use std::ops::RangeInclusive;

use super::{Evaluation, PolicyWeights, ReconRequest, Reconstruction, RoutedDraw, Trajectory};
use crate::{grid::GridSpec, nn::routed::MAX_SHARPNESS};

/// Furthest a policy version may jump past the newest one a receiver knows (or past 0 when it
/// knows none): a learner makes one version per update, so a bigger jump is not a learner's.
pub const MAX_VERSION_JUMP: u64 = 1_000_000;

/// Largest absolute reward a step may carry (R^AS counts categories, R^LU and R^GR are ≤ 1).
const MAX_REWARD: f32 = 1e3;

/// Why a well-formed message was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {why}")]
pub struct Refusal {
    /// The message type.
    pub what: &'static str,
    /// What did not match.
    pub why: String,
}

fn refuse(what: &'static str, why: impl Into<String>) -> Refusal {
    Refusal { what, why: why.into() }
}

/// A message that passed the check of what its receiver expects.
#[derive(Clone, Debug, PartialEq)]
pub struct Validated<M>(M);

impl<M> Validated<M> {
    /// The message, for a receiver that takes it apart.
    pub fn into_inner(self) -> M {
        self.0
    }

    /// `Ok(m)` as validated, or the refusal.
    fn of(m: M, checked: Result<(), Refusal>) -> Result<Self, Refusal> {
        checked.map(|()| Validated(m))
    }
}

impl<M> std::ops::Deref for Validated<M> {
    type Target = M;

    fn deref(&self) -> &M {
        &self.0
    }
}

/// Largest magnitude a network input, embedding, latent or value estimate may have: all are
/// normalised or small counts, so anything bigger is an attack or a bug, and finite but huge
/// inputs would still turn a PPO update into NaN.
pub const MAX_MAGNITUDE: f32 = 1e3;

/// Finite and within ±[`MAX_MAGNITUDE`].
fn plausible(xs: &[f32]) -> bool {
    xs.iter().all(|v| v.is_finite() && v.abs() <= MAX_MAGNITUDE)
}

/// What a diffusion worker serves: its grid, patch size and latent width, and whether it
/// reconstructs unobserved cells at all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReconShape {
    /// The grid its CGM models.
    pub grid: GridSpec,
    /// Pixels per cell side.
    pub cell_px: usize,
    /// Latent width.
    pub latent_dim: usize,
    /// Only requests that observe every cell: a CGM with no trained denoiser (an autoencoder
    /// only) encodes what it is shown and imagines nothing.
    pub every_cell: bool,
}

/// Most diffusion samples one request may ask for.
pub const MAX_SAMPLES: u8 = 64;

/// A reconstruction request against the worker's model.
pub fn recon_request(r: ReconRequest, shape: &ReconShape) -> Result<Validated<ReconRequest>, Refusal> {
    let checked = check_recon_request(&r, shape);
    Validated::of(r, checked)
}

fn check_recon_request(r: &ReconRequest, shape: &ReconShape) -> Result<(), Refusal> {
    let what = "ReconRequest";
    let n = shape.grid.cells();
    let patch_bytes = shape.cell_px * shape.cell_px * 3;
    if r.grid != shape.grid {
        return Err(refuse(what, format!("grid {} but this worker's CGM models {}", r.grid, shape.grid)));
    }
    if r.cell_px as usize != shape.cell_px {
        return Err(refuse(what, format!("cell_px {} but this worker's CGM uses {}", r.cell_px, shape.cell_px)));
    }
    if r.latent_dim as usize != shape.latent_dim {
        return Err(refuse(
            what,
            format!("latent width {} asked for, this worker's CGM has {}", r.latent_dim, shape.latent_dim),
        ));
    }
    if !(1..=MAX_SAMPLES).contains(&r.samples) {
        return Err(refuse(what, format!("samples {} outside 1..={MAX_SAMPLES}", r.samples)));
    }
    let mut seen = vec![false; n];
    for o in &r.observed {
        let c = o.cell as usize;
        if c >= n {
            return Err(refuse(what, format!("observed cell {c} outside the {} grid", r.grid)));
        }
        if std::mem::replace(&mut seen[c], true) {
            return Err(refuse(what, format!("cell {c} observed twice")));
        }
        if o.rgb.len() != patch_bytes {
            return Err(refuse(what, format!("cell {c}: patch of {} bytes, expected {patch_bytes}", o.rgb.len())));
        }
    }
    if shape.every_cell && r.observed.len() < n {
        return Err(refuse(
            what,
            format!(
                "{} of {n} cells observed, but this worker's CGM is an autoencoder only (no denoiser trained): it \
                 answers only requests that observe every cell",
                r.observed.len()
            ),
        ));
    }
    Ok(())
}

/// A reconstruction against the request it answers.
pub fn reconstruction(req: &ReconRequest, rec: Reconstruction) -> Result<Validated<Reconstruction>, Refusal> {
    let checked = check_reconstruction(req, &rec);
    Validated::of(rec, checked)
}

fn check_reconstruction(req: &ReconRequest, rec: &Reconstruction) -> Result<(), Refusal> {
    let what = "Reconstruction";
    let (n, d) = (req.grid.cells(), req.latent_dim as usize);
    if rec.latent_dim != req.latent_dim {
        return Err(refuse(what, format!("latent width {}, the request expects {d}", rec.latent_dim)));
    }
    if rec.latents.len() != n * d || rec.uncertainty.len() != n {
        return Err(refuse(
            what,
            format!(
                "{} latents and {} uncertainties for a {} grid of width {d} (expected {} and {n})",
                rec.latents.len(),
                rec.uncertainty.len(),
                req.grid,
                n * d
            ),
        ));
    }
    if !plausible(&rec.latents) || !plausible(&rec.uncertainty) || rec.uncertainty.iter().any(|u| *u < 0.0) {
        return Err(refuse(what, "non-finite or absurd latents or uncertainties"));
    }
    // A CGM's latents are whitened codes of patches: a grid of exact zeros is no model's
    // reconstruction but a worker that answers without reconstructing.
    if rec.latents.iter().all(|v| *v == 0.0) {
        return Err(refuse(what, "every latent 0: not a reconstruction"));
    }
    let sample_floats = if req.return_samples { req.samples as usize * n * d } else { 0 };
    if rec.samples.len() != sample_floats {
        return Err(refuse(what, format!("{} sample latents, expected {sample_floats}", rec.samples.len())));
    }
    if !plausible(&rec.samples) {
        return Err(refuse(what, "non-finite or absurd sample latents"));
    }
    let image_bytes = n * (req.cell_px as usize).pow(2) * 3;
    match (&rec.rgb, req.decode) {
        (None, false) => Ok(()),
        (Some(rgb), true) if rgb.len() == image_bytes => Ok(()),
        (Some(rgb), true) => Err(refuse(what, format!("image of {} bytes, expected {image_bytes}", rgb.len()))),
        (None, true) => Err(refuse(what, "no image although one was asked for")),
        (Some(_), false) => Err(refuse(what, "an image nobody asked for")),
    }
}

/// The shapes a learner trains on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrajectoryShape {
    /// Cells per scene.
    pub cells: usize,
    /// Input features per cell.
    pub features: usize,
    /// Width of the (single) target's text embedding.
    pub text_dim: usize,
}

/// What a learner expects of a trajectory: its network's shapes, the versions it has
/// published, and the actor whose key it came on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrajectoryExpected<'a> {
    /// The learner's network.
    pub shape: TrajectoryShape,
    /// The versions it has published.
    pub published: RangeInclusive<u64>,
    /// The id on the key it came on.
    pub sender: &'a str,
}

/// A trajectory against what the learner expects.
pub fn trajectory(t: Trajectory, expected: &TrajectoryExpected) -> Result<Validated<Trajectory>, Refusal> {
    let checked = check_trajectory(&t, expected);
    Validated::of(t, checked)
}

fn check_trajectory(t: &Trajectory, expected: &TrajectoryExpected) -> Result<(), Refusal> {
    let what = "Trajectory";
    let (shape, published) = (&expected.shape, &expected.published);
    if t.actor != expected.sender {
        return Err(refuse(what, format!("claims to be from {} on {}'s key", t.actor, expected.sender)));
    }
    if !published.contains(&t.policy_version) {
        return Err(refuse(
            what,
            format!("policy version {} was never published (known {published:?})", t.policy_version),
        ));
    }
    if t.steps.is_empty() {
        return Err(refuse(what, "no steps"));
    }
    let most = (t.budget as usize).min(shape.cells);
    if t.steps.len() > most {
        return Err(refuse(
            what,
            format!("{} steps, budget {} and {} cells allow {most}", t.steps.len(), t.budget, shape.cells),
        ));
    }
    if t.targets.len() != 1 || t.target_embedding.len() != shape.text_dim || !plausible(&t.target_embedding) {
        return Err(refuse(
            what,
            format!(
                "{} targets with a {}-wide embedding; training takes one target of width {}, finite and small",
                t.targets.len(),
                t.target_embedding.len(),
                shape.text_dim
            ),
        ));
    }
    if t.found as usize > t.steps.len() {
        return Err(refuse(what, format!("{} hits in {} steps", t.found, t.steps.len())));
    }
    if t.target_cells.len() != shape.cells {
        return Err(refuse(what, format!("{} target-cell flags for {} cells", t.target_cells.len(), shape.cells)));
    }
    let mut queried = vec![false; shape.cells];
    let last = t.steps.len() - 1;
    for (i, s) in t.steps.iter().enumerate() {
        let at = |why: String| refuse(what, format!("step {i}: {why}"));
        if s.inputs.len() != shape.cells * shape.features || s.legal.len() != shape.cells {
            return Err(at(format!(
                "{} inputs and {} legal flags, expected {} and {}",
                s.inputs.len(),
                s.legal.len(),
                shape.cells * shape.features,
                shape.cells
            )));
        }
        let a = s.action as usize;
        if a >= shape.cells || !s.legal[a] || std::mem::replace(&mut queried[a], true) {
            return Err(at(format!("action {a} is not a legal, new cell")));
        }
        if !(s.log_prob.is_finite() && s.log_prob <= 1e-4) {
            return Err(at(format!("log-probability {} is not one of a probability", s.log_prob)));
        }
        if !(plausible(&[s.value]) && s.reward.is_finite() && s.reward.abs() <= MAX_REWARD && plausible(&s.inputs)) {
            return Err(at(format!("non-finite or absurd numbers (reward {}, value {})", s.reward, s.value)));
        }
        if let Some(draw) = &s.routed {
            check_routes(draw, &s.legal, t.budget).map_err(at)?;
        }
        if s.done != (i == last) {
            return Err(at("only the last step may end the episode, and it must".into()));
        }
    }
    Ok(())
}

/// A routed draw fits its step: a sharpness in (0, [`MAX_SHARPNESS`]], one route per cell,
/// a route exactly where the cell was legal, each beginning at its cell, no cell twice and no
/// longer than the budget.
fn check_routes(draw: &RoutedDraw, legal: &[bool], budget: u32) -> Result<(), String> {
    if !(draw.sharpness > 0.0 && draw.sharpness <= MAX_SHARPNESS) {
        return Err(format!("route sharpness {} is outside (0, {MAX_SHARPNESS}]", draw.sharpness));
    }
    if draw.routes.len() != legal.len() {
        return Err(format!("{} routes for {} cells", draw.routes.len(), legal.len()));
    }
    for (c, route) in draw.routes.iter().enumerate() {
        let mut seen = vec![false; legal.len()];
        let fits = route.is_empty() != legal[c]
            && route.first().is_none_or(|&s| s as usize == c)
            && route.len() <= budget as usize
            && route.iter().all(|&j| (j as usize) < legal.len() && !std::mem::replace(&mut seen[j as usize], true));
        if !fits {
            return Err(format!("the route from cell {c} ({route:?}) is not one of a legal start within the budget"));
        }
    }
    Ok(())
}

/// Weights against the newest version the receiver holds (`None`: none yet); their network is
/// checked against the receiver's when it is built ([`PolicyWeights::to_model`]).
pub fn weights(w: PolicyWeights, newest: Option<u64>) -> Result<Validated<PolicyWeights>, Refusal> {
    let checked = check_weights_version(w.version, newest);
    Validated::of(w, checked)
}

fn check_weights_version(version: u64, newest: Option<u64>) -> Result<(), Refusal> {
    let base = newest.unwrap_or(0);
    if version > base.saturating_add(MAX_VERSION_JUMP) {
        return Err(refuse("PolicyWeights", format!("version {version} is far beyond {base}, the newest known")));
    }
    Ok(())
}

/// An evaluation against the learner's published versions.
pub fn evaluation(e: Evaluation, published: RangeInclusive<u64>) -> Result<Validated<Evaluation>, Refusal> {
    let checked = check_evaluation(&e, &published);
    Validated::of(e, checked)
}

fn check_evaluation(e: &Evaluation, published: &RangeInclusive<u64>) -> Result<(), Refusal> {
    let what = "Evaluation";
    if !published.contains(&e.version) {
        return Err(refuse(what, format!("version {} was never published (known {published:?})", e.version)));
    }
    let n = e.categories.len();
    if n == 0 || e.ant.len() != n || e.ant_ci95.len() != n {
        return Err(refuse(what, format!("{n} categories, {} ANTs, {} intervals", e.ant.len(), e.ant_ci95.len())));
    }
    let most = f64::from(e.budget);
    if !e.ant.iter().all(|a| a.is_finite() && (0.0..=most).contains(a)) {
        return Err(refuse(what, format!("ANT {:?} outside 0..={most}", e.ant)));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
