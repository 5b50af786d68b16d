//! Procedural layout of one embedded-world scene: terrain first (coast or river, fields and
//! forest, roads, town, airport, harbour, industry, parking), then objects placed by context.
//!
//! Everything is laid out in *world units*: a scene is 80 units across (a 5×5 grid of 16-unit
//! cells), and units map to pixels by `scale = image width / 80`, so a finer grid or a larger
//! cell size shows the same kind of scene at a higher resolution.
//!
//! The image is a window onto a larger landscape, as an aerial tile is: large structures (coast,
//! river, roads, town, airport, industry) are centred anywhere in and *around* the window, so
//! that a structure cut by the image edge is as likely as one in the middle and no cell is where
//! targets usually are.

use std::f32::consts::{FRAC_PI_2, PI};

use rand::{Rng, RngCore, seq::IndexedRandom};

use super::{
    noise::{fbm, hash01},
    objects::{ObjectKind, WorldObject},
    terrain::{Terrain, TerrainMap},
};
use crate::geometry::Point;

/// Scene side length in world units.
pub const SCENE_UNITS: f32 = 80.0;

/// Longest water crossing labelled a bridge, in world units.
const MAX_BRIDGE_UNITS: f32 = 14.0;

/// A laid-out scene before rendering.
pub struct Layout {
    /// Terrain class per pixel.
    pub terrain: TerrainMap,
    /// Objects, in pixel coordinates.
    pub objects: Vec<WorldObject>,
    /// Seed for render-time texture.
    pub texture_seed: u64,
}

/// Lays out one scene of `width × height` pixels from `rng`.
pub fn lay_out(width: u32, height: u32, rng: &mut dyn RngCore) -> Layout {
    let mut b = Builder {
        map: TerrainMap::new(width, height, Terrain::Grass),
        objects: Vec::new(),
        scale: width.min(height) as f32 / SCENE_UNITS,
        rng,
    };
    let texture_seed = b.rng.next_u64();
    b.land_cover();
    let water = b.water();
    let roads = b.main_roads(water == Water::River);
    // The airport comes before the town so that streets and houses never cover its apron.
    // More often than the 30% of scenes that should show one: a third of the sites lie outside.
    if b.rng.random_bool(0.75) {
        b.airport();
    }
    if b.rng.random_bool(0.6) {
        b.town();
    }
    let harbour = water != Water::None && b.rng.random_bool(0.7) && b.harbour();
    if b.rng.random_bool(if harbour { 0.6 } else { 0.3 }) {
        b.industrial();
    }
    b.ships(harbour);
    b.vehicles(&roads);
    // A pier or bridge can start outside the image; only objects centred in the scene count,
    // and only where a later structure (a pier over a town's edge) left their ground.
    let objects = std::mem::take(&mut b.objects);
    b.objects = objects
        .into_iter()
        .filter(|o| b.at(o.centre).is_some_and(|t| o.kind.ground().is_none_or(|g| g == t)))
        .collect();
    Layout { terrain: b.map, objects: b.objects, texture_seed }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Water {
    None,
    Coast,
    River,
}

/// A straight main road, in pixels.
struct Road {
    from: Point,
    to: Point,
    width: f32,
}

struct Builder<'r> {
    map: TerrainMap,
    objects: Vec<WorldObject>,
    /// Pixels per world unit.
    scale: f32,
    rng: &'r mut dyn RngCore,
}

