//! The local model extended answer by answer, and its oldest answer retired, in time and
//! memory that grow with the answers *near* the change, not with all of them.
//!
//! # The method
//!
//! The dense path borders its factor with the new answer's row (O(n²)); the local model
//! instead keeps the truncated system `Ã = K̃ + D` (every pair within the radius where the
//! kernel falls below [`super::local::TRUNCATION`]`·σf²`, kept implicitly: a hash of the
//! answers by cell), α̃, and the residual `r = (y − m) − Ãα̃` *as a vector*. A new answer
//! with covariances `k` (its neighbours within the radius) and diagonal `a` borders `Ã` as
//! the dense path does, `α̃' = [α̃ − c·b̂; c]`, `c = (y − m − kᵀα̃)/ŝ`, `ŝ = a − kᵀb̂`, with
//! `b̂ ≈ Ã⁻¹k` solved on the answers S within a reach R of it alone (zero beyond):
//! conjugate gradients on `Ã_SS`, the reach grown until the residual `r_b = k − Ãb̂`,
//! which lives on S and on the ring of answers just beyond it, is below
//! [`SOLVE_TOLERANCE`]`·‖k‖` (`Ã⁻¹k` decays one to two decades every 10 m on the street
//! grids measured, so R is 50–90 m whatever n is). Then, exactly (by the bordering
//! algebra), `r' = [r − c·r_b; 0]`: the residual the approximate solves leave is never
//! lost, only carried, and it bounds the mean. Retiring the oldest answer is the dense
//! path's `α̃' = α̃₂ − (α̃₁/ẑ₁)·ẑ₂` with `ẑ ≈ Ã⁻¹e₁` solved the same way, and
//! `r' = r₂ − (α̃₁/ẑ₁)·r_z,₂`.
//!
//! A **block** of answers (a chunk handed to a live session) borders `Ã` at once: each
//! enters with α̃ 0 and its residual, then one solve `Ã δ = r_block` on the answers within a
//! reach of the block's cells (grown until the ring's residual is below the target, as
//! above) moves α̃ by δ, and `r' = r − Ãδ` exactly. The mean's bound is the same carried
//! residual's; the variance is not followed (the layer's is left stale, and the mean
//! brought up by the drift bound, `HostLayer::advance_mean`).
//!
//! The layer follows by the dense path's own update (`HostLayer`): the mean by
//! `c·k̂_post`, the variance by `−k̂_post²/ŝ`, `k̂_post(q) = k*(q, new) − k*(q)ᵀb̂`, over the
//! tiles that matter, within its budget τ a tile.
//!
//! # The bounds
//!
//! With `‖E‖ = ‖K − K̃‖₂` and `‖k(x)‖₂ ≤ K` bounded from the most answers one cell of ℓ
//! holds (as the batch fit does), `λmin(Ã) ≥ σ̃² = σn,min² − ‖E‖`:
//!
//! * **mean**: `‖α − α̃‖₂ ≤ (‖r‖₂ + ‖E‖‖α̃‖₂)/σn,min²` with the carried residual, so
//!   `|Δμ| ≤ K·‖α − α̃‖₂`, plus the batch prediction's τ/2 and the tiles' budget τ;
//! * **variance**: each update's `‖b − b̂‖₂ ≤ ‖r_b‖/σ̃²` moves `k_post` by at most
//!   `ε_k = K‖b − b̂‖` and `s` by `ε_s = ‖k‖‖b − b̂‖`, so the variance by at most
//!   `((2σf² + ε_k)ε_k + σf⁴ε_s/(ŝ − ε_s))/(ŝ − ε_s)` (|k_post| ≤ σf²); these add up over the
//!   updates, on top of the batch prediction's bound, the truncation's
//!   `K²‖E‖/(σn,min²σ̃²)` for the grown set, and the budget τ.
//!
//! A full prediction of a grown model (the variance after a new time) fits it again: the
//! selected inverse it needs is the batch fit's.

use super::local::lattice_sum;
use super::{Extension, GpHyper, TrainingSet, noise_term};
use crate::{Error, Result, memory};
use std::collections::HashMap;

/// Each local solve's target: `‖r_b‖₂ ≤ SOLVE_TOLERANCE·‖rhs‖₂` (a few hundred roundings:
/// the conjugate gradients are stopped where they stagnate, and the residual reached is
/// what the bounds take).
pub const SOLVE_TOLERANCE: f64 = 1e-14;

/// The first reach of a local solve, in truncation radii.
const FIRST_REACH: f64 = 2.0;
/// How the reach grows when the ring's residual is above the target.
const REACH_GROWTH: f64 = 1.4;
/// Conjugate-gradient iterations at most per solve.
const MAX_ITERATIONS: usize = 4000;

