//! Cutting a large image into square windows, each its own scene.

use image::imageops;

use crate::{
    geometry::{Point, Rect, clipped_area},
    scene::Scene,
};

/// Cuts `scene` into `size × size` windows (row-major, named `NAME@x,y`) that cover all of it:
/// steps of `size`, and where the image is not a multiple of `size`, a last window flush with
/// its far edge, overlapping the one before (as the DOTA devkit's `ImgSplit` does), so no
/// strip of the image is dropped. An image smaller than `size` either way stays one scene. A
/// window keeps the objects that overlap it, in window coordinates; the target rule then
/// decides which cells they mark.
pub fn tile(scene: &Scene, size: u32) -> Vec<Scene> {
    let (w, h) = scene.image.dimensions();
    if size == 0 || (w < size && h < size) {
        return vec![scene.clone()];
    }
    let mut out = Vec::new();
    for y0 in window_starts(h, size) {
        for x0 in window_starts(w, size) {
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

/// Where windows of `size` start along a side of `len` pixels: every `size`, plus one flush with
/// the far end when `size` does not divide `len`; one window at 0 when the side is shorter.
fn window_starts(len: u32, size: u32) -> Vec<u32> {
    if len <= size {
        return vec![0];
    }
    let mut starts: Vec<u32> = (0..=len - size).step_by(size as usize).collect();
    if !len.is_multiple_of(size) {
        starts.push(len - size);
    }
    starts
}

#[cfg(test)]
mod tests {
    use super::window_starts;

    #[test]
    fn windows_cover_the_side_and_the_last_is_flush_with_its_end() {
        assert_eq!(window_starts(1024, 512), [0, 512]);
        assert_eq!(window_starts(1100, 512), [0, 512, 588]);
        assert_eq!(window_starts(300, 512), [0]);
        assert_eq!(window_starts(513, 512), [0, 1]);
    }
}