impl Builder<'_> {
    fn w(&self) -> f32 {
        self.map.width as f32
    }

    fn h(&self) -> f32 {
        self.map.height as f32
    }

    /// A length in world units, drawn uniformly from `lo..hi`, in pixels.
    fn units(&mut self, lo: f32, hi: f32) -> f32 {
        self.rng.random_range(lo..hi) * self.scale
    }

    fn at(&self, p: Point) -> Option<Terrain> {
        self.map.get(p.x.floor() as i32, p.y.floor() as i32)
    }

    /// Grass, forest and field parcels from two noise fields.
    fn land_cover(&mut self) {
        let (seed, s) = (self.rng.next_u64(), self.scale);
        let forest_level = self.rng.random_range(0.55..0.75);
        let field_share = self.rng.random_range(0.0..0.6);
        let (pw, ph) = (self.rng.random_range(8.0..14.0) * s, self.rng.random_range(6.0..10.0) * s);
        for y in 0..self.map.height as i32 {
            for x in 0..self.map.width as i32 {
                let (fx, fy) = (x as f32, y as f32);
                let t = if fbm(seed, fx, fy, 24.0 * s) > forest_level {
                    Terrain::Forest
                } else if hash01(seed ^ 1, (fx / pw) as i64, (fy / ph) as i64) < field_share {
                    Terrain::Field
                } else {
                    Terrain::Grass
                };
                self.map.set(x, y, t);
            }
        }
    }

    /// Sea along one side with a noisy coastline and a beach, or a winding river, or none.
    fn water(&mut self) -> Water {
        let roll: f32 = self.rng.random();
        let seed = self.rng.next_u64();
        let (w, h, s) = (self.w(), self.h(), self.scale);
        if roll < 0.45 {
            let side = self.rng.random_range(0..4u8);
            // A coastline anywhere across the image: how much of it is sea varies from a strip
            // to nearly all, so sea is not more likely near the edges than in the middle.
            let depth = self.rng.random_range(0.05..0.95) * SCENE_UNITS * s;
            let beach = self.rng.random_range(0.0..2.0) * s;
            for y in 0..self.map.height as i32 {
                for x in 0..self.map.width as i32 {
                    let (fx, fy) = (x as f32, y as f32);
                    // Distance from the sea's edge of the image, and position along that edge.
                    let (dist, along) = match side {
                        0 => (fy, fx),
                        1 => (h - 1.0 - fy, fx),
                        2 => (fx, fy),
                        _ => (w - 1.0 - fx, fy),
                    };
                    let coast = depth + (fbm(seed, along, 0.0, 20.0 * s) - 0.5) * 16.0 * s;
                    if dist < coast {
                        self.map.set(x, y, Terrain::Water);
                    } else if dist < coast + beach {
                        self.map.set(x, y, Terrain::Sand);
                    }
                }
            }
            Water::Coast
        } else if roll < 0.7 {
            let vertical = self.rng.random_bool(0.5);
            let centre = self.rng.random_range(0.05..0.95);
            let amp = self.rng.random_range(2.0..10.0) * s;
            let freq = self.rng.random_range(0.5..1.5);
            let phase = self.rng.random_range(0.0..2.0 * PI);
            let half = self.rng.random_range(2.0..4.0) * s;
            for y in 0..self.map.height as i32 {
                for x in 0..self.map.width as i32 {
                    let (along, across, span, extent) =
                        if vertical { (y as f32, x as f32, h, w) } else { (x as f32, y as f32, w, h) };
                    let mid = centre * extent + amp * (2.0 * PI * freq * along / span + phase).sin();
                    if (across - mid).abs() < half {
                        self.map.set(x, y, Terrain::Water);
                    }
                }
            }
            Water::River
        } else {
            Water::None
        }
    }

    /// One to three straight roads across the scene. Over a river they become bridges; at the
    /// sea they stop. Where two roads cross there is often a roundabout.
    fn main_roads(&mut self, bridges: bool) -> Vec<Road> {
        let n = self.rng.random_range(1..=3);
        let mut roads: Vec<Road> = Vec::new();
        for _ in 0..n {
            let (w, h) = (self.w(), self.h());
            let straight = self.rng.random_bool(0.7);
            let angle = if straight {
                *[0.0, FRAC_PI_2].choose(self.rng).unwrap() + self.rng.random_range(-0.15..0.15)
            } else {
                self.rng.random_range(0.0..PI)
            };
            // Lines at any angle through points of the image cross its middle more often than its
            // corners; through points of a wider square they cover it nearly evenly.
            let spread = if straight { 0.0..1.0 } else { -0.5..1.5 };
            let c = Point::new(self.rng.random_range(spread.clone()) * w, self.rng.random_range(spread) * h);
            let reach = w + h;
            let (dx, dy) = (angle.cos() * reach, angle.sin() * reach);
            let road = Road {
                from: Point::new(c.x - dx, c.y - dy),
                to: Point::new(c.x + dx, c.y + dy),
                width: self.units(1.5, 2.5),
            };
            if bridges {
                self.bridges_over(&road);
            }
            self.paint_segment(road.from, road.to, road.width, Terrain::Road, bridges);
            roads.push(road);
        }
        for i in 0..roads.len() {
            for j in i + 1..roads.len() {
                if let Some(p) = intersection(&roads[i], &roads[j])
                    && p.x > 0.0
                    && p.y > 0.0
                    && p.x < self.w()
                    && p.y < self.h()
                    && self.rng.random_bool(0.6)
                {
                    let d = self.units(5.0, 7.0);
                    self.objects.push(WorldObject::new(ObjectKind::Roundabout, p, d, d, 0.0));
                }
            }
        }
        roads
    }

    /// A bridge object for each run of water pixels the road crosses.
    fn bridges_over(&mut self, road: &Road) {
        let len = dist(road.from, road.to);
        let steps = (len / 0.5).ceil() as usize;
        let mut run_start: Option<f32> = None;
        for k in 0..=steps {
            let t = k as f32 / steps as f32;
            let p = lerp(road.from, road.to, t);
            let wet = self.at(p) == Some(Terrain::Water);
            match (wet, run_start) {
                (true, None) => run_start = Some(t),
                // A road running along the river rather than across it gets no bridge label.
                (false, Some(t0)) if (t - t0) * len > MAX_BRIDGE_UNITS * self.scale => run_start = None,
                (false, Some(t0)) => {
                    let mid = lerp(road.from, road.to, (t0 + t) * 0.5);
                    let span = (t - t0) * len + 2.0 * self.scale;
                    let angle = (road.to.y - road.from.y).atan2(road.to.x - road.from.x);
                    self.objects.push(WorldObject::new(ObjectKind::Bridge, mid, span, road.width + self.scale, angle));
                    run_start = None;
                }
                _ => {}
            }
        }
    }

    /// A town: a noisy blob of urban blocks on land with a street grid, pools beside the
    /// houses, tennis courts and parking lots.
    fn town(&mut self) {
        let Some(c) = self.find_site(20.0) else { return };
        let seed = self.rng.next_u64();
        let radius = self.units(18.0, 40.0);
        let spacing = self.units(8.0, 12.0).max(4.0);
        let street = self.scale.max(1.0);
        let r = radius as i32 + 2;
        for y in c.y as i32 - r..=c.y as i32 + r {
            for x in c.x as i32 - r..=c.x as i32 + r {
                let (fx, fy) = (x as f32, y as f32);
                let d = dist(c, Point::new(fx, fy));
                let edge = radius * (0.7 + 0.6 * fbm(seed, fx, fy, 16.0 * self.scale));
                match self.map.get(x, y) {
                    Some(Terrain::Water | Terrain::Road | Terrain::Runway | Terrain::Apron) | None => continue,
                    _ if d > edge => continue,
                    _ => {}
                }
                let on_street = (fx - c.x).rem_euclid(spacing) < street || (fy - c.y).rem_euclid(spacing) < street;
                self.map.set(x, y, if on_street { Terrain::Road } else { Terrain::Urban });
            }
        }
        for _ in 0..self.rng.random_range(0..=3) {
            let (l, wd) = (self.units(6.0, 10.0), self.units(4.0, 6.0));
            if let Some(p) = self.find(&[Terrain::Urban], 30) {
                self.paint_box(p, l, wd, 0.0, Terrain::Parking, &[Terrain::Water, Terrain::Runway, Terrain::Apron]);
                self.park_vehicles(p, l, wd);
            }
        }
        let pools = if self.rng.random_bool(0.7) { self.rng.random_range(1..=7) } else { 0 };
        for _ in 0..pools {
            if let Some(p) = self.find(&[Terrain::Urban], 30) {
                let (l, wd) = (self.units(2.0, 3.5), self.units(1.3, 2.0));
                let a = self.rng.random_range(0.0..PI);
                self.objects.push(WorldObject::new(ObjectKind::SwimmingPool, p, l, wd, a));
            }
        }
        let courts = if self.rng.random_bool(0.5) { self.rng.random_range(1..=3) } else { 0 };
        for _ in 0..courts {
            if let Some(p) = self.find(&[Terrain::Urban, Terrain::Grass], 30) {
                let (l, wd) = (self.units(4.0, 5.0), self.units(2.2, 2.6));
                let a = *[0.0, FRAC_PI_2].choose(self.rng).unwrap();
                self.objects.push(WorldObject::new(ObjectKind::TennisCourt, p, l, wd, a));
            }
        }
    }

    /// Small vehicles in rows across a parking lot.
    fn park_vehicles(&mut self, c: Point, l: f32, wd: f32) {
        let n = self.rng.random_range(0..=6);
        for _ in 0..n {
            let p =
                Point::new(c.x + self.rng.random_range(-0.4..0.4) * l, c.y + self.rng.random_range(-0.35..0.35) * wd);
            let (vl, vw) = (self.units(1.6, 2.2), self.units(1.0, 1.2));
            self.objects.push(
                WorldObject::new(ObjectKind::SmallVehicle, p, vl, vw, FRAC_PI_2).with_variant(self.rng.next_u32()),
            );
        }
    }

    /// A runway with an apron beside it; planes park on the apron, helicopters at one end.
    fn airport(&mut self) {
        for _ in 0..10 {
            let Some(c) = self.find_site(24.0) else {
                return;
            };
            let angle = *[0.0, FRAC_PI_2].choose(self.rng).unwrap() + self.rng.random_range(-0.2..0.2);
            let (len, width) = (self.units(45.0, 65.0), self.units(2.5, 3.5));
            let (apron_len, apron_w) = (self.units(22.0, 32.0), self.units(10.0, 14.0));
            let normal = Point::new(-angle.sin(), angle.cos());
            let off = width * 0.5 + self.scale * 2.0 + apron_w * 0.5;
            let apron = Point::new(c.x + normal.x * off, c.y + normal.y * off);
            if !self.mostly_dry(apron, apron_len, apron_w, angle) {
                continue;
            }
            self.paint_box(c, len, width, angle, Terrain::Runway, &[Terrain::Water]);
            self.paint_box(apron, apron_len, apron_w, angle, Terrain::Apron, &[Terrain::Water]);
            let planes = self.rng.random_range(1..=7);
            let (dir, across) = (Point::new(angle.cos(), angle.sin()), normal);
            for k in 0..planes {
                let u = (k as f32 + 0.5) / planes as f32 - 0.5;
                let v = self.rng.random_range(-0.2..0.2);
                let p = Point::new(
                    apron.x + dir.x * u * apron_len * 0.85 + across.x * v * apron_w,
                    apron.y + dir.y * u * apron_len * 0.85 + across.y * v * apron_w,
                );
                let size = self.units(4.0, 6.5);
                self.objects.push(WorldObject::new(ObjectKind::Plane, p, size, size, angle + FRAC_PI_2));
            }
            if self.rng.random_bool(0.5) {
                for _ in 0..self.rng.random_range(1..=3) {
                    let u = self.rng.random_range(0.3..0.45) * if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    let v = self.rng.random_range(-0.35..0.35);
                    let p = Point::new(
                        apron.x + dir.x * u * apron_len + across.x * v * apron_w,
                        apron.y + dir.y * u * apron_len + across.y * v * apron_w,
                    );
                    let size = self.units(3.0, 4.0);
                    let a = self.rng.random_range(0.0..PI);
                    self.objects.push(WorldObject::new(ObjectKind::Helicopter, p, size, size, a));
                }
            }
            return;
        }
    }

    /// Piers from one stretch of shore into the water; each pier is a `harbor` object.
    /// Returns whether a harbour was built.
    fn harbour(&mut self) -> bool {
        let shore = self.shore_points();
        let Some(&(p, into)) = shore.choose(self.rng) else {
            return false;
        };
        let along = Point::new(-into.y, into.x);
        let piers = self.rng.random_range(1..=4);
        let spacing = self.units(5.0, 8.0);
        for k in 0..piers {
            let offset = (k as f32 - (piers - 1) as f32 * 0.5) * spacing;
            let len = self.units(6.0, 12.0);
            let base = Point::new(p.x + along.x * offset, p.y + along.y * offset);
            let c = Point::new(base.x + into.x * (len * 0.5 - self.scale), base.y + into.y * (len * 0.5 - self.scale));
            let angle = into.y.atan2(into.x);
            let wd = self.units(1.8, 2.6);
            self.paint_box(c, len, wd, angle, Terrain::Dock, &[]);
            self.objects.push(WorldObject::new(ObjectKind::Harbor, c, len, wd, angle));
            // Ships moor alongside the pier.
            for side in [-1.0f32, 1.0] {
                if self.rng.random_bool(0.5) {
                    let sl = self.units(4.0, 7.0).min(len);
                    let gap = wd * 0.5 + self.scale * 1.2;
                    let at = Point::new(c.x + along.x * side * gap, c.y + along.y * side * gap);
                    if self.at(at) == Some(Terrain::Water) {
                        let sw = self.units(1.5, 2.3);
                        self.objects.push(WorldObject::new(ObjectKind::Ship, at, sl, sw, angle));
                    }
                }
            }
        }
        // A storage-tank yard on land behind the docks.
        if self.rng.random_bool(0.5) {
            let back = self.units(8.0, 14.0);
            let yard = Point::new(p.x - into.x * back, p.y - into.y * back);
            self.tank_yard(yard);
        }
        true
    }

    /// Land pixels next to water, with the unit direction pointing into the water.
    fn shore_points(&self) -> Vec<(Point, Point)> {
        let mut out = Vec::new();
        let step = (self.scale * 2.0).max(1.0) as usize;
        for y in (2..self.map.height as i32 - 2).step_by(step) {
            for x in (2..self.map.width as i32 - 2).step_by(step) {
                if matches!(self.map.get(x, y), Some(Terrain::Water | Terrain::Road) | None) {
                    continue;
                }
                for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let wet = (1..=3).all(|k| self.map.get(x + dx * k, y + dy * k) == Some(Terrain::Water));
                    if wet {
                        out.push((Point::new(x as f32 + 0.5, y as f32 + 0.5), Point::new(dx as f32, dy as f32)));
                        break;
                    }
                }
            }
        }
        out
    }

    /// Ships at sea and on rivers: more, and closer inshore, around a harbour.
    fn ships(&mut self, harbour: bool) {
        let n = if harbour { self.rng.random_range(0..=6) } else { self.rng.random_range(0..=2) };
        for _ in 0..n {
            if let Some(p) = self.find(&[Terrain::Water], 40) {
                let (l, wd) = (self.units(4.0, 8.0), self.units(1.5, 2.5));
                let a = self.rng.random_range(0.0..PI);
                self.objects.push(WorldObject::new(ObjectKind::Ship, p, l, wd, a));
            }
        }
    }

    /// An industrial yard with a cluster of storage tanks and a few trucks.
    fn industrial(&mut self) {
        if let Some(c) = self.find_site(10.0) {
            self.tank_yard(c);
        }
    }

    fn tank_yard(&mut self, c: Point) {
        let (l, wd) = (self.units(14.0, 22.0), self.units(10.0, 16.0));
        self.paint_box(
            c,
            l,
            wd,
            0.0,
            Terrain::Industrial,
            &[Terrain::Water, Terrain::Runway, Terrain::Apron, Terrain::Urban, Terrain::Dock],
        );
        let d = self.units(2.5, 4.5);
        let (nx, ny) = (self.rng.random_range(1..=4), self.rng.random_range(1..=2));
        for i in 0..nx {
            for j in 0..ny {
                let p = Point::new(c.x - l * 0.3 + i as f32 * d * 1.3, c.y - wd * 0.25 + j as f32 * d * 1.3);
                if self.at(p) == Some(Terrain::Industrial) {
                    self.objects.push(WorldObject::new(ObjectKind::StorageTank, p, d, d, 0.0));
                }
            }
        }
        for _ in 0..self.rng.random_range(0..=3) {
            let p = Point::new(c.x + self.rng.random_range(-0.45..0.45) * l, c.y + wd * 0.4);
            if self.at(p) == Some(Terrain::Industrial) {
                let (vl, vw) = (self.units(3.0, 4.5), self.units(1.2, 1.6));
                self.objects
                    .push(WorldObject::new(ObjectKind::LargeVehicle, p, vl, vw, 0.0).with_variant(self.rng.next_u32()));
            }
        }
    }

    /// Traffic: cars on any road, trucks mostly on the main roads.
    fn vehicles(&mut self, roads: &[Road]) {
        for _ in 0..self.rng.random_range(0..=10) {
            if let Some(p) = self.find(&[Terrain::Road], 40) {
                let a = self.road_direction(p);
                let (l, wd) = (self.units(1.6, 2.2), self.units(1.0, 1.2));
                self.objects
                    .push(WorldObject::new(ObjectKind::SmallVehicle, p, l, wd, a).with_variant(self.rng.next_u32()));
            }
        }
        for _ in 0..self.rng.random_range(0..=4) {
            let Some(road) = roads.choose(self.rng) else {
                break;
            };
            let p = lerp(road.from, road.to, self.rng.random_range(0.0..1.0));
            if self.at(p) == Some(Terrain::Road) {
                let a = (road.to.y - road.from.y).atan2(road.to.x - road.from.x);
                let (l, wd) = (self.units(3.0, 4.5), self.units(1.2, 1.6));
                self.objects
                    .push(WorldObject::new(ObjectKind::LargeVehicle, p, l, wd, a).with_variant(self.rng.next_u32()));
            }
        }
    }

    /// Along a road pixel's longer extent: horizontal or vertical.
    fn road_direction(&self, p: Point) -> f32 {
        let run = |dx: i32, dy: i32| {
            (1..6).take_while(|k| self.map.get(p.x as i32 + dx * k, p.y as i32 + dy * k) == Some(Terrain::Road)).count()
        };
        if run(1, 0) + run(-1, 0) >= run(0, 1) + run(0, -1) { 0.0 } else { FRAC_PI_2 }
    }

    /// A random pixel centre of one of `classes`, trying `tries` times.
    fn find(&mut self, classes: &[Terrain], tries: usize) -> Option<Point> {
        (0..tries).find_map(|_| {
            let p = Point::new(self.rng.random_range(0.0..self.w()), self.rng.random_range(0.0..self.h()));
            let t = self.at(p)?;
            classes.contains(&t).then_some(p)
        })
    }

    /// A site for a structure that reaches `reach` world units from its centre: a point up to
    /// `reach` outside the image (so the structure is cut by the edge as often as not), on land
    /// where the image shows it.
    fn find_site(&mut self, reach: f32) -> Option<Point> {
        let r = reach * self.scale;
        (0..30).find_map(|_| {
            let p = Point::new(self.rng.random_range(-r..self.w() + r), self.rng.random_range(-r..self.h() + r));
            (self.at(p) != Some(Terrain::Water)).then_some(p)
        })
    }

    /// Whether at least 90% of an oriented box lies on land (outside the image counts as land).
    fn mostly_dry(&self, c: Point, l: f32, wd: f32, angle: f32) -> bool {
        let (s, co) = angle.sin_cos();
        let (mut dry, mut total) = (0, 0);
        for i in 0..8 {
            for j in 0..4 {
                let (u, v) = ((i as f32 + 0.5) / 8.0 - 0.5, (j as f32 + 0.5) / 4.0 - 0.5);
                let p = Point::new(c.x + u * l * co - v * wd * s, c.y + u * l * s + v * wd * co);
                total += 1;
                if self.at(p) != Some(Terrain::Water) {
                    dry += 1;
                }
            }
        }
        dry * 10 >= total * 9
    }

    /// Paints an oriented box, leaving pixels of the `keep` classes untouched.
    fn paint_box(&mut self, c: Point, l: f32, wd: f32, angle: f32, t: Terrain, keep: &[Terrain]) {
        let (s, co) = angle.sin_cos();
        let r = (l.hypot(wd) * 0.5).ceil() as i32 + 1;
        for y in c.y as i32 - r..=c.y as i32 + r {
            for x in c.x as i32 - r..=c.x as i32 + r {
                let (dx, dy) = (x as f32 + 0.5 - c.x, y as f32 + 0.5 - c.y);
                let (u, v) = (dx * co + dy * s, -dx * s + dy * co);
                if u.abs() <= l * 0.5
                    && v.abs() <= wd * 0.5
                    && self.map.get(x, y).is_some_and(|old| !keep.contains(&old))
                {
                    self.map.set(x, y, t);
                }
            }
        }
    }

    /// Paints a thick segment; over water only when `over_water` (a bridge deck).
    fn paint_segment(&mut self, a: Point, b: Point, width: f32, t: Terrain, over_water: bool) {
        let (mid, len) = (lerp(a, b, 0.5), dist(a, b));
        let angle = (b.y - a.y).atan2(b.x - a.x);
        // Clip the painted extent to the image: roads are far longer than the scene.
        let keep: &[Terrain] = if over_water { &[] } else { &[Terrain::Water] };
        let (s, co) = angle.sin_cos();
        let (half_w, half_l) = (width * 0.5, len * 0.5);
        for y in 0..self.map.height as i32 {
            for x in 0..self.map.width as i32 {
                let (dx, dy) = (x as f32 + 0.5 - mid.x, y as f32 + 0.5 - mid.y);
                let (u, v) = (dx * co + dy * s, -dx * s + dy * co);
                if u.abs() <= half_l && v.abs() <= half_w && self.map.get(x, y).is_some_and(|old| !keep.contains(&old))
                {
                    self.map.set(x, y, t);
                }
            }
        }
    }
}

fn dist(a: Point, b: Point) -> f32 {
    (a.x - b.x).hypot(a.y - b.y)
}

fn lerp(a: Point, b: Point, t: f32) -> Point {
    Point::new(a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t)
}

/// Crossing point of two road centre lines, if they are not parallel.
fn intersection(a: &Road, b: &Road) -> Option<Point> {
    let (d1, d2) = (Point::new(a.to.x - a.from.x, a.to.y - a.from.y), Point::new(b.to.x - b.from.x, b.to.y - b.from.y));
    let den = d1.x * d2.y - d1.y * d2.x;
    if den.abs() < 1e-3 * dist(a.from, a.to) * dist(b.from, b.to) {
        return None;
    }
    let t = ((b.from.x - a.from.x) * d2.y - (b.from.y - a.from.y) * d2.x) / den;
    Some(lerp(a.from, a.to, t))
}
