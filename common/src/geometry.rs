//! Plane geometry for object outlines: polygon area, clipping to a rectangle, oriented boxes.

use serde::{Deserialize, Serialize};

/// A point in pixel coordinates (x right, y down).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Column coordinate.
    pub x: f32,
    /// Row coordinate.
    pub y: f32,
}

impl Point {
    /// A point at `(x, y)`.
    pub const fn new(x: f32, y: f32) -> Self {
        Point { x, y }
    }
}

/// An axis-aligned rectangle `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    /// Left edge.
    pub x0: f32,
    /// Top edge.
    pub y0: f32,
    /// Right edge.
    pub x1: f32,
    /// Bottom edge.
    pub y1: f32,
}

impl Rect {
    /// Whether `p` lies inside (left/top edges inclusive, right/bottom exclusive).
    pub fn contains(&self, p: Point) -> bool {
        p.x >= self.x0 && p.x < self.x1 && p.y >= self.y0 && p.y < self.y1
    }
}

/// Area of a simple polygon (shoelace formula), whatever its winding.
pub fn polygon_area(poly: &[Point]) -> f32 {
    if poly.len() < 3 {
        return 0.0;
    }
    let mut twice = 0.0;
    for (i, a) in poly.iter().enumerate() {
        let b = poly[(i + 1) % poly.len()];
        twice += a.x * b.y - b.x * a.y;
    }
    (twice * 0.5).abs()
}

/// Mean of the vertices: the object centre used by the "centre inside the cell" rule.
pub fn centroid(poly: &[Point]) -> Point {
    let n = poly.len().max(1) as f32;
    let (sx, sy) = poly.iter().fold((0.0, 0.0), |(sx, sy), p| (sx + p.x, sy + p.y));
    Point::new(sx / n, sy / n)
}

/// Axis-aligned bounds of a polygon.
pub fn bounds(poly: &[Point]) -> Rect {
    let mut r = Rect { x0: f32::MAX, y0: f32::MAX, x1: f32::MIN, y1: f32::MIN };
    for p in poly {
        r.x0 = r.x0.min(p.x);
        r.y0 = r.y0.min(p.y);
        r.x1 = r.x1.max(p.x);
        r.y1 = r.y1.max(p.y);
    }
    r
}

/// Area of `poly ∩ rect`, by Sutherland–Hodgman clipping against the rectangle's four edges.
/// The window is convex, so the clipped area is exact for any simple subject polygon.
pub fn clipped_area(poly: &[Point], rect: Rect) -> f32 {
    let mut out: Vec<Point> = poly.to_vec();
    // Each edge: keep points with `inside(p) >= 0`; `inside` is linear so crossings interpolate.
    let edges: [&dyn Fn(Point) -> f32; 4] =
        [&|p| p.x - rect.x0, &|p| rect.x1 - p.x, &|p| p.y - rect.y0, &|p| rect.y1 - p.y];
    for inside in edges {
        if out.is_empty() {
            break;
        }
        let input = std::mem::take(&mut out);
        for (i, &cur) in input.iter().enumerate() {
            let prev = input[(i + input.len() - 1) % input.len()];
            let (dc, dp) = (inside(cur), inside(prev));
            if (dc >= 0.0) != (dp >= 0.0) {
                let t = dp / (dp - dc);
                out.push(Point::new(prev.x + t * (cur.x - prev.x), prev.y + t * (cur.y - prev.y)));
            }
            if dc >= 0.0 {
                out.push(cur);
            }
        }
    }
    polygon_area(&out)
}

/// The four corners (clockwise on screen) of a box centred at `c`, `length` along `angle`
/// (radians from the x axis) and `width` across it: the DOTA oriented-box outline.
pub fn oriented_box(c: Point, length: f32, width: f32, angle: f32) -> [Point; 4] {
    let (s, co) = angle.sin_cos();
    let (hl, hw) = (length * 0.5, width * 0.5);
    let corner = |u: f32, v: f32| Point::new(c.x + u * co - v * s, c.y + u * s + v * co);
    [corner(-hl, -hw), corner(hl, -hw), corner(hl, hw), corner(-hl, hw)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f32, y: f32, side: f32) -> Vec<Point> {
        vec![Point::new(x, y), Point::new(x + side, y), Point::new(x + side, y + side), Point::new(x, y + side)]
    }

    #[test]
    fn area_and_clip_of_squares() {
        let sq = square(0.0, 0.0, 4.0);
        assert_eq!(polygon_area(&sq), 16.0);
        let half = Rect { x0: 2.0, y0: -10.0, x1: 10.0, y1: 10.0 };
        assert!((clipped_area(&sq, half) - 8.0).abs() < 1e-5);
        let corner = Rect { x0: 3.0, y0: 3.0, x1: 10.0, y1: 10.0 };
        assert!((clipped_area(&sq, corner) - 1.0).abs() < 1e-5);
        let apart = Rect { x0: 5.0, y0: 5.0, x1: 6.0, y1: 6.0 };
        assert_eq!(clipped_area(&sq, apart), 0.0);
    }

    #[test]
    fn rotated_box_keeps_its_area_and_centre() {
        let b = oriented_box(Point::new(10.0, 5.0), 6.0, 2.0, 0.7);
        assert!((polygon_area(&b) - 12.0).abs() < 1e-4);
        let c = centroid(&b);
        assert!((c.x - 10.0).abs() < 1e-5 && (c.y - 5.0).abs() < 1e-5);
        let whole = Rect { x0: 0.0, y0: 0.0, x1: 20.0, y1: 20.0 };
        assert!((clipped_area(&b, whole) - 12.0).abs() < 1e-4);
    }
}
