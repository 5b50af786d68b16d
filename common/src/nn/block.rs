//! The pre-norm transformer block shared by the denoiser and the planner.

use burn::{
    nn::{
        LayerNorm, LayerNormConfig, Linear, LinearConfig,
        attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig},
    },
    prelude::*,
    tensor::activation::relu,
};

/// Self-attention then a 4× MLP, each with a residual. ReLU, not GELU: Flex's exact GELU is
/// element-by-element and was half of a forward pass when measured (`shared/notes/burn-0.22.md` §9).
#[derive(Module, Debug)]
pub struct Block {
    norm1: LayerNorm,
    attn: MultiHeadAttention,
    norm2: LayerNorm,
    mlp_in: Linear,
    mlp_out: Linear,
}

impl Block {
    /// A block of width `d` with `heads` attention heads.
    pub fn new(d: usize, heads: usize, device: &Device) -> Self {
        Block {
            norm1: LayerNormConfig::new(d).init(device),
            // Dropout off: sampling and PPO ratios need deterministic forwards.
            attn: MultiHeadAttentionConfig::new(d, heads).with_dropout(0.0).init(device),
            norm2: LayerNormConfig::new(d).init(device),
            mlp_in: LinearConfig::new(d, 4 * d).init(device),
            mlp_out: LinearConfig::new(4 * d, d).init(device),
        }
    }

    /// # Shapes
    /// `[B, N, d]` → `[B, N, d]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let a = self.attn.forward(MhaInput::self_attn(self.norm1.forward(x.clone()))).context;
        let x = x + a;
        let m = self.mlp_out.forward(relu(self.mlp_in.forward(self.norm2.forward(x.clone()))));
        x + m
    }
}
