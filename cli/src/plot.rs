//! ANT vs training episodes as a PNG line chart (one colour per category, legend in the
//! README), drawn with `image` alone to keep the dependency tree small.

use std::path::Path;

use anyhow::{Context, Result};
use diffvas_learner::checkpoint::EvalPoint;
use image::{Rgb, RgbImage};

const W: u32 = 640;
const H: u32 = 400;
const MARGIN: u32 = 40;
/// Series colours, in `eval_categories` order: blue, orange, green, red.
pub const COLOURS: [[u8; 3]; 4] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40]];

/// Plots `history` (one line per category) to `path`; y from 0 to the best ANT rounded up,
/// with a grey gridline at every 0.5 targets.
pub fn plot_history(history: &[EvalPoint], categories: &[String], path: &Path) -> Result<()> {
    let lines: Vec<Vec<(f64, f64)>> = (0..categories.len())
        .map(|k| history.iter().filter_map(|p| p.ant.get(k).map(|&a| (p.episodes as f64, a))).collect())
        .collect();
    plot_lines(&lines, 0.5, path)
}

/// Plots the learner's episodes learned from against seconds of monitoring (`diffvas monitor
/// --plot`), gridlines every 1000 episodes.
pub fn plot_learner_curve(curve: &[(f64, f64, f64)], path: &Path) -> Result<()> {
    plot_lines(&[curve.iter().map(|&(t, episodes, _)| (t, episodes)).collect()], 1000.0, path)
}

/// Lines of (x, y) points from 0 to their largest x and y (y rounded up to a gridline), one
/// colour each, with a grey gridline every `y_grid`.
fn plot_lines(lines: &[Vec<(f64, f64)>], y_grid: f64, path: &Path) -> Result<()> {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let points = || lines.iter().flatten();
    let x_max = points().map(|p| p.0).fold(1.0f64, f64::max);
    let y_max = (points().map(|p| p.1).fold(y_grid, f64::max) / y_grid).ceil() * y_grid;
    let (x0, y0, x1, y1) = (MARGIN, H - MARGIN, W - MARGIN, MARGIN);
    let to_px = |e: f64, a: f64| -> (f64, f64) {
        (x0 as f64 + e / x_max * (x1 - x0) as f64, y0 as f64 - a / y_max * (y0 - y1) as f64)
    };
    let mut g = 0.0;
    while g <= y_max + 1e-9 {
        let (_, y) = to_px(0.0, g);
        line(&mut img, (x0 as f64, y), (x1 as f64, y), [220, 220, 220]);
        g += y_grid;
    }
    line(&mut img, (x0 as f64, y0 as f64), (x1 as f64, y0 as f64), [0, 0, 0]);
    line(&mut img, (x0 as f64, y0 as f64), (x0 as f64, y1 as f64), [0, 0, 0]);
    for (k, series) in lines.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let pts: Vec<(f64, f64)> = series.iter().map(|&(x, y)| to_px(x, y)).collect();
        for w in pts.windows(2) {
            line(&mut img, w[0], w[1], colour);
        }
        for &(x, y) in &pts {
            for dx in -2..=2 {
                for dy in -2..=2 {
                    put(&mut img, x + f64::from(dx), y + f64::from(dy), colour);
                }
            }
        }
    }
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    diffvas_common::record::write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))
}

fn put(img: &mut RgbImage, x: f64, y: f64, c: [u8; 3]) {
    if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        put(img, a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1), c);
    }
}
