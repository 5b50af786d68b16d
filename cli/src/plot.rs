//! Line charts as PNG — ANT vs training episodes, the monitor's learner curve — with axes,
//! ticks, labels and a legend, drawn with `image` and the bitmap glyphs of [`crate::lettering`]
//! (no font rasteriser in the build).

use std::path::Path;

use anyhow::{Context, Result};
use diffvas_learner::checkpoint::EvalPoint;
use image::{Rgb, RgbImage};

use crate::{
    glyphs::HEIGHT,
    lettering::{text, text_width},
};

const W: u32 = 720;
const H: u32 = 440;
// Plot area edges: room for tick labels on the left and below, the y-axis label on top.
const LEFT: u32 = 64;
const RIGHT: u32 = W - 20;
const TOP: u32 = 36;
const BOTTOM: u32 = H - 48;
/// Series colours, in order (matplotlib's tab10): blue, orange, green, red, purple, brown, pink,
/// grey, olive, cyan.
pub const COLOURS: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];
const INK: [u8; 3] = [0, 0, 0];
const GRID: [u8; 3] = [225, 225, 225];

/// What a chart shows.
struct Chart<'a> {
    x_label: &'a str,
    y_label: &'a str,
    /// One name per series, for the legend.
    names: &'a [String],
    /// Gridline spacing on y.
    y_grid: f64,
}

/// Plots `history` (one line per category, evaluated at budget `budget`) to `path`; y from 0
/// to the best ANT rounded up, with a gridline at every 0.5 targets.
pub fn plot_history(history: &[EvalPoint], categories: &[String], budget: u32, path: &Path) -> Result<()> {
    let lines: Vec<Vec<(f64, f64)>> = (0..categories.len())
        .map(|k| history.iter().filter_map(|p| p.ant.get(k).map(|&a| (p.episodes as f64, a))).collect())
        .collect();
    let y_label = format!("val ANT at B = {budget} (greedy)");
    let chart = Chart { x_label: "training episodes", y_label: &y_label, names: categories, y_grid: 0.5 };
    plot_lines(&lines, &chart, path)
}

/// Plots the learner's episodes learned from against seconds of monitoring (`diffvas monitor
/// --plot`), gridlines every 1000 episodes.
pub fn plot_learner_curve(curve: &[(f64, f64, f64)], path: &Path) -> Result<()> {
    let names = ["learner".to_string()];
    let chart = Chart { x_label: "seconds monitored", y_label: "episodes learned from", names: &names, y_grid: 1000.0 };
    plot_lines(&[curve.iter().map(|&(t, episodes, _)| (t, episodes)).collect()], &chart, path)
}

/// One chart of a figure: a line per named series.
pub struct Panel {
    /// Shown above the plot area, before the y label.
    pub title: String,
    /// Under the x axis.
    pub x_label: String,
    /// Above the y axis.
    pub y_label: String,
    /// One name per line, for the legend.
    pub names: Vec<String>,
    /// (x, y) points of each line.
    pub lines: Vec<Vec<(f64, f64)>>,
    /// Gridline spacing on y.
    pub y_grid: f64,
    /// Names of the x values 0, 1, 2, … where x is not a quantity (the names a category is
    /// searched for by): then each series is drawn as bars, grouped per name. Empty: lines.
    pub categories: Vec<String>,
}

/// `panels` side by side, `columns` to a row, as one PNG.
pub fn plot_panels(panels: &[Panel], columns: usize, path: &Path) -> Result<()> {
    let columns = columns.clamp(1, panels.len().max(1)) as u32;
    let rows = (panels.len() as u32).div_ceil(columns).max(1);
    let mut figure = RgbImage::from_pixel(W * columns, H * rows, Rgb([255, 255, 255]));
    for (k, p) in panels.iter().enumerate() {
        let y_label = format!("{}: {}", p.title, p.y_label);
        let chart = Chart { x_label: &p.x_label, y_label: &y_label, names: &p.names, y_grid: p.y_grid };
        let img = if p.categories.is_empty() {
            chart_image(&p.lines, &chart)
        } else {
            bar_chart_image(&p.lines, &p.categories, &chart)
        };
        let (col, row) = (k as u32 % columns, k as u32 / columns);
        image::imageops::replace(&mut figure, &img, i64::from(col * W), i64::from(row * H));
    }
    save_png(&figure, path)
}

