//! A predicted layer kept up to date answer by answer: after [`GpModel::extend`] the mean
//! moves by `c·k_post(q)` and the variance by `−k_post(q)²/s`, with
//! `k_post(q) = σf²·Σᵢ γᵢ·exp(−|q − xᵢ|²/2ℓ²)` (`γ = w·(−b, 1)`, w the time weights at
//! the prediction time). Only the 32×32 tiles where that can matter are touched: like
//! nav2's `updateBounds`, an update grows a dirty window and recomputes only inside it.
//!
//! # The bound
//!
//! A layer made by [`GpModel::predict_grid`] with tolerance τ is within τ of the exact
//! posterior in μ and σ (the compact path's guarantee). Each tile then keeps a budget of
//! τ, in μ and in σ² apart, for what incremental updates leave out:
//!
//! * per answer i, terms with `σf²·|γᵢ|·exp(−d²/2ℓ²) ≤ η = τ/(10⁶·(n+1))` are left out
//!   (at most `(n+1)·η` per cell), which gives each answer a radius;
//! * a tile whose bound `U = σf²·Σᵢ|γᵢ|·exp(−d(tile, xᵢ)²/2ℓ²)` keeps it within budget
//!   (`|c|·U` in μ, `U²/s` in σ²) is left as it is and charged `|c|·U` and `U²/s`;
//! * any other tile is updated cell by cell and charged what the left-out terms allow;
//! * a tile whose charges would pass τ is re-predicted from the model (charges reset).
//!
//! So a live layer stays within τ + τ = 2τ of the exact posterior, and within 3τ of a batch
//! prediction at tolerance τ. With τ = 0 (the exact mode) every tile that any term reaches
//! is updated with every term: equal to a batch computation to rounding.

use super::{Extension, GpLayer, GpModel, PredictMode, TILE, TileBox, TileScratch};
use crate::{GridSpec, Result};
use rayon::prelude::*;

/// What an update does to a tile.
pub(crate) enum Action {
    /// Nothing: what the update would change is charged to the tile's budget.
    Skip,
    /// The change, from the answers whose terms reach the tile (places in
    /// [`ExtensionPlan::answers`]).
    Update(Vec<usize>),
    /// A new prediction from the model.
    Repredict,
}

/// A layer on the host with each tile's spent budget, and the time it was predicted at.
#[derive(Debug, Clone)]
pub(crate) struct HostLayer {
    /// The mean and variance.
    pub(crate) layer: GpLayer,
    /// The prediction time.
    pub(crate) at: f64,
    /// τ, the bound the layer is kept within (0: exact).
    pub(crate) tolerance: f64,
    /// Per tile (row-major over ⌈h/32⌉ × ⌈w/32⌉): the μ and σ² bounds spent so far.
    spent: Vec<[f64; 2]>,
    /// Whether `layer.variance` is behind `layer.mean` (after [`HostLayer::advance_mean`]).
    variance_stale: bool,
    /// Per tile: whether any answer reaches it (elsewhere the layer is the prior exactly,
    /// so time moving on changes nothing there).
    support: Vec<bool>,
    /// The mean's drift since each tile was predicted (see [`HostLayer::advance_mean`]).
    mean_drift: MeanDrift,
    /// The bounds of the prediction this layer was made from (a local model's).
    base_bounds: Option<[f64; 2]>,
    /// The variance's drift bound (see [`HostLayer::advance_both`]).
    var: VarDrift,
}

/// What the variance of a dense model is made of, answer by answer: `σ² = σf² −
/// σf⁴·Σᵢⱼ sᵢ(q)·sⱼ(q)·Mᵢⱼ` with `sᵢ(q) = exp(−|q − xᵢ|²/2ℓ²)` and `Mᵢⱼ = wᵢwⱼBᵢⱼ` (w the
/// time weights at the prediction time, B = (K + Σ)⁻¹).
#[derive(Debug, Clone)]
pub(crate) struct VarAccount {
    points: Vec<[f64; 2]>,
    /// M, row-major (symmetric).
    m: Vec<f64>,
}

impl VarAccount {
    /// A dense model's account; `None` for a local one (no inverse to read).
    fn of(model: &GpModel) -> Option<Self> {
        let n = model.data().len();
        let b = model.inverse();
        if model.is_local() || b.nrows() != n || b.ncols() != n {
            return None;
        }
        let w = model.time_weights();
        let mut m = vec![0.0; n * n];
        m.par_chunks_mut(n.max(1)).enumerate().for_each(|(i, row)| {
            // B is symmetric: its column i is row i.
            for (j, v) in row.iter_mut().enumerate() {
                *v = w[i] * w[j] * b[(j, i)];
            }
        });
        Some(VarAccount {
            points: model.data().points().to_vec(),
            m,
        })
    }

