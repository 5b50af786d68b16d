//! The learner process, as SEED RL's and CleanRL's learners are: trajectories in, weights
//! out. The intake hands arrivals to the trainer thread through a bounded queue (a full queue
//! drops and counts per sender); the async side publishes each new version and serves the
//! newest, answers stats queries, logs who joins and leaves, and records the evaluators'
//! val-split results in the checkpoint. It runs no episode itself.

use std::{
    future::Future,
    path::PathBuf,
    sync::{Arc, Mutex, atomic::Ordering},
    time::{Duration, Instant},
};

use diffvas_common::{
    config::TrainConfig,
    keys::{Keys, Role},
    msg::{Evaluation, RoleStats, validate},
    nn::device::{DeviceChoice, DeviceError},
    record::CheckpointError,
    text::TargetEncoder,
    transport::{
        Inbox, Members, Session, TransportError, WeightsOut, alive, announce, serve_stats, trajectory_intake,
        watch_members,
    },
};
use tokio::sync::watch;

use crate::{
    best::{self, BestPolicy},
    checkpoint::{self, EvalPoint, LearnerMeta},
    metrics_log::MetricsLog,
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
    /// Longest the finished learner waits for an evaluator's verdict on its last version.
    pub final_eval_timeout: Duration,
    /// Where the policy trains (the actors' copies run on their own CPUs).
    pub device: DeviceChoice,
}

