//! Many episodes stepped together: each round sends every live episode's reconstruction
//! request at once (so workers batch them), runs one policy forward for all of them, and
//! steps each environment. Finished episodes leave, new ones take their slot.
//!
//! Rewards per query (weights from [`RewardWeights`]):
//! - R^AS: target categories the queried cell holds;
//! - R^LU: the CGM's uncertainty at the queried cell, before the query;
//! - R^GR: sign of the drop in pixel MSE of the reconstruction over the cells still unrevealed
//!   after the query, from the reconstruction before the query to the one after (which the
//!   next round fetches anyway; the last query costs one extra reconstruction).

use std::{borrow::Cow, collections::HashMap, sync::Arc};

use diffvas_common::{
    category::Category,
    config::RewardWeights,
    env::{CostModel, EnvOptions, SearchEnv},
    msg::{ObservedPatch, ReconRequest, Reconstruction, TrajectoryStep, validate::Validated},
    nn::tcpm::View,
    reconstruct::{ReconError, Reconstruct},
    scene::GriddedScene,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{
    current_policy::CurrentPolicy,
    planner::{AdaptiveHead, Mode, PlannerInput, Route, cell_features, decide, decide_adaptive, scores},
    route::Travel,
    synonyms::TargetNames,
};

/// One episode to run.
#[derive(Clone, Debug)]
pub struct EpisodeSpec {
    /// Caller's id of the episode.
    pub id: usize,
    /// The scene searched.
    pub scene: Arc<GriddedScene>,
    /// Target set Z.
    pub targets: Vec<Category>,
    /// Budget B.
    pub budget: u32,
    /// Seed of detector noise.
    pub seed: u64,
}

/// A finished episode.
#[derive(Clone, Debug)]
pub struct Finished {
    /// What was run.
    pub spec: EpisodeSpec,
    /// Target hits.
    pub found: u32,
    /// Queried cells, in order.
    pub queries: Vec<usize>,
    /// Policy version at the episode's start.
    pub policy_version: u64,
    /// Per-step PPO data (inputs of the first target category).
    pub steps: Vec<TrajectoryStep>,
    /// Target embeddings, concatenated.
    pub text: Vec<f32>,
    /// Which cells hold the first target (supervision for the presence head).
    pub target_cells: Vec<bool>,
    /// With [`LockstepConfig::trace`]: what the planner had before each query.
    pub trace: Vec<TracedStep>,
}

/// What the planner had before one query (for pictures of an episode).
#[derive(Clone, Debug)]
pub struct TracedStep {
    /// The reconstruction it planned on, decoded.
    pub recon: Reconstruction,
    /// Its scores over the cells: the policy's probabilities, or for a search by the presence
    /// head the expected hits; 0 where illegal.
    pub scores: Vec<f32>,
    /// The cell it queried.
    pub query: usize,
    /// Whether the query hit (a true target of any category).
    pub hit: bool,
}

/// How the episodes run.
#[derive(Clone, Debug)]
pub struct LockstepConfig {
    /// Sample (training) or take the most likely cell (evaluation).
    pub mode: Mode,
    /// Reward weights.
    pub reward: RewardWeights,
    /// Query cost model.
    pub cost: CostModel,
    /// Environment options.
    pub options: EnvOptions,
    /// Diffusion samples per reconstruction.
    pub samples: u8,
    /// Episodes in flight.
    pub concurrent: usize,
    /// Seed of action sampling.
    pub seed: u64,
    /// Keep each step's decoded reconstruction and scores in [`Finished::trace`].
    pub trace: bool,
    /// Plan on each of the CGM's samples as if it were the scene — the inputs a full-view
    /// network was trained on — and rank cells by the average over samples (the `imagined`
    /// rung). For evaluation: a trajectory keeps the first sample's inputs only.
    pub imagine: bool,
    /// Whether [`Mode::Greedy`] routes the policy's distribution under travel cost.
    pub route: Route,
    /// Under travel cost, how sharply [`Mode::Sample`] prefers the starts of richer routes
    /// ([`PlannerInput::route_sharpness`]; 0: it draws from the distribution itself).
    pub route_sharpness: f32,
}

struct Slot {
    spec: EpisodeSpec,
    env: SearchEnv,
    version: u64,
    steps: Vec<TrajectoryStep>,
    /// After a query, with R^GR on: the cells still unrevealed and the pre-query error on them.
    pending_gr: Option<(Vec<usize>, f32)>,
    /// The episode's own presence head ([`Mode::Adaptive`]).
    head: Option<AdaptiveHead>,
    trace: Vec<TracedStep>,
    /// The embedding each target is searched for by in this episode.
    text: Vec<Vec<f32>>,
    /// The full view's reconstruction, asked for once: it is sent every patch from the first
    /// query on, so its answer (each cell's true latent) holds for the whole episode.
    full_view: Option<Validated<Reconstruction>>,
}

/// The set of episodes in flight.
pub struct Lockstep<'s> {
    text: &'s HashMap<Category, Vec<f32>>,
    synonyms: Option<&'s TargetNames>,
    cfg: LockstepConfig,
    slots: Vec<Slot>,
    rng: ChaCha8Rng,
    next_request: u64,
}

