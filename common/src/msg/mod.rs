//! Wire messages: plain, versioned serde structs, with no Zenoh in sight (the transport sends
//! the bytes [`codec`] makes). Every message type implements [`Message`]: a kind tag, a schema
//! version and a size bound, all checked on decode.
//!
//! Bump a message's `VERSION` whenever its fields change: peers running older code then drop
//! it with a clear [`MsgError::Version`] instead of misreading it.
//!
//! Decoding only proves a message is well formed; [`validate`] checks it against what the
//! receiver expects (shapes, finite numbers, versions) before anything uses it, and
//! [`weights`] turns a [`PolicyWeights`] into a network and back.

pub mod codec;
pub mod validate;
pub mod weights;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize, de::DeserializeOwned};

pub use codec::{MsgError, decode, encode};

use crate::grid::GridSpec;

/// A type that crosses the network.
pub trait Message: Serialize + DeserializeOwned {
    /// Tag that tells message types apart on the wire.
    const KIND: u8;
    /// Schema version of this type.
    const VERSION: u16;
    /// Largest encoded size accepted; bigger payloads are refused before decoding.
    const MAX_BYTES: usize;
    /// Name for logs.
    const NAME: &'static str;
}

/// One observed cell sent for reconstruction: its index and RGB patch (`cell_px² × 3` bytes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservedPatch {
    /// Cell index.
    pub cell: u16,
    /// Row-major RGB pixels of the cell.
    pub rgb: Vec<u8>,
}

/// Actor → diffusion worker: reconstruct the scene from the patches seen so far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReconRequest {
    /// Requester-chosen id, echoed in the reply.
    pub request_id: u64,
    /// The grid.
    pub grid: GridSpec,
    /// Pixels per cell side of the patches.
    pub cell_px: u16,
    /// Observed cells.
    pub observed: Vec<ObservedPatch>,
    /// Diffusion samples to draw (their spread is the uncertainty).
    pub samples: u8,
    /// Also return decoded RGB images of the mean reconstruction.
    pub decode: bool,
    /// Also return every sample's latents (planning on each sample as a possible world).
    pub return_samples: bool,
    /// Latent width the requester's policy reads: a worker whose CGM has another refuses.
    pub latent_dim: u16,
    /// Seed of the request's diffusion noise: the same request with the same seed gets the
    /// same reconstruction, whichever worker and batch serve it (reproducible evaluations).
    pub seed: u64,
}

impl Message for ReconRequest {
    const KIND: u8 = 1;
    const VERSION: u16 = 4;
    const MAX_BYTES: usize = 4 << 20;
    const NAME: &'static str = "ReconRequest";
}

/// A reconstruction: what the planner consumes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reconstruction {
    /// Latent width per cell.
    pub latent_dim: u16,
    /// Mean reconstructed latent per cell, `[cell][latent_dim]` flattened.
    pub latents: Vec<f32>,
    /// Spread of the samples per cell.
    pub uncertainty: Vec<f32>,
    /// Decoded mean image (row-major RGB), when asked for.
    pub rgb: Option<Vec<u8>>,
    /// Every sample's latents, `[sample][cell][latent_dim]` flattened, when asked for (else empty).
    pub samples: Vec<f32>,
}

/// Diffusion worker → actor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReconReply {
    /// The request's id.
    pub request_id: u64,
    /// The reconstruction, or why there is none.
    pub result: Result<Reconstruction, String>,
    /// Which CGM checkpoint answered.
    pub checkpoint: String,
}

impl Message for ReconReply {
    const KIND: u8 = 2;
    const VERSION: u16 = 2;
    const MAX_BYTES: usize = 16 << 20;
    const NAME: &'static str = "ReconReply";
}

/// One step of an episode, as the learner needs it for PPO.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryStep {
    /// Policy input features at this step (flattened).
    pub inputs: Vec<f32>,
    /// Cells that were legal (the action mask).
    pub legal: Vec<bool>,
    /// Chosen cell.
    pub action: u16,
    /// Behaviour policy's log-probability of the action.
    pub log_prob: f32,
    /// Behaviour critic's value estimate.
    pub value: f32,
    /// Reward received.
    pub reward: f32,
    /// Whether the episode ended after this step.
    pub done: bool,
    /// Under travel cost, how the cell was drawn by the routes the starts begin
    /// ([`crate::nn::routed`]); `None`: from the network's distribution itself.
    pub routed: Option<RoutedDraw>,
}

/// A draw of the first cell by the route each start begins: what the learner needs to
/// recompute its probability ([`crate::nn::routed`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoutedDraw {
    /// The exponent on each start's route mass.
    pub sharpness: f32,
    /// Per cell, the route planned from it (the cell first, then the cells flown to); empty
    /// where the cell was not legal.
    pub routes: Vec<Vec<u16>>,
}

/// Actor → learner: one finished episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Producing actor, `actor-{idx}`.
    pub actor: String,
    /// Policy version that chose the actions.
    pub policy_version: u64,
    /// Target categories.
    pub targets: Vec<String>,
    /// Text embedding of each target category, concatenated (what the policy was given).
    pub target_embedding: Vec<f32>,
    /// The episode's budget.
    pub budget: u32,
    /// Target hits of the episode (its ANT count).
    pub found: u32,
    /// Which cells hold the (first) target: training's free supervision for the presence head.
    pub target_cells: Vec<bool>,
    /// Steps in order.
    pub steps: Vec<TrajectoryStep>,
}

