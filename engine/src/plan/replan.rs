//! Replanning that costs what changed: an incremental search from the goal (LPA* /
//! D* Lite, Koenig & Likhachev, AAAI 2002) whose repairs withdraw invalidated costs at once
//! (Ramalingam & Reps 1996), behind [`Planner::replan`].
//!
//! # Why a search from the goal
//!
//! The alternatives were (a) keeping the goal's whole distance field and repairing it with
//! raise and lower waves from the changed cells, and (b) LPA* / D* Lite. (a) needs the
//! field over the whole map first — a full Dijkstra, 16.7 M cells at 4096², several times
//! the A* that answers the first query today — and its waves repair every cell behind a
//! change, also those no route from the robot goes near. D* Lite searches from the goal
//! towards the robot with a heuristic, so its first search is the A* of the same query run
//! backwards (no slower), and a repair expands only the cells whose keys are below the
//! robot's. Searching from the goal makes the robot's own moves free: the g-values are
//! costs to the goal and stay valid; only the keys' heuristic moves, and the queue (the
//! search's frontier, small) is keyed anew at each query, so no `k_m` is needed.
//!
//! # How a repair runs
//!
//! D* Lite interleaves raises (a cell whose cost to the goal went up: its g withdrawn,
//! its dependants recomputed) with lowers in key order, which needs a general priority
//! queue and expands a raised cell twice; measured on the live worst case (changes across
//! the route, 160k–190k cells re-expanded) its expansions cost ~1.9 µs against A*'s
//! 0.25 µs. Here a repair first withdraws, at once and in any order, the g of every cell
//! whose rhs rose above it and of every cell whose rhs went through a withdrawn one
//! (Ramalingam & Reps' first phase; [`Planner::update_cells`]'s changed cells seed it),
//! which leaves every inconsistency a `g > rhs`. What remains is A* resumed from the open
//! list, every expansion lowering a g, its keys monotone: the radix heap of
//! [`Planner::route`], as fast per cell as a search from scratch.
//!
//! # Exactness, and which route comes back
//!
//! g-values are costs to the goal in integer units ([`super::StepUnits`]), summed from the
//! goal outwards; a step costs the same both ways. Every rhs is always the one-step
//! lookahead `min_j step(i, j) + g(j)` of the g-values, and no g is below its rhs after a
//! repair's first phase, so no g is below the true cost (a chain of cells each below its
//! true cost would descend strictly to the goal, whose g is 0). The heuristic is the octile
//! distance in the least steps of the map, in units: consistent and exact across ground of
//! the least cost, with no slack (integers do not round). A search stops once the start
//! holds its optimum, so a route's cost ([`super::Route::units`]) equals Dijkstra's from
//! scratch on the same cost map exactly, repaired or not.
//!
//! **The cost is the contract, not which of several routes of that cost comes back.**
//! Across free ground the octile moves make many routes of one cost (every staircase of
//! the same straight and diagonal steps), and a repair that had to return one fixed route
//! among them would have to re-expand every cell of all of them whose cost to the goal a
//! change moved — on the live worst case 57% of a repair's work, on ground where nothing
//! changed. So:
//!
//! - A **search from scratch** (a planner's first query, a new goal, a restart) expands
//!   every cell whose key is at most the optimum, ties included, and the route is read by
//!   the canonical rule: from the start, step to the first neighbour in the planner's move
//!   order minimising `step + g`. Every neighbour on an optimal route then holds its exact
//!   cost, so the route is the one Dijkstra's whole field from the goal gives
//!   ([`Planner::route_from_goal`]) and the one the GPU's field gives: a batch user gets
//!   the same route on both backends, cell for cell.
//! - A query that only **moves the start** (no cost changed since a search from scratch)
//!   expands ties too and returns the canonical route: a batch of queries to one goal
//!   (`amg plan --batch`) gets the routes the GPU gives. Where the new start lies on the
//!   last route this costs no expansion (every cell whose key from the new start is at
//!   most its cost had a key at most the old start's, and was expanded).
//! - A **repair** breaks ties by the search's own order: keys equal to the start's pop
//!   last in first out (a dive from where the change is towards the start), and it stops
//!   as soon as the start is consistent and no key below it is left. The route is read by
//!   the same rule, through the cells whose cost is exact (a neighbour whose g is not exact
//!   is above its true cost, so never a minimiser). Its cost is the optimum, exactly; which
//!   optimal route it is may depend on the session's history, so a live route may differ
//!   from a batch route of the same cost.
//!
//! A robot that moves along its route costs no repair either way: every cell of the route
//! holds its exact cost, and the frontier's keys from the new start are no lower than its
//! cost.
//!
//! # What a repair costs
//!
//! [`Planner::update_cells`] takes the cells whose cost changed (the fusion knows them);
//! at the next [`Planner::replan`] each one and its eight neighbours (a changed cell moves
//! the steps out of each, and without corner cutting the diagonals beside it) get their
//! `rhs` recomputed, then the withdrawals and the search run. A weight below the
//! heuristic's lowers the heuristic for the query (the costs to the goal stand; the queue is
//! keyed anew). A new goal or a change to more than [`RESTART_FRACTION`] of the grid starts
//! a new search instead, and so do the next queries after a repair that cost more than a
//! new search would (a pause that doubles each time, up to 64 queries).

