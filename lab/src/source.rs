//! Where scenes come from: the embedded world (default) or a real DOTA or xView directory.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use diffvas_common::{
    GridSpec,
    data::{Gridding, RealData, decode, log_progress},
    scene::GriddedScene,
    world::{Split, World, WorldConfig},
};
use indicatif::{ProgressBar, ProgressStyle};

/// Scene-source flags shared by the commands.
#[derive(Args, Debug, Clone)]
pub struct SourceArgs {
    /// Search grid, ROWSxCOLS.
    #[arg(long, default_value = "5x5")]
    pub grid: GridSpec,
    /// Pixels per cell side at model resolution.
    #[arg(long, default_value_t = 16)]
    pub cell_px: u32,
    /// Split to use: of the embedded world's scenes, or of the --dota directory's images
    /// (50% train / 17% val / 33% test in name order).
    #[arg(long, default_value = "test")]
    pub split: Split,
    /// Seed of the embedded world.
    #[arg(long, default_value_t = 0)]
    pub world_seed: u64,
    /// Scenes in the embedded world over all splits (train 50%, val 17%, test 33%).
    #[arg(long, default_value_t = 3000)]
    pub world_scenes: usize,
    #[command(flatten)]
    pub real: RealDataArgs,
}

/// Which real dataset to read instead of the embedded world: the flags every command that
/// reads one shares.
#[derive(Args, Debug, Clone, Default)]
pub struct RealDataArgs {
    /// A DOTA directory (images/ + labelTxt/) instead of the embedded world; its images split
    /// 50% train / 17% val / 33% test in name order.
    #[arg(long, conflicts_with = "xview")]
    pub dota: Option<PathBuf>,
    /// An xView directory (one .geojson; the images in images/, train_images/ or beside it),
    /// split the same way.
    #[arg(long)]
    pub xview: Option<PathBuf>,
    /// Cut the real images into square tiles of this many pixels before gridding (0: whole
    /// images).
    #[arg(long, default_value_t = 0)]
    pub tile: u32,
}

impl RealDataArgs {
    /// The dataset asked for, if any.
    pub fn data(&self) -> Option<RealData> {
        RealData::from_settings(self.dota.as_deref(), self.xview.as_deref())
    }
}

impl Default for SourceArgs {
    /// The flags' defaults: the embedded world's test split.
    fn default() -> Self {
        let world = WorldConfig::default();
        SourceArgs {
            grid: world.grid,
            cell_px: world.cell_px,
            split: Split::Test,
            world_seed: world.seed,
            world_scenes: world.scenes,
            real: RealDataArgs::default(),
        }
    }
}

impl SourceArgs {
    /// The embedded world these flags describe.
    pub fn world(&self) -> World {
        World::new(WorldConfig {
            seed: self.world_seed,
            scenes: self.world_scenes,
            grid: self.grid,
            cell_px: self.cell_px,
            ..WorldConfig::default()
        })
    }

    /// The evaluation scenes (`--split` of the world or of the real dataset), gridded.
    pub fn scenes(&self) -> Result<Vec<GriddedScene>> {
        Ok(self.scenes_and_fit(false)?.0)
    }

    /// The evaluation scenes and, with `fit`, the train split to fit baselines on (else
    /// none), from one reading of a real dataset. Its files that cannot be read are skipped,
    /// each named in a warning.
    pub fn scenes_and_fit(&self, fit: bool) -> Result<(Vec<GriddedScene>, Vec<GriddedScene>)> {
        let Some(data) = self.real.data() else {
            let train = if fit { self.world_split(Split::Train) } else { Vec::new() };
            return Ok((self.world_split(self.split), train));
        };
        let context = || format!("reading {}", data.dir().display());
        let gridding = Gridding { tile: self.real.tile, grid: self.grid, cell_px: self.cell_px };
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template("decoding [{bar:40}] {pos}/{len} images ({eta})").expect("valid template"),
        );
        let decoded = decode(&data, gridding, None, &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            if bar.is_hidden() {
                log_progress(done, total);
            }
        })
        .with_context(context)?;
        bar.finish_and_clear();
        for e in &decoded.skipped {
            tracing::warn!("skipped: {e}");
        }
        let split = |s| decoded.split(s).with_context(context);
        let scenes = split(self.split)?;
        let train = if fit { split(Split::Train)? } else { Vec::new() };
        tracing::info!(split = ?self.split, skipped = decoded.skipped.len(), scenes = scenes.len(), cached = decoded.from_cache, "loaded real data");
        Ok((scenes, train))
    }

    fn world_split(&self, split: Split) -> Vec<GriddedScene> {
        let world = self.world();
        world.split(split).map(|i| world.gridded(i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        source: SourceArgs,
    }

    #[test]
    fn the_default_is_what_no_flags_give() {
        let parsed = Flags::parse_from(["diffvas"]).source;
        let default = SourceArgs::default();
        assert_eq!(format!("{parsed:?}"), format!("{default:?}"));
    }
}
