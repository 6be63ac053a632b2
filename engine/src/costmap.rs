//! The cost map: u8 per cell with nav2's values (0 free … 252, 253 inscribed, 254 lethal,
//! 255 unknown), row 0 at the top.

use crate::formats::{OCCUPIED, OccupancyGrid, UNKNOWN};
use crate::{Error, GridSpec, Result};

/// Free space.
pub const FREE_SPACE: u8 = 0;
/// The highest cost of a cell the robot may enter.
pub const MAX_NON_OBSTACLE: u8 = 252;
/// Within the robot's inscribed radius of an obstacle.
pub const INSCRIBED: u8 = 253;
/// An obstacle.
pub const LETHAL: u8 = 254;
/// Nothing is known.
pub const NO_INFORMATION: u8 = 255;

/// A cost map.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMap {
    spec: GridSpec,
    data: Vec<u8>,
}

impl CostMap {
    /// A cost map from its grid and row-major costs.
    pub fn new(spec: GridSpec, data: Vec<u8>) -> Result<Self> {
        if data.len() != spec.cells() {
            return Err(Error::InvalidArgument(format!(
                "{} costs for a {}×{} grid",
                data.len(),
                spec.width(),
                spec.height()
            )));
        }
        Ok(CostMap { spec, data })
    }

    /// Lethal where occupied (100), unknown where unknown (−1), free elsewhere: nav2's
    /// static layer with `trinary_costmap: true`.
    pub fn from_occupancy(occ: &OccupancyGrid) -> Self {
        let data = occ
            .data()
            .iter()
            .map(|v| match *v {
                OCCUPIED => LETHAL,
                UNKNOWN => NO_INFORMATION,
                _ => FREE_SPACE,
            })
            .collect();
        CostMap {
            spec: *occ.spec(),
            data,
        }
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Row-major costs.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The cost at (row, col).
    pub fn get(&self, row: usize, col: usize) -> u8 {
        self.data[self.spec.index(row, col)]
    }
}