/// The truncated system of a local model, kept for growing it (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct Growing {
    /// Pairs within it enter `Ã`.
    radius: f64,
    /// The answers' data indices + `first`, by cell of side `radius`.
    cells: HashMap<(i64, i64), Vec<u64>>,
    /// The answers by cell of side ℓ, counted (for `‖E‖` and K).
    fine: HashMap<(i64, i64), u32>,
    fine_max: u32,
    /// The id of data index 0 (answers retired so far).
    first: u64,
    /// `(y − m) − Ãα̃`, per answer.
    residual: super::FrontVec<f64>,
    /// Σ over the lattice of ℓ cells of the dropped pairs' kernel, and of `e^{−gap²/ℓ²}`.
    lattice_e: f64,
    lattice_k: f64,
    /// The sum of the updates' variance bounds.
    variance_error: f64,
    /// The reach that met the target last (the next solve starts there).
    reach: f64,
    /// Solves so far.
    solves: u64,
    /// Scratch: per data index, its place in the current S (u32::MAX: none).
    slot: Vec<u32>,
    /// The last solve: answers in S, its reach (metres), the conjugate-gradient
    /// iterations, `‖r_b‖/‖rhs‖`.
    pub(crate) last_solve: (usize, f64, usize, f64),
}

/// A local system `Ã_SS` over answers `ids` (data indices), its ring `(j, i, Ã_ji)`.
struct Local {
    ids: Vec<usize>,
    ptr: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
    diag: Vec<f64>,
    ring: Vec<(usize, u32, f64)>,
}

/// A sparse vector over the data indices.
type Sparse = Vec<(usize, f64)>;

/// Where a local solve is centred: one answer's point, or the cells (of side the radius)
/// of a block of answers.
#[derive(Clone, Copy)]
enum Around<'a> {
    Point([f64; 2]),
    Cells(&'a [(i64, i64)]),
}

fn cell_of(p: [f64; 2], side: f64) -> (i64, i64) {
    ((p[0] / side).floor() as i64, (p[1] / side).floor() as i64)
}

impl Growing {
    /// The system of a fitted local model: `data`, its α̃; the residual is computed.
    pub(crate) fn new(data: &TrainingSet, hyper: &GpHyper, alpha: &[f64]) -> Result<Self> {
        let n = data.len();
        memory::check_answers(
            format!("the growing local model of {n} answers"),
            n as u128 * 64,
        )?;
        let k = hyper.kernel();
        let radius = k.radius_for(super::local::TRUNCATION);
        let ell = hyper.length_scale;
        let mut g = Growing {
            radius,
            cells: HashMap::new(),
            fine: HashMap::new(),
            fine_max: 0,
            first: 0,
            residual: super::FrontVec::with_capacity(n),
            lattice_e: 0.0,
            lattice_k: 0.0,
            variance_error: 0.0,
            reach: FIRST_REACH * radius,
            slot: Vec::new(),
            solves: 0,
            last_solve: (0, 0.0, 0, 0.0),
        };
        let reach = ((radius + 12.0 * ell) / ell).ceil() as i64 + 1;
        g.lattice_e = lattice_sum(ell, reach, |gap2| {
            (-gap2.max(radius * radius) / (2.0 * ell * ell)).exp()
        });
        g.lattice_k = lattice_sum(ell, reach, |gap2| (-gap2 / (ell * ell)).exp());
        for (i, p) in data.points().iter().enumerate() {
            g.insert(*p, i as u64, ell);
        }
        // r = (y − m) − Ãα̃, row by row.
        let mut near = Vec::new();
        for i in 0..n {
            let v = g.row_residual(data, hyper, alpha, i, &mut near);
            g.residual.push(v);
        }
        Ok(g)
    }

    /// Answer `i`'s row of `(y − m) − Ãα̃` (`near`: scratch for its neighbours).
    fn row_residual(
        &self,
        data: &TrainingSet,
        hyper: &GpHyper,
        alpha: &[f64],
        i: usize,
        near: &mut Vec<usize>,
    ) -> f64 {
        let k = hyper.kernel();
        self.neighbours(data, data.points()[i], i, near);
        let mut v = data.targets()[i]
            - hyper.prior_mean
            - (hyper.signal_var + noise_term(hyper, data.weights()[i])) * alpha[i];
        for &j in near.iter() {
            v -= data.kernel_between(&k, hyper, i, j) * alpha[j];
        }
        v
    }

    fn insert(&mut self, p: [f64; 2], id: u64, ell: f64) {
        self.cells
            .entry(cell_of(p, self.radius))
            .or_default()
            .push(id);
        let c = self.fine.entry(cell_of(p, ell)).or_default();
        *c += 1;
        self.fine_max = self.fine_max.max(*c);
    }

    /// The data indices within the radius of `p` (other than `skip`).
    fn neighbours(&self, data: &TrainingSet, p: [f64; 2], skip: usize, out: &mut Vec<usize>) {
        out.clear();
        let r2 = self.radius * self.radius;
        let (cx, cy) = cell_of(p, self.radius);
        for dx in -1..=1 {
            for dy in -1..=1 {
                let Some(ids) = self.cells.get(&(cx + dx, cy + dy)) else {
                    continue;
                };
                for &id in ids {
                    let j = (id - self.first) as usize;
                    let q = data.points()[j];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                    if j != skip && d2 <= r2 {
                        out.push(j);
                    }
                }
            }
        }
    }

