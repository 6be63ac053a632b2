//! Replanning that costs what changed: D* Lite (Koenig & Likhachev, AAAI 2002, the
//! optimised version of its Figure 4) behind [`Planner::replan`].
//!
//! # Why D* Lite
//!
//! The alternatives were (a) keeping the goal's whole distance field and repairing it with
//! raise and lower waves from the changed cells, and (b) LPA* / D* Lite. (a) needs the
//! field over the whole map first — a full Dijkstra, 16.7 M cells at 4096², several times
//! the A* that answers the first query today — and its waves repair every cell behind a
//! change, also those no route from the robot goes near. D* Lite searches from the goal
//! towards the robot with a heuristic, so its first search is the A* of the same query run
//! backwards (no slower), and a repair re-expands only the changed cells whose keys are
//! below the robot's: changes far behind the robot or the goal cost one key computation.
//! Searching from the goal makes the robot's own moves free: a new start only adds the
//! heuristic's shift to `k_m`, and the g-values stay valid.
//!
//! # Exactness
//!
//! g-values are costs to the goal, summed from the goal outwards with the step rule of
//! [`super::step_cost`] (symmetric: a step costs the same both ways, bit for bit). Every
//! cell left consistent holds the fixed point of `g(i) = min_j fl(step(i, j) + g(j))`,
//! `g(goal) = 0`, which is unique and is what Dijkstra from the goal computes
//! ([`Planner::route_from_goal`]), so a route's cost equals Dijkstra's from scratch on the
//! same cost map bit for bit, and against Dijkstra from the start to rounding (the same
//! steps summed in the other order). The heuristic is the octile distance times the least
//! traversal weight times `1 − HEURISTIC_SLACK`: consistent with room to spare for the
//! rounding of the keys. The route is read by one rule for both: from the start, step to
//! the first neighbour in the planner's move order minimising `step + g`, so where the optimum
//! is unique the route is the same cell for cell.
//!
//! # What a repair costs
//!
//! [`Planner::update_cells`] takes the cells whose cost changed (the fusion knows them);
//! at the next [`Planner::replan`] each one and its eight neighbours (a changed cell moves
//! the steps out of each, and without corner cutting the diagonals beside it) get their
//! `rhs` recomputed and enter the queue if inconsistent. A new goal, a weight below the
//! heuristic's, or a change to more than [`RESTART_FRACTION`] of the grid starts a new
//! search instead.

use super::radix::RadixHeap;
use super::{Cell, MOVES, Planner, Route};
use crate::{Endpoint, Error, Result};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// What the heuristic gives up so that rounding in the keys (`fl(g + h + k_m)`, relative
/// error ~1e-16 of values below ~1e7) never makes it inconsistent: a step of the least
/// weight keeps `1e-6` of its cost as slack, many orders above that rounding.
const HEURISTIC_SLACK: f64 = 1e-6;

/// Above this fraction of the grid's cells changed at once, a new search is cheaper than
/// a repair (a repair visits each changed cell and its neighbours before searching).
pub const RESTART_FRACTION: f64 = 0.125;

const NO_VALUE: f64 = f64::INFINITY;

/// A queue entry: (k1, k2) as bit patterns of non-negative f64s (ordered as the values),
/// then the padded cell.
type Entry = Reverse<(u64, u64, u32)>;

