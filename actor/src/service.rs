//! The actor process: follows the learner's weights, rolls out training episodes in lockstep
//! against the diffusion workers, and publishes each finished episode as a [`Trajectory`].
//! Everything on the network goes through `diffvas_common::transport`'s typed endpoints.

use std::{
    collections::{BTreeMap, HashMap, VecDeque},
    future::Future,
    sync::{Arc, Mutex},
    time::{Duration, Instant},
};

use diffvas_common::{
    category::Category,
    config::TrainConfig,
    keys::{Keys, Role},
    msg::{RoleStats, Trajectory, weights::PolicyShape},
    nn::device,
    text::TargetEncoder,
    transport::{Outbox, ReconClient, TransportError, WeightsFeed, WeightsIn, announce, serve_stats, watch_members},
    world::{Split, World},
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{
    concurrency::{ConcurrencyTuner, WorkerRate},
    current_policy::CurrentPolicy,
    lockstep::{Lockstep, LockstepConfig},
    planner::{Mode, Route},
    sampler::{EpisodeSampler, TrainScenes},
    synonyms::TargetNames,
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

/// Why an actor (or an evaluator) stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The network failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A key could not be built.
    #[error(transparent)]
    Key(#[from] diffvas_common::keys::KeyError),
    /// A category has no text embedding.
    #[error(transparent)]
    Text(#[from] diffvas_common::text::TextError),
    /// No scene holds a configured category.
    #[error("no {split} scene holds any of the categories {categories:?}")]
    NoScene {
        /// The split searched.
        split: &'static str,
        /// The categories.
        categories: Vec<String>,
    },
    /// The training scenes could not be read.
    #[error(transparent)]
    Data(#[from] diffvas_common::data::DataError),
    /// The weights feed closed before any weights fitted.
    #[error("the weights feed closed before any usable weights arrived")]
    NoWeights,
}

/// Counters served on the stats queryable.
#[derive(Default)]
struct Counters {
    episodes: u64,
    steps: u64,
    rounds: u64,
    recon_failures: u64,
    /// Trajectories published while no learner listened (dropped by Zenoh at once).
    unsent: u64,
    policy_version: u64,
    /// Episodes in flight, as tuned.
    concurrent: usize,
    recent_found: VecDeque<f64>,
    /// Episodes per target category (the sampler balances them).
    per_category: BTreeMap<String, u64>,
}

const RECENT: usize = 100;

/// Wait after a failed round, doubled per failure up to [`MAX_BACKOFF`].
const MIN_BACKOFF: Duration = Duration::from_millis(50);
const MAX_BACKOFF: Duration = Duration::from_secs(2);

/// What every actor-like process needs before its first episode: the policy's expected shape,
/// the weights feed, the worker client, and the refusal counters.
pub(crate) struct Follower {
    pub weights: WeightsIn,
    feed: Mutex<Option<WeightsFeed>>,
    pub shape: PolicyShape,
    pub client: Arc<ReconClient>,
}

impl Follower {
    pub async fn join(
        session: &diffvas_common::transport::Session,
        keys: &Keys,
        train: &TrainConfig,
    ) -> Result<Self, ActorError> {
        let shape = PolicyShape {
            cells: train.world().grid.cells(),
            text_dim: TargetEncoder::table_only().dim(),
            adopted: None,
        };
        let (weights, feed) = WeightsIn::follow(session, keys, Duration::from_secs(2)).await?;
        Ok(Follower {
            weights,
            feed: Mutex::new(Some(feed)),
            shape,
            client: Arc::new(ReconClient::new(session, keys, Duration::from_secs(5)).await?),
        })
    }

    /// Waits for a worker and the first fitting weights (once: the policy takes the feed).
    pub async fn ready(&self, id: &str) -> Option<CurrentPolicy> {
        while self.client.wait_for_workers(1, Duration::from_secs(5)).await == 0 {
            tracing::info!(%id, "no diffusion worker yet");
        }
        let feed = self.feed.lock().expect("feed lock").take()?;
        // Arrivals the policy refuses are counted with those the transport could not decode.
        CurrentPolicy::following(feed, self.shape.clone(), self.weights.refusals.clone(), &device::cpu()).await
    }

    /// Refusal and sequence-gap counts for the stats.
    pub fn refusal_metrics(&self, s: RoleStats) -> RoleStats {
        s.metric("weights/refused", self.weights.refusals.total() as f64)
            .metric("weights/gaps", self.weights.sequences.gaps() as f64)
            .metric("weights/restarts", self.weights.sequences.restarts() as f64)
            .metric("weights/resyncs", self.weights.sequences.resyncs() as f64)
            .metric("weights/skipped", self.weights.skipped.load(std::sync::atomic::Ordering::Relaxed) as f64)
            .metric("weights/unread", self.weights.unread.load(std::sync::atomic::Ordering::Relaxed) as f64)
            .metric("recon/refused", self.client.refusals.total() as f64)
            .metric("recon/suspected", self.client.suspected.load(std::sync::atomic::Ordering::Relaxed) as f64)
    }
}

/// Rolls out episodes until `shutdown` resolves; returns the final stats.
pub async fn run(
    session: diffvas_common::transport::Session,
    cfg: ActorConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<RoleStats, ActorError> {
    let started = Instant::now();
    let scenes = match cfg.train.episodes.real_data() {
        None => TrainScenes::Stream(World::new(cfg.train.world())),
        Some(_) => TrainScenes::Fixed(cfg.train.scenes(Split::Train)?.into_iter().map(Arc::new).collect()),
    };
    let mut sampler = EpisodeSampler::new(scenes, &cfg.train.episodes, ChaCha8Rng::seed_from_u64(cfg.seed))
        .ok_or_else(|| ActorError::NoScene { split: "train", categories: cfg.train.episodes.categories.clone() })?;
    let encoder = TargetEncoder::new()?;
    let text: HashMap<Category, Vec<f32>> = encoder.embed_categories(sampler.categories())?;
    let names =
        if cfg.train.episodes.synonyms { Some(TargetNames::embed(&encoder, sampler.categories())?) } else { None };

    let follower = Arc::new(Follower::join(&session, &cfg.keys, &cfg.train).await?);
    let counters = Arc::new(Mutex::new(Counters::default()));
    let _stats = {
        let (counters, id, follower) = (counters.clone(), cfg.id.clone(), follower.clone());
        let key = cfg.keys.stats(Role::Actor, &cfg.id)?;
        serve_stats(&session, key, move || stats_now(&counters, &follower, &id, started)).await?
    };
    let publisher = Outbox::<Trajectory>::declare(&session, &cfg.keys, cfg.keys.trajectories(&cfg.id)?).await?;
    let _token = announce(&session, &cfg.keys, Role::Actor, &cfg.id).await?;
    // What the actor depends on: one log line per change (e.g. the learner away and back).
    let _members = watch_members(&session, &cfg.keys, &[Role::Learner, Role::DiffusionWorker]).await?;
    tracing::info!(id = %cfg.id, categories = sampler.categories().len(), "actor waiting for weights and a diffusion worker");

    tokio::pin!(shutdown);
    let mut policy = tokio::select! {
        _ = &mut shutdown => return Ok(stats_now(&counters, &follower, &cfg.id, started)),
        p = follower.ready(&cfg.id) => p.ok_or(ActorError::NoWeights)?,
    };
    tracing::info!(id = %cfg.id, version = policy.version, "actor rolling out");

    let e = &cfg.train.episodes;
    let lock_cfg = LockstepConfig {
        mode: Mode::Sample,
        reward: cfg.train.effective_reward(),
        cost: e.cost,
        options: e.options(),
        samples: cfg.train.recon_samples(),
        concurrent: e.concurrent,
        seed: cfg.seed ^ 0x5eed,
        trace: false,
        imagine: false,
        // Training samples from the policy (under travel cost by the routes its starts begin);
        // `route` only shapes greedy choices.
        route: Route::Always,
        route_sharpness: e.route_sharpness,
    };
    let mut lockstep = Lockstep::new(&text, lock_cfg);
    if let Some(names) = &names {
        lockstep = lockstep.with_synonyms(names);
    }
    let mut tuner = ConcurrencyTuner::new(e.concurrent, e.concurrent_cap());
    let mut worker_rate = (e.concurrent_cap() > e.concurrent).then(|| WorkerRate::start(&session, &cfg.keys));
    counters.lock().expect("counters lock").concurrent = tuner.current();
    let recon = follower.client.clone();
    let mut next = || Some(sampler.draw());
    let mut backoff = MIN_BACKOFF;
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
                let failures = {
                    let mut c = counters.lock().expect("counters lock");
                    c.recon_failures += 1;
                    c.recon_failures
                };
                if failures.is_power_of_two() {
                    tracing::warn!(id = %cfg.id, %err, failures, "reconstructions failed this round");
                }
                // Back off, so that a worker that refuses everything is not asked in a tight loop.
                tokio::select! {
                    _ = &mut shutdown => break,
                    _ = tokio::time::sleep(backoff) => {}
                }
                backoff = (backoff * 2).min(MAX_BACKOFF);
                continue;
            }
        };
        backoff = MIN_BACKOFF;
        let rate = worker_rate.as_mut().and_then(WorkerRate::fresh);
        let concurrent = rate.map_or(tuner.current(), |r| tuner.window(r));
        lockstep.set_concurrent(concurrent);
        {
            let mut c = counters.lock().expect("counters lock");
            c.rounds += 1;
            c.policy_version = policy.version;
            if c.concurrent != concurrent {
                let workers_per_s = format!("{:.0}", rate.unwrap_or(0.0));
                tracing::info!(id = %cfg.id, from = c.concurrent, to = concurrent, workers_per_s, "episodes in flight");
            }
            c.concurrent = concurrent;
        }
        for f in finished {
            let traj = Trajectory {
                actor: cfg.id.clone(),
                policy_version: f.policy_version,
                targets: f.spec.targets.iter().map(ToString::to_string).collect(),
                target_embedding: f.text,
                budget: f.spec.budget,
                found: f.found,
                target_cells: f.target_cells,
                steps: f.steps,
            };
            {
                let mut c = counters.lock().expect("counters lock");
                c.episodes += 1;
                c.steps += traj.steps.len() as u64;
                *c.per_category.entry(traj.targets[0].clone()).or_default() += 1;
                c.recent_found.push_back(f64::from(f.found));
                if c.recent_found.len() > RECENT {
                    c.recent_found.pop_front();
                }
            }
            tokio::select! {
                _ = &mut shutdown => return Ok(stats_now(&counters, &follower, &cfg.id, started)),
                r = publisher.put(&traj) => r?,
            }
            counters.lock().expect("counters lock").unsent = publisher.unmatched();
        }
    }
    let stats = stats_now(&counters, &follower, &cfg.id, started);
    tracing::info!(id = %cfg.id, episodes = stats.get("charts/episodes"), "actor stopped");
    Ok(stats)
}

/// The actor's stats now, refusals included.
fn stats_now(counters: &Mutex<Counters>, follower: &Follower, id: &str, started: Instant) -> RoleStats {
    let c = counters.lock().expect("counters lock");
    let mean = c.recent_found.iter().sum::<f64>() / c.recent_found.len().max(1) as f64;
    let mut s = RoleStats::new(Role::Actor, id, started)
        .metric("charts/episodes", c.episodes as f64)
        .metric("charts/steps", c.steps as f64)
        .metric("charts/recent_found", mean)
        .metric("actor/rounds", c.rounds as f64)
        .metric("actor/concurrent", c.concurrent as f64)
        .metric("recon/failures", c.recon_failures as f64)
        .metric("trajectories/unsent", c.unsent as f64);
    for (category, n) in &c.per_category {
        s = s.metric(&format!("episodes/{category}"), *n as f64);
    }
    s.version = c.policy_version;
    follower.refusal_metrics(s)
}
