//! The crowd layer at campus scale: a fit and a prediction whose time and memory grow with
//! the answers *near* each place, within a bound of the exact GP that is computed and
//! reported.
//!
//! # The method, and why
//!
//! The exact GP factors the dense n×n `K + D` (O(n³) time, 16n² bytes for the factor and
//! the inverse), and a cell's variance needs the block of `(K + D)⁻¹` over the answers
//! near it. The kernel is local: at ℓ = 3 m an answer's covariance falls below 1e-15·σf²
//! beyond 25 m. The alternatives weighed (measured on a street grid: streets every 30 m, an
//! answer every 3 m, 1 to 6 passes, ℓ 3 m, σf² 0.25, σn² 0.05):
//!
//! * **Local GPs on tiles with a halo.** Each place is exact for the answers it sees, and
//!   the variance converges fast with the halo (4e-9 at 20 m), but the mean does not:
//!   `(K + D)⁻¹` decays about a decade per 10 m, so a 50 m halo still leaves 1e-9 to 3e-8 in
//!   the mean, and the halos of neighbouring tiles overlap so much that their dense factors
//!   cost ~5e11 flops at 20,000 answers on 4096² (tried: 97 s).
//! * **Vecchia / nearest-neighbour GPs** (GpGp): linear in n, but their error against the
//!   exact GP depends on the ordering and the conditioning sets and has no bound.
//! * **Covariance tapering** (Furrer, Genton & Nychka 2006) with a Wendland taper changes
//!   the kernel (ℓ shrinks from 3 m to ~2.3 m at the compact radius).
//! * **Plain truncation with a sparse Cholesky**, taken here: `K̃` keeps every pair of
//!   answers closer than a radius r (at least where the kernel falls below
//!   [`TRUNCATION`]`·σf²`, and at least twice the interpolant's radius plus a patch, so
//!   that every pair a cell's variance takes is kept), `K̃ + D` is positive definite
//!   whenever `‖K − K̃‖₂ < σn,min²` (checked), and it is factored sparse
//!   (faer's supernodal Cholesky, in a nested-dissection order of the plane: recursive
//!   bisection across the wider side, the answers within r/2 of each cut after both
//!   halves). α̃ comes from the factor; the entries of `(K̃ + D)⁻¹` on the factor's pattern
//!   from a **supernodal selected inversion** (Takahashi's equations, from the last
//!   supernode back: `Z_RJ = −Z_RR·L_RJ·L_JJ⁻¹`, `Z_JJ = L_JJ⁻ᵀL_JJ⁻¹ − (L_RJL_JJ⁻¹)ᵀZ_RJ`),
//!   which faer does not have, written over the factor supernode by supernode (a
//!   supernode's L is read by its own step alone): 8 bytes per value of the factor,
//!   O(answers near each place), not O(n²).
//!
//! **Prediction.** The mean is `m + k*ᵀα̃` by the dense path's own code (its compact rule
//! at τ/2). The variance is predicted over ~3.2 m patches: the kernel of each answer
//! whose kernel may reach δ at the patch (`variance_delta`) is interpolated on py×px
//! tensor Chebyshev nodes (`k ≈ Ĉφ(x)`, each order from 8, the one whose error is the
//! larger share raised first, until the interpolant's share of the bound is below τ/2), so
//! a cell costs a (py·px)² quadratic form `φᵀ(ĈᵀB̃Ĉ)φ` instead of an |S|² one (its blocks
//! symmetric: half of them computed). Patches go a band of rows at a
//! time (the bands in parallel): an answer's factors along y once a band, `B̃` over the
//! answers of four patches read off the selected inverse once for the four.
//!
//! # The bounds (rounding aside, as in the compact path)
//!
//! With `E = K − K̃`, `‖E‖₂ ≤ maxᵢ Σⱼ|Eᵢⱼ|` (E is symmetric), bounded cell by cell of a
//! grid over the answers (a pair is at least its cells' gap apart, and beyond r when
//! dropped); `λmin(K + D) ≥ σn,min²` and `λmin(K̃ + D) ≥ σn,min² − ‖E‖₂ =: σ̃²`.
//!
//! **Mean.** With r the recomputed residual of the solve,
//! `‖α − α̃‖₂ ≤ (‖r‖₂ + ‖E‖₂‖α̃‖₂)/σn,min²`, so
//! `|Δμ(x)| ≤ ‖k(x)‖₂·‖α − α̃‖₂ + τ/2`, with `‖k(x)‖₂ ≤ σf²·√(N·Σ e^{−gap²/ℓ²})` over a grid of
//! ℓ cells (N the most answers one holds).
//!
//! **Variance.** `B − B̃ = −B·E·B̃`, so `|kᵀ(B − B̃)k| ≤ ‖k‖₂²‖E‖₂/(σn,min²σ̃²)`. The
//! interpolant and the answers left out of it (their kernel bounded by their distance to
//! the patch, every answer beyond r at least r away) make `k = Ĉφ + e`, `‖e‖₂ ≤ E_p`
//! (measured on every answer's axis factors at the patch's cells), and move the quadratic
//! form by at most `2E_p√q̂/σ̃ + E_p²/σ̃²`, q̂ the computed form
//! (`‖B̃Ĉφ‖ ≤ ‖B̃^½‖·√q̂`). The bound is on σ², where the dense path's τ is on σ.
//!
//! The largest bound of each over the grid is the layer's `bounds`.

use super::{GpHyper, TILE, TileBox, TrainingSet};
use crate::kernel::Rbf;
use crate::{Error, GridSpec, Result, memory};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Accum, Conj, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;
use std::sync::{Mutex, OnceLock, PoisonError};

/// The kernel value, relative to σf², below which the sparse system drops a pair.
pub const TRUNCATION: f64 = 1e-15;

/// The side of a patch (one interpolant), metres, before rounding to whole cells.
const PATCH_M: f64 = 3.2;
/// The first interpolation order tried, and the largest.
const ORDER_START: usize = 8;
const ORDER_MAX: usize = 16;

