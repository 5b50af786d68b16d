//! Charts of results, drawn by plotters as PNG and SVG: a line per series with its 95%
//! confidence band, or grouped bars with error bars where x names things rather than measures
//! them. Axes are fitted to the data, and the legend sits beside the plot area, never on it.

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use image::RgbImage;
use plotters::{coord::Shift, prelude::*};

use crate::font;

/// One panel's size in pixels, legend included.
pub const W: u32 = 720;
pub const H: u32 = 440;
/// Width kept right of a panel's plot area for its legend: a swatch and the longest name
/// (about 7 px a character at 12 px), within bounds.
fn legend_w(panel: &Panel) -> u32 {
    let longest = panel.series.iter().map(|s| s.name.chars().count()).max().unwrap_or(0) as u32;
    (36 + 7 * longest).clamp(100, 320)
}
/// Series colours, in order (matplotlib's tab10).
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

/// One measured value and the half-width of its 95% confidence interval (0: none known).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub ci95: f64,
}

/// A named line (or set of bars).
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<Point>,
}

/// One chart of a figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Above the plot area.
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Names of the x values 0, 1, 2, … where x is not a quantity (the names a category is
    /// searched for by): each series is then drawn as bars, grouped per name. Empty: lines.
    pub categories: Vec<String>,
}

/// `panels` side by side, `columns` to a row, as `path` (PNG) and the same path with `.svg`.
pub fn plot_panels(panels: &[Panel], columns: usize, path: &Path) -> Result<()> {
    font::register();
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let size = (W * columns as u32, H * rows as u32);
    let mut pixels = vec![0u8; (size.0 * size.1 * 3) as usize];
    draw(BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area(), panels, (rows, columns))?;
    let img = RgbImage::from_raw(size.0, size.1, pixels).context("a buffer of the figure's size")?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    let mut svg = String::new();
    draw(SVGBackend::with_string(&mut svg, size).into_drawing_area(), panels, (rows, columns))?;
    let svg_path = path.with_extension("svg");
    diffvas_common::record::write_atomic(path, &png).with_context(|| format!("writing {}", path.display()))?;
    diffvas_common::record::write_atomic(&svg_path, svg.as_bytes())
        .with_context(|| format!("writing {}", svg_path.display()))
}

/// One panel as `path` (PNG) and `.svg`.
pub fn plot(panel: &Panel, path: &Path) -> Result<()> {
    plot_panels(std::slice::from_ref(panel), 1, path)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, panels: &[Panel], grid: (usize, usize)) -> Result<()> {
    let failed = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing a chart: {e:?}");
    root.fill(&WHITE).map_err(failed)?;
    for (panel, area) in panels.iter().zip(root.split_evenly(grid)) {
        let (plot_area, legend_area) = area.split_horizontally(W - legend_w(panel));
        if panel.categories.is_empty() {
            lines(&plot_area, panel).map_err(failed)?;
        } else {
            bars(&plot_area, panel).map_err(failed)?;
        }
        legend(&legend_area, panel).map_err(failed)?;
    }
    root.present().map_err(failed)
}

