//! Choosing queries with the TCPM, for a batch of episodes at once.
//!
//! Multi-target search (the paper's Algorithm 1): the policy runs once per target category
//! and the per-category distributions over cells are multiplied and renormalised over the
//! legal cells, so a cell likely for every category wins. With one category this is just the
//! policy's distribution.
//!
//! [`Mode::Presence`] ignores the policy: it queries the legal cell the presence head finds most
//! likely to hold a target (the sum over categories of its probabilities: expected hits; under
//! Manhattan cost the cell starting the route with the most, [`crate::route`]). With a network
//! trained by the presence loss alone that is the ladder's `greedy-cgm` rung.
//! [`decide_adaptive`] does the same with each episode's presence head refitted online
//! ([`super::adapt`]: test-time adaptation).
//!
//! Evaluation ([`Mode::Greedy`]) under Manhattan cost plans routes on the policy's distribution
//! the same way: a flight through four likely cells beats one to the likeliest. That holds for a
//! policy trained under the cost too (measured: its own likeliest cell finds about half as much),
//! so taking the likeliest cell is a choice to measure ([`Route::Never`]), not the default.
//! Training rollouts ([`Mode::Sample`]) under the cost draw the same way, with
//! [`PlannerInput::route_sharpness`] set: each start by the mass on the route it begins
//! ([`diffvas_common::nn::routed`]), the routes kept for the learner.

use burn::{
    prelude::*,
    tensor::activation::{log_softmax, sigmoid},
};
use rand::{Rng, RngCore};

use diffvas_common::{
    env::CostModel,
    msg::RoutedDraw,
    nn::{
        routed,
        tcpm::{Tcpm, TcpmOutput},
    },
    record::to_vec,
};

use super::adapt::AdaptiveHead;
use crate::route::{Travel, route_values, start_routes};

/// One episode's state, as the policy sees it.
#[derive(Clone, Debug)]
pub struct PlannerInput {
    /// Per world, then per target category: the `[cell][feature]` rows, flattened.
    pub rows: Vec<Vec<f32>>,
    /// The text embedding of each entry of `rows`.
    pub text: Vec<Vec<f32>>,
    /// Cells that may be queried now.
    pub legal: Vec<bool>,
    /// Possible worlds `rows` describes: 1, or with imagined planning each CGM sample taken as
    /// the true scene; the cells are ranked by the average over worlds.
    pub worlds: usize,
    /// Where the searcher is and what it may spend: the presence modes plan routes on it.
    pub travel: Travel,
    /// Whether [`Mode::Greedy`] routes the policy's distribution under travel cost or takes
    /// its likeliest cell.
    pub route: Route,
    /// Under travel cost, [`Mode::Sample`] draws each start by its route's mass raised to this
    /// (`[episodes] route_sharpness`); 0: from the distribution itself.
    pub route_sharpness: f32,
}

/// How to pick from the distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Draw from it (training rollouts).
    Sample,
    /// Take its most likely cell (evaluation); under Manhattan cost the cell starting the route
    /// with the most probability on it ([`crate::route`]).
    Greedy,
    /// Take the cell most likely to hold a target, by the presence head (`greedy-cgm`).
    Presence,
    /// The same by each episode's presence head refitted to its outcomes so far
    /// ([`decide_adaptive`]).
    Adaptive,
}

/// Whether [`Mode::Greedy`] plans a route on the policy's distribution under travel cost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Route {
    /// Plan a route on the distribution, query its first cell.
    #[default]
    Always,
    /// Query the distribution's likeliest cell.
    Never,
}

impl std::str::FromStr for Route {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "always" => Ok(Route::Always),
            "never" => Ok(Route::Never),
            _ => Err(format!("route {s:?} is not one of always, never")),
        }
    }
}

/// A chosen query.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The cell.
    pub action: usize,
    /// Log-probability of the cell under the (combined) distribution.
    pub log_prob: f32,
    /// Critic value (mean over the categories).
    pub value: f32,
    /// The routes a routed draw chose among ([`PlannerInput::route_sharpness`]).
    pub routed: Option<RoutedDraw>,
}

