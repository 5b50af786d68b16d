//! The training configuration: one TOML file (`diffvas train --config train.toml`), every
//! section optional, unknown keys refused (a typo must not silently train the default).
//! The launcher hands the resolved file to every process, so actors and learner agree.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{
    category::{Category, DOTA_CATEGORIES, WORLD_CATEGORIES, XVIEW_CLASSES},
    data::{DataError, Gridding, RealData, decode, log_progress},
    env::{CostModel, DetectorNoise, EnvOptions},
    grid::GridSpec,
    nn::{
        routed::MAX_SHARPNESS,
        tcpm::{TcpmConfig, View, feature_width},
    },
    rung::Rung,
    scene::GriddedScene,
    world::{Appearance, Split, World, WorldConfig},
};

/// Everything a training run needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// What episodes the actors roll out.
    pub episodes: EpisodeConfig,
    /// Reward weights (the paper's ablations are runs with some set to 0).
    pub reward: RewardWeights,
    /// PPO hyper-parameters.
    pub ppo: PpoConfig,
    /// Policy network.
    pub model: ModelConfig,
    /// How long to train, and when to evaluate and checkpoint.
    pub schedule: ScheduleConfig,
}

/// Training episodes: a train-split scene, a target category present in it, a random budget.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Embedded-world seed (must match the CGM's world for its reconstructions to fit).
    pub world_seed: u64,
    /// Scenes in the world (the train split is half).
    pub world_scenes: usize,
    /// The search grid (`grid = { rows = 8, cols = 8 }`); the CGM the workers serve must model
    /// the same one. Left out of the TOML at the default 5 × 5, so that configurations written
    /// before it existed keep their text (and the experiment cache its hashes).
    #[serde(skip_serializing_if = "is_default_grid")]
    pub grid: GridSpec,
    /// How train scenes look: `randomised` gives each its own colour, light, grain, blur and
    /// noise (`world::appearance`); it should match the CGM's. Left out of the TOML when plain,
    /// as `grid` is.
    #[serde(skip_serializing_if = "Appearance::is_plain")]
    pub appearance: Appearance,
    /// Pixels per cell side the scenes are gridded at (the world rendered at, real images cut
    /// to): the CGM must encode patches of this size. Left out of the TOML at the default 16.
    #[serde(skip_serializing_if = "is_default_cell_px")]
    pub cell_px: u32,
    /// Categories trained on; leave some out to test zero-shot search on them.
    pub categories: Vec<String>,
    /// Smallest budget drawn.
    pub budget_min: u32,
    /// Largest budget drawn.
    pub budget_max: u32,
    /// Query cost model.
    pub cost: CostModel,
    /// Diffusion samples per reconstruction (their spread is the uncertainty).
    pub recon_samples: u8,
    /// Episodes each actor keeps in flight at first, so that its reconstruction requests
    /// batch; the actor then tunes it to its measured rate (`actor::concurrency`).
    pub concurrent: usize,
    /// The most episodes an actor tunes itself up to (`concurrent` here keeps it fixed; at
    /// most [`MAX_IN_FLIGHT`]); unset, 64 or `concurrent`, whichever is larger.
    pub concurrent_max: Option<usize>,
    /// Detector false-negative rate of training episodes (a target cell reported empty).
    pub false_negative: f64,
    /// Detector false-positive rate of training episodes (an empty cell reported a hit).
    pub false_positive: f64,
    /// Train (and validate) on a DOTA directory's images instead of the embedded world: its
    /// first half by name (the val sixth for the val curve). Every process of the run reads it
    /// at this path.
    pub dota: Option<PathBuf>,
    /// Train on an xView directory instead (one `.geojson`, its images), split the same way.
    pub xview: Option<PathBuf>,
    /// Cut the real images into square tiles of this many pixels first (0: whole images).
    pub tile: u32,
    /// Under travel cost, rollouts draw each start cell by the policy's mass on the route it
    /// begins raised to this (`nn::routed`: the searcher evaluation runs, routed, made
    /// stochastic); 0 draws from the policy's distribution itself. Ignored under uniform cost.
    /// Left out of the TOML at its default, as `grid` is.
    #[serde(skip_serializing_if = "is_default_route_sharpness")]
    pub route_sharpness: f32,
    /// Search each training episode's category by a name drawn from its own and its
    /// synonyms (`actor::synonyms`), not always by its own: text augmentation for zero-shot
    /// search.
    pub synonyms: bool,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        let world = WorldConfig::default();
        EpisodeConfig {
            world_seed: world.seed,
            world_scenes: world.scenes,
            grid: world.grid,
            appearance: world.appearance,
            cell_px: world.cell_px,
            categories: WORLD_CATEGORIES.iter().map(|c| c.to_string()).collect(),
            budget_min: 3,
            budget_max: 10,
            cost: CostModel::Uniform,
            recon_samples: 4,
            concurrent: 8,
            concurrent_max: None,
            false_negative: 0.0,
            false_positive: 0.0,
            dota: None,
            xview: None,
            tile: 0,
            route_sharpness: DEFAULT_ROUTE_SHARPNESS,
            synonyms: false,
        }
    }
}