use super::radix::RadixHeap;
use super::{Cell, MOVES, Planner, Route};
use crate::{Endpoint, Error, Result};

/// Above this fraction of the grid's cells changed at once, a new search is cheaper than
/// a repair (a repair visits each changed cell and its neighbours before searching).
pub const RESTART_FRACTION: f64 = 0.125;

const NO_VALUE: u64 = super::NO_UNITS;

/// The state of the last search, kept for the next query (see the module docs).
#[derive(Debug)]
pub(crate) struct DStar {
    /// Padded goal.
    goal: usize,
    /// Padded start of the last query.
    start: usize,
    /// The start's (row, column), for the heuristic.
    start_rc: (u64, u64),
    /// `1 / padded width`, to find a cell's row without an integer division.
    inv_pw: f64,
    /// The least half steps (straight, diagonal) the heuristic assumes; lower ones lower
    /// the heuristic.
    least: [u32; 2],
    /// Per padded cell: (g, rhs), together so that a visit reads one cache line.
    state: Vec<CellState>,
    /// The cells given a value since the last search from scratch (each once, or more
    /// where one was withdrawn to no value and given one again): what a new search clears.
    touched: Vec<u32>,
    /// The length at which `touched` is next rid of its repeats (see `DStar::compact`).
    touched_limit: usize,
    /// The cells left inconsistent (`g > rhs`, never the other way) when the last search
    /// stopped, and those a repair made so: the next search's queue.
    open: Vec<u32>,
    /// Cells whose cost changed since the last repair (padded), with the half steps they
    /// had when the search last saw them.
    pending: Vec<(u32, [u32; 2])>,
    /// Dedup marks for the cells a repair recomputes.
    mark_epoch: u32,
    mark: Vec<u32>,
    /// Whether the next query must search anew.
    restart: bool,
    /// Whether no repair ran since the last search from scratch: queries that only move
    /// the start then expand ties too and keep returning the canonical route.
    canonical: bool,
    /// Work (expansions) of the last search from scratch, against which a repair is judged.
    fresh_expanded: usize,
    /// Queries left to answer by a new search before a repair is tried again, and the
    /// length of that pause the next time a repair costs more than a new search.
    skip: u32,
    backoff: u32,
}

/// A cell's search state, `[g, rhs]`, each in units XOR [`NO_VALUE`]: plain words, so
/// that a new state vector is zeroed memory the allocator maps lazily, and zero reads as
/// no value.
type CellState = [u64; 2];