/// The state of the last search, kept for the next query (see the module docs).
#[derive(Debug)]
pub(crate) struct DStar {
    /// Padded goal.
    goal: usize,
    /// Padded start of the last query (D* Lite's `s_last`).
    start: usize,
    /// `k_m`: the heuristic's shift accumulated over the start's moves.
    km: f64,
    /// The heuristic's cost per cell of octile distance.
    hscale: f64,
    /// The least weight the heuristic assumes; a lower one restarts the search.
    least: f64,
    /// The search's epoch: a cell's g and rhs are its own only where its stamp is it, so a
    /// new search clears nothing.
    epoch: u32,
    /// Per padded cell: (stamp, g, rhs), together so that a visit reads one cache line.
    state: Vec<CellState>,
    heap: BinaryHeap<Entry>,
    /// Cells whose weight changed since the last repair (padded), with the weight they
    /// had when the search last saw them.
    pending: Vec<(u32, f64)>,
    /// Dedup marks for the cells a repair recomputes.
    mark_epoch: u32,
    mark: Vec<u32>,
    /// Whether the next query must search anew.
    restart: bool,
    /// Expansions of the last search from scratch, against which a repair is judged.
    fresh_expanded: usize,
    /// Queries left to answer by a new search before a repair is tried again, and the
    /// length of that pause the next time a repair costs more than a new search.
    skip: u32,
    backoff: u32,
}

/// A cell's search state, `[stamp, g bits, rhs bits]`: its values are valid only where
/// the stamp is the search's epoch. Plain words, so that a new state vector is zeroed
/// memory the allocator maps lazily (stamp 0 is never an epoch).
type CellState = [u64; 3];

/// What one query did: cells expanded and cells whose cost changed since the last one.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct RepairWork {
    pub(crate) expanded: usize,
    pub(crate) changed: usize,
    pub(crate) fresh: bool,
}

impl DStar {
    fn new(n: usize) -> Self {
        DStar {
            goal: usize::MAX,
            start: usize::MAX,
            km: 0.0,
            hscale: 0.0,
            least: 0.0,
            epoch: 0,
            state: vec![[0; 3]; n],
            heap: BinaryHeap::new(),
            pending: Vec::new(),
            mark_epoch: 0,
            mark: vec![0; n],
            restart: true,
            fresh_expanded: 0,
            skip: 0,
            backoff: 1,
        }
    }

    #[inline]
    fn g(&self, i: usize) -> f64 {
        let c = &self.state[i];
        if c[0] == u64::from(self.epoch) {
            f64::from_bits(c[1])
        } else {
            NO_VALUE
        }
    }

    #[inline]
    fn rhs(&self, i: usize) -> f64 {
        let c = &self.state[i];
        if c[0] == u64::from(self.epoch) {
            f64::from_bits(c[2])
        } else {
            NO_VALUE
        }
    }

    #[inline]
    fn touch(&mut self, i: usize) {
        let epoch = u64::from(self.epoch);
        let c = &mut self.state[i];
        if c[0] != epoch {
            *c = [epoch, NO_VALUE.to_bits(), NO_VALUE.to_bits()];
        }
    }

    #[inline]
    fn set_g(&mut self, i: usize, v: f64) {
        self.touch(i);
        self.state[i][1] = v.to_bits();
    }

    #[inline]
    fn set_rhs(&mut self, i: usize, v: f64) {
        self.touch(i);
        self.state[i][2] = v.to_bits();
    }

    /// The heuristic from the current start to padded cell `i`.
    #[inline]
    fn h(&self, pw: usize, i: usize) -> f64 {
        octile(pw, self.start, i) * self.hscale
    }

    #[inline]
    fn key(&self, pw: usize, i: usize) -> (u64, u64) {
        let m = self.g(i).min(self.rhs(i));
        ((m + self.h(pw, i) + self.km).to_bits(), m.to_bits())
    }

    #[inline]
    fn update_vertex(&mut self, pw: usize, i: usize) {
        if self.g(i) != self.rhs(i) {
            let (k1, k2) = self.key(pw, i);
            self.heap.push(Reverse((k1, k2, i as u32)));
        }
    }

