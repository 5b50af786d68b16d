//! The training scenes: a window of the world's unbounded train stream (or of a fixed set of real
//! scenes, cycled) that moves on at every step, as patches and as the frozen autoencoder's
//! whitened latents.

use burn::prelude::*;
use diffvas_common::{record::to_vec, scene::GriddedScene, world::World};
use rand::{Rng, seq::index::sample};
use rand_chacha::ChaCha8Rng;

use crate::cgm::{
    autoencoder::{PatchAutoencoder, patch_tensor},
    sampler::LatentNorm,
};

/// Where stream scene `j` comes from.
pub(super) enum TrainingScenes {
    /// The world's unbounded train stream.
    Stream(World),
    /// A fixed set (a real dataset's train images), scene `j` being `scenes[j % len]`.
    Fixed(Vec<GriddedScene>),
}

impl TrainingScenes {
    fn scene(&self, j: u64) -> GriddedScene {
        match self {
            TrainingScenes::Stream(world) => world.gridded_train(j),
            TrainingScenes::Fixed(scenes) => scenes[(j % scenes.len() as u64) as usize].clone(),
        }
    }

    fn cell_px(&self) -> usize {
        match self {
            TrainingScenes::Stream(world) => world.config.cell_px as usize,
            TrainingScenes::Fixed(scenes) => scenes[0].cell_px as usize,
        }
    }
}

/// Patches of a window of the train stream, `[slot][cell][patch bytes]`: stream scene `j` lives
/// in slot `j % slots`, and the window `[next − slots, next)` moves on by [`Self::refresh`].
pub(super) struct ScenePool {
    source: TrainingScenes,
    pub(super) scenes: Vec<Vec<Vec<u8>>>,
    next: u64,
    px: usize,
}

impl ScenePool {
    /// The window of `size` stream scenes that starts at `start`.
    pub(super) fn new(source: TrainingScenes, size: usize, start: u64) -> Self {
        let px = source.cell_px();
        let mut pool = ScenePool { source, scenes: vec![Vec::new(); size.max(1)], next: start, px };
        pool.refresh(size.max(1));
        pool
    }

    /// Replaces the `n` oldest scenes by the stream's next ones; returns the slots refilled.
    pub(super) fn refresh(&mut self, n: usize) -> Vec<usize> {
        let slots = self.scenes.len() as u64;
        (0..n.min(self.scenes.len()))
            .map(|_| {
                let g = self.source.scene(self.next);
                let slot = (self.next % slots) as usize;
                self.scenes[slot] = (0..g.grid.cells()).map(|c| g.patch(c)).collect();
                self.next += 1;
                slot
            })
            .collect()
    }

    /// A `[B, 3, P, P]` batch of the given `(scene, cell)` patches.
    pub(super) fn batch(&self, picks: &[(usize, usize)], device: &Device) -> Tensor<4> {
        let patches: Vec<&[u8]> = picks.iter().map(|&(s, c)| self.scenes[s][c].as_slice()).collect();
        patch_tensor(&patches, self.px, device)
    }
}

/// Raw latents of the pool scenes in `slots`, `[slot][cell][dim]` flattened in `slots`' order.
pub(super) fn encode(ae: &PatchAutoencoder, pool: &ScenePool, slots: &[usize], dev: &Device) -> Vec<f32> {
    let inference = dev.clone().without_autodiff();
    let cells = pool.scenes.first().map_or(0, Vec::len);
    let picks: Vec<(usize, usize)> = slots.iter().flat_map(|&s| (0..cells).map(move |c| (s, c))).collect();
    picks.chunks(1024).flat_map(|chunk| to_vec(ae.encode(pool.batch(chunk, &inference)))).collect()
}

/// Whitened latents of every pool slot, `[slot][cell][dim]` flattened.
pub(super) struct PoolLatents {
    pub(super) values: Vec<f32>,
    pub(super) norm: LatentNorm,
}

impl PoolLatents {
    /// Re-encodes the refilled `slots`.
    pub(super) fn update(&mut self, ae: &PatchAutoencoder, pool: &ScenePool, slots: &[usize], dev: &Device) {
        let per_slot = self.values.len() / pool.scenes.len();
        let fresh = self.norm.whiten_values(&encode(ae, pool, slots, dev));
        for (&slot, row) in slots.iter().zip(fresh.chunks(per_slot)) {
            self.values[slot * per_slot..][..per_slot].copy_from_slice(row);
        }
    }
}

/// Observations of a batch of pool scenes: a random set of k ~ U{0..N−1} observed cells each.
pub(super) struct Observed {
    /// Pool slot of each row.
    pub(super) scenes: Vec<usize>,
    /// Observed latents, zero elsewhere, `[b][cell][dim]` flattened.
    pub(super) latents: Vec<f32>,
    /// 1 where observed, `[b][cell]`.
    pub(super) mask: Vec<f32>,
}

impl Observed {
    /// `b` rows over the `n`-cell, `d`-wide `latents` of `scenes` pool slots.
    pub(super) fn sample(latents: &[f32], scenes: usize, n: usize, d: usize, b: usize, rng: &mut ChaCha8Rng) -> Self {
        let mut out = Observed { scenes: Vec::with_capacity(b), latents: vec![0.0; b * n * d], mask: vec![0.0; b * n] };
        for i in 0..b {
            let s = rng.random_range(0..scenes);
            let z0 = &latents[s * n * d..(s + 1) * n * d];
            let k = rng.random_range(0..n);
            for c in sample(rng, n, k) {
                out.mask[i * n + c] = 1.0;
                out.latents[(i * n + c) * d..][..d].copy_from_slice(&z0[c * d..][..d]);
            }
            out.scenes.push(s);
        }
        out
    }
}