/// What a value is stored XOR'd with: no value is stored as zero.
const NO_BITS: u64 = NO_VALUE;

/// How far the list of touched cells may grow past twice its distinct length before its
/// repeats are removed.
const TOUCHED_SLACK: usize = 1 << 16;

/// What one query did: cells expanded (and, in a repair, cells whose cost to the goal was
/// withdrawn) and cells whose cost changed since the last one.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct RepairWork {
    pub(crate) expanded: usize,
    pub(crate) changed: usize,
    pub(crate) fresh: bool,
}

impl DStar {
    fn new(n: usize, pw: usize) -> Self {
        DStar {
            goal: usize::MAX,
            start: usize::MAX,
            start_rc: (0, 0),
            inv_pw: 1.0 / pw as f64,
            least: [0; 2],
            state: vec![[0; 2]; n],
            touched: Vec::new(),
            touched_limit: TOUCHED_SLACK,
            open: Vec::new(),
            pending: Vec::new(),
            mark_epoch: 0,
            mark: vec![0; n],
            restart: true,
            canonical: false,
            fresh_expanded: 0,
            skip: 0,
            backoff: 1,
        }
    }

    #[inline]
    fn g(&self, i: usize) -> u64 {
        self.state[i][0] ^ NO_BITS
    }

    #[inline]
    fn rhs(&self, i: usize) -> u64 {
        self.state[i][1] ^ NO_BITS
    }

    #[inline]
    fn set(&mut self, i: usize, k: usize, v: u64) {
        let c = &mut self.state[i];
        if *c == [0, 0] {
            self.touched.push(i as u32);
        }
        c[k] = v ^ NO_BITS;
    }

    /// Rids the list of touched cells of repeats and of cells back to no value, once it
    /// has grown to twice what it held the last time (a cell withdrawn to no value and
    /// given one again is listed again): sorting it then costs O(log) a listing, and the
    /// list stays within about twice the cells that hold a value.
    fn compact(&mut self) {
        if self.touched.len() <= self.touched_limit {
            return;
        }
        let state = &self.state;
        self.touched.retain(|&i| state[i as usize] != [0, 0]);
        self.touched.sort_unstable();
        self.touched.dedup();
        self.touched_limit = 2 * self.touched.len() + TOUCHED_SLACK;
    }

    #[inline]
    fn set_g(&mut self, i: usize, v: u64) {
        self.set(i, 0, v);
    }

    #[inline]
    fn set_rhs(&mut self, i: usize, v: u64) {
        self.set(i, 1, v);
    }

    /// A padded cell's (row, column), exactly: `(i + ½)/pw` is at least `½/pw` from an
    /// integer, far beyond the product's rounding for any grid that fits in memory.
    #[inline]
    fn row_col(&self, pw: usize, i: usize) -> (u64, u64) {
        let r = ((i as f64 + 0.5) * self.inv_pw) as usize;
        (r as u64, (i - r * pw) as u64)
    }

    /// The search's key of padded cell `i`: its rhs (never above its g) plus the
    /// heuristic from the start.
    #[inline]
    fn key(&self, pw: usize, i: usize) -> u64 {
        let (r, c) = self.row_col(pw, i);
        self.rhs(i) + self.h(r, c)
    }

    /// The heuristic of the cell at row `r`, column `c` (padded): the octile distance to
    /// the start in the least steps.
    #[inline]
    fn h(&self, r: u64, c: u64) -> u64 {
        Planner::octile(
            self.least,
            r.abs_diff(self.start_rc.0),
            c.abs_diff(self.start_rc.1),
        )
    }

    /// Moves the start (the heuristic's origin) to padded `s`.
    fn set_start(&mut self, pw: usize, s: usize) {
        self.start = s;
        self.start_rc = self.row_col(pw, s);
    }