    /// `‖E‖₂` and K (see the module docs).
    fn norms(&self, hyper: &GpHyper) -> (f64, f64) {
        let n = self.fine_max as f64;
        let sf2 = hyper.signal_var;
        (n * sf2 * self.lattice_e, sf2 * (n * self.lattice_k).sqrt())
    }

    /// The bound on `|Δμ|` from the solves at any cell, `K·‖α − α̃‖₂`, and the variance's
    /// extra bound (the truncation's for the grown set and the updates' sum).
    pub(crate) fn bounds(&self, hyper: &GpHyper, alpha: &[f64], min_noise: f64) -> [f64; 2] {
        let (e, k) = self.norms(hyper);
        let tilde = (min_noise - e).max(f64::MIN_POSITIVE);
        [
            k * self.alpha_error(hyper, alpha, min_noise),
            k * k * e / (min_noise * tilde) + self.variance_error,
        ]
    }

    /// The bound on `‖α − α̃‖₂`: `(‖r‖₂ + ‖E‖₂‖α̃‖₂)/σn,min²`.
    pub(crate) fn alpha_error(&self, hyper: &GpHyper, alpha: &[f64], min_noise: f64) -> f64 {
        let r = self.residual.iter().map(|v| v * v).sum::<f64>().sqrt();
        let (e, _) = self.norms(hyper);
        let a = alpha.iter().map(|v| v * v).sum::<f64>().sqrt();
        (r + e * a) / min_noise
    }

    /// The answers within `reach` of `around`: of a point, by distance; of a set of cells
    /// (of side `radius`), every answer in a cell within `reach` of one of them (by cells).
    fn ids_within(&self, data: &TrainingSet, around: Around<'_>, reach: f64) -> Vec<usize> {
        let span = (reach / self.radius).ceil() as i64;
        let mut ids = Vec::new();
        match around {
            Around::Point(centre) => {
                let (cx, cy) = cell_of(centre, self.radius);
                for dx in -span..=span {
                    for dy in -span..=span {
                        if let Some(v) = self.cells.get(&(cx + dx, cy + dy)) {
                            for &id in v {
                                let j = (id - self.first) as usize;
                                let q = data.points()[j];
                                if (q[0] - centre[0]).hypot(q[1] - centre[1]) <= reach {
                                    ids.push(j);
                                }
                            }
                        }
                    }
                }
            }
            Around::Cells(cells) => {
                let mut seen = std::collections::HashSet::new();
                for &(cx, cy) in cells {
                    for dx in -span..=span {
                        for dy in -span..=span {
                            let c = (cx + dx, cy + dy);
                            if !seen.insert(c) {
                                continue;
                            }
                            if let Some(v) = self.cells.get(&c) {
                                ids.extend(v.iter().map(|&id| (id - self.first) as usize));
                            }
                        }
                    }
                }
            }
        }
        ids.sort_unstable();
        ids
    }

    /// Builds `Ã_SS` over the answers within `reach` of `around`.
    fn local(
        &mut self,
        data: &TrainingSet,
        hyper: &GpHyper,
        around: Around<'_>,
        reach: f64,
    ) -> Local {
        let n = data.len();
        if self.slot.len() < n {
            self.slot.resize(n, u32::MAX);
        }
        let k = hyper.kernel();
        let ids = self.ids_within(data, around, reach);
        for (s, &i) in ids.iter().enumerate() {
            self.slot[i] = s as u32;
        }
        let mut sys = Local {
            ptr: vec![0],
            cols: Vec::new(),
            vals: Vec::new(),
            diag: Vec::with_capacity(ids.len()),
            ring: Vec::new(),
            ids,
        };
        let mut near = Vec::new();
        for (s, &i) in sys.ids.iter().enumerate() {
            self.neighbours(data, data.points()[i], i, &mut near);
            for &j in &near {
                let v = data.kernel_between(&k, hyper, i, j);
                match self.slot[j] {
                    u32::MAX => sys.ring.push((j, s as u32, v)),
                    // The upper triangle alone: the product reads it both ways.
                    t if t as usize > s => {
                        sys.cols.push(t);
                        sys.vals.push(v);
                    }
                    _ => {}
                }
            }
            sys.ptr.push(sys.cols.len());
            sys.diag
                .push(hyper.signal_var + noise_term(hyper, data.weights()[i]));
        }
        for &i in &sys.ids {
            self.slot[i] = u32::MAX;
        }
        sys
    }

