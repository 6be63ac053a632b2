//! Planning on the cost map: an 8-connected grid where a cell of cost `c ≤ 252` has
//! traversal weight `κ(c) = neutral + factor·c` (NavFn's 50 and 0.8 by default), 253 and
//! 254 are blocked, and 255 is blocked unless unknown space is allowed (then it weighs as
//! 252). A step from a to b costs `d(a,b)·(κ(a) + κ(b))/2`, `d = res` or `√2·res`; without
//! corner cutting (the default) a diagonal step needs both orthogonal neighbours passable.
//!
//! # Costs are integers
//!
//! Every planner, and the GPU's field, sums step costs as integers ([`StepUnits`]): a step
//! from a to b costs `half(a) + half(b)` units, each half `d·res·κ/2` rounded to the unit
//! (at least 2²⁴ units in the lightest straight step, so a step's rounding is ≤ 6e-8 of
//! it; at most 2³¹ in the heaviest diagonal). A route's cost is one integer,
//! [`Route::units`], the same on both backends; [`Route::cost`] is it times
//! [`StepUnits::unit`]. Two routes of equal cost are equal integers, so ties are exact.
//! A route of a grid's cells is at most `(cells + 1) ×` the largest step, which every
//! grid the planner accepts keeps under [`MAX_ROUTE_UNITS`] (2⁶³ − 1, so that a cost plus
//! the heuristic fits a u64; checked when a planner or a device field is made: a 16384²
//! map of 0.1 m cells, every cell of cost 252, holds routes of at most ~2⁵⁵ units).
//!
//! [`Planner::field`] is Dijkstra from one start to every cell; [`Planner::route`] is A*
//! from a start to a goal with the octile distance in the least half steps as its
//! heuristic, which never overestimates, so the route is optimal.

use crate::costmap::{CostMap, INSCRIBED, LETHAL, MAX_NON_OBSTACLE, NO_INFORMATION};
use crate::{Endpoint, Error, GridSpec, PlanFailure, Result};
mod radix;
mod replan;
use radix::RadixHeap;
pub use replan::RESTART_FRACTION;

/// NavFn's `COST_NEUTRAL`: the weight of a free cell, so that cost adds to distance rather
/// than replacing it.
pub const NAVFN_NEUTRAL: f64 = 50.0;
/// NavFn's `COST_FACTOR`: how much one unit of cost adds to a cell's weight.
pub const NAVFN_FACTOR: f64 = 0.8;

/// How costs become traversal weights, and which moves are allowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    /// The weight of a free cell.
    pub neutral: f64,
    /// The weight added per unit of cost.
    pub factor: f64,
    /// Whether a diagonal step may pass a blocked orthogonal neighbour.
    pub corner_cutting: bool,
    /// Whether unknown cells (255) may be crossed (at the weight of cost 252).
    pub allow_unknown: bool,
}

impl Default for PlanParams {
    fn default() -> Self {
        PlanParams {
            neutral: NAVFN_NEUTRAL,
            factor: NAVFN_FACTOR,
            corner_cutting: false,
            allow_unknown: false,
        }
    }
}

impl PlanParams {
    /// Checks that `neutral` is positive and `factor` zero or positive, both finite.
    pub fn validate(&self) -> Result<()> {
        if !(self.neutral.is_finite()
            && self.factor.is_finite()
            && self.neutral > 0.0
            && self.factor >= 0.0)
        {
            return Err(Error::InvalidArgument(format!(
                "neutral must be positive and factor zero or positive, got {} and {}",
                self.neutral, self.factor
            )));
        }
        Ok(())
    }

    /// The traversal weight of a cost, `None` where the cell is blocked.
    pub fn weight(&self, cost: u8) -> Option<f64> {
        match cost {
            c if c <= MAX_NON_OBSTACLE => Some(self.neutral + self.factor * c as f64),
            INSCRIBED | LETHAL => None,
            NO_INFORMATION if self.allow_unknown => {
                Some(self.neutral + self.factor * MAX_NON_OBSTACLE as f64)
            }
            _ => None,
        }
    }
}

