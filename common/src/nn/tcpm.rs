//! The target-conditioned planning module (TCPM): one token per cell, a transformer over the
//! cells, cross-attention from the cells to the target's text embedding, AdaIN modulation by
//! the target, then an actor head (one logit per cell), a presence head (per cell, the logit
//! that it holds the target: trained by supervision, and what the `greedy-cgm` rung queries by)
//! and a critic head. The actor's logits are a learned correction *added to* the presence
//! logits: the policy starts as the searcher that queries where the target most likely is (the
//! presence head learns that fast, from a label on every cell of every step), and RL learns
//! where to deviate from it — a sparse reward alone moved the search little in a short run.
//!
//! The critic reads the cells *before* AdaIN: AdaIN normalises every channel over the cells,
//! which removes exactly what is equal in all cells — the budget left, the step, the hits so far —
//! and those are what a value depends on most.
//! The text embedding is projected to a few *target tokens* so that cross-attention has
//! several keys to weigh (with one key its softmax would be constant 1).

use burn::{
    module::Param,
    nn::{
        Embedding, EmbeddingConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig,
        attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig},
    },
    prelude::*,
    tensor::activation::relu,
};

use super::block::Block;

/// Logit given to cells that may not be queried.
pub const MASKED_LOGIT: f32 = -1e9;

/// Per-cell inputs beyond the two latents (the actor's `planner::features` fills them).
pub const EXTRA_FEATURES: usize = 9;

/// Per-cell inputs a network trained under travel cost reads besides (what flying there costs,
/// and the budget left after it).
pub const TRAVEL_FEATURES: usize = 2;

/// Input features per cell for CGM latents of width `latent_dim`: the reconstructed and the
/// observed latent, then [`EXTRA_FEATURES`], then with `travel` [`TRAVEL_FEATURES`].
pub const fn feature_width(latent_dim: usize, travel: bool) -> usize {
    2 * latent_dim + EXTRA_FEATURES + if travel { TRAVEL_FEATURES } else { 0 }
}

/// What the planner is shown of the cells it has not revealed (each learned rung's network has
/// one: [`crate::rung::Rung::view`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum View {
    /// The CGM's reconstruction and its uncertainty: DiffVAS.
    Cgm,
    /// Nothing: reconstruction features zeroed (the no-CGM baseline).
    Revealed,
    /// Their true latents: what a perfect CGM would give, the ceiling of the planner itself.
    Full,
}

impl View {
    /// Every view.
    pub const ALL: [View; 3] = [View::Cgm, View::Revealed, View::Full];
}

impl std::fmt::Display for View {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            View::Cgm => "cgm",
            View::Revealed => "revealed",
            View::Full => "full",
        })
    }
}

impl std::str::FromStr for View {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        View::ALL
            .into_iter()
            .find(|v| v.to_string() == s)
            .ok_or_else(|| format!("view {s:?} is not one of cgm, revealed, full"))
    }
}

/// Hyper-parameters no network can be built with; the message names the field and its range.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct TcpmConfigError(pub String);

/// Hyper-parameters of [`Tcpm`].
#[derive(Config, Debug, PartialEq)]
pub struct TcpmConfig {
    /// Cells (tokens) per scene.
    pub cells: usize,
    /// Input features per cell ([`feature_width`]).
    pub features: usize,
    /// Width of the target text embedding.
    #[config(default = 384)]
    pub text_dim: usize,
    /// Token width.
    #[config(default = 64)]
    pub d_model: usize,
    /// Transformer blocks over the cells.
    #[config(default = 2)]
    pub layers: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
    /// Target tokens the text embedding is projected to.
    #[config(default = 4)]
    pub text_tokens: usize,
    /// What the inputs show of unrevealed cells.
    #[config(default = "View::Cgm")]
    pub view: View,
    /// Whether the inputs say what reaching each cell costs ([`TRAVEL_FEATURES`]): networks
    /// trained under Manhattan cost read it ([`Self::reads_travel`]). An `Option` so that
    /// networks recorded before it existed load (as not reading it).
    pub travel: Option<bool>,
}