impl<'s> Lockstep<'s> {
    /// Episodes with the target embeddings in `text`.
    pub fn new(text: &'s HashMap<Category, Vec<f32>>, cfg: LockstepConfig) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        Lockstep { text, synonyms: None, cfg, slots: Vec::new(), rng, next_request: 0 }
    }

    /// Each new episode searches for its targets by names drawn from `names` (training's
    /// text augmentation); a category `names` lacks is searched for by its embedding in `text`.
    pub fn with_synonyms(mut self, names: &'s TargetNames) -> Self {
        self.synonyms = Some(names);
        self
    }

    /// Keeps `n` episodes in flight from the next round on (those over it finish first).
    pub fn set_concurrent(&mut self, n: usize) {
        self.cfg.concurrent = n.max(1);
    }

    /// Episodes in flight.
    pub fn active(&self) -> usize {
        self.slots.len()
    }

    /// Fills free slots from `next`, then advances every episode by one query; returns the
    /// episodes that finished.
    ///
    /// # Panics
    /// If a spec names a category without an embedding (a caller bug).
    pub async fn round(
        &mut self,
        policy: &CurrentPolicy,
        recon: &impl Reconstruct,
        next: &mut (dyn FnMut() -> Option<EpisodeSpec> + Send),
    ) -> Result<Vec<Finished>, ReconError> {
        while self.slots.len() < self.cfg.concurrent {
            let Some(spec) = next() else { break };
            let env = SearchEnv::new(
                spec.scene.clone(),
                &spec.targets,
                spec.budget,
                self.cfg.cost,
                self.cfg.options,
                spec.seed,
            );
            let head = (self.cfg.mode == Mode::Adaptive).then(|| AdaptiveHead::new(policy.model.presence_head()));
            let text = spec
                .targets
                .iter()
                .map(|t| match self.synonyms.and_then(|n| n.draw(t, &mut self.rng)) {
                    Some(v) => v.to_vec(),
                    None => self.text[t].clone(),
                })
                .collect();
            self.slots.push(Slot {
                spec,
                env,
                version: policy.version,
                steps: Vec::new(),
                pending_gr: None,
                head,
                trace: Vec::new(),
                text,
                full_view: None,
            });
        }
        if self.slots.is_empty() {
            return Ok(Vec::new());
        }
        let decode = self.cfg.reward.needs_images() || self.cfg.trace;
        let latent_dim = policy.latent_dim() as u16;
        // The full view (not `imagine`, which samples the CGM as the planner's scenes) sends every
        // cell's patch, so its answer holds for the whole episode: the slot keeps it.
        let every_patch = policy.config.view == View::Full && !self.cfg.imagine;
        let requests: Vec<ReconRequest> = self
            .slots
            .iter()
            .filter(|s| s.full_view.is_none())
            .enumerate()
            .map(|(i, s)| self.request(s, self.next_request + i as u64, decode, latent_dim, every_patch))
            .collect();
        self.next_request += requests.len() as u64;
        let mut recons = recon.reconstruct_all(requests).await?.into_iter();

        let mut finished = Vec::new();
        let mut deciding: Vec<(Slot, Validated<Reconstruction>)> = Vec::new();
        let mut inputs: Vec<PlannerInput> = Vec::new();
        for mut slot in std::mem::take(&mut self.slots) {
            let r = match &slot.full_view {
                Some(r) => r.clone(),
                None => {
                    let r = recons.next().expect("one reconstruction per request");
                    if every_patch {
                        slot.full_view = Some(r.clone());
                    }
                    r
                }
            };
            if let Some((cells, before)) = slot.pending_gr.take() {
                let after = region_error(slot.env.scene(), r.rgb.as_deref(), &cells);
                let gr = if cells.is_empty() { 0.0 } else { (before - after).signum() };
                slot.steps.last_mut().expect("a pending reward follows a step").reward += self.cfg.reward.w_gr * gr;
            }
            // One legal mask per step: it decides whether the episode is over and is the action mask.
            let legal = slot.env.legal();
            if legal.contains(&true) {
                inputs.push(self.input(&slot, &r, legal, policy));
                deciding.push((slot, r));
            } else {
                finished.push(self.finish(slot));
            }
        }
        let scores =
            if self.cfg.trace { scores(&policy.model, &inputs, self.cfg.mode, policy.device()) } else { Vec::new() };
        let decisions = if self.cfg.mode == Mode::Adaptive {
            let mut heads: Vec<&mut AdaptiveHead> =
                deciding.iter_mut().map(|(s, _)| s.head.as_mut().expect("adaptive episodes have a head")).collect();
            decide_adaptive(&policy.model, &inputs, &mut heads, policy.device())
        } else {
            decide(&policy.model, &inputs, self.cfg.mode, &mut self.rng, policy.device())
        };
        let mut scores = scores.into_iter();
        for (((mut slot, r), input), d) in deciding.into_iter().zip(inputs).zip(decisions) {
            let step = slot.env.step(d.action).expect("the policy only picks legal cells");
            if let Some(scores) = scores.next() {
                slot.trace.push(TracedStep {
                    recon: r.clone().into_inner(),
                    scores,
                    query: d.action,
                    hit: step.reward > 0,
                });
            }
            if let Some(head) = &mut slot.head {
                head.observe(&step.outcome);
            }
            let w = self.cfg.reward;
            let reward = w.w_as * step.reward as f32 + w.w_lu * r.uncertainty[d.action];
            let mut rows = input.rows;
            slot.steps.push(TrajectoryStep {
                inputs: rows.swap_remove(0),
                legal: input.legal,
                action: d.action as u16,
                log_prob: d.log_prob,
                value: d.value,
                reward,
                done: false,
                routed: d.routed,
            });
            if w.needs_images() {
                let obs = slot.env.observation();
                let cells: Vec<usize> = (0..obs.grid.cells()).filter(|&c| !obs.revealed[c]).collect();
                slot.pending_gr = Some((cells.clone(), region_error(slot.env.scene(), r.rgb.as_deref(), &cells)));
            }
            if step.done && slot.pending_gr.is_none() {
                finished.push(self.finish(slot));
            } else {
                self.slots.push(slot);
            }
        }
        Ok(finished)
    }