/// Lines of (x, y) points from 0 to their largest x and y (y rounded up to a gridline), one
/// colour each.
fn plot_lines(lines: &[Vec<(f64, f64)>], chart: &Chart, path: &Path) -> Result<()> {
    save_png(&chart_image(lines, chart), path)
}

fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    diffvas_common::record::write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))
}

fn chart_image(lines: &[Vec<(f64, f64)>], chart: &Chart) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let points = || lines.iter().flatten();
    let x_step = nice_step(points().map(|p| p.0).fold(1.0f64, f64::max) / 5.0);
    let x_max = (points().map(|p| p.0).fold(1.0f64, f64::max) / x_step - 1e-9).ceil() * x_step;
    let y_grid = chart.y_grid;
    let y_max = (points().map(|p| p.1).fold(y_grid, f64::max) / y_grid).ceil() * y_grid;
    let (x0, y0, x1, y1) = (f64::from(LEFT), f64::from(BOTTOM), f64::from(RIGHT), f64::from(TOP));
    let to_px = |x: f64, y: f64| -> (f64, f64) { (x0 + x / x_max * (x1 - x0), y0 - y / y_max * (y0 - y1)) };
    y_axis(&mut img, y_max, y_grid);
    // x: a tick at every multiple of a round step, at most five steps.
    for k in 0..=(x_max / x_step).round() as u32 {
        let v = x_step * f64::from(k);
        let (x, _) = to_px(v, 0.0);
        line(&mut img, (x, y0), (x, y0 + 4.0), INK);
        let label = tick_label(v, x_step);
        text(&mut img, (x as u32).saturating_sub(text_width(&label) / 2), BOTTOM + 6, &label, INK);
    }
    frame(&mut img, chart);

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
    legend(&mut img, chart.names);
    img
}

/// Grouped bars: a group per category (x = its index), a bar per series. The y axis leaves the
/// top third free for the legend.
fn bar_chart_image(series: &[Vec<(f64, f64)>], categories: &[String], chart: &Chart) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let y_grid = chart.y_grid;
    let top = series.iter().flatten().map(|p| p.1).fold(y_grid, f64::max) * 1.5;
    let y_max = (top / y_grid).ceil() * y_grid;
    let (x0, y0, x1, y1) = (f64::from(LEFT), f64::from(BOTTOM), f64::from(RIGHT), f64::from(TOP));
    let to_y = |y: f64| y0 - y / y_max * (y0 - y1);
    y_axis(&mut img, y_max, y_grid);
    let group = (x1 - x0) / categories.len().max(1) as f64;
    let bar = group * 0.8 / series.len().max(1) as f64;
    for (k, name) in categories.iter().enumerate() {
        let centre = x0 + group * (k as f64 + 0.5);
        text(&mut img, (centre as u32).saturating_sub(text_width(name) / 2), BOTTOM + 6, name, INK);
    }
    for (s, points) in series.iter().enumerate() {
        let colour = COLOURS[s % COLOURS.len()];
        for &(x, v) in points {
            let left = x0 + group * (x + 0.1) + bar * s as f64;
            for px in left.round() as u32..(left + bar - 1.0).round() as u32 {
                line(&mut img, (f64::from(px), y0), (f64::from(px), to_y(v)), colour);
            }
        }
    }
    frame(&mut img, chart);
    legend(&mut img, chart.names);
    img
}

/// y from 0 to `y_max`: a gridline and its value every `y_grid` (thinned to at most ~10 labels).
fn y_axis(img: &mut RgbImage, y_max: f64, y_grid: f64) {
    let (x0, y0, x1, y1) = (f64::from(LEFT), f64::from(BOTTOM), f64::from(RIGHT), f64::from(TOP));
    let y_step = y_grid * (y_max / y_grid / 10.0).ceil().max(1.0);
    let mut g = 0.0;
    while g <= y_max + 1e-9 {
        let y = y0 - g / y_max * (y0 - y1);
        line(img, (x0, y), (x1, y), GRID);
        let label = tick_label(g, y_step);
        text(img, LEFT - 6 - text_width(&label), y as u32 - HEIGHT / 2 - 1, &label, INK);
        g += y_step;
    }
}

