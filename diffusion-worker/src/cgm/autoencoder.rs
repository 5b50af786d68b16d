//! The patch autoencoder: each grid cell's patch is encoded *on its own* into a small latent
//! vector and decoded back. Encoding cells separately means an observed cell's latent carries
//! nothing about its unseen neighbours, so the denoiser cannot be handed a leak.

use burn::{
    nn::{
        Linear, LinearConfig, PaddingConfig2d,
        conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig},
    },
    prelude::*,
    tensor::activation::{relu, sigmoid},
};

/// Hyper-parameters of [`PatchAutoencoder`].
#[derive(Config, Debug)]
pub struct PatchAutoencoderConfig {
    /// Patch side in pixels (a multiple of 4).
    #[config(default = 16)]
    pub patch_px: usize,
    /// Latent width per cell.
    #[config(default = 12)]
    pub latent_dim: usize,
    /// Feature channels of the conv stack.
    #[config(default = 32)]
    pub channels: usize,
}

/// Conv encoder (two stride-2 stages) and transposed-conv decoder around a linear bottleneck.
#[derive(Module, Debug)]
pub struct PatchAutoencoder {
    enc_in: Conv2d,
    enc_down1: Conv2d,
    enc_down2: Conv2d,
    to_latent: Linear,
    from_latent: Linear,
    dec_up1: ConvTranspose2d,
    dec_up2: ConvTranspose2d,
    dec_out: Conv2d,
    channels: usize,
    quarter: usize,
}

impl PatchAutoencoderConfig {
    /// Builds the model on `device`.
    pub fn init(&self, device: &Device) -> PatchAutoencoder {
        assert!(self.patch_px.is_multiple_of(4) && self.patch_px >= 8, "patch_px must be a multiple of 4, at least 8");
        let (c, q) = (self.channels, self.patch_px / 4);
        let half = (c / 2).max(1);
        PatchAutoencoder {
            enc_in: Conv2dConfig::new([3, half], [3, 3]).with_padding(PaddingConfig2d::Same).init(device),
            enc_down1: Conv2dConfig::new([half, c], [4, 4])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            enc_down2: Conv2dConfig::new([c, c], [4, 4])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            to_latent: LinearConfig::new(c * q * q, self.latent_dim).init(device),
            from_latent: LinearConfig::new(self.latent_dim, c * q * q).init(device),
            dec_up1: ConvTranspose2dConfig::new([c, c], [4, 4]).with_stride([2, 2]).with_padding([1, 1]).init(device),
            dec_up2: ConvTranspose2dConfig::new([c, half], [4, 4])
                .with_stride([2, 2])
                .with_padding([1, 1])
                .init(device),
            dec_out: Conv2dConfig::new([half, 3], [3, 3]).with_padding(PaddingConfig2d::Same).init(device),
            channels: c,
            quarter: q,
        }
    }
}

/// RGB patches (row-major HWC bytes, `patch_px² × 3` each) as the autoencoder's input.
///
/// # Shapes
/// `patches.len()` patches → `[B, 3, P, P]` in `[0, 1]`.
pub fn patch_tensor(patches: &[&[u8]], patch_px: usize, device: &Device) -> Tensor<4> {
    let p = patch_px;
    let mut data = Vec::with_capacity(patches.len() * 3 * p * p);
    for patch in patches {
        for c in 0..3 {
            data.extend((0..p * p).map(|i| f32::from(patch[i * 3 + c]) / 255.0));
        }
    }
    Tensor::from_data(TensorData::new(data, [patches.len(), 3, p, p]), device)
}

impl PatchAutoencoder {
    /// Patches to latents.
    ///
    /// # Shapes
    /// `[B, 3, P, P]` in `[0, 1]` → `[B, latent_dim]`.
    pub fn encode(&self, patches: Tensor<4>) -> Tensor<2> {
        let x = relu(self.enc_in.forward(patches)); // [B, C/2, P, P]
        let x = relu(self.enc_down1.forward(x)); // [B, C, P/2, P/2]
        let x = relu(self.enc_down2.forward(x)); // [B, C, P/4, P/4]
        let b = x.dims()[0];
        self.to_latent.forward(x.reshape([b, self.channels * self.quarter * self.quarter]))
    }

    /// Latents to patches.
    ///
    /// # Shapes
    /// `[B, latent_dim]` → `[B, 3, P, P]` in `[0, 1]`.
    pub fn decode(&self, latents: Tensor<2>) -> Tensor<4> {
        let b = latents.dims()[0];
        let x = relu(self.from_latent.forward(latents)).reshape([b, self.channels, self.quarter, self.quarter]);
        let x = relu(self.dec_up1.forward(x)); // [B, C, P/2, P/2]
        let x = relu(self.dec_up2.forward(x)); // [B, C/2, P, P]
        sigmoid(self.dec_out.forward(x))
    }
}
