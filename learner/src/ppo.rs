//! PPO on finished trajectories (CleanRL's `ppo.py` loss, per-episode GAE).
//!
//! The ratio uses the behaviour log-probabilities the actor recorded, so data from a slightly
//! older policy is corrected for; data older than `max_policy_lag` versions is dropped before
//! it gets here.
//!
//! Two departures from CleanRL, both for a multi-category task: advantages are normalised per
//! target category (one normalisation across categories lets the rarely-hit ones drown in the
//! scale of the often-hit ones), and an auxiliary loss trains the presence head to tell which
//! cells hold the target (free supervision: training episodes know their scene).
//!
//! Under travel cost a step may have been drawn by the routes its starts begin
//! ([`diffvas_common::nn::routed`]): its probabilities are then recomputed on the recorded
//! routes, so the ratio, the gradient and the entropy bonus are those of the draw that ran.

use burn::{
    optim::{AdamConfig, GradientsParams, ModuleOptimizer, grad_clipping::GradientClippingConfig},
    prelude::*,
    tensor::{
        Bytes,
        activation::{log_sigmoid, log_softmax},
    },
};
use diffvas_common::{
    config::PpoConfig,
    msg::{RoutedDraw, Trajectory, validate::TrajectoryShape},
    nn::{routed, tcpm::Tcpm},
    record::{first_non_finite, to_vec},
};
use rand::{SeedableRng, seq::SliceRandom};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Steps of a batch, flattened for the network.
#[derive(Default)]
pub struct Batch {
    /// `[step][cell][feature]`.
    inputs: Vec<f32>,
    /// `[step][text_dim]`.
    text: Vec<f32>,
    /// `[step][cell]`, true where illegal.
    illegal: Vec<bool>,
    /// `[step][cell]`, 1 at the chosen cell.
    action: Vec<f32>,
    old_log_prob: Vec<f32>,
    advantage: Vec<f32>,
    returns: Vec<f32>,
    /// `[step][cell]`, 1 where the cell holds the target.
    presence: Vec<f32>,
    /// Per step, the routes it was drawn by, if it was.
    routed: Vec<Option<RoutedDraw>>,
    /// Per step, the index of its target category in `categories`.
    category: Vec<usize>,
    categories: Vec<String>,
    /// Steps held.
    pub len: usize,
}

impl Batch {
    /// Appends one episode, computing its advantages (GAE) and returns.
    pub fn push(&mut self, t: &Trajectory, gamma: f32, lambda: f32) {
        let mut adv = vec![0f32; t.steps.len()];
        let mut next_value = 0.0;
        let mut next_adv = 0.0;
        for (i, s) in t.steps.iter().enumerate().rev() {
            let alive = if s.done { 0.0 } else { 1.0 };
            let delta = s.reward + gamma * next_value * alive - s.value;
            next_adv = delta + gamma * lambda * alive * next_adv;
            adv[i] = next_adv;
            next_value = s.value;
        }
        let category = match self.categories.iter().position(|c| *c == t.targets[0]) {
            Some(k) => k,
            None => {
                self.categories.push(t.targets[0].clone());
                self.categories.len() - 1
            }
        };
        for (s, a) in t.steps.iter().zip(adv) {
            let n = s.legal.len();
            self.presence.extend(t.target_cells.iter().map(|&h| f32::from(u8::from(h))));
            self.category.push(category);
            self.inputs.extend_from_slice(&s.inputs);
            self.text.extend_from_slice(&t.target_embedding);
            self.illegal.extend(s.legal.iter().map(|l| !l));
            self.action.extend((0..n).map(|c| if c == s.action as usize { 1.0 } else { 0.0 }));
            self.old_log_prob.push(s.log_prob);
            self.routed.push(s.routed.clone());
            self.advantage.push(a);
            self.returns.push(a + s.value);
            self.len += 1;
        }
    }
}