    /// Per answer of either account (`old` less its `retired` oldest, then new ones after
    /// its `kept`): its point and `σf⁴·Rᵢ` (`sf4` = σf⁴), with `Rᵢ ≥ Σⱼ |M'ᵢⱼ − Mᵢⱼ|·sⱼ(q)`
    /// over both accounts' answers j for every q where answer i's term is scattered. Then
    /// `|σ'²(q) − σ²(q)| ≤ σf⁴·Σᵢⱼ sᵢ(q)·|ΔMᵢⱼ|·sⱼ(q) ≤ σf⁴·Σᵢ sᵢ(q)·Rᵢ`: the variance's
    /// drift, scattered as the mean's is. i's term is scattered within `rᵢ`, the radius
    /// where `σf⁴·Σⱼ|ΔMᵢⱼ|·sᵢ` falls to η (beyond it, at most η a cell, the floor's), so
    /// there `sⱼ(q) ≤ exp(−max(0, |xᵢ − xⱼ| − rᵢ)²/2ℓ²)`, which `Rᵢ` weighs each term by.
    fn changes(
        &self,
        new: &VarAccount,
        retired: usize,
        kept: usize,
        kernel: &crate::kernel::Rbf,
        sf4: f64,
    ) -> Vec<([f64; 2], f64)> {
        let (n0, n1) = (self.points.len(), new.points.len());
        // Row i of |ΔM| as (point of j, |ΔMᵢⱼ|): the old row `a` (an old index) and the
        // new row `i` (a new index), either absent.
        let row_terms =
            |a: Option<usize>, i: Option<usize>, visit: &mut dyn FnMut([f64; 2], f64)| {
                let old = a.map(|a| &self.m[a * n0..(a + 1) * n0]);
                if let Some(old) = old {
                    for (p, v) in self.points[..retired].iter().zip(old) {
                        visit(*p, v.abs());
                    }
                }
                for j in 0..n1 {
                    let before = match (old, j < kept) {
                        (Some(old), true) => old[retired + j],
                        _ => 0.0,
                    };
                    let now = i.map_or(0.0, |i| new.m[i * n1 + j]);
                    visit(new.points[j], (now - before).abs());
                }
            };
        let bound = |p: [f64; 2], a: Option<usize>, i: Option<usize>| {
            let mut loose = 0.0;
            row_terms(a, i, &mut |_, d| loose += d);
            if sf4 * loose <= DRIFT_ETA {
                return (p, sf4 * loose);
            }
            let r = kernel.radius_for(DRIFT_ETA / (sf4 * loose));
            let mut damped = 0.0;
            row_terms(a, i, &mut |q, d| {
                if d > 0.0 {
                    let dist = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
                    damped += d * kernel.axis_factor((dist - r).max(0.0));
                }
            });
            (p, sf4 * damped)
        };
        (0..retired + n1)
            .into_par_iter()
            .map(|u| {
                if u < retired {
                    bound(self.points[u], Some(u), None)
                } else {
                    let i = u - retired;
                    bound(new.points[i], (i < kept).then_some(retired + i), Some(i))
                }
            })
            .collect()
    }
}

/// The smallest term the drift bound carries, in μ: an answer's term `σf²·|δ|·k` below it
/// is left out and counted in the floor instead (so each advance adds at most
/// `answers × DRIFT_ETA` there, far below the compact path's τ = 1e-6).
pub const DRIFT_ETA: f64 = 1e-13;

/// Per tile, a bound on how far a quantity (the mean, the variance) has moved since the
/// tile was last predicted: the terms scattered to it ([`scatter_drift`]) and what the
/// scatter leaves out at every cell (the floor), since then.
#[derive(Debug, Clone)]
struct TileDrift {
    drift: Vec<f64>,
    /// What the drift leaves out at every cell, summed over the advances, and its value
    /// when each tile was last predicted.
    floor: f64,
    floor_at: Vec<f64>,
}

impl TileDrift {
    fn new(tiles: usize) -> Self {
        TileDrift {
            drift: vec![0.0; tiles],
            floor: 0.0,
            floor_at: vec![0.0; tiles],
        }
    }

    /// Adds `changes` (point, δ ≥ 0) to each tile's drift.
    fn add(
        &mut self,
        grid: &GridSpec,
        model: &GpModel,
        changes: impl Iterator<Item = ([f64; 2], f64)>,
    ) {
        self.floor += scatter_drift(&mut self.drift, grid, model, changes);
    }

    /// Tile `t`'s bound on how far the quantity has moved since it was predicted.
    fn moved(&self, t: usize) -> f64 {
        self.drift[t] + (self.floor - self.floor_at[t])
    }

    /// Whether no term reached tile `t` since it was predicted.
    fn still(&self, t: usize) -> bool {
        self.drift[t] == 0.0
    }

    /// Tile `t` was predicted again: its drift starts afresh.
    fn reset(&mut self, t: usize) {
        self.drift[t] = 0.0;
        self.floor_at[t] = self.floor;
    }
}

/// The errors of one prediction of a layer, for the drift bounds: the mean's, the
/// tolerance τ of its mode, and the variance's (beyond τ: the device's f32 error).
#[derive(Debug, Clone, Copy)]
pub(crate) struct PredictionError {
    pub(crate) mean: f64,
    pub(crate) tau: f64,
    pub(crate) variance: f64,
}

/// The variance's drift bound, tile by tile, for a layer whose cost map reads the
/// deviation (κ ≠ 0) and that skips tiles as time passes: the account of the dense model
/// the variance last followed (kept only once an update of both is asked for; `None`
/// after any other change of the variance), each tile's drift since it was predicted,
/// and its least variance then. The host's [`HostLayer`] and the device's layers keep one
/// each.
#[derive(Debug, Clone)]
pub(crate) struct VarDrift {
    account: Option<VarAccount>,
    tiles: TileDrift,
    least: Vec<f64>,
}

impl VarDrift {
    pub(crate) fn new(tiles: usize) -> Self {
        VarDrift {
            account: None,
            tiles: TileDrift::new(tiles),
            least: vec![0.0; tiles],
        }
    }

    /// The variance changed otherwise than by [`VarDrift::marks`]' tiles: no account.
    pub(crate) fn forget(&mut self) {
        self.account = None;
    }