    /// Starts a new search for `goal` from `start`.
    fn begin(&mut self, p: &Planner, start: usize, goal: usize) {
        for &i in &self.touched {
            self.state[i as usize] = [0, 0];
        }
        self.touched.clear();
        self.touched_limit = TOUCHED_SLACK;
        self.open.clear();
        self.pending.clear();
        self.goal = goal;
        self.set_start(p.pw, start);
        self.least = p.least;
        self.restart = false;
        self.set_rhs(goal, 0);
        self.open.push(goal as u32);
    }

    /// Takes a least weight below the heuristic's into the heuristic. The g-values are
    /// costs to the goal and do not depend on it; the keys do, and the queue is keyed
    /// anew at each query, from an open list that holds every cell with a finite rhs not
    /// yet consistent, so a smaller (still consistent) heuristic only lets the search
    /// expand cells it left for later, before it stops.
    fn lower_heuristic(&mut self, p: &Planner) {
        self.least = super::least_of(self.least, p.least);
    }

    /// `min_j step(i, j) + g(j)`.
    fn best_rhs(&self, p: &Planner, i: usize) -> u64 {
        let mut best = NO_VALUE;
        p.for_each_step(i, |j, step, _| {
            let v = step.saturating_add(self.g(j));
            if v < best {
                best = v;
            }
        });
        best
    }

    /// Marks padded cell `u` for this repair; false where it was marked already.
    #[inline]
    fn mark(&mut self, u: usize) -> bool {
        if self.mark[u] == self.mark_epoch {
            return false;
        }
        self.mark[u] = self.mark_epoch;
        true
    }

    fn new_marks(&mut self) {
        self.mark_epoch = self.mark_epoch.wrapping_add(1);
        if self.mark_epoch == 0 {
            self.mark.iter_mut().for_each(|m| *m = 0);
            self.mark_epoch = 1;
        }
    }