/// The fixed-point unit of route costs, metres·weight: the smallest step of `lightest`
/// weight gets at least 2²⁴ units (its rounding ≤ 3e-8 of it) unless the largest step, √2
/// cells of `heaviest` weight, would then pass 2³¹ units (a step is a u32 on the device).
pub fn fixed_point_unit(resolution: f64, lightest: f64, heaviest: f64) -> f64 {
    let smallest = resolution * lightest;
    let largest = std::f64::consts::SQRT_2 * resolution * heaviest;
    (smallest / (1u64 << 24) as f64).max(largest / (1u64 << 31) as f64)
}

/// A half step out of a cell of traversal weight `w`, in units: `d·res·w/2`, `d` = 1 or √2,
/// rounded to the nearest unit and at least one (a step is never free).
fn half_units(resolution: f64, w: f64, diagonal: bool, unit: f64) -> u32 {
    let d = if diagonal {
        std::f64::consts::SQRT_2
    } else {
        1.0
    };
    ((d * resolution * w * 0.5 / unit).round() as u32).max(1)
}

/// The halves (straight, diagonal) of a cell of traversal weight `w`.
fn halves_of(resolution: f64, w: f64, unit: f64) -> [u32; 2] {
    [
        half_units(resolution, w, false, unit),
        half_units(resolution, w, true, unit),
    ]
}

/// The lesser of two cells' halves, each of its own.
fn least_of(a: [u32; 2], b: [u32; 2]) -> [u32; 2] {
    [a[0].min(b[0]), a[1].min(b[1])]
}

/// The half steps of a blocked cell.
pub(crate) const BLOCKED_HALVES: [u32; 2] = [u32::MAX; 2];

/// Step costs in integer units, one rule for both backends: a step from a to b costs
/// `half(a) + half(b)` units, each half `d·res·κ/2` rounded to the unit ([`StepUnits::unit`]
/// metres·weight, from [`fixed_point_unit`]), `d` = 1 or √2; a route's cost is the integer
/// sum of its steps, reported as units × unit. Equal costs are then equal integers on the
/// CPU and the GPU alike: ties are exact, and a step costs the same both ways.
#[derive(Debug, Clone, PartialEq)]
pub struct StepUnits {
    unit: f64,
    /// Per cost byte, the halves of a straight and of a diagonal step out of a cell of that
    /// cost ([`BLOCKED_HALVES`] where it is not passable).
    halves: [[u32; 2]; 256],
}

impl StepUnits {
    /// The rule for cost maps of `resolution` metres a cell planned with `params`: its unit
    /// from the lightest and heaviest weights `params` allow, whatever the map holds, so
    /// that every map of that resolution and those parameters shares it.
    pub fn new(resolution: f64, params: PlanParams) -> Result<Self> {
        params.validate()?;
        let heaviest = params.neutral + params.factor * MAX_NON_OBSTACLE as f64;
        let unit = fixed_point_unit(resolution, params.neutral, heaviest);
        Ok(Self::with_unit(resolution, params, unit))
    }

    pub(crate) fn with_unit(resolution: f64, params: PlanParams, unit: f64) -> Self {
        let mut halves = [BLOCKED_HALVES; 256];
        for (c, h) in halves.iter_mut().enumerate() {
            if let Some(w) = params.weight(c as u8) {
                *h = halves_of(resolution, w, unit);
            }
        }
        StepUnits { unit, halves }
    }

    /// Metres·weight per unit: a route's reported cost is its units times this.
    pub fn unit(&self) -> f64 {
        self.unit
    }

    /// The halves (straight, diagonal) of a cell of cost `cost`; `None` where blocked.
    pub fn halves(&self, cost: u8) -> Option<[u32; 2]> {
        let h = self.halves[cost as usize];
        (h != BLOCKED_HALVES).then_some(h)
    }

    /// The units of a step between cells of costs `a` and `b` (`None` where either is
    /// blocked; the corner rule is the planner's to apply).
    pub fn step(&self, a: u8, b: u8, diagonal: bool) -> Option<u64> {
        let (ha, hb) = (self.halves(a)?, self.halves(b)?);
        let k = usize::from(diagonal);
        Some(u64::from(ha[k]) + u64::from(hb[k]))
    }

    /// The dearest step the rule makes: a diagonal between two cells of the heaviest
    /// passable cost (1 where nothing is passable).
    pub fn largest_step(&self) -> u64 {
        self.halves
            .iter()
            .filter(|h| **h != BLOCKED_HALVES)
            .map(|h| 2 * u64::from(h[1]))
            .max()
            .unwrap_or(1)
    }