/// A uniform grid over the answers, each cell listing the answers in it (row-major CSR).
#[derive(Debug, Clone)]
pub(crate) struct AnswerGrid {
    cell: f64,
    x0: f64,
    y0: f64,
    cols: usize,
    rows: usize,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl AnswerGrid {
    /// Cells of side `cell` metres (larger where the answers spread so far that there
    /// would be more than 4 cells an answer).
    pub(crate) fn new(points: &[[f64; 2]], cell: f64) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in points {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        if points.is_empty() {
            (x0, y0, x1, y1) = (0.0, 0.0, 0.0, 0.0);
        }
        let mut cell = cell;
        let (cols, rows) = loop {
            let cols = ((x1 - x0) / cell).floor() as usize + 1;
            let rows = ((y1 - y0) / cell).floor() as usize + 1;
            if (cols as u128) * (rows as u128) <= 4 * points.len() as u128 + 64 {
                break (cols, rows);
            }
            cell *= 2.0;
        };
        let mut start = vec![0u32; cols * rows + 1];
        let key = |p: &[f64; 2]| {
            let c = (((p[0] - x0) / cell).floor() as usize).min(cols - 1);
            let r = (((p[1] - y0) / cell).floor() as usize).min(rows - 1);
            r * cols + c
        };
        for p in points {
            start[key(p) + 1] += 1;
        }
        for i in 0..cols * rows {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; points.len()];
        for (i, p) in points.iter().enumerate() {
            let k = key(p);
            items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        AnswerGrid {
            cell,
            x0,
            y0,
            cols,
            rows,
            start,
            items,
        }
    }

    /// The cells (column range, row range) that may hold a point within `r` of the box
    /// `[bx0, bx1] × [by0, by1]`.
    fn cell_range(&self, b: [f64; 4], r: f64) -> Option<(usize, usize, usize, usize)> {
        let lo = |v: f64, o: f64, n: usize| {
            let c = ((v - o) / self.cell).floor();
            if c >= n as f64 {
                None
            } else {
                Some(c.max(0.0) as usize)
            }
        };
        let hi = |v: f64, o: f64, n: usize| {
            let c = ((v - o) / self.cell).floor();
            if c < 0.0 {
                None
            } else {
                Some((c as usize).min(n - 1))
            }
        };
        Some((
            lo(b[0] - r, self.x0, self.cols)?,
            hi(b[1] + r, self.x0, self.cols)?,
            lo(b[2] - r, self.y0, self.rows)?,
            hi(b[3] + r, self.y0, self.rows)?,
        ))
    }

    /// Calls `f` with every point in a cell that meets the box `[bx0, bx1] × [by0, by1]`
    /// (a superset of the points in it).
    pub(crate) fn candidates(&self, b: [f64; 4], mut f: impl FnMut(usize)) {
        let Some((c0, c1, r0, r1)) = self.cell_range(b, 0.0) else {
            return;
        };
        for row in r0..=r1 {
            let k = row * self.cols;
            for &i in &self.items[self.start[k + c0] as usize..self.start[k + c1 + 1] as usize] {
                f(i as usize);
            }
        }
    }

    /// Every point within distance `r` of the box `[bx0, bx1] × [by0, by1]`, ascending.
    pub(crate) fn within(&self, points: &[[f64; 2]], b: [f64; 4], r: f64, out: &mut Vec<usize>) {
        out.clear();
        let r2 = r * r;
        self.candidates([b[0] - r, b[1] + r, b[2] - r, b[3] + r], |i| {
            let p = points[i];
            let dx = super::gap([b[0], b[1]], p[0]);
            let dy = super::gap([b[2], b[3]], p[1]);
            if dx * dx + dy * dy <= r2 {
                out.push(i);
            }
        });
        out.sort_unstable();
    }

    /// The most points a cell holds.
    fn max_count(&self) -> usize {
        self.start
            .windows(2)
            .map(|w| (w[1] - w[0]) as usize)
            .max()
            .unwrap_or(0)
    }

    /// The least distance between cells `a` and `b` (column, row), metres.
    fn cell_gap(&self, a: (usize, usize), b: (usize, usize)) -> f64 {
        let g = |i: usize, j: usize| (i.abs_diff(j).saturating_sub(1)) as f64 * self.cell;
        g(a.0, b.0).hypot(g(a.1, b.1))
    }
}

/// `(x_first, x_last, y_bottom, y_top)` of a tile box, for [`AnswerGrid::within`].
fn bounds(b: &TileBox) -> [f64; 4] {
    [b.x[0], b.x[1], b.y[0], b.y[1]]
}

/// `a·b`, a new matrix.
pub(crate) fn product(a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a, b, 1.0, par);
    // The product may leave the vector unit in a state that slows the scalar loops after
    // it fourfold (see `simd`).
    crate::simd::clear_upper_vector_state();
    out
}

/// The space-time kernel between answers i and j (σf² included).
#[inline]
fn kernel(data: &TrainingSet, hyper: &GpHyper, i: usize, j: usize) -> f64 {
    data.kernel_between(&hyper.kernel(), hyper, i, j)
}

/// The selected inverse of `K̃ + D`'s sparse factor (in nested-dissection order): the
/// entries of `(K̃ + D)⁻¹` on the factor's pattern, which holds every pair within the
/// truncation radius, in the factor's own supernodal layout, a block a supernode (the
/// factor's values themselves are let go once α̃ and the inverse are made).
struct Factor {
    symbolic: SymbolicCholesky<u32>,
    /// The selected inverse, on the factor's pattern and in its layout (supernode after
    /// supernode, each column-major over its columns and rows).
    z: Vec<f64>,
    /// Old index → permuted index.
    inv: Vec<u32>,
    /// Permuted column → its supernode.
    sup_of: Vec<u32>,
}

impl std::fmt::Debug for Factor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Factor({} values)", self.symbolic.len_val())
    }
}

impl Factor {
    fn supernodal(&self) -> &SymbolicSupernodalCholesky<u32> {
        match self.symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(s) => s,
            SymbolicCholeskyRaw::Simplicial(_) => unreachable!("the factor is made supernodal"),
        }
    }

    /// The column of the selected inverse at answer `j` (old index), to read the rows at or
    /// after it in the factor's order, in increasing order ([`Column::at`]).
    fn column(&self, j: usize) -> Column {
        let c = self.inv[j] as usize;
        let sym = self.supernodal();
        let k = self.sup_of[c] as usize;
        let (begin, end) = (
            sym.supernode_begin()[k] as usize,
            sym.supernode_end()[k] as usize,
        );
        let nc = end - begin;
        let np = sym.supernode(k).pattern().len();
        Column {
            k,
            begin,
            end,
            base: sym.col_ptr_for_val()[k] as usize + (c - begin) * (nc + np),
            cursor: 0,
        }
    }
}

/// A column of the selected inverse being read downwards.
struct Column {
    k: usize,
    begin: usize,
    end: usize,
    base: usize,
    /// Where in the supernode's pattern the last search ended.
    cursor: usize,
}

impl Column {
    /// `(K̃ + D)⁻¹` at the row of answer `i` (old index; at or after the column's in the
    /// factor's order, and after the last row read); `None` off the pattern.
    fn at(&mut self, f: &Factor, i: usize) -> Option<f64> {
        let r = f.inv[i] as usize;
        if r < self.end {
            return Some(f.z[self.base + r - self.begin]);
        }
        let pattern = f.supernodal().supernode(self.k).pattern();
        // Galloping from the cursor: the rows come in increasing order.
        let (mut lo, mut step) = (self.cursor, 1);
        while lo + step < pattern.len() && (pattern[lo + step] as usize) < r {
            lo += step;
            step *= 2;
        }
        let hi = (lo + step + 1).min(pattern.len());
        let found = pattern[lo..hi].binary_search(&(r as u32));
        let pos = lo + found.unwrap_or_else(|e| e);
        self.cursor = pos.min(pattern.len().saturating_sub(1));
        found.ok()?;
        Some(f.z[self.base + (self.end - self.begin) + pos])
    }
}