    fn request(&self, slot: &Slot, request_id: u64, decode: bool, latent_dim: u16, every_patch: bool) -> ReconRequest {
        let obs = slot.env.observation();
        let scene = slot.env.scene();
        // With every patch sent, the "reconstruction" is each cell's true latent.
        ReconRequest {
            request_id,
            grid: scene.grid,
            cell_px: scene.cell_px as u16,
            observed: (0..obs.grid.cells())
                .filter(|&c| obs.revealed[c] || every_patch)
                .map(|c| ObservedPatch { cell: c as u16, rgb: scene.patch(c) })
                .collect(),
            samples: self.cfg.samples,
            decode,
            return_samples: self.cfg.imagine,
            latent_dim,
            // One noise seed per episode and query: an evaluation reruns to the same searches.
            seed: slot.spec.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(slot.steps.len() as u64),
        }
    }

    fn input(&self, slot: &Slot, r: &Reconstruction, legal: Vec<bool>, policy: &CurrentPolicy) -> PlannerInput {
        let obs = slot.env.observation();
        let categories = slot.env.targets().len();
        let worlds: Vec<(Cow<Reconstruction>, View)> = if self.cfg.imagine {
            r.samples
                .chunks(r.latents.len())
                .map(|latents| {
                    let world = Reconstruction {
                        latent_dim: r.latent_dim,
                        latents: latents.to_vec(),
                        uncertainty: vec![0.0; r.uncertainty.len()],
                        rgb: None,
                        samples: Vec::new(),
                    };
                    (Cow::Owned(world), View::Full)
                })
                .collect()
        } else {
            vec![(Cow::Borrowed(r), policy.config.view)]
        };
        PlannerInput {
            rows: worlds
                .iter()
                .flat_map(|(world, view)| {
                    (0..categories).map(|k| cell_features(&obs, k, &legal, world, *view, policy.config.reads_travel()))
                })
                .collect(),
            text: (0..worlds.len()).flat_map(|_| slot.text.iter().cloned()).collect(),
            legal,
            worlds: worlds.len(),
            travel: Travel::of(&obs),
            route: self.cfg.route,
            route_sharpness: self.cfg.route_sharpness,
        }
    }