    /// Takes the changed cells into the search, leaving every rhs the one-step lookahead
    /// of the g-values (`rhs(i) = min_j step(i, j) + g(j)`) and no cell with `g < rhs`:
    ///
    /// 1. A changed cell's own steps all changed, so its rhs is recomputed; a neighbour's
    ///    changed in one step only, so it is updated in O(1) (a cheaper step can only
    ///    lower its rhs; a dearer one matters only where it was the best), unless a cell
    ///    turned blocked or passable, which also moves the diagonals beside it (corner
    ///    cutting): then its neighbours are recomputed too.
    /// 2. A cell whose rhs rose above its g has lost the route its g was the cost of: its
    ///    g is withdrawn (set infinite), and the cells whose rhs went through it are
    ///    recomputed, and withdrawn in turn where theirs rose (Ramalingam & Reps' first
    ///    phase, done at once rather than interleaved in key order as D* Lite does).
    ///
    /// Every cell left with `g > rhs` joins the open list. Returns (cells that had
    /// changed, cells withdrawn).
    fn apply_changes(&mut self, p: &Planner) -> (usize, usize) {
        let mut pending = std::mem::take(&mut self.pending);
        self.new_marks();
        let pw = p.pw as isize;
        let step = |x: usize, (dr, dc): (isize, isize)| (x as isize + dr * pw + dc) as usize;
        // The cells whose rhs is recomputed whole, marked once each.
        let mut whole: Vec<usize> = Vec::with_capacity(pending.len());
        // The cells whose rhs moved, to be checked against their g.
        let mut moved: Vec<usize> = Vec::with_capacity(pending.len());
        for &(x, old) in &pending {
            let x = x as usize;
            let flip = (old != super::BLOCKED_HALVES) != p.passable(x);
            // A cell whose rhs is infinite has no neighbour with a cost to the goal that
            // it may step to (every rhs is the one-step lookahead of the g-values), and a
            // change of its weight alone keeps it so; a change of passability changes which
            // steps are allowed, and recomputes the cells around it.
            if (flip || self.rhs(x) != NO_VALUE) && self.mark(x) {
                whole.push(x);
            }
            if flip {
                for m in MOVES {
                    let u = step(x, m);
                    if self.mark(u) {
                        whole.push(u);
                    }
                }
            }
        }
        for &(x, old) in &pending {
            let x = x as usize;
            let gx = self.g(x);
            if gx == NO_VALUE || !p.passable(x) {
                // No step into x is anyone's best while x has no cost to the goal; a cell
                // blocked now has its neighbours recomputed whole.
                continue;
            }
            // The step u → x costs what x → u does (passability, so the corner rule, is
            // unchanged here).
            p.for_each_move(x, |k, u, new_step, _| {
                if self.mark[u] == self.mark_epoch || u == self.goal {
                    return;
                }
                let half = usize::from(k >= 4);
                let old_step = u64::from(p.halves[u][half]) + u64::from(old[half]);
                let ru = self.rhs(u);
                if new_step < old_step {
                    let v = new_step + gx;
                    if v < ru {
                        self.set_rhs(u, v);
                        moved.push(u);
                    }
                } else if ru == old_step + gx && self.mark(u) {
                    whole.push(u);
                }
            });
        }
        for &u in &whole {
            if u == self.goal || !p.on_grid(u) {
                // The blocked border has no steps of its own (and no cells beyond it).
                continue;
            }
            let r = self.best_rhs(p, u);
            if r != self.rhs(u) {
                self.set_rhs(u, r);
                moved.push(u);
            }
        }
        // Withdraw the g of every cell whose rhs rose above it, and of those that depended
        // on it.
        let mut withdrawn = 0;
        let goal = self.goal;
        let mut stack: Vec<usize> = moved
            .iter()
            .copied()
            .filter(|&u| self.rhs(u) > self.g(u))
            .collect();
        while let Some(u) = stack.pop() {
            let gu = self.g(u);
            if self.rhs(u) <= gu {
                continue;
            }
            withdrawn += 1;
            self.set_g(u, NO_VALUE);
            moved.push(u);
            let mut via: [(usize, u64); 8] = [(0, 0); 8];
            let mut n = 0;
            p.for_each_step(u, |v, step, _| {
                via[n] = (v, step);
                n += 1;
            });
            for &(v, step) in &via[..n] {
                if v != goal && self.rhs(v) == step.saturating_add(gu) {
                    let r = self.best_rhs(p, v);
                    self.set_rhs(v, r);
                    moved.push(v);
                    if r > self.g(v) {
                        stack.push(v);
                    }
                }
            }
        }
        for u in moved {
            if self.g(u) > self.rhs(u) {
                self.open.push(u as u32);
            }
        }
        let n = pending.len();
        // Keep the allocation for the next batch of changes.
        pending.clear();
        self.pending = pending;
        (n, withdrawn)
    }

