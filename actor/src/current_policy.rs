//! The policy an actor acts with: fixed (evaluation) or following the learner's newest
//! weights (training). Weights arrive as bytes; they are turned into a model here, on the
//! rollout's own thread, never in a Zenoh callback.

use std::sync::Arc;

use burn::{module::Module, prelude::Device, store::ModuleRecord, tensor::Bytes};
use diffvas_common::{
    model::{
        checkpoint::module_bytes,
        tcpm::{Tcpm, TcpmConfig},
    },
    msg::PolicyWeights,
};
use tokio::sync::watch;

/// The newest weights seen, shared between the subscriber and the rollout.
pub type WeightsFeed = watch::Receiver<Option<Arc<PolicyWeights>>>;

/// A policy network and its version.
pub struct CurrentPolicy {
    /// Version of the weights in use.
    pub version: u64,
    /// The network.
    pub model: Tcpm,
    /// Its hyper-parameters.
    pub config: TcpmConfig,
    feed: Option<WeightsFeed>,
    device: Device,
}

impl CurrentPolicy {
    /// A policy that never changes.
    pub fn fixed(model: Tcpm, config: TcpmConfig, version: u64, device: &Device) -> Self {
        CurrentPolicy { version, model, config, feed: None, device: device.clone() }
    }

    /// Waits for the first weights on `feed`, then follows it.
    pub async fn following(mut feed: WeightsFeed, device: &Device) -> Option<Self> {
        loop {
            let first = feed.borrow_and_update().clone();
            if let Some(w) = first {
                match model_of(&w, device) {
                    Ok((config, model)) => {
                        return Some(CurrentPolicy {
                            version: w.version,
                            model,
                            config,
                            feed: Some(feed),
                            device: device.clone(),
                        });
                    }
                    Err(e) => tracing::warn!(version = w.version, error = %e, "dropped unusable policy weights"),
                }
            }
            feed.changed().await.ok()?;
        }
    }

    /// The device the network runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Switches to newer weights if some arrived; returns whether it did. Unusable weights are
    /// logged and skipped.
    pub fn refresh(&mut self) -> bool {
        let Some(feed) = &mut self.feed else { return false };
        if !feed.has_changed().unwrap_or(false) {
            return false;
        }
        let Some(w) = feed.borrow_and_update().clone() else { return false };
        if w.version <= self.version {
            return false;
        }
        match model_of(&w, &self.device) {
            Ok((config, model)) => {
                self.config = config;
                self.model = model;
                self.version = w.version;
                true
            }
            Err(e) => {
                tracing::warn!(version = w.version, error = %e, "dropped unusable policy weights");
                false
            }
        }
    }
}

/// The message carrying `model` as version `version`.
pub fn weights_message(version: u64, config: &TcpmConfig, model: &Tcpm) -> PolicyWeights {
    PolicyWeights {
        version,
        model: serde_json::to_string(config).expect("config serialises"),
        record: module_bytes(model),
    }
}

/// Builds the network a weights message describes.
pub fn model_of(w: &PolicyWeights, device: &Device) -> Result<(TcpmConfig, Tcpm), String> {
    let config: TcpmConfig = serde_json::from_str(&w.model).map_err(|e| format!("model config: {e}"))?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(w.record.clone()))
        .map_err(|e| format!("not a burnpack record: {e}"))?;
    let model = config.init(device).try_load_record(record).map_err(|e| format!("weights do not fit: {e}"))?;
    Ok((config, model))
}
