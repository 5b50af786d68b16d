//! The actor process: follows the learner's weights, rolls out training episodes in lockstep
//! against the diffusion workers, and publishes each finished episode as a [`Trajectory`].
//!
//! Zenoh callbacks here only decode and hand over (weights into a `watch`); the rollout runs
//! on the async task, and trajectories go out with `CongestionControl::Block`, so a slow
//! learner slows actors down instead of losing data.

use std::{
    collections::{BTreeMap, HashMap, VecDeque},
    future::Future,
    sync::{Arc, Mutex},
    time::{Duration, Instant},
};

use diffvas_common::{
    category::Category,
    keys::{Keys, Role},
    model::device,
    msg::{PolicyWeights, RoleStats, Trajectory, decode, encode},
    planner::{Mode, TrainConfig},
    text::TargetEncoder,
    transport::{ReconClient, announce},
    world::{Split, World},
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tokio::sync::watch;
use zenoh::{Session, Wait, qos::CongestionControl, query::ConsolidationMode, sample::Sample};

use crate::{
    current_policy::{CurrentPolicy, WeightsFeed},
    lockstep::{Lockstep, LockstepConfig},
    recon::Reconstructor,
    sampler::EpisodeSampler,
};

/// One actor's settings.
#[derive(Clone, Debug)]
pub struct ActorConfig {
    /// Instance id, e.g. `actor-0`.
    pub id: String,
    /// Run keys.
    pub keys: Keys,
    /// The run's training configuration.
    pub train: TrainConfig,
    /// Seed of this actor's episodes and action sampling.
    pub seed: u64,
}

/// Why an actor stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A key could not be built.
    #[error(transparent)]
    Key(#[from] diffvas_common::keys::KeyError),
    /// A category has no text embedding.
    #[error(transparent)]
    Text(#[from] diffvas_common::text::TextError),
    /// No train scene holds a configured category.
    #[error("no train scene holds any of the categories {0:?}")]
    NoScene(Vec<String>),
}

fn zerr(e: impl std::fmt::Display) -> ActorError {
    ActorError::Zenoh(e.to_string())
}

/// Counters served on the stats queryable.
#[derive(Default)]
struct Counters {
    episodes: u64,
    steps: u64,
    rounds: u64,
    recon_failures: u64,
    policy_version: u64,
    recent_found: VecDeque<f64>,
}

const RECENT: usize = 100;

impl Counters {
    fn snapshot(&self, id: &str, started: Instant) -> RoleStats {
        let mean = self.recent_found.iter().sum::<f64>() / self.recent_found.len().max(1) as f64;
        let metrics = BTreeMap::from([
            ("episodes".to_string(), self.episodes as f64),
            ("steps".to_string(), self.steps as f64),
            ("rounds".to_string(), self.rounds as f64),
            ("recon_failures".to_string(), self.recon_failures as f64),
            ("policy_version".to_string(), self.policy_version as f64),
            ("charts/recent_found".to_string(), mean),
        ]);
        RoleStats {
            role: Role::Actor.to_string(),
            id: id.to_string(),
            uptime_s: started.elapsed().as_secs_f64(),
            metrics,
        }
    }
}

/// Subscribes to the run's policy weights: the callback decodes (a bad message is logged and
/// dropped) and keeps the newest version in the returned feed.
pub async fn subscribe_weights(
    session: &Session,
    keys: &Keys,
) -> Result<(zenoh::pubsub::Subscriber<()>, watch::Sender<Option<Arc<PolicyWeights>>>, WeightsFeed), ActorError> {
    let (tx, rx) = watch::channel(None::<Arc<PolicyWeights>>);
    let sender = tx.clone();
    let sub = session
        .declare_subscriber(keys.weights())
        .callback(move |s: Sample| offer_weights(&sender, &s.payload().to_bytes()))
        .await
        .map_err(zerr)?;
    Ok((sub, tx, rx))
}

fn offer_weights(tx: &watch::Sender<Option<Arc<PolicyWeights>>>, bytes: &[u8]) {
    match decode::<PolicyWeights>(bytes) {
        Ok(w) => {
            tx.send_if_modified(|cur| {
                let newer = cur.as_ref().is_none_or(|c| w.version > c.version);
                if newer {
                    *cur = Some(Arc::new(w));
                }
                newer
            });
        }
        Err(e) => tracing::warn!(error = %e, "dropped a bad weights message"),
    }
}

/// Asks the learner for its current weights until some have arrived (by reply or by the
/// subscription), so an actor that starts late or restarts picks up the newest policy.
async fn fetch_weights(session: &Session, keys: &Keys, tx: &watch::Sender<Option<Arc<PolicyWeights>>>) {
    while tx.borrow().is_none() {
        // Each query waits up to 2 s for a reply; a failing session leaves it to the subscription.
        let replies = match session
            .get(keys.weights())
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(2))
            .await
        {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!(error = %e, "cannot query the learner's weights; waiting for a publication");
                return;
            }
        };
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                offer_weights(tx, &sample.payload().to_bytes());
            }
        }
    }
}