/// Why the learner stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The network failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A key could not be built.
    #[error(transparent)]
    Key(#[from] diffvas_common::keys::KeyError),
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Starting fresh would overwrite a checkpoint.
    #[error("{0} holds a checkpoint: pass --resume to continue it, or choose another --out")]
    WouldOverwrite(PathBuf),
    /// The trainer thread failed.
    #[error("trainer thread: {0}")]
    Trainer(#[from] tokio::task::JoinError),
    /// The device cannot be used.
    #[error(transparent)]
    Device(#[from] DeviceError),
}

/// A fresh or resumed trainer.
fn build_trainer(cfg: &LearnerConfig) -> Result<Trainer, LearnerError> {
    let dev = cfg.device.open_autodiff()?;
    tracing::info!(device = %cfg.device, "the policy trains here");
    let text_dim = TargetEncoder::table_only().dim();
    let cells = cfg.train.world().grid.cells();
    let has_checkpoint = checkpoint::meta_path(&cfg.dir).exists();
    let leftovers = checkpoint::remove_leftovers(&cfg.dir) + checkpoint::remove_leftovers(&best::best_dir(&cfg.dir));
    if leftovers > 0 {
        tracing::info!(dir = %cfg.dir.display(), leftovers, "removed temporary files a killed process left");
    }
    let (model_cfg, model, optimizer, meta) = if cfg.resume && has_checkpoint {
        let (model, mut meta) = checkpoint::load_policy(&cfg.dir, &dev)?;
        let optimizer = checkpoint::load_optimizer(&cfg.dir, &meta)?;
        let saved = meta.version;
        let published = checkpoint::published(&cfg.dir)?;
        meta.version = checkpoint::version_after_resume(saved, cfg.train.schedule.checkpoint_every, published);
        meta.train = cfg.train.clone();
        tracing::info!(
            dir = %cfg.dir.display(),
            saved_version = saved,
            published = ?published,
            version = meta.version,
            episodes = meta.episodes,
            "resuming past every version the stopped run published"
        );
        (meta.model.clone(), model, Some(optimizer), meta)
    } else {
        if has_checkpoint {
            return Err(LearnerError::WouldOverwrite(cfg.dir.clone()));
        }
        dev.seed(cfg.train.ppo.seed);
        let model_cfg = cfg.train.tcpm(cells, cfg.latent_dim, text_dim);
        let mut meta = LearnerMeta::fresh(model_cfg.clone(), cfg.train.clone());
        // A learner killed before its first checkpoint has published all the same: its actors
        // hold those versions, so the fresh weights start past them.
        if let Some(published) = checkpoint::published(&cfg.dir)? {
            meta.version = published + 1;
            tracing::info!(dir = %cfg.dir.display(), published, "no checkpoint to resume: fresh weights, past every version published");
        }
        let model = match &cfg.train.model.init_from {
            Some(dir) => checkpoint::load_initial_weights(dir, &model_cfg, &dev)?,
            None => model_cfg.init(&dev),
        };
        (model_cfg, model, None, meta)
    };
    let shape = (model_cfg.cells, model_cfg.features, model_cfg.text_dim);
    let optimizer_path = cfg.dir.join(&meta.optimizer_file);
    // A resumed run continues in the phase its episodes reached.
    let ppo = Ppo::new(model, shape, &cfg.train.ppo_at(meta.episodes), optimizer, &dev)
        .map_err(|msg| CheckpointError::corrupt(&optimizer_path, msg))?;
    Ok(Trainer { ppo, dir: cfg.dir.clone(), meta })
}

/// The learner's stats, in the one shape every role serves; `members/<role>/<id>` is 1 for
/// each process of the run alive now and 0 for each that has left (what monitors show as dead).
fn snapshot(shared: &Shared, members: &Members, id: &str, started: Instant, categories: &[String]) -> RoleStats {
    let st = shared.status.lock().expect("status lock");
    let u = &st.last_update;
    let mut s = RoleStats::new(Role::Learner, id, started)
        .metric("charts/episodes", st.episodes as f64)
        .metric("charts/steps", st.steps as f64)
        .metric("charts/recent_found", st.recent_found)
        .metric("learner/total_episodes", st.total_episodes as f64)
        .metric("learner/finished", f64::from(u8::from(st.finished)))
        .metric("learner/undone_updates", st.undone_updates as f64)
        .metric("learner/supervised", f64::from(u8::from(st.supervised)))
        .metric("intake/dropped_stale", st.dropped_stale as f64)
        .metric("weights/republished", st.republished as f64)
        .metric("intake/dropped_full", st.dropped_full.values().sum::<u64>() as f64)
        .metric("intake/refused", shared.refusals.total() as f64)
        .metric("intake/gaps", shared.sequences.gaps() as f64)
        .metric("intake/restarts", shared.sequences.restarts() as f64)
        .metric("intake/resyncs", shared.sequences.resyncs() as f64)
        .metric("evaluations/unread", shared.evaluations_unread.load(Ordering::Relaxed) as f64)
        .metric("intake/queued", st.queued as f64)
        .metric("losses/policy_loss", u.policy_loss)
        .metric("losses/value_loss", u.value_loss)
        .metric("losses/entropy", u.entropy)
        .metric("losses/approx_kl", u.approx_kl)
        .metric("losses/clip_fraction", u.clip_fraction)
        .metric("losses/explained_variance", u.explained_variance)
        .metric("charts/routed_fraction", u.routed_fraction);
    s.version = st.version;
    for (actor, n) in &st.per_actor {
        s.metrics.insert(format!("intake/episodes/{actor}"), *n as f64);
    }
    for (who, alive) in members.seen() {
        s.metrics.insert(format!("members/{who}"), f64::from(u8::from(alive)));
    }
    for (peer, n) in shared.refusals.per_peer() {
        s.metrics.insert(format!("intake/refused/{peer}"), n as f64);
    }
    for (actor, n) in &st.dropped_full {
        s.metrics.insert(format!("intake/dropped_full/{actor}"), *n as f64);
    }
    for (actor, seq) in shared.sequences.per_sender().into_iter().filter(|(_, q)| q.gaps > 0) {
        s.metrics.insert(format!("intake/gaps/{actor}"), seq.gaps as f64);
    }
    if let Some((version, score)) = shared.best.lock().expect("best lock").best() {
        s = s.metric("eval/best_version", version as f64).metric("eval/best_score", score);
    }
    match st.history.last() {
        Some(p) => s.with_ant(categories, &p.ant).metric("eval/version", p.version as f64),
        None => s,
    }
}

/// Records evaluations as they come, refusing those of versions never published.
async fn record_evaluations(inbox: Inbox<Evaluation>, shared: Arc<Shared>, recorded: watch::Sender<Option<u64>>) {
    let published = || 0..=shared.status.lock().expect("status lock").version;
    loop {
        let (peer, e) = inbox.recv(|e| validate::evaluation(e, published())).await;
        let e = match e {
            Ok(e) => e,
            Err(why) => {
                shared.refusals.refuse(&peer, "Evaluation", &why);
                continue;
            }
        };
        let mut st = shared.status.lock().expect("status lock");
        if st.history.iter().all(|p| p.version != e.version) {
            tracing::info!(version = e.version, ant = ?e.ant, "val ANT (B = {})", e.budget);
            let point = EvalPoint::from(&e);
            shared.metrics.eval(&e.categories, &point);
            st.history.push(point.clone());
            st.history.sort_by_key(|p| p.version);
            // A failed write of the best loses that copy, never the run.
            if let Err(err) = shared.best.lock().expect("best lock").judge(&point, &st.history) {
                tracing::warn!(%err, version = e.version, "the best version could not be written");
            }
        }
        recorded.send_replace(Some(e.version));
    }
}

fn finished_already_at(trainer: &Trainer, cfg: &LearnerConfig) -> bool {
    trainer.meta.episodes >= cfg.train.schedule.total_episodes
}

/// Trains until the configured episode count (or `shutdown`); returns the final stats.
pub async fn run(
    session: Session,
    cfg: LearnerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<RoleStats, LearnerError> {
    let started = Instant::now();
    let mut trainer = build_trainer(&cfg)?;
    let evaluations_in = Inbox::subscribe(&session, &cfg.keys, cfg.keys.evaluations_any(), 64).await?;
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
        refusals: Arc::default(),
        sequences: Arc::default(),
        stop: Default::default(),
        metrics: MetricsLog::open(&cfg.dir),
        best: Mutex::new(BestPolicy::new(&cfg.dir, &trainer.meta.history)),
        evaluations_unread: evaluations_in.dropped(),
    });
    trainer.offer_for_evaluation(&shared, true, finished_already_at(&trainer, &cfg));
    let finished_already = finished_already_at(&trainer, &cfg);
    let (weights_tx, weights_rx) = watch::channel(Arc::new(trainer.release(finished_already)?));
    if trainer.meta.version == 0 && !cfg.resume {
        trainer.checkpoint(&shared)?;
    }

    let intake = {
        let shared = shared.clone();
        let (refusals, sequences) = (shared.refusals.clone(), shared.sequences.clone());
        trajectory_intake(&session, &cfg.keys, cfg.queue, refusals, sequences, move |sender| {
            *shared.status.lock().expect("status lock").dropped_full.entry(sender.to_string()).or_default() += 1;
        })
        .await?
    };
    let members = Arc::new(watch_members(&session, &cfg.keys, &Role::ALL).await?);
    let _weights = WeightsOut::declare(&session, &cfg.keys, weights_rx).await?;
    let categories = cfg.train.schedule.eval_categories.clone();
    let _stats = {
        let (shared, members, id) = (shared.clone(), members.clone(), cfg.id.clone());
        serve_stats(&session, cfg.keys.stats(Role::Learner, &cfg.id)?, move || {
            snapshot(&shared, &members, &id, started, &categories)
        })
        .await?
    };
    let (recorded_tx, mut recorded) = watch::channel(None::<u64>);
    let evaluations = tokio::spawn(record_evaluations(evaluations_in, shared.clone(), recorded_tx));
    let _token = announce(&session, &cfg.keys, Role::Learner, &cfg.id).await?;
    tracing::info!(id = %cfg.id, version = trainer.meta.version, total = cfg.train.schedule.total_episodes, "learner ready");

    let trainer_thread = {
        let (shared, weights_tx) = (shared.clone(), weights_tx.clone());
        tokio::task::spawn_blocking(move || trainer.run(intake.queue, shared, weights_tx))
    };
    tokio::pin!(shutdown);
    tokio::pin!(trainer_thread);
    let mut stopped = false;
    let mut trainer = loop {
        tokio::select! {
            _ = &mut shutdown, if !stopped => {
                stopped = true;
                shared.stop.store(true, Ordering::Relaxed);
            }
            done = &mut trainer_thread => break done??,
        }
    };
    weights_tx.send_replace(Arc::new(trainer.release(true)?));
    // The last version gets its evaluation, when an evaluator is there to give it.
    let version = trainer.meta.version;
    let evaluated = |v: &Option<u64>| *v == Some(version);
    let have_it = shared.status.lock().expect("status lock").history.iter().any(|p| p.version == version);
    if !stopped
        && !have_it
        && cfg.train.schedule.eval_every > 0
        && !alive(&session, &cfg.keys, Role::Evaluator).await?.is_empty()
    {
        tracing::info!(version, "waiting for the evaluation of the last version");
        tokio::select! {
            _ = &mut shutdown => {}
            r = tokio::time::timeout(cfg.final_eval_timeout, recorded.wait_for(evaluated)) => {
                if r.is_err() {
                    tracing::warn!(version, timeout = ?cfg.final_eval_timeout, "no evaluation of the last version arrived");
                }
            }
        }
    }
    evaluations.abort();
    trainer.checkpoint(&shared)?;
    shared.status.lock().expect("status lock").finished = true;
    let stats = snapshot(&shared, &members, &cfg.id, started, &cfg.train.schedule.eval_categories);
    tracing::info!(version = stats.version, episodes = stats.get("charts/episodes"), dir = %cfg.dir.display(), "learner finished");
    Ok(stats)
}