    /// The table as the device's uniform holds it: 256 straight halves, then 256 diagonal
    /// ones, four to a 16-byte row.
    #[cfg(feature = "gpu")]
    pub(crate) fn device_table(&self) -> [[u32; 4]; 128] {
        let mut t = [[0u32; 4]; 128];
        for (c, h) in self.halves.iter().enumerate() {
            t[c / 4][c % 4] = h[0];
            t[(256 + c) / 4][c % 4] = h[1];
        }
        t
    }
}

/// The largest route cost in units: keys (cost + heuristic) must fit a u64, so a grid is
/// refused where `(cells + 1) · largest step · 2` could pass it.
pub const MAX_ROUTE_UNITS: u64 = u64::MAX / 2;

/// Fails where a route on `cells` cells of steps up to `largest` units could pass
/// [`MAX_ROUTE_UNITS`] (a simple route has fewer steps than cells).
pub(crate) fn check_route_units(spec: &GridSpec, largest: u64) -> Result<()> {
    let bound = (spec.cells() as u128 + 1) * u128::from(largest);
    if bound > u128::from(MAX_ROUTE_UNITS) {
        return Err(Error::InvalidArgument(format!(
            "a route on a {} grid could cost {bound} units, more than the {MAX_ROUTE_UNITS} a \
             route's cost may hold (steps of up to {largest} units)",
            crate::memory::dims(spec)
        )));
    }
    Ok(())
}

/// A cell, (row, col), row 0 at the top.
pub type Cell = (usize, usize);

/// A route from start to goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// The cells, start first.
    pub cells: Vec<Cell>,
    /// The sum of the step costs, in the planner's units ([`StepUnits`]): exact, and the
    /// same on both backends.
    pub units: u64,
    /// The cost, `units` × the unit (metres·weight).
    pub cost: f64,
    /// The length, metres.
    pub length: f64,
    /// What the planner did to find it.
    pub work: PlanWork,
}

/// What a planner did for a query: nodes expanded on the CPU, or the device field's
/// relaxation passes and tiles dispatched on the GPU (the other fields absent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct PlanWork {
    /// Cells taken off the queue (A*, Dijkstra); in a repair of the incremental planner,
    /// also the cells whose cost to the goal it withdrew first (each is expanded again).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expanded: Option<usize>,
    /// Global relaxation passes of the device field.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub passes: Option<u32>,
    /// Tiles dispatched over those passes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tile_visits: Option<u64>,
    /// Cells whose cost changed since the last query that the search repaired from
    /// (`None`: a search from scratch).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub changed: Option<usize>,
}

impl PlanWork {
    /// Nodes expanded.
    pub fn expanded(n: usize) -> Self {
        PlanWork {
            expanded: Some(n),
            ..Default::default()
        }
    }
}

impl std::fmt::Display for PlanWork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.expanded, self.passes, self.tile_visits) {
            (Some(n), _, _) => write!(f, "{n} nodes expanded")?,
            (None, Some(p), t) => write!(f, "{p} device passes, {} tile visits", t.unwrap_or(0))?,
            _ => {}
        }
        match self.changed {
            Some(c) => write!(f, " (a repair after {c} cells changed)"),
            None => Ok(()),
        }
    }
}

/// A cost-to-go field from one start.
#[derive(Debug, Clone)]
pub struct Field {
    /// The cost from the start to every cell, row-major; infinite where unreachable.
    pub cost: Vec<f64>,
    /// Cells taken off the queue.
    pub expanded: usize,
    start: Cell,
    /// The padded costs in units ([`NO_UNITS`] unreached), for reading routes back.
    padded: Vec<u64>,
}

/// A cost in units that no cell has (unreached, or no value).
pub(crate) const NO_UNITS: u64 = u64::MAX;

/// The 8 moves, (drow, dcol), in the order every tie is broken by.
const MOVES: [(isize, isize); 8] = [
    (-1, 0),
    (1, 0),
    (0, -1),
    (0, 1),
    (-1, -1),
    (-1, 1),
    (1, -1),
    (1, 1),
];

const NONE: u32 = u32::MAX;

