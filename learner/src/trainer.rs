//! The trainer thread: turns arriving trajectories into PPO updates. It owns the network and
//! the optimiser; the async side only sees encoded weights and counters. Every trajectory is
//! decoded with a bound and checked (`msg::validate::trajectory`) before it can reach a batch:
//! a refused one is counted per sender and changes nothing.

use std::{
    collections::{BTreeMap, VecDeque},
    path::PathBuf,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, Ordering},
        mpsc::RecvTimeoutError,
    },
    time::{Duration, Instant},
};

use diffvas_common::{
    msg::{PolicyWeights, Trajectory, encode, validate::Validated},
    record::CheckpointError,
    transport::{Arrival, FairReceiver, Refusals, Sequences},
};
use tokio::sync::watch;

use crate::{
    best::BestPolicy,
    checkpoint::{self, EvalPoint, LearnerMeta},
    metrics_log::MetricsLog,
    ppo::{Batch, Ppo, UpdateStats},
};

/// Least time between two publications of the same weights for actors that send stale
/// trajectories (one publication answers every such actor; one a second costs little).
const REPUBLISH_EVERY: Duration = Duration::from_secs(1);

/// What the learner reports (as `RoleStats` metrics) and keeps in its checkpoint.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnerStatus {
    /// Policy version: +1 per update, and past every version published before a resume.
    pub version: u64,
    /// Episodes learned from.
    pub episodes: u64,
    /// Environment steps learned from.
    pub steps: u64,
    /// Episodes the run trains for.
    pub total_episodes: u64,
    /// Trajectories dropped: older than `max_policy_lag` versions.
    pub dropped_stale: u64,
    /// Times the current weights were published again for actors sending stale trajectories.
    pub republished: u64,
    /// Trajectories dropped because the intake queue was full, per sender.
    pub dropped_full: BTreeMap<String, u64>,
    /// PPO updates undone because they went non-finite.
    pub undone_updates: u64,
    /// Arrivals waiting in the intake queue (as the trainer last saw it).
    pub queued: usize,
    /// Mean targets found by the last [`RECENT`] training episodes (sampled actions).
    pub recent_found: f64,
    /// Targets found by those episodes.
    pub(crate) recent: VecDeque<f64>,
    /// Episodes learned from, per actor.
    pub per_actor: BTreeMap<String, u64>,
    /// Losses of the last update.
    pub last_update: UpdateStats,
    /// Val-split evaluations received.
    pub history: Vec<EvalPoint>,
    /// Whether training has finished.
    pub finished: bool,
    /// Whether the network trains by the presence loss alone now (the supervised phase).
    pub supervised: bool,
}

/// The batch being filled and the episodes it holds.
#[derive(Default)]
struct Collecting {
    steps: Batch,
    episodes: u64,
}

impl Collecting {
    /// Adds an episode and reports it in the shared status.
    fn push(&mut self, t: &Validated<Trajectory>, gamma: f32, lambda: f32, shared: &Shared, queued: usize) {
        self.steps.push(t, gamma, lambda);
        self.episodes += 1;
        let mut st = shared.status.lock().expect("status lock");
        *st.per_actor.entry(t.actor.clone()).or_default() += 1;
        st.queued = queued;
        st.recent.push_back(f64::from(t.found));
        if st.recent.len() > RECENT {
            st.recent.pop_front();
        }
        st.recent_found = st.recent.iter().sum::<f64>() / st.recent.len() as f64;
    }
}

/// Training episodes `recent_found` averages over.
const RECENT: usize = 100;

/// Everything the trainer thread needs.
pub struct Trainer {
    /// PPO state.
    pub ppo: Ppo,
    /// Where checkpoints go.
    pub dir: PathBuf,
    /// Progress restored from a checkpoint (or fresh), with the network's hyper-parameters
    /// and the run's configuration.
    pub meta: LearnerMeta,
}

/// Shared state between the trainer thread and the async side.
pub struct Shared {
    /// Counters and history.
    pub status: Mutex<LearnerStatus>,
    /// Refused trajectories and evaluations, per sender.
    pub refusals: Arc<Refusals>,
    /// The actors' trajectory sequences (gaps: trajectories lost on the way).
    pub sequences: Arc<Sequences>,
    /// Set to stop the trainer early.
    pub stop: AtomicBool,
    /// `metrics.jsonl` beside the checkpoint.
    pub metrics: MetricsLog,
    /// The best validated version and the weights of versions awaiting evaluation.
    pub best: Mutex<BestPolicy>,
    /// Evaluations overwritten in the inbox's ring before they were examined.
    pub evaluations_unread: Arc<std::sync::atomic::AtomicU64>,
}