    /// Which tiles to predict again, mean and variance, to bring a layer to `model` (the
    /// model it last followed less its `retired` oldest answers, then new ones) so that
    /// no skipped tile's fused value `clamp(μ + κσ, 0, 1)` (κ = `risk`) moves by its
    /// `allowance`: a tile whose mean's error bound `eμ` ([`MeanDrift::error`], `mean`
    /// bringing the mean's account along) and deviation's `eσ = s + min(√D, D/(σ_least −
    /// s))` give `eμ + |κ|·eσ ≥ allowance[t]`, with `s = 2τ + √spent_σ²`, D the variance's
    /// drift ([`VarAccount::changes`], with its floor) plus twice the variance's error of a
    /// prediction, σ_least the tile's least σ when last predicted less that error
    /// (`|σ − σ'| ≤ |σ² − σ'²|/(σ + σ')`, and `≤ √|σ² − σ'²|`). Every tile where there is no
    /// account yet (the first such update) or the answers are out of order. Returns the
    /// marks and the new model's account, for [`VarDrift::follow`] once predicted; `None`
    /// for a local model (no inverse to account for).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn marks(
        &mut self,
        mean: &mut MeanDrift,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: &[f64],
        risk: f64,
        spent: &[[f64; 2]],
        support: &[bool],
        error: PredictionError,
    ) -> Option<(Vec<bool>, VarAccount)> {
        let new = VarAccount::of(model)?;
        let tiles = spent.len();
        // The variance's account must be of the answers the mean's is.
        let aligned = self.account.take().filter(|v| {
            v.points.len() == mean.points().count()
                && v.points.iter().zip(mean.points()).all(|(p, q)| p == q)
        });
        let allowance = aligned.is_some().then_some(allowance);
        let update = match (aligned, mean.bound(model, grid, retired, allowance)) {
            (Some(old), Some((allowance, kept))) => {
                let sf2 = model.hyper().signal_var;
                let changes = old.changes(&new, retired, kept, &model.hyper().kernel(), sf2 * sf2);
                self.tiles.add(grid, model, changes.into_iter());
                (0..tiles)
                    .map(|t| {
                        if mean.still(t) && self.tiles.still(t) && !support[t] {
                            // No answer reaches it: the prior, exactly, then and now.
                            return false;
                        }
                        let e_mean = mean.error(t, spent[t][0], error.mean);
                        // |σ − σ'| ≤ |σ² − σ'²|/(σ + σ') ≤ min(√D, D/σ) for a drift D.
                        let stored = 2.0 * error.tau + spent[t][1].sqrt();
                        let d = self.tiles.moved(t) + 2.0 * error.variance;
                        let least = (self.least[t] - error.variance).max(0.0).sqrt() - stored;
                        let moved = if least > 0.0 {
                            d.sqrt().min(d / least)
                        } else {
                            d.sqrt()
                        };
                        e_mean + risk.abs() * (stored + moved) >= allowance[t]
                    })
                    .collect()
            }
            _ => vec![true; tiles],
        };
        Some((update, new))
    }

    /// Tile `t` was predicted again, its least variance `least`: its drift starts afresh.
    pub(crate) fn predicted(&mut self, t: usize, least: f64) {
        self.least[t] = least;
        self.tiles.reset(t);
    }

    /// The variance follows the model whose account [`VarDrift::marks`] returned.
    pub(crate) fn follow(&mut self, account: VarAccount) {
        self.account = Some(account);
    }
}

/// The mean's drift bound, tile by tile, for a layer that skips tiles as time passes (the
/// host's [`HostLayer`] and the device's layers keep one each).
#[derive(Debug, Clone)]
pub(crate) struct MeanDrift {
    /// Per answer of the model the mean was last brought to: its point and `σf²·αᵢ·wᵢ`,
    /// its weight in the mean (`μ − m = Σᵢ σf²αᵢwᵢ·exp(−|q − xᵢ|²/2ℓ²)`).
    account: Vec<([f64; 2], f64)>,
    /// Per tile: how far the exact mean has moved since the tile's mean was predicted.
    tiles: TileDrift,
}

impl MeanDrift {
    /// A layer of `tiles` tiles just predicted from `model` (`None`: given as it is).
    pub(crate) fn new(model: Option<&GpModel>, tiles: usize) -> Self {
        MeanDrift {
            account: model.map(account_of).unwrap_or_default(),
            tiles: TileDrift::new(tiles),
        }
    }

    /// The mean follows `model` now (an update in place, within its budgets).
    pub(crate) fn follow(&mut self, model: &GpModel) {
        self.account = account_of(model);
    }

    /// The mean follows `model` after an extension in place whose terms are `answers`
    /// (b's support, then the new answer): only their entries move (α elsewhere and the
    /// time weights are as they were), so this costs the answers near, not every answer;
    /// where the account is not the model's less the new answer, it is taken whole.
    pub(crate) fn follow_extension(&mut self, model: &GpModel, answers: &[usize]) {
        let n = model.data().len();
        if self.account.len() + 1 != n || answers.last() != Some(&(n - 1)) {
            return self.follow(model);
        }
        let sf2 = model.hyper().signal_var;
        let (pts, alpha, w) = (model.data().points(), model.alpha(), model.time_weights());
        self.account.push((pts[n - 1], 0.0));
        for &i in answers {
            self.account[i] = (pts[i], sf2 * alpha[i] * w[i]);
        }
    }

    /// Where the model (whose account is `now`) keeps this account's answers after
    /// `retired` of the oldest went, in order: how many it keeps; `None` otherwise.
    fn kept_of(&self, now: &[([f64; 2], f64)], retired: usize) -> Option<usize> {
        let old = &self.account;
        let kept = old.len().saturating_sub(retired);
        (retired <= old.len()
            && kept <= now.len()
            && (0..kept).all(|j| old[retired + j].0 == now[j].0))
        .then_some(kept)
    }