/// A planner over one cost map: the half steps of a padded grid (a blocked border spares
/// the bounds checks), made once and reused for every query, with a pool of search buffers.
/// [`Planner::route`] is A* from scratch; [`Planner::replan`] keeps its search (LPA* /
/// D* Lite from the goal, its repairs withdrawing invalidated costs first) and repairs it
/// after [`Planner::update_cells`] (see `replan.rs`).
///
/// # Example
///
/// ```
/// use amg_engine::GridSpec;
/// use amg_engine::costmap::{CostMap, LETHAL};
/// use amg_engine::plan::{PlanParams, Planner};
///
/// // 5×3 cells of 1 m, a wall in column 2 but for the bottom row.
/// let spec = GridSpec::new(5, 3, 1.0, [0.0, 0.0]).unwrap();
/// let mut costs = vec![0u8; 15];
/// costs[2] = LETHAL;
/// costs[7] = LETHAL;
/// let map = CostMap::new(spec, costs).unwrap();
/// // Neutral 1 and factor 0: the cost is the length in metres (to the unit's rounding).
/// let params = PlanParams { neutral: 1.0, factor: 0.0, ..PlanParams::default() };
/// let planner = Planner::new(&map, params).unwrap();
/// let route = planner.route((0, 0), (0, 4)).unwrap();
/// assert!(route.cells.contains(&(2, 2)));
/// // A* and Dijkstra agree on the optimum to the unit: costs are integers.
/// let field = planner.field((0, 0)).unwrap();
/// assert_eq!(field.cost[4], route.cost);
/// assert_eq!(route.cost, route.units as f64 * planner.unit());
/// assert!((route.length - route.cost).abs() < 1e-6);
/// ```
#[derive(Debug)]
pub struct Planner {
    spec: GridSpec,
    /// Padded width.
    pw: usize,
    /// The half steps (straight, diagonal) out of each cell of the padded grid, in units;
    /// [`BLOCKED_HALVES`] where blocked.
    halves: Vec<[u32; 2]>,
    /// The least halves of any passable cell (the heuristic's).
    least: [u32; 2],
    /// Metres·weight per unit.
    unit: f64,
    corner_cutting: bool,
    scratch: std::sync::Mutex<Vec<Search>>,
    /// The incremental search, kept between [`Planner::replan`] queries.
    dstar: Option<Box<replan::DStar>>,
}

impl Planner {
    /// A planner for `costs` under `params`, its steps by [`StepUnits::new`].
    pub fn new(costs: &CostMap, params: PlanParams) -> Result<Self> {
        let rule = StepUnits::new(costs.spec().resolution(), params)?;
        let halves: Vec<[u32; 2]> = costs
            .data()
            .iter()
            .map(|c| rule.halves[*c as usize])
            .collect();
        Self::from_halves(
            *costs.spec(),
            halves,
            rule.unit,
            rule.largest_step(),
            params.corner_cutting,
        )
    }

