//! A loaded DOTA directory as the models see it: one split of its images, tiled and gridded.

use std::path::Path;

use super::{DataError, DotaDir, tile};
use crate::{GridSpec, scene::GriddedScene, world::Split};

/// Split `split` of the DOTA directory `dir`'s images (`loaded`) in name order (50/17/33 by
/// image, as the paper splits: tiles of one image never straddle splits), cut into `tile`-px
/// windows (0: whole images) and gridded.
pub fn dota_split(
    dir: &Path,
    loaded: &DotaDir,
    split: Split,
    tile_px: u32,
    grid: GridSpec,
    cell_px: u32,
) -> Result<Vec<GriddedScene>, DataError> {
    let images = &loaded.scenes[split.of(loaded.scenes.len())];
    if images.is_empty() {
        return Err(DataError::Empty {
            path: dir.to_path_buf(),
            hint: format!("its {} readable images leave none for the {split:?} split", loaded.scenes.len()),
        });
    }
    Ok(images.iter().flat_map(|s| tile(s, tile_px)).map(|s| GriddedScene::new(&s, grid, cell_px)).collect())
}
