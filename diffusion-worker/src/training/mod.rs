//! Training the CGM: the patch autoencoder first, then the latent denoiser on the frozen
//! autoencoder's latents, then the one-step student distilled from the denoiser
//! ([`distill`]), with periodic atomic checkpoints and `--resume`.
//!
//! The denoiser learns what the paper's CGM learns: given a random set of k observed cells
//! (k uniform over 0..N−1), reconstruct the rest. Its loss is the v-prediction MSE on the
//! *unobserved* cells only; observed cells are given.
//!
//! Both train on the world's unbounded train stream: a pool of its scenes in which the oldest
//! `fresh_per_step` are replaced by new ones at every step, so no scene is seen for long and the
//! models cannot memorise them.

use std::path::{Path, PathBuf};

use burn::{
    optim::{AdamConfig, GradientsParams, ModuleOptimizer},
    prelude::*,
    tensor::Bytes,
};
use diffvas_common::{
    GridSpec,
    data::{DataError, Gridding, RealData, decode, log_progress},
    record::CheckpointError,
    world::{Appearance, Split, World, WorldConfig},
};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::cgm::{
    autoencoder::{PatchAutoencoder, PatchAutoencoderConfig},
    checkpoint::{self, CgmMeta, FORMAT, Models, Phase},
    denoiser::{Denoiser, DenoiserConfig},
    sampler::LatentNorm,
    schedule::{TRAIN_STEPS, alpha_bar},
};

mod distill;
mod pool;

use pool::{Observed, PoolLatents, ScenePool, TrainingScenes, encode};

/// Everything a CGM training run needs; saved inside every checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CgmTrainingConfig {
    /// Embedded-world seed.
    pub world_seed: u64,
    /// Scenes in the world's fixed splits (training draws from the train stream instead).
    pub world_scenes: usize,
    /// Train-stream scenes held at a time.
    pub pool_scenes: usize,
    /// Pool scenes replaced by new stream scenes at every optimiser step.
    pub fresh_per_step: usize,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Pixels per cell side.
    pub cell_px: usize,
    /// How the world's train scenes look (`randomised`: a colour, light, grain, blur and noise
    /// of their own each). Left out of `cgm.json` when plain.
    #[serde(skip_serializing_if = "Appearance::is_plain")]
    pub appearance: Appearance,
    /// Latent width per cell.
    pub latent_dim: usize,
    /// Autoencoder conv channels.
    pub ae_channels: usize,
    /// Autoencoder optimiser steps.
    pub ae_steps: usize,
    /// Patches per autoencoder batch.
    pub ae_batch: usize,
    /// Autoencoder learning rate.
    pub ae_lr: f64,
    /// Denoiser token width.
    pub d_model: usize,
    /// Denoiser blocks.
    pub layers: usize,
    /// Denoiser attention heads.
    pub heads: usize,
    /// Denoiser optimiser steps.
    pub dn_steps: usize,
    /// Scenes per denoiser batch.
    pub dn_batch: usize,
    /// Denoiser learning rate.
    pub dn_lr: f64,
    /// Student optimiser steps (0: no student).
    pub distill_steps: usize,
    /// Scenes per student batch.
    pub distill_batch: usize,
    /// Student learning rate.
    pub distill_lr: f64,
    /// DDIM steps of the teacher chain the student learns to land on in one.
    pub teacher_steps: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Seed for initialisation, batches and noise.
    pub seed: u64,
    /// Train on this DOTA directory's train images (the first half by name) instead of the
    /// embedded world's stream; the pool cycles through them.
    pub dota: Option<PathBuf>,
    /// Train on this xView directory's train images instead (one `.geojson`, its images).
    pub xview: Option<PathBuf>,
    /// With `dota` or `xview`: cut the images into windows of this many pixels first (0: whole
    /// images).
    pub tile: u32,
}