/// The policy and value network.
#[derive(Module, Debug)]
pub struct Tcpm {
    input: Linear,
    position: Embedding,
    blocks: Vec<Block>,
    text_tokens: Linear,
    text_norm: LayerNorm,
    cross_norm: LayerNorm,
    cross: MultiHeadAttention,
    adain: Linear,
    mlp_in: Linear,
    mlp_out: Linear,
    actor_hidden: Linear,
    actor_out: Linear,
    presence: Linear,
    critic_hidden: Linear,
    critic_out: Linear,
    d_model: usize,
    tokens: usize,
}

impl TcpmConfig {
    /// Whether the inputs carry [`TRAVEL_FEATURES`].
    pub fn reads_travel(&self) -> bool {
        self.travel == Some(true)
    }

    /// Whether a network recorded as `self` has the shape of `other`: a record from before the
    /// travel inputs existed (`travel: None`) is one that does not read them.
    pub fn same_network(&self, other: &TcpmConfig) -> bool {
        self.spelled_out() == other.spelled_out()
    }

    /// Whether `travel` is this network with the travel inputs added, the one
    /// [`Tcpm::with_travel_inputs`] makes of it.
    pub fn widens_to(&self, travel: &TcpmConfig) -> bool {
        !self.reads_travel()
            && travel.reads_travel()
            && TcpmConfig { features: self.features + TRAVEL_FEATURES, travel: Some(true), ..self.clone() } == *travel
    }

    fn spelled_out(&self) -> TcpmConfig {
        TcpmConfig { travel: Some(self.reads_travel()), ..self.clone() }
    }

    /// The latent width the inputs carry, if `features` is an input width at all.
    pub fn latent_dim(&self) -> Option<usize> {
        let rest = self.features.checked_sub(feature_width(0, self.reads_travel()))?;
        (rest > 0 && rest.is_multiple_of(2)).then_some(rest / 2)
    }

    /// Refuses hyper-parameters no network can be built with, or beyond any sane run, so that
    /// a message or a file cannot make a receiver panic in [`Self::init`] or allocate without
    /// bound. The error names the field and its allowed range.
    pub fn check(&self) -> Result<(), TcpmConfigError> {
        let within =
            |name: &str, v: usize, lo: usize, hi: usize| super::size_within(name, v, lo..=hi).map_err(TcpmConfigError);
        within("cells", self.cells, 1, 4096)?;
        within("features", self.features, 1, 4096)?;
        within("text_dim", self.text_dim, 1, 4096)?;
        within("d_model", self.d_model, 1, 1024)?;
        within("layers", self.layers, 0, 32)?;
        within("heads", self.heads, 1, 64)?;
        within("text_tokens", self.text_tokens, 1, 64)?;
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(TcpmConfigError(format!(
                "d_model = {} is not a multiple of heads = {}",
                self.d_model, self.heads
            )));
        }
        Ok(())
    }

    /// Builds the model on `device`.
    pub fn init(&self, device: &Device) -> Tcpm {
        let d = self.d_model;
        Tcpm {
            input: LinearConfig::new(self.features, d).init(device),
            position: EmbeddingConfig::new(self.cells, d).init(device),
            blocks: (0..self.layers).map(|_| Block::new(d, self.heads, device)).collect(),
            text_tokens: LinearConfig::new(self.text_dim, self.text_tokens * d).init(device),
            text_norm: LayerNormConfig::new(d).init(device),
            cross_norm: LayerNormConfig::new(d).init(device),
            cross: MultiHeadAttentionConfig::new(d, self.heads).with_dropout(0.0).init(device),
            adain: LinearConfig::new(self.text_dim, 2 * d).init(device),
            mlp_in: LinearConfig::new(d, 2 * d).init(device),
            mlp_out: LinearConfig::new(2 * d, d).init(device),
            actor_hidden: LinearConfig::new(d, d).init(device),
            // Zero: the correction starts at nothing, so the policy *is* the presence searcher
            // until RL moves it (a random correction cost the greedy-cgm network 15% of its val
            // ANT on plane when run as a policy).
            actor_out: LinearConfig::new(d, 1).with_initializer(Initializer::Zeros).init(device),
            presence: LinearConfig::new(d, 1).init(device),
            critic_hidden: LinearConfig::new(d, d).init(device),
            critic_out: LinearConfig::new(d, 1).init(device),
            d_model: d,
            tokens: self.text_tokens,
        }
    }
}