    /// A planner over traversal weights given directly (row-major; infinite = blocked),
    /// its unit by [`fixed_point_unit`] from the least and largest finite weight.
    pub fn from_weights(spec: GridSpec, weights: &[f64], corner_cutting: bool) -> Result<Self> {
        let (w, h) = (spec.width(), spec.height());
        if weights.len() != w * h {
            return Err(Error::InvalidArgument(format!(
                "{} weights for a {w}×{h} grid",
                weights.len()
            )));
        }
        if let Some(i) = weights.iter().position(|k| k.is_nan() || *k <= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "cell (row {}, col {}) has weight {}; weights must be positive (infinite = blocked)",
                i / w,
                i % w,
                weights[i]
            )));
        }
        let finite = weights.iter().copied().filter(|k| k.is_finite());
        let (lightest, heaviest) =
            finite.fold((f64::INFINITY, 0.0f64), |(a, b), k| (a.min(k), b.max(k)));
        let res = spec.resolution();
        let unit = if lightest.is_finite() {
            fixed_point_unit(res, lightest, heaviest)
        } else {
            1.0
        };
        let halves: Vec<[u32; 2]> = weights
            .iter()
            .map(|&k| {
                if k.is_finite() {
                    halves_of(res, k, unit)
                } else {
                    BLOCKED_HALVES
                }
            })
            .collect();
        let largest = if heaviest > 0.0 {
            2 * u64::from(half_units(res, heaviest, true, unit))
        } else {
            1
        };
        Self::from_halves(spec, halves, unit, largest, corner_cutting)
    }

    fn from_halves(
        spec: GridSpec,
        halves: Vec<[u32; 2]>,
        unit: f64,
        largest_step: u64,
        corner_cutting: bool,
    ) -> Result<Self> {
        let (w, h) = (spec.width(), spec.height());
        if (w + 2) * (h + 2) >= NONE as usize {
            return Err(Error::InvalidArgument(format!(
                "a {w}×{h} grid is too large to plan on"
            )));
        }
        check_route_units(&spec, largest_step)?;
        // The padded half steps; each kind of search checks its own buffers.
        crate::memory::check(
            format!("planning on a {w}×{h} grid"),
            ((w + 2) * (h + 2)) as u128 * 8,
        )?;
        let pw = w + 2;
        let mut padded = vec![BLOCKED_HALVES; pw * (h + 2)];
        let mut least = BLOCKED_HALVES;
        for r in 0..h {
            for c in 0..w {
                let k = halves[r * w + c];
                padded[(r + 1) * pw + c + 1] = k;
                least = least_of(least, k);
            }
        }
        Ok(Planner {
            spec,
            pw,
            halves: padded,
            least,
            unit,
            corner_cutting,
            scratch: Default::default(),
            dstar: None,
        })
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Metres·weight per unit of [`Route::units`].
    pub fn unit(&self) -> f64 {
        self.unit
    }

    /// The most a route's [`Route::cost`] can differ from the exact sum of its steps'
    /// `d·res·(κa + κb)/2`, relative to it: a step's two halves are each rounded to the
    /// unit, so it is off by at most one unit, and no step has fewer units than the
    /// lightest straight one (2²⁴ or more unless the map's weights span more than ~90×).
    pub fn rounding(&self) -> f64 {
        1.0 / (2.0 * f64::from(self.least[0].max(1)))
    }

    /// A cost in units as metres·weight (infinite for [`NO_UNITS`]).
    fn to_cost(&self, units: u64) -> f64 {
        if units == NO_UNITS {
            f64::INFINITY
        } else {
            units as f64 * self.unit
        }
    }

    /// Takes the traversal weights of the cells in `window` (`[row0, row1, col0, col1]`,
    /// end exclusive) from `costs` again, as a cost map that changed there only. The
    /// heuristic's least weight only ever decreases, so it stays a lower bound.
    pub fn update_window(&mut self, costs: &CostMap, params: PlanParams, window: [usize; 4]) {
        let [r0, r1, c0, c1] = window;
        let (r1, c1) = (r1.min(self.spec.height()), c1.min(self.spec.width()));
        let w = self.spec.width();
        let cells: Vec<u32> = (r0..r1)
            .flat_map(|r| (c0..c1).map(move |c| (r * w + c) as u32))
            .collect();
        self.update_cells(costs, params, &cells);
    }

    fn pad(&self, (r, c): Cell) -> usize {
        (r + 1) * self.pw + c + 1
    }

    /// Whether padded cell `i` is on the grid (not the blocked border).
    fn on_grid(&self, i: usize) -> bool {
        let (r, c) = (i / self.pw, i % self.pw);
        (1..=self.spec.height()).contains(&r) && (1..=self.spec.width()).contains(&c)
    }

    fn unpad(&self, i: usize) -> Cell {
        (i / self.pw - 1, i % self.pw - 1)
    }

    #[inline]
    fn passable(&self, i: usize) -> bool {
        self.halves[i] != BLOCKED_HALVES
    }

    /// Checks that `cell` is on the grid and passable, failing with
    /// [`PlanFailure::OutsideCell`] or [`PlanFailure::Blocked`] for `endpoint`.
    pub fn check_cell(&self, cell: Cell, endpoint: Endpoint) -> Result<()> {
        check_on_grid(&self.spec, cell, endpoint)?;
        if !self.passable(self.pad(cell)) {
            return Err(Error::Plan(PlanFailure::Blocked { endpoint, cell }));
        }
        Ok(())
    }

    /// The step costs out of padded cell `i`, calling `visit(j, units, step_length_cells)`.
    #[inline]
    fn for_each_step(&self, i: usize, mut visit: impl FnMut(usize, u64, f64)) {
        self.for_each_move(i, |_, j, step, d| visit(j, step, d));
    }

    /// [`Planner::for_each_step`] with each step's index `k` in [`MOVES`]:
    /// `visit(k, j, units, step_length_cells)`, in move order, the nine cells of the
    /// neighbourhood read once; none out of a blocked cell. A step is allowed where its
    /// target is passable and, for a
    /// diagonal without corner cutting, both orthogonal neighbours beside it are too; it is
    /// 1 or √2 cells long and costs the two cells' halves.
    #[inline]
    fn for_each_move(&self, i: usize, mut visit: impl FnMut(usize, usize, u64, f64)) {
        let pw = self.pw;
        let w = &self.halves;
        let (up, down) = (i - pw, i + pw);
        let blocked = [BLOCKED_HALVES; 3];
        let above: &[[u32; 2]; 3] = w[up - 1..up + 2].try_into().unwrap_or(&blocked);
        let level: &[[u32; 2]; 3] = w[i - 1..i + 2].try_into().unwrap_or(&blocked);
        let below: &[[u32; 2]; 3] = w[down - 1..down + 2].try_into().unwrap_or(&blocked);
        let hi = level[1];
        let open = |h: [u32; 2]| h != BLOCKED_HALVES;
        // No step leaves a blocked cell (steps are symmetric: none enters one either).
        if !open(hi) {
            return;
        }
        // MOVES: up, down, left, right, then the diagonals up-left, up-right, down-left,
        // down-right.
        let straight = [
            (up, above[1]),
            (down, below[1]),
            (i - 1, level[0]),
            (i + 1, level[2]),
        ];
        for (k, &(j, hj)) in straight.iter().enumerate() {
            if open(hj) {
                visit(k, j, u64::from(hi[0]) + u64::from(hj[0]), 1.0);
            }
        }
        let corner = |a: [u32; 2], b: [u32; 2]| self.corner_cutting || (open(a) && open(b));
        let diagonal = [
            (up - 1, above[0], corner(above[1], level[0])),
            (up + 1, above[2], corner(above[1], level[2])),
            (down - 1, below[0], corner(below[1], level[0])),
            (down + 1, below[2], corner(below[1], level[2])),
        ];
        let d = std::f64::consts::SQRT_2;
        for (k, &(j, hj, ok)) in diagonal.iter().enumerate() {
            if open(hj) && ok {
                visit(4 + k, j, u64::from(hi[1]) + u64::from(hj[1]), d);
            }
        }
    }

    /// The octile heuristic between cells `dr` rows and `dc` columns apart, in units: the
    /// least straight and diagonal steps (twice the least halves), so no step of any
    /// route is below it and it is consistent.
    #[inline]
    fn octile(least: [u32; 2], dr: u64, dc: u64) -> u64 {
        let (lo, hi) = (dr.min(dc), dr.max(dc));
        2 * (u64::from(least[1]) * lo + u64::from(least[0]) * (hi - lo))
    }

    /// Dijkstra from `start` to every cell.
    pub fn field(&self, start: Cell) -> Result<Field> {
        self.check_cell(start, Endpoint::Start)?;
        let n = self.halves.len();
        // The padded costs and the returned ones, 8 bytes a cell each, and the queue, which
        // holds up to about a cell's worth of 16-byte items at once: 32 bytes a cell.
        crate::memory::check(
            format!(
                "Dijkstra's field on a {} grid",
                crate::memory::dims(&self.spec)
            ),
            n as u128 * 32,
        )?;
        let mut dist = vec![NO_UNITS; n];
        let s = self.pad(start);
        dist[s] = 0;
        let mut heap = RadixHeap::new();
        heap.push(0, s as u32);
        let mut expanded = 0;
        while let Some((d, i)) = heap.pop() {
            let i = i as usize;
            if d > dist[i] {
                continue;
            }
            expanded += 1;
            self.for_each_step(i, |j, step, _| {
                let nd = d + step;
                if nd < dist[j] {
                    dist[j] = nd;
                    heap.push(nd, j as u32);
                }
            });
        }
        let (w, h) = (self.spec.width(), self.spec.height());
        let mut cost = Vec::with_capacity(w * h);
        for r in 0..h {
            let row = (r + 1) * self.pw + 1;
            cost.extend(dist[row..row + w].iter().map(|&u| self.to_cost(u)));
        }
        Ok(Field {
            cost,
            expanded,
            start,
            padded: dist,
        })
    }

    /// The route to `goal` along a field's predecessors.
    pub fn route_from_field(&self, field: &Field, goal: Cell) -> Result<Route> {
        self.check_cell(goal, Endpoint::Goal)?;
        let units = field.padded[self.pad(goal)];
        if units == NO_UNITS {
            return Err(unreachable(field.start, goal));
        }
        // Walk back from the goal: a predecessor is a neighbour whose cost plus the step
        // equals this cell's cost (integers: exactly).
        let (s, d) = (self.pad(field.start), &field.padded);
        let mut parent = vec![NONE; d.len()];
        let mut i = self.pad(goal);
        while i != s {
            let mut pred = None;
            self.for_each_step(i, |j, step, _| {
                if pred.is_none() && d[j] != NO_UNITS && d[j] + step == d[i] {
                    pred = Some(j);
                }
            });
            let p = pred.ok_or_else(|| {
                Error::Numerical(format!(
                    "no predecessor of cell {:?} in the field",
                    self.unpad(i)
                ))
            })?;
            parent[i] = p as u32;
            i = p;
        }
        Ok(self.trace(&parent, s, self.pad(goal), units, field.expanded))
    }

    fn trace(&self, parent: &[u32], s: usize, g: usize, units: u64, expanded: usize) -> Route {
        let mut cells = vec![self.unpad(g)];
        let mut length = 0.0;
        let mut i = g;
        while i != s {
            let p = parent[i] as usize;
            let diagonal = (i / self.pw != p / self.pw) && (i % self.pw != p % self.pw);
            length += if diagonal {
                std::f64::consts::SQRT_2
            } else {
                1.0
            };
            cells.push(self.unpad(p));
            i = p;
        }
        cells.reverse();
        Route {
            cells,
            units,
            cost: self.to_cost(units),
            length: length * self.spec.resolution(),
            work: PlanWork::expanded(expanded),
        }
    }

    /// A* from `start` to `goal`.
    pub fn route(&self, start: Cell, goal: Cell) -> Result<Route> {
        self.check_cell(start, Endpoint::Start)?;
        self.check_cell(goal, Endpoint::Goal)?;
        let (s, g) = (self.pad(start), self.pad(goal));
        let pooled = self.scratch.lock().ok().and_then(|mut pool| pool.pop());
        let mut sc = match pooled {
            Some(sc) => sc,
            None => {
                // Stamp, closed mark, cost and parent: 20 bytes a cell.
                crate::memory::check(
                    format!("A*'s search on a {} grid", crate::memory::dims(&self.spec)),
                    self.halves.len() as u128 * 20,
                )?;
                Search::new(self.halves.len())
            }
        };
        let result = self.astar(&mut sc, s, g);
        if let Ok(mut pool) = self.scratch.lock() {
            pool.push(sc);
        }
        result.ok_or_else(|| unreachable(start, goal))
    }

    fn astar(&self, sc: &mut Search, s: usize, g: usize) -> Option<Route> {
        sc.begin();
        let (gr, gc) = (g / self.pw, g % self.pw);
        let (pw, least) = (self.pw, self.least);
        let h = |i: usize| {
            Self::octile(
                least,
                (i / pw).abs_diff(gr) as u64,
                (i % pw).abs_diff(gc) as u64,
            )
        };
        sc.set(s, 0, NONE);
        // The heuristic is consistent, so the popped f = g + h never decreases.
        let mut heap = RadixHeap::new();
        heap.push(h(s), s as u32);
        let mut expanded = 0;
        while let Some((_, i)) = heap.pop() {
            let i = i as usize;
            if sc.is_closed(i) {
                continue;
            }
            sc.close(i);
            expanded += 1;
            if i == g {
                let units = sc.dist(g);
                return Some(self.trace(&sc.parent, s, g, units, expanded));
            }
            let d = sc.dist(i);
            self.for_each_step(i, |j, step, _| {
                let nd = d + step;
                if nd < sc.dist(j) && !sc.is_closed(j) {
                    sc.set(j, nd, i as u32);
                    heap.push(nd + h(j), j as u32);
                }
            });
        }
        None
    }
}