impl Default for CgmTrainingConfig {
    fn default() -> Self {
        CgmTrainingConfig {
            world_seed: 0,
            world_scenes: 3000,
            pool_scenes: 2000,
            fresh_per_step: 8,
            rows: 5,
            cols: 5,
            cell_px: 16,
            appearance: Appearance::Plain,
            latent_dim: 12,
            ae_channels: 32,
            ae_steps: 1500,
            ae_batch: 128,
            ae_lr: 2e-3,
            d_model: 96,
            layers: 3,
            heads: 4,
            dn_steps: 8000,
            dn_batch: 128,
            dn_lr: 5e-4,
            distill_steps: 1500,
            distill_batch: 128,
            distill_lr: 2e-4,
            teacher_steps: 10,
            checkpoint_every: 250,
            seed: 0,
            dota: None,
            xview: None,
            tile: 0,
        }
    }
}

impl CgmTrainingConfig {
    /// The grid.
    pub fn grid(&self) -> GridSpec {
        GridSpec::new(self.rows, self.cols)
    }

    /// The world the training scenes come from.
    pub fn world(&self) -> World {
        World::new(WorldConfig {
            seed: self.world_seed,
            scenes: self.world_scenes,
            grid: self.grid(),
            cell_px: self.cell_px as u32,
            appearance: self.appearance,
        })
    }

    fn autoencoder(&self) -> PatchAutoencoderConfig {
        PatchAutoencoderConfig::new()
            .with_patch_px(self.cell_px)
            .with_latent_dim(self.latent_dim)
            .with_channels(self.ae_channels)
    }

    fn denoiser(&self) -> DenoiserConfig {
        DenoiserConfig::new(self.grid().cells(), self.latent_dim)
            .with_d_model(self.d_model)
            .with_layers(self.layers)
            .with_heads(self.heads)
    }
}