    /// The search: A* backwards from the goal, resumed from the open list. Every
    /// inconsistency left is `g > rhs` (the repair withdrew the rest), so every expansion
    /// lowers g to rhs and the keys pop in order (the heuristic is consistent, the keys
    /// integers): the radix heap that `Planner::route` uses. With `ties` (a search from
    /// scratch) it stops once the least key passes the start's rhs, so every cell on an
    /// optimal route was expanded and the canonical route can be read; without (a repair),
    /// once the start is consistent and no key below its rhs is left, keys equal to it
    /// popping last in first out. What is left goes back to the open list.
    fn search(&mut self, p: &Planner, ties: bool) -> usize {
        let pw = p.pw;
        let (s, goal) = (self.start, self.goal);
        let mut heap = RadixHeap::new();
        let open = std::mem::take(&mut self.open);
        for &u in &open {
            let u = u as usize;
            if self.g(u) > self.rhs(u) {
                heap.push(self.key(pw, u), u as u32);
            }
        }
        let mut expanded = 0;
        while let Some((k1, u)) = heap.pop() {
            let u = u as usize;
            let ru = self.rhs(u);
            if self.g(u) == ru {
                // Expanded already.
                continue;
            }
            let rs = self.rhs(s);
            if k1 > rs || (!ties && k1 == rs && self.g(s) == rs) {
                heap.push(k1, u as u32);
                break;
            }
            expanded += 1;
            self.set_g(u, ru);
            // The neighbours' heuristics from u's row and column (the key is rhs + h).
            let (r, c) = self.row_col(pw, u);
            p.for_each_move(u, |k, v, step, _| {
                if v == goal {
                    return;
                }
                let nv = step + ru;
                if nv < self.rhs(v) {
                    self.set_rhs(v, nv);
                    let (dr, dc) = MOVES[k];
                    let h = self.h(
                        r.wrapping_add_signed(dr as i64),
                        c.wrapping_add_signed(dc as i64),
                    );
                    heap.push(nv + h, v as u32);
                }
            });
        }
        // The queue's cells, once each, are the next search's open list; its order does
        // not matter (the next search keys them anew), so the buckets are read as they are.
        let mut open = open;
        open.clear();
        self.new_marks();
        for v in heap.into_values() {
            let v = v as usize;
            if self.g(v) > self.rhs(v) && self.mark(v) {
                open.push(v as u32);
            }
        }
        self.open = open;
        expanded
    }
}

impl Planner {
    /// Takes the traversal weights of `cells` (row-major indices into the grid) from
    /// `costs` again: the cells whose cost changed. The next [`Planner::replan`] repairs
    /// its search from them; [`Planner::route`] and [`Planner::field`] use the new weights
    /// at once.
    pub fn update_cells(
        &mut self,
        costs: &crate::costmap::CostMap,
        params: super::PlanParams,
        cells: &[u32],
    ) {
        // The rule at the planner's own unit, so that old and new halves compare.
        let rule = super::StepUnits::with_unit(self.spec.resolution(), params, self.unit);
        let w = self.spec.width();
        let mut least = self.least;
        let mut changed = Vec::with_capacity(cells.len());
        for &i in cells {
            let (r, c) = (i as usize / w, i as usize % w);
            let k = rule.halves[costs.get(r, c) as usize];
            let pi = (r + 1) * self.pw + c + 1;
            let old = self.halves[pi];
            if old != k {
                self.halves[pi] = k;
                least = super::least_of(least, k);
                changed.push((pi as u32, old));
            }
        }
        self.least = least;
        self.note_changes(&changed);
    }

    /// Records padded cells whose cost changed, with their old half steps, for the
    /// incremental search.
    fn note_changes(&mut self, changed: &[(u32, [u32; 2])]) {
        let limit = (RESTART_FRACTION * self.halves.len() as f64) as usize;
        let Some(d) = self.dstar.as_mut() else {
            return;
        };
        if d.restart {
            return;
        }
        if d.pending.len() + changed.len() > limit {
            d.restart = true;
            d.pending.clear();
            return;
        }
        // A weight below the heuristic's lowers the heuristic at the next query (see
        // `DStar::lower_heuristic`), not the costs to the goal found so far.
        d.pending.extend_from_slice(changed);
    }