/// Rolls out episodes until `shutdown` resolves; returns the final counters.
pub async fn run(
    session: Session,
    cfg: ActorConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<RoleStats, ActorError> {
    let started = Instant::now();
    let world = World::new(cfg.train.world());
    let scenes: Vec<_> = world.split(Split::Train).map(|i| world.gridded(i)).collect();
    let mut sampler = EpisodeSampler::new(&scenes, &cfg.train.episodes, ChaCha8Rng::seed_from_u64(cfg.seed))
        .ok_or_else(|| ActorError::NoScene(cfg.train.episodes.categories.clone()))?;
    let categories: Vec<Category> = cfg.train.episodes.categories.iter().map(|c| Category::new(c)).collect();
    let text: HashMap<Category, Vec<f32>> = TargetEncoder::new()?.embed_categories(&categories)?;

    let counters = Arc::new(Mutex::new(Counters::default()));
    let stats = {
        let (counters, id) = (counters.clone(), cfg.id.clone());
        session
            .declare_queryable(cfg.keys.stats(Role::Actor, &cfg.id)?)
            .callback(move |q| {
                let snap = counters.lock().expect("counters lock").snapshot(&id, started);
                let json = serde_json::to_vec(&snap).expect("stats serialise");
                if let Err(e) = q.reply(q.key_expr().clone(), json).wait() {
                    tracing::warn!(error = %e, "stats reply failed");
                }
            })
            .await
            .map_err(zerr)?
    };
    let publisher = session
        .declare_publisher(cfg.keys.trajectories(&cfg.id)?)
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(zerr)?;
    let client = Arc::new(ReconClient::new(&session, &cfg.keys, Duration::from_secs(5)).await.map_err(zerr)?);
    let _token = announce(&session, &cfg.keys, Role::Actor, &cfg.id).await.map_err(zerr)?;
    let (_weights_sub, weights_tx, feed) = subscribe_weights(&session, &cfg.keys).await?;
    tracing::info!(id = %cfg.id, scenes = scenes.len(), "actor waiting for weights and a diffusion worker");

    tokio::pin!(shutdown);
    let dev = device::cpu();
    let ready = async {
        fetch_weights(&session, &cfg.keys, &weights_tx).await;
        while client.wait_for_workers(1, Duration::from_secs(5)).await == 0 {
            tracing::info!(id = %cfg.id, "no diffusion worker yet");
        }
        CurrentPolicy::following(feed, &dev).await
    };
    let mut policy = tokio::select! {
        _ = &mut shutdown => return Ok(counters.lock().expect("counters lock").snapshot(&cfg.id, started)),
        p = ready => p.ok_or_else(|| ActorError::Zenoh("the weights feed closed".into()))?,
    };
    tracing::info!(id = %cfg.id, version = policy.version, "actor rolling out");

    let e = &cfg.train.episodes;
    let lock_cfg = LockstepConfig {
        mode: Mode::Sample,
        reward: cfg.train.effective_reward(),
        cost: e.cost,
        options: Default::default(),
        samples: cfg.train.recon_samples(),
        concurrent: e.concurrent,
        seed: cfg.seed ^ 0x5eed,
    };
    let mut lockstep = Lockstep::new(&scenes, &text, lock_cfg);
    let recon = Reconstructor::Remote(client);
    let mut next = || Some(sampler.draw());
    loop {
        policy.refresh();
        let round = tokio::select! {
            _ = &mut shutdown => break,
            r = lockstep.round(&policy, &recon, &mut next) => r,
        };
        let finished = match round {
            Ok(f) => f,
            Err(err) => {
                // Episodes in flight keep their state; the next round asks again.
                tracing::warn!(id = %cfg.id, %err, "reconstructions failed this round");
                counters.lock().expect("counters lock").recon_failures += 1;
                continue;
            }
        };
        {
            let mut c = counters.lock().expect("counters lock");
            c.rounds += 1;
            c.policy_version = policy.version;
        }
        for f in finished {
            let traj = Trajectory {
                actor: cfg.id.clone(),
                policy_version: f.policy_version,
                targets: f.spec.targets.iter().map(ToString::to_string).collect(),
                target_embedding: f.text,
                budget: f.spec.budget,
                found: f.found,
                steps: f.steps,
            };
            {
                let mut c = counters.lock().expect("counters lock");
                c.episodes += 1;
                c.steps += traj.steps.len() as u64;
                c.recent_found.push_back(f64::from(f.found));
                if c.recent_found.len() > RECENT {
                    c.recent_found.pop_front();
                }
            }
            tokio::select! {
                _ = &mut shutdown => return Ok(counters.lock().expect("counters lock").snapshot(&cfg.id, started)),
                r = publisher.put(encode(&traj)) => r.map_err(zerr)?,
            }
        }
    }
    drop(stats);
    let snap = counters.lock().expect("counters lock").snapshot(&cfg.id, started);
    tracing::info!(id = %cfg.id, episodes = snap.metrics["episodes"], "actor stopped");
    Ok(snap)
}
