//! The grid convention shared by every stage and format.
//!
//! Row 0 is the *top* of the image (largest y), column 0 the left; the centre of cell
//! (row r, col c) is `x = origin.x + (c + 0.5)·res`, `y = origin.y + (height − 1 − r + 0.5)·res`,
//! where `origin` is the lower-left corner of the lower-left cell, as in map_server.

use crate::{Error, Result};

/// The most cells a grid may have: 2³¹ (a 46,340-cell square, 4.6 km at 0.1 m). Every
/// stage indexes cells (a planner's padded grid included) in 32 bits, as the device does.
pub const MAX_CELLS: usize = 1 << 31;

/// The size, resolution and placement of a grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    width: usize,
    height: usize,
    resolution: f64,
    origin: [f64; 2],
}

impl GridSpec {
    /// A grid of `width × height` cells of `resolution` metres, lower-left corner at `origin`.
    pub fn new(width: usize, height: usize, resolution: f64, origin: [f64; 2]) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidArgument(format!(
                "a grid needs at least one cell, got {width}×{height}"
            )));
        }
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "resolution must be a positive number of metres per cell, got {resolution}"
            )));
        }
        if !(origin[0].is_finite() && origin[1].is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "origin must be finite, got [{}, {}]",
                origin[0], origin[1]
            )));
        }
        // Each side below 2³¹ with room for a planner's border, and the product within
        // MAX_CELLS, so that no count of cells wraps and every index fits in 32 bits.
        let cells = width
            .checked_mul(height)
            .filter(|&n| n <= MAX_CELLS && width < MAX_CELLS - 2 && height < MAX_CELLS - 2);
        if cells.is_none() {
            return Err(Error::InvalidArgument(format!(
                "a {width}×{height} grid has {} cells, more than the {MAX_CELLS} amg can index; use a coarser resolution or a smaller map",
                width as u128 * height as u128
            )));
        }
        let (x1, y1) = (
            origin[0] + width as f64 * resolution,
            origin[1] + height as f64 * resolution,
        );
        if !(x1.is_finite() && y1.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "a {width}×{height} grid of {resolution} m cells from [{}, {}] reaches beyond any finite coordinate",
                origin[0], origin[1]
            )));
        }
        Ok(GridSpec {
            width,
            height,
            resolution,
            origin,
        })
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Metres per cell.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The lower-left corner of the grid, metres.
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.width * self.height
    }

    /// World x of the centre of column `col`.
    pub fn col_x(&self, col: usize) -> f64 {
        self.origin[0] + (col as f64 + 0.5) * self.resolution
    }

    /// World y of the centre of row `row` (row 0 = top).
    pub fn row_y(&self, row: usize) -> f64 {
        self.origin[1] + ((self.height - 1 - row) as f64 + 0.5) * self.resolution
    }

    /// World coordinates of the centre of cell (row, col).
    pub fn cell_center(&self, row: usize, col: usize) -> [f64; 2] {
        [self.col_x(col), self.row_y(row)]
    }

    /// The cell (row, col) that contains the world point, or `None` outside the grid.
    pub fn world_to_cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fc = (x - self.origin[0]) / self.resolution;
        let fr_from_bottom = (y - self.origin[1]) / self.resolution;
        if !(fc >= 0.0 && fr_from_bottom >= 0.0) {
            return None;
        }
        let (c, rb) = (fc.floor() as usize, fr_from_bottom.floor() as usize);
        if c >= self.width || rb >= self.height {
            return None;
        }
        Some((self.height - 1 - rb, c))
    }

    /// The grid's extent in metres, `[x0, x1, y0, y1]` (cell edges).
    pub fn extent(&self) -> [f64; 4] {
        let [x0, y0] = self.origin;
        [
            x0,
            x0 + self.width as f64 * self.resolution,
            y0,
            y0 + self.height as f64 * self.resolution,
        ]
    }

    /// Whether a world point lies on the grid (edges included).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let [x0, x1, y0, y1] = self.extent();
        x >= x0 && x <= x1 && y >= y0 && y <= y1
    }

    /// Index of (row, col) in a row-major buffer.
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.width + col
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sizes whose cell count would wrap or overflow 32-bit indices, and extents beyond
    /// f64, are refused with the sizes named; the largest allowed is taken.
    #[test]
    fn grids_beyond_what_amg_can_index_are_refused() {
        for (w, h) in [
            (usize::MAX, 2),
            (1 << 32, 1 << 32),
            (1 << 16, 1 << 16),
            (MAX_CELLS, 1),
            (1, MAX_CELLS - 1),
        ] {
            let e = GridSpec::new(w, h, 0.1, [0.0, 0.0])
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("a {w}×{h} grid")), "{e}");
        }
        assert!(GridSpec::new(46_340, 46_340, 0.1, [0.0, 0.0]).is_ok());
        assert!(GridSpec::new(MAX_CELLS - 3, 1, 0.1, [0.0, 0.0]).is_ok());
        let e = GridSpec::new(10, 10, 1e308, [0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("beyond any finite coordinate"), "{e}");
    }

    #[test]
    fn centres_follow_the_convention() {
        let g = GridSpec::new(4, 3, 0.5, [10.0, 20.0]).unwrap();
        assert_eq!(g.cell_center(0, 0), [10.25, 21.25]);
        assert_eq!(g.cell_center(2, 3), [11.75, 20.25]);
        assert_eq!(g.world_to_cell(10.25, 21.25), Some((0, 0)));
        assert_eq!(g.world_to_cell(11.75, 20.25), Some((2, 3)));
        assert_eq!(g.world_to_cell(9.99, 20.5), None);
        assert_eq!(g.world_to_cell(12.0, 20.5), None);
        assert!(g.contains(12.0, 21.5));
        assert!(!g.contains(12.01, 21.5));
    }

    #[test]
    fn rejects_degenerate_grids() {
        assert!(GridSpec::new(0, 3, 1.0, [0.0, 0.0]).is_err());
        assert!(GridSpec::new(3, 3, 0.0, [0.0, 0.0]).is_err());
        assert!(GridSpec::new(3, 3, f64::NAN, [0.0, 0.0]).is_err());
    }
}