    /// The least-cost route from `start` to `goal`, repairing the last search where the
    /// goal is the same (see the module docs). Its cost equals [`Planner::route_from_goal`]'s
    /// exactly (the same units); a search from scratch returns its route too, cell for
    /// cell, and a repair any route of that cost.
    ///
    /// # Example
    ///
    /// ```
    /// use amg_engine::GridSpec;
    /// use amg_engine::costmap::{CostMap, LETHAL};
    /// use amg_engine::plan::{PlanParams, Planner};
    ///
    /// let spec = GridSpec::new(6, 4, 1.0, [0.0, 0.0]).unwrap();
    /// let params = PlanParams::default();
    /// let mut planner = Planner::new(&CostMap::new(spec, vec![0; 24]).unwrap(), params).unwrap();
    /// let first = planner.replan((0, 0), (0, 5)).unwrap();
    /// assert_eq!(first.work.changed, None); // a search from scratch
    /// // A wall down column 3 but for the bottom row: the cells that changed go in.
    /// let mut costs = vec![0u8; 24];
    /// let wall = [3u32, 9, 15];
    /// for i in wall {
    ///     costs[i as usize] = LETHAL;
    /// }
    /// let map = CostMap::new(spec, costs).unwrap();
    /// planner.update_cells(&map, params, &wall);
    /// let repaired = planner.replan((0, 0), (0, 5)).unwrap();
    /// assert_eq!(repaired.work.changed, Some(3));
    /// assert!(repaired.cells.contains(&(3, 3)));
    /// // The same cost as Dijkstra from the goal on the new map, from scratch, to the unit.
    /// let fresh = Planner::new(&map, params).unwrap().route_from_goal((0, 0), (0, 5)).unwrap();
    /// assert_eq!(repaired.units, fresh.units);
    /// ```
    pub fn replan(&mut self, start: Cell, goal: Cell) -> Result<Route> {
        self.check_cell(start, Endpoint::Start)?;
        self.check_cell(goal, Endpoint::Goal)?;
        let (s, g) = (self.pad(start), self.pad(goal));
        let mut d = match self.dstar.take() {
            Some(d) => d,
            None => {
                // The search's state: g and rhs (16 bytes) and a mark (4) a cell.
                let n = self.halves.len();
                crate::memory::check(
                    format!(
                        "the incremental planner's search on a {} grid",
                        crate::memory::dims(&self.spec)
                    ),
                    n as u128 * 20,
                )?;
                Box::new(DStar::new(n, self.pw))
            }
        };
        let mut work = RepairWork::default();
        // A repair that cost more than a new search (the changes lay across the routes
        // from the robot) makes the next queries with changes search anew, for a pause
        // that doubles each time a repair does not pay and resets when one does.
        let skip = !d.pending.is_empty() && d.skip > 0;
        if d.restart || d.goal != g || skip {
            d.skip = d.skip.saturating_sub(1);
            d.begin(self, s, g);
            work.fresh = true;
            work.expanded = d.search(self, true);
            d.fresh_expanded = work.expanded;
            d.canonical = true;
        } else {
            if d.start != s {
                d.set_start(self.pw, s);
            }
            d.lower_heuristic(self);
            let (changed, withdrawn) = d.apply_changes(self);
            work.changed = changed;
            d.canonical &= changed == 0;
            work.expanded = withdrawn + d.search(self, d.canonical);
            // A withdrawn cell costs about what an expansion does, and is expanded again;
            // a changed cell, the recomputation of its rhs.
            if changed > 0 {
                if work.expanded + withdrawn + changed > d.fresh_expanded {
                    d.skip = d.backoff;
                    d.backoff = (d.backoff * 2).min(64);
                } else {
                    d.backoff = 1;
                }
            }
        }
        let result = self.descend(s, g, |i| d.g(i), work);
        d.compact();
        self.dstar = Some(d);
        result.ok_or_else(|| super::unreachable(start, goal))?
    }

    /// The from-scratch route the incremental search must equal: Dijkstra from `goal`
    /// over every cell, then the route read from `start` by the same rule as
    /// [`Planner::replan`]'s.
    pub fn route_from_goal(&self, start: Cell, goal: Cell) -> Result<Route> {
        self.check_cell(start, Endpoint::Start)?;
        self.check_cell(goal, Endpoint::Goal)?;
        let field = self.field(goal)?;
        let work = RepairWork {
            expanded: field.expanded,
            changed: 0,
            fresh: true,
        };
        let (s, g) = (self.pad(start), self.pad(goal));
        self.descend(s, g, |i| field.padded[i], work)
            .ok_or_else(|| super::unreachable(start, goal))?
    }

