//! The search grid: cells, their pixel rectangles, distances, and the target-cell rule.
//!
//! # The target-cell rule
//! A cell is a *target cell* for category z when some object of z has its centre (mean of its
//! polygon's corners) inside the cell, **or** when at least [`MIN_OVERLAP`] (25%) of the object's
//! polygon area lies inside the cell. Small objects thus mark exactly one cell; a large object
//! straddling a boundary (a harbour, a bridge) marks every cell holding a quarter of it.

use std::{fmt, str::FromStr};

use serde::{Deserialize, Serialize};

use crate::geometry::{Point, Rect, centroid, clipped_area, polygon_area};

/// Fraction of an object's area a cell must hold to count as a target cell without the centre.
pub const MIN_OVERLAP: f32 = 0.25;

/// The most rows (and columns) a grid may have.
pub const MAX_SIDE: usize = 64;

/// A `rows × cols` grid of search cells, numbered row-major from the top left.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct GridSpec {
    /// Number of cell rows.
    pub rows: usize,
    /// Number of cell columns.
    pub cols: usize,
}

impl GridSpec {
    /// A grid of `rows × cols` cells.
    pub const fn new(rows: usize, cols: usize) -> Self {
        GridSpec { rows, cols }
    }

    /// Whether rows and columns lie in `1..=`[`MAX_SIDE`].
    pub fn check(&self) -> Result<(), String> {
        let ok = |n: usize| (1..=MAX_SIDE).contains(&n);
        if ok(self.rows) && ok(self.cols) {
            Ok(())
        } else {
            Err(format!("a {self} grid: rows and columns must lie in 1..={MAX_SIDE}"))
        }
    }

    /// Number of cells N.
    pub const fn cells(&self) -> usize {
        self.rows * self.cols
    }

    /// `(row, col)` of cell `i`.
    pub const fn row_col(&self, i: usize) -> (usize, usize) {
        (i / self.cols, i % self.cols)
    }

    /// Cell index of `(row, col)`.
    pub const fn index(&self, row: usize, col: usize) -> usize {
        row * self.cols + col
    }

    /// Grid (Manhattan) distance between two cells.
    pub fn manhattan(&self, a: usize, b: usize) -> u32 {
        let ((ra, ca), (rb, cb)) = (self.row_col(a), self.row_col(b));
        (ra.abs_diff(rb) + ca.abs_diff(cb)) as u32
    }

    /// Grid distance flown visiting `cells` in order (0 for fewer than two).
    pub fn path_length(&self, cells: &[usize]) -> u32 {
        cells.windows(2).map(|w| self.manhattan(w[0], w[1])).sum()
    }

    /// The cells passed over flying from `a` to `b` along rows first, then columns
    /// (a shortest Manhattan path), excluding both ends.
    pub fn path_between(&self, a: usize, b: usize) -> Vec<usize> {
        let ((mut r, mut c), (rb, cb)) = (self.row_col(a), self.row_col(b));
        let mut path = Vec::new();
        while (r, c) != (rb, cb) {
            if r != rb {
                r = if r < rb { r + 1 } else { r - 1 };
            } else {
                c = if c < cb { c + 1 } else { c - 1 };
            }
            if (r, c) != (rb, cb) {
                path.push(self.index(r, c));
            }
        }
        path
    }

    /// The rectangle of cell `i` in an image of `width × height` pixels.
    pub fn cell_rect(&self, i: usize, width: f32, height: f32) -> Rect {
        let (r, c) = self.row_col(i);
        let (cw, ch) = (width / self.cols as f32, height / self.rows as f32);
        Rect { x0: c as f32 * cw, y0: r as f32 * ch, x1: (c + 1) as f32 * cw, y1: (r + 1) as f32 * ch }
    }

    /// The cells an object outline marks as target cells (see the module doc), in an image of
    /// `width × height` pixels.
    pub fn target_cells(&self, poly: &[Point], width: f32, height: f32) -> Vec<usize> {
        let area = polygon_area(poly);
        let centre = centroid(poly);
        (0..self.cells())
            .filter(|&i| {
                let rect = self.cell_rect(i, width, height);
                rect.contains(centre) || (area > 0.0 && clipped_area(poly, rect) >= MIN_OVERLAP * area)
            })
            .collect()
    }
}

impl fmt::Display for GridSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.rows, self.cols)
    }
}

impl FromStr for GridSpec {
    type Err = String;

    /// Parses `ROWSxCOLS`, e.g. `5x5` or `6x8`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || format!("grid {s:?} is not ROWSxCOLS (e.g. 5x5) with 1..={MAX_SIDE} rows and columns");
        let (r, c) = s.split_once(['x', 'X']).ok_or_else(bad)?;
        let (rows, cols): (usize, usize) = (r.trim().parse().map_err(|_| bad())?, c.trim().parse().map_err(|_| bad())?);
        let grid = GridSpec::new(rows, cols);
        grid.check().map_err(|_| bad())?;
        Ok(grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::oriented_box;

    #[test]
    fn parse_and_index() {
        let g: GridSpec = "6x8".parse().unwrap();
        assert_eq!((g.rows, g.cols, g.cells()), (6, 8, 48));
        assert_eq!(g.row_col(9), (1, 1));
        assert_eq!(g.index(5, 7), 47);
        assert!("5".parse::<GridSpec>().is_err());
        assert!("0x5".parse::<GridSpec>().is_err());
        assert_eq!(g.to_string(), "6x8");
    }

    #[test]
    fn manhattan_and_path() {
        let g = GridSpec::new(5, 5);
        assert_eq!(g.manhattan(0, 24), 8);
        assert_eq!(g.manhattan(7, 7), 0);
        assert_eq!((g.path_length(&[0, 24, 20]), g.path_length(&[3])), (12, 0));
        // 0 (0,0) → 12 (2,2): rows first through (1,0), (2,0), then (2,1).
        assert_eq!(g.path_between(0, 12), vec![5, 10, 11]);
        assert!(g.path_between(3, 4).is_empty());
    }

    #[test]
    fn small_object_marks_the_cell_of_its_centre() {
        let g = GridSpec::new(5, 5);
        let ship = oriented_box(Point::new(24.0, 40.0), 6.0, 2.0, 0.3);
        assert_eq!(g.target_cells(&ship, 80.0, 80.0), vec![g.index(2, 1)]);
    }

    #[test]
    fn straddling_object_marks_each_cell_holding_a_quarter() {
        let g = GridSpec::new(5, 5);
        // 10 px wide box centred on the boundary x = 16: half of it in each of two cells.
        let b = oriented_box(Point::new(16.5, 8.0), 10.0, 4.0, 0.0);
        assert_eq!(g.target_cells(&b, 80.0, 80.0), vec![0, 1]);
        // Only 20% in the left cell (x 13..16 of 13..28): not enough, and the centre is right.
        let b = oriented_box(Point::new(20.5, 8.0), 15.0, 4.0, 0.0);
        assert_eq!(g.target_cells(&b, 80.0, 80.0), vec![1]);
    }
}