/// What one forward pass gives.
#[derive(Debug)]
pub struct TcpmOutput {
    /// `[B, N]` action logits, illegal cells at [`MASKED_LOGIT`].
    pub logits: Tensor<2>,
    /// `[B]` state values.
    pub value: Tensor<1>,
    /// `[B, N]` logits that each cell holds the target (not masked).
    pub presence: Tensor<2>,
    /// `[B, N, d]` the cells' embeddings the heads read: `presence` is
    /// [`Tcpm::presence_head`] applied to them (test-time adaptation refits that head).
    pub trunk: Tensor<3>,
}

impl Tcpm {
    /// Action logits, state values and presence logits.
    ///
    /// # Shapes
    /// - `cells`: `[B, N, F]` per-cell features
    /// - `text`: `[B, text_dim]` target embeddings
    /// - `illegal`: `[B, N]`, true where a cell may not be queried
    pub fn forward(&self, cells: Tensor<3>, text: Tensor<2>, illegal: Tensor<2, Bool>) -> TcpmOutput {
        let [b, n, _] = cells.dims();
        let d = self.d_model;
        let device = cells.device();
        let ids = Tensor::<1, Int>::arange(0..n as i64, &device).reshape([1, n]);
        let mut h = self.input.forward(cells) + self.position.forward(ids); // [B, N, d]
        for block in &self.blocks {
            h = block.forward(h);
        }
        // Cells ask the target tokens what matters for this category.
        let t = self.text_norm.forward(self.text_tokens.forward(text.clone()).reshape([b, self.tokens, d]));
        let q = self.cross_norm.forward(h.clone());
        h = h + self.cross.forward(MhaInput::new(q, t.clone(), t)).context;
        let pooled = h.clone().mean_dim(1).reshape([b, d]);
        let value = self.critic_out.forward(relu(self.critic_hidden.forward(pooled))).reshape([b]);
        // AdaIN: normalise each channel over the cells, then scale and shift by the target.
        let mean = h.clone().mean_dim(1); // [B, 1, d]
        let centred = h - mean;
        let var = centred.clone().powi_scalar(2).mean_dim(1);
        let normed = centred / (var + 1e-5).sqrt();
        let style = self.adain.forward(text); // [B, 2d]
        let gamma = style.clone().narrow(1, 0, d).reshape([b, 1, d]);
        let beta = style.narrow(1, d, d).reshape([b, 1, d]);
        let mut h = normed * (gamma + 1.0) + beta;
        h = h.clone() + self.mlp_out.forward(relu(self.mlp_in.forward(h)));
        let presence = self.presence.forward(h.clone()).reshape([b, n]);
        let logits =
            self.actor_out.forward(relu(self.actor_hidden.forward(h.clone()))).reshape([b, n]) + presence.clone();
        TcpmOutput { logits: logits.mask_fill(illegal, MASKED_LOGIT), value, presence, trunk: h }
    }

    /// This network reading the travel inputs too ([`TcpmConfig::widens_to`]), with zero weight
    /// on them: it decides exactly as before until training moves those weights, so a planner
    /// trained under uniform cost can be fine-tuned under travel cost.
    pub fn with_travel_inputs(self) -> Tcpm {
        let weight = self.input.weight.val();
        let [_, d] = weight.dims();
        let zeros = Tensor::<2>::zeros([TRAVEL_FEATURES, d], &weight.device());
        // Detached once the columns are joined, so that the widened weight is a leaf of its own
        // on an autodiff device: the join itself is a graph node, and the second backward pass of
        // an update would find its tape consumed (the PPO test's two minibatches).
        let widened = Tensor::cat(vec![weight.detach(), zeros], 0).detach();
        Tcpm { input: Linear { weight: Param::from_tensor(widened), bias: self.input.bias }, ..self }
    }

    /// The presence head as (weights over the `d` trunk channels, bias).
    pub fn presence_head(&self) -> (Vec<f32>, f32) {
        let weight = crate::record::to_vec(self.presence.weight.val());
        let bias = self.presence.bias.as_ref().map_or(0.0, |b| crate::record::to_vec(b.val())[0]);
        (weight, bias)
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Distribution, activation::softmax};

    use super::*;
    use crate::{nn::device, record::to_vec};

