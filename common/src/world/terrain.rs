//! The semantic terrain map of an embedded-world scene: one [`Terrain`] class per pixel.

use serde::{Deserialize, Serialize};

use crate::grid::GridSpec;

/// Number of terrain classes.
pub const TERRAIN_CLASSES: usize = 12;

/// Land-use class of a pixel. Objects are placed by it and the `terrain` baseline reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Terrain {
    /// Sea, river.
    Water = 0,
    /// Grassland, the default land cover.
    Grass,
    /// Woodland.
    Forest,
    /// Agricultural parcels.
    Field,
    /// Residential blocks.
    Urban,
    /// Streets and highways.
    Road,
    /// Airport runway.
    Runway,
    /// Airport apron, where aircraft park.
    Apron,
    /// Harbour piers.
    Dock,
    /// Industrial yards.
    Industrial,
    /// Parking lots.
    Parking,
    /// Beach along coastlines.
    Sand,
}

impl Terrain {
    /// Every class, in index order.
    pub const ALL: [Terrain; TERRAIN_CLASSES] = [
        Terrain::Water,
        Terrain::Grass,
        Terrain::Forest,
        Terrain::Field,
        Terrain::Urban,
        Terrain::Road,
        Terrain::Runway,
        Terrain::Apron,
        Terrain::Dock,
        Terrain::Industrial,
        Terrain::Parking,
        Terrain::Sand,
    ];

    /// Lower-case name, for tables.
    pub fn name(self) -> &'static str {
        match self {
            Terrain::Water => "water",
            Terrain::Grass => "grass",
            Terrain::Forest => "forest",
            Terrain::Field => "field",
            Terrain::Urban => "urban",
            Terrain::Road => "road",
            Terrain::Runway => "runway",
            Terrain::Apron => "apron",
            Terrain::Dock => "dock",
            Terrain::Industrial => "industrial",
            Terrain::Parking => "parking",
            Terrain::Sand => "sand",
        }
    }
}

/// Terrain class per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct TerrainMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    classes: Vec<Terrain>,
}

impl TerrainMap {
    /// A map of `width × height` pixels, all `fill`.
    pub fn new(width: u32, height: u32, fill: Terrain) -> Self {
        TerrainMap { width, height, classes: vec![fill; (width * height) as usize] }
    }

    /// Class at `(x, y)`; `None` outside the map.
    pub fn get(&self, x: i32, y: i32) -> Option<Terrain> {
        if x < 0 || y < 0 || x >= self.width as i32 || y >= self.height as i32 {
            return None;
        }
        Some(self.classes[(y as u32 * self.width + x as u32) as usize])
    }

    /// Sets `(x, y)`; ignores points outside the map.
    pub fn set(&mut self, x: i32, y: i32, t: Terrain) {
        if x >= 0 && y >= 0 && x < self.width as i32 && y < self.height as i32 {
            self.classes[(y as u32 * self.width + x as u32) as usize] = t;
        }
    }

    /// All pixels, row-major.
    pub fn pixels(&self) -> &[Terrain] {
        &self.classes
    }

    /// Fraction of each class in each cell of `grid` (the map spans the whole grid).
    pub fn cell_fractions(&self, grid: GridSpec) -> Vec<[f32; TERRAIN_CLASSES]> {
        let mut counts = vec![[0u32; TERRAIN_CLASSES]; grid.cells()];
        for (i, t) in self.classes.iter().enumerate() {
            let (x, y) = (i as u32 % self.width, i as u32 / self.width);
            let col = (x as usize * grid.cols / self.width as usize).min(grid.cols - 1);
            let row = (y as usize * grid.rows / self.height as usize).min(grid.rows - 1);
            counts[grid.index(row, col)][*t as usize] += 1;
        }
        counts
            .iter()
            .map(|c| {
                let total = c.iter().sum::<u32>().max(1) as f32;
                std::array::from_fn(|k| c[k] as f32 / total)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_fractions_count_pixels_per_cell() {
        let mut map = TerrainMap::new(4, 4, Terrain::Grass);
        map.set(0, 0, Terrain::Water);
        map.set(3, 3, Terrain::Road);
        map.set(9, 9, Terrain::Road); // outside: ignored
        let f = map.cell_fractions(GridSpec::new(2, 2));
        assert_eq!(f[0][Terrain::Water as usize], 0.25);
        assert_eq!(f[0][Terrain::Grass as usize], 0.75);
        assert_eq!(f[3][Terrain::Road as usize], 0.25);
        assert_eq!(f[1][Terrain::Grass as usize], 1.0);
        for row in &f {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
    }
}