    /// Solves `Ã b = rhs` (rhs given on data indices) on growing reaches around `centre`;
    /// returns b on its answers and the residual `rhs − Ãb` where it is not zero.
    fn solve(
        &mut self,
        data: &TrainingSet,
        hyper: &GpHyper,
        around: Around<'_>,
        rhs: &[(usize, f64)],
    ) -> (Sparse, Sparse) {
        let norm = rhs.iter().map(|(_, v)| v * v).sum::<f64>().sqrt();
        if norm == 0.0 {
            return (Vec::new(), Vec::new());
        }
        let target = SOLVE_TOLERANCE * norm;
        // From the reach that sufficed last (one in 16 solves a step shorter, so that it
        // can shrink again where the answers thin out).
        self.solves += 1;
        let mut reach = self.reach.max(FIRST_REACH * self.radius);
        if self.solves.is_multiple_of(16) {
            reach = (reach / REACH_GROWTH).max(FIRST_REACH * self.radius);
        }
        let mut warm: HashMap<usize, f64> = HashMap::new();
        let mut iterations = 0;
        loop {
            let sys = self.local(data, hyper, around, reach);
            let m = sys.ids.len();
            let mut b_loc = vec![0.0; m];
            let mut x: Vec<f64> = sys
                .ids
                .iter()
                .map(|i| warm.get(i).copied().unwrap_or(0.0))
                .collect();
            for &(i, v) in rhs {
                if let Ok(s) = sys.ids.binary_search(&i) {
                    b_loc[s] = v;
                }
            }
            iterations += conjugate_gradients(&sys, &b_loc, &mut x, 0.3 * target);
            // The true residual: on S, and on the ring.
            let mut res: Vec<(usize, f64)> = Vec::new();
            let mut ax = vec![0.0; m];
            sys.apply(&x, &mut ax, &mut Vec::new());
            for s in 0..m {
                let v = b_loc[s] - ax[s];
                if v != 0.0 {
                    res.push((sys.ids[s], v));
                }
            }
            let mut ring: HashMap<usize, f64> = HashMap::new();
            for &(j, s, v) in &sys.ring {
                *ring.entry(j).or_default() -= v * x[s as usize];
            }
            // A right-hand side entry outside S is all residual.
            for &(i, v) in rhs {
                if sys.ids.binary_search(&i).is_err() {
                    *ring.entry(i).or_default() += v;
                }
            }
            let ring_sq: f64 = ring.values().map(|v| v * v).sum();
            let s_sq: f64 = res.iter().map(|(_, v)| v * v).sum();
            let all = m == data.len();
            if ring_sq.sqrt() <= 0.5 * target || all {
                res.extend(ring);
                self.reach = reach;
                self.last_solve = (m, reach, iterations, (ring_sq + s_sq).sqrt() / norm);
                let b = sys.ids.iter().copied().zip(x).collect();
                return (b, res);
            }
            warm = sys.ids.iter().copied().zip(x).collect();
            reach *= REACH_GROWTH;
        }
    }