/// Decides every episode of `inputs` with one forward pass of `model`.
///
/// # Panics
/// If an input has no legal cell or its rows do not match the model, or `mode` is
/// [`Mode::Adaptive`], which needs [`decide_adaptive`] (bugs in the caller).
pub fn decide(
    model: &Tcpm,
    inputs: &[PlannerInput],
    mode: Mode,
    rng: &mut dyn RngCore,
    device: &Device,
) -> Vec<Decision> {
    assert!(mode != Mode::Adaptive, "adaptive search keeps per-episode heads: use decide_adaptive");
    if inputs.is_empty() {
        return Vec::new();
    }
    let n = inputs[0].legal.len();
    let out = forward(model, inputs, device);
    let presence = if mode == Mode::Presence { to_vec(sigmoid(out.presence)) } else { Vec::new() };
    let logp = to_vec(log_softmax(out.logits, 1));
    let values = to_vec(out.value);
    let mut row = 0;
    inputs
        .iter()
        .map(|input| {
            let k = input.rows.len();
            let combined = rank(&logp[row * n..(row + k) * n], input, false);
            let value = values[row..row + k].iter().sum::<f32>() / k as f32;
            let probabilities = || combined.iter().map(|v| v.exp()).collect::<Vec<f32>>();
            if mode == Mode::Sample && input.route_sharpness > 0.0 && input.travel.cost != CostModel::Uniform {
                let (draw, logp) = routed_draw(&probabilities(), input);
                let action = sample(&logp, rng);
                row += k;
                return Decision { action, log_prob: logp[action], value, routed: Some(draw) };
            }
            let action = match mode {
                Mode::Greedy if input.route == Route::Always => {
                    argmax(&route_values(&probabilities(), &input.legal, &input.travel))
                }
                Mode::Greedy => argmax(&combined),
                Mode::Sample => sample(&combined, rng),
                Mode::Presence => {
                    let hits = rank(&presence[row * n..(row + k) * n], input, true);
                    argmax(&route_values(&hits, &input.legal, &input.travel))
                }
                Mode::Adaptive => unreachable!("refused above"),
            };
            row += k;
            Decision { action, log_prob: combined[action], value, routed: None }
        })
        .collect()
}

/// Each start's route on the distribution `p` and the probability a rollout draws it with
/// ([`routed::log_probs`]).
fn routed_draw(p: &[f32], input: &PlannerInput) -> (RoutedDraw, Vec<f32>) {
    let routes = start_routes(p, &input.legal, &input.travel);
    let routes = routes.into_iter().map(|r| r.into_iter().map(|c| c as u16).collect()).collect();
    let draw = RoutedDraw { sharpness: input.route_sharpness, routes };
    let logp = routed::log_probs(p, &draw);
    (draw, logp)
}

/// Decides every episode of `inputs` by its own presence head (`heads[i]` for `inputs[i]`):
/// the legal cell with the most expected hits; each head remembers the chosen cell's
/// embeddings for the outcome to come ([`AdaptiveHead::observe`]).
///
/// # Panics
/// As [`decide`], or if there are fewer heads than inputs.
pub fn decide_adaptive(
    model: &Tcpm,
    inputs: &[PlannerInput],
    heads: &mut [&mut AdaptiveHead],
    device: &Device,
) -> Vec<Decision> {
    assert!(heads.len() >= inputs.len(), "one adaptive head per episode");
    if inputs.is_empty() {
        return Vec::new();
    }
    let n = inputs[0].legal.len();
    let out = forward(model, inputs, device);
    let d = out.trunk.dims()[2];
    let trunk = to_vec(out.trunk);
    let mut row = 0;
    inputs
        .iter()
        .zip(heads.iter_mut())
        .map(|(input, head)| {
            let k = input.rows.len();
            let embedding = |r: usize, c: usize| &trunk[((row + r) * n + c) * d..((row + r) * n + c + 1) * d];
            let presence: Vec<f32> = (0..k)
                .flat_map(|r| (0..n).map(move |c| (r, c)))
                .map(|(r, c)| head.probability(embedding(r, c)))
                .collect();
            let hits = expected_hits(&presence, n, &input.legal);
            let action = argmax(&route_values(&hits, &input.legal, &input.travel));
            head.chose((0..k).map(|r| embedding(r, action).to_vec()).collect());
            row += k;
            Decision { action, log_prob: 0.0, value: 0.0, routed: None }
        })
        .collect()
}

/// Per input, what `mode` ranks the cells by (0 where illegal): the (combined) policy's
/// probabilities, or the expected hits by the presence head ([`Mode::Presence`] and
/// [`Mode::Adaptive`], before adaptation). For pictures of an episode.
pub fn scores(model: &Tcpm, inputs: &[PlannerInput], mode: Mode, device: &Device) -> Vec<Vec<f32>> {
    if inputs.is_empty() {
        return Vec::new();
    }
    let n = inputs[0].legal.len();
    let out = forward(model, inputs, device);
    let by_presence = matches!(mode, Mode::Presence | Mode::Adaptive);
    let scores = if by_presence { to_vec(sigmoid(out.presence)) } else { to_vec(log_softmax(out.logits, 1)) };
    let mut row = 0;
    inputs
        .iter()
        .map(|input| {
            let k = input.rows.len();
            let ranked = rank(&scores[row * n..(row + k) * n], input, by_presence);
            row += k;
            ranked
                .iter()
                .map(|&v| match v {
                    v if v == f32::NEG_INFINITY => 0.0,
                    v if by_presence => v,
                    v => v.exp(),
                })
                .collect()
        })
        .collect()
}