/// Losses seen during a run, for logs and tests.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainingReport {
    /// Mean autoencoder loss over the first and the last 10% of this run's steps.
    pub ae_loss: Option<(f32, f32)>,
    /// The same for the denoiser.
    pub dn_loss: Option<(f32, f32)>,
    /// The same for the student.
    pub distill_loss: Option<(f32, f32)>,
    /// Id of the final checkpoint.
    pub checkpoint: String,
}

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainingError {
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The training images cannot be read.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The configuration asks for something impossible.
    #[error("CGM training configuration: {0}")]
    Invalid(String),
    /// The saved configuration cannot be read back.
    #[error("{path}: saved training configuration is invalid: {msg}")]
    Config {
        /// The checkpoint's `cgm.json`.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

/// Where the training scenes come from: the world's stream, or a real dataset's train images.
fn training_scenes(cfg: &CgmTrainingConfig) -> Result<TrainingScenes, TrainingError> {
    if cfg.dota.is_some() && cfg.xview.is_some() {
        return Err(TrainingError::Invalid("dota and xview are both set; train on one dataset".into()));
    }
    let Some(data) = RealData::from_settings(cfg.dota.as_deref(), cfg.xview.as_deref()) else {
        return Ok(TrainingScenes::Stream(cfg.world()));
    };
    let dir = data.dir();
    let gridding = Gridding { tile: cfg.tile, grid: cfg.grid(), cell_px: cfg.cell_px as u32 };
    let decoded = decode(&data, gridding, None, &log_progress)?;
    for e in &decoded.skipped {
        tracing::warn!("skipped: {e}");
    }
    let scenes = decoded.split(Split::Train)?;
    tracing::info!(dir = %dir.display(), scenes = scenes.len(), skipped = decoded.skipped.len(), "training on the real train images");
    Ok(TrainingScenes::Fixed(scenes))
}

/// Trains (or resumes) a CGM into `dir`. With `resume`, the run continues from the checkpoint
/// there with its saved configuration, except the step targets, which `cfg` may raise (a
/// finished run then trains its denoiser further). Without it, `cfg` starts a new run, and an
/// existing checkpoint in `dir` is refused rather than overwritten. `dev` is an autodiff device
/// (`DeviceChoice::open_autodiff`); the checkpoint does not depend on it.
pub fn train_cgm(
    cfg: &CgmTrainingConfig,
    dir: &Path,
    resume: bool,
    dev: &Device,
) -> Result<TrainingReport, TrainingError> {
    let (cfg, mut meta, models, optimizer_state) = if resume {
        let mut meta = checkpoint::read_meta(dir)?;
        let mut saved: CgmTrainingConfig = serde_json::from_value(meta.training.clone())
            .map_err(|e| TrainingError::Config { path: dir.join("cgm.json"), msg: e.to_string() })?;
        saved.ae_steps = cfg.ae_steps.max(meta.autoencoder_steps);
        saved.dn_steps = cfg.dn_steps;
        saved.distill_steps = cfg.distill_steps;
        // A finished run has no optimiser state to go on with: a raised target starts its
        // phase with a fresh one.
        let optimizer_state = if meta.phase == Phase::Done {
            if meta.denoiser_steps < saved.dn_steps {
                // A further-trained denoiser makes the old student stale.
                (meta.phase, meta.student_steps) = (Phase::Denoiser, 0);
            } else if meta.student_steps < saved.distill_steps {
                meta.phase = Phase::Distill;
            }
            None
        } else {
            Some(checkpoint::load_optimizer(dir, &meta)?)
        };
        meta.training = serde_json::to_value(&saved).expect("config serialises");
        let models = checkpoint::load_models(dir, &meta, dev)?;
        tracing::info!(dir = %dir.display(), id = %meta.id, phase = ?meta.phase, "resuming");
        (saved, meta, Some(models), optimizer_state)
    } else {
        if dir.join("cgm.json").exists() {
            return Err(TrainingError::Config {
                path: dir.join("cgm.json"),
                msg: "a checkpoint already exists here; pass --resume to continue it or choose another directory"
                    .into(),
            });
        }
        let meta = CgmMeta {
            format: FORMAT,
            id: String::new(),
            grid: cfg.grid(),
            autoencoder: cfg.autoencoder(),
            denoiser: cfg.denoiser(),
            norm: None,
            phase: Phase::Autoencoder,
            autoencoder_steps: 0,
            denoiser_steps: 0,
            student_steps: 0,
            training: serde_json::to_value(cfg).expect("config serialises"),
            checksums: Default::default(),
        };
        meta.check().map_err(|msg| TrainingError::Config { path: PathBuf::from("the training configuration"), msg })?;
        (cfg.clone(), meta, None, None)
    };
    dev.seed(cfg.seed ^ (meta.autoencoder_steps + meta.denoiser_steps + meta.student_steps) as u64);
    let Models { autoencoder: mut ae, denoiser: mut dn, mut student } = models.unwrap_or_else(|| Models {
        autoencoder: meta.autoencoder.init(dev),
        denoiser: meta.denoiser.init(dev),
        student: None,
    });
    // The window each step sees depends only on the steps taken, so a resumed run goes on where
    // the stopped one was.
    let taken = (meta.autoencoder_steps + meta.denoiser_steps + meta.student_steps) as u64 * cfg.fresh_per_step as u64;
    let mut pool = ScenePool::new(training_scenes(&cfg)?, cfg.pool_scenes, taken);
    let mut report = TrainingReport::default();
    let mut optimizer_state = optimizer_state;

    if meta.phase == Phase::Autoencoder {
        let run = AutoencoderTraining { dn: &dn, pool: &mut pool, dir, dev };
        let (trained, losses) = run.train(&cfg, &mut meta, ae, optimizer_state.take())?;
        ae = trained;
        report.ae_loss = summarize(&losses);
        meta.phase = Phase::Denoiser;
    }
    if matches!(meta.phase, Phase::Denoiser | Phase::Distill) {
        // The frozen autoencoder's latents of the pool; the whitening is fitted once (a resumed
        // run keeps the saved one).
        let all: Vec<usize> = (0..pool.scenes.len()).collect();
        let raw = encode(&ae.valid(), &pool, &all, dev);
        let norm = meta.norm.clone().unwrap_or_else(|| LatentNorm::fit(&raw, cfg.latent_dim));
        meta.norm = Some(norm.clone());
        let mut latents = PoolLatents { values: norm.whiten_values(&raw), norm };
        if meta.phase == Phase::Denoiser {
            let run = DenoiserTraining { ae: &ae, pool: &mut pool, latents: &mut latents, dir, dev };
            let (trained, losses) = run.train(&cfg, &mut meta, dn, optimizer_state.take())?;
            dn = trained;
            report.dn_loss = summarize(&losses);
            (student, meta.phase) = (None, Phase::Distill);
        }
        if cfg.distill_steps > meta.student_steps {
            let start = student.unwrap_or_else(|| dn.clone());
            let run = distill::Distillation { ae: &ae, teacher: &dn, pool: &mut pool, latents: &mut latents, dir, dev };
            let (trained, losses) = run.train(&cfg, &mut meta, start, optimizer_state.take())?;
            student = Some(trained);
            report.distill_loss = summarize(&losses);
        }
        meta.phase = Phase::Done;
    }
    meta.id = checkpoint_id(&meta);
    checkpoint::save(dir, &meta, &ae, &dn, student.as_ref(), &[])?;
    report.checkpoint = meta.id.clone();
    Ok(report)
}

pub(super) fn checkpoint_id(meta: &CgmMeta) -> String {
    match meta.student_steps {
        0 => format!("cgm-a{}-d{}", meta.autoencoder_steps, meta.denoiser_steps),
        s => format!("cgm-a{}-d{}-s{s}", meta.autoencoder_steps, meta.denoiser_steps),
    }
}

/// The losses of one phase, shown on a progress bar as they come (off a terminal, where the
/// bar is hidden, as a log line every `LOG_EVERY` steps).
pub(super) struct LossLog {
    bar: ProgressBar,
    losses: Vec<f32>,
    log_lines: bool,
}

const LOG_EVERY: usize = 100;

impl LossLog {
    /// A bar for `what`'s `len` steps, `done` of them already taken.
    pub(super) fn new(len: usize, done: usize, what: &str) -> Self {
        let bar = ProgressBar::new(len as u64).with_position(done as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg:>11} [{bar:40}] {pos}/{len} steps, loss {prefix} ({eta})")
                .expect("valid template"),
        );
        bar.set_message(what.to_string());
        let log_lines = !std::io::IsTerminal::is_terminal(&std::io::stderr());
        LossLog { bar, losses: Vec::new(), log_lines }
    }

    /// One step's loss.
    pub(super) fn record(&mut self, value: f32) {
        self.losses.push(value);
        self.bar.set_prefix(format!("{value:.4}"));
        self.bar.inc(1);
        if self.log_lines && self.losses.len().is_multiple_of(LOG_EVERY) {
            let recent = &self.losses[self.losses.len() - LOG_EVERY..];
            let mean = recent.iter().sum::<f32>() / LOG_EVERY as f32;
            let (step, of) = (self.bar.position(), self.bar.length().unwrap_or(0));
            tracing::info!(step, of, loss = mean, "{}", self.bar.message());
        }
    }

    /// Closes the bar, logs `what` with its step count and last loss, and returns the losses.
    pub(super) fn finish(self, what: &str, steps: usize) -> Vec<f32> {
        self.bar.finish_and_clear();
        tracing::info!(steps, loss = self.losses.last().copied().unwrap_or(f32::NAN), "{what}");
        self.losses
    }
}

/// Mean squared error of `pred` against `target` over the unobserved cells only (observed
/// cells are given, so nothing is learned from them).
///
/// # Shapes
/// `pred`, `target`: `[B, N, D]`; `mask`: `[B, N, 1]`, 1 where observed → a scalar.
pub(super) fn unobserved_mse(pred: Tensor<3>, target: Tensor<3>, mask: Tensor<3>) -> Tensor<1> {
    let d = pred.dims()[2];
    let unobserved = mask.ones_like() - mask;
    let err = (pred - target).powi_scalar(2) * unobserved.clone();
    err.sum() / (unobserved.sum().mul_scalar(d as f32) + 1e-6)
}

/// One optimiser step of `model` down `loss` at `lr`, the loss recorded in `log` (every phase
/// trains by it).
pub(super) fn descend<M: Module>(
    optim: &mut ModuleOptimizer,
    lr: f64,
    model: M,
    loss: Tensor<1>,
    log: &mut LossLog,
) -> M {
    log.record(loss.clone().into_scalar());
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    optim.step(lr, model, grads)
}

/// A fresh Adam optimiser, or the one saved in a checkpoint when resuming.
pub(super) fn adam(saved: Option<Vec<u8>>, dir: &Path) -> Result<ModuleOptimizer, TrainingError> {
    let optim = AdamConfig::new().init();
    match saved.filter(|b| !b.is_empty()) {
        None => Ok(optim),
        Some(bytes) => optim.from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| {
            TrainingError::Checkpoint(CheckpointError::Corrupt {
                path: dir.join("optimizer.bin"),
                msg: format!("not an optimiser state: {e}"),
            })
        }),
    }
}