    /// Borders the system with a new answer (see the module docs): updates `alpha` and the
    /// residual, pushes the answer into `data`, and returns the extension for the layer.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn extend(
        &mut self,
        data: &mut TrainingSet,
        alpha: &mut super::FrontVec<f64>,
        hyper: &GpHyper,
        point: [f64; 2],
        t: f64,
        target: f64,
        weight: f64,
        min_noise: f64,
    ) -> Result<Extension> {
        let n = data.len();
        let k = hyper.kernel();
        let mut near = Vec::new();
        self.neighbours(data, point, usize::MAX, &mut near);
        let kv: Vec<(usize, f64)> = near
            .iter()
            .map(|&j| {
                let v = k.eval(data.points()[j], point) * hyper.time_factor(data.times()[j] - t);
                (j, v)
            })
            .filter(|(_, v)| *v != 0.0)
            .collect();
        let noise = noise_term(hyper, weight);
        let a = hyper.signal_var + noise;
        let (b, rb) = self.solve(data, hyper, Around::Point(point), &kv);
        // b on the solve's answers (in increasing order), zero beyond.
        let b_at = |j: usize| b.binary_search_by_key(&j, |e| e.0).map_or(0.0, |p| b[p].1);
        let s = a - kv.iter().map(|(j, v)| v * b_at(*j)).sum::<f64>();
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::Numerical(format!(
                "the answer's variance given the others is {s:e}; refit"
            )));
        }
        let r = target - hyper.prior_mean;
        let c = (r - kv.iter().map(|(j, v)| v * alpha[*j]).sum::<f64>()) / s;
        // The variance's share of this update (see the module docs).
        let (e, kn) = self.norms(hyper);
        let knorm = kv.iter().map(|(_, v)| v * v).sum::<f64>().sqrt();
        let rb_norm = rb.iter().map(|(_, v)| v * v).sum::<f64>().sqrt();
        let db = rb_norm / (min_noise.min(noise) - e).max(f64::MIN_POSITIVE);
        let (ek, es) = (kn * db, knorm * db);
        let sf2 = hyper.signal_var;
        let sl = (s - es).max(f64::MIN_POSITIVE);
        self.variance_error += ((2.0 * sf2 + ek) * ek + sf2 * sf2 * es / sl) / sl;
        for &(j, v) in &b {
            alpha[j] -= c * v;
        }
        for &(j, v) in &rb {
            self.residual[j] -= c * v;
        }
        alpha.push(c);
        // The new row's residual, recomputed: zero but for rounding.
        let rn = r - a * c - kv.iter().map(|(j, v)| v * alpha[*j]).sum::<f64>();
        self.residual.push(rn);
        data.push(point, target, weight, t);
        self.insert(point, self.first + n as u64, hyper.length_scale);
        let (support, b) = b.into_iter().unzip();
        Ok(Extension {
            b,
            support: Some(support),
            c,
            s,
        })
    }

    /// Borders the system with a block of answers at once (a chunk handed to a live
    /// session), each `(point, time, target, weight)`: every one enters with α̃ 0 and its
    /// residual `(y − m) − Σⱼ Ã_ij α̃ⱼ`; then one local solve `Ã δ = r_block` on the
    /// answers within a reach of the block's cells (grown as one answer's solve is, until
    /// the ring's residual is below the target) moves α̃ by δ, and the residual becomes
    /// exactly `r − Ãδ`: the other answers' carried, plus what the solve left. The mean's
    /// bound is the carried residual's, as for one answer; the variance is not followed
    /// (the caller leaves the layer's variance stale, and a full prediction fits again).
    pub(crate) fn extend_block(
        &mut self,
        data: &mut TrainingSet,
        alpha: &mut super::FrontVec<f64>,
        hyper: &GpHyper,
        block: &[super::BlockAnswer],
    ) {
        let n0 = data.len();
        for (j, &(p, t, y, w)) in block.iter().enumerate() {
            data.push(p, y, w, t);
            alpha.push(0.0);
            self.insert(p, self.first + (n0 + j) as u64, hyper.length_scale);
        }
        let mut near = Vec::new();
        let mut rhs: Sparse = Vec::with_capacity(block.len());
        let mut cells: Vec<(i64, i64)> = Vec::with_capacity(block.len());
        for i in n0..data.len() {
            // α̃ᵢ is 0: the row's residual is all the block's right-hand side.
            rhs.push((i, self.row_residual(data, hyper, alpha, i, &mut near)));
            self.residual.push(0.0);
            cells.push(cell_of(data.points()[i], self.radius));
        }
        cells.sort_unstable();
        cells.dedup();
        let (delta, left) = self.solve(data, hyper, Around::Cells(&cells), &rhs);
        for &(i, v) in &delta {
            alpha[i] += v;
        }
        // r' = (r − r_block) + (r_block − Ãδ): the block's rows were r_block (zero above).
        for &(i, v) in &left {
            self.residual[i] += v;
        }
    }

    /// Retires the oldest answer (data index 0): returns `ẑ ≈ Ã⁻¹e₁` on its answers (for
    /// the caller's bound) after updating `alpha`, the residual and `data`.
    pub(crate) fn retire_oldest(
        &mut self,
        data: &mut TrainingSet,
        alpha: &mut super::FrontVec<f64>,
        hyper: &GpHyper,
    ) -> Result<Vec<(usize, f64)>> {
        if data.len() < 2 {
            return Err(Error::InvalidArgument(
                "cannot retire the only answer of a model".into(),
            ));
        }
        let p = data.points()[0];
        let (z, rz) = self.solve(data, hyper, Around::Point(p), &[(0, 1.0)]);
        let z0 = z
            .iter()
            .find(|(i, _)| *i == 0)
            .map(|(_, v)| *v)
            .filter(|v| *v > 0.0)
            .ok_or_else(|| {
                Error::Numerical("the retired answer's inverse is not positive".into())
            })?;
        let f = alpha[0] / z0;
        for &(i, v) in &z {
            if i != 0 {
                alpha[i] -= f * v;
            }
        }
        for &(i, v) in &rz {
            if i != 0 {
                self.residual[i] -= f * v;
            }
        }
        alpha.remove_first();
        self.residual.remove_first();
        if let Some(v) = self.cells.get_mut(&cell_of(p, self.radius)) {
            v.retain(|&id| id != self.first);
        }
        if let Some(c) = self.fine.get_mut(&cell_of(p, hyper.length_scale)) {
            *c = c.saturating_sub(1);
        }
        self.first += 1;
        data.remove_first();
        if self.slot.len() > data.len() {
            self.slot.truncate(data.len());
        }
        Ok(z)
    }
}

/// Below this many stored values a product runs on one thread (a split's own vectors and
/// its join cost more than they save).
const PARALLEL_VALUES: usize = 1 << 15;
/// The runs a larger product is split into, whatever the threads: the sums, and so the
/// solves, are the same on every machine.
const PRODUCT_RUNS: usize = 4;

impl Local {
    /// `y = Ã_SS x`, from the upper triangle (half the memory traffic of both: the
    /// product is bound by it). A large system's rows are split into runs of equal stored
    /// values, run in parallel, each scattering into its own vector from its first row on
    /// (`scratch`, kept by the caller), summed after.
    fn apply(&self, x: &[f64], y: &mut [f64], scratch: &mut Vec<Vec<f64>>) {
        let m = x.len();
        for (s, out) in y.iter_mut().enumerate() {
            *out = self.diag[s] * x[s];
        }
        if self.vals.len() < PARALLEL_VALUES {
            self.rows_from(0..m, 0, x, y);
            return;
        }
        // Run c covers rows bounds[c]..bounds[c + 1] and writes from bounds[c] on (the
        // rows' first stored values rise, so the bounds do).
        let total = self.vals.len();
        let mut bounds = vec![0];
        for c in 1..PRODUCT_RUNS {
            let want = total * c / PRODUCT_RUNS;
            bounds.push(self.ptr.partition_point(|&p| p < want).min(m));
        }
        bounds.push(m);
        scratch.resize_with(PRODUCT_RUNS - 1, Vec::new);
        rayon::scope(|sc| {
            for (c, part) in scratch.iter_mut().enumerate() {
                let (a, b) = (bounds[c + 1], bounds[c + 2]);
                sc.spawn(move |_| {
                    part.clear();
                    part.resize(m - a, 0.0);
                    self.rows_from(a..b, a, x, part);
                });
            }
            self.rows_from(0..bounds[1], 0, x, y);
        });
        for (c, part) in scratch.iter().enumerate() {
            let a = bounds[c + 1];
            for (out, v) in y[a..].iter_mut().zip(part) {
                *out += v;
            }
        }
    }

