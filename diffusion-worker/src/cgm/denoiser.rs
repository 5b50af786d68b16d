//! The latent denoiser: a small transformer over the grid of cell latents, one token per cell,
//! conditioned on the observed latents and the observation mask, predicting v = √ᾱ·ε − √(1−ᾱ)·z₀.

use burn::{
    nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig},
    prelude::*,
    tensor::activation::relu,
};

use diffvas_common::nn::block::Block;

/// Hyper-parameters of [`Denoiser`].
#[derive(Config, Debug)]
pub struct DenoiserConfig {
    /// Cells (tokens) per scene.
    pub cells: usize,
    /// Latent width per cell.
    pub latent_dim: usize,
    /// Token width.
    #[config(default = 96)]
    pub d_model: usize,
    /// Transformer blocks.
    #[config(default = 3)]
    pub layers: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
}

/// Velocity predictor v_θ(z_t, t | observed latents, mask).
#[derive(Module, Debug)]
pub struct Denoiser {
    input: Linear,
    position: Embedding,
    time_in: Linear,
    time_out: Linear,
    blocks: Vec<Block>,
    norm: LayerNorm,
    output: Linear,
    cells: usize,
    d_model: usize,
}

impl DenoiserConfig {
    /// Builds the model on `device`.
    pub fn init(&self, device: &Device) -> Denoiser {
        let d = self.d_model;
        let blocks = (0..self.layers).map(|_| Block::new(d, self.heads, device)).collect();
        Denoiser {
            input: LinearConfig::new(2 * self.latent_dim + 1, d).init(device),
            position: EmbeddingConfig::new(self.cells, d).init(device),
            time_in: LinearConfig::new(d, d).init(device),
            time_out: LinearConfig::new(d, d).init(device),
            blocks,
            norm: LayerNormConfig::new(d).init(device),
            output: LinearConfig::new(d, self.latent_dim).init(device),
            cells: self.cells,
            d_model: d,
        }
    }
}

impl Denoiser {
    /// Predicts v for `noisy`.
    ///
    /// # Shapes
    /// - `noisy`, `observed`: `[B, N, D]` (observed is zero where unobserved)
    /// - `mask`: `[B, N, 1]`, 1 where observed
    /// - `t`: `[B]`, diffusion step divided by the number of training steps (0..1)
    /// - returns `[B, N, D]`
    pub fn forward(&self, noisy: Tensor<3>, observed: Tensor<3>, mask: Tensor<3>, t: Tensor<1>) -> Tensor<3> {
        let [b, n, _] = noisy.dims();
        let device = noisy.device();
        let x = self.input.forward(Tensor::cat(vec![noisy, observed, mask], 2)); // [B, N, d]
        let ids = Tensor::<1, Int>::arange(0..n as i64, &device).reshape([1, n]); // [1, N]
        let x = x + self.position.forward(ids); // [B, N, d] + [1, N, d]
        let temb = self.time_out.forward(relu(self.time_in.forward(timestep_embedding(t, self.d_model)))); // [B, d]
        let mut x = x + temb.reshape([b, 1, self.d_model]);
        for block in &self.blocks {
            x = block.forward(x);
        }
        self.output.forward(self.norm.forward(x)) // [B, N, D]
    }

    /// Cells per scene this model was built for.
    pub fn cells(&self) -> usize {
        self.cells
    }
}

/// Sinusoidal embedding of `t` (in 0..1, scaled to 0..1000).
///
/// # Shapes
/// `[B]` → `[B, dim]`.
fn timestep_embedding(t: Tensor<1>, dim: usize) -> Tensor<2> {
    let half = dim / 2;
    let device = t.device();
    let freqs =
        Tensor::<1, Int>::arange(0..half as i64, &device).float().mul_scalar(-(10000f64.ln()) / half as f64).exp();
    let args = t.mul_scalar(1000.0).unsqueeze_dim::<2>(1) * freqs.unsqueeze_dim::<2>(0); // [B, half]
    Tensor::cat(vec![args.clone().cos(), args.sin()], 1)
}