impl Batch {
    /// Per step of `idx`, the log-probabilities of the draw that chose its cell, from the
    /// network's `log_p`: a routed step's on its recorded routes, any other's `log_p` itself
    /// (each cell its own route, sharpness 1).
    fn routed_log_probs(&self, idx: &[usize], log_p: Tensor<2>, illegal: Tensor<2, Bool>, dev: &Device) -> Tensor<2> {
        let [m, n] = log_p.dims();
        let cover: Vec<f32> = idx.iter().flat_map(|&i| routed::cover(self.routed[i].as_ref(), n)).collect();
        let sharpness: Vec<f32> = idx
            .iter()
            .flat_map(|&i| std::iter::repeat_n(self.routed[i].as_ref().map_or(1.0, |d| d.sharpness), n))
            .collect();
        let cover = Tensor::<3>::from_data(TensorData::new(cover, [m, n, n]), dev);
        let sharpness = Tensor::<2>::from_data(TensorData::new(sharpness, [m, n]), dev);
        routed::log_probs_batch(log_p, cover, sharpness, illegal)
    }
}

impl Batch {
    /// Advantages normalised to zero mean and unit spread within each target category.
    fn normalised_advantages(&self) -> Vec<f32> {
        let k = self.categories.len();
        let (mut sum, mut sq, mut count) = (vec![0f64; k], vec![0f64; k], vec![0f64; k]);
        for (&a, &c) in self.advantage.iter().zip(&self.category) {
            sum[c] += f64::from(a);
            sq[c] += f64::from(a) * f64::from(a);
            count[c] += 1.0;
        }
        let mean: Vec<f64> = (0..k).map(|c| sum[c] / count[c].max(1.0)).collect();
        let std: Vec<f64> = (0..k).map(|c| (sq[c] / count[c].max(1.0) - mean[c] * mean[c]).max(0.0).sqrt()).collect();
        self.advantage
            .iter()
            .zip(&self.category)
            .map(|(&a, &c)| ((f64::from(a) - mean[c]) / (std[c] + 1e-8)) as f32)
            .collect()
    }
}

impl Batch {
    /// How much of the returns' variance the recorded values explain (CleanRL's
    /// `losses/explained_variance`): 1 for a perfect critic, 0 for one no better than the mean
    /// return, below 0 for worse; 0 when the returns do not vary.
    pub fn explained_variance(&self) -> f64 {
        let var = |v: &mut dyn Iterator<Item = f64>| {
            let v: Vec<f64> = v.collect();
            let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
            v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len().max(1) as f64
        };
        let returns = var(&mut self.returns.iter().map(|&r| f64::from(r)));
        // Returns minus values is the advantage.
        let residual = var(&mut self.advantage.iter().map(|&a| f64::from(a)));
        if returns > 0.0 { 1.0 - residual / returns } else { 0.0 }
    }
}

/// Losses of one update, averaged over its minibatches.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct UpdateStats {
    /// Clipped policy-gradient loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Mean entropy of the action distribution.
    pub entropy: f64,
    /// Presence loss (binary cross-entropy per cell).
    #[serde(default)]
    pub presence_loss: f64,
    /// Approximate KL(old ‖ new) (CleanRL's `(ratio − 1) − log ratio`).
    pub approx_kl: f64,
    /// Fraction of steps whose ratio was clipped.
    pub clip_fraction: f64,
    /// [`Batch::explained_variance`] of the batch, by the values it was collected with.
    #[serde(default)]
    pub explained_variance: f64,
    /// Steps in the batch.
    pub steps: usize,
    /// Of them, the fraction drawn by the routes their starts begin (routed rollouts).
    #[serde(default)]
    pub routed_fraction: f64,
}

/// Adam with global-norm gradient clipping, resumed from `bytes` when given.
fn optimizer_from(cfg: &PpoConfig, bytes: Option<Vec<u8>>) -> Result<ModuleOptimizer, String> {
    let clip = GradientClippingConfig::Norm(cfg.max_grad_norm);
    let optim = AdamConfig::new().with_grad_clipping(Some(clip)).init();
    match bytes {
        Some(b) => optim.from_bytes(Bytes::from_bytes_vec(b)).map_err(|e| format!("not an optimiser state: {e}")),
        None => Ok(optim),
    }
}

/// The policy under training and its optimiser.
pub struct Ppo {
    /// The network (on an autodiff device).
    pub model: Tcpm,
    optim: ModuleOptimizer,
    cfg: PpoConfig,
    cells: usize,
    features: usize,
    text_dim: usize,
    rng: ChaCha8Rng,
    device: Device,
}

impl Ppo {
    /// Trains `model` (on autodiff `device`), resuming the optimiser from `optimizer` bytes if given.
    pub fn new(
        model: Tcpm,
        shape: (usize, usize, usize),
        cfg: &PpoConfig,
        optimizer: Option<Vec<u8>>,
        device: &Device,
    ) -> Result<Self, String> {
        let (cells, features, text_dim) = shape;
        Ok(Ppo {
            model,
            optim: optimizer_from(cfg, optimizer)?,
            cfg: cfg.clone(),
            cells,
            features,
            text_dim,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            device: device.clone(),
        })
    }