impl Message for Trajectory {
    const KIND: u8 = 3;
    const VERSION: u16 = 4;
    const MAX_BYTES: usize = 32 << 20;
    const NAME: &'static str = "Trajectory";
}

/// Learner → actors and evaluators: the newest policy (build it with [`weights`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyWeights {
    /// Monotonic policy version (+1 per PPO update; a resumed learner skips past the versions
    /// its stopped run may have published).
    pub version: u64,
    /// Episodes the learner had learned from when it made this version.
    pub episodes: u64,
    /// The learner has finished: no newer version will follow.
    pub last: bool,
    /// The network's hyper-parameters (`TcpmConfig` as JSON), so a receiver can build it.
    pub model: String,
    /// Serialised model record (burnpack).
    pub record: Vec<u8>,
}

impl Message for PolicyWeights {
    const KIND: u8 = 4;
    const VERSION: u16 = 3;
    const MAX_BYTES: usize = 64 << 20;
    const NAME: &'static str = "PolicyWeights";
}

/// Evaluator → learner and monitors: greedy ANT of one policy version on the val split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The evaluator, e.g. `evaluator-0`.
    pub evaluator: String,
    /// Policy version evaluated.
    pub version: u64,
    /// Episodes the learner had learned from at that version.
    pub episodes: u64,
    /// Budget of every episode.
    pub budget: u32,
    /// Episodes per category.
    pub episodes_per_category: u32,
    /// Categories, one per entry of `ant`.
    pub categories: Vec<String>,
    /// ANT per category.
    pub ant: Vec<f64>,
    /// Half-width of each ANT's 95% confidence interval.
    pub ant_ci95: Vec<f64>,
}

impl Message for Evaluation {
    const KIND: u8 = 5;
    const VERSION: u16 = 1;
    const MAX_BYTES: usize = 1 << 20;
    const NAME: &'static str = "Evaluation";
}

/// Every publication's Zenoh attachment: which run of its sender made it and its place in
/// that run's sequence, so receivers count what Zenoh lost (a `Block` put that gave up after
/// 5 s still returns Ok) and refuse replays instead of trusting every arrival.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stamp {
    /// Random per sender process start: a new value means the sender restarted.
    pub incarnation: u64,
    /// 0, 1, 2, … per publisher of that incarnation.
    pub seq: u64,
    /// The run secret's tag over key, stamp and payload ([`crate::auth`]); `None` in a run
    /// without a secret.
    pub tag: Option<[u8; TAG_BYTES]>,
}

/// Length of a [`Stamp`]'s tag (an HMAC-SHA256).
pub const TAG_BYTES: usize = 32;

impl Message for Stamp {
    const KIND: u8 = 6;
    const VERSION: u16 = 2;
    const MAX_BYTES: usize = 128;
    const NAME: &'static str = "Stamp";
}

/// Any process → monitors: one snapshot of its state, the same shape for every role, served
/// as JSON on `diffvas/<run>/stats/<role>/<id>`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RoleStats {
    /// `actor`, `evaluator`, `learner` or `diffusion-worker`.
    pub role: String,
    /// Instance id, e.g. `actor-3`.
    pub id: String,
    /// Host name of the machine it runs on.
    pub host: String,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Policy version it acts with (actors, evaluators) or has made (learner); 0 for workers.
    pub version: u64,
    /// Counters, gauges and latencies under namespaced names (`charts/episodes`,
    /// `recon/latency_p99_ms`, `losses/approx_kl`, …), so monitors need no per-role parsing.
    /// JSON has no NaN: a non-finite value goes out as `null` and reads back as NaN.
    #[serde(deserialize_with = "nullable_metrics")]
    pub metrics: BTreeMap<String, f64>,
    /// Text facts: `pid` (the process id on `host`, to find it there), the CGM checkpoint a
    /// worker serves, …
    pub labels: BTreeMap<String, String>,
}

impl RoleStats {
    /// An empty snapshot of process `id` of `role`, started at `started`.
    pub fn new(role: impl ToString, id: &str, started: std::time::Instant) -> Self {
        RoleStats {
            role: role.to_string(),
            id: id.to_string(),
            host: host_name(),
            uptime_s: started.elapsed().as_secs_f64(),
            labels: BTreeMap::from([("pid".to_string(), std::process::id().to_string())]),
            ..RoleStats::default()
        }
    }

    /// Adds a metric.
    pub fn metric(mut self, name: &str, value: f64) -> Self {
        self.metrics.insert(name.to_string(), value);
        self
    }

    /// Adds `eval/ant/<category>` for each category and its ANT (one naming for every role
    /// that reports val results).
    pub fn with_ant(mut self, categories: &[String], ant: &[f64]) -> Self {
        for (c, a) in categories.iter().zip(ant) {
            self.metrics.insert(format!("eval/ant/{c}"), *a);
        }
        self
    }

    /// A metric, 0 when absent.
    pub fn get(&self, name: &str) -> f64 {
        self.metrics.get(name).copied().unwrap_or(0.0)
    }
}

fn nullable_metrics<'de, D: serde::Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    let m = BTreeMap::<String, Option<f64>>::deserialize(d)?;
    Ok(m.into_iter().map(|(k, v)| (k, v.unwrap_or(f64::NAN))).collect())
}

/// Largest JSON stats reply a reader accepts.
pub const MAX_STATS_BYTES: usize = 1 << 20;

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown".into())
}

#[cfg(test)]
mod tests;