    /// The upper triangle's rows `rows` added to `y`, whose index 0 is row `first`
    /// (every row and column touched is at or after it).
    fn rows_from(&self, rows: std::ops::Range<usize>, first: usize, x: &[f64], y: &mut [f64]) {
        for s in rows {
            let xs = x[s];
            let mut v = 0.0;
            for p in self.ptr[s]..self.ptr[s + 1] {
                let j = self.cols[p] as usize;
                v += self.vals[p] * x[j];
                y[j - first] += self.vals[p] * xs;
            }
            y[s - first] += v;
        }
    }
}

/// Jacobi-preconditioned conjugate gradients (a block-Jacobi one over the cells of ℓ/2
/// where passes pile up was tried: more iterations, not fewer) on `sys x = b` from `x`, until the
/// recurrence's residual is below `tol` or stagnates; returns the iterations.
fn conjugate_gradients(sys: &Local, b: &[f64], x: &mut [f64], tol: f64) -> usize {
    // Wide-vector kernels run before (faer's, glibc's) may have left the upper halves of
    // the vector registers dirty, which slows every instruction below up to twofold.
    crate::simd::clear_upper_vector_state();
    let m = b.len();
    let mut scratch = Vec::new();
    let mut ax = vec![0.0; m];
    sys.apply(x, &mut ax, &mut scratch);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    let mut z: Vec<f64> = r.iter().zip(&sys.diag).map(|(r, d)| r / d).collect();
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut best = f64::INFINITY;
    let mut since_best = 0;
    let mut ap = vec![0.0; m];
    for it in 0..MAX_ITERATIONS {
        let rn = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if rn <= tol {
            return it;
        }
        if rn < 0.5 * best {
            best = rn;
            since_best = 0;
        } else {
            since_best += 1;
            if since_best > 50 {
                return it;
            }
        }
        sys.apply(&p, &mut ap, &mut scratch);
        let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
        if pap.is_nan() || pap <= 0.0 {
            return it;
        }
        let step = rz / pap;
        for i in 0..m {
            x[i] += step * p[i];
            r[i] -= step * ap[i];
        }
        for i in 0..m {
            z[i] = r[i] / sys.diag[i];
        }
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..m {
            p[i] = z[i] + beta * p[i];
        }
    }
    MAX_ITERATIONS
}

#[cfg(test)]
mod tests {
    use super::super::local::tests::streets;
    use super::super::{GpHyper, GpModel, HostLayer, PredictMode, TrainingSet};
    use crate::GridSpec;
    use crate::kernel::TimeKernel;

