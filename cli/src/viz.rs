//! PNG drawings for people to look at: a scene with its grid and target cells, and an episode
//! (what the searcher saw, and which queries hit).

use image::{Rgb, RgbImage, imageops};

use diffvas_common::{category::Category, scene::GriddedScene};

/// Outline colours for target categories, in the order they are given.
const PALETTE: [[u8; 3]; 6] =
    [[255, 40, 40], [255, 220, 0], [0, 230, 255], [255, 0, 255], [120, 255, 80], [255, 140, 0]];

/// The scene enlarged `zoom` times, with grid lines and each target cell of `targets` outlined
/// in that target's colour (nested outlines when a cell holds several).
pub fn draw_scene(scene: &GriddedScene, targets: &[Category], zoom: u32) -> RgbImage {
    let mut img = enlarge(&scene.image, zoom);
    draw_grid(&mut img, scene, zoom);
    for (k, cat) in targets.iter().enumerate() {
        for (cell, _) in scene.targets(cat).iter().enumerate().filter(|(_, t)| **t) {
            outline_cell(&mut img, scene, zoom, cell, k as u32 * 2 + 1, PALETTE[k % PALETTE.len()]);
        }
    }
    img
}

/// An episode: the image with unrevealed cells darkened, each query outlined green (hit) or
/// red (miss), next to the full scene with its target cells.
pub fn draw_episode(
    scene: &GriddedScene,
    targets: &[Category],
    revealed: &[bool],
    queries: &[(usize, bool)],
    zoom: u32,
) -> RgbImage {
    let mut seen = enlarge(&scene.image, zoom);
    let cell = scene.cell_px * zoom;
    for (i, &r) in revealed.iter().enumerate() {
        if !r {
            let (row, col) = scene.grid.row_col(i);
            for y in row as u32 * cell..(row as u32 + 1) * cell {
                for x in col as u32 * cell..(col as u32 + 1) * cell {
                    let p = seen.get_pixel_mut(x, y);
                    p.0 = p.0.map(|c| c / 5);
                }
            }
        }
    }
    draw_grid(&mut seen, scene, zoom);
    for &(c, hit) in queries {
        outline_cell(&mut seen, scene, zoom, c, 1, if hit { [40, 255, 40] } else { [255, 40, 40] });
    }
    let truth = draw_scene(scene, targets, zoom);
    let gap = 4 * zoom;
    let mut out = RgbImage::from_pixel(seen.width() * 2 + gap, seen.height(), Rgb([255, 255, 255]));
    imageops::replace(&mut out, &seen, 0, 0);
    imageops::replace(&mut out, &truth, (seen.width() + gap) as i64, 0);
    out
}

fn enlarge(img: &RgbImage, zoom: u32) -> RgbImage {
    imageops::resize(img, img.width() * zoom, img.height() * zoom, imageops::FilterType::Nearest)
}

fn draw_grid(img: &mut RgbImage, scene: &GriddedScene, zoom: u32) {
    let cell = scene.cell_px * zoom;
    let (w, h) = img.dimensions();
    for y in 0..h {
        for x in 0..w {
            if x % cell == 0 || y % cell == 0 {
                img.put_pixel(x, y, Rgb([255, 255, 255]));
            }
        }
    }
}

/// Draws a 2-pixel outline `inset` pixels inside cell `c`.
fn outline_cell(img: &mut RgbImage, scene: &GriddedScene, zoom: u32, c: usize, inset: u32, rgb: [u8; 3]) {
    let cell = scene.cell_px * zoom;
    let (row, col) = scene.grid.row_col(c);
    let (x0, y0) = (col as u32 * cell + inset, row as u32 * cell + inset);
    let (x1, y1) = ((col as u32 + 1) * cell - 1 - inset, (row as u32 + 1) * cell - 1 - inset);
    for y in y0..=y1 {
        for x in x0..=x1 {
            if x < x0 + 2 || x + 2 > x1 || y < y0 + 2 || y + 2 > y1 {
                img.put_pixel(x, y, Rgb(rgb));
            }
        }
    }
}
