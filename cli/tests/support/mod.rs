//! What the in-process tests share: tiny configurations, roles as tasks on their own loopback
//! sessions, and a rogue's way of publishing raw payloads.

use std::{future::Future, path::Path, time::Duration};

use diffvas_actor::service::{self as actor, ActorConfig};
use diffvas_common::{
    GridSpec,
    config::TrainConfig,
    keys::Keys,
    msg::{RoleStats, Stamp, encode},
    nn::device::{self, DeviceChoice},
    transport::{Endpoints, Session, listening_locators, open},
};
use diffvas_diffusion_worker::{
    cgm::{Cgm, Sampler, autoencoder::PatchAutoencoderConfig, denoiser::DenoiserConfig},
    service::{self as worker, WorkerConfig},
};
use diffvas_learner::service::{self as learner, LearnerConfig};
use tokio::{sync::oneshot, task::JoinHandle, time::timeout};
use zenoh::{pubsub::Publisher, qos::CongestionControl};

/// Bound on every await.
pub const T: Duration = Duration::from_secs(300);

pub fn tiny_train(total: u64) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.episodes.world_scenes = 80;
    c.episodes.concurrent = 4;
    c.episodes.recon_samples = 2;
    c.episodes.budget_min = 2;
    c.episodes.budget_max = 4;
    c.ppo.steps_per_update = 24;
    c.ppo.minibatch = 12;
    c.ppo.epochs = 1;
    c.model.d_model = 16;
    c.model.layers = 1;
    c.model.heads = 2;
    c.schedule.total_episodes = total;
    c.schedule.eval_every = 2;
    c.schedule.eval_episodes = 2;
    c.schedule.checkpoint_every = 1;
    c.validate().unwrap();
    c
}

pub fn tiny_cgm(grid: GridSpec, latent_dim: usize) -> Cgm {
    let dev = device::cpu();
    dev.seed(3);
    let ae = PatchAutoencoderConfig::new().with_latent_dim(latent_dim).with_channels(8);
    let dn = DenoiserConfig::new(grid.cells(), latent_dim).with_d_model(16).with_layers(1).with_heads(2);
    // The untrained CGM has a student: one network evaluation per sample keeps the test quick.
    let mut cgm = Cgm::untrained(grid, &ae, &dn, &dev);
    cgm.set_sampler(Sampler::Distilled).unwrap();
    cgm
}

/// A role running as a task on its own session, stopped through `stop`.
pub struct Running {
    pub stop: Option<oneshot::Sender<()>>,
    pub done: JoinHandle<RoleStats>,
}

impl Running {
    pub async fn stop(mut self) -> RoleStats {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        timeout(T, self.done).await.expect("the role stops").expect("the role task ends")
    }
}

pub fn spawn<F, E>(session: Session, role: impl FnOnce(Session, oneshot::Receiver<()>) -> F) -> Running
where
    F: Future<Output = Result<RoleStats, E>> + Send + 'static,
    E: std::fmt::Debug,
{
    let (stop, stopped) = oneshot::channel();
    let fut = role(session.clone(), stopped);
    let done = tokio::spawn(async move {
        let stats = fut.await.expect("the role runs without error");
        session.close().await.expect("the session closes");
        stats
    });
    Running { stop: Some(stop), done }
}

pub async fn peer(hub: &[String]) -> Session {
    timeout(T, open(&Endpoints::loopback_peer_of(hub))).await.unwrap().unwrap()
}

/// The learner, for a CGM of latent width 8, on the session the others connect to (the hub);
/// returns it and the hub's locators.
pub async fn start_learner(keys: &Keys, train: &TrainConfig, dir: &Path) -> (Running, Vec<String>) {
    let session = timeout(T, open(&Endpoints::loopback_listener())).await.unwrap().unwrap();
    let hub = listening_locators(&session).await;
    let cfg = LearnerConfig {
        id: "learner-0".into(),
        keys: keys.clone(),
        train: train.clone(),
        dir: dir.to_path_buf(),
        resume: false,
        latent_dim: 8,
        queue: 1024,
        final_eval_timeout: T,
        device: DeviceChoice::Cpu,
    };
    (spawn(session, |s, stop| learner::run(s, cfg, async move { drop(stop.await) })), hub)
}

/// A diffusion worker serving a tiny CGM of `latent_dim`, joined to `hub`.
pub async fn start_worker(keys: &Keys, hub: &[String], grid: GridSpec, latent_dim: usize) -> Running {
    let cfg = worker_config(keys, "diffusion-worker-0");
    spawn(peer(hub).await, |s, stop| worker::run(s, cfg, tiny_cgm(grid, latent_dim), async move { drop(stop.await) }))
}

/// Actor `id` of the run, joined to `hub`.
pub async fn start_actor(keys: &Keys, train: &TrainConfig, hub: &[String], id: &str, seed: u64) -> Running {
    let cfg = actor_config(keys, train, id, seed);
    spawn(peer(hub).await, |s, stop| actor::run(s, cfg, async move { drop(stop.await) }))
}

pub fn worker_config(keys: &Keys, id: &str) -> WorkerConfig {
    WorkerConfig {
        id: id.into(),
        keys: keys.clone(),
        max_batch: 16,
        max_wait: Duration::from_millis(2),
        queue: 256,
        checkpoint: format!("tiny-{id}"),
    }
}

pub fn actor_config(keys: &Keys, train: &TrainConfig, id: &str, seed: u64) -> ActorConfig {
    ActorConfig { id: id.into(), keys: keys.clone(), train: train.clone(), seed }
}

/// A rogue's stamp (the attachment every publication carries): well formed, so that what it
/// sends is judged on its content.
pub fn stamp(seq: u64) -> Vec<u8> {
    encode(&Stamp { incarnation: 0xbad, seq, tag: None })
}

/// A `Block` publisher on `key`, returned once a subscriber matches it (puts before that
/// would go nowhere).
pub async fn matched_publisher(session: &Session, key: String) -> Publisher<'static> {
    let publisher = session.declare_publisher(key).congestion_control(CongestionControl::Block).await.unwrap();
    timeout(T, async {
        while !publisher.matching_status().await.unwrap().matching() {
            tokio::task::yield_now().await;
        }
    })
    .await
    .expect("someone subscribes");
    publisher
}