    /// Brings the account to `model` with `retired` of its oldest answers gone. Where an
    /// `allowance` of one value a tile is given and the answers are in order, adds the
    /// mean's move to each tile's drift and returns the allowance and how many answers
    /// were kept; otherwise (`None`) there is no bound, and every tile is to be predicted.
    pub(crate) fn bound<'a>(
        &mut self,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: Option<&'a [f64]>,
    ) -> Option<(&'a [f64], usize)> {
        let allow = allowance.filter(|a| a.len() == self.tiles.drift.len());
        let Some(allow) = allow else {
            self.follow(model);
            return None;
        };
        self.advance(model, grid, retired).map(|kept| (allow, kept))
    }

    /// [`MeanDrift::bound`]'s update of the account and the drift, returning how many
    /// answers were kept.
    fn advance(&mut self, model: &GpModel, grid: &GridSpec, retired: usize) -> Option<usize> {
        let now = account_of(model);
        let Some(kept) = self.kept_of(&now, retired) else {
            self.account = now;
            return None;
        };
        let old = &self.account;
        let changes =
            old[..retired]
                .iter()
                .map(|(p, a)| (*p, a.abs()))
                .chain(now.iter().enumerate().map(|(j, (p, a))| {
                    let before = if j < kept { old[retired + j].1 } else { 0.0 };
                    (*p, (a - before).abs())
                }));
        self.tiles.add(grid, model, changes);
        self.account = now;
        Some(kept)
    }

    /// Tile `t`'s bound on how far its mean is from the exact one now: the drift since it
    /// was predicted, the budget `spent` on it since, and the error `error` of each of
    /// the two predictions (the tile's and one made now).
    pub(crate) fn error(&self, t: usize, spent: f64, error: f64) -> f64 {
        self.tiles.moved(t) + spent + 2.0 * error
    }

    /// Whether no answer's move reached tile `t` since it was predicted.
    pub(crate) fn still(&self, t: usize) -> bool {
        self.tiles.still(t)
    }

    /// Tile `t` was predicted again: its drift starts afresh.
    pub(crate) fn reset(&mut self, t: usize) {
        self.tiles.reset(t);
    }

    /// The account's answers' points.
    fn points(&self) -> impl Iterator<Item = &[f64; 2]> {
        self.account.iter().map(|(p, _)| p)
    }
}

/// Each answer's point and weight in the mean, `σf²·αᵢ·wᵢ`, for the drift bound.
fn account_of(model: &GpModel) -> Vec<([f64; 2], f64)> {
    let sf2 = model.hyper().signal_var;
    model
        .data()
        .points()
        .iter()
        .zip(model.alpha())
        .zip(model.time_weights())
        .map(|((p, a), w)| (*p, sf2 * a * w))
        .collect()
}

/// The windows `[row0, row1, col0, col1]` covering the marked tiles: per row of tiles,
/// one window per run of marked tiles.
pub(crate) fn tile_windows(marked: &[bool], grid: &GridSpec) -> Vec<[usize; 4]> {
    let (w, h) = (grid.width(), grid.height());
    let tw = w.div_ceil(TILE);
    let mut out = Vec::new();
    for (ty, row) in marked.chunks(tw).enumerate() {
        let mut tx = 0;
        while tx < row.len() {
            if !row[tx] {
                tx += 1;
                continue;
            }
            let start = tx;
            while tx < row.len() && row[tx] {
                tx += 1;
            }
            out.push([
                ty * TILE,
                ((ty + 1) * TILE).min(h),
                start * TILE,
                (tx * TILE).min(w),
            ]);
        }
    }
    out
}

/// Per tile: whether any of its cells differs from the prior (m, σf²).
fn support_of(layer: &GpLayer, grid: &GridSpec, prior: (f64, f64)) -> Vec<bool> {
    let (w, h) = (grid.width(), grid.height());
    let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let mut out = vec![false; tw * th];
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            if layer.mean[i] != prior.0 || layer.variance[i] != prior.1 {
                out[(r / TILE) * tw + c / TILE] = true;
            }
        }
    }
    out
}

/// The prediction mode of tolerance τ (0: exact).
fn predict_mode(tolerance: f64) -> PredictMode {
    if tolerance > 0.0 {
        PredictMode::Compact { tolerance }
    } else {
        PredictMode::Exact
    }
}

/// τ of a prediction mode (0 for the exact mode).
pub fn mode_tolerance(mode: PredictMode) -> f64 {
    match mode {
        PredictMode::Exact => 0.0,
        PredictMode::Compact { tolerance } => tolerance,
    }
}