    fn worst(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    fn part(data: &TrainingSet, r: std::ops::Range<usize>) -> TrainingSet {
        TrainingSet::with_times(
            data.points()[r.clone()].to_vec(),
            data.targets()[r.clone()].to_vec(),
            data.weights()[r.clone()].to_vec(),
            data.times()[r].to_vec(),
        )
        .unwrap()
    }

    /// The local model of `data` less its last `grow` answers (default hyperparameters, τ
    /// `tol`) and its layer on a 200×180 grid of 0.1 m cells at `window`.
    fn fitted_but(
        data: &TrainingSet,
        grow: usize,
        window: [f64; 2],
        tol: f64,
    ) -> (GridSpec, GpModel, HostLayer) {
        let grid = GridSpec::new(200, 180, 0.1, window).unwrap();
        let part = part(data, 0..data.len() - grow);
        let model = GpModel::fit_local(&part, GpHyper::default(), tol).unwrap();
        let layer = HostLayer::predict(&model, &grid, tol, None).unwrap();
        (grid, model, layer)
    }

    /// The product `Ã_SS x` split into runs (a system past [`super::PARALLEL_VALUES`])
    /// equals the truncated covariance written out pair by pair, to rounding.
    #[test]
    fn a_split_product_equals_the_truncated_covariance() {
        let data = streets(90.0, 11, 20, 18);
        let hyper = GpHyper::default();
        let mut g = super::Growing::new(&data, &hyper, &vec![0.0; data.len()]).unwrap();
        let sys = g.local(&data, &hyper, super::Around::Point([45.0, 45.0]), 200.0);
        let m = sys.ids.len();
        assert!(
            sys.vals.len() >= super::PARALLEL_VALUES,
            "{} stored values: the product is not split",
            sys.vals.len()
        );
        let x: Vec<f64> = (0..m)
            .map(|i| ((i * 7919) % 101) as f64 / 50.0 - 1.0)
            .collect();
        let mut y = vec![f64::NAN; m];
        let mut scratch = vec![vec![f64::NAN; 3]; 9];
        sys.apply(&x, &mut y, &mut scratch);
        let k = hyper.kernel();
        let r2 = g.radius * g.radius;
        let pts = data.points();
        let mut worst_rel: f64 = 0.0;
        for (s, &i) in sys.ids.iter().enumerate() {
            let mut want = (hyper.signal_var + super::noise_term(&hyper, data.weights()[i])) * x[s];
            let mut scale = want.abs();
            for (t, &j) in sys.ids.iter().enumerate() {
                let d2 = (pts[i][0] - pts[j][0]).powi(2) + (pts[i][1] - pts[j][1]).powi(2);
                if t != s && d2 <= r2 {
                    let v = k.eval(pts[i], pts[j]) * x[t];
                    want += v;
                    scale += v.abs();
                }
            }
            worst_rel = worst_rel.max((y[s] - want).abs() / scale);
        }
        assert!(
            worst_rel <= 1e-13,
            "worst relative error {worst_rel:e} ({m} answers)"
        );
        // The same product twice with the scratch kept: the same sums.
        let mut again = vec![0.0; m];
        sys.apply(&x, &mut again, &mut scratch);
        assert_eq!(y, again);
    }

    /// About 2,000 answers (one pass with lone answers between the streets; eleven passes
    /// over three streets): the local model fitted on all but the last 300 (60 of the
    /// clustered set, whose solves are slower) and grown by them one by one, its layer updated in place, against the exact GP of all of them
    /// (the dense fit, its compact path at τ = 1e-11) over a window at a crossing the new
    /// answers pass.
    #[test]
    fn a_grown_local_model_is_within_its_bound_of_the_exact_gp() {
        for (side, passes, isolated, window, grow) in [
            (300.0, 1, 200, [272.0, 272.0], 300),
            (90.0, 11, 20, [35.0, 35.0], 60),
        ] {
            let data = streets(side, passes, isolated, 7 + passes as u64);
            let n = data.len();
            let n0 = n - grow;
            let (hyper, tol) = (GpHyper::default(), 1e-6);
            let (grid, mut model, mut layer) = fitted_but(&data, grow, window, tol);
            let t = std::time::Instant::now();
            let (mut most, mut reach, mut iters) = (0usize, 0.0f64, 0usize);
            let mut fit_s = 0.0;
            for i in n0..n {
                let tf = std::time::Instant::now();
                let ext = model
                    .extend(data.points()[i], f64::NAN, data.targets()[i], 1.0)
                    .unwrap();
                fit_s += tf.elapsed().as_secs_f64();
                let (m, r, it, _) = model.last_local_solve().unwrap();
                (most, reach, iters) = (most.max(m), reach.max(r), iters.max(it));
                layer.try_extend(&model, &ext, &grid).unwrap().unwrap();
            }
            let per_ms = t.elapsed().as_secs_f64() * 1e3 / grow as f64;
            let fit_ms = fit_s * 1e3 / grow as f64;
            let exact = GpModel::fit(&data, hyper).unwrap();
            let e = exact
                .predict_grid(&grid, PredictMode::Compact { tolerance: 1e-11 }, None)
                .unwrap();
            let l = &layer.layer;
            let (dm, dv) = (worst(&l.mean, &e.mean), worst(&l.variance, &e.variance));
            let b = l.bounds.unwrap();
            let da = worst(model.alpha(), exact.alpha());
            println!(
                "{n} answers ({passes} passes): {per_ms:.2} ms an answer, the fit {fit_ms:.2} (S ≤ {most}, reach ≤ {reach:.0} m, ≤ {iters} iterations); max |Δα| {da:.2e}; |Δμ| {dm:.2e} (bound {:.2e}), |Δσ²| {dv:.2e} (bound {:.2e})",
                b[0], b[1]
            );
            assert!(
                b[0] <= 3.0 * tol && b[1] <= 3.0 * tol,
                "bounds {b:?} above 3τ"
            );
            assert!(dm <= b[0] + 1e-11, "|Δμ| {dm:e} above its bound {:e}", b[0]);
            assert!(
                dv <= b[1] + 2e-11,
                "|Δσ²| {dv:e} above its bound {:e}",
                b[1]
            );
            // Not a bound met by predicting the prior: the window holds crowd and data.
            assert!(e.variance.iter().any(|v| *v < 0.5 * hyper.signal_var));
            // A full prediction of the grown model (its factor let go) fits it again: the
            // batch local model of the same answers, exactly.
            let mode = PredictMode::Compact { tolerance: tol };
            let again = model.predict_grid(&grid, mode, None).unwrap();
            let batch = GpModel::fit_local(&data, hyper, tol)
                .unwrap()
                .predict_grid(&grid, mode, None)
                .unwrap();
            assert_eq!(again.mean, batch.mean);
            assert_eq!(again.variance, batch.variance);
            assert_eq!(again.bounds, batch.bounds);
            // The solves stayed local: 70 m where Ã⁻¹k falls two decades each 10 m.
            assert!(reach <= 100.0, "a local solve reached {reach} m");
        }
    }

    /// Under the Gaussian time kernel (answers 3 s apart, ℓt 120 s): grown by 400 answers,
    /// the oldest retired as they leave the window, α̃ within its bound of the dense fit's
    /// α on the same answers.
    /// A block of answers (a chunk) entering a grown local model at once: its mean, brought
    /// up where it moved (`HostLayer::advance_mean`, no allowance: every tile an answer
    /// reaches), is within the layer's bound of the exact GP's, the bound within 3τ, and
    /// the block's local solve stays near it (its reach, metres, not the map's).
    #[test]
    fn a_block_of_answers_keeps_the_mean_within_its_bound_of_the_exact_gp() {
        let (side, passes, isolated, window) = (300.0, 1, 200, [272.0, 272.0]);
        let data = streets(side, passes, isolated, 8);
        let n = data.len();
        let grow = 600;
        let n0 = n - grow;
        let (hyper, tol) = (GpHyper::default(), 1e-6);
        let (grid, mut model, mut layer) = fitted_but(&data, grow, window, tol);
        // One answer first (a grown model), then the rest as one block.
        let ext = model
            .extend(data.points()[n0], f64::NAN, data.targets()[n0], 1.0)
            .unwrap();
        layer.try_extend(&model, &ext, &grid).unwrap().unwrap();
        let block: Vec<super::super::BlockAnswer> = (n0 + 1..n)
            .map(|i| (data.points()[i], f64::NAN, data.targets()[i], 1.0))
            .collect();
        model.extend_block(&block).unwrap();
        let (m, reach, iterations, rel) = model.last_local_solve().unwrap();
        layer.advance_mean(&model, &grid, 0, None).unwrap();
        assert!(layer.variance_stale());
        let exact = GpModel::fit(&data, hyper).unwrap();
        let e = exact
            .predict_grid(&grid, PredictMode::Compact { tolerance: 1e-11 }, None)
            .unwrap();
        let l = &layer.layer;
        let dm = worst(&l.mean, &e.mean);
        let b = l.bounds.unwrap();
        let da = worst(model.alpha(), exact.alpha());
        println!(
            "{n} answers, the last {} as a block: S {m} answers, reach {reach:.0} m, {iterations} iterations, relative residual {rel:.1e}; max |Δα| {da:.2e}; |Δμ| {dm:.2e} (bound {:.2e})",
            grow - 1,
            b[0]
        );
        assert!(b[0] <= 3.0 * tol, "mean bound {:e} above 3τ", b[0]);
        assert!(dm <= b[0] + 1e-11, "|Δμ| {dm:e} above its bound {:e}", b[0]);
        // The window holds answers: not a bound met by the prior.
        assert!(e.mean.iter().any(|v| (v - hyper.prior_mean).abs() > 0.05));
        // A dense model refuses a block.
        let mut dense = GpModel::fit(&part(&data, 0..50), hyper).unwrap();
        assert!(dense.extend_block(&block[..3]).is_err());
    }

    #[test]
    fn a_grown_and_retired_local_model_keeps_its_bound() {
        let base = streets(150.0, 2, 0, 11);
        let n = base.len();
        let times: Vec<f64> = (0..n).map(|i| 3.0 * i as f64).collect();
        let data = TrainingSet::with_times(
            base.points().to_vec(),
            base.targets().to_vec(),
            vec![1.0; n],
            times,
        )
        .unwrap();
        let hyper = GpHyper {
            time_kernel: TimeKernel::Gaussian,
            time_scale: 120.0,
            ..GpHyper::default()
        };
        let n0 = n - 400;
        let mut first = 0;
        let mut model = GpModel::fit_local(&part(&data, 0..n0), hyper, 1e-6).unwrap();
        let mut retired = 0;
        for i in n0..n {
            let t = data.times()[i];
            model
                .extend(data.points()[i], t, data.targets()[i], 1.0)
                .unwrap();
            model.set_at(t).unwrap();
            while !hyper.in_window(t, data.times()[first]) {
                model.retire_oldest().unwrap();
                first += 1;
                retired += 1;
            }
        }
        assert!(retired > 100, "only {retired} answers left the window");
        let exact = GpModel::fit(&part(&data, first..n), hyper).unwrap();
        let d: f64 = model
            .alpha()
            .iter()
            .zip(exact.alpha())
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let g = model.growing.as_ref().unwrap();
        let bound = g.alpha_error(&hyper, model.alpha(), model.min_noise);
        println!(
            "{retired} retired, {} kept: ‖α − α̃‖ {d:.2e}, bound {bound:.2e}",
            n - first
        );
        assert!(bound < 1e-6, "bound {bound:e}");
        // The dense α's own error: a relative 1e-12 of it.
        let own = 1e-12 * exact.alpha().iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(d <= bound + own, "‖α − α̃‖ {d:e} above its bound {bound:e}");
    }
}