/// See [`EpisodeConfig::route_sharpness`].
const DEFAULT_ROUTE_SHARPNESS: f32 = 0.0;

fn is_default_route_sharpness(s: &f32) -> bool {
    *s == DEFAULT_ROUTE_SHARPNESS
}

fn is_default_grid(grid: &GridSpec) -> bool {
    *grid == WorldConfig::default().grid
}

fn is_default_cell_px(cell_px: &u32) -> bool {
    *cell_px == WorldConfig::default().cell_px
}

/// Most episodes one actor may keep in flight: a worker queues at most 1024 requests.
pub const MAX_IN_FLIGHT: usize = 1024;

impl EpisodeConfig {
    /// The most episodes an actor keeps in flight ([`Self::concurrent_max`] resolved).
    pub fn concurrent_cap(&self) -> usize {
        self.concurrent_max.unwrap_or(self.concurrent.max(64))
    }

    /// The real dataset episodes come from, if not the embedded world.
    pub fn real_data(&self) -> Option<RealData> {
        RealData::from_settings(self.dota.as_deref(), self.xview.as_deref())
    }

    /// The environment options of these episodes: detector noise where a rate is above 0.
    pub fn options(&self) -> EnvOptions {
        let noisy = self.false_negative > 0.0 || self.false_positive > 0.0;
        EnvOptions {
            detector_noise: noisy
                .then_some(DetectorNoise { false_negative: self.false_negative, false_positive: self.false_positive }),
            reveal_path: false,
        }
    }
}

/// Reward = `w_as`·R^AS + `w_gr`·R^GR + `w_lu`·R^LU.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Active-search reward: target categories the queried cell holds.
    pub w_as: f32,
    /// Global reconstruction reward: sign of the drop in the reconstruction error of the still
    /// unobserved area after the query.
    pub w_gr: f32,
    /// Local uncertainty reward: the CGM's uncertainty at the queried cell before the query.
    pub w_lu: f32,
}

impl Default for RewardWeights {
    /// Active search only: after 3000 episodes it matched w_gr = w_lu = 0.1 (ship, test, ANT at
    /// B = 5/7/10: 0.82/1.29/1.99 vs 0.83/1.24/1.67) and skips decoding images for R^GR.
    /// The ablations switch the other two on.
    fn default() -> Self {
        RewardWeights::ACTIVE_SEARCH
    }
}

impl RewardWeights {
    /// Targets found, nothing else: what evaluations count.
    pub const ACTIVE_SEARCH: RewardWeights = RewardWeights { w_as: 1.0, w_gr: 0.0, w_lu: 0.0 };

    /// Whether the reconstruction reward needs decoded images from the workers.
    pub fn needs_images(&self) -> bool {
        self.w_gr != 0.0
    }
}

