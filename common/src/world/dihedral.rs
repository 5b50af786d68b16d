//! A random symmetry of the square for each scene. Aerial images have no canonical orientation,
//! so a scene's layout is mirrored and turned before it is drawn: the terrain map, the objects and
//! therefore their labels move together, and no side of the image is where targets usually are.

use rand::{Rng, RngCore};

use super::{layout::Layout, objects::WorldObject, terrain::TerrainMap};
use crate::geometry::Point;

/// Mirror (x → width − x) first, then clockwise quarter turns (image coordinates, y down).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dihedral {
    /// Whether the scene is mirrored left to right.
    pub mirror: bool,
    /// Clockwise quarter turns, 0..4 (only square scenes are turned).
    pub quarter_turns: u8,
}

impl Dihedral {
    /// One of the 8 symmetries of a square scene, or of the 2 mirrorings of a non-square one.
    pub fn random(rng: &mut dyn RngCore, square: bool) -> Self {
        Dihedral { mirror: rng.random_bool(0.5), quarter_turns: if square { rng.random_range(0..4) } else { 0 } }
    }

    /// The layout seen through this symmetry.
    pub fn apply(self, layout: Layout) -> Layout {
        let map = &layout.terrain;
        let (w, h) = (map.width, map.height);
        assert!(self.quarter_turns == 0 || w == h, "only square scenes turn");
        let mut terrain = TerrainMap::new(w, h, map.pixels()[0]);
        for (i, t) in map.pixels().iter().enumerate() {
            let (x, y) = ((i as u32 % w) as f32 + 0.5, (i as u32 / w) as f32 + 0.5);
            let p = self.point(Point::new(x, y), w as f32, h as f32);
            terrain.set(p.x.floor() as i32, p.y.floor() as i32, *t);
        }
        let objects = layout.objects.iter().map(|o| self.object(o, w as f32, h as f32)).collect();
        Layout { terrain, objects, texture_seed: layout.texture_seed }
    }

    fn point(self, p: Point, w: f32, h: f32) -> Point {
        let mut p = if self.mirror { Point::new(w - p.x, p.y) } else { p };
        for _ in 0..self.quarter_turns {
            p = Point::new(h - p.y, p.x);
        }
        p
    }

    fn object(self, o: &WorldObject, w: f32, h: f32) -> WorldObject {
        // A direction (cos a, sin a) mirrors to (−cos a, sin a) and turns to (−sin a, cos a).
        let mut angle = if self.mirror { std::f32::consts::PI - o.angle } else { o.angle };
        angle += f32::from(self.quarter_turns) * std::f32::consts::FRAC_PI_2;
        WorldObject { centre: self.point(o.centre, w, h), angle, ..*o }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        geometry::{oriented_box, polygon_area},
        world::{objects::ObjectKind, terrain::Terrain},
    };

    fn layout() -> Layout {
        let mut terrain = TerrainMap::new(4, 4, Terrain::Grass);
        terrain.set(0, 0, Terrain::Water);
        terrain.set(1, 0, Terrain::Road);
        let ship = WorldObject::new(ObjectKind::Ship, Point::new(1.0, 0.5), 2.0, 1.0, 0.0);
        Layout { terrain, objects: vec![ship], texture_seed: 9 }
    }

    #[test]
    fn a_quarter_turn_moves_the_top_left_corner_to_the_top_right() {
        let turned = Dihedral { mirror: false, quarter_turns: 1 }.apply(layout());
        assert_eq!(turned.terrain.get(3, 0), Some(Terrain::Water));
        assert_eq!(turned.terrain.get(3, 1), Some(Terrain::Road));
        assert_eq!(turned.terrain.get(0, 0), Some(Terrain::Grass));
        let ship = turned.objects[0];
        assert_eq!(ship.centre, Point::new(3.5, 1.0));
        // The ship pointed along x; turned, it points along y.
        let corners = oriented_box(ship.centre, ship.length, ship.width, ship.angle);
        let (xs, ys): (Vec<f32>, Vec<f32>) = corners.iter().map(|p| (p.x, p.y)).unzip();
        let span = |v: &[f32]| v.iter().cloned().fold(f32::MIN, f32::max) - v.iter().cloned().fold(f32::MAX, f32::min);
        assert!((span(&xs) - 1.0).abs() < 1e-5 && (span(&ys) - 2.0).abs() < 1e-5, "{corners:?}");
    }

    #[test]
    fn a_mirror_swaps_left_and_right_and_keeps_areas() {
        let mirrored = Dihedral { mirror: true, quarter_turns: 0 }.apply(layout());
        assert_eq!(mirrored.terrain.get(3, 0), Some(Terrain::Water));
        assert_eq!(mirrored.terrain.get(2, 0), Some(Terrain::Road));
        assert_eq!(mirrored.objects[0].centre, Point::new(3.0, 0.5));
        let o = mirrored.objects[0];
        assert!((polygon_area(&oriented_box(o.centre, o.length, o.width, o.angle)) - 2.0).abs() < 1e-5);
    }

    #[test]
    fn every_symmetry_is_a_permutation_of_the_pixels() {
        for s in 0..8u8 {
            let d = Dihedral { mirror: s >= 4, quarter_turns: s % 4 };
            let out = d.apply(layout());
            let count = |m: &TerrainMap, t| m.pixels().iter().filter(|&&p| p == t).count();
            for t in [Terrain::Water, Terrain::Road, Terrain::Grass] {
                assert_eq!(count(&out.terrain, t), count(&layout().terrain, t), "{d:?}");
            }
        }
    }
}