/// One forward pass over every input's categories.
fn forward(model: &Tcpm, inputs: &[PlannerInput], device: &Device) -> TcpmOutput {
    let n = inputs[0].legal.len();
    let rows: Vec<f32> = inputs.iter().flat_map(|i| i.rows.iter().flatten().copied()).collect();
    let text: Vec<f32> = inputs.iter().flat_map(|i| i.text.iter().flatten().copied()).collect();
    let illegal: Vec<bool> =
        inputs.iter().flat_map(|i| std::iter::repeat_n(i.legal.iter().map(|l| !l), i.rows.len()).flatten()).collect();
    let b = illegal.len() / n;
    let f = rows.len() / (b * n);
    let td = text.len() / b;
    let x = Tensor::<3>::from_data(TensorData::new(rows, [b, n, f]), device);
    let t = Tensor::<2>::from_data(TensorData::new(text, [b, td]), device);
    let m = Tensor::<2, Bool>::from_data(TensorData::new(illegal, [b, n]), device);
    model.forward(x, t, m)
}

/// What one input's `worlds × k × n` scores rank its cells by: per world the combined policy's
/// log-probabilities ([`combine`]) or the expected hits ([`expected_hits`]), then their
/// average over worlds (of probabilities, for the policy); illegal cells get −∞.
fn rank(scores: &[f32], input: &PlannerInput, by_presence: bool) -> Vec<f32> {
    let (n, legal) = (input.legal.len(), &input.legal);
    let mut per_world = scores
        .chunks(scores.len() / input.worlds.max(1))
        .map(|w| if by_presence { expected_hits(w, n, legal) } else { combine(w, n, legal) });
    if input.worlds <= 1 {
        return per_world.next().expect("one world");
    }
    let mut mean = vec![0f32; n];
    for world in per_world {
        for (m, v) in mean.iter_mut().zip(world) {
            *m += if by_presence { v } else { v.exp() } / input.worlds as f32;
        }
    }
    (0..n)
        .map(|c| match legal[c] {
            false => f32::NEG_INFINITY,
            true if by_presence => mean[c],
            true => mean[c].ln(),
        })
        .collect()
}

/// Sum of per-category log-probabilities (`k × n`), renormalised over legal cells; illegal
/// cells get −∞.
fn combine(logp: &[f32], n: usize, legal: &[bool]) -> Vec<f32> {
    let mut sum: Vec<f32> =
        (0..n).map(|c| if legal[c] { logp.chunks(n).map(|row| row[c]).sum() } else { f32::NEG_INFINITY }).collect();
    let max = sum.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    assert!(max.is_finite(), "decide() needs at least one legal cell");
    let lse = max + sum.iter().map(|v| (v - max).exp()).sum::<f32>().ln();
    sum.iter_mut().for_each(|v| *v -= lse);
    sum
}

/// Per cell, the summed presence probability of the `k × n` rows; illegal cells get −∞.
fn expected_hits(presence: &[f32], n: usize, legal: &[bool]) -> Vec<f32> {
    (0..n).map(|c| if legal[c] { presence.chunks(n).map(|row| row[c]).sum() } else { f32::NEG_INFINITY }).collect()
}

fn argmax(logp: &[f32]) -> usize {
    (0..logp.len()).max_by(|&a, &b| logp[a].total_cmp(&logp[b]).then(b.cmp(&a))).expect("non-empty")
}

