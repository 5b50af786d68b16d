//! The learner process. Zenoh's receive path only `try_send`s trajectory bytes into a bounded
//! queue (a full queue drops and counts); the trainer thread learns from it; the async side
//! publishes each new version (`CongestionControl::Block`), answers queries for the newest
//! weights and for stats, logs who joins and leaves, and evaluates on the val split.

use std::{
    collections::HashMap,
    future::Future,
    path::PathBuf,
    sync::{
        Arc, Mutex,
        atomic::Ordering,
        mpsc::{TrySendError, sync_channel},
    },
    time::Duration,
};

use diffvas_actor::{
    current_policy::{CurrentPolicy, model_of},
    eval::{EvalConfig, LearnedEvalConfig, evaluate_learned},
    recon::Reconstructor,
};
use diffvas_common::{
    category::Category,
    keys::{Keys, Role},
    model::{checkpoint::CheckpointError, device},
    msg::{PolicyWeights, decode},
    planner::{
        Mode, TrainConfig,
        checkpoint::{self, EvalPoint, FORMAT, LearnerMeta},
    },
    scene::GriddedScene,
    text::TargetEncoder,
    transport::{ReconClient, announce},
    world::{Split, World},
};
use indicatif::ProgressBar;
use tokio::sync::watch;
use zenoh::{
    Session, Wait,
    qos::CongestionControl,
    sample::{Sample, SampleKind},
};

use crate::{
    ppo::Ppo,
    trainer::{LearnerStatus, Shared, Trainer},
};

/// The learner's settings.
#[derive(Clone, Debug)]
pub struct LearnerConfig {
    /// Instance id.
    pub id: String,
    /// Run keys.
    pub keys: Keys,
    /// The run's configuration.
    pub train: TrainConfig,
    /// Checkpoint directory.
    pub dir: PathBuf,
    /// Continue from the checkpoint in `dir`.
    pub resume: bool,
    /// Latent width of the CGM the actors' reconstructions come from.
    pub latent_dim: usize,
    /// Trajectories queued beyond which new ones are dropped.
    pub queue: usize,
}