/// The axes' lines and the x and y labels.
fn frame(img: &mut RgbImage, chart: &Chart) {
    let (x0, y0, x1, y1) = (f64::from(LEFT), f64::from(BOTTOM), f64::from(RIGHT), f64::from(TOP));
    line(img, (x0, y0), (x1, y0), INK);
    line(img, (x0, y0), (x0, y1), INK);
    text(img, (LEFT + RIGHT - text_width(chart.x_label)) / 2, H - HEIGHT - 6, chart.x_label, INK);
    text(img, 8, TOP - HEIGHT - 8, chart.y_label, INK);
}

/// A swatch and name per series, top left inside the plot area, on white.
fn legend(img: &mut RgbImage, names: &[String]) {
    let width = names.iter().map(|n| text_width(n)).max().unwrap_or(0) + 30;
    let (x, y) = (LEFT + 10, TOP + 6);
    for dy in 0..names.len() as u32 * (HEIGHT + 2) + 6 {
        for dx in 0..width {
            img.put_pixel(x + dx, y + dy, Rgb([255, 255, 255]));
        }
    }
    for (k, name) in names.iter().enumerate() {
        let row = y + 4 + k as u32 * (HEIGHT + 2);
        let mid = f64::from(row + HEIGHT / 2);
        for t in -1..=1 {
            let yy = mid + f64::from(t);
            line(img, (f64::from(x + 4), yy), (f64::from(x + 20), yy), COLOURS[k % COLOURS.len()]);
        }
        text(img, x + 26, row, name, INK);
    }
}

/// The smallest round step (1, 2, 2.5 or 5 × 10ⁿ) at or above `v`: ticks at its multiples
/// fall on round numbers.
fn nice_step(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * p).find(|&c| c >= v - 1e-9).unwrap_or(10.0 * p)
}

/// `v` with as many decimals as ticks `step` apart need.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    format!("{v:.decimals$}")
}

fn put(img: &mut RgbImage, x: f64, y: f64, c: [u8; 3]) {
    // Rounded, not truncated: a line's steps land on every pixel it crosses.
    let (x, y) = (x.round(), y.round());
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped run's curve: every series drawn in its colour, and text (ticks, axis
    /// labels, legend) in the margins and the legend box.
    #[test]
    fn a_history_plot_has_its_series_ticks_labels_and_legend() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let meta = diffvas_learner::checkpoint::read_meta(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/planner/diffvas"
        )))
        .unwrap();
        let categories = meta.train.schedule.eval_categories.clone();
        plot_history(&meta.history, &categories, meta.train.schedule.eval_budget, &path).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (W, H));
        for colour in &COLOURS[..categories.len()] {
            assert!(img.pixels().any(|p| p.0 == *colour), "series {colour:?} drawn");
        }
        let dark = |x0: u32, y0: u32, x1: u32, y1: u32| {
            (x0..x1)
                .flat_map(|x| (y0..y1).map(move |y| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y).0[0] < 100)
                .count()
        };
        assert!(dark(0, 0, LEFT - 4, BOTTOM) > 50, "y tick labels");
        assert!(dark(LEFT, BOTTOM + 5, RIGHT, H) > 100, "x tick labels and axis label");
        assert!(dark(0, 0, W, TOP - 4) > 30, "y axis label");
        let legend_text = dark(LEFT + 36, TOP + 8, LEFT + 120, TOP + 8 + categories.len() as u32 * (HEIGHT + 2));
        assert!(legend_text > 30, "legend names");
    }

    #[test]
    fn ticks_fall_on_round_numbers() {
        // 20,072 episodes: ticks every 5000 up to 25,000; budgets up to 7: every 2 up to 8.
        assert_eq!(nice_step(20_072.0 / 5.0), 5000.0);
        assert_eq!(nice_step(7.0 / 5.0), 2.0);
        assert!((nice_step(0.2) - 0.2).abs() < 1e-12);
        assert_eq!(nice_step(0.3), 0.5);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(tick_label(0.5, 0.5), "0.5");
        assert_eq!(tick_label(4000.0, 4000.0), "4000");
    }
}