    /// The route down a cost-to-goal `value` from padded `s`: at each cell the first
    /// neighbour in move order minimising `step + value`; its cost is that minimum at `s`.
    /// `None` when the goal cannot be reached.
    fn descend(
        &self,
        s: usize,
        g: usize,
        value: impl Fn(usize) -> u64,
        work: RepairWork,
    ) -> Option<Result<Route>> {
        let best = |i: usize| {
            let mut best = (NO_VALUE, usize::MAX, 0.0);
            self.for_each_step(i, |j, step, d| {
                let v = step.saturating_add(value(j));
                if v < best.0 {
                    best = (v, j, d);
                }
            });
            best
        };
        let units = if s == g { 0 } else { best(s).0 };
        if units == NO_VALUE {
            return None;
        }
        let mut cells = vec![self.unpad(s)];
        let mut length = 0.0;
        let mut i = s;
        let mut budget = self.halves.len();
        while i != g {
            let (v, j, d) = best(i);
            budget -= 1;
            if v == NO_VALUE || budget == 0 {
                return Some(Err(Error::Numerical(format!(
                    "the route from {:?} lost its way at cell {:?}",
                    self.unpad(s),
                    self.unpad(i)
                ))));
            }
            length += d;
            cells.push(self.unpad(j));
            i = j;
        }
        Some(Ok(Route {
            cells,
            units,
            cost: self.to_cost(units),
            length: length * self.spec.resolution(),
            work: super::PlanWork {
                expanded: Some(work.expanded),
                changed: (!work.fresh).then_some(work.changed),
                ..Default::default()
            },
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn touched_cells_are_listed_once_after_compaction_and_cleared_by_a_new_search() {
        let (n, pw) = (1000, 40);
        let mut d = DStar::new(n, pw);
        // Cells 0..100 given a value, withdrawn to none and given one again, over and over:
        // each comes back listed; cells 0..50 end with a value, 50..100 with none.
        let rounds = TOUCHED_SLACK / 100 + 2;
        for round in 0..rounds {
            for i in 0..100 {
                d.set_rhs(i, 1 + i as u64);
                d.set_g(i, 2);
                if round + 1 < rounds || i >= 50 {
                    d.set_rhs(i, NO_VALUE);
                    d.set_g(i, NO_VALUE);
                }
            }
        }
        assert_eq!(d.touched.len(), 100 * rounds);
        d.compact();
        assert_eq!(d.touched, (0..50).collect::<Vec<u32>>());
        assert_eq!(d.touched_limit, 100 + TOUCHED_SLACK);
        assert_eq!(
            (d.g(7), d.rhs(7), d.g(70), d.rhs(70)),
            (2, 8, NO_VALUE, NO_VALUE)
        );
        // Below the limit nothing is done.
        d.set_rhs(500, 3);
        d.set_rhs(500, NO_VALUE);
        d.set_rhs(500, 4);
        d.compact();
        assert_eq!(d.touched.len(), 52);
        // A new search clears every listed cell: the state is all zeros again.
        let spec = crate::GridSpec::new(pw - 2, n / pw - 2, 1.0, [0.0, 0.0]).unwrap();
        let costs = crate::costmap::CostMap::new(spec, vec![0; spec.cells()]).unwrap();
        let p = Planner::new(&costs, super::super::PlanParams::default()).unwrap();
        d.begin(&p, pw + 1, 2 * pw + 2);
        assert_eq!(d.touched, vec![2 * pw as u32 + 2]);
        let nonzero: Vec<usize> = (0..n).filter(|&i| d.state[i] != [0, 0]).collect();
        assert_eq!(nonzero, vec![2 * pw + 2]);
        assert_eq!(d.rhs(2 * pw + 2), 0);
    }
}
