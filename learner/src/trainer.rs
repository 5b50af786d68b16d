//! The trainer thread: turns incoming trajectory bytes into PPO updates. It owns the network
//! and the optimiser; the async side only sees encoded weights and counters.

use std::{
    collections::VecDeque,
    path::PathBuf,
    sync::{
        Arc, Mutex,
        atomic::{AtomicBool, Ordering},
        mpsc::{Receiver, RecvTimeoutError},
    },
    time::{Duration, Instant},
};

use diffvas_actor::current_policy::weights_message;
use diffvas_common::{
    model::checkpoint::CheckpointError,
    msg::{Trajectory, decode, encode},
    planner::checkpoint::{self, EvalPoint, LearnerMeta},
};
use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use crate::ppo::{Batch, Ppo, UpdateStats};

/// What the learner reports (served as JSON, shown by `diffvas train`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct LearnerStatus {
    /// Policy version (= updates done).
    pub version: u64,
    /// Episodes learned from.
    pub episodes: u64,
    /// Environment steps learned from.
    pub steps: u64,
    /// Episodes the run trains for.
    pub total_episodes: u64,
    /// Trajectories dropped: older than `max_policy_lag` versions.
    pub dropped_stale: u64,
    /// Trajectories dropped: undecodable or not fitting the network.
    pub dropped_bad: u64,
    /// Trajectories dropped because the intake queue was full.
    pub dropped_full: u64,
    /// Mean targets found by the last 100 training episodes (sampled actions).
    pub recent_found: f64,
    /// Episodes received per actor.
    pub per_actor: std::collections::BTreeMap<String, u64>,
    /// Losses of the last update.
    pub last_update: UpdateStats,
    /// Periodic val-split evaluations.
    pub history: Vec<EvalPoint>,
    /// Whether training has finished.
    pub finished: bool,
}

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
    /// Set to stop the trainer early.
    pub stop: AtomicBool,
}

impl Trainer {
    /// Encoded weights of the current network.
    pub fn weights(&self) -> Vec<u8> {
        encode(&weights_message(self.meta.version, &self.meta.model, &self.ppo.model))
    }

    /// Writes a checkpoint of the current state (with the shared history).
    pub fn checkpoint(&mut self, shared: &Shared) -> Result<(), CheckpointError> {
        self.meta.history = shared.status.lock().expect("status lock").history.clone();
        checkpoint::save(&self.dir, &self.meta, &self.ppo.model, &self.ppo.optimizer_bytes())
    }

    /// Learns from `rx` until `total_episodes` or a stop; every new version's weights go to
    /// `weights`. Returns the trainer for the final checkpoint.
    pub fn run(
        mut self,
        rx: Receiver<Vec<u8>>,
        shared: Arc<Shared>,
        weights: watch::Sender<Arc<Vec<u8>>>,
    ) -> Result<Self, CheckpointError> {
        let p = self.meta.train.ppo.clone();
        let s = self.meta.train.schedule.clone();
        let mut batch = Batch::default();
        let mut batch_episodes = 0u64;
        let mut recent: VecDeque<f64> = VecDeque::new();
        let mut started = Instant::now();
        while self.meta.episodes < s.total_episodes && !shared.stop.load(Ordering::Relaxed) {
            let bytes = match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(b) => b,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let t = match decode::<Trajectory>(&bytes) {
                Ok(t) if self.ppo.fits(&t) => t,
                Ok(t) => {
                    tracing::warn!(actor = %t.actor, "dropped a trajectory that does not fit the network");
                    shared.status.lock().expect("status lock").dropped_bad += 1;
                    continue;
                }
                Err(e) => {
                    tracing::warn!(error = %e, "dropped a bad trajectory message");
                    shared.status.lock().expect("status lock").dropped_bad += 1;
                    continue;
                }
            };
            if self.meta.version.saturating_sub(t.policy_version) > p.max_policy_lag {
                self.meta.dropped_stale += 1;
                shared.status.lock().expect("status lock").dropped_stale += 1;
                continue;
            }
            batch.push(&t, p.gamma, p.gae_lambda);
            batch_episodes += 1;
            recent.push_back(f64::from(t.found));
            if recent.len() > 100 {
                recent.pop_front();
            }
            {
                let mut st = shared.status.lock().expect("status lock");
                *st.per_actor.entry(t.actor.clone()).or_default() += 1;
                st.recent_found = recent.iter().sum::<f64>() / recent.len() as f64;
            }
            if batch.len < p.steps_per_update {
                continue;
            }
            let stats = self.ppo.update(&batch);
            self.meta.version += 1;
            self.meta.episodes += batch_episodes;
            self.meta.steps += batch.len as u64;
            self.meta.train_seconds += started.elapsed().as_secs_f64();
            started = Instant::now();
            batch = Batch::default();
            batch_episodes = 0;
            tracing::info!(
                version = self.meta.version,
                episodes = self.meta.episodes,
                entropy = format!("{:.3}", stats.entropy),
                kl = format!("{:.4}", stats.approx_kl),
                value_loss = format!("{:.3}", stats.value_loss),
                "PPO update"
            );
            weights.send_replace(Arc::new(self.weights()));
            {
                let mut st = shared.status.lock().expect("status lock");
                st.version = self.meta.version;
                st.episodes = self.meta.episodes;
                st.steps = self.meta.steps;
                st.last_update = stats;
            }
            if s.checkpoint_every > 0 && self.meta.version.is_multiple_of(s.checkpoint_every) {
                self.checkpoint(&shared)?;
            }
        }
        self.meta.train_seconds += started.elapsed().as_secs_f64();
        Ok(self)
    }
}