/// The supernodal selected inverse of `A = LLᵀ` (Takahashi's equations, supernode by
/// supernode from the last): for supernode J with rows R below its diagonal block,
/// `U = L_RJ·L_JJ⁻¹`, `Z_RJ = −Z_RR·U`, `Z_JJ = L_JJ⁻ᵀL_JJ⁻¹ − Uᵀ·Z_RJ`, where `Z_RR` is
/// on the pattern of the supernodes after J (the pattern of a supernode's rows is a clique
/// of the filled graph, and every row of it lies in an ancestor of J in the supernodal
/// elimination tree). So the supernodes run from the roots down, each one's children as
/// tasks of their own once it is done (the subtrees in parallel).
fn selected_inverse(
    sym: &SymbolicSupernodalCholesky<u32>,
    mut l: Vec<f64>,
    sup_of: &[u32],
) -> Vec<f64> {
    let n_sup = sym.n_supernodes();
    let begin = sym.supernode_begin();
    let end = sym.supernode_end();
    let ptr = sym.col_ptr_for_val();
    // The tree: a supernode's parent holds the first row below its diagonal block.
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n_sup];
    let mut roots = Vec::new();
    for s in 0..n_sup {
        match sym.supernode(s).pattern().first() {
            Some(&r) => children[sup_of[r as usize] as usize].push(s),
            None => roots.push(s),
        }
    }
    {
        // Each supernode's values: L's until its turn, then Z's (written over them: a
        // supernode's L is read by its own step alone, its descendants read its Z).
        let mut slices: Vec<Mutex<Option<&mut [f64]>>> = Vec::with_capacity(n_sup);
        let mut rest: &mut [f64] = &mut l;
        for s in 0..n_sup {
            let (here, after) =
                std::mem::take(&mut rest).split_at_mut(ptr[s + 1] as usize - ptr[s] as usize);
            slices.push(Mutex::new(Some(here)));
            rest = after;
        }
        let blocks: Vec<OnceLock<&[f64]>> = (0..n_sup).map(|_| OnceLock::new()).collect();
        let block = |k: usize| -> &[f64] {
            blocks[k]
                .get()
                .expect("an ancestor's block is made before its descendants'")
        };
        // The steps' scratch (L_JJ⁻¹, Z_JJ, U, Z_RJ, Z_RR), kept from step to step: fresh
        // pages for each supernode's were a tenth of the fit's time.
        let pool: Mutex<Vec<Vec<f64>>> = Mutex::new(Vec::new());
        let one = |s: usize, par: Par| {
            let vals: &mut [f64] = slices[s]
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take()
                .expect("each supernode's step runs once");
            let pattern = sym.supernode(s).pattern();
            let (nc, np) = (end[s] as usize - begin[s] as usize, pattern.len());
            let rows = nc + np;
            let mut buf = pool
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .pop()
                .unwrap_or_default();
            // Every entry the step reads is written first (the triangular products read
            // and write their triangles alone), so the scratch is not cleared.
            buf.resize(2 * nc * nc + 2 * np * nc + np * np, 0.0);
            let (linv_s, more) = buf.split_at_mut(nc * nc);
            let (zjj_s, more) = more.split_at_mut(nc * nc);
            let (u_s, more) = more.split_at_mut(np * nc);
            let (zrj_s, zrr_s) = more.split_at_mut(np * nc);
            let mut linv = MatMut::from_column_major_slice_mut(linv_s, nc, nc);
            let mut zjj = MatMut::from_column_major_slice_mut(zjj_s, nc, nc);
            let mut u = MatMut::from_column_major_slice_mut(u_s, np, nc);
            {
                let ls = MatRef::from_column_major_slice(&*vals, rows, nc);
                let (ljj, lrj) = (ls.submatrix(0, 0, nc, nc), ls.submatrix(nc, 0, np, nc));
                faer::linalg::triangular_inverse::invert_lower_triangular(linv.as_mut(), ljj, par);
                // Z_JJ is symmetric: its lower half alone is made (a third of the flops of
                // the full products at the root, whose block is the largest), as is U from
                // the triangular L_JJ⁻¹ (half).
                triangular::matmul(
                    zjj.as_mut(),
                    BlockStructure::TriangularLower,
                    Accum::Replace,
                    linv.as_ref().transpose(),
                    BlockStructure::TriangularUpper,
                    linv.as_ref(),
                    BlockStructure::TriangularLower,
                    1.0,
                    par,
                );
                if np > 0 {
                    triangular::matmul(
                        u.as_mut(),
                        BlockStructure::Rectangular,
                        Accum::Replace,
                        lrj,
                        BlockStructure::Rectangular,
                        linv.as_ref(),
                        BlockStructure::TriangularLower,
                        1.0,
                        par,
                    );
                }
            }
            if np > 0 {
                // Z_RR, gathered column by column from the supernodes that hold it.
                for b in 0..np {
                    let c = pattern[b] as usize;
                    let k = sup_of[c] as usize;
                    let (kb, ke) = (begin[k] as usize, end[k] as usize);
                    let knc = ke - kb;
                    let kpat = sym.supernode(k).pattern();
                    let krows = knc + kpat.len();
                    let col = &block(k)[(c - kb) * krows..][..krows];
                    let mut cursor = 0;
                    for a in b..np {
                        let r = pattern[a] as usize;
                        let pos = if r < ke {
                            r - kb
                        } else {
                            while (kpat[cursor] as usize) < r {
                                cursor += 1;
                            }
                            knc + cursor
                        };
                        zrr_s[a + b * np] = col[pos];
                        zrr_s[b + a * np] = col[pos];
                    }
                }
                let mut zrj = MatMut::from_column_major_slice_mut(&mut *zrj_s, np, nc);
                faer::linalg::matmul::matmul(
                    zrj.as_mut(),
                    Accum::Replace,
                    MatRef::from_column_major_slice(&*zrr_s, np, np),
                    u.as_ref(),
                    -1.0,
                    par,
                );
                triangular::matmul(
                    zjj.as_mut(),
                    BlockStructure::TriangularLower,
                    Accum::Add,
                    u.as_ref().transpose(),
                    BlockStructure::Rectangular,
                    zrj.as_ref(),
                    BlockStructure::Rectangular,
                    -1.0,
                    par,
                );
            }
            crate::simd::clear_upper_vector_state();
            for c in 0..nc {
                for r in 0..nc {
                    vals[c * rows + r] = zjj_s[r.max(c) + r.min(c) * nc];
                }
                vals[c * rows + nc..(c + 1) * rows].copy_from_slice(&zrj_s[c * np..(c + 1) * np]);
            }
            let vals: &[f64] = vals;
            blocks[s]
                .set(vals)
                .expect("each supernode's block is made once");
            pool.lock()
                .unwrap_or_else(PoisonError::into_inner)
                .push(buf);
        };
        // A supernode's products take every thread where they are large (the root's chain
        // has no siblings to run beside), one where they are not.
        let par_of = |s: usize| {
            let (nc, np) = (
                (end[s] - begin[s]) as f64,
                sym.supernode(s).pattern().len() as f64,
            );
            if nc * (nc + np) * (nc + np) > 2e8 {
                Par::rayon(0)
            } else {
                Par::Seq
            }
        };
        fn descend<'s>(
            scope: &rayon::Scope<'s>,
            one: &'s (dyn Fn(usize) + Sync),
            children: &'s [Vec<usize>],
            s: usize,
        ) {
            one(s);
            for &c in &children[s] {
                scope.spawn(move |scope| descend(scope, one, children, c));
            }
        }
        let run = |s: usize| one(s, par_of(s));
        let (run, children) = (&run, &children);
        rayon::scope(|scope| {
            for &r in &roots {
                scope.spawn(move |scope| descend(scope, run, children, r));
            }
        });
    }
    l
}

/// What the sparse fit holds, with the bounds it gives.
#[derive(Debug)]
pub(crate) struct LocalFit {
    /// The truncation radius of the sparse system, metres: every pair of answers a
    /// patch's variance takes is within it.
    pub(crate) radius: f64,
    /// A bound on ‖K − K̃‖₂.
    pub(crate) truncation_norm: f64,
    /// ‖(y − m) − (K̃ + D)α̃‖₂, recomputed from α̃.
    pub(crate) residual: f64,
    /// A bound on ‖α − α̃‖₂ (see the module docs).
    pub(crate) alpha_error: f64,
    /// A bound on ‖k(x)‖₂ at any point.
    pub(crate) kernel_norm: f64,
    /// The factor's values (the selected inverse, written over the factor, takes as many).
    pub(crate) factor_values: usize,
    /// δ of [`variance_delta`]: an answer enters a patch's interpolant where its kernel
    /// there may reach δ.
    pub(crate) delta: f64,
    /// The answers' grid, cells of half the truncation radius.
    grid: AnswerGrid,
    /// `None` once the model grows answer by answer (`gp::growing`): it is then of
    /// fewer answers than the model, and a prediction fits again.
    factor: Option<Factor>,
}

impl LocalFit {
    /// This fit without its factor and selected inverse (the memory they take is most
    /// of the fit's), for a model that grows answer by answer from here.
    pub(crate) fn without_factor(&self) -> LocalFit {
        LocalFit {
            radius: self.radius,
            truncation_norm: self.truncation_norm,
            residual: self.residual,
            alpha_error: self.alpha_error,
            kernel_norm: self.kernel_norm,
            factor_values: self.factor_values,
            delta: self.delta,
            grid: self.grid.clone(),
            factor: None,
        }
    }

    /// The largest `|Δμ|` the solve leaves at any cell: `‖k(x)‖₂·‖α − α̃‖₂`.
    pub(crate) fn mean_solve_bound(&self) -> f64 {
        self.kernel_norm * self.alpha_error
    }
}