impl HostLayer {
    /// Predicts `model` on `grid` at its prediction time, within `tolerance` of the exact
    /// posterior (0: exactly).
    pub(crate) fn predict(
        model: &GpModel,
        grid: &GridSpec,
        tolerance: f64,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<Self> {
        let layer = model.predict_grid(grid, predict_mode(tolerance), progress)?;
        let tiles = grid.height().div_ceil(TILE) * grid.width().div_ceil(TILE);
        let h = model.hyper();
        let support = support_of(&layer, grid, (h.prior_mean, h.signal_var));
        Ok(HostLayer {
            base_bounds: layer.bounds,
            layer,
            at: model.at(),
            tolerance,
            spent: vec![[0.0; 2]; tiles],
            variance_stale: false,
            support,
            mean_drift: MeanDrift::new(Some(model), tiles),
            var: VarDrift::new(tiles),
        })
    }

    /// A layer given as it is (a layer file), kept exactly.
    pub(crate) fn given(grid: &GridSpec, layer: GpLayer) -> Self {
        let tiles = grid.height().div_ceil(TILE) * grid.width().div_ceil(TILE);
        HostLayer {
            layer,
            at: 0.0,
            tolerance: 0.0,
            spent: vec![[0.0; 2]; tiles],
            variance_stale: false,
            support: vec![true; tiles],
            mean_drift: MeanDrift::new(None, tiles),
            base_bounds: None,
            var: VarDrift::new(tiles),
        }
    }

    /// Applies the extension `ext` that `model` (already extended, at this layer's time)
    /// has just made; to the mean alone where the variance is stale (a block's update,
    /// [`HostLayer::advance_mean`], left it behind: what a cost map of risk 0 reads).
    /// Returns the windows of cells changed, `[row0, row1, col0, col1]`
    /// (end exclusive; one a run of 32×32 tiles), none when no cell changed; or `None`
    /// (the layer left to be made again) where a tile of a local model's layer would
    /// have to be predicted again: the selected inverse its
    /// variance needs is the batch fit's. For a local model the layer's bounds then grow
    /// by the model's (see `gp::growing`) and the tiles' budget τ.
    pub(crate) fn try_extend(
        &mut self,
        model: &GpModel,
        ext: &Extension,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        let follow_variance = !self.variance_stale;
        let h = model.hyper();
        let sf2 = h.signal_var;
        let k = h.kernel();
        let pts = model.data().points();
        let (gw, gh) = (grid.width(), grid.height());
        let tw = gw.div_ceil(TILE);
        let plan = plan_extension(
            model,
            ext,
            grid,
            self.tolerance,
            &mut self.spent,
            &mut self.support,
            true,
        );
        let (actions, windows, answers, gamma) =
            (plan.actions, plan.windows, plan.answers, plan.gamma);
        if model.is_local() && actions.iter().any(|a| matches!(a, Action::Repredict)) {
            return Ok(None);
        }
        // The mean now follows the extended model (within the budgets charged above); the
        // variance too where it is not stale, but not the variance's account.
        self.mean_drift.follow_extension(model, &answers);
        self.var.forget();
        self.take_grown_bounds(model);
        if windows.is_empty() {
            return Ok(Some(windows));
        }
        let radii = if actions.iter().any(|a| matches!(a, Action::Repredict)) {
            model.mode_radii(predict_mode(self.tolerance))?.0
        } else {
            Vec::new()
        };
        let (c, s) = (ext.c, ext.s);
        self.layer
            .mean
            .par_chunks_mut(TILE * gw)
            .zip(self.layer.variance.par_chunks_mut(TILE * gw))
            .zip(actions.par_chunks(tw))
            .enumerate()
            .for_each(|(ty, ((mband, vband), band_actions))| {
                let rows = ty * TILE..((ty + 1) * TILE).min(gh);
                let mut scratch = TileScratch::new();
                let (mut gx, mut gy) = (Vec::new(), Vec::new());
                for (tx, action) in band_actions.iter().enumerate() {
                    let cols = tx * TILE..((tx + 1) * TILE).min(gw);
                    match action {
                        Action::Skip => {}
                        Action::Repredict => {
                            model.predict_tile(
                                grid,
                                rows.clone(),
                                cols,
                                &radii,
                                mband,
                                vband,
                                &mut scratch,
                            );
                        }
                        Action::Update(near) => {
                            // The kernel is separable: per answer one factor per column and
                            // one per row of the tile, and k_post over the tile the product
                            // of the two (rows × answers)·(answers × columns).
                            let (nr, nc) = (rows.len(), cols.len());
                            gx.clear();
                            gy.clear();
                            for &j in near {
                                let p = pts[answers[j]];
                                gx.extend(
                                    cols.clone().map(|cc| k.axis_factor(grid.col_x(cc) - p[0])),
                                );
                                let g = sf2 * gamma[j];
                                gy.extend(
                                    rows.clone()
                                        .map(|rr| g * k.axis_factor(grid.row_y(rr) - p[1])),
                                );
                            }
                            let m = near.len();
                            let kps = super::local::product(
                                faer::MatRef::from_column_major_slice(&gy, nr, m),
                                faer::MatRef::from_column_major_slice(&gx, nc, m).transpose(),
                                faer::Par::Seq,
                            );
                            for rr in 0..nr {
                                for cc in 0..nc {
                                    let kp = kps[(rr, cc)];
                                    let cell = rr * gw + cols.start + cc;
                                    mband[cell] += c * kp;
                                    if follow_variance {
                                        vband[cell] = (vband[cell] - kp * kp / s).max(0.0);
                                    }
                                }
                            }
                        }
                    }
                }
            });
        Ok(Some(windows))
    }

    /// A grown local model's bounds as the layer's (`gp::growing`): the mean's within the
    /// carried residual's bound and the tiles' budget, the variance's within the updates'
    /// sum (a stale variance is not read until it is predicted again). Nothing for a model
    /// fitted as it is.
    fn take_grown_bounds(&mut self, model: &GpModel) {
        if let Some(g) = model.grown_bounds() {
            let t = self.tolerance;
            let base = self.base_bounds.map_or(0.0, |b| b[1]);
            self.layer.bounds = Some([1.5 * t + g[0], base + g[1] + t]);
        }
    }

    /// Whether the variance is behind the mean (then the layer needs a prediction before
    /// its variance is read or updated).
    pub(crate) fn variance_stale(&self) -> bool {
        self.variance_stale
    }

    /// Tile `t`'s bound on how far its mean is from the exact one now: the drift since it
    /// was predicted, the floor, the budget spent and the two predictions' τ.
    fn mean_error(&self, t: usize) -> f64 {
        self.mean_drift.error(t, self.spent[t][0], self.tolerance)
    }

    /// Brings the mean to `model` (a new time, new answers, `retired` of the oldest gone:
    /// the model this layer last followed, less its first `retired` answers, then new ones),
    /// leaving the variance behind (marked stale): what a cost map of risk 0 needs. Returns
    /// the windows of the tiles predicted again.
    ///
    /// # The drift bound
    ///
    /// The mean is `μ(q) − m = Σᵢ aᵢ·exp(−|q − xᵢ|²/2ℓ²)` with `aᵢ = σf²αᵢwᵢ`, so from the
    /// model the layer last followed to this one it moves at any cell of a tile by at most
    /// `Σᵢ |δaᵢ|·exp(−d(tile, xᵢ)²/2ℓ²)` (δaᵢ the change of aᵢ; a retired answer's whole
    /// aᵢ, a new one's whole aᵢ): a bound per tile that costs O(answers × tiles they reach)
    /// and no cell. Terms below [`DRIFT_ETA`] are left out and counted at every cell. A
    /// tile's drift adds up over advances until the tile is predicted again.
    ///
    /// With `allowance` (per tile, in μ: how far this layer's mean may move before a cell's
    /// fused cost could round to another value; the session derives it from the fused cost
    /// map's margins), a tile is predicted again only where its drift, plus the budget its
    /// extensions spent and twice τ (its own prediction's error and a batch's), reaches
    /// the allowance; elsewhere its mean is left as it is (stale by at most the drift), its
    /// fused cost provably what a batch computation gives. Without one, every tile that
    /// any answer reaches, then or now, is predicted again.
    pub(crate) fn advance_mean(
        &mut self,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: Option<&[f64]>,
    ) -> Result<Vec<[usize; 4]>> {
        let tiles = self.spent.len();
        let update: Vec<bool> = match self.mean_drift.bound(model, grid, retired, allowance) {
            Some((allow, _)) => (0..tiles)
                .map(|t| {
                    if self.mean_drift.still(t) && !self.support[t] {
                        // No answer reaches it: the prior, exactly, then and now.
                        return false;
                    }
                    self.mean_error(t) >= allow[t]
                })
                .collect(),
            _ => vec![true; tiles],
        };
        let support = model.predict_mean_tiles(
            grid,
            predict_mode(self.tolerance),
            &mut self.layer.mean,
            Some(&update),
        )?;
        let mut changed = vec![false; tiles];
        for t in (0..tiles).filter(|&t| update[t]) {
            changed[t] = support[t] || self.support[t];
            // The variance, when predicted again, is the prior wherever no answer reaches.
            self.support[t] = changed[t];
            self.mean_drift.reset(t);
            self.spent[t] = [0.0; 2];
        }
        self.at = model.at();
        self.variance_stale = true;
        self.var.forget();
        self.take_grown_bounds(model);
        Ok(tile_windows(&changed, grid))
    }

    /// [`HostLayer::advance_mean`] for a cost map that reads the variance too (κ ≠ 0): the
    /// mean and the variance are brought to `model` (a dense one) in the tiles where
    /// either's drift could move a fused value (`clamp(μ + κσ, 0, 1)`) by `allowance[t]`
    /// ([`VarDrift::marks`], the errors of a prediction here τ alone); every tile an
    /// answer reaches the first time (no account yet). `None` where it cannot (a local
    /// model, a stale variance): the caller predicts the layer again.
    pub(crate) fn advance_both(
        &mut self,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: &[f64],
        risk: f64,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        if self.variance_stale || model.is_local() {
            return Ok(None);
        }
        let error = PredictionError {
            mean: self.tolerance,
            tau: self.tolerance,
            variance: 0.0,
        };
        let Some((update, account)) = self.var.marks(
            &mut self.mean_drift,
            model,
            grid,
            retired,
            allowance,
            risk,
            &self.spent,
            &self.support,
            error,
        ) else {
            return Ok(None);
        };
        let tiles = self.spent.len();
        let (radii, _) = model.mode_radii(predict_mode(self.tolerance))?;
        let (gw, gh) = (grid.width(), grid.height());
        let tw = gw.div_ceil(TILE);
        // Per tile predicted: whether any answer reaches it, and its least variance.
        let reached: Vec<Vec<(usize, bool, f64)>> = self
            .layer
            .mean
            .par_chunks_mut(TILE * gw)
            .zip(self.layer.variance.par_chunks_mut(TILE * gw))
            .zip(update.par_chunks(tw))
            .enumerate()
            .map(|(ty, ((mband, vband), marks))| {
                let rows = ty * TILE..((ty + 1) * TILE).min(gh);
                let mut scratch = TileScratch::new();
                marks
                    .iter()
                    .enumerate()
                    .filter(|(_, m)| **m)
                    .map(|(tx, _)| {
                        let cols = tx * TILE..((tx + 1) * TILE).min(gw);
                        let near = model.predict_tile(
                            grid,
                            rows.clone(),
                            cols,
                            &radii,
                            mband,
                            vband,
                            &mut scratch,
                        );
                        let least = rows
                            .clone()
                            .flat_map(|r| {
                                let row = (r - rows.start) * gw;
                                vband[row + tx * TILE..row + ((tx + 1) * TILE).min(gw)]
                                    .iter()
                                    .copied()
                            })
                            .fold(f64::INFINITY, f64::min);
                        (ty * tw + tx, near > 0, least.max(0.0))
                    })
                    .collect()
            })
            .collect();
        let mut changed = vec![false; tiles];
        for (t, near, least) in reached.into_iter().flatten() {
            changed[t] = near || self.support[t];
            self.var.predicted(t, least);
            self.support[t] = near;
            self.mean_drift.reset(t);
            self.spent[t] = [0.0; 2];
        }
        self.var.follow(account);
        self.at = model.at();
        Ok(Some(tile_windows(&changed, grid)))
    }

    /// Moves the layer to time `at` under the exponential kernel, past every answer of
    /// `model` (`at ≥` the layer's time `≥` every answer's): `μ − m` scales by
    /// `f = exp(−(at − t)/ℓt)` and `σf² − σ²` by f², exactly (the kernel is Markov in
    /// time); the budgets scale with them.
    pub(crate) fn advance_markov(
        &mut self,
        model: &GpModel,
        at: f64,
        grid: &GridSpec,
    ) -> Vec<[usize; 4]> {
        let h = model.hyper();
        let f = (-(at - self.at) / h.time_scale).exp();
        let (m, sf2) = (h.prior_mean, h.signal_var);
        for v in &mut self.layer.mean {
            *v = m + f * (*v - m);
        }
        for v in &mut self.layer.variance {
            *v = sf2 - f * f * (sf2 - *v);
        }
        for s in &mut self.spent {
            *s = [s[0] * f, s[1] * f * f];
        }
        self.at = at;
        self.mean_drift.follow(model);
        self.var.forget();
        // The prior stays the prior: only the tiles an answer reached moved.
        tile_windows(&self.support, grid)
    }
}

/// What an extension does to each 32×32 tile of a layer, decided from the tiles' budgets
/// (see the module docs), and the windows of the tiles it changes (a run of tiles each).
pub(crate) struct ExtensionPlan {
    pub(crate) actions: Vec<Action>,
    pub(crate) windows: Vec<[usize; 4]>,
    /// The answers whose term may reach a cell (b's support, then the new one), and γ
    /// over them; an `Update`'s answers are places in these.
    pub(crate) answers: Vec<usize>,
    pub(crate) gamma: Vec<f64>,
}

impl ExtensionPlan {
    /// Per tile, whether the extension changes it (updated or predicted again).
    pub(crate) fn changed(&self) -> Vec<bool> {
        self.actions
            .iter()
            .map(|a| !matches!(a, Action::Skip))
            .collect()
    }
}

/// Decides, tile by tile, what the extension `ext` that `model` has just made does to a
/// layer kept within `tolerance`, charging `spent` and marking `support`. With `updates`
/// false (a layer that can only be predicted again, the GPU's), a tile the host would
/// update cell by cell is predicted again instead.
pub(crate) fn plan_extension(
    model: &GpModel,
    ext: &Extension,
    grid: &GridSpec,
    tolerance: f64,
    spent: &mut [[f64; 2]],
    support: &mut [bool],
    updates: bool,
) -> ExtensionPlan {
    let h = model.hyper();
    let sf2 = h.signal_var;
    let k = h.kernel();
    let n = model.data().len();
    let w = model.time_weights();
    let pts = model.data().points();
    // The answers whose term may be non-zero: b's support (every answer before the new
    // one for a dense model), then the new one; γ over them alone, so that an extension
    // costs what its answers near do, not every answer held.
    let (answers, gamma): (Vec<usize>, Vec<f64>) = match &ext.support {
        Some(ids) => ids
            .iter()
            .zip(&ext.b)
            .map(|(&i, &b)| (i, -b * w[i]))
            .chain(std::iter::once((n - 1, w[n - 1])))
            .unzip(),
        None => (0..n)
            .map(|i| (i, if i + 1 == n { w[i] } else { -ext.b[i] * w[i] }))
            .unzip(),
    };
    let budget = tolerance;
    // A local model's tile cannot be predicted again in place (its variance needs the
    // batch fit's selected inverse): half its budget is kept for the updates' charges.
    let skip_budget = if model.is_local() {
        0.5 * budget
    } else {
        budget
    };
    // Each term below η is left out and counted at every cell: over the terms there are
    // (b's support and the new answer, not every answer held) at most τ/10⁶ in all.
    let terms = answers.len();
    let eta = if tolerance > 0.0 {
        tolerance / (1e6 * terms as f64)
    } else {
        0.0
    };
    let (gw, gh) = (grid.width(), grid.height());
    let (tw, th) = (gw.div_ceil(TILE), gh.div_ceil(TILE));
    // Each answer's radius (beyond it its term is below η), and the tiles within it:
    // (tile, place in `answers`), in tile order.
    let mut reach: Vec<(u32, u32)> = Vec::new();
    for (j, (&i, g)) in answers.iter().zip(&gamma).enumerate() {
        let a = sf2 * g.abs();
        let r = if eta == 0.0 {
            if a > 0.0 { f64::INFINITY } else { -1.0 }
        } else if a > eta {
            k.radius_for(eta / a)
        } else {
            -1.0
        };
        super::tiles_within(grid, pts[i], r, None, |t| reach.push((t as u32, j as u32)));
    }
    reach.sort_unstable();
    let left_out = terms as f64 * eta;
    let mut actions: Vec<Action> = Vec::with_capacity(tw * th);
    let mut next = reach.iter().peekable();
    for ty in 0..th {
        let rows = ty * TILE..((ty + 1) * TILE).min(gh);
        for tx in 0..tw {
            let t = ty * tw + tx;
            let mut near: Vec<usize> = Vec::new();
            while let Some(&&(rt, j)) = next.peek() {
                if rt as usize != t {
                    break;
                }
                near.push(j as usize);
                next.next();
            }
            let mut u = left_out;
            if !near.is_empty() {
                let tile = TileBox::new(grid, rows.clone(), tx * TILE..((tx + 1) * TILE).min(gw));
                for &j in &near {
                    u += sf2 * gamma[j].abs() * k.axis_factor(tile.distance(pts[answers[j]]));
                }
            }
            let (du, dv) = (ext.c.abs() * u, u * u / ext.s);
            let [sm, sv] = spent[t];
            if sm + du <= skip_budget && sv + dv <= skip_budget {
                spent[t] = [sm + du, sv + dv];
                actions.push(Action::Skip);
                continue;
            }
            // The cells get the terms that reach the tile; what is left out is charged.
            let (em, ev) = (
                ext.c.abs() * left_out,
                (2.0 * u + left_out) * left_out / ext.s,
            );
            let within = sm + em <= budget && sv + ev <= budget;
            if near.is_empty() && within {
                // No answer's term reaches the tile: an update would change no cell (and
                // a tile past its skip budget would be fused again with every answer
                // anywhere, for nothing). What is left out is charged as an update's.
                spent[t] = [sm + em, sv + ev];
                actions.push(Action::Skip);
                continue;
            }
            if !updates || !within {
                spent[t] = [0.0; 2];
                actions.push(Action::Repredict);
            } else {
                spent[t] = [sm + em, sv + ev];
                actions.push(Action::Update(near));
            }
            support[t] = true;
        }
    }
    let mut plan = ExtensionPlan {
        actions,
        windows: Vec::new(),
        answers,
        gamma,
    };
    // The tiles changed, not their bounding box: an answer's update reaches tiles far
    // apart (its solve's reach), and the box between them would be fused again for nothing.
    plan.windows = tile_windows(&plan.changed(), grid);
    plan
}

/// Adds to each tile's drift `Σᵢ δᵢ·exp(−d(tile, xᵢ)²/2ℓ²)` over `changes` (point, δ ≥ 0),
/// each answer reaching the tiles within the radius where its term falls to
/// [`DRIFT_ETA`]; returns what was left out at any one cell (at most one η per answer).
fn scatter_drift(
    drift: &mut [f64],
    grid: &GridSpec,
    model: &GpModel,
    changes: impl Iterator<Item = ([f64; 2], f64)>,
) -> f64 {
    let k = model.hyper().kernel();
    let (w, h) = (grid.width(), grid.height());
    let tw = w.div_ceil(TILE);
    let mut left_out = 0.0;
    let mut fx = Vec::new();
    for (p, d) in changes {
        if d <= DRIFT_ETA {
            left_out += d;
            continue;
        }
        left_out += DRIFT_ETA;
        let Some((tx0, tx1, ty0, ty1)) = super::answer_tiles(grid, p, k.radius_for(DRIFT_ETA / d))
        else {
            continue;
        };
        // exp(−d(tile, p)²/2ℓ²) is the product of the x and y factors of the distances
        // to the tile's column and row spans: one exponential a tile column and a tile row.
        fx.clear();
        fx.extend((tx0..=tx1).map(|tx| {
            let span = [
                grid.col_x(tx * TILE),
                grid.col_x(((tx + 1) * TILE).min(w) - 1),
            ];
            k.axis_factor(super::gap(span, p[0]))
        }));
        for ty in ty0..=ty1 {
            let span = [
                grid.row_y(((ty + 1) * TILE).min(h) - 1),
                grid.row_y(ty * TILE),
            ];
            let fy = d * k.axis_factor(super::gap(span, p[1]));
            for (t, f) in drift[ty * tw + tx0..=ty * tw + tx1].iter_mut().zip(&fx) {
                *t += fy * f;
            }
        }
    }
    left_out
}

#[cfg(test)]
mod tests {
    use super::super::local::tests::streets;
    use super::super::{GpHyper, GpModel, TrainingSet};
    use super::{HostLayer, account_of};
    use crate::GridSpec;