/// Why the learner stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A key could not be built.
    #[error(transparent)]
    Key(#[from] diffvas_common::keys::KeyError),
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A target category has no embedding.
    #[error(transparent)]
    Text(#[from] diffvas_common::text::TextError),
    /// Starting fresh would overwrite a checkpoint.
    #[error("{0} holds a checkpoint: pass --resume to continue it, or choose another --out")]
    WouldOverwrite(PathBuf),
    /// The trainer thread failed.
    #[error("trainer: {0}")]
    Trainer(String),
}

fn zerr(e: impl std::fmt::Display) -> LearnerError {
    LearnerError::Zenoh(e.to_string())
}

/// A fresh or resumed trainer.
fn build_trainer(cfg: &LearnerConfig) -> Result<Trainer, LearnerError> {
    let dev = device::cpu_autodiff();
    let text_dim = TargetEncoder::table_only().dim();
    let cells = cfg.train.world().grid.cells();
    let has_checkpoint = checkpoint::meta_path(&cfg.dir).exists();
    let (model_cfg, model, optimizer, meta) = if cfg.resume && has_checkpoint {
        let (model, mut meta) = checkpoint::load_policy(&cfg.dir, &dev)?;
        let optimizer = checkpoint::load_optimizer(&cfg.dir, &meta)?;
        meta.train = cfg.train.clone();
        tracing::info!(dir = %cfg.dir.display(), version = meta.version, episodes = meta.episodes, "resuming");
        (meta.model.clone(), model, Some(optimizer), meta)
    } else {
        if has_checkpoint {
            return Err(LearnerError::WouldOverwrite(cfg.dir.clone()));
        }
        dev.seed(cfg.train.ppo.seed);
        let model_cfg = cfg.train.tcpm(cells, cfg.latent_dim, text_dim);
        let meta = LearnerMeta {
            format: FORMAT,
            version: 0,
            episodes: 0,
            steps: 0,
            dropped_stale: 0,
            train_seconds: 0.0,
            model: model_cfg.clone(),
            train: cfg.train.clone(),
            history: Vec::new(),
            policy_file: String::new(),
            optimizer_file: String::new(),
        };
        (model_cfg.clone(), model_cfg.init(&dev), None, meta)
    };
    let shape = (model_cfg.cells, model_cfg.features, model_cfg.text_dim);
    let optimizer_path = cfg.dir.join(&meta.optimizer_file);
    let ppo = Ppo::new(model, shape, &cfg.train.ppo, optimizer, &dev)
        .map_err(|msg| CheckpointError::Corrupt { path: optimizer_path, msg })?;
    Ok(Trainer { ppo, dir: cfg.dir.clone(), meta })
}

/// Trains until the configured episode count (or `shutdown`); returns the final status.
pub async fn run(
    session: Session,
    cfg: LearnerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<LearnerStatus, LearnerError> {
    let mut trainer = build_trainer(&cfg)?;
    let shared = Arc::new(Shared {
        status: Mutex::new(LearnerStatus {
            version: trainer.meta.version,
            episodes: trainer.meta.episodes,
            steps: trainer.meta.steps,
            total_episodes: cfg.train.schedule.total_episodes,
            dropped_stale: trainer.meta.dropped_stale,
            history: trainer.meta.history.clone(),
            ..LearnerStatus::default()
        }),
        stop: Default::default(),
    });
    let (weights_tx, weights_rx) = watch::channel(Arc::new(trainer.weights()));
    if trainer.meta.version == 0 && !cfg.resume {
        trainer.checkpoint(&shared)?;
    }

    // Intake: the callback never blocks.
    let (tx, rx) = sync_channel::<Vec<u8>>(cfg.queue.max(1));
    let intake = {
        let shared = shared.clone();
        session
            .declare_subscriber(cfg.keys.trajectories_any())
            .callback(move |s: Sample| {
                // After training ends the trainer is gone (Disconnected): nothing to count.
                if let Err(TrySendError::Full(_)) = tx.try_send(s.payload().to_bytes().into_owned()) {
                    shared.status.lock().expect("status lock").dropped_full += 1;
                }
            })
            .await
            .map_err(zerr)?
    };
    let members = session
        .liveliness()
        .declare_subscriber(cfg.keys.alive_any())
        .history(true)
        .callback(|s: Sample| {
            let who = s.key_expr().as_str().splitn(4, '/').nth(3).unwrap_or_default().to_string();
            match s.kind() {
                SampleKind::Put => tracing::info!(%who, "joined"),
                SampleKind::Delete => tracing::info!(%who, "left"),
            }
        })
        .await
        .map_err(zerr)?;
    let newest = {
        let rx = weights_rx.clone();
        session
            .declare_queryable(cfg.keys.weights())
            .callback(move |q| {
                let bytes = rx.borrow().as_ref().clone();
                if let Err(e) = q.reply(q.key_expr().clone(), bytes).wait() {
                    tracing::warn!(error = %e, "weights reply failed");
                }
            })
            .await
            .map_err(zerr)?
    };
    let stats = {
        let shared = shared.clone();
        session
            .declare_queryable(cfg.keys.stats(Role::Learner, &cfg.id)?)
            .callback(move |q| {
                let json = serde_json::to_vec(&*shared.status.lock().expect("status lock")).expect("stats serialise");
                if let Err(e) = q.reply(q.key_expr().clone(), json).wait() {
                    tracing::warn!(error = %e, "stats reply failed");
                }
            })
            .await
            .map_err(zerr)?
    };
    let publisher = session
        .declare_publisher(cfg.keys.weights())
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(zerr)?;
    let publishing = {
        let mut rx = weights_rx.clone();
        tokio::spawn(async move {
            loop {
                let bytes = rx.borrow_and_update().clone();
                if let Err(e) = publisher.put(bytes.as_ref().clone()).await {
                    tracing::warn!(error = %e, "publishing weights failed");
                }
                if rx.changed().await.is_err() {
                    break;
                }
            }
        })
    };
    let _token = announce(&session, &cfg.keys, Role::Learner, &cfg.id).await.map_err(zerr)?;
    tracing::info!(id = %cfg.id, version = trainer.meta.version, total = cfg.train.schedule.total_episodes, "learner ready");

    let evaluator = Evaluator::new(&session, &cfg).await?;
    let trainer_thread = {
        let shared = shared.clone();
        let weights_tx = weights_tx.clone();
        tokio::task::spawn_blocking(move || trainer.run(rx, shared, weights_tx))
    };
    tokio::pin!(shutdown);
    tokio::pin!(trainer_thread);
    let every = cfg.train.schedule.eval_every;
    let version = shared.status.lock().expect("status lock").version;
    // A fresh run also evaluates its initial weights, so the curve starts at 0 episodes.
    let mut next_eval = if version == 0 { 0 } else { (version / every.max(1) + 1) * every };
    if every > 0 && version == 0 {
        let w = weights_rx.borrow().clone();
        if let Some(point) = evaluator.maybe_eval(&w, &mut next_eval, every, &shared).await {
            shared.status.lock().expect("status lock").history.push(point);
        }
    }
    let mut versions = weights_rx.clone();
    let trainer = loop {
        tokio::select! {
            _ = &mut shutdown => shared.stop.store(true, Ordering::Relaxed),
            done = &mut trainer_thread => break done.map_err(|e| LearnerError::Trainer(e.to_string()))??,
            changed = versions.changed(), if every > 0 => {
                if changed.is_err() { continue; }
                let w = versions.borrow_and_update().clone();
                if let Some(point) = evaluator.maybe_eval(&w, &mut next_eval, every, &shared).await {
                    shared.status.lock().expect("status lock").history.push(point);
                }
            }
        }
    };
    let mut trainer = trainer;
    // The final version gets an evaluation unless the periodic one already gave it one.
    let evaluated = shared.status.lock().expect("status lock").history.last().map(|p| p.version);
    if every > 0 && !shared.stop.load(Ordering::Relaxed) && evaluated != Some(trainer.meta.version) {
        let w = weights_rx.borrow().clone();
        let mut due = trainer.meta.version;
        if let Some(point) = evaluator.maybe_eval(&w, &mut due, 1, &shared).await {
            shared.status.lock().expect("status lock").history.push(point);
        }
    }
    trainer.checkpoint(&shared)?;
    shared.status.lock().expect("status lock").finished = true;
    drop((intake, members, newest, stats));
    publishing.abort();
    let status = shared.status.lock().expect("status lock").clone();
    tracing::info!(version = status.version, episodes = status.episodes, dir = %cfg.dir.display(), "learner finished");
    Ok(status)
}

/// Periodic ANT on the val split, through the run's diffusion workers.
struct Evaluator {
    client: Arc<ReconClient>,
    recon: Reconstructor,
    scenes: Vec<GriddedScene>,
    text: HashMap<Category, Vec<f32>>,
    categories: Vec<Category>,
    cfg: LearnerConfig,
}

impl Evaluator {
    async fn new(session: &Session, cfg: &LearnerConfig) -> Result<Self, LearnerError> {
        let world = World::new(cfg.train.world());
        let scenes = world.split(Split::Val).map(|i| world.gridded(i)).collect();
        let categories: Vec<Category> = cfg.train.schedule.eval_categories.iter().map(|c| Category::new(c)).collect();
        let text = TargetEncoder::new()?.embed_categories(&categories)?;
        let client = ReconClient::new(session, &cfg.keys, Duration::from_secs(5)).await.map_err(zerr)?;
        let client = Arc::new(client);
        let recon = Reconstructor::Remote(client.clone());
        Ok(Evaluator { client, recon, scenes, text, categories, cfg: cfg.clone() })
    }

    /// Evaluates `weights` if its version reached `next` (then moves `next` on by `every`).
    async fn maybe_eval(&self, weights: &[u8], next: &mut u64, every: u64, shared: &Shared) -> Option<EvalPoint> {
        let w: PolicyWeights = decode(weights).ok()?;
        if w.version < *next {
            return None;
        }
        *next = (w.version / every + 1) * every;
        if self.client.wait_for_workers(1, Duration::from_secs(60)).await == 0 {
            tracing::warn!(version = w.version, "no diffusion worker for the val evaluation; skipped");
            return None;
        }
        let (config, model) = model_of(&w, &device::cpu()).ok()?;
        let policy = CurrentPolicy::fixed(model, config, w.version, &device::cpu());
        let s = &self.cfg.train.schedule;
        let run = LearnedEvalConfig {
            name: "diffvas".into(),
            mode: Mode::Greedy,
            samples: self.cfg.train.recon_samples(),
            concurrent: 16,
        };
        let mut ant = Vec::new();
        for c in &self.categories {
            let eval = EvalConfig {
                targets: vec![c.clone()],
                budgets: vec![s.eval_budget],
                episodes: s.eval_episodes,
                cost: self.cfg.train.episodes.cost,
                options: Default::default(),
                seed: 0,
            };
            let hidden = ProgressBar::hidden();
            let report = evaluate_learned(&policy, &self.recon, &self.scenes, &self.text, &eval, &run, &hidden).await;
            match report {
                Ok(r) => ant.push(r.rows[0].ant),
                Err(e) => {
                    tracing::warn!(error = %e, "val evaluation failed");
                    return None;
                }
            }
        }
        let episodes = shared.status.lock().expect("status lock").episodes;
        tracing::info!(version = w.version, episodes, ?ant, "val ANT (B = {})", s.eval_budget);
        Some(EvalPoint { episodes, version: w.version, ant })
    }
}