/// Fits the local model for `tolerance`: `K̃ + D` (the pairs within r: the radius where
/// the kernel falls below [`TRUNCATION`], and at least twice the interpolant's radius plus
/// a patch's diagonal, so that every pair a patch's variance takes is on the pattern)
/// factored sparse, α̃ solved, the selected inverse made. `noise` is each answer's diagonal
/// term, `min_noise` the least of them. A truncation that drops half of `min_noise` from a
/// row is refused: `K̃ + D` might not be positive definite, and the bounds would be void.
pub(crate) fn fit(
    data: &TrainingSet,
    hyper: &GpHyper,
    noise: &[f64],
    min_noise: f64,
    tolerance: f64,
) -> Result<(Vec<f64>, LocalFit)> {
    let n = data.len();
    let sf2 = hyper.signal_var;
    let ell = hyper.length_scale;
    let k = hyper.kernel();
    let pts = data.points();
    let fine = AnswerGrid::new(pts, ell);
    let delta = variance_delta(&fine, tolerance, min_noise);
    let kernel_norm = kernel_norm_bound(&fine, hyper);
    let radius = k
        .radius_for(TRUNCATION)
        .max(2.0 * k.radius_for(delta / sf2) + 5.0);
    let grid = AnswerGrid::new(pts, radius / 2.0);
    let truncation_norm = truncation_norm(&grid, radius, n, sf2, ell, &k);
    if truncation_norm >= 0.5 * min_noise {
        return Err(Error::Numerical(format!(
            "the covariance truncated at {radius:.1} m drops up to {truncation_norm:.2e} from a row, \
             not well below the least noise term {min_noise:.2e}: the local model needs a larger noise variance"
        )));
    }
    let lower = |near: &mut Vec<usize>, j: usize| {
        grid.within(
            pts,
            [pts[j][0], pts[j][0], pts[j][1], pts[j][1]],
            radius,
            near,
        );
        near.retain(|&i| i >= j);
    };
    // Count first: the memory check comes before the allocation.
    let counts: Vec<usize> = (0..n)
        .into_par_iter()
        .map_init(Vec::new, |near, j| {
            lower(near, j);
            near.len()
        })
        .collect();
    let nnz: usize = counts.iter().sum();
    memory::check_answers(
        format!("the sparse covariance of {n} answers ({nnz} pairs within {radius:.1} m)"),
        nnz as u128 * 12 * 3 + n as u128 * 64,
    )?;
    let cols: Vec<(Vec<u32>, Vec<f64>)> = (0..n)
        .into_par_iter()
        .map_init(Vec::new, |near, j| {
            lower(near, j);
            let rows: Vec<u32> = near.iter().map(|&i| i as u32).collect();
            let vals: Vec<f64> = near
                .iter()
                .map(|&i| kernel(data, hyper, i, j) + if i == j { noise[j] } else { 0.0 })
                .collect();
            (rows, vals)
        })
        .collect();
    let mut col_ptr = Vec::with_capacity(n + 1);
    col_ptr.push(0u32);
    let (mut row_idx, mut vals) = (Vec::with_capacity(nnz), Vec::with_capacity(nnz));
    for (r, v) in cols {
        row_idx.extend_from_slice(&r);
        vals.extend_from_slice(&v);
        col_ptr.push(u32::try_from(row_idx.len()).map_err(|_| Error::TooLarge {
            what: format!("the sparse covariance of {n} answers ({nnz} pairs)"),
            hint: memory::ANSWERS_HINT,
            needed_mib: (nnz as u64 * 12) >> 20,
            available_mib: (u32::MAX as u64 * 12) >> 20,
        })?);
    }
    let symbolic_a = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
    let a = SparseColMatRef::new(symbolic_a, &vals);
    // A nested dissection of the plane: AMD's fill on these neighbourhoods (hundreds of
    // answers within the radius) is several times larger.
    let fwd = nested_dissection(pts, radius);
    let mut inv_order = vec![0u32; n];
    for (new, &old) in fwd.iter().enumerate() {
        inv_order[old as usize] = new as u32;
    }
    let symbolic = factorize_symbolic_cholesky(
        symbolic_a,
        Side::Lower,
        SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&fwd, &inv_order, n)),
        CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        },
    )
    .map_err(|e| Error::Numerical(format!("the sparse factor's analysis failed: {e:?}")))?;
    let len = symbolic.len_val();
    memory::check_answers(
        format!(
            "the sparse factor of {n} answers ({len} values; its selected inverse is written over it)"
        ),
        len as u128 * 8,
    )?;
    let mut l = vec![0.0; len];
    let par = Par::rayon(0);
    {
        let mut mem = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|_| Error::TooLarge {
            what: "the sparse factor's workspace".to_string(),
            hint: memory::ANSWERS_HINT,
            needed_mib: 0,
            available_mib: memory::available_bytes() >> 20,
        })?;
        symbolic
            .factorize_numeric_llt(
                &mut l,
                a,
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| {
                Error::Numerical(format!(
                    "the truncated covariance of {n} answers is not positive definite ({e:?}); raise the noise variance"
                ))
            })?;
    }
    crate::simd::clear_upper_vector_state();
    let b: Vec<f64> = data
        .targets()
        .iter()
        .map(|y| y - hyper.prior_mean)
        .collect();
    let mut x = Mat::from_fn(n, 1, |i, _| b[i]);
    {
        let llt = LltRef::<u32, f64>::new(&symbolic, &l);
        let mut mem = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        llt.solve_in_place_with_conj(Conj::No, x.as_mut(), Par::Seq, MemStack::new(&mut mem));
    }
    let alpha: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
    // The residual b − (K̃ + D)α̃, the symmetric product from the lower triangle.
    let mut ax = vec![0.0; n];
    for j in 0..n {
        for p in col_ptr[j] as usize..col_ptr[j + 1] as usize {
            let i = row_idx[p] as usize;
            ax[i] += vals[p] * alpha[j];
            if i != j {
                ax[j] += vals[p] * alpha[i];
            }
        }
    }
    let residual = b
        .iter()
        .zip(&ax)
        .map(|(b, a)| (b - a) * (b - a))
        .sum::<f64>()
        .sqrt();
    drop((vals, row_idx, col_ptr));
    let alpha_error = (residual + truncation_norm * norm(&alpha)) / min_noise;
    let (_, inv) = symbolic
        .perm()
        .map(|p| {
            let (f, i) = p.arrays();
            (f.to_vec(), i.to_vec())
        })
        .unwrap_or_else(|| ((0..n as u32).collect(), (0..n as u32).collect()));
    let sym = match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(s) => s,
        SymbolicCholeskyRaw::Simplicial(_) => {
            return Err(Error::Numerical(
                "the sparse factor is not supernodal".to_string(),
            ));
        }
    };
    let mut sup_of = vec![0u32; n];
    for s in 0..sym.n_supernodes() {
        let (b, e) = (
            sym.supernode_begin()[s] as usize,
            sym.supernode_end()[s] as usize,
        );
        sup_of[b..e].fill(s as u32);
    }
    let z = selected_inverse(sym, l, &sup_of);
    let fit = LocalFit {
        radius,
        truncation_norm,
        residual,
        alpha_error,
        kernel_norm,
        factor_values: len,
        delta,
        grid,
        factor: Some(Factor {
            symbolic,
            z,
            inv,
            sup_of,
        }),
    };
    Ok((alpha, fit))
}