/// A tick's value without trailing zeros (`5`, `0.25`, `20000`).
fn tick(v: &f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn colour(k: usize) -> RGBColor {
    let [r, g, b] = COLOURS[k % COLOURS.len()];
    RGBColor(r, g, b)
}

/// The x range of the data, with a little room either side (one unit where all x are equal).
fn x_range(panel: &Panel) -> (f64, f64) {
    let xs = || panel.series.iter().flat_map(|s| &s.points).map(|p| p.x);
    let (lo, hi) = (xs().fold(f64::INFINITY, f64::min), xs().fold(f64::NEG_INFINITY, f64::max));
    match (lo.is_finite(), hi > lo) {
        (false, _) => (0.0, 1.0),
        (true, false) => (lo - 1.0, hi + 1.0),
        (true, true) => (lo - 0.03 * (hi - lo), hi + 0.03 * (hi - lo)),
    }
}

/// The y range: from 0 (or the lowest interval's bottom, if below) to the highest interval's
/// top, with room above it.
fn y_range(panel: &Panel) -> (f64, f64) {
    let points = || panel.series.iter().flat_map(|s| &s.points);
    let lo = points().map(|p| p.y - p.ci95).fold(0.0, f64::min);
    let hi = points().map(|p| p.y + p.ci95).fold(f64::NEG_INFINITY, f64::max);
    if hi > lo { (lo, hi + 0.08 * (hi - lo)) } else { (lo, lo + 1.0) }
}

fn lines<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let ((x0, x1), (y0, y1)) = (x_range(panel), y_range(panel));
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (font::FAMILY, 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((font::FAMILY, 12))
        .x_labels(6)
        .y_labels(8)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (k, s) in panel.series.iter().enumerate() {
        let c = colour(k);
        if s.points.iter().any(|p| p.ci95 > 0.0) {
            let upper = s.points.iter().map(|p| (p.x, p.y + p.ci95));
            let lower = s.points.iter().rev().map(|p| (p.x, p.y - p.ci95));
            chart.draw_series(std::iter::once(Polygon::new(upper.chain(lower).collect::<Vec<_>>(), c.mix(0.18))))?;
        }
        chart.draw_series(LineSeries::new(s.points.iter().map(|p| (p.x, p.y)), c.stroke_width(2)))?;
        chart.draw_series(s.points.iter().map(|p| Circle::new((p.x, p.y), 3, c.filled())))?;
    }
    Ok(())
}

/// Grouped bars: a group per category (x = its index), a bar per series, each with its CI.
fn bars<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let n = panel.categories.len();
    let (y0, y1) = y_range(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (font::FAMILY, 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, y0..y1)?;
    let name_at = |x: &f64| {
        let k = x.round();
        if (x - k).abs() < 1e-6 && k >= 0.0 {
            panel.categories.get(k as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style((font::FAMILY, 12))
        .x_labels(n + 1)
        .x_label_formatter(&name_at)
        .y_label_formatter(&tick)
        .disable_x_mesh()
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let width = 0.8 / panel.series.len().max(1) as f64;
    for (k, s) in panel.series.iter().enumerate() {
        let c = colour(k);
        let left = |p: &Point| p.x - 0.4 + width * k as f64;
        chart.draw_series(
            s.points.iter().map(|p| Rectangle::new([(left(p), 0.0), (left(p) + width * 0.9, p.y)], c.filled())),
        )?;
        chart.draw_series(s.points.iter().filter(|p| p.ci95 > 0.0).map(|p| {
            let mid = left(p) + width * 0.45;
            ErrorBar::new_vertical(mid, p.y - p.ci95, p.y, p.y + p.ci95, BLACK.stroke_width(1), 6)
        }))?;
    }
    Ok(())
}

/// A swatch and name per series, top to bottom, in the area beside the plot.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let style = TextStyle::from((font::FAMILY, 12).into_font()).color(&BLACK);
    for (k, s) in panel.series.iter().enumerate() {
        let y = 48 + 18 * k as i32;
        area.draw(&Rectangle::new([(4, y + 3), (22, y + 9)], colour(k).filled()))?;
        area.draw_text(&s.name, &style, (28, y))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(categories: Vec<String>) -> Panel {
        let line = |name: &str, ys: &[f64]| Series {
            name: name.into(),
            points: ys.iter().enumerate().map(|(i, &y)| Point { x: 0.1 * i as f64, y, ci95: 0.2 }).collect(),
        };
        let series = if categories.is_empty() {
            vec![line("diffvas", &[1.0, 1.5, 2.0, 2.5]), line("random", &[0.5, 0.6, 0.7, 0.8])]
        } else {
            let bar = |name: &str, ys: &[f64]| Series {
                name: name.into(),
                points: ys.iter().enumerate().map(|(i, &y)| Point { x: i as f64, y, ci95: 0.2 }).collect(),
            };
            vec![bar("diffvas", &[2.0, 1.0]), bar("random", &[0.5, 0.4])]
        };
        Panel { title: "ship".into(), x_label: "noise".into(), y_label: "ANT".into(), series, categories }
    }

    fn pixels_of(img: &RgbImage, c: [u8; 3], x: std::ops::Range<u32>) -> usize {
        img.enumerate_pixels().filter(|(px, _, p)| x.contains(px) && p.0 == c).count()
    }

    /// The x axis spans the data (0 to 0.3 here, not 0 to 1), so the lines cross the plot
    /// area's width; the legend is beside it, and the CIs are drawn as bands.
    #[test]
    fn lines_span_the_plot_area_and_the_legend_stays_beside_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.png");
        let p = panel(vec![]);
        plot(&p, &path).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (W, H));
        let plot_w = W - legend_w(&p);
        // The first series' colour lies in the left and the right tenth of the plot area.
        assert!(pixels_of(&img, COLOURS[0], 60..60 + plot_w / 10) > 10, "the line starts at the left");
        assert!(pixels_of(&img, COLOURS[0], plot_w - plot_w / 10..plot_w) > 10, "and runs to the right");
        // Inside the legend: swatches of both series, and no line's colour under the plot's frame.
        assert!(pixels_of(&img, COLOURS[1], plot_w..W) > 50, "the legend's swatch");
        // The band: a tint of the first colour (blended with white) exists.
        let tint = img.pixels().filter(|p| p.0[2] > 200 && p.0[0] > 150 && p.0[0] < 250 && p.0[1] < 250).count();
        assert!(tint > 500, "a CI band is drawn ({tint} pixels)");
        let svg = std::fs::read_to_string(path.with_extension("svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("diffvas") && svg.contains("noise"), "SVG with its text");
    }

    #[test]
    fn bars_with_error_bars_and_category_names() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.png");
        let p = panel(vec!["ship".into(), "boat".into()]);
        let plot_w = W - legend_w(&p);
        plot_panels(&[p.clone(), p], 2, &path).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (2 * W, H));
        assert!(pixels_of(&img, COLOURS[0], 0..plot_w) > 2000, "bars are filled");
        let svg = std::fs::read_to_string(path.with_extension("svg")).unwrap();
        assert!(svg.contains("boat"), "the categories name the groups");
    }

    #[test]
    fn ticks_drop_trailing_zeros() {
        assert_eq!([tick(&5.0), tick(&0.25), tick(&20000.0), tick(&0.1)], ["5", "0.25", "20000", "0.1"]);
    }

    #[test]
    fn the_y_axis_holds_every_interval_and_the_x_axis_only_the_data() {
        let p = panel(vec![]);
        let (lo, hi) = y_range(&p);
        assert!(lo == 0.0 && hi > 2.7 && hi < 3.0, "{lo}..{hi}");
        let (x0, x1) = x_range(&p);
        assert!(x0 < 0.0 && x0 > -0.02 && x1 > 0.3 && x1 < 0.32, "{x0}..{x1}");
    }
}