/// Per-query A* state, reused between queries: a cell's entries are valid only where its
/// stamp is the current query's, so nothing is cleared between queries.
#[derive(Debug)]
struct Search {
    epoch: u32,
    stamp: Vec<u32>,
    closed: Vec<u32>,
    dist: Vec<u64>,
    parent: Vec<u32>,
}

impl Search {
    fn new(n: usize) -> Self {
        Search {
            epoch: 0,
            stamp: vec![0; n],
            closed: vec![0; n],
            // Read only where stamped (dist) or set (parent, along the route): zeroed memory,
            // which the allocator maps lazily, so a first query pays for the cells it visits.
            dist: vec![0; n],
            parent: vec![0; n],
        }
    }

    fn begin(&mut self) {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.closed.iter_mut().for_each(|s| *s = 0);
            self.epoch = 1;
        }
    }

    #[inline]
    fn dist(&self, i: usize) -> u64 {
        if self.stamp[i] == self.epoch {
            self.dist[i]
        } else {
            NO_UNITS
        }
    }

    #[inline]
    fn set(&mut self, i: usize, d: u64, parent: u32) {
        self.stamp[i] = self.epoch;
        self.dist[i] = d;
        self.parent[i] = parent;
    }

    #[inline]
    fn is_closed(&self, i: usize) -> bool {
        self.closed[i] == self.epoch
    }

    #[inline]
    fn close(&mut self, i: usize) {
        self.closed[i] = self.epoch;
    }
}