fn sample(logp: &[f32], rng: &mut dyn RngCore) -> usize {
    let u: f32 = rng.random();
    let mut acc = 0.0;
    let mut last = 0;
    for (c, v) in logp.iter().enumerate() {
        if v.is_finite() {
            acc += v.exp();
            last = c;
            if u < acc {
                return c;
            }
        }
    }
    last
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn product_of_two_categories_favours_the_cell_both_like() {
        // Category A likes cells 0 and 1, category B likes cells 1 and 2; cell 3 is illegal.
        let ln = |p: [f32; 4]| p.map(f32::ln);
        let logp: Vec<f32> = [ln([0.45, 0.45, 0.05, 0.05]), ln([0.05, 0.45, 0.45, 0.05])].concat();
        let c = combine(&logp, 4, &[true, true, true, false]);
        let p: Vec<f32> = c.iter().map(|v| v.exp()).collect();
        assert_eq!(argmax(&c), 1);
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(p[3], 0.0);
        // 0.45² / (0.45·0.05 + 0.45² + 0.05·0.45)
        assert!((p[1] - 0.2025 / 0.2475).abs() < 1e-5, "{}", p[1]);
    }

    #[test]
    fn presence_mode_takes_the_legal_cell_with_the_most_expected_hits() {
        // Two categories over three cells: cell 0 is best for the first alone, but illegal.
        let presence = [0.9, 0.5, 0.1, 0.0, 0.3, 0.6];
        let e = expected_hits(&presence, 3, &[false, true, true]);
        assert_eq!(e[0], f32::NEG_INFINITY);
        assert!((e[1] - 0.8).abs() < 1e-6 && (e[2] - 0.7).abs() < 1e-6);
        assert_eq!(argmax(&e), 1);
    }

    #[test]
    fn a_route_choice_reads_from_its_name() {
        assert_eq!(["always", "never"].map(|r| r.parse::<Route>().unwrap()), [Route::Always, Route::Never]);
        assert_eq!(Route::default(), Route::Always);
        assert!("sometimes".parse::<Route>().unwrap_err().contains("always, never"));
    }

    #[test]
    fn imagined_worlds_are_ranked_by_their_average_distribution() {
        let ln = |p: [f32; 4]| p.map(f32::ln);
        // World 1 is sure of cell 0; world 2 splits between 1 and 2; cell 3 is illegal.
        let scores: Vec<f32> = [ln([0.7, 0.2, 0.05, 0.05]), ln([0.05, 0.5, 0.4, 0.05])].concat();
        let input = PlannerInput {
            rows: vec![Vec::new(); 2],
            text: vec![Vec::new(); 2],
            legal: vec![true, true, true, false],
            worlds: 2,
            travel: Travel {
                grid: diffvas_common::GridSpec::new(2, 2),
                cost: diffvas_common::env::CostModel::Uniform,
                last: None,
                remaining: 1,
                queried: vec![false; 4],
            },
            route: Route::Always,
            route_sharpness: 0.0,
        };
        let p: Vec<f32> = rank(&scores, &input, false).iter().map(|v| v.exp()).collect();
        let (w1, w2) = ([0.7, 0.2, 0.05].map(|v| v / 0.95), [0.05, 0.5, 0.4].map(|v| v / 0.95));
        for c in 0..3 {
            assert!((p[c] - (w1[c] + w2[c]) / 2.0).abs() < 1e-5, "cell {c}: {p:?}");
        }
        assert_eq!(p[3], 0.0);
        // Each world puts its target elsewhere; on average the cell both find likely wins.
        let presence = [0.9, 0.6, 0.0, 0.5, 0.0, 0.6, 0.9, 0.9];
        let e = rank(&presence, &input, true);
        assert!((e[0] - 0.45).abs() < 1e-6 && (e[1] - 0.6).abs() < 1e-6 && (e[2] - 0.45).abs() < 1e-6, "{e:?}");
        assert_eq!((argmax(&e), e[3]), (1, f32::NEG_INFINITY));
    }

    #[test]
    fn a_routed_draw_favours_the_start_of_the_richest_route_over_the_likeliest_cell() {
        // A row of five cells, the searcher at cell 0 with 4 to spend: the 0.4 at the far end
        // begins a route of itself alone; cell 1 begins the flight through all four.
        let grid = diffvas_common::GridSpec::new(1, 5);
        let mut queried = vec![false; 5];
        queried[0] = true;
        let input = PlannerInput {
            rows: Vec::new(),
            text: Vec::new(),
            legal: vec![false, true, true, true, true],
            worlds: 1,
            travel: Travel { grid, cost: CostModel::Manhattan, last: Some(0), remaining: 4, queried },
            route: Route::Always,
            route_sharpness: 4.0,
        };
        let (draw, logp) = routed_draw(&[0.0, 0.2, 0.2, 0.2, 0.4], &input);
        assert_eq!(draw.routes, vec![vec![], vec![1, 2, 3, 4], vec![2, 3, 4], vec![3, 4], vec![4]]);
        let weights = [0.0f32, 1.0, 0.8, 0.6, 0.4].map(|v| v.powi(4));
        let total: f32 = weights.iter().sum();
        for c in 1..5 {
            assert!((logp[c].exp() - weights[c] / total).abs() < 1e-5, "cell {c}: {logp:?}");
        }
        assert_eq!(logp[0], f32::NEG_INFINITY);
    }

    #[test]
    fn sampling_follows_the_distribution_and_skips_illegal_cells() {
        let logp = [0.7f32.ln(), f32::NEG_INFINITY, 0.3f32.ln()];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut counts = [0usize; 3];
        for _ in 0..10_000 {
            counts[sample(&logp, &mut rng)] += 1;
        }
        assert_eq!(counts[1], 0);
        assert!((counts[0] as f64 / 10_000.0 - 0.7).abs() < 0.02, "{counts:?}");
    }
}