    fn finish(&self, mut slot: Slot) -> Finished {
        if let Some(last) = slot.steps.last_mut() {
            last.done = true;
        }
        Finished {
            text: slot.text.concat(),
            found: slot.env.found(),
            target_cells: slot.spec.scene.targets(&slot.spec.targets[0]),
            queries: slot.env.history().to_vec(),
            policy_version: slot.version,
            steps: slot.steps,
            trace: slot.trace,
            spec: slot.spec,
        }
    }
}

/// Mean squared pixel error (0..1 scale) of a decoded reconstruction over `cells`; 0 when
/// there is no image or no cell.
fn region_error(scene: &GriddedScene, rgb: Option<&[u8]>, cells: &[usize]) -> f32 {
    let Some(rgb) = rgb else { return 0.0 };
    if cells.is_empty() {
        return 0.0;
    }
    let p = scene.cell_px as usize;
    let width = scene.grid.cols * p;
    let truth = scene.image.as_raw();
    let mut sum = 0f64;
    for &c in cells {
        let (r, col) = scene.grid.row_col(c);
        for y in 0..p {
            let start = ((r * p + y) * width + col * p) * 3;
            for i in start..start + 3 * p {
                let d = (f64::from(truth[i]) - f64::from(rgb[i])) / 255.0;
                sum += d * d;
            }
        }
    }
    (sum / (cells.len() * p * p * 3) as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffvas_common::world::{World, WorldConfig};

    #[test]
    fn region_error_measures_only_the_given_cells() {
        let world = World::new(WorldConfig { scenes: 4, ..WorldConfig::default() });
        let scene = world.gridded(0);
        let mut rgb = scene.image.as_raw().clone();
        assert_eq!(region_error(&scene, Some(&rgb), &[0, 1, 2]), 0.0);
        // Invert cell 1 only.
        let p = scene.cell_px as usize;
        let width = scene.grid.cols * p;
        for y in 0..p {
            for x in p..2 * p {
                for ch in 0..3 {
                    let i = (y * width + x) * 3 + ch;
                    rgb[i] = 255 - rgb[i];
                }
            }
        }
        assert_eq!(region_error(&scene, Some(&rgb), &[0, 2]), 0.0);
        assert!(region_error(&scene, Some(&rgb), &[1]) > 0.01);
        assert_eq!(region_error(&scene, None, &[1]), 0.0);
    }
}

#[cfg(test)]
mod rounds {
    use diffvas_common::world::{World, WorldConfig};

    use super::*;
    use crate::test_support::{FEATURES, StubRecon, tiny_policy};

    async fn run_all(reward: RewardWeights, budgets: &[u32], names: Option<&TargetNames>) -> Vec<Finished> {
        run_with(reward, budgets, names, false, View::Cgm).await.0
    }

    /// The stub, counting the requests it answers.
    #[derive(Default)]
    struct Counting(std::sync::atomic::AtomicUsize);

    impl Reconstruct for Counting {
        async fn reconstruct_all(
            &self,
            requests: Vec<ReconRequest>,
        ) -> Result<Vec<Validated<Reconstruction>>, ReconError> {
            self.0.fetch_add(requests.len(), std::sync::atomic::Ordering::Relaxed);
            StubRecon.reconstruct_all(requests).await
        }
    }

    /// The finished episodes and the reconstruction requests they sent.
    async fn run_with(
        reward: RewardWeights,
        budgets: &[u32],
        names: Option<&TargetNames>,
        imagine: bool,
        view: View,
    ) -> (Vec<Finished>, usize) {
        let world = World::new(WorldConfig { scenes: 8, ..WorldConfig::default() });
        let scenes: Vec<_> = (0..8).map(|i| Arc::new(world.gridded(i))).collect();
        let mut policy = tiny_policy(scenes[0].grid, 3, 7);
        policy.config.view = view;
        let cat = Category::new("ship");
        let text = HashMap::from([(cat.clone(), vec![0.1, 0.2, 0.3])]);
        let lock_cfg = LockstepConfig {
            mode: Mode::Sample,
            reward,
            cost: CostModel::Uniform,
            options: EnvOptions::default(),
            samples: 2,
            concurrent: 3,
            seed: 1,
            trace: false,
            imagine,
            route: Route::Always,
            route_sharpness: 0.0,
        };
        let mut lock = Lockstep::new(&text, lock_cfg);
        if let Some(names) = names {
            lock = lock.with_synonyms(names);
        }
        let mut specs = budgets.iter().copied().enumerate().map(|(i, budget)| EpisodeSpec {
            id: i,
            scene: scenes[i].clone(),
            targets: vec![cat.clone()],
            budget,
            seed: i as u64,
        });
        let mut next = move || specs.next();
        let recon = Counting::default();
        let mut done = Vec::new();
        while done.len() < budgets.len() {
            let round =
                tokio::time::timeout(std::time::Duration::from_secs(60), lock.round(&policy, &recon, &mut next));
            done.extend(round.await.expect("a round finishes").unwrap());
        }
        assert_eq!(lock.active(), 0);
        drop(lock);
        (done, recon.0.into_inner())
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn every_reward_is_exactly_as_search_plus_weighted_uncertainty_and_gain() {
        let reward = RewardWeights { w_as: 1.0, w_gr: 0.5, w_lu: 0.25 };
        let done = run_all(reward, &[2, 3, 4, 5, 6], None).await;
        let cat = Category::new("ship");
        let mut gains = [0usize; 3];
        for f in &done {
            let scene = &f.spec.scene;
            assert_eq!(f.steps.len() as u32, f.spec.budget, "episode {}", f.spec.id);
            assert_eq!(f.policy_version, 7);
            assert!(f.steps.last().unwrap().done && f.steps.iter().rev().skip(1).all(|s| !s.done));
            let truth = scene.targets(&cat);
            let px = scene.cell_px as usize;
            let image = |k: usize| vec![StubRecon::grey(k); scene.grid.cells() * px * px * 3];
            for (i, (s, &q)) in f.steps.iter().zip(&f.queries).enumerate() {
                assert_eq!(s.action as usize, q);
                assert!(s.legal[q] && s.log_prob <= 0.0);
                assert_eq!(s.inputs.len(), scene.grid.cells() * FEATURES);
                // Before query i, i cells were revealed; after it, i + 1.
                let left: Vec<usize> = (0..scene.grid.cells()).filter(|c| !f.queries[..=i].contains(c)).collect();
                let before = region_error(scene, Some(&image(i)), &left);
                let after = region_error(scene, Some(&image(i + 1)), &left);
                let gr = if left.is_empty() { 0.0 } else { (before - after).signum() };
                gains[(gr + 1.0) as usize] += 1;
                let hit = f32::from(u8::from(truth[q]));
                let expected = hit + 0.25 * StubRecon::uncertainty(q, i) + 0.5 * gr;
                assert!(
                    (s.reward - expected).abs() < 1e-6,
                    "episode {} step {i}: {} vs {expected}",
                    f.spec.id,
                    s.reward
                );
            }
            assert_eq!(f.found, f.queries.iter().filter(|&&q| truth[q]).count() as u32);
        }
        assert!(gains[0] + gains[2] > 0, "the gain term took a sign at least once: {gains:?}");
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn active_search_alone_rewards_hits_only() {
        let done = run_all(RewardWeights::ACTIVE_SEARCH, &[4, 4, 4], None).await;
        let cat = Category::new("ship");
        for f in &done {
            let truth = f.spec.scene.targets(&cat);
            for (s, &q) in f.steps.iter().zip(&f.queries) {
                assert_eq!(s.reward, f32::from(u8::from(truth[q])));
            }
        }
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn imagined_planning_reads_each_sample_as_a_certain_scene() {
        let (done, requests) = run_with(RewardWeights::ACTIVE_SEARCH, &[3, 4], None, true, View::Full).await;
        assert_eq!(requests, 3 + 4, "the samples differ at every query: one request each");
        let d = crate::test_support::LATENT;
        for f in &done {
            assert_eq!(f.steps.len() as u32, f.spec.budget);
            // Step 0, nothing revealed: cell c's reconstruction is the first sample's latent
            // (the stub's samples differ from its mean) and its uncertainty 0.
            let first = &f.steps[0].inputs;
            for c in 0..f.spec.scene.grid.cells() {
                let row = &first[c * FEATURES..(c + 1) * FEATURES];
                let sample: Vec<f32> = (0..d).map(|j| ((c * d + j) % 5) as f32 / 5.0).collect();
                assert_eq!(&row[..d], sample.as_slice(), "cell {c}");
                assert_eq!(row[2 * d], 0.0, "cell {c}: a sample is taken as certain");
            }
        }
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn the_full_view_asks_for_each_episodes_true_latents_once() {
        let budgets = [3, 4, 5, 2];
        let (done, requests) = run_with(RewardWeights::ACTIVE_SEARCH, &budgets, None, false, View::Full).await;
        assert_eq!(requests, budgets.len(), "one request an episode, not one a query");
        let d = crate::test_support::LATENT;
        for f in &done {
            let cells = f.spec.scene.grid.cells();
            assert_eq!(f.steps.len() as u32, f.spec.budget);
            // Every step plans on the stub's answer to a request observing every cell: a cell's
            // latent is its reconstruction until it is revealed, its observed latent after.
            let truth: Vec<f32> = (0..cells * d).map(|i| ((i + cells) % 7) as f32 / 7.0).collect();
            for (i, s) in f.steps.iter().enumerate() {
                for c in 0..cells {
                    let at = c * FEATURES + if f.queries[..i].contains(&c) { d } else { 0 };
                    let latent = &s.inputs[at..at + d];
                    assert_eq!(latent, &truth[c * d..(c + 1) * d], "episode {} step {i} cell {c}", f.spec.id);
                }
            }
        }
        let (_, partial) = run_with(RewardWeights::ACTIVE_SEARCH, &budgets, None, false, View::Cgm).await;
        assert_eq!(partial, budgets.iter().sum::<u32>() as usize, "a CGM view asks before every query");
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn with_synonyms_each_episode_searches_by_one_of_its_names() {
        let (own, other) = (vec![0.1, 0.2, 0.3], vec![0.3, 0.2, 0.1]);
        let names = TargetNames::from_embeddings([(Category::new("ship"), vec![other.clone()])]);
        let plain = run_all(RewardWeights::ACTIVE_SEARCH, &[2; 8], None).await;
        assert!(plain.iter().all(|f| f.text == own));
        let drawn = run_all(RewardWeights::ACTIVE_SEARCH, &[2; 8], Some(&names)).await;
        assert!(drawn.iter().all(|f| f.text == own || f.text == other));
        assert!(drawn.iter().any(|f| f.text == own) && drawn.iter().any(|f| f.text == other), "both names drawn");
    }
}