/// What the autoencoder phase reads and moves on (as [`DenoiserTraining`] for the next phase).
struct AutoencoderTraining<'a> {
    /// The untrained denoiser (saved with every checkpoint).
    dn: &'a Denoiser,
    /// Training scenes.
    pool: &'a mut ScenePool,
    /// Checkpoint directory.
    dir: &'a Path,
    /// The autodiff device it trains on.
    dev: &'a Device,
}

impl AutoencoderTraining<'_> {
    /// Trains `ae` until `meta.autoencoder_steps` reaches `cfg.ae_steps`; returns it with its losses.
    fn train(
        self,
        cfg: &CgmTrainingConfig,
        meta: &mut CgmMeta,
        mut ae: PatchAutoencoder,
        optimizer_state: Option<Vec<u8>>,
    ) -> Result<(PatchAutoencoder, Vec<f32>), TrainingError> {
        let AutoencoderTraining { dn, pool, dir, dev } = self;
        let mut optim = adam(optimizer_state, dir)?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xAE ^ meta.autoencoder_steps as u64);
        let mut log = LossLog::new(cfg.ae_steps, meta.autoencoder_steps, "autoencoder");
        let cells = cfg.grid().cells();
        while meta.autoencoder_steps < cfg.ae_steps {
            pool.refresh(cfg.fresh_per_step);
            let picks: Vec<(usize, usize)> = (0..cfg.ae_batch)
                .map(|_| (rng.random_range(0..pool.scenes.len()), rng.random_range(0..cells)))
                .collect();
            let x = pool.batch(&picks, dev);
            let loss = (ae.decode(ae.encode(x.clone())) - x).powi_scalar(2).mean();
            ae = descend(&mut optim, cfg.ae_lr, ae, loss, &mut log);
            meta.autoencoder_steps += 1;
            if meta.autoencoder_steps.is_multiple_of(cfg.checkpoint_every) {
                meta.id = checkpoint_id(meta);
                checkpoint::save(dir, meta, &ae, dn, None, &optim.into_bytes().expect("optimiser state serialises"))?;
            }
        }
        Ok((ae, log.finish("autoencoder trained", meta.autoencoder_steps)))
    }
}