/// A fill-reducing order of the answers (new → old) for a graph joining every pair within
/// `radius`: recursive bisection of the plane across the wider side at the median, the
/// answers within `radius/2` of the cut (every pair across it has one) ordered after both
/// halves.
fn nested_dissection(pts: &[[f64; 2]], radius: f64) -> Vec<u32> {
    fn split(idx: Vec<u32>, pts: &[[f64; 2]], radius: f64, out: &mut Vec<u32>) {
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for &i in &idx {
            let p = pts[i as usize];
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let axis = usize::from(hi[1] - lo[1] > hi[0] - lo[0]);
        if idx.len() <= 64 || hi[axis] - lo[axis] < 2.0 * radius {
            out.extend_from_slice(&idx);
            return;
        }
        let mut idx = idx;
        let mid = idx.len() / 2;
        let coord = |i: &u32| pts[*i as usize][axis];
        idx.select_nth_unstable_by(mid, |a, b| coord(a).total_cmp(&coord(b)));
        let m = coord(&idx[mid]);
        let (mut left, mut right, mut cut) = (Vec::new(), Vec::new(), Vec::new());
        for i in idx {
            let c = coord(&i);
            if c < m - 0.5 * radius {
                left.push(i);
            } else if c > m + 0.5 * radius {
                right.push(i);
            } else {
                cut.push(i);
            }
        }
        split(left, pts, radius, out);
        split(right, pts, radius, out);
        out.extend_from_slice(&cut);
    }
    let mut out = Vec::with_capacity(pts.len());
    split((0..pts.len() as u32).collect(), pts, radius, &mut out);
    out
}

/// The kernel value `δ` below which an answer's cross-covariance with a patch is left out
/// of the interpolant (and counted in its error instead): `τ·σn,min/(8√N)`, N the most
/// answers within 25 m of a point (from `g`, a grid of ℓ cells), so that the left-out
/// answers move the variance by well under τ.
fn variance_delta(g: &AnswerGrid, tolerance: f64, min_noise: f64) -> f64 {
    let reach = (25.0 / g.cell).ceil() as usize + 1;
    let mut most = 0usize;
    for r in 0..g.rows {
        for c in 0..g.cols {
            let k = r * g.cols + c;
            if g.start[k + 1] == g.start[k] {
                continue;
            }
            let mut n = 0;
            for rb in r.saturating_sub(reach)..(r + reach + 1).min(g.rows) {
                for cb in c.saturating_sub(reach)..(c + reach + 1).min(g.cols) {
                    let kb = rb * g.cols + cb;
                    n += (g.start[kb + 1] - g.start[kb]) as usize;
                }
            }
            most = most.max(n);
        }
    }
    tolerance * min_noise.sqrt() / (8.0 * (most.max(1) as f64).sqrt())
}

/// A bound on `‖K − K̃‖₂ ≤ maxᵢ Σⱼ|Eᵢⱼ|` (E symmetric): the answers of grid cell b are at
/// least the cells' gap from those of cell a, and beyond `radius` when dropped.
fn truncation_norm(grid: &AnswerGrid, radius: f64, n: usize, sf2: f64, ell: f64, k: &Rbf) -> f64 {
    let reach = ((radius + 12.0 * ell) / grid.cell).ceil() as usize + 1;
    let tail = n as f64 * sf2 * (-(radius + 12.0 * ell).powi(2) / (2.0 * ell * ell)).exp();
    let occupied: Vec<(usize, usize)> = (0..grid.rows)
        .flat_map(|r| (0..grid.cols).map(move |c| (c, r)))
        .filter(|&(c, r)| grid.start[r * grid.cols + c + 1] > grid.start[r * grid.cols + c])
        .collect();
    occupied
        .par_iter()
        .map(|&(c, r)| {
            let mut s = 0.0;
            for rb in r.saturating_sub(reach)..(r + reach + 1).min(grid.rows) {
                for cb in c.saturating_sub(reach)..(c + reach + 1).min(grid.cols) {
                    let kb = rb * grid.cols + cb;
                    let count = (grid.start[kb + 1] - grid.start[kb]) as f64;
                    if count > 0.0 {
                        let d = grid.cell_gap((c, r), (cb, rb)).max(radius);
                        s += count * k.at_sq_dist(d * d);
                    }
                }
            }
            s
        })
        .reduce(|| 0.0, f64::max)
        + tail
}

/// A bound on `‖k(x)‖₂` at any point x: `σf²·√(N·Σ_cells e^{−gap²/ℓ²})` over `g`'s cells
/// (ℓ, or larger where the answers spread far) around x's, N the most answers one holds.
fn kernel_norm_bound(g: &AnswerGrid, hyper: &GpHyper) -> f64 {
    let ell = hyper.length_scale;
    let most = g.max_count() as f64;
    let reach = (40.0 * ell / g.cell).ceil() as i64 + 1;
    let s = lattice_sum(g.cell, reach, |gap2| (-gap2 / (ell * ell)).exp());
    hyper.signal_var * (most * s).sqrt()
}

/// `Σ f(gap²)` over the cells of a lattice of side `cell` within `reach` cells of one,
/// `gap` a cell's least distance from it (0 for it and its eight neighbours).
pub(crate) fn lattice_sum(cell: f64, reach: i64, f: impl Fn(f64) -> f64) -> f64 {
    let mut s = 0.0;
    for i in -reach..=reach {
        for j in -reach..=reach {
            let gx = (i.unsigned_abs().saturating_sub(1)) as f64 * cell;
            let gy = (j.unsigned_abs().saturating_sub(1)) as f64 * cell;
            s += f(gx * gx + gy * gy);
        }
    }
    s
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The Chebyshev interpolation of one axis of a patch: `n` cells, `p` nodes (the cells
/// themselves when `p ≥ n`, exactly), in cell-index units from the first cell.
struct Axis {
    n: usize,
    p: usize,
    /// Node positions, cells from the first.
    nodes: Vec<f64>,
    /// The Lagrange basis at every cell, row-major `n × p`.
    basis: Vec<f64>,
    /// The same basis as an `n × p` matrix (column k: node k's basis at every cell).
    basis_m: Mat<f64>,
    /// The node pairs `a ≤ a'` of [`quadratic_forms`], and at every cell `r` their weights
    /// `w_{aa'}·φ_a(r)·φ_a'(r)` (a `pairs × n` matrix), for the axis in the y role.
    pairs: Vec<(usize, usize)>,
    psi_t: Mat<f64>,
}

impl Axis {
    fn new(n: usize, p: usize) -> Self {
        if p >= n {
            let mut basis = vec![0.0; n * n];
            (0..n).for_each(|i| basis[i * n + i] = 1.0);
            return Axis::with_basis(n, n, (0..n).map(|i| i as f64).collect(), basis);
        }
        let half = (n - 1) as f64 / 2.0;
        let nodes: Vec<f64> = (0..p)
            .map(|k| {
                half * (1.0 - ((2 * k + 1) as f64 * std::f64::consts::PI / (2 * p) as f64).cos())
            })
            .collect();
        let mut basis = vec![0.0; n * p];
        for c in 0..n {
            let u = c as f64;
            for k in 0..p {
                let mut v = 1.0;
                for j in 0..p {
                    if j != k {
                        v *= (u - nodes[j]) / (nodes[k] - nodes[j]);
                    }
                }
                basis[c * p + k] = v;
            }
        }
        Axis::with_basis(n, p, nodes, basis)
    }

    fn with_basis(n: usize, p: usize, nodes: Vec<f64>, basis: Vec<f64>) -> Self {
        let pairs: Vec<(usize, usize)> = (0..p).flat_map(|a| (a..p).map(move |b| (a, b))).collect();
        let basis_m = Mat::from_fn(n, p, |c, k| basis[c * p + k]);
        let psi_t = Mat::from_fn(pairs.len(), n, |k, r| {
            let (a, ap) = pairs[k];
            let w = if a == ap { 1.0 } else { 2.0 };
            w * basis[r * p + a] * basis[r * p + ap]
        });
        Axis {
            n,
            p,
            nodes,
            basis,
            basis_m,
            pairs,
            psi_t,
        }
    }

    /// The interpolant's largest error over the cells for factors `at_cells` (n) given
    /// their values `at_nodes` (p).
    fn error(&self, at_cells: &[f64], at_nodes: &[f64]) -> f64 {
        self.basis
            .chunks_exact(self.p)
            .zip(at_cells)
            .map(|(b, c)| (b.iter().zip(at_nodes).map(|(x, y)| x * y).sum::<f64>() - c).abs())
            .fold(0.0, f64::max)
    }
}

/// `φ(x)ᵀ M φ(x)` at every cell of a patch (row-major `ny.n × nx.n`, into `f.qt`), with
/// φ = φy ⊗ φx and M (symmetric) indexed `(a·px + b, a'·px + b')` (a, a' over y nodes,
/// b, b' over x): with `G_{aa'}(c) = φx(c)ᵀ M_{aa'} φx(c)` (M's px×px blocks; symmetric in
/// a, a'), the form is `Σ_{a≤a'} w_{aa'}·φy_a(r)·φy_a'(r)·G_{aa'}(c)` (w = 1 on the
/// diagonal, 2 off it): two matrix products and a contraction.
fn quadratic_forms(m: &[f64], ay: &Axis, ax: &Axis, f: &mut Forms) {
    let (py, px, nc) = (ay.p, ax.p, ax.n);
    let p = py * px;
    let np = ay.pairs.len();
    // M̃[b, (pair, b')] = M[a·px + b, a'·px + b']: a piece of M's column a'·px + b'.
    f.mt.clear();
    for &(a, ap) in &ay.pairs {
        for bp in 0..px {
            let col = (ap * px + bp) * p;
            f.mt.extend_from_slice(&m[col + a * px..col + (a + 1) * px]);
        }
    }
    product_in(
        &mut f.u,
        ax.basis_m.as_ref(),
        MatRef::from_column_major_slice(&f.mt, px, np * px),
    );
    // Gᵗ[c, pair] = Σ_b' U[c, (pair, b')]·φx_b'(c).
    f.gt.clear();
    f.gt.resize(nc * np, 0.0);
    for (k, g) in f.gt.chunks_exact_mut(nc).enumerate() {
        for bp in 0..px {
            let uc = &f.u[(k * px + bp) * nc..][..nc];
            let fx = ax.basis_m.col_as_slice(bp);
            for c in 0..nc {
                g[c] += uc[c] * fx[c];
            }
        }
    }
    // Qᵗ (nc × nr, column-major) is the row-major form.
    product_in(
        &mut f.qt,
        MatRef::from_column_major_slice(&f.gt, nc, np),
        ay.psi_t.as_ref(),
    );
}

/// `a·b` into `buf` (column-major; its room kept from one product to the next).
fn product_in(buf: &mut Vec<f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    let (m, n) = (a.nrows(), b.ncols());
    buf.clear();
    buf.resize(m * n, 0.0);
    faer::linalg::matmul::matmul(
        MatMut::from_column_major_slice_mut(buf.as_mut_slice(), m, n),
        Accum::Replace,
        a,
        b,
        1.0,
        Par::Seq,
    );
    crate::simd::clear_upper_vector_state();
}

/// The buffers of [`quadratic_forms`]: `M̃`, `U`, `Gᵗ` and the forms `Qᵗ`.
#[derive(Default)]
struct Forms {
    mt: Vec<f64>,
    u: Vec<f64>,
    gt: Vec<f64>,
    qt: Vec<f64>,
}

/// The buffers of a band's patches (their sizes change from patch to patch, their room
/// stays): `B̃` over a group's union and over a patch's answers, the x factors of a patch's
/// answers at the cells (a column an answer), at the nodes, and the interpolant there,
/// each answer's largest x factor and interpolation error, `Ĉᵀ`, `B̃Ĉ` and `M`.
#[derive(Default)]
struct Scratch {
    union: Vec<f64>,
    bnn: Vec<f64>,
    xcells: Vec<f64>,
    xnodes: Vec<f64>,
    xfit: Vec<f64>,
    xmax: Vec<f64>,
    xerr: Vec<f64>,
    chat: Vec<f64>,
    bc: Vec<f64>,
    m: Vec<f64>,
    tmp: Vec<f64>,
}

/// The variance of a local model at every cell of `grid` into `variance` (row-major),
/// with the bound of the module docs; returns the largest bound on `|Δσ²|` and the mean
/// number of answers a patch interpolated.
#[allow(clippy::too_many_arguments)]
pub(crate) fn predict_variance(
    data: &TrainingSet,
    hyper: &GpHyper,
    time_weights: &[f64],
    min_noise: f64,
    fit: &LocalFit,
    radii: &[f64],
    grid: &GridSpec,
    tolerance: f64,
    variance: &mut [f64],
    progress: Option<&(dyn Fn(u64) + Sync)>,
) -> Result<(f64, f64)> {
    let (w, h) = (grid.width(), grid.height());
    let patch = patch_cells(grid);
    let (sf2, ell2) = (hyper.signal_var, hyper.length_scale * hyper.length_scale);
    // Beyond the interpolant's radius plus 12ℓ an answer's kernel is below e^{-72}·σf²:
    // those answers are counted all together at that distance.
    let reach =
        (hyper.kernel().radius_for(fit.delta / sf2) + 12.0 * hyper.length_scale).min(fit.radius);
    let ctx = Context {
        data,
        hyper,
        time_weights,
        fit,
        radii,
        grid,
        tolerance,
        min_noise,
        shifted_noise: (min_noise - fit.truncation_norm).max(f64::MIN_POSITIVE),
        reach,
        far: data.len() as f64 * (sf2 * (-reach * reach / (2.0 * ell2)).exp()).powi(2),
    };
    let bands = variance
        .par_chunks_mut(patch * w)
        .enumerate()
        .map_init(
            || BandState::new(data.len()),
            |state, (py, band)| -> Result<(f64, usize, usize)> {
                let r0 = py * patch;
                let r1 = (r0 + patch).min(h);
                state.new_band();
                let (mut worst, mut near, mut patches): (f64, usize, usize) = (0.0, 0, 0);
                for g0 in (0..w).step_by(patch * GROUP) {
                    let group: Vec<std::ops::Range<usize>> = (g0..(g0 + patch * GROUP).min(w))
                        .step_by(patch)
                        .map(|c0| c0..(c0 + patch).min(w))
                        .collect();
                    for (b, n) in ctx.group_variance(r0..r1, &group, band, state)? {
                        worst = worst.max(b);
                        near += n;
                        patches += 1;
                    }
                    if let Some(p) = progress {
                        p(((r1 - r0) * (group.last().map_or(g0, |c| c.end) - g0)) as u64);
                    }
                }
                Ok((worst, near, patches))
            },
        )
        .collect::<Result<Vec<_>>>()?;
    let worst = bands.iter().map(|b| b.0).fold(0.0, f64::max);
    let near: usize = bands.iter().map(|b| b.1).sum();
    let patches: usize = bands.iter().map(|b| b.2).sum();
    Ok((worst, near as f64 / patches.max(1) as f64))
}

/// The side of a patch in cells: [`PATCH_M`] rounded to whole cells, at most a tile.
pub(crate) fn patch_cells(grid: &GridSpec) -> usize {
    ((PATCH_M / grid.resolution()).round() as usize).clamp(1, TILE)
}

struct Context<'a> {
    data: &'a TrainingSet,
    hyper: &'a GpHyper,
    time_weights: &'a [f64],
    fit: &'a LocalFit,
    radii: &'a [f64],
    grid: &'a GridSpec,
    tolerance: f64,
    /// σn,min², the smallest diagonal noise term: `λmin(K + D) ≥ σn,min²`.
    min_noise: f64,
    /// `σn,min² − ‖E‖₂ ≤ λmin(K̃ + D)`.
    shifted_noise: f64,
    /// A patch bounds the kernel of each answer within this distance of it one by one.
    reach: f64,
    /// The bound on `Σ k̄²` over all the answers beyond `reach`.
    far: f64,
}

/// Patches of a band taken together: their answers' `B̃` is read off the selected inverse
/// once for the group.
const GROUP: usize = 4;

/// One axis of an answer's kernel at a patch: its factors at the cells (the distances
/// `d0 + c·h`), their largest, and at the nodes of each order tried, with the
/// interpolant's error there.
struct AxisFactors {
    d0: f64,
    h: f64,
    cells: Vec<f64>,
    max: f64,
    nodes: Vec<(usize, Vec<f64>, f64)>,
}

impl AxisFactors {
    /// At the `n` distances `d0 + c·h` (c = 0..n).
    fn new(k: &Rbf, d0: f64, h: f64, n: usize) -> Self {
        let mut cells = Vec::with_capacity(n);
        k.axis_factors(d0, h, n, &mut cells);
        let max = cells.iter().copied().fold(0.0, f64::max);
        AxisFactors {
            d0,
            h,
            cells,
            max,
            nodes: Vec::new(),
        }
    }

    /// The factors at `axis`'s nodes and the interpolant's largest error at the cells.
    fn at(&mut self, k: &Rbf, axis: &Axis) -> (&[f64], f64) {
        let (d0, h) = (self.d0, self.h);
        let i = match self.nodes.iter().position(|e| e.0 == axis.p) {
            Some(i) => i,
            None => {
                let g: Vec<f64> = axis
                    .nodes
                    .iter()
                    .map(|u| k.axis_factor(d0 + u * h))
                    .collect();
                let e = axis.error(&self.cells, &g);
                self.nodes.push((axis.p, g, e));
                self.nodes.len() - 1
            }
        };
        let e = &self.nodes[i];
        (&e.1, e.2)
    }
}

/// What a band's patches share: the y factors of each answer (the band's rows are every
/// patch's), the interpolation axes, and scratch (one a thread, from band to band).
struct BandState {
    /// Answer → its y factors in `y` (`u32::MAX`: none yet this band).
    y_of: Vec<u32>,
    y: Vec<(usize, AxisFactors)>,
    axes: Vec<Axis>,
    /// Answer → its place in the group's union (valid for the answers of the union).
    slot: Vec<u32>,
    cand: Vec<usize>,
    s: Scratch,
    forms: Forms,
}

impl BandState {
    fn new(n: usize) -> Self {
        BandState {
            y_of: vec![u32::MAX; n],
            y: Vec::new(),
            axes: Vec::new(),
            slot: vec![0; n],
            cand: Vec::new(),
            s: Scratch::default(),
            forms: Forms::default(),
        }
    }

    /// A new band: the y factors of the last are forgotten.
    fn new_band(&mut self) {
        for (i, _) in self.y.drain(..) {
            self.y_of[i] = u32::MAX;
        }
    }

    /// The axis of `n` cells and order `p` (made once a thread).
    fn axis(&mut self, n: usize, p: usize) -> usize {
        let p = p.min(n);
        match self.axes.iter().position(|a| a.n == n && a.p == p) {
            Some(i) => i,
            None => {
                self.axes.push(Axis::new(n, p));
                self.axes.len() - 1
            }
        }
    }
}

impl Context<'_> {
    /// The answers a patch interpolates, and the bound on the sum of the squared kernels of
    /// every other: those within `reach` one by one, the rest together at that distance.
    fn near(&self, pbox: &TileBox, cand: &mut Vec<usize>) -> (Vec<usize>, f64) {
        let pts = self.data.points();
        let (sf2, ell2) = (
            self.hyper.signal_var,
            self.hyper.length_scale * self.hyper.length_scale,
        );
        self.fit.grid.within(pts, bounds(pbox), self.reach, cand);
        let mut near = Vec::new();
        let mut rest2 = self.far;
        for &i in cand.iter() {
            if pbox.within(pts[i], self.radii[i]) {
                near.push(i);
            } else {
                let d = pbox.distance(pts[i]);
                rest2 += (sf2 * self.time_weights[i] * (-d * d / (2.0 * ell2)).exp()).powi(2);
            }
        }
        (near, rest2)
    }

    /// The variance of a group of patches of one band (rows `rows`, each patch's columns
    /// in `group`) into the band (whose row 0 is the patches' first); per patch, its
    /// largest bound on `|Δσ²|` and how many answers it interpolated.
    fn group_variance(
        &self,
        rows: std::ops::Range<usize>,
        group: &[std::ops::Range<usize>],
        band: &mut [f64],
        state: &mut BandState,
    ) -> Result<Vec<(f64, usize)>> {
        let (data, grid, fit) = (self.data, self.grid, self.fit);
        let pts = data.points();
        let boxes: Vec<TileBox> = group
            .iter()
            .map(|cols| TileBox::new(grid, rows.clone(), cols.clone()))
            .collect();
        let nears: Vec<(Vec<usize>, f64)> = boxes
            .iter()
            .map(|b| self.near(b, &mut state.cand))
            .collect();
        // B̃ over the union of the group's answers, from the selected inverse: column by
        // column in the factor's order, each column's rows found by a forward search (NaN
        // where a pair is off the pattern: no single patch takes such a pair).
        let mut union: Vec<usize> = nears.iter().flat_map(|n| n.0.iter().copied()).collect();
        let b_union = &mut state.s.union;
        b_union.clear();
        let mut m = 0;
        if !union.is_empty() {
            let factor = fit.factor.as_ref().ok_or_else(|| {
                Error::Numerical("the local model grew since its fit: fit it again".to_string())
            })?;
            union.sort_unstable_by_key(|&i| factor.inv[i]);
            union.dedup();
            m = union.len();
            b_union.resize(m * m, 0.0);
            for (u, &i) in union.iter().enumerate() {
                state.slot[i] = u as u32;
            }
            for b in 0..m {
                let mut column = factor.column(union[b]);
                for a in b..m {
                    let v = column.at(factor, union[a]).unwrap_or(f64::NAN);
                    b_union[a + b * m] = v;
                    b_union[b + a * m] = v;
                }
            }
        }

        let mut out = Vec::with_capacity(group.len());
        for (cols, (near, rest2)) in group.iter().zip(nears) {
            let slots: Vec<usize> = near.iter().map(|&i| state.slot[i] as usize).collect();
            let ns = near.len();
            let (b_union, bnn) = (&state.s.union, &mut state.s.bnn);
            bnn.clear();
            for &sb in &slots {
                let from = &b_union[sb * m..(sb + 1) * m];
                bnn.extend(slots.iter().map(|&sa| from[sa]));
            }
            if let Some((a, b)) = (0..ns).find_map(|b| {
                bnn[b * ns..(b + 1) * ns]
                    .iter()
                    .position(|v| v.is_nan())
                    .map(|a| (a, b))
            }) {
                let (p, q) = (pts[near[a]], pts[near[b]]);
                return Err(Error::Numerical(format!(
                    "answers {} and {} are {:.1} m apart, beyond the sparse pattern's {:.1} m",
                    near[a],
                    near[b],
                    (p[0] - q[0]).hypot(p[1] - q[1]),
                    fit.radius
                )));
            }
            out.push(self.patch_variance(rows.clone(), cols.clone(), &near, rest2, band, state));
        }
        Ok(out)
    }

    /// One patch's variance into the band (whose row 0 is the patch's first), given the
    /// answers it interpolates (`near`), the bound on the others' squared kernels and `B̃`
    /// over `near` (in `state.s.bnn`); returns its largest bound on `|Δσ²|` and how many answers it
    /// interpolated.
    #[allow(clippy::too_many_arguments)]
    fn patch_variance(
        &self,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
        near: &[usize],
        rest2: f64,
        band: &mut [f64],
        state: &mut BandState,
    ) -> (f64, usize) {
        let (data, hyper, grid, fit) = (self.data, self.hyper, self.grid, self.fit);
        let (sf2, res) = (hyper.signal_var, grid.resolution());
        let w = grid.width();
        let (nr, nc) = (rows.len(), cols.len());
        let pts = data.points();
        let k = hyper.kernel();
        let write = |band: &mut [f64], vals: &[f64]| {
            for rr in 0..nr {
                let o = rr * w + cols.start;
                band[o..o + nc].copy_from_slice(&vals[rr * nc..(rr + 1) * nc]);
            }
        };
        let (sn, sn2) = (self.shifted_noise.sqrt(), self.shifted_noise);
        // |kᵀ(B − B̃)k| ≤ ‖k‖²·‖E‖/(σn²·(σn² − ‖E‖)).
        let truncation =
            fit.kernel_norm * fit.kernel_norm * fit.truncation_norm / (self.min_noise * sn2);
        if near.is_empty() {
            let e = rest2.sqrt();
            write(band, &vec![sf2; nr * nc]);
            return (truncation + e * e / sn2, 0);
        }
        // Axis factors at the cells and at the nodes; the order grows until the
        // interpolant's share of the bound is below τ/2 at the largest quadratic form.
        let (x0, y0) = (grid.col_x(cols.start), grid.row_y(rows.start));
        let interp = |e: f64, q: f64| 2.0 * e * q.max(0.0).sqrt() / sn + e * e / sn2;
        let ns = near.len();
        {
            let s = &mut state.s;
            s.xcells.clear();
            s.xmax.clear();
            for &i in near {
                k.axis_factors(x0 - pts[i][0], res, nc, &mut s.tmp);
                s.xmax.push(s.tmp.iter().copied().fold(0.0, f64::max));
                s.xcells.extend_from_slice(&s.tmp);
            }
        }
        // Each axis's order grows on its own, the one whose error is the larger share first
        // (along a street one axis's kernels are steep across the patch, the other's flat).
        let (mut ox, mut oy) = (ORDER_START, ORDER_START);
        let mut x_made = usize::MAX;
        let (iy, ix, e) = loop {
            let ix = state.axis(nc, ox);
            let iy = state.axis(nr, oy);
            let (ax, ay, s) = (&state.axes[ix], &state.axes[iy], &mut state.s);
            let (px, p) = (ax.p, ay.p * ax.p);
            // The x factors at the nodes, and the interpolant's largest error at the cells
            // (one product for every answer of the patch), unless this x axis has them.
            if x_made != ix {
                x_made = ix;
                s.xnodes.clear();
                for &i in near {
                    let d0 = x0 - pts[i][0];
                    s.xnodes
                        .extend(ax.nodes.iter().map(|u| k.axis_factor(d0 + u * res)));
                }
                product_in(
                    &mut s.xfit,
                    ax.basis_m.as_ref(),
                    MatRef::from_column_major_slice(&s.xnodes, px, ns),
                );
                s.xerr.clear();
                s.xerr
                    .extend(s.xfit.chunks_exact(nc).zip(s.xcells.chunks_exact(nc)).map(
                        |(f, c)| {
                            f.iter()
                                .zip(c)
                                .map(|(f, c)| (f - c).abs())
                                .fold(0.0, f64::max)
                        },
                    ));
            }
            let mut e2 = rest2;
            let (mut e2x, mut e2y) = (0.0, 0.0);
            // Ĉᵀ: a column an answer.
            s.chat.clear();
            s.chat.resize(p * ns, 0.0);
            for (j, &i) in near.iter().enumerate() {
                let q = pts[i];
                let (gxmax, ex) = (s.xmax[j], s.xerr[j]);
                let gx = &s.xnodes[j * px..(j + 1) * px];
                if state.y_of[i] == u32::MAX {
                    state.y_of[i] = state.y.len() as u32;
                    state.y.push((i, AxisFactors::new(&k, y0 - q[1], -res, nr)));
                }
                let fy = &mut state.y[state.y_of[i] as usize].1;
                let gymax = fy.max;
                let (gy, ey) = fy.at(&k, ay);
                let sw = sf2 * self.time_weights[i];
                let (esx, esy) = (sw * ex * gymax, sw * (gxmax + ex) * ey);
                e2 += (esx + esy) * (esx + esy);
                e2x += esx * esx;
                e2y += esy * esy;
                let col = &mut s.chat[j * p..(j + 1) * p];
                for a in 0..ay.p {
                    let ya = sw * gy[a];
                    for b in 0..px {
                        col[a * px + b] = ya * gx[b];
                    }
                }
            }
            let e = e2.sqrt();
            let x_done = ax.p >= nc || ox >= ORDER_MAX;
            let y_done = ay.p >= nr || oy >= ORDER_MAX;
            // kᵀB̃k ≤ σf²/(1 − ‖E‖/σn²) bounds every quadratic form here.
            if interp(e, sf2 * self.min_noise / sn2) <= 0.5 * self.tolerance || (x_done && y_done) {
                break (iy, ix, e);
            }
            if (e2x >= e2y && !x_done) || y_done {
                ox += 2;
            } else {
                oy += 2;
            }
        };
        // M = Ĉᵀ B̃ Ĉ.
        let (ax, ay, s) = (&state.axes[ix], &state.axes[iy], &mut state.s);
        let p = ay.p * ax.p;
        let chat = MatRef::from_column_major_slice(&s.chat, p, ns);
        product_in(
            &mut s.bc,
            MatRef::from_column_major_slice(&s.bnn, ns, ns),
            chat.transpose(),
        );
        product_in(
            &mut s.m,
            chat,
            MatRef::from_column_major_slice(&s.bc, ns, p),
        );
        quadratic_forms(&s.m, ay, ax, &mut state.forms);
        let mut worst: f64 = 0.0;
        for (rr, q) in state.forms.qt.chunks_exact(nc).enumerate() {
            let o = rr * w + cols.start;
            for (v, &q) in band[o..o + nc].iter_mut().zip(q) {
                worst = worst.max(truncation + interp(e, q));
                *v = (sf2 - q).max(0.0);
            }
        }
        (worst, ns)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::{GpHyper, GpModel, PredictMode, TrainingSet};
    use crate::GridSpec;

    /// Answers every 3 m along streets 30 m apart over a `side` m square, `passes` times
    /// (each pass shifted and jittered by up to ½ m), and `isolated` lone answers anywhere,
    /// a third of them crowd.
    pub(crate) fn streets(side: f64, passes: usize, isolated: usize, seed: u64) -> TrainingSet {
        let mut s = seed;
        let mut rnd = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut pts, mut ys) = (Vec::new(), Vec::new());
        for _ in 0..passes {
            let mut street = 15.0;
            while street < side {
                let shift = 3.0 * rnd();
                let mut t = shift;
                while t < side {
                    for p in [[t, street], [street, t]] {
                        pts.push([p[0] + rnd() - 0.5, p[1] + rnd() - 0.5]);
                        ys.push(if rnd() < 0.33 { 1.0 } else { 0.0 });
                    }
                    t += 3.0;
                }
                street += 30.0;
            }
        }
        for _ in 0..isolated {
            pts.push([side * rnd(), side * rnd()]);
            ys.push(if rnd() < 0.33 { 1.0 } else { 0.0 });
        }
        TrainingSet::new(pts, ys).unwrap()
    }

    /// About 2,000 answers each: one pass over a street grid with lone answers between
    /// the streets, and eleven passes over three streets (clustered); the local model
    /// against the exact GP (the dense fit, its compact path at τ = 1e-11), over a window
    /// that holds streets, crossings and the blocks between.
    #[test]
    fn the_local_model_is_within_its_bound_of_the_exact_gp() {
        for (side, passes, isolated, window) in [
            (300.0, 1, 200, [130.0, 128.0]),
            (90.0, 11, 20, [25.0, 22.0]),
        ] {
            let data = streets(side, passes, isolated, 7 + passes as u64);
            let hyper = GpHyper::default();
            let tol = 1e-6;
            let grid = GridSpec::new(200, 180, 0.1, window).unwrap();
            let t = std::time::Instant::now();
            let local = GpModel::fit_local(&data, hyper, tol).unwrap();
            let fit_ms = t.elapsed().as_secs_f64() * 1e3;
            let t = std::time::Instant::now();
            let l = local
                .predict_grid(&grid, PredictMode::Compact { tolerance: tol }, None)
                .unwrap();
            let pred_ms = t.elapsed().as_secs_f64() * 1e3;
            let exact = GpModel::fit(&data, hyper).unwrap();
            let e = exact
                .predict_grid(&grid, PredictMode::Compact { tolerance: 1e-11 }, None)
                .unwrap();
            let worst = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max)
            };
            let (dm, dv) = (worst(&l.mean, &e.mean), worst(&l.variance, &e.variance));
            let b = l.bounds.unwrap();
            println!(
                "{} answers ({passes} passes, {isolated} lone): local fit {fit_ms:.0} ms, predict {pred_ms:.0} ms ({:?}); |Δμ| {dm:.2e} (bound {:.2e}), |Δσ²| {dv:.2e} (bound {:.2e})",
                data.len(),
                local.local_solve(),
                b[0],
                b[1]
            );
            // The reference itself is within 1e-11 in μ and σ (2e-11 in σ²).
            assert!(b[0] <= tol && b[1] <= tol, "bounds {b:?} above τ {tol}");
            assert!(dm <= b[0] + 1e-11, "|Δμ| {dm:e} above its bound {:e}", b[0]);
            assert!(
                dv <= b[1] + 2e-11,
                "|Δσ²| {dv:e} above its bound {:e}",
                b[1]
            );
            // Not a bound met by predicting the prior: the window holds crowd and data.
            assert!(e.variance.iter().any(|v| *v < 0.5 * hyper.signal_var));
        }
    }
}
