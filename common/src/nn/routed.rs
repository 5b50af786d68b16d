//! The training policy under travel cost: a first cell drawn by the route it begins.
//!
//! Under Manhattan cost evaluation queries the first cell of the best route planned on the
//! network's distribution p (`actor::route`). A rollout drawing its cell from p itself trains a
//! searcher that evaluation never runs (measured: PPO then learns the cost for its own draw and
//! leaves the routed choice level, `docs/planner.md`). So under the cost a rollout draws start c
//! with probability ∝ V(c)^β, where V(c) = Σ_{j ∈ R(c)} p(j) is the mass on the route R(c) the
//! actor planned from c on p and β the sharpness: its likeliest start is the one evaluation
//! takes. The actor records the routes ([`RoutedDraw`]) and the learner recomputes the
//! probabilities from its new p on them, so PPO's ratio and gradient are those of the searcher
//! that ran. With one-cell routes and β = 1 this is p itself.

use burn::{prelude::*, tensor::activation::log_softmax};

use super::tcpm::MASKED_LOGIT;
use crate::msg::RoutedDraw;

/// The most sharpness a draw may have: past it the draw is the best start alone, and a
/// mass ratio raised to it leaves f32.
pub const MAX_SHARPNESS: f32 = 64.0;

/// Route masses below this are taken as this (a legal cell's own p is never 0, but may
/// underflow).
const LEAST_MASS: f32 = 1e-30;

/// Per cell, the log-probability that `draw` gives it on the distribution `p` (−∞ where the
/// cell has no route: illegal).
pub fn log_probs(p: &[f32], draw: &RoutedDraw) -> Vec<f32> {
    let logits: Vec<f32> = draw
        .routes
        .iter()
        .map(|route| match route.is_empty() {
            true => f32::NEG_INFINITY,
            false => draw.sharpness * route.iter().map(|&j| p[j as usize]).sum::<f32>().max(LEAST_MASS).ln(),
        })
        .collect();
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let lse = max + logits.iter().map(|l| (l - max).exp()).sum::<f32>().ln();
    logits.iter().map(|l| l - lse).collect()
}

/// One step's `n × n` route matrix, row c 1 at the cells start c's route takes; without a
/// routed draw the identity (each cell its own route).
pub fn cover(draw: Option<&RoutedDraw>, n: usize) -> Vec<f32> {
    let mut m = vec![0f32; n * n];
    match draw {
        Some(draw) => {
            for (c, route) in draw.routes.iter().enumerate() {
                route.iter().for_each(|&j| m[c * n + j as usize] = 1.0);
            }
        }
        None => (0..n).for_each(|c| m[c * n + c] = 1.0),
    }
    m
}

/// [`log_probs`] for a batch of `m` steps, differentiably in `log_p` (`[m, n]`, the network's
/// log-probabilities): `cover` `[m, n, n]` from [`cover`], `sharpness` `[m, n]` (each step's
/// β in every column; 1 for a step drawn from p), `illegal` `[m, n]`.
pub fn log_probs_batch(
    log_p: Tensor<2>,
    cover: Tensor<3>,
    sharpness: Tensor<2>,
    illegal: Tensor<2, Bool>,
) -> Tensor<2> {
    let [m, n] = log_p.dims();
    let mass = cover.matmul(log_p.exp().reshape([m, n, 1])).reshape([m, n]);
    log_softmax((mass.clamp_min(LEAST_MASS).log() * sharpness).mask_fill(illegal, MASKED_LOGIT), 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{nn::device, record::to_vec};

    fn draw() -> RoutedDraw {
        // Cell 1 is illegal; cell 0's route takes 2 and 3, cell 2's takes 3, cell 3 stays.
        RoutedDraw { sharpness: 2.0, routes: vec![vec![0, 2, 3], vec![], vec![2, 3], vec![3]] }
    }

    #[test]
    fn a_start_is_drawn_by_the_mass_of_its_route_raised_to_the_sharpness() {
        let p = [0.1, 0.0, 0.3, 0.4];
        let lp = log_probs(&p, &draw());
        let weights = [0.8f32 * 0.8, 0.0, 0.7 * 0.7, 0.4 * 0.4];
        let total: f32 = weights.iter().sum();
        for c in [0, 2, 3] {
            assert!((lp[c].exp() - weights[c] / total).abs() < 1e-6, "cell {c}: {lp:?}");
        }
        assert_eq!(lp[1], f32::NEG_INFINITY);
    }

    #[test]
    fn one_cell_routes_at_sharpness_one_are_the_distribution_itself() {
        let p = [0.1, 0.2, 0.3, 0.4];
        let own = RoutedDraw { sharpness: 1.0, routes: (0..4).map(|c| vec![c]).collect() };
        let lp = log_probs(&p, &own);
        assert!(lp.iter().zip(p).all(|(l, p)| (l.exp() - p).abs() < 1e-6), "{lp:?}");
        assert_eq!(cover(Some(&own), 4), cover(None, 4));
    }

    #[test]
    fn the_batch_form_gives_what_the_actor_drew_by() {
        let d = device::cpu();
        let p = [0.1f32, 0.2, 0.3, 0.4];
        let log_p = Tensor::<2>::from_data(TensorData::new(p.map(f32::ln).to_vec(), [1, 4]), &d);
        let cover_t = Tensor::<3>::from_data(TensorData::new(cover(Some(&draw()), 4), [1, 4, 4]), &d);
        let sharpness = Tensor::<2>::from_data(TensorData::new(vec![2.0f32; 4], [1, 4]), &d);
        let illegal = Tensor::<2, Bool>::from_data(TensorData::new(vec![false, true, false, false], [1, 4]), &d);
        let batch = to_vec(log_probs_batch(log_p, cover_t, sharpness, illegal));
        let own = log_probs(&p, &draw());
        for c in [0, 2, 3] {
            assert!((batch[c] - own[c]).abs() < 1e-5, "cell {c}: {batch:?} vs {own:?}");
        }
        assert!(batch[1].exp() < 1e-30);
    }
}