    /// [`Ppo::update`], undone when it leaves a non-finite loss or parameter (a poisoned batch
    /// the validators let through, or a numerical blow-up): the network and the optimiser are
    /// then as before, and `Err` names what went non-finite.
    pub fn update_finite(&mut self, batch: &Batch) -> Result<UpdateStats, String> {
        let (model, optimizer) = (self.model.clone(), self.optimizer_bytes());
        let stats = self.update(batch);
        let losses = [stats.policy_loss, stats.value_loss, stats.entropy, stats.presence_loss, stats.approx_kl];
        let bad = if losses.iter().all(|l| l.is_finite()) {
            first_non_finite(&self.model)
        } else {
            Some(format!("losses {losses:?}"))
        };
        match bad {
            None => Ok(stats),
            Some(what) => {
                self.model = model;
                self.optim = optimizer_from(&self.cfg, Some(optimizer)).expect("its own state restores");
                Err(what)
            }
        }
    }

    /// The settings it trains by.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// Trains by `cfg` from here with a fresh optimiser, as a run started from this network's
    /// weights would: the hand-over from the supervised phase to PPO (the recipe the shipped
    /// diffvas was measured with, `init_from` the supervised network).
    pub fn switch_to(&mut self, cfg: &PpoConfig) {
        self.optim = optimizer_from(cfg, None).expect("a fresh optimiser needs no state");
        self.cfg = cfg.clone();
    }

    /// The optimiser state, for checkpoints.
    pub fn optimizer_bytes(&self) -> Vec<u8> {
        self.optim.into_bytes().expect("optimiser state serialises").to_vec()
    }

    /// The trajectories this network trains on (single target, its widths).
    pub fn shape(&self) -> TrajectoryShape {
        TrajectoryShape { cells: self.cells, features: self.features, text_dim: self.text_dim }
    }