    /// Starts a new search for `goal` from `start`.
    fn begin(&mut self, p: &Planner, start: usize, goal: usize) {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.state.iter_mut().for_each(|s| s[0] = 0);
            self.epoch = 1;
        }
        self.heap.clear();
        self.pending.clear();
        self.goal = goal;
        self.start = start;
        self.km = 0.0;
        self.least = p.min_weight;
        self.hscale = p.min_weight * p.spec.resolution() * (1.0 - HEURISTIC_SLACK);
        if !self.hscale.is_finite() {
            self.hscale = 0.0;
        }
        self.restart = false;
        self.set_rhs(goal, 0.0);
        self.update_vertex(p.pw, goal);
    }

    /// `min_j step(i, j) + g(j)`.
    fn best_rhs(&self, p: &Planner, i: usize) -> f64 {
        let mut best = NO_VALUE;
        p.for_each_step(i, |j, step, _| {
            let v = step + self.g(j);
            if v < best {
                best = v;
            }
        });
        best
    }

    /// Takes the changed cells into the search. A changed cell's own steps all changed,
    /// so its rhs is recomputed; a neighbour's changed in one step only, so it is updated
    /// in O(1) (a cheaper step can only lower its rhs; a dearer one matters only where it
    /// was the best), unless a cell turned blocked or passable, which also moves the
    /// diagonals beside it (corner cutting): then its neighbours are recomputed too.
    /// Returns how many cells had changed.
    fn apply_changes(&mut self, p: &Planner) -> usize {
        let mut pending = std::mem::take(&mut self.pending);
        self.mark_epoch = self.mark_epoch.wrapping_add(1);
        if self.mark_epoch == 0 {
            self.mark.iter_mut().for_each(|m| *m = 0);
            self.mark_epoch = 1;
        }
        let pw = p.pw as isize;
        let step = |x: usize, (dr, dc): (isize, isize)| (x as isize + dr * pw + dc) as usize;
        // The cells whose rhs is recomputed whole, marked once each.
        let mut whole: Vec<usize> = Vec::with_capacity(pending.len());
        let mark = |d: &mut DStar, u: usize, whole: &mut Vec<usize>| {
            if d.mark[u] != d.mark_epoch {
                d.mark[u] = d.mark_epoch;
                whole.push(u);
            }
        };
        for &(x, old) in &pending {
            let x = x as usize;
            mark(self, x, &mut whole);
            if old.is_finite() != p.weights[x].is_finite() {
                for m in MOVES {
                    mark(self, step(x, m), &mut whole);
                }
            }
        }
        let res = p.spec.resolution();
        for &(x, old) in &pending {
            let x = x as usize;
            let (wx, gx) = (p.weights[x], self.g(x));
            if !gx.is_finite() || !wx.is_finite() {
                // No step into x is anyone's best while x has no cost to the goal; a cell
                // blocked now has its neighbours recomputed whole.
                continue;
            }
            for (dr, dc) in MOVES {
                let u = step(x, (dr, dc));
                if self.mark[u] == self.mark_epoch || u == self.goal {
                    continue;
                }
                // The step u → x is the step x → u (passability, so the corner rule, is
                // unchanged here).
                let wu = p.weights[u];
                let Some(d) = p.step_length(x, dr, dc) else {
                    continue;
                };
                let (new_step, old_step) = (
                    super::step_cost(d, res, wu, wx),
                    super::step_cost(d, res, wu, old),
                );
                let ru = self.rhs(u);
                if new_step < old_step {
                    let v = new_step + gx;
                    if v < ru {
                        self.set_rhs(u, v);
                        self.update_vertex(p.pw, u);
                    }
                } else if ru == old_step + gx {
                    mark(self, u, &mut whole);
                }
            }
        }
        for u in whole {
            if u == self.goal || !p.on_grid(u) {
                // The blocked border has no steps of its own (and no cells beyond it).
                continue;
            }
            let r = self.best_rhs(p, u);
            if r != self.rhs(u) {
                self.set_rhs(u, r);
                self.update_vertex(p.pw, u);
            }
        }
        let n = pending.len();
        // Keep the allocation for the next batch of changes.
        pending.clear();
        self.pending = pending;
        n
    }

    /// The first ComputeShortestPath of a new search: every cell is reached from above
    /// (g infinite, so only the lowering branch runs), which is A* backwards from the
    /// goal, and its keys are monotone (the heuristic is consistent), so it runs on the
    /// radix heap that `Planner::route` uses. It stops once the start is consistent and the
    /// least k1 reaches the start's: every cell on an optimal route, and every neighbour
    /// tying with one, has a k1 strictly below the start's (the heuristic's slack), so it
    /// was expanded. What is left in the queue goes to the binary heap for the repairs.
    fn compute_fresh(&mut self, p: &Planner) -> usize {
        let pw = p.pw;
        let (s, goal) = (self.start, self.goal);
        let mut heap = RadixHeap::new();
        for Reverse((k1, _, u)) in self.heap.drain() {
            heap.push_clamped(k1, u);
        }
        let mut expanded = 0;
        while let Some((k1, u)) = heap.pop() {
            let u = u as usize;
            let ru = self.rhs(u);
            if self.g(u) == ru {
                // Expanded already.
                continue;
            }
            if k1 >= self.key(pw, s).0 && self.rhs(s) <= self.g(s) {
                self.update_vertex(pw, u);
                break;
            }
            expanded += 1;
            self.set_g(u, ru);
            p.for_each_step(u, |v, step, _| {
                if v != goal {
                    let nv = step + ru;
                    if nv < self.rhs(v) {
                        self.set_rhs(v, nv);
                        heap.push_clamped(self.key(pw, v).0, v as u32);
                    }
                }
            });
        }
        while let Some((_, v)) = heap.pop() {
            self.update_vertex(pw, v as usize);
        }
        expanded
    }

    /// D* Lite's ComputeShortestPath; returns the cells expanded.
    fn compute(&mut self, p: &Planner) -> usize {
        let pw = p.pw;
        let s = self.start;
        let mut expanded = 0;
        while let Some(&Reverse((k1, k2, u))) = self.heap.peek() {
            if (k1, k2) >= self.key(pw, s) && self.rhs(s) <= self.g(s) {
                break;
            }
            self.heap.pop();
            let u = u as usize;
            let (gu, ru) = (self.g(u), self.rhs(u));
            if gu == ru {
                // A stale entry of a cell made consistent since.
                continue;
            }
            let knew = self.key(pw, u);
            if (k1, k2) < knew {
                self.heap.push(Reverse((knew.0, knew.1, u as u32)));
                continue;
            }
            expanded += 1;
            if gu > ru {
                self.set_g(u, ru);
                let goal = self.goal;
                p.for_each_step(u, |v, step, _| {
                    if v != goal {
                        let nv = step + ru;
                        if nv < self.rhs(v) {
                            self.set_rhs(v, nv);
                            self.update_vertex(pw, v);
                        }
                    }
                });
            } else {
                self.set_g(u, NO_VALUE);
                let goal = self.goal;
                let mut via: [(usize, f64); 8] = [(0, 0.0); 8];
                let mut n = 0;
                p.for_each_step(u, |v, step, _| {
                    via[n] = (v, step);
                    n += 1;
                });
                for &(v, step) in &via[..n] {
                    if v != goal && self.rhs(v) == step + gu {
                        let r = self.best_rhs(p, v);
                        if r != self.rhs(v) {
                            self.set_rhs(v, r);
                            self.update_vertex(pw, v);
                        }
                    }
                }
                if u != goal {
                    let r = self.best_rhs(p, u);
                    self.set_rhs(u, r);
                }
                self.update_vertex(pw, u);
            }
        }
        expanded
    }
}

