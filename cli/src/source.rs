//! Where scenes come from: the embedded world (default) or a real DOTA directory.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use diffvas_common::{
    GridSpec,
    data::{load_dota_dir, tile},
    scene::GriddedScene,
    world::{Split, World, WorldConfig},
};

/// Scene-source flags shared by the commands.
#[derive(Args, Debug, Clone)]
pub struct SourceArgs {
    /// Search grid, ROWSxCOLS.
    #[arg(long, default_value = "5x5")]
    pub grid: GridSpec,
    /// Pixels per cell side at model resolution.
    #[arg(long, default_value_t = 16)]
    pub cell_px: u32,
    /// Split of the embedded world to use.
    #[arg(long, default_value = "test")]
    pub split: Split,
    /// Seed of the embedded world.
    #[arg(long, default_value_t = 0)]
    pub world_seed: u64,
    /// Scenes in the embedded world over all splits (train 50%, val 17%, test 33%).
    #[arg(long, default_value_t = 3000)]
    pub world_scenes: usize,
    /// Use a DOTA directory (images/ + labelTxt/) instead of the embedded world.
    #[arg(long)]
    pub dota: Option<PathBuf>,
    /// Cut real images into square tiles of this many pixels before gridding (0: whole image).
    #[arg(long, default_value_t = 0)]
    pub tile: u32,
}

impl SourceArgs {
    /// The embedded world these flags describe.
    pub fn world(&self) -> World {
        World::new(WorldConfig {
            seed: self.world_seed,
            scenes: self.world_scenes,
            grid: self.grid,
            cell_px: self.cell_px,
        })
    }

    /// The evaluation scenes, gridded.
    pub fn scenes(&self) -> Result<Vec<GriddedScene>> {
        match &self.dota {
            Some(dir) => {
                let raw = load_dota_dir(dir).with_context(|| format!("reading DOTA data in {}", dir.display()))?;
                let scenes: Vec<GriddedScene> = raw
                    .iter()
                    .flat_map(|s| tile(s, self.tile))
                    .map(|s| GriddedScene::new(&s, self.grid, self.cell_px))
                    .collect();
                tracing::info!(images = raw.len(), scenes = scenes.len(), "loaded DOTA");
                Ok(scenes)
            }
            None => Ok(self.world_split(self.split)),
        }
    }

    /// Scenes to fit baselines on: the world's train split. For DOTA there is no separate
    /// split here, so fitting on it is refused rather than silently evaluating in-sample.
    pub fn fit_scenes(&self) -> Result<Vec<GriddedScene>> {
        if self.dota.is_some() {
            bail!(
                "the prior and terrain baselines are fitted on the embedded world's train split; with --dota use random or oracle"
            );
        }
        Ok(self.world_split(Split::Train))
    }

    fn world_split(&self, split: Split) -> Vec<GriddedScene> {
        let world = self.world();
        world.split(split).map(|i| world.gridded(i)).collect()
    }
}
