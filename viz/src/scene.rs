//! PNG drawings for people to look at: a scene with its grid and target cells, an episode
//! (what the searcher saw, and which queries hit), and an episode step by step.

use image::{Rgb, RgbImage, imageops};

use diffvas_actor::lockstep::TracedStep;
use diffvas_common::{category::Category, scene::GriddedScene};

use crate::lettering::{LINE, text};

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
    let seen = revealed_view(scene, revealed, queries, zoom);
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

/// Columns of an episode strip.
const STRIP_COLUMNS: [&str; 4] = ["revealed (next query yellow)", "reconstruction", "uncertainty", "planner's scores"];

/// Width of the strip's left margin, where each row says what happened.
const STRIP_MARGIN: u32 = 150;

/// The search step by step, one row per query: what was revealed before it (hits green, misses
/// red, the coming query yellow), the CGM's decoded reconstruction, its uncertainty and the
/// planner's scores over the cells (brighter: higher; each row scaled to its own maximum),
/// then a last row with the scene and its target cells.
pub fn draw_episode_strip(scene: &GriddedScene, targets: &[Category], trace: &[TracedStep], zoom: u32) -> RgbImage {
    let frames = episode_frames(scene, targets, trace, zoom);
    let header = column_header(frames[0].width());
    let height = header.height() + frames.iter().map(|f| f.height()).sum::<u32>();
    let mut out = RgbImage::from_pixel(frames[0].width(), height, Rgb([255, 255, 255]));
    imageops::replace(&mut out, &header, 0, 0);
    let mut y = header.height();
    for f in &frames {
        imageops::replace(&mut out, f, 0, i64::from(y));
        y += f.height();
    }
    out
}

/// The strip's rows as frames of equal size (an animation's), the last the truth.
pub fn episode_frames(scene: &GriddedScene, targets: &[Category], trace: &[TracedStep], zoom: u32) -> Vec<RgbImage> {
    let panel = scene.image.width() * zoom;
    let gap = 4 * zoom;
    let width = STRIP_MARGIN + STRIP_COLUMNS.len() as u32 * (panel + gap);
    let height = scene.image.height() * zoom + gap;
    let blank = || RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let total: usize = targets.iter().map(|t| scene.target_count(t)).sum();
    let mut frames = Vec::new();
    let mut found = 0;
    for (i, step) in trace.iter().enumerate() {
        let mut frame = blank();
        let before: Vec<(usize, bool)> = trace[..i].iter().map(|t| (t.query, t.hit)).collect();
        let mut revealed = vec![false; scene.grid.cells()];
        before.iter().for_each(|&(c, _)| revealed[c] = true);
        let mut seen = revealed_view(scene, &revealed, &before, zoom);
        outline_cell(&mut seen, scene, zoom, step.query, 1, [255, 230, 0]);
        let recon = step
            .recon
            .rgb
            .as_ref()
            .and_then(|rgb| RgbImage::from_raw(scene.image.width(), scene.image.height(), rgb.clone()))
            .map(|img| enlarge(&img, zoom))
            .unwrap_or_else(|| RgbImage::new(panel, panel));
        let mut scores = heat(scene, &step.scores, zoom);
        outline_cell(&mut scores, scene, zoom, step.query, 1, [255, 230, 0]);
        for (k, img) in [seen, recon, heat(scene, &step.recon.uncertainty, zoom), scores].iter().enumerate() {
            imageops::replace(&mut frame, img, i64::from(STRIP_MARGIN + k as u32 * (panel + gap)), 0);
        }
        found += u32::from(step.hit);
        let lines = [
            format!("query {} of {}", i + 1, trace.len()),
            format!("cell {}: {}", step.query, if step.hit { "hit" } else { "miss" }),
            format!("found {found} of {total}"),
        ];
        for (l, line) in lines.iter().enumerate() {
            text(&mut frame, 8, 8 + l as u32 * (LINE + 4), line, [0, 0, 0]);
        }
        frames.push(frame);
    }
    let mut last = blank();
    let queries: Vec<(usize, bool)> = trace.iter().map(|t| (t.query, t.hit)).collect();
    let mut revealed = vec![false; scene.grid.cells()];
    queries.iter().for_each(|&(c, _)| revealed[c] = true);
    imageops::replace(&mut last, &revealed_view(scene, &revealed, &queries, zoom), i64::from(STRIP_MARGIN), 0);
    imageops::replace(&mut last, &draw_scene(scene, targets, zoom), i64::from(STRIP_MARGIN + panel + gap), 0);
    text(&mut last, 8, 8, "after the search", [0, 0, 0]);
    text(&mut last, 8, 8 + LINE + 4, &format!("found {found} of {total}"), [0, 0, 0]);
    let names: Vec<String> = targets.iter().map(ToString::to_string).collect();
    text(&mut last, 8, 8 + 2 * (LINE + 4), &format!("right: {} cells", names.join(", ")), [0, 0, 0]);
    frames.push(last);
    frames
}

fn column_header(width: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(width, LINE + 12, Rgb([255, 255, 255]));
    let step = (width - STRIP_MARGIN) / STRIP_COLUMNS.len() as u32;
    for (k, name) in STRIP_COLUMNS.iter().enumerate() {
        text(&mut img, STRIP_MARGIN + k as u32 * step, 4, name, [0, 0, 0]);
    }
    img
}

/// The image with unrevealed cells darkened and each query outlined green (hit) or red (miss).
fn revealed_view(scene: &GriddedScene, revealed: &[bool], queries: &[(usize, bool)], zoom: u32) -> RgbImage {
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
    seen
}

/// Per-cell values as a heat map (black → red → yellow → white), scaled to their maximum.
fn heat(scene: &GriddedScene, values: &[f32], zoom: u32) -> RgbImage {
    let max = values.iter().copied().fold(0.0f32, f32::max).max(1e-9);
    let cell = scene.cell_px * zoom;
    let mut img = RgbImage::new(scene.grid.cols as u32 * cell, scene.grid.rows as u32 * cell);
    for (c, &v) in values.iter().enumerate().take(scene.grid.cells()) {
        let t = (v / max).clamp(0.0, 1.0);
        let rgb = [(3.0 * t).min(1.0), (3.0 * t - 1.0).clamp(0.0, 1.0), (3.0 * t - 2.0).clamp(0.0, 1.0)]
            .map(|x| (x * 255.0).round() as u8);
        let (row, col) = scene.grid.row_col(c);
        for y in row as u32 * cell..(row as u32 + 1) * cell {
            for x in col as u32 * cell..(col as u32 + 1) * cell {
                img.put_pixel(x, y, Rgb(rgb));
            }
        }
    }
    draw_grid(&mut img, scene, zoom);
    img
}
