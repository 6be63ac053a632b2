//! Planning on the cost map: an 8-connected grid where a cell of cost `c ≤ 252` has
//! traversal weight `κ(c) = neutral + factor·c` (NavFn's 50 and 0.8 by default), 253 and
//! 254 are blocked, and 255 is blocked unless unknown space is allowed (then it weighs as
//! 252). A step from a to b costs `d(a,b)·(κ(a) + κ(b))/2`, `d = res` or `√2·res`; without
//! corner cutting (the default) a diagonal step needs both orthogonal neighbours passable.
//!
//! [`Planner::field`] is Dijkstra from one start to every cell; [`Planner::route`] is A*
//! from a start to a goal with the octile distance times the least traversal weight as its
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

/// The cost of a step of `d` cells (1 or √2) between cells of weights `wa` and `wb`, at
/// `res` metres a cell: the mean weight times the length (one rule for every planner and
/// for the device route's cost).
pub(crate) fn step_cost(d: f64, res: f64, wa: f64, wb: f64) -> f64 {
    d * res * 0.5 * (wa + wb)
}

/// A cell, (row, col), row 0 at the top.
pub type Cell = (usize, usize);

/// A route from start to goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// The cells, start first.
    pub cells: Vec<Cell>,
    /// The sum of the step costs.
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
    /// The padded costs, for reading routes back.
    padded: Vec<f64>,
}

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

/// A planner over one cost map: the weights of a padded grid (a blocked border spares the
/// bounds checks), made once and reused for every query, with a pool of search buffers.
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
/// // Neutral 1 and factor 0: the cost is the length in metres.
/// let params = PlanParams { neutral: 1.0, factor: 0.0, ..PlanParams::default() };
/// let planner = Planner::new(&map, params).unwrap();
/// let route = planner.route((0, 0), (0, 4)).unwrap();
/// assert!(route.cells.contains(&(2, 2)));
/// // A* and Dijkstra agree on the optimum, and with unit weights cost is length.
/// let field = planner.field((0, 0)).unwrap();
/// assert!((field.cost[4] - route.cost).abs() < 1e-12);
/// assert!((route.length - route.cost).abs() < 1e-12);
/// ```
#[derive(Debug)]
pub struct Planner {
    spec: GridSpec,
    /// Padded width.
    pw: usize,
    /// Traversal weights of the padded grid; infinite where blocked.
    weights: Vec<f64>,
    min_weight: f64,
    corner_cutting: bool,
    scratch: std::sync::Mutex<Vec<Search>>,
    /// The incremental search, kept between [`Planner::replan`] queries.
    dstar: Option<Box<replan::DStar>>,
}

impl Planner {
    /// A planner for `costs` under `params`.
    pub fn new(costs: &CostMap, params: PlanParams) -> Result<Self> {
        params.validate()?;
        let weights: Vec<f64> = costs
            .data()
            .iter()
            .map(|c| params.weight(*c).unwrap_or(f64::INFINITY))
            .collect();
        Self::from_weights(*costs.spec(), &weights, params.corner_cutting)
    }

    /// A planner over traversal weights given directly (row-major; infinite = blocked).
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
        if (w + 2) * (h + 2) >= NONE as usize {
            return Err(Error::InvalidArgument(format!(
                "a {w}×{h} grid is too large to plan on"
            )));
        }
        // The padded weights; each kind of search checks its own buffers.
        crate::memory::check(
            format!("planning on a {w}×{h} grid"),
            ((w + 2) * (h + 2)) as u128 * 8,
        )?;
        let pw = w + 2;
        let mut padded = vec![f64::INFINITY; pw * (h + 2)];
        let mut min_weight = f64::INFINITY;
        for r in 0..h {
            for c in 0..w {
                let k = weights[r * w + c];
                padded[(r + 1) * pw + c + 1] = k;
                min_weight = min_weight.min(k);
            }
        }
        Ok(Planner {
            spec,
            pw,
            weights: padded,
            min_weight,
            corner_cutting,
            scratch: Default::default(),
            dstar: None,
        })
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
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

    /// Checks that `cell` is on the grid and passable, failing with
    /// [`PlanFailure::OutsideCell`] or [`PlanFailure::Blocked`] for `endpoint`.
    pub fn check_cell(&self, cell: Cell, endpoint: Endpoint) -> Result<()> {
        check_on_grid(&self.spec, cell, endpoint)?;
        if !self.weights[self.pad(cell)].is_finite() {
            return Err(Error::Plan(PlanFailure::Blocked { endpoint, cell }));
        }
        Ok(())
    }

    /// The step costs out of padded cell `i`, calling `visit(j, step_cost, step_length_cells)`.
    #[inline]
    fn for_each_step(&self, i: usize, mut visit: impl FnMut(usize, f64, f64)) {
        self.for_each_move(i, |_, j, step, d| visit(j, step, d));
    }