/// What the denoiser phase reads and moves on (as [`distill::Distillation`] for the next phase).
struct DenoiserTraining<'a> {
    /// The frozen autoencoder (saved with every checkpoint).
    ae: &'a PatchAutoencoder,
    /// Training scenes.
    pool: &'a mut ScenePool,
    /// Their latents.
    latents: &'a mut PoolLatents,
    /// Checkpoint directory.
    dir: &'a Path,
    /// The autodiff device it trains on.
    dev: &'a Device,
}

impl DenoiserTraining<'_> {
    /// Trains `dn` until `meta.denoiser_steps` reaches `cfg.dn_steps`; returns it with its losses.
    fn train(
        self,
        cfg: &CgmTrainingConfig,
        meta: &mut CgmMeta,
        mut dn: Denoiser,
        optimizer_state: Option<Vec<u8>>,
    ) -> Result<(Denoiser, Vec<f32>), TrainingError> {
        let DenoiserTraining { ae, pool, latents, dir, dev } = self;
        let mut optim = adam(optimizer_state, dir)?;
        let (n, d, b) = (cfg.grid().cells(), cfg.latent_dim, cfg.dn_batch);
        let scenes = pool.scenes.len();
        let frozen = ae.valid();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xD0 ^ meta.denoiser_steps as u64);
        let mut log = LossLog::new(cfg.dn_steps, meta.denoiser_steps, "denoiser");
        while meta.denoiser_steps < cfg.dn_steps {
            let fresh = pool.refresh(cfg.fresh_per_step);
            latents.update(&frozen, pool, &fresh, dev);
            let batch = DenoiserBatch::sample(&latents.values, scenes, n, d, b, &mut rng);
            let t = |v: Vec<f32>, width: usize| Tensor::<3>::from_data(TensorData::new(v, [b, n, width]), dev);
            let (noisy, observed, mask, target) =
                (t(batch.noisy, d), t(batch.observed.latents, d), t(batch.observed.mask, 1), t(batch.target, d));
            let time = Tensor::<1>::from_floats(batch.t.as_slice(), dev);
            let pred = dn.forward(noisy, observed, mask.clone(), time);
            dn = descend(&mut optim, cfg.dn_lr, dn, unobserved_mse(pred, target, mask), &mut log);
            meta.denoiser_steps += 1;
            if meta.denoiser_steps.is_multiple_of(cfg.checkpoint_every) {
                meta.id = checkpoint_id(meta);
                checkpoint::save(dir, meta, ae, &dn, None, &optim.into_bytes().expect("optimiser state serialises"))?;
            }
        }
        Ok((dn, log.finish("denoiser trained", meta.denoiser_steps)))
    }
}

