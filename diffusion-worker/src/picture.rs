//! `diffvas reconstruct`: one picture of a reconstruction — what was observed, each sample,
//! the uncertainty map, and the truth, side by side.

use diffvas_common::scene::GriddedScene;
use image::{Rgb, RgbImage, imageops};

use crate::cgm::{Cgm, ReconInput};

/// Draws `observed | sample 1 … S | uncertainty | truth`, each panel enlarged `zoom` times.
pub fn reconstruction_panel(
    cgm: &Cgm,
    scene: &GriddedScene,
    observed: &[usize],
    samples: usize,
    zoom: u32,
) -> RgbImage {
    let (n, d) = (cgm.grid.cells(), cgm.latent_dim);
    let input = ReconInput { observed: observed.iter().map(|&c| (c, scene.patch(c))).collect(), seed: 0 };
    let out = cgm.reconstruct(&[input], samples).remove(0);
    let cell = scene.cell_px;
    let mut seen = RgbImage::from_pixel(scene.image.width(), scene.image.height(), Rgb([0, 0, 0]));
    for &c in observed {
        let (r, col) = scene.grid.row_col(c);
        let patch = imageops::crop_imm(&scene.image, col as u32 * cell, r as u32 * cell, cell, cell).to_image();
        imageops::replace(&mut seen, &patch, (col as u32 * cell) as i64, (r as u32 * cell) as i64);
    }
    let mut panels = vec![seen];
    panels.extend(out.samples.chunks(n * d).map(|s| cgm.decode_grid(s)));
    let max_u = out.uncertainty.iter().copied().fold(1e-6, f32::max);
    let mut heat = RgbImage::new(scene.image.width(), scene.image.height());
    for (c, u) in out.uncertainty.iter().enumerate() {
        let (r, col) = scene.grid.row_col(c);
        let v = (u / max_u * 255.0) as u8;
        for y in 0..cell {
            for x in 0..cell {
                heat.put_pixel(col as u32 * cell + x, r as u32 * cell + y, Rgb([v, v / 3, 255 - v]));
            }
        }
    }
    panels.push(heat);
    panels.push(scene.image.clone());
    let (w, h) = (scene.image.width() * zoom, scene.image.height() * zoom);
    let gap = 2 * zoom;
    let mut canvas = RgbImage::from_pixel(panels.len() as u32 * (w + gap) - gap, h, Rgb([255, 255, 255]));
    for (i, p) in panels.iter().enumerate() {
        let big = imageops::resize(p, w, h, imageops::FilterType::Nearest);
        imageops::replace(&mut canvas, &big, (i as u32 * (w + gap)) as i64, 0);
    }
    canvas
}
