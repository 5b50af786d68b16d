//! Cutting a large image into square windows, each its own scene.

use image::imageops;

use crate::{
    geometry::{Point, Rect, clipped_area},
    scene::Scene,
};

/// Cuts `scene` into non-overlapping `size × size` windows (row-major, named `NAME@x,y`).
/// An image smaller than `size` either way stays one scene. A window keeps the objects that
/// overlap it, in window coordinates; the target rule then decides which cells they mark.
pub fn tile(scene: &Scene, size: u32) -> Vec<Scene> {
    let (w, h) = scene.image.dimensions();
    if size == 0 || (w < size && h < size) {
        return vec![scene.clone()];
    }
    let mut out = Vec::new();
    for y0 in (0..=h.saturating_sub(size)).step_by(size as usize) {
        for x0 in (0..=w.saturating_sub(size)).step_by(size as usize) {
            let (tw, th) = (size.min(w), size.min(h));
            let window = Rect { x0: x0 as f32, y0: y0 as f32, x1: (x0 + tw) as f32, y1: (y0 + th) as f32 };
            let objects = scene
                .objects
                .iter()
                .filter(|o| clipped_area(&o.polygon, window) > 0.0)
                .map(|o| {
                    let mut o = o.clone();
                    o.polygon = o.polygon.iter().map(|p| Point::new(p.x - x0 as f32, p.y - y0 as f32)).collect();
                    o
                })
                .collect();
            out.push(Scene {
                name: format!("{}@{x0},{y0}", scene.name),
                image: imageops::crop_imm(&scene.image, x0, y0, tw, th).to_image(),
                objects,
                terrain: None,
            });
        }
    }
    out
}