impl Trainer {
    /// Encoded weights of the current network; `last` once training has finished.
    pub fn weights(&self, last: bool) -> Vec<u8> {
        let m = &self.meta;
        encode(&PolicyWeights::from_model(m.version, m.episodes, last, &m.model, &self.ppo.model))
    }

    /// [`Self::weights`] to publish: the version is recorded as published first
    /// ([`checkpoint::record_published`]), so that no crash sequence resumes behind it.
    pub fn release(&self, last: bool) -> Result<Vec<u8>, CheckpointError> {
        checkpoint::record_published(&self.dir, self.meta.version)?;
        Ok(self.weights(last))
    }

    /// Hands the current weights to `best` when an evaluator will judge this version: every
    /// `eval_every`-th, the first (`start`) and the last.
    pub fn offer_for_evaluation(&self, shared: &Shared, start: bool, last: bool) {
        let every = self.meta.train.schedule.eval_every;
        if every > 0 && (start || last || self.meta.version.is_multiple_of(every)) {
            shared.best.lock().expect("best lock").offer(&self.meta, &self.ppo.model);
        }
    }

    /// Switches from the supervised phase to PPO once its episodes are done.
    fn follow_schedule(&mut self, shared: &Shared) {
        let due = self.meta.train.ppo_at(self.meta.episodes);
        if &due != self.ppo.config() {
            tracing::info!(
                version = self.meta.version,
                episodes = self.meta.episodes,
                "the supervised phase is over: PPO from here, with a fresh optimiser"
            );
            self.ppo.switch_to(&due);
        }
        shared.status.lock().expect("status lock").supervised = self.ppo.config() != &self.meta.train.ppo;
    }

    /// Writes a checkpoint of the current state (with the shared history).
    pub fn checkpoint(&mut self, shared: &Shared) -> Result<(), CheckpointError> {
        self.meta.history = shared.status.lock().expect("status lock").history.clone();
        checkpoint::save(&self.dir, &self.meta, &self.ppo.model, &self.ppo.optimizer_bytes())
    }

    /// The trajectory an arrival carries, if it decodes and fits; refusals are counted.
    fn accept(&self, a: &Arrival, shared: &Shared) -> Option<Validated<Trajectory>> {
        a.accept(self.ppo.shape(), 0..=self.meta.version)
            .map_err(|e| shared.refusals.refuse(&a.sender, "Trajectory", &e))
            .ok()
    }

