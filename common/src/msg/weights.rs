//! [`PolicyWeights`] ↔ the TCPM network. Building a network from a message checks it against
//! the receiver's [`PolicyShape`] first and refuses non-finite weights, so a message from a
//! learner of another run, shape or a broken one never replaces a working policy.

use burn::prelude::Device;

use super::{
    PolicyWeights,
    validate::{Refusal, Validated},
};
use crate::{
    nn::tcpm::{Tcpm, TcpmConfig},
    record::{first_non_finite, load_module_bytes, module_bytes},
};

/// What a receiver's policy must look like.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyShape {
    /// Cells of the receiver's grid.
    pub cells: usize,
    /// Width of the receiver's text embeddings.
    pub text_dim: usize,
    /// The exact configuration, once one has been adopted: later weights must match it.
    pub adopted: Option<TcpmConfig>,
}

fn refuse(why: impl Into<String>) -> Refusal {
    Refusal { what: "PolicyWeights", why: why.into() }
}

impl PolicyWeights {
    /// The message carrying `model` (configured by `config`) as `version`.
    pub fn from_model(version: u64, episodes: u64, last: bool, config: &TcpmConfig, model: &Tcpm) -> Self {
        PolicyWeights {
            version,
            episodes,
            last,
            model: serde_json::to_string(config).expect("config serialises"),
            record: module_bytes(model),
        }
    }
}

impl Validated<PolicyWeights> {
    /// The network this message describes, if it fits `shape` and its weights are finite.
    pub fn to_model(&self, shape: &PolicyShape, device: &Device) -> Result<(TcpmConfig, Tcpm), Refusal> {
        let config: TcpmConfig = serde_json::from_str(&self.model).map_err(|e| refuse(format!("model config: {e}")))?;
        config.check().map_err(|e| refuse(e.to_string()))?;
        if config.cells != shape.cells || config.text_dim != shape.text_dim {
            return Err(refuse(format!(
                "a network for {} cells and {}-wide text, this receiver has {} and {}",
                config.cells, config.text_dim, shape.cells, shape.text_dim
            )));
        }
        if config.latent_dim().is_none() {
            return Err(refuse(format!(
                "{} features per cell is no latent width's input (travel inputs: {})",
                config.features,
                config.reads_travel()
            )));
        }
        if let Some(adopted) = &shape.adopted
            && *adopted != config
        {
            return Err(refuse(format!("network {config:?} differs from the one in use {adopted:?}")));
        }
        let model = load_module_bytes(config.init(device), self.record.clone()).map_err(|e| refuse(e.to_string()))?;
        if let Some(at) = first_non_finite(&model) {
            return Err(refuse(format!("non-finite weights in {at}")));
        }
        Ok((config, model))
    }
}