    /// `epochs` passes of minibatch updates over `batch`.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        let (n, f, td) = (self.cells, self.features, self.text_dim);
        let mut order: Vec<usize> = (0..batch.len).collect();
        let advantage = batch.normalised_advantages();
        let routed = batch.routed.iter().filter(|r| r.is_some()).count();
        let mut stats = UpdateStats {
            steps: batch.len,
            explained_variance: batch.explained_variance(),
            routed_fraction: routed as f64 / batch.len.max(1) as f64,
            ..UpdateStats::default()
        };
        let mut minibatches = 0usize;
        for _ in 0..self.cfg.epochs {
            order.shuffle(&mut self.rng);
            for idx in order.chunks(self.cfg.minibatch) {
                let m = idx.len();
                let rows = |v: &[f32], w: usize| -> Vec<f32> {
                    idx.iter().flat_map(|&i| v[i * w..(i + 1) * w].iter().copied()).collect()
                };
                let dev = &self.device;
                let x = Tensor::<3>::from_data(TensorData::new(rows(&batch.inputs, n * f), [m, n, f]), dev);
                let text = Tensor::<2>::from_data(TensorData::new(rows(&batch.text, td), [m, td]), dev);
                let illegal: Vec<bool> =
                    idx.iter().flat_map(|&i| batch.illegal[i * n..(i + 1) * n].iter().copied()).collect();
                let illegal = Tensor::<2, Bool>::from_data(TensorData::new(illegal, [m, n]), dev);
                let action = Tensor::<2>::from_data(TensorData::new(rows(&batch.action, n), [m, n]), dev);
                let old = Tensor::<1>::from_data(TensorData::new(rows(&batch.old_log_prob, 1), [m]), dev);
                let adv: Vec<f32> = idx.iter().map(|&i| advantage[i]).collect();
                let adv = Tensor::<1>::from_data(TensorData::new(adv, [m]), dev);
                let ret = Tensor::<1>::from_data(TensorData::new(rows(&batch.returns, 1), [m]), dev);
                let holds = Tensor::<2>::from_data(TensorData::new(rows(&batch.presence, n), [m, n]), dev);

                let out = self.model.forward(x, text, illegal.clone());
                let (logits, value) = (out.logits, out.value);
                let presence = (holds.clone() * log_sigmoid(out.presence.clone())
                    + (holds.ones_like() - holds) * log_sigmoid(out.presence.neg()))
                .mean()
                .neg();
                let logp_all = match idx.iter().any(|&i| batch.routed[i].is_some()) {
                    true => batch.routed_log_probs(idx, log_softmax(logits, 1), illegal, dev),
                    false => log_softmax(logits, 1),
                };
                let logp = (logp_all.clone() * action).sum_dim(1).reshape([m]);
                let log_ratio = logp - old;
                let ratio = log_ratio.clone().exp();
                let c = self.cfg.clip;
                let pg =
                    (ratio.clone() * adv.clone()).min_pair(ratio.clone().clamp(1.0 - c, 1.0 + c) * adv).neg().mean();
                let v_loss = (value - ret).powi_scalar(2).mean().mul_scalar(0.5);
                let entropy = (logp_all.clone().exp() * logp_all).sum_dim(1).neg().mean();
                let loss = pg.clone().mul_scalar(self.cfg.policy_coef) + v_loss.clone().mul_scalar(self.cfg.value_coef)
                    - entropy.clone().mul_scalar(self.cfg.entropy_coef)
                    + presence.clone().mul_scalar(self.cfg.presence_coef);

                let r = to_vec(ratio.clone().detach());
                let lr_ = to_vec(log_ratio.detach());
                stats.approx_kl += r.iter().zip(&lr_).map(|(r, l)| f64::from((r - 1.0) - l)).sum::<f64>() / m as f64;
                stats.clip_fraction += r.iter().filter(|r| (**r - 1.0).abs() > c).count() as f64 / m as f64;
                stats.policy_loss += f64::from(pg.clone().detach().into_scalar::<f32>());
                stats.value_loss += f64::from(v_loss.detach().into_scalar::<f32>());
                stats.entropy += f64::from(entropy.detach().into_scalar::<f32>());
                stats.presence_loss += f64::from(presence.detach().into_scalar::<f32>());
                minibatches += 1;

                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                self.model = self.optim.step(self.cfg.lr, self.model.clone(), grads);
            }
        }
        let k = minibatches.max(1) as f64;
        stats.policy_loss /= k;
        stats.value_loss /= k;
        stats.entropy /= k;
        stats.presence_loss /= k;
        stats.approx_kl /= k;
        stats.clip_fraction /= k;
        stats
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::activation::softmax;
    use diffvas_common::{
        msg::{TrajectoryStep, validate},
        nn::{
            device,
            tcpm::{TRAVEL_FEATURES, TcpmConfig},
        },
    };

    use super::*;

    fn one_step(action: u16, reward: f32, log_prob: f32) -> Trajectory {
        Trajectory {
            actor: "actor-0".into(),
            policy_version: 0,
            targets: vec!["ship".into()],
            target_embedding: vec![0.5; 8],
            budget: 1,
            found: reward as u32,
            target_cells: vec![false; 9],
            steps: vec![TrajectoryStep {
                inputs: vec![0.1; 9 * 4],
                legal: vec![true; 9],
                action,
                log_prob,
                value: 0.0,
                reward,
                done: true,
                routed: None,
            }],
        }
    }