pub(crate) fn unreachable(start: Cell, goal: Cell) -> Error {
    Error::Plan(PlanFailure::Unreachable { start, goal })
}

/// Fails with [`PlanFailure::OutsideCell`] unless `cell` is on the grid.
pub(crate) fn check_on_grid(spec: &GridSpec, cell: Cell, endpoint: Endpoint) -> Result<()> {
    if cell.0 >= spec.height() || cell.1 >= spec.width() {
        return Err(Error::Plan(PlanFailure::OutsideCell {
            endpoint,
            cell,
            width: spec.width(),
            height: spec.height(),
        }));
    }
    Ok(())
}

/// The cell of a point in metres, or [`PlanFailure::OutsidePoint`].
pub fn cell_of(spec: &GridSpec, point: [f64; 2], endpoint: Endpoint) -> Result<Cell> {
    spec.world_to_cell(point[0], point[1])
        .ok_or(Error::Plan(PlanFailure::OutsidePoint {
            endpoint,
            point,
            extent: spec.extent(),
        }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dearest route a 16384² map of 0.1 m cells can hold (every cell 252, the heaviest
    /// passable cost, every step a diagonal, through every cell) fits the route's integer
    /// with room to spare; so does the largest grid amg indexes at the dearest step the rule
    /// can make, and a step beyond it is refused by name before a cost could wrap.
    #[test]
    fn the_dearest_route_of_a_campus_fits_and_a_larger_grid_is_refused() {
        let params = PlanParams::default();
        let rule = StepUnits::new(0.1, params).unwrap();
        let dearest = rule.step(MAX_NON_OBSTACLE, MAX_NON_OBSTACLE, true).unwrap();
        assert_eq!(rule.largest_step(), dearest);
        let lightest = rule.step(0, 0, false).unwrap();
        assert!(lightest >= 1 << 24, "{lightest}");
        assert!(dearest < 1 << 31, "{dearest}");
        let campus = GridSpec::new(16384, 16384, 0.1, [0.0, 0.0]).unwrap();
        check_route_units(&campus, dearest).unwrap();
        let bound = (campus.cells() as u128 + 1) * u128::from(dearest);
        // 2^28 cells × ~2^26.8 units: under 2^55, against 2^63 − 1.
        assert!(bound < 1 << 55, "{bound}");
        // The largest grid amg indexes (2^31 cells) holds the dearest step any rule makes
        // (< 2^31 units): the check stands guard over steps beyond the rule.
        let largest = GridSpec::new(1 << 16, 1 << 15, 0.1, [0.0, 0.0]).unwrap();
        check_route_units(&largest, (1 << 31) - 1).unwrap();
        let e = check_route_units(&largest, 1 << 33)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("more than the") && e.contains("65536×32768"),
            "{e}"
        );
        // The unit converts back: a straight free step of 0.1 m at weight 50 is 5 m·weight.
        assert!((lightest as f64 * rule.unit() - 5.0).abs() <= rule.unit());
    }
}