    /// Learns from `queue` until `total_episodes` or a stop; every new version's weights go to
    /// `weights`. Returns the trainer for the final checkpoint. Each arrival goes through
    /// intake (checked, not stale), into the batch; a full batch is an update, then published.
    pub fn run(
        mut self,
        queue: FairReceiver<Arrival>,
        shared: Arc<Shared>,
        weights: watch::Sender<Arc<Vec<u8>>>,
    ) -> Result<Self, CheckpointError> {
        let mut batch = Collecting::default();
        let mut started = Instant::now();
        let mut republished = None;
        self.follow_schedule(&shared);
        let total = self.meta.train.schedule.total_episodes;
        while self.meta.episodes < total && !shared.stop.load(Ordering::Relaxed) {
            let arrival = match queue.recv_timeout(Duration::from_millis(100)) {
                Ok(a) => a,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let Some(t) = self.intake(&arrival, &shared, &weights, &mut republished) else { continue };
            let p = &self.meta.train.ppo;
            batch.push(&t, p.gamma, p.gae_lambda, &shared, queue.len());
            if batch.steps.len < p.steps_per_update {
                continue;
            }
            let full = std::mem::take(&mut batch);
            let Some(stats) = self.update(&full, &shared, &mut started) else { continue };
            self.publish(&stats, &shared, &weights)?;
        }
        self.meta.train_seconds += started.elapsed().as_secs_f64();
        Ok(self)
    }

    /// The trajectory of an arrival that is checked and recent enough to learn from. A stale one
    /// is dropped, and the current weights are published again for its actor: it missed the
    /// newer ones (a flood pushed them out of its ring, or Zenoh lost them), and no new version
    /// comes without fresh episodes, so a lone actor would stay stale for good.
    fn intake(
        &mut self,
        arrival: &Arrival,
        shared: &Shared,
        weights: &watch::Sender<Arc<Vec<u8>>>,
        republished: &mut Option<Instant>,
    ) -> Option<Validated<Trajectory>> {
        let t = self.accept(arrival, shared)?;
        if self.meta.version.saturating_sub(t.policy_version) <= self.meta.train.ppo.max_policy_lag {
            return Some(t);
        }
        self.meta.dropped_stale += 1;
        let mut st = shared.status.lock().expect("status lock");
        st.dropped_stale += 1;
        if republished.is_none_or(|at| at.elapsed() >= REPUBLISH_EVERY) {
            weights.send_modify(|_| {});
            *republished = Some(Instant::now());
            st.republished += 1;
        }
        None
    }

    /// One PPO update on a full batch: the new version, or `None` when it went non-finite (undone,
    /// the batch dropped with it).
    fn update(&mut self, batch: &Collecting, shared: &Shared, started: &mut Instant) -> Option<UpdateStats> {
        let stats = match self.ppo.update_finite(&batch.steps) {
            Ok(stats) => stats,
            Err(what) => {
                tracing::error!(%what, steps = batch.steps.len, "a PPO update went non-finite: undone, batch dropped");
                shared.status.lock().expect("status lock").undone_updates += 1;
                return None;
            }
        };
        let m = &mut self.meta;
        m.version += 1;
        m.episodes += batch.episodes;
        m.steps += batch.steps.len as u64;
        m.train_seconds += started.elapsed().as_secs_f64();
        *started = Instant::now();
        Some(stats)
    }

    /// Publishes the new version: its weights, its stats, its place in the schedule and, when
    /// due, a checkpoint.
    fn publish(
        &mut self,
        stats: &UpdateStats,
        shared: &Shared,
        weights: &watch::Sender<Arc<Vec<u8>>>,
    ) -> Result<(), CheckpointError> {
        tracing::info!(
            version = self.meta.version,
            episodes = self.meta.episodes,
            entropy = format!("{:.3}", stats.entropy),
            kl = format!("{:.4}", stats.approx_kl),
            value_loss = format!("{:.3}", stats.value_loss),
            presence_loss = format!("{:.3}", stats.presence_loss),
            explained_variance = format!("{:.3}", stats.explained_variance),
            "PPO update"
        );
        let finished = self.meta.episodes >= self.meta.train.schedule.total_episodes;
        weights.send_replace(Arc::new(self.release(finished)?));
        self.offer_for_evaluation(shared, false, finished);
        self.follow_schedule(shared);
        let m = &self.meta;
        shared.metrics.update(m.version, m.episodes, m.steps, m.train_seconds, stats);
        {
            let mut st = shared.status.lock().expect("status lock");
            st.version = m.version;
            st.episodes = m.episodes;
            st.steps = m.steps;
            st.last_update = stats.clone();
        }
        let every = m.train.schedule.checkpoint_every;
        if every > 0 && m.version.is_multiple_of(every) {
            self.checkpoint(shared)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use diffvas_common::transport::fair_queue;

    use diffvas_common::{
        config::TrainConfig,
        msg::{PolicyWeights, TrajectoryStep, decode, validate, weights::PolicyShape},
        nn::{device, tcpm::TcpmConfig},
    };

    use super::*;

    const CELLS: usize = 4;
    const FEATURES: usize = 11; // feature_width(1, false)
    const TEXT: usize = 3;

    fn trainer(dir: &std::path::Path, steps_per_update: usize, total: u64) -> Trainer {
        let dev = device::cpu_autodiff();
        dev.seed(4);
        let model = TcpmConfig::new(CELLS, FEATURES).with_text_dim(TEXT).with_d_model(8).with_heads(2);
        let mut train = TrainConfig::default();
        train.ppo.steps_per_update = steps_per_update;
        train.ppo.minibatch = 4;
        train.ppo.epochs = 1;
        train.ppo.max_policy_lag = 1;
        train.schedule.total_episodes = total;
        train.schedule.checkpoint_every = 0;
        let ppo = Ppo::new(model.init(&dev), (CELLS, FEATURES, TEXT), &train.ppo, None, &dev).unwrap();
        let meta = LearnerMeta::fresh(model, train);
        Trainer { ppo, dir: dir.to_path_buf(), meta }
    }

    fn episode(actor: &str, version: u64) -> Trajectory {
        let step = |action: u16, done: bool| TrajectoryStep {
            inputs: vec![0.25; CELLS * FEATURES],
            legal: vec![true; CELLS],
            action,
            log_prob: -(CELLS as f32).ln(),
            value: 0.0,
            reward: f32::from(action == 1),
            done,
            routed: None,
        };
        Trajectory {
            actor: actor.into(),
            policy_version: version,
            targets: vec!["ship".into()],
            target_embedding: vec![0.5; TEXT],
            budget: 2,
            found: 1,
            target_cells: vec![false, true, false, false],
            steps: vec![step(1, false), step(2, true)],
        }
    }

    fn shared(dir: &std::path::Path) -> Arc<Shared> {
        Arc::new(Shared {
            status: Mutex::default(),
            refusals: Arc::default(),
            sequences: Arc::default(),
            stop: AtomicBool::new(false),
            metrics: MetricsLog::open(dir),
            best: Mutex::new(BestPolicy::new(dir, &[])),
            evaluations_unread: Arc::default(),
        })
    }

    #[test]
    fn the_supervised_phase_hands_over_to_ppo_at_its_episode_count() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = trainer(dir.path(), 4, 8);
        t.meta.train.schedule.supervised_fraction = 0.5;
        let ppo = t.meta.train.ppo.clone();
        let shared = shared(dir.path());
        // Two updates of two episodes each: the fourth episode ends the phase.
        let mut supervised_after = Vec::new();
        let mut t = Some(t);
        for version in 0..2 {
            let (tx, rx) = fair_queue(64);
            let trainer = t.take().unwrap();
            let (weights_tx, _) = watch::channel(Arc::new(trainer.weights(false)));
            for _ in 0..2 {
                tx.push("in-order", Arrival::new("actor-0", encode(&episode("actor-0", version)))).unwrap();
            }
            drop(tx);
            let trainer = trainer.run(rx, shared.clone(), weights_tx).unwrap();
            supervised_after.push((trainer.ppo.config().policy_coef, shared.status.lock().unwrap().supervised));
            t = Some(trainer);
        }
        assert_eq!(supervised_after, [(0.0, true), (ppo.policy_coef, false)]);
        assert_eq!(t.unwrap().ppo.config(), &ppo);
    }

    #[test]
    fn the_contract_between_actors_and_the_learner() {
        let dir = tempfile::tempdir().unwrap();
        // Two steps per episode, four per update: every second fitting episode is a version.
        let t = trainer(dir.path(), 4, 8);
        let shared = shared(dir.path());
        let (tx, rx) = fair_queue(64);
        let (weights_tx, weights_rx) = watch::channel(Arc::new(t.weights(false)));
        // One queue key for all: the fair queue then keeps the order this contract is written in.
        let push = |a: Arrival| tx.push("in-order", a).unwrap();
        let send = |t: &Trajectory| push(Arrival::new(&t.actor, encode(t)));
        let mut wide = episode("actor-0", 0);
        wide.steps[0].inputs.push(0.0);
        let mut spoofed = episode("actor-0", 0);
        spoofed.actor = "actor-9".into();
        // Version 0: two fitting episodes and four that must be left out.
        send(&episode("actor-0", 0));
        send(&wide);
        send(&episode("actor-1", 7)); // a version never published
        push(Arrival::new("actor-0", spoofed.steps.len().to_le_bytes().to_vec())); // garbage
        push(Arrival::new("actor-0", encode(&spoofed))); // another actor's name
        send(&episode("actor-1", 0));
        // Version 1: one lagging by two versions is impossible yet; fitting ones advance it.
        send(&episode("actor-0", 1));
        send(&episode("actor-1", 1));
        // Version 2: data from version 0 now lags by 2 > max_policy_lag = 1.
        send(&episode("actor-0", 0));
        send(&episode("actor-0", 2));
        send(&episode("actor-1", 2));
        send(&episode("actor-0", 3));
        send(&episode("actor-1", 3));
        drop(tx);
        let t = t.run(rx, shared.clone(), weights_tx).unwrap();

        assert_eq!((t.meta.version, t.meta.episodes, t.meta.steps), (4, 8, 16));
        let log = std::fs::read_to_string(dir.path().join(crate::metrics_log::METRICS_FILE)).unwrap();
        assert_eq!(log.lines().count(), 4, "one metrics line per update");
        let st = shared.status.lock().unwrap();
        assert_eq!(st.dropped_stale, 1);
        assert_eq!(st.republished, 1, "the stale episode's actor is sent the current weights again");
        assert_eq!(shared.refusals.total(), 4, "{:?}", shared.refusals.per_peer());
        assert_eq!(st.per_actor["actor-0"] + st.per_actor["actor-1"], 8);
        // The newest weights are the last version, flagged as such, and load where an actor of
        // this grid and text width would load them.
        let w: PolicyWeights = decode(&weights_rx.borrow()).unwrap();
        assert_eq!((w.version, w.episodes, w.last), (4, 8, true));
        let shape = PolicyShape { cells: CELLS, text_dim: TEXT, adopted: Some(t.meta.model.clone()) };
        validate::weights(w, Some(3)).unwrap().to_model(&shape, &device::cpu()).unwrap();
    }
}