/// PPO (CleanRL's names and defaults where they fit).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Adam learning rate.
    pub lr: f64,
    /// Discount.
    pub gamma: f32,
    /// GAE λ.
    pub gae_lambda: f32,
    /// Ratio clip ε.
    pub clip: f32,
    /// Passes over each batch.
    pub epochs: usize,
    /// Steps per minibatch.
    pub minibatch: usize,
    /// Steps collected per update.
    pub steps_per_update: usize,
    /// Entropy bonus coefficient.
    pub entropy_coef: f32,
    /// Value loss coefficient.
    pub value_coef: f32,
    /// Policy-gradient loss coefficient (0 with `presence_coef` > 0: the `greedy-cgm` rung, a
    /// network trained by supervision alone).
    pub policy_coef: f32,
    /// Coefficient of the auxiliary per-cell target-presence loss (binary cross-entropy against
    /// the cells that hold the target, which training episodes know).
    pub presence_coef: f32,
    /// Gradient clipping (L2 norm, applied per parameter tensor as burn does).
    pub max_grad_norm: f32,
    /// Trajectories from policies more than this many versions old are dropped.
    pub max_policy_lag: u64,
    /// Seed of initial weights and minibatch order.
    pub seed: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            // Measured per update of 512 steps: 4 epochs of 256-step minibatches moved the
            // policy by KL ≈ 0.003 (too slow for a 15 min run); lr 1e-3 with 8 epochs of 64
            // gave KL ≈ 0.3 and 77% of ratios clipped (unstable).
            lr: 3e-4,
            gamma: 0.99,
            // Below CleanRL's 0.95: with γλ near 1 every advantage carries the noise of how
            // rich the rest of the scene is.
            gae_lambda: 0.9,
            clip: 0.2,
            epochs: 4,
            minibatch: 64,
            steps_per_update: 512,
            entropy_coef: 0.01,
            value_coef: 0.5,
            policy_coef: 1.0,
            presence_coef: 1.0,
            max_grad_norm: 0.5,
            max_policy_lag: 4,
            seed: 0,
        }
    }
}

/// The policy network's size, and whether it consumes the CGM.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// Token width.
    pub d_model: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// Target tokens.
    pub text_tokens: usize,
    /// What the planner sees of unrevealed cells: `cgm` (DiffVAS), `revealed` (the no-CGM
    /// baseline: no reconstruction, no GR/LU rewards) or `full` (their true latents).
    pub view: View,
    /// Start from the weights of this policy checkpoint directory instead of random ones
    /// (fine-tuning; e.g. PPO from the supervised `greedy-cgm` network). Its network must have
    /// this run's shape; the optimiser, version and episode count start fresh.
    pub init_from: Option<PathBuf>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig { d_model: 64, layers: 2, heads: 4, text_tokens: 4, view: View::Cgm, init_from: None }
    }
}

/// Run length and periodic work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Training stops after this many episodes have been learned from.
    pub total_episodes: u64,
    /// Evaluate on the val split every this many updates (0: never).
    pub eval_every: u64,
    /// Episodes per category of each evaluation.
    pub eval_episodes: usize,
    /// Categories evaluated.
    pub eval_categories: Vec<String>,
    /// Budget of the evaluation episodes.
    pub eval_budget: u32,
    /// Checkpoint every this many updates (and at the end).
    pub checkpoint_every: u64,
    /// The first this share of `total_episodes` trains the network by the presence loss alone
    /// (as the `greedy-cgm` rung is trained), the rest by PPO from there: PPO from random
    /// weights learns far less in the same episodes. 0: PPO from the first episode (e.g. when
    /// `[model] init_from` already starts from a supervised network).
    pub supervised_fraction: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        ScheduleConfig {
            // About 10 minutes of the default system with the distilled sampler (~35 episodes/s
            // by `diffvas bench train`; 3000 took as long with 10-step DDIM).
            total_episodes: 20_000,
            // 200 episodes give a 95% interval of about ±0.1 at B = 5, below the gains to see;
            // a point every ~3000 episodes keeps the workers' time on training.
            eval_every: 40,
            eval_episodes: 200,
            eval_categories: ["ship", "plane", "large-vehicle"].map(String::from).to_vec(),
            eval_budget: 5,
            checkpoint_every: 5,
            // Supervision saturates the val curve within ~10,000 episodes (the greedy-cgm rung's
            // run); PPO from there gained 5–15% over the next 10,000 (the shipped diffvas run).
            supervised_fraction: 0.5,
        }
    }
}

impl ScheduleConfig {
    /// Episodes of the supervised phase.
    pub fn supervised_episodes(&self) -> u64 {
        (self.supervised_fraction * self.total_episodes as f64).round() as u64
    }
}

impl PpoConfig {
    /// These settings with only the presence loss on: what the supervised phase trains by.
    pub fn supervised(&self) -> PpoConfig {
        PpoConfig { policy_coef: 0.0, value_coef: 0.0, entropy_coef: 0.0, ..self.clone() }
    }
}

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this schema.
    #[error("{path}: {msg}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong, with line and column.
        msg: String,
    },
    /// A value is out of range.
    #[error("{0}")]
    Invalid(String),
}