/// The octile distance between padded cells, in cells.
#[inline]
fn octile(pw: usize, a: usize, b: usize) -> f64 {
    let dr = (a / pw).abs_diff(b / pw) as f64;
    let dc = (a % pw).abs_diff(b % pw) as f64;
    dr.max(dc) + (std::f64::consts::SQRT_2 - 1.0) * dr.min(dc)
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
        let w = self.spec.width();
        let mut least = f64::INFINITY;
        let mut changed = Vec::with_capacity(cells.len());
        for &i in cells {
            let (r, c) = (i as usize / w, i as usize % w);
            let k = params.weight(costs.get(r, c)).unwrap_or(f64::INFINITY);
            let pi = (r + 1) * self.pw + c + 1;
            let old = self.weights[pi];
            if old != k {
                self.weights[pi] = k;
                least = least.min(k);
                changed.push((pi as u32, old));
            }
        }
        self.min_weight = self.min_weight.min(least);
        self.note_changes(&changed, least);
    }

    /// Records padded cells whose weight changed, with their old weights (the least new
    /// weight `least`), for the incremental search.
    fn note_changes(&mut self, changed: &[(u32, f64)], least: f64) {
        let limit = (RESTART_FRACTION * self.weights.len() as f64) as usize;
        let Some(d) = self.dstar.as_mut() else {
            return;
        };
        if d.restart {
            return;
        }
        if least < d.least || d.pending.len() + changed.len() > limit {
            d.restart = true;
            d.pending.clear();
            return;
        }
        d.pending.extend_from_slice(changed);
    }

    /// The least-cost route from `start` to `goal`, repairing the last search where the
    /// goal is the same (see the module docs): equal to [`Planner::route_from_goal`], cost
    /// and cells, bit for bit.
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
    /// // The same as Dijkstra from the goal on the new map, from scratch.
    /// let fresh = Planner::new(&map, params).unwrap().route_from_goal((0, 0), (0, 5)).unwrap();
    /// assert_eq!((repaired.cost, &repaired.cells), (fresh.cost, &fresh.cells));
    /// ```
    pub fn replan(&mut self, start: Cell, goal: Cell) -> Result<Route> {
        self.check_cell(start, Endpoint::Start)?;
        self.check_cell(goal, Endpoint::Goal)?;
        let (s, g) = (self.pad(start), self.pad(goal));
        let mut d = match self.dstar.take() {
            Some(d) => d,
            None => {
                // The search's state: g, rhs and a stamp (24 bytes) and a mark (4) a cell.
                let n = self.weights.len();
                crate::memory::check(
                    format!(
                        "the incremental planner's search on a {}×{} grid",
                        self.spec.width(),
                        self.spec.height()
                    ),
                    n as u128 * 28,
                )?;
                Box::new(DStar::new(n))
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
            work.expanded = d.compute_fresh(self);
            d.fresh_expanded = work.expanded;
        } else {
            if d.start != s {
                d.km += octile(self.pw, d.start, s) * d.hscale;
                d.start = s;
            }
            work.changed = d.apply_changes(self);
            work.expanded = d.compute(self);
            // A repair's expansion costs about twice a new search's (the binary heap, the
            // raise branch's recomputations), and it also visited the changed cells.
            if work.changed > 0 {
                if 2 * work.expanded + work.changed > d.fresh_expanded {
                    d.skip = d.backoff;
                    d.backoff = (d.backoff * 2).min(64);
                } else {
                    d.backoff = 1;
                }
            }
        }
        let result = self.descend(s, g, |i| d.g(i), work);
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
        value: impl Fn(usize) -> f64,
        work: RepairWork,
    ) -> Option<Result<Route>> {
        let best = |i: usize| {
            let mut best = (NO_VALUE, usize::MAX, 0.0);
            self.for_each_step(i, |j, step, d| {
                let v = step + value(j);
                if v < best.0 {
                    best = (v, j, d);
                }
            });
            best
        };
        let cost = if s == g { 0.0 } else { best(s).0 };
        if !cost.is_finite() {
            return None;
        }
        let mut cells = vec![self.unpad(s)];
        let mut length = 0.0;
        let mut i = s;
        let mut budget = self.weights.len();
        while i != g {
            let (v, j, d) = best(i);
            budget -= 1;
            if !v.is_finite() || budget == 0 {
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
            cost,
            length: length * self.spec.resolution(),
            work: super::PlanWork {
                expanded: Some(work.expanded),
                changed: (!work.fresh).then_some(work.changed),
                ..Default::default()
            },
        }))
    }
}
