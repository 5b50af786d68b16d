//! Wire messages: plain, versioned serde structs, with no Zenoh in sight (the transport sends
//! the bytes [`codec`] makes). Every message type implements [`Message`]: a kind tag, a schema
//! version and a size bound, all checked on decode.
//!
//! Bump a message's `VERSION` whenever its fields change: peers running older code then drop
//! it with a clear [`MsgError::Version`] instead of misreading it.

pub mod codec;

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
}

impl Message for ReconRequest {
    const KIND: u8 = 1;
    const VERSION: u16 = 1;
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
    const VERSION: u16 = 1;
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
    /// Steps in order.
    pub steps: Vec<TrajectoryStep>,
}

impl Message for Trajectory {
    const KIND: u8 = 3;
    const VERSION: u16 = 2;
    const MAX_BYTES: usize = 32 << 20;
    const NAME: &'static str = "Trajectory";
}

/// Learner → actors: the newest policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyWeights {
    /// Monotonic policy version.
    pub version: u64,
    /// The network's hyper-parameters (`TcpmConfig` as JSON), so a receiver can build it.
    pub model: String,
    /// Serialised model record (burnpack).
    pub record: Vec<u8>,
}

impl Message for PolicyWeights {
    const KIND: u8 = 4;
    const VERSION: u16 = 2;
    const MAX_BYTES: usize = 64 << 20;
    const NAME: &'static str = "PolicyWeights";
}

/// Any role → monitors: a snapshot of a process's counters (also served as JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoleStats {
    /// `actor`, `learner` or `diffusion-worker`.
    pub role: String,
    /// Instance id, e.g. `actor-3`.
    pub id: String,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Named counters and gauges (cleanrl-style names: `charts/episodic_return`).
    pub metrics: std::collections::BTreeMap<String, f64>,
}

impl Message for RoleStats {
    const KIND: u8 = 5;
    const VERSION: u16 = 1;
    const MAX_BYTES: usize = 1 << 20;
    const NAME: &'static str = "RoleStats";
}

#[cfg(test)]
mod tests;