    /// [`Planner::for_each_step`] with each step's index `k` in [`MOVES`]:
    /// `visit(k, j, step_cost, step_length_cells)`, in move order, the nine weights of the
    /// neighbourhood read once. A step is allowed where its target is passable and, for a
    /// diagonal without corner cutting, both orthogonal neighbours beside it are too; it is
    /// 1 or √2 cells long and costs [`step_cost`].
    #[inline]
    fn for_each_move(&self, i: usize, mut visit: impl FnMut(usize, usize, f64, f64)) {
        let pw = self.pw;
        let w = &self.weights;
        let (up, down) = (i - pw, i + pw);
        let above: &[f64; 3] = w[up - 1..up + 2].try_into().unwrap_or(&[f64::INFINITY; 3]);
        let level: &[f64; 3] = w[i - 1..i + 2].try_into().unwrap_or(&[f64::INFINITY; 3]);
        let below: &[f64; 3] = w[down - 1..down + 2]
            .try_into()
            .unwrap_or(&[f64::INFINITY; 3]);
        let wi = level[1];
        let res = self.spec.resolution();
        // MOVES: up, down, left, right, then the diagonals up-left, up-right, down-left,
        // down-right.
        let straight = [
            (up, above[1]),
            (down, below[1]),
            (i - 1, level[0]),
            (i + 1, level[2]),
        ];
        for (k, &(j, wj)) in straight.iter().enumerate() {
            if wj.is_finite() {
                visit(k, j, step_cost(1.0, res, wi, wj), 1.0);
            }
        }
        let open = |a: f64, b: f64| self.corner_cutting || (a.is_finite() && b.is_finite());
        let diagonal = [
            (up - 1, above[0], open(above[1], level[0])),
            (up + 1, above[2], open(above[1], level[2])),
            (down - 1, below[0], open(below[1], level[0])),
            (down + 1, below[2], open(below[1], level[2])),
        ];
        let d = std::f64::consts::SQRT_2;
        for (k, &(j, wj, open)) in diagonal.iter().enumerate() {
            if wj.is_finite() && open {
                visit(4 + k, j, step_cost(d, res, wi, wj), d);
            }
        }
    }

    /// Dijkstra from `start` to every cell.
    pub fn field(&self, start: Cell) -> Result<Field> {
        self.check_cell(start, Endpoint::Start)?;
        let n = self.weights.len();
        // The padded costs and the returned ones, 8 bytes a cell each, and the queue, which
        // holds up to about a cell's worth of 16-byte items at once: 32 bytes a cell.
        crate::memory::check(
            format!(
                "Dijkstra's field on a {} grid",
                crate::memory::dims(&self.spec)
            ),
            n as u128 * 32,
        )?;
        let mut dist = vec![f64::INFINITY; n];
        let s = self.pad(start);
        dist[s] = 0.0;
        // Non-negative f64s order as their bit patterns do; Dijkstra's pops are monotone.
        let mut heap = RadixHeap::new();
        heap.push(0, s as u32);
        let mut expanded = 0;
        while let Some((bits, i)) = heap.pop() {
            let (d, i) = (f64::from_bits(bits), i as usize);
            if d > dist[i] {
                continue;
            }
            expanded += 1;
            self.for_each_step(i, |j, step, _| {
                let nd = d + step;
                if nd < dist[j] {
                    dist[j] = nd;
                    heap.push(nd.to_bits(), j as u32);
                }
            });
        }
        let (w, h) = (self.spec.width(), self.spec.height());
        let mut cost = Vec::with_capacity(w * h);
        for r in 0..h {
            let row = (r + 1) * self.pw + 1;
            cost.extend_from_slice(&dist[row..row + w]);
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
        let cost = field.cost[self.spec.index(goal.0, goal.1)];
        if !cost.is_finite() {
            return Err(unreachable(field.start, goal));
        }
        // Walk back from the goal: a predecessor is a neighbour whose cost plus the step
        // equals this cell's cost, bit for bit (the step is computed the same way both ways).
        let (s, d) = (self.pad(field.start), &field.padded);
        let mut parent = vec![NONE; d.len()];
        let mut i = self.pad(goal);
        while i != s {
            let mut pred = None;
            self.for_each_step(i, |j, step, _| {
                if pred.is_none() && d[j] + step == d[i] {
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
        Ok(self.trace(&parent, s, self.pad(goal), cost, field.expanded))
    }

    fn trace(&self, parent: &[u32], s: usize, g: usize, cost: f64, expanded: usize) -> Route {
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
            cost,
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
                    self.weights.len() as u128 * 20,
                )?;
                Search::new(self.weights.len())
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
        let scale = self.min_weight * self.spec.resolution();
        let (gr, gc) = ((g / self.pw) as isize, (g % self.pw) as isize);
        let pw = self.pw;
        let h = |i: usize| {
            let dr = ((i / pw) as isize - gr).unsigned_abs() as f64;
            let dc = ((i % pw) as isize - gc).unsigned_abs() as f64;
            scale * (dr.max(dc) + (std::f64::consts::SQRT_2 - 1.0) * dr.min(dc))
        };
        sc.set(s, 0.0, NONE);
        // The heuristic is consistent, so the popped f = g + h never decreases.
        let mut heap = RadixHeap::new();
        heap.push(h(s).to_bits(), s as u32);
        let mut expanded = 0;
        while let Some((_, i)) = heap.pop() {
            let i = i as usize;
            if sc.is_closed(i) {
                continue;
            }
            sc.close(i);
            expanded += 1;
            if i == g {
                let cost = sc.dist(g);
                return Some(self.trace(&sc.parent, s, g, cost, expanded));
            }
            let d = sc.dist(i);
            self.for_each_step(i, |j, step, _| {
                let nd = d + step;
                if nd < sc.dist(j) && !sc.is_closed(j) {
                    sc.set(j, nd, i as u32);
                    heap.push_clamped((nd + h(j)).to_bits(), j as u32);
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
    dist: Vec<f64>,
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
            dist: vec![0.0; n],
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
    fn dist(&self, i: usize) -> f64 {
        if self.stamp[i] == self.epoch {
            self.dist[i]
        } else {
            f64::INFINITY
        }
    }

    #[inline]
    fn set(&mut self, i: usize, d: f64, parent: u32) {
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