impl TrainConfig {
    /// The longer preset behind the shipped results (`diffvas train --full`).
    pub fn full() -> Self {
        let mut c = TrainConfig::default();
        c.schedule.total_episodes = 60_000;
        c.schedule.eval_every = 80;
        // As long a supervised phase as the greedy-cgm rung's run (15,000 of 20,000 episodes
        // reached its best), then three times as much PPO.
        c.schedule.supervised_fraction = 0.25;
        c
    }

    /// Reads and checks a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::load_with(path, |_| {})
    }

    /// Reads a TOML file, applies `edit` (command-line flags over the file), then checks it; an
    /// error names the file.
    pub fn load_with(path: &Path, edit: impl FnOnce(&mut TrainConfig)) -> Result<Self, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
        let mut cfg: TrainConfig =
            toml::from_str(&text).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), msg: e.to_string() })?;
        edit(&mut cfg);
        cfg.validate().map_err(|e| ConfigError::Parse { path: path.to_path_buf(), msg: e.to_string() })?;
        Ok(cfg)
    }

    /// The TOML text of this configuration.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the configuration serialises")
    }

    /// Checks ranges and category names.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        let e = &self.episodes;
        if e.budget_min == 0 || e.budget_min > e.budget_max {
            return bad(format!(
                "episodes: need 1 <= budget_min <= budget_max, got {}..={}",
                e.budget_min, e.budget_max
            ));
        }
        if e.categories.is_empty() {
            return bad("episodes.categories is empty".into());
        }
        if e.dota.is_some() && e.xview.is_some() {
            return bad("episodes: dota and xview are both set; train on one dataset".into());
        }
        let (known, source): (Vec<String>, &str) = match e.real_data() {
            Some(RealData::Dota(_)) => (DOTA_CATEGORIES.iter().map(|c| c.to_string()).collect(), "a DOTA class"),
            Some(RealData::Xview(_)) => {
                (XVIEW_CLASSES.iter().map(|(_, n)| Category::new(n).to_string()).collect(), "an xView class")
            }
            None => (WORLD_CATEGORIES.iter().map(|c| c.to_string()).collect(), "drawn by the embedded world"),
        };
        for name in e.categories.iter().chain(&self.schedule.eval_categories) {
            let c = Category::new(name);
            if !known.iter().any(|k| k == c.as_str()) {
                return bad(format!("category {name:?} is not {source} (the classes are {known:?})"));
            }
        }
        for (name, rate) in [("false_negative", e.false_negative), ("false_positive", e.false_positive)] {
            if !(0.0..=1.0).contains(&rate) {
                return bad(format!("episodes.{name} = {rate} must lie in 0..=1"));
            }
        }
        if !(0.0..=MAX_SHARPNESS).contains(&e.route_sharpness) {
            return bad(format!("episodes.route_sharpness = {} must lie in 0..={MAX_SHARPNESS}", e.route_sharpness));
        }
        if !(1..=64).contains(&e.recon_samples) {
            return bad(format!("episodes.recon_samples = {} must lie in 1..=64", e.recon_samples));
        }
        if !(1..=e.concurrent_cap()).contains(&e.concurrent) || e.concurrent_cap() > MAX_IN_FLIGHT {
            return bad(format!(
                "episodes: need 1 <= concurrent <= concurrent_max <= {MAX_IN_FLIGHT}, got concurrent = {} and concurrent_max = {}",
                e.concurrent,
                e.concurrent_cap()
            ));
        }
        let p = &self.ppo;
        if p.minibatch == 0 || p.epochs == 0 || p.steps_per_update == 0 || p.lr.is_nan() || p.lr <= 0.0 {
            return bad("ppo: minibatch, epochs, steps_per_update and lr must be positive".into());
        }
        let coefs = [
            ("entropy_coef", p.entropy_coef),
            ("value_coef", p.value_coef),
            ("policy_coef", p.policy_coef),
            ("presence_coef", p.presence_coef),
        ];
        if let Some((name, v)) = coefs.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return bad(format!("ppo.{name} = {v} must be finite and >= 0"));
        }
        if p.policy_coef == 0.0 && p.presence_coef == 0.0 {
            return bad("ppo: policy_coef and presence_coef are both 0: nothing would be learned".into());
        }
        if !(0.0..=1.0).contains(&p.gamma) || !(0.0..=1.0).contains(&p.gae_lambda) {
            return bad(format!("ppo: gamma = {} and gae_lambda = {} must lie in 0..=1", p.gamma, p.gae_lambda));
        }
        if !(p.clip.is_finite() && p.clip > 0.0 && p.clip < 1.0) {
            return bad(format!("ppo.clip = {} must lie in (0, 1)", p.clip));
        }
        if !(p.max_grad_norm.is_finite() && p.max_grad_norm > 0.0) {
            return bad(format!("ppo.max_grad_norm = {} must be finite and > 0", p.max_grad_norm));
        }
        if let Err(why) = e.grid.check() {
            return bad(format!("episodes.grid: {why}"));
        }
        let cells = e.grid.cells();
        if e.budget_max as usize > cells || self.schedule.eval_budget as usize > cells {
            return bad(format!(
                "episodes.budget_max = {} and schedule.eval_budget = {} may not exceed the {} cells of the {} grid",
                e.budget_max, self.schedule.eval_budget, cells, e.grid
            ));
        }
        if !(e.cell_px.is_multiple_of(4) && (8..=256).contains(&e.cell_px)) {
            return bad(format!("episodes.cell_px = {} must be a multiple of 4 in 8..=256", e.cell_px));
        }
        if e.world_scenes < 3 {
            return bad(format!(
                "episodes.world_scenes = {} must be >= 3 (train, val and test splits)",
                e.world_scenes
            ));
        }
        let r = &self.reward;
        if let Some((name, v)) =
            [("w_as", r.w_as), ("w_gr", r.w_gr), ("w_lu", r.w_lu)].into_iter().find(|(_, v)| !v.is_finite())
        {
            return bad(format!("reward.{name} = {v} must be finite"));
        }
        let s = &self.schedule;
        if s.total_episodes == 0 {
            return bad("schedule.total_episodes must be >= 1".into());
        }
        if !(0.0..=1.0).contains(&s.supervised_fraction) {
            return bad(format!("schedule.supervised_fraction = {} must lie in 0..=1", s.supervised_fraction));
        }
        if s.supervised_fraction > 0.0 && p.presence_coef == 0.0 {
            return bad(
                "schedule.supervised_fraction > 0 trains by the presence loss, but ppo.presence_coef = 0".into()
            );
        }
        if s.eval_every > 0 && (s.eval_episodes == 0 || s.eval_budget == 0 || s.eval_categories.is_empty()) {
            return bad(format!(
                "schedule: evaluating every {} versions needs eval_episodes >= 1 (is {}), eval_budget >= 1 (is {}) \
                 and eval_categories (is {:?}); set eval_every = 0 to evaluate never",
                s.eval_every, s.eval_episodes, s.eval_budget, s.eval_categories
            ));
        }
        // Any grid and latent width will do: the check is about the network's own sizes.
        if let Err(why) = self.tcpm(1, 1, 1).check() {
            return bad(format!("model: {why}"));
        }
        Ok(())
    }

    /// The `split` scenes of this run, gridded: the embedded world's, or with `episodes.dota`
    /// (`xview`) that directory's (its unreadable files skipped, each named in a warning).
    pub fn scenes(&self, split: Split) -> Result<Vec<GriddedScene>, DataError> {
        let e = &self.episodes;
        let Some(data) = e.real_data() else { return Ok(World::new(self.world()).gridded_split(split)) };
        let world = self.world();
        let gridding = Gridding { tile: e.tile, grid: world.grid, cell_px: world.cell_px };
        let decoded = decode(&data, gridding, None, &log_progress)?;
        for skipped in &decoded.skipped {
            tracing::warn!("skipped: {skipped}");
        }
        decoded.split(split)
    }

    /// The world the episodes come from.
    pub fn world(&self) -> WorldConfig {
        let e = &self.episodes;
        WorldConfig {
            seed: e.world_seed,
            scenes: e.world_scenes,
            grid: e.grid,
            cell_px: e.cell_px,
            appearance: e.appearance,
        }
    }

    /// The policy network for `cells` cells with latents of width `latent_dim`.
    pub fn tcpm(&self, cells: usize, latent_dim: usize, text_dim: usize) -> TcpmConfig {
        let m = &self.model;
        // Under travel cost the planner is told what each cell costs to reach.
        let travel = self.episodes.cost == CostModel::Manhattan;
        TcpmConfig::new(cells, feature_width(latent_dim, travel))
            .with_text_dim(text_dim)
            .with_d_model(m.d_model)
            .with_layers(m.layers)
            .with_heads(m.heads)
            .with_text_tokens(m.text_tokens)
            .with_view(m.view)
            .with_travel(Some(travel))
    }

    /// Diffusion samples per reconstruction in force: without the CGM's samples the policy uses
    /// only latents of patches sent (revealed ones, or all for the full view), exact with one.
    pub fn recon_samples(&self) -> u8 {
        if self.model.view == View::Cgm { self.episodes.recon_samples } else { 1 }
    }

    /// The PPO settings in force after `episodes` training episodes: the presence loss alone
    /// during the supervised phase, the configured ones after it.
    pub fn ppo_at(&self, episodes: u64) -> PpoConfig {
        if episodes < self.schedule.supervised_episodes() { self.ppo.supervised() } else { self.ppo.clone() }
    }

    /// The ladder rung this run trains: its view's, or `greedy-cgm` when the presence loss
    /// alone trains the network (no policy loss, or a supervised phase the whole run long), so
    /// that it searches by its presence head and not by its untrained policy. The learner
    /// writes it into its checkpoint ([`crate::rung`]).
    pub fn rung(&self) -> Rung {
        let presence_only = self.ppo.policy_coef == 0.0 || self.schedule.supervised_fraction >= 1.0;
        Rung::trained(self.model.view, presence_only)
    }

    /// Reward weights in force: without the CGM's belief only the active-search reward exists.
    pub fn effective_reward(&self) -> RewardWeights {
        if self.model.view == View::Cgm { self.reward } else { RewardWeights { w_gr: 0.0, w_lu: 0.0, ..self.reward } }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episodes_in_flight_are_capped_at_64_unless_more_are_asked_for() {
        let mut e = EpisodeConfig::default();
        assert_eq!(e.concurrent_cap(), 64);
        e.concurrent = 100;
        assert_eq!(e.concurrent_cap(), 100, "a larger start is its own cap");
        e.concurrent_max = Some(200);
        assert_eq!(e.concurrent_cap(), 200);
        let cfg = TrainConfig { episodes: e, ..TrainConfig::default() };
        cfg.validate().unwrap();
    }

    #[test]
    fn a_typo_is_an_error_naming_the_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.toml");
        std::fs::write(&path, "[ppo]\nlearning_rate = 0.1\n").unwrap();
        let msg = TrainConfig::load(&path).unwrap_err().to_string();
        assert!(msg.contains("train.toml") && msg.contains("learning_rate"), "{msg}");
        std::fs::write(&path, "[episodes]\ncategories = [\"zebra\"]\n").unwrap();
        let msg = TrainConfig::load(&path).unwrap_err().to_string();
        assert!(msg.contains("zebra"), "{msg}");
    }

    #[test]
    fn values_that_make_training_impossible_are_named_with_their_range() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.toml");
        for (text, expected) in [
            ("[model]\nheads = 0\n", "heads"),
            ("[model]\nd_model = 0\n", "d_model"),
            ("[model]\nlayers = 33\n", "layers"),
            ("[ppo]\nclip = -0.2\n", "ppo.clip = -0.2 must lie in (0, 1)"),
            ("[ppo]\nmax_grad_norm = 0.0\n", "ppo.max_grad_norm"),
            ("[ppo]\nlr = 0.0\n", "lr must be positive"),
            ("[episodes]\nworld_scenes = 0\n", "episodes.world_scenes = 0 must be >= 3"),
            ("[episodes]\ncell_px = 18\n", "episodes.cell_px = 18 must be a multiple of 4 in 8..=256"),
            ("[episodes]\nappearance = \"sepia\"\n", "unknown variant `sepia`, expected `plain` or `randomised`"),
            ("[episodes]\nbudget_min = 0\n", "budget_min"),
            ("[episodes]\nfalse_negative = 1.5\n", "episodes.false_negative = 1.5 must lie in 0..=1"),
            ("[episodes]\nconcurrent = 0\n", "need 1 <= concurrent <= concurrent_max"),
            ("[episodes]\nconcurrent = 16\nconcurrent_max = 8\n", "got concurrent = 16 and concurrent_max = 8"),
            ("[episodes]\nconcurrent_max = 5000\n", "concurrent_max <= 1024"),
            ("[episodes]\nroute_sharpness = -1.0\n", "episodes.route_sharpness = -1 must lie in 0..=64"),
            ("[schedule]\neval_budget = 0\n", "eval_budget >= 1 (is 0)"),
            ("[schedule]\ntotal_episodes = 0\n", "total_episodes must be >= 1"),
            ("[episodes]\ngrid = { rows = 0, cols = 8 }\n", "episodes.grid: a 0x8 grid"),
            ("[episodes]\nbudget_max = 30\n", "may not exceed the 25 cells of the 5x5 grid"),
            ("[schedule]\nsupervised_fraction = 1.5\n", "schedule.supervised_fraction = 1.5 must lie in 0..=1"),
            ("[ppo]\npresence_coef = 0.0\n", "supervised_fraction > 0 trains by the presence loss"),
        ] {
            std::fs::write(&path, text).unwrap();
            let msg = TrainConfig::load(&path).unwrap_err().to_string();
            assert!(msg.contains("train.toml") && msg.contains(expected), "{text:?}: {msg}");
        }
    }

    #[test]
    fn the_supervised_phase_trains_by_the_presence_loss_alone_then_hands_over_to_ppo() {
        let mut cfg = TrainConfig::default();
        cfg.schedule.total_episodes = 1000;
        cfg.schedule.supervised_fraction = 0.4;
        assert_eq!(cfg.schedule.supervised_episodes(), 400);
        let early = cfg.ppo_at(399);
        assert_eq!((early.policy_coef, early.value_coef, early.entropy_coef), (0.0, 0.0, 0.0));
        assert_eq!((early.presence_coef, early.lr), (cfg.ppo.presence_coef, cfg.ppo.lr));
        assert_eq!(cfg.ppo_at(400), cfg.ppo, "PPO from the phase's last episode on");
        cfg.schedule.supervised_fraction = 0.0;
        assert_eq!(cfg.ppo_at(0), cfg.ppo, "no phase: PPO from the start");
        assert!(TrainConfig::full().schedule.supervised_episodes() > 0, "--full has the phase too");
    }

    #[test]
    fn partial_files_fill_in_defaults_and_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.toml");
        std::fs::write(&path, "[reward]\nw_lu = 0.2\n[model]\nview = \"revealed\"\n").unwrap();
        let cfg = TrainConfig::load(&path).unwrap();
        assert_eq!(cfg.reward.w_lu, 0.2);
        assert_eq!(cfg.reward.w_gr, RewardWeights::default().w_gr);
        assert_eq!(cfg.effective_reward().w_lu, 0.0, "no CGM, no uncertainty reward");
        assert_eq!(cfg.recon_samples(), 1, "no CGM, one sample");
        std::fs::write(&path, cfg.to_toml()).unwrap();
        assert_eq!(TrainConfig::load(&path).unwrap(), cfg);
    }

    #[test]
    fn the_grid_reaches_the_world_and_stays_out_of_the_default_text() {
        assert!(!TrainConfig::default().to_toml().contains("grid"), "5 × 5 configurations keep their old text");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.toml");
        std::fs::write(&path, "[episodes]\ngrid = { rows = 8, cols = 6 }\nbudget_max = 18\n").unwrap();
        let cfg = TrainConfig::load(&path).unwrap();
        assert_eq!(cfg.world().grid, GridSpec::new(8, 6));
        assert_eq!(cfg.world().scenes, cfg.episodes.world_scenes);
        std::fs::write(&path, cfg.to_toml()).unwrap();
        assert_eq!(TrainConfig::load(&path).unwrap(), cfg, "an 8 × 6 grid round-trips");
    }

    /// Resolution and appearance are settings of the run's world, written only when not the
    /// default (so older configurations, and the experiment cache's hashes, keep their text).
    #[test]
    fn cell_px_and_appearance_reach_the_world_and_stay_out_of_the_default_text() {
        let text = TrainConfig::default().to_toml();
        assert!(!text.contains("cell_px") && !text.contains("appearance"), "{text}");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.toml");
        std::fs::write(&path, "[episodes]\ncell_px = 32\nappearance = \"randomised\"\n").unwrap();
        let cfg = TrainConfig::load(&path).unwrap();
        assert_eq!((cfg.world().cell_px, cfg.world().appearance), (32, Appearance::Randomised));
        assert_eq!(World::new(cfg.world()).scene(0).image.dimensions(), (160, 160));
        std::fs::write(&path, cfg.to_toml()).unwrap();
        assert_eq!(TrainConfig::load(&path).unwrap(), cfg);
    }
}