    /// An extension in place moves the mean's account by its answers alone: after answers
    /// grown into a local model and into a dense one, the account is the model's, entry for
    /// entry, as a walk of every answer makes it.
    #[test]
    fn an_extension_moves_the_account_by_its_answers_alone() {
        let data = streets(300.0, 1, 200, 5);
        let n = data.len();
        let tol = 1e-6;
        let grid = GridSpec::new(200, 180, 0.1, [272.0, 272.0]).unwrap();
        let part = |r: std::ops::Range<usize>| {
            TrainingSet::new(
                data.points()[r.clone()].to_vec(),
                data.targets()[r].to_vec(),
            )
            .unwrap()
        };
        let hyper = GpHyper::default();
        for local in [true, false] {
            let first = if local { n - 40 } else { 300 };
            let mut model = if local {
                GpModel::fit_local(&part(0..first), hyper, tol).unwrap()
            } else {
                GpModel::fit(&part(0..first), hyper).unwrap()
            };
            let mut layer = HostLayer::predict(&model, &grid, tol, None).unwrap();
            for i in first..first + 30 {
                let ext = model
                    .extend(data.points()[i], f64::NAN, data.targets()[i], 1.0)
                    .unwrap();
                assert_eq!(ext.support.is_some(), local);
                if let Some(s) = &ext.support {
                    assert!(
                        s.len() < model.data().len() - 1,
                        "a local b over every answer"
                    );
                }
                layer.try_extend(&model, &ext, &grid).unwrap().unwrap();
                assert!(
                    layer.mean_drift.account == account_of(&model),
                    "local {local}: answer {i}"
                );
            }
        }
    }
}
