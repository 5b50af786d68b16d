//! A scene — an aerial image with labelled object outlines — and its view through a search grid.
//!
//! Every data source (the embedded world, DOTA, xView) produces a [`Scene`]; [`GriddedScene`] is
//! what the environment and the policies consume: the image at model resolution plus per-category
//! target-cell vectors (the rule is in [`crate::grid`]).

use std::collections::{BTreeMap, BTreeSet};

use image::{RgbImage, imageops};

use crate::{
    category::Category,
    geometry::Point,
    grid::GridSpec,
    world::terrain::{TERRAIN_CLASSES, TerrainMap},
};

/// One labelled object: its category and its outline in the scene's pixel coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct LabeledObject {
    /// Normalised category.
    pub category: Category,
    /// Outline (DOTA: four corners, clockwise).
    pub polygon: Vec<Point>,
    /// DOTA's `difficult` flag; kept for users who filter on it, ignored by the target rule.
    pub difficult: bool,
    /// Cut by an image split: the DOTA devkit's `ImgSplit` writes difficult flag `2` for an
    /// object only partly inside its patch. Kept as an object like any other.
    pub truncated: bool,
}

/// An aerial image with its labelled objects, at the source's own resolution.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Where the scene came from (file name, or `world-<seed>`), for messages and reports.
    pub name: String,
    /// RGB pixels.
    pub image: RgbImage,
    /// Labelled objects.
    pub objects: Vec<LabeledObject>,
    /// The terrain class of each pixel, known only for the embedded world.
    pub terrain: Option<TerrainMap>,
}

/// Fraction of each terrain class in each cell (`[cell][class]`); rows sum to 1.
pub type CellTerrain = Vec<[f32; TERRAIN_CLASSES]>;

/// A scene seen through a search grid at model resolution.
#[derive(Clone, Debug)]
pub struct GriddedScene {
    /// Source name.
    pub name: String,
    /// The grid.
    pub grid: GridSpec,
    /// Pixels per cell side.
    pub cell_px: u32,
    /// The image resized to `cols·cell_px × rows·cell_px`.
    pub image: RgbImage,
    /// For each category present, which cells are target cells.
    pub labels: BTreeMap<Category, Vec<bool>>,
    /// Terrain fractions per cell, when the source has a terrain map.
    pub terrain: Option<CellTerrain>,
}

/// The categories with a target cell in some scene of `scenes`, in order: what a search for
/// a name none of them holds is told it could search for.
pub fn categories_present(scenes: &[GriddedScene]) -> BTreeSet<&Category> {
    scenes.iter().flat_map(GriddedScene::categories).collect()
}

impl GriddedScene {
    /// Cuts `scene` into `grid`, resizing its image to `cell_px` pixels per cell (non-square
    /// sources are stretched; the target rule is unchanged by that, as it compares areas).
    pub fn new(scene: &Scene, grid: GridSpec, cell_px: u32) -> Self {
        let (w, h) = (grid.cols as u32 * cell_px, grid.rows as u32 * cell_px);
        let image = if scene.image.dimensions() == (w, h) {
            scene.image.clone()
        } else {
            imageops::resize(&scene.image, w, h, imageops::FilterType::Triangle)
        };
        let (sw, sh) = (scene.image.width() as f32, scene.image.height() as f32);
        let mut labels: BTreeMap<Category, Vec<bool>> = BTreeMap::new();
        for obj in &scene.objects {
            let cells = grid.target_cells(&obj.polygon, sw, sh);
            if cells.is_empty() {
                continue;
            }
            let row = labels.entry(obj.category.clone()).or_insert_with(|| vec![false; grid.cells()]);
            for c in cells {
                row[c] = true;
            }
        }
        let terrain = scene.terrain.as_ref().map(|t| t.cell_fractions(grid));
        GriddedScene { name: scene.name.clone(), grid, cell_px, image, labels, terrain }
    }

    /// The categories with a target cell in this scene.
    pub fn categories(&self) -> impl Iterator<Item = &Category> {
        self.labels.iter().filter(|(_, row)| row.contains(&true)).map(|(c, _)| c)
    }

    /// Target-cell vector of `category` (all false when absent).
    pub fn targets(&self, category: &Category) -> Vec<bool> {
        self.labels.get(category).cloned().unwrap_or_else(|| vec![false; self.grid.cells()])
    }

    /// RGB bytes (row-major, `cell_px² × 3`) of cell `cell`'s patch.
    pub fn patch(&self, cell: usize) -> Vec<u8> {
        let (r, c) = self.grid.row_col(cell);
        let p = self.cell_px;
        let mut out = Vec::with_capacity((p * p * 3) as usize);
        for y in 0..p {
            for x in 0..p {
                out.extend_from_slice(&self.image.get_pixel(c as u32 * p + x, r as u32 * p + y).0);
            }
        }
        out
    }

    /// Number of target cells of `category`.
    pub fn target_count(&self, category: &Category) -> usize {
        self.labels.get(category).map_or(0, |row| row.iter().filter(|&&t| t).count())
    }
}
