//! The embedded aerial world: the project's default data, generated procedurally and
//! deterministically from a seed, since no satellite dataset can be downloaded here.
//!
//! A scene has large-scale layout (sea or river with coastlines, forest and fields, roads, a
//! town, an airport, a harbour, industry, parking) and objects placed *by context*: ships on
//! water near harbours, planes and helicopters on aprons, vehicles on roads and parking lots,
//! storage tanks in industrial and harbour yards, pools beside houses. That structure is what
//! makes active search meaningful: where to look depends on what has been seen. *Where* in the
//! image the structures are carries nothing: they are placed anywhere in and around the window,
//! and each scene is mirrored and turned at random (`dihedral`).
//!
//! Val and test are fixed scene lists; training draws from an unbounded stream of train scenes
//! (generated from their own seed domain, so no train scene is ever a val or test scene), whose
//! first scenes are the fixed train split that baselines are fitted on.
//!
//! # Layout
//! - `layout`: terrain and object placement, in world units.
//! - `dihedral`: the per-scene mirror and turn.
//! - `render`: pixels from a layout.
//! - `appearance`: per-scene colour, light, grain, blur and noise of train scenes, on request.
//! - `terrain`: the semantic terrain map.
//! - `objects`: object kinds and placed objects.
//! - `noise`: hashing and value noise.

mod appearance;
mod dihedral;
mod layout;
pub mod noise;
pub mod objects;
mod render;
pub mod terrain;

use std::ops::Range;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use appearance::{Appearance, Variation};

use crate::{
    grid::GridSpec,
    scene::{GriddedScene, Scene},
};

/// Which part of the world a scene belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// First 50% of the scenes, which are also the first scenes of the train stream
    /// ([`World::train_scene`]): fitting baselines; models train on the whole stream.
    Train,
    /// Next 17%: model selection.
    Val,
    /// Last 33%: reported results.
    Test,
}

impl Split {
    /// This split's share of `n` items in order: the first 50%, the next 17%, the last 33%
    /// (the world's scenes, a DOTA directory's images by name).
    pub fn of(self, n: usize) -> Range<usize> {
        let (train_end, val_end) = (n / 2, n / 2 + n * 17 / 100);
        match self {
            Split::Train => 0..train_end,
            Split::Val => train_end..val_end,
            Split::Test => val_end..n,
        }
    }
}

impl std::str::FromStr for Split {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            _ => Err(format!("split {s:?} is not one of train, val, test")),
        }
    }
}

/// How to generate the world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// World seed: the same seed gives the same scenes everywhere.
    pub seed: u64,
    /// Total number of scenes over the fixed splits (train's share is only the stream's start).
    pub scenes: usize,
    /// Search grid.
    pub grid: GridSpec,
    /// Pixels per cell side (16 → an 80×80 image for 5×5).
    pub cell_px: u32,
    /// How train-stream scenes look (val and test scenes are always plain, so every
    /// representation is measured on the same pictures).
    #[serde(default)]
    pub appearance: Appearance,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig { seed: 0, scenes: 3000, grid: GridSpec::new(5, 5), cell_px: 16, appearance: Appearance::Plain }
    }
}

/// Train-stream indices lie below this, under the bits where the seed domains differ.
pub const TRAIN_STREAM_LEN: u64 = 1 << 40;

/// Seed domains: train-stream and val/test scenes come from disjoint seed streams.
const TRAIN_DOMAIN: u64 = 0x7472_6169_6e00_0000;
const EVAL_DOMAIN: u64 = 0x6576_616c_0000_0000;

/// The generated world: scene `i` is a pure function of `(config, i)`.
#[derive(Clone, Copy, Debug)]
pub struct World {
    /// Generation settings.
    pub config: WorldConfig,
}

impl World {
    /// A world with `config`.
    pub fn new(config: WorldConfig) -> Self {
        World { config }
    }

    /// Scene indices of `split`: 50% / 17% / 33% of the scenes, in that order.
    pub fn split(&self, split: Split) -> Range<usize> {
        split.of(self.config.scenes)
    }

    /// Scene `index` of the fixed splits (see [`Self::split`]) at full pixel resolution, with
    /// its terrain map.
    pub fn scene(&self, index: usize) -> Scene {
        if self.split(Split::Train).contains(&index) {
            return self.train_scene(index as u64);
        }
        self.generate(EVAL_DOMAIN, index as u64, format!("world-{}-{index}", self.config.seed))
    }

    /// Scene `i` of the unbounded train stream; scene `i < split(Train).len()` is train-split
    /// scene `i`. No stream scene is a val or test scene, whatever `scenes` is.
    ///
    /// # Panics
    /// If `i` is not below [`TRAIN_STREAM_LEN`].
    pub fn train_scene(&self, i: u64) -> Scene {
        assert!(i < TRAIN_STREAM_LEN, "train-stream index {i} out of range");
        self.generate(TRAIN_DOMAIN, i, format!("world-{}-train-{i}", self.config.seed))
    }

    /// Train-stream scene `i` rendered `side` pixels square (the layout scales with the image,
    /// so it is the same kind of scene at any size, not the same scene as [`Self::train_scene`]
    /// draws at the configured size).
    ///
    /// # Panics
    /// If `i` is not below [`TRAIN_STREAM_LEN`].
    pub fn train_scene_sized(&self, i: u64, side: u32) -> Scene {
        assert!(i < TRAIN_STREAM_LEN, "train-stream index {i} out of range");
        self.generate_sized(TRAIN_DOMAIN, i, format!("world-{}-train-{i}", self.config.seed), (side, side))
    }

    /// Train-stream scene `i`, gridded.
    pub fn gridded_train(&self, i: u64) -> GriddedScene {
        GriddedScene::new(&self.train_scene(i), self.config.grid, self.config.cell_px)
    }

    fn generate(&self, domain: u64, i: u64, name: String) -> Scene {
        let size =
            (self.config.grid.cols as u32 * self.config.cell_px, self.config.grid.rows as u32 * self.config.cell_px);
        self.generate_sized(domain, i, name, size)
    }

    fn generate_sized(&self, domain: u64, i: u64, name: String, (w, h): (u32, u32)) -> Scene {
        let seed = noise::mix64(self.config.seed ^ noise::mix64(i ^ domain));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layout = layout::lay_out(w, h, &mut rng);
        let layout = dihedral::Dihedral::random(&mut rng, w == h).apply(layout);
        let mut image = render::render(&layout);
        if domain == TRAIN_DOMAIN && self.config.appearance == Appearance::Randomised {
            // Drawn from the seed, not from `rng`: the layout is the plain scene's.
            Variation::draw(seed).apply(&mut image, w / self.config.grid.cols as u32, seed);
        }
        Scene {
            name,
            image,
            objects: layout.objects.iter().map(|o| o.label()).collect(),
            terrain: Some(layout.terrain),
        }
    }
    /// Every scene of `split`, gridded.
    pub fn gridded_split(&self, split: Split) -> Vec<GriddedScene> {
        self.split(split).map(|i| self.gridded(i)).collect()
    }

    /// Scene `index` cut into the configured grid.
    pub fn gridded(&self, index: usize) -> GriddedScene {
        GriddedScene::new(&self.scene(index), self.config.grid, self.config.cell_px)
    }
}

#[cfg(test)]
mod tests;