    /// The policy of `model` (9 cells of 4 features, text width 8) on the inputs of
    /// [`one_step`]: every cell 0.1.
    fn at_rest(model: &Tcpm) -> Vec<f32> {
        let d = device::cpu();
        let x = Tensor::<3>::full([1, 9, 4], 0.1, &d);
        let t = Tensor::<2>::full([1, 8], 0.5, &d);
        let illegal = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; 9], [1, 9]), &d);
        to_vec(softmax(model.valid().forward(x, t, illegal).logits, 1))
    }

    #[test]
    fn explained_variance_is_one_for_a_perfect_critic_and_zero_for_the_mean() {
        let with_values = |values: [f32; 2]| {
            let mut t = one_step(1, 1.0, -(9f32).ln());
            t.steps[0].value = values[0];
            let mut u = one_step(2, 0.0, -(9f32).ln());
            u.steps[0].value = values[1];
            let mut b = Batch::default();
            b.push(&t, 0.99, 0.9);
            b.push(&u, 0.99, 0.9);
            b.explained_variance()
        };
        assert_eq!(with_values([1.0, 0.0]), 1.0, "values equal to the returns");
        assert_eq!(with_values([0.5, 0.5]), 0.0, "the mean return everywhere");
        assert!(with_values([0.0, 1.0]) < 0.0, "worse than the mean");
    }

    #[test]
    fn an_update_moves_probability_towards_the_rewarded_cell() {
        let dev = device::cpu_autodiff();
        dev.seed(3);
        let cfg = TcpmConfig::new(9, 4).with_text_dim(8).with_d_model(16);
        let ppo_cfg = PpoConfig { lr: 1e-3, epochs: 8, minibatch: 2, ..PpoConfig::default() };
        let mut ppo = Ppo::new(cfg.init(&dev), (9, 4, 8), &ppo_cfg, None, &dev).unwrap();
        let probs = |ppo: &Ppo| at_rest(&ppo.model);
        let before = probs(&ppo);
        let mut batch = Batch::default();
        batch.push(&one_step(3, 1.0, before[3].ln()), 0.99, 0.95);
        batch.push(&one_step(5, 0.0, before[5].ln()), 0.99, 0.95);
        let expected = validate::TrajectoryExpected { shape: ppo.shape(), published: 0..=0, sender: "actor-0" };
        assert!(validate::trajectory(one_step(3, 1.0, -0.1), &expected).is_ok());
        let stats = ppo.update(&batch);
        let after = probs(&ppo);
        assert!(after[3] > before[3] * 1.05, "rewarded cell: {} -> {}", before[3], after[3]);
        assert!(after[5] < before[5], "unrewarded cell: {} -> {}", before[5], after[5]);
        assert!(stats.entropy > 0.0 && stats.steps == 2);
        // The optimiser state survives a round trip: the next update from the restored state is
        // the update the original makes, and not the one a fresh optimiser makes.
        let bytes = ppo.optimizer_bytes();
        let mut restored = Ppo::new(ppo.model.clone(), (9, 4, 8), &ppo_cfg, Some(bytes), &dev).unwrap();
        let mut fresh = Ppo::new(ppo.model.clone(), (9, 4, 8), &ppo_cfg, None, &dev).unwrap();
        for p in [&mut ppo, &mut restored, &mut fresh] {
            p.update(&batch);
        }
        let gap = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
        let (next, from_restored, from_fresh) = (probs(&ppo), probs(&restored), probs(&fresh));
        assert!(gap(&next, &from_restored) < 1e-5, "restored Adam diverged: {}", gap(&next, &from_restored));
        assert!(gap(&next, &from_fresh) > 1e-4, "Adam's moments made no difference: {}", gap(&next, &from_fresh));
        assert!(Ppo::new(cfg.init(&dev), (9, 4, 8), &ppo_cfg, Some(vec![1, 2, 3]), &dev).is_err());
    }

    #[test]
    fn a_routed_step_is_learned_by_the_probability_the_actor_drew_it_with() {
        let dev = device::cpu_autodiff();
        dev.seed(3);
        let model = TcpmConfig::new(9, 4).with_text_dim(8).with_d_model(16).init(&dev);
        // One epoch, one minibatch: the update's KL is that of the policy the steps came from.
        let ppo_cfg = PpoConfig { lr: 1e-3, epochs: 1, minibatch: 8, ..PpoConfig::default() };
        let kl = |steps: Vec<Trajectory>| {
            let mut ppo = Ppo::new(model.clone(), (9, 4, 8), &ppo_cfg, None, &dev).unwrap();
            let mut batch = Batch::default();
            steps.iter().for_each(|t| batch.push(t, 0.99, 0.95));
            ppo.update(&batch).approx_kl
        };
        let p = at_rest(&model);
        // Cell 0 begins a route of five cells, cell 4 one of three, the rest one of their own.
        let routes = (0..9).map(|c| match c {
            0 => vec![0, 1, 2, 3, 4],
            4 => vec![4, 5, 6],
            c => vec![c],
        });
        let draw = RoutedDraw { sharpness: 6.0, routes: routes.collect() };
        let drawn = routed::log_probs(&p, &draw);
        let routed_step = |action: u16, log_prob: f32| {
            let mut t = one_step(action, 1.0, log_prob);
            t.budget = 5;
            t.steps[0].routed = Some(draw.clone());
            t
        };
        let shape = validate::TrajectoryShape { cells: 9, features: 4, text_dim: 8 };
        let expected = validate::TrajectoryExpected { shape, published: 0..=0, sender: "actor-0" };
        assert!(validate::trajectory(routed_step(4, drawn[4]), &expected).is_ok());
        let agrees = kl(vec![routed_step(0, drawn[0]), routed_step(4, drawn[4]), one_step(2, 0.0, p[2].ln())]);
        assert!(agrees.abs() < 1e-6, "the learner recomputed other probabilities than the actor's: KL {agrees}");
        // Recorded as if drawn from the distribution itself, the same steps are off-policy.
        let misread = kl(vec![routed_step(0, p[0].ln()), routed_step(4, p[4].ln())]);
        assert!(misread > 0.01, "KL {misread}");
    }

    #[test]
    fn a_network_given_travel_inputs_trains_them_on_an_autodiff_device() {
        let dev = device::cpu_autodiff();
        dev.seed(5);
        let plain = TcpmConfig::new(9, 4 - TRAVEL_FEATURES).with_text_dim(8).with_d_model(16).init(&dev);
        let ppo_cfg = PpoConfig { lr: 1e-3, epochs: 4, minibatch: 1, ..PpoConfig::default() };
        let mut ppo = Ppo::new(plain.with_travel_inputs(), (9, 4, 8), &ppo_cfg, None, &dev).unwrap();
        let probs = |ppo: &Ppo, travel: f32| {
            let d = device::cpu();
            let row = [0.1, 0.1, travel, travel];
            let x = Tensor::<3>::from_data(TensorData::new(row.repeat(9), [1, 9, 4]), &d);
            let t = Tensor::<2>::full([1, 8], 0.5, &d);
            let illegal = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; 9], [1, 9]), &d);
            to_vec(softmax(ppo.model.valid().forward(x, t, illegal).logits, 1))
        };
        let before = probs(&ppo, 0.1);
        assert_eq!(before, probs(&ppo, 0.9), "untrained travel inputs change nothing");
        let mut batch = Batch::default();
        batch.push(&one_step(3, 1.0, before[3].ln()), 0.99, 0.95);
        batch.push(&one_step(5, 0.0, before[5].ln()), 0.99, 0.95);
        // Two minibatches: the second backward pass reads the widened weight again.
        assert_eq!(ppo.update(&batch).steps, 2);
        let after = probs(&ppo, 0.1);
        assert!(after[3] > before[3], "rewarded cell: {} -> {}", before[3], after[3]);
        let moved = after.iter().zip(probs(&ppo, 0.9)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(moved > 1e-6, "the travel inputs' weights did not train ({moved})");
    }

    #[test]
    fn an_update_that_goes_non_finite_is_undone() {
        let dev = device::cpu_autodiff();
        dev.seed(5);
        let cfg = TcpmConfig::new(9, 4).with_text_dim(8).with_d_model(16);
        let mut ppo = Ppo::new(cfg.init(&dev), (9, 4, 8), &PpoConfig::default(), None, &dev).unwrap();
        let mut poisoned = one_step(3, 1.0, -2.0);
        poisoned.steps[0].inputs = vec![f32::MAX; 9 * 4];
        let mut batch = Batch::default();
        batch.push(&poisoned, 0.99, 0.95);
        let before = burn::module::Module::into_record(ppo.model.clone());
        let optimizer = ppo.optimizer_bytes();
        let why = ppo.update_finite(&batch).unwrap_err();
        assert!(why.contains("losses") || why.contains("non-finite"), "{why}");
        assert_eq!(first_non_finite(&ppo.model), None);
        assert_eq!(ppo.optimizer_bytes(), optimizer, "the optimiser is as before");
        let after = burn::module::Module::into_record(ppo.model.clone());
        assert_eq!(format!("{before:?}"), format!("{after:?}"), "the network is as before");
        // A sound batch still trains.
        let mut batch = Batch::default();
        batch.push(&one_step(3, 1.0, -2.0), 0.99, 0.95);
        assert!(ppo.update_finite(&batch).is_ok());
    }

    #[test]
    fn advantages_are_normalised_within_each_category() {
        let mut batch = Batch::default();
        for (target, reward) in [("ship", 1.0), ("plane", 100.0), ("ship", 3.0), ("plane", 300.0)] {
            let mut t = one_step(0, reward, 0.0);
            t.targets = vec![target.into()];
            batch.push(&t, 0.99, 0.9);
        }
        let adv = batch.normalised_advantages();
        for (got, want) in adv.iter().zip([-1.0, -1.0, 1.0, 1.0]) {
            assert!((got - want).abs() < 1e-5, "{adv:?}");
        }
    }

    #[test]
    fn the_presence_loss_alone_teaches_which_cells_hold_the_target() {
        let dev = device::cpu_autodiff();
        dev.seed(4);
        let cfg = TcpmConfig::new(9, 4).with_text_dim(8).with_d_model(16);
        let ppo_cfg = PpoConfig {
            lr: 3e-3,
            epochs: 30,
            minibatch: 4,
            policy_coef: 0.0,
            value_coef: 0.0,
            entropy_coef: 0.0,
            presence_coef: 1.0,
            ..PpoConfig::default()
        };
        let mut ppo = Ppo::new(cfg.init(&dev), (9, 4, 8), &ppo_cfg, None, &dev).unwrap();
        let mut t = one_step(0, 0.0, -2.0);
        t.target_cells = (0..9).map(|c| c == 2 || c == 7).collect();
        // Cells 2 and 7 differ from the others in their inputs, as a target's patch would.
        t.steps[0].inputs = (0..9 * 4).map(|i| if [2, 7].contains(&(i / 4)) { 1.0 } else { -1.0 }).collect();
        let mut batch = Batch::default();
        batch.push(&t, 0.99, 0.9);
        let first = ppo.update(&batch).presence_loss;
        let last = ppo.update(&batch).presence_loss;
        assert!(last < 0.5 * first, "presence loss {first} → {last}");
        let m = ppo.model.valid();
        let d = device::cpu();
        let x = Tensor::<3>::from_data(TensorData::new(t.steps[0].inputs.clone(), [1, 9, 4]), &d);
        let text = Tensor::<2>::full([1, 8], 0.5, &d);
        let illegal = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; 9], [1, 9]), &d);
        let p = to_vec(burn::tensor::activation::sigmoid(m.forward(x, text, illegal).presence));
        for c in 0..9 {
            assert_eq!(p[c] > 0.5, t.target_cells[c], "cell {c}: {p:?}");
        }
    }

    #[test]
    fn gae_of_a_three_step_episode() {
        let mut t = one_step(0, 1.0, 0.0);
        let s = t.steps[0].clone();
        t.steps = vec![
            TrajectoryStep { reward: 0.0, value: 0.5, done: false, ..s.clone() },
            TrajectoryStep { reward: 1.0, value: 0.5, done: false, ..s.clone() },
            TrajectoryStep { reward: 1.0, value: 0.0, done: true, ..s },
        ];
        let mut b = Batch::default();
        b.push(&t, 1.0, 1.0);
        // λ = γ = 1: advantage = return-to-go − value.
        assert_eq!(b.returns, vec![2.0, 2.0, 1.0]);
        assert_eq!(b.advantage, vec![1.5, 1.5, 1.0]);
    }

    #[test]
    fn gae_with_discount_and_lambda_below_one_by_hand() {
        // Two episodes in one batch: GAE must restart at each episode's end.
        let s = one_step(0, 0.0, 0.0).steps[0].clone();
        let mut a = one_step(0, 0.0, 0.0);
        a.steps = vec![
            TrajectoryStep { reward: 1.0, value: 0.5, done: false, ..s.clone() },
            TrajectoryStep { reward: 0.0, value: 0.25, done: true, ..s.clone() },
        ];
        let mut b = one_step(0, 0.0, 0.0);
        b.steps = vec![TrajectoryStep { reward: 2.0, value: 1.0, done: true, ..s }];
        let mut batch = Batch::default();
        batch.push(&a, 0.9, 0.8);
        batch.push(&b, 0.9, 0.8);
        // Episode a: δ1 = 0 − 0.25 = −0.25 (terminal), A1 = −0.25;
        // δ0 = 1 + 0.9·0.25 − 0.5 = 0.725, A0 = 0.725 + 0.9·0.8·(−0.25) = 0.545.
        // Episode b: δ = 2 − 1 = 1, A = 1, independent of a.
        let expected_adv = [0.545f32, -0.25, 1.0];
        let expected_ret = [1.045f32, 0.0, 2.0];
        for i in 0..3 {
            assert!((batch.advantage[i] - expected_adv[i]).abs() < 1e-6, "A{i} = {}", batch.advantage[i]);
            assert!((batch.returns[i] - expected_ret[i]).abs() < 1e-6, "R{i} = {}", batch.returns[i]);
        }
        assert_eq!(batch.len, 3);
    }
}