/// One denoiser training batch, built on the host: clean latents of random pool scenes,
/// their observations, a random step t, and the v target.
struct DenoiserBatch {
    noisy: Vec<f32>,
    observed: Observed,
    target: Vec<f32>,
    t: Vec<f32>,
}

impl DenoiserBatch {
    fn sample(latents: &[f32], scenes: usize, n: usize, d: usize, b: usize, rng: &mut ChaCha8Rng) -> Self {
        let observed = Observed::sample(latents, scenes, n, d, b, rng);
        let (mut noisy, mut target, mut t) = (Vec::with_capacity(b * n * d), Vec::with_capacity(b * n * d), Vec::new());
        for &s in &observed.scenes {
            let step = rng.random_range(0..TRAIN_STEPS);
            let ab = alpha_bar(step);
            t.push(step as f32 / TRAIN_STEPS as f32);
            for &z in &latents[s * n * d..(s + 1) * n * d] {
                let e = crate::cgm::noise::gaussian(rng);
                target.push(ab.sqrt() * e - (1.0 - ab).sqrt() * z);
                noisy.push(ab.sqrt() * z + (1.0 - ab).sqrt() * e);
            }
        }
        DenoiserBatch { noisy, observed, target, t }
    }
}

pub(super) fn summarize(losses: &[f32]) -> Option<(f32, f32)> {
    if losses.is_empty() {
        return None;
    }
    let k = (losses.len() / 10).max(1);
    let mean = |xs: &[f32]| xs.iter().sum::<f32>() / xs.len() as f32;
    Some((mean(&losses[..k]), mean(&losses[losses.len() - k..])))
}