    #[test]
    fn illegal_cells_get_no_probability_and_text_changes_the_policy() {
        let dev = device::cpu();
        dev.seed(1);
        let m = TcpmConfig::new(9, 5).with_text_dim(8).init(&dev);
        let x = Tensor::<3>::random([2, 9, 5], Distribution::Normal(0.0, 1.0), &dev);
        let mut mask = vec![false; 18];
        mask[3] = true;
        mask[9 + 8] = true;
        let illegal = Tensor::<2, Bool>::from_data(TensorData::new(mask, [2, 9]), &dev);
        let text_a = Tensor::<2>::random([2, 8], Distribution::Normal(0.0, 1.0), &dev);
        let text_b = Tensor::<2>::random([2, 8], Distribution::Normal(0.0, 1.0), &dev);
        let a = m.forward(x.clone(), text_a, illegal.clone());
        let b = m.forward(x, text_b, illegal);
        let pa = to_vec(softmax(a.logits.clone(), 1));
        let pb = to_vec(softmax(b.logits, 1));
        assert_eq!((a.value.dims(), a.presence.dims()), ([2], [2, 9]));
        assert!(pa[3] == 0.0 && pa[17] == 0.0, "masked cells: {} {}", pa[3], pa[17]);
        assert!(((pa[..9].iter().sum::<f32>()) - 1.0).abs() < 1e-5);
        let diff: f32 = pa.iter().zip(&pb).map(|(a, b)| (a - b).abs()).sum();
        assert!(diff > 1e-3, "the target embedding must change the distribution (L1 {diff})");
        // Untrained, the policy is the presence searcher: its logits are the presence logits.
        let (logits, presence) = (to_vec(a.logits), to_vec(a.presence));
        let off = (0..18).filter(|&i| i != 3 && i != 17).map(|i| (logits[i] - presence[i]).abs()).fold(0.0, f32::max);
        assert!(off < 1e-6, "logits differ from the presence logits by {off}");
    }

    #[test]
    fn a_network_recorded_before_travel_inputs_has_none_and_reads_its_latent_width() {
        let old = r#"{"cells": 25, "features": 25, "text_dim": 384, "d_model": 64, "layers": 2,
            "heads": 4, "text_tokens": 4, "view": "cgm"}"#;
        let cfg: TcpmConfig = serde_json::from_str(old).unwrap();
        assert!(!cfg.reads_travel());
        assert_eq!(cfg.latent_dim(), Some(8));
        let travel = TcpmConfig::new(25, feature_width(8, true)).with_travel(Some(true));
        assert_eq!(travel.latent_dim(), Some(8));
        assert_eq!(TcpmConfig::new(25, 26).latent_dim(), None, "26 − 9 is odd");
        assert!(cfg.same_network(&TcpmConfig { travel: Some(false), ..cfg.clone() }), "none is not reading it");
        assert!(!cfg.same_network(&travel) && cfg.widens_to(&travel) && !travel.widens_to(&cfg));
        assert!(!cfg.widens_to(&travel.clone().with_d_model(32)), "only the travel columns may differ");
    }

    #[test]
    fn a_network_given_travel_inputs_decides_as_before_whatever_they_say() {
        let dev = device::cpu();
        dev.seed(4);
        let (n, f) = (9, 5);
        let plain = TcpmConfig::new(n, f).with_text_dim(8).with_d_model(16).init(&dev);
        let x = Tensor::<3>::random([2, n, f], Distribution::Normal(0.0, 1.0), &dev);
        let travel = Tensor::<3>::random([2, n, TRAVEL_FEATURES], Distribution::Normal(0.0, 1.0), &dev);
        let text = Tensor::<2>::random([2, 8], Distribution::Normal(0.0, 1.0), &dev);
        let illegal = Tensor::<2, Bool>::from_data(TensorData::new(vec![false; 2 * n], [2, n]), &dev);
        let before = plain.forward(x.clone(), text.clone(), illegal.clone());
        let widened = plain.with_travel_inputs();
        let after = widened.forward(Tensor::cat(vec![x, travel], 2), text, illegal);
        let gap = |a: Tensor<2>, b: Tensor<2>| {
            to_vec(a).iter().zip(to_vec(b)).map(|(p, q)| (p - q).abs()).fold(0.0, f32::max)
        };
        assert!(gap(before.logits, after.logits) < 1e-5 && gap(before.presence, after.presence) < 1e-5);
    }
}
