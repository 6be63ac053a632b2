//! The Gaussian-process crowd layer: fit by Cholesky (faer), predict mean and variance at
//! every cell centre, parallel over bands of rows (rayon).
//!
//! `k(a,b) = σf²·exp(−|a−b|²/(2ℓ²))`, noise σn²/wᵢ for an observation of weight wᵢ, prior
//! mean m. Fit `K + diag(σn²/wᵢ) = LLᵀ`, `α = (K + diag)⁻¹(y − m)`; predict
//! `μ = m + k*ᵀα`, `σ² = σf² − k*ᵀ(K + diag)⁻¹k*`, clamped at 0.
//!
//! # Jitter policy
//!
//! Each diagonal noise term is at least [`MIN_RELATIVE_NOISE`]`·σf²` (duplicate points
//! with zero noise make `K` singular otherwise). If the Cholesky factorisation still
//! fails, a jitter of `1e-6·σf²` is added to the diagonal and multiplied by 100 at each
//! retry, up to `1e-2·σf²`; after that the fit fails with [`Error::Numerical`]. The jitter
//! used is reported by [`GpModel::jitter`].
//!
//! # The compact fast path and its error bound
//!
//! [`PredictMode::Compact`] skips, for each tile of cells, the observations farther than a
//! radius `r = ℓ·√(2 ln(1/ε))` from the tile, whose kernel values are below `ε·σf²`. With
//! `n` observations, `σn,min²` the smallest diagonal noise term and `τ` the requested
//! tolerance, ε is the largest value for which both
//!
//! * `|Δμ| ≤ ε·σf²·‖α‖₁ ≤ τ`, and
//! * `|Δσ| ≤ √(e·(2σf + e)) ≤ τ`, with `e = √n·ε·σf²/σn,min` (a bound on the
//!   `(K+diag)⁻¹`-norm of the dropped part of `k*`, since `‖(K+diag)⁻¹‖ ≤ 1/σn,min²`),
//!
//! hold. So the mean and the standard deviation of the fast path are within τ of the
//! exact posterior at every cell, whatever the data (rounding aside); in practice the
//! difference is many orders of magnitude below τ.
//!
//! # Time
//!
//! Under a space-time kernel (`GpHyper::time_kernel`, see [`crate::kernel`]) the
//! covariance of two answers carries the time factor `kt(tᵢ − tⱼ)`, and the model
//! predicts at one time T ([`GpModel::at`], by default the newest answer's): answer i's
//! cross-covariance with a cell is its spatial kernel times `wᵢ = kt(T − tᵢ)`. The
//! compact path skips answer i at a tile when its spatial factor times wᵢ is below ε, so
//! each answer has its own radius `ℓ·√(2 ln(wᵢ/ε))` (none when wᵢ ≤ ε) and the bound
//! above holds as it is: every skipped term is still below `ε·σf²`.
//!
//! # Answers retired by age
//!
//! [`TrainingSet::window`] keeps only the answers whose time weight at T is at least
//! [`RETIRE_WEIGHT`]: a retired answer's prior covariance with any cell at T is below
//! `RETIRE_WEIGHT·σf²`. Its effect on the posterior is its kriging weight times its
//! leave-one-out residual, `Δμ = λᵢ·αᵢ/Bᵢᵢ` with `λ = (K+diag)⁻¹k*` and `B = (K+diag)⁻¹`,
//! and `Δσ² = λᵢ²/Bᵢᵢ`; [`GpModel::retire_bound`] bounds `|λᵢ|` by
//! `σf²·Σⱼ|Bᵢⱼ|wⱼ`, which amg reports, since screening by newer answers (not the prior)
//! is what makes it small. Batch and live sessions apply the same window, so they agree
//! to rounding whatever the bound.

mod front;
pub mod growing;
mod hyperfit;
mod incremental;
pub mod local;
mod window;

pub use hyperfit::{FitReport, HyperBounds, fit_hyper, lml_and_gradient};
pub use incremental::Extension;
pub(crate) use window::HostLayer;
pub use window::{DRIFT_ETA, mode_tolerance};
#[cfg(feature = "gpu")]
pub(crate) use window::{MeanDrift, PredictionError, VarDrift, plan_extension, tile_windows};

use crate::kernel::{Rbf, TimeKernel};
use crate::observation::Observation;
use crate::{Error, GridSpec, Result, memory};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor as llt_factor;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::solvers::{DenseSolveCore, Llt, Solve};
use faer::{Accum, Mat, Par, Side};
use front::FrontVec;
use rayon::prelude::*;

/// The smallest diagonal noise term, relative to σf² (see the jitter policy above).
pub const MIN_RELATIVE_NOISE: f64 = 1e-8;

/// The smallest time weight `kt(T − tᵢ)` an answer may have at the prediction time and
/// stay in the training set (see "Answers retired by age" above). 1e-6 keeps an answer
/// 5.3 ℓt under the Gaussian kernel (42 minutes at ℓt = 480 s) and 13.8 ℓt under the
/// exponential one: a retired answer's prior covariance with any cell is below 1e-6·σf²,
/// the compact path's own order of tolerance.
pub const RETIRE_WEIGHT: f64 = 1e-6;

/// The default time scale ℓt, seconds (see `GpHyper::time_scale`): amg's commands use it
/// (the crowd replay, `amg_replay`, chose it).
pub const DEFAULT_TIME_SCALE: f64 = 480.0;

/// The time kernel amg's commands default to (the crowd replay chose it; a bare
/// [`GpHyper::default`] stays static, for answers without time).
pub const DEFAULT_TIME_KERNEL: TimeKernel = TimeKernel::Gaussian;

/// Whether amg's commands fit the hyperparameters by default.
pub const DEFAULT_FIT_HYPER: bool = false;

/// The first jitter tried, relative to σf², when the factorisation fails.
const FIRST_JITTER: f64 = 1e-6;
/// The largest jitter tried, relative to σf²: beyond it the model no longer fits the data.
const MAX_JITTER: f64 = 1e-2;

/// Side of the square tiles, in cells, that the grid prediction works on: large enough
/// that the per-tile matrix products run near full speed, small enough that the tile adds
/// little to the neighbourhood radius at typical resolutions (3.2 m at 0.1 m cells).
pub const TILE: usize = 32;

/// Hyperparameters of the crowd layer.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GpHyper {
    /// σf², the prior variance of the latent crowd field.
    pub signal_var: f64,
    /// ℓ, metres.
    pub length_scale: f64,
    /// σn², the noise variance of one answer of weight 1.
    pub noise_var: f64,
    /// m, the crowd value assumed where nothing was seen.
    pub prior_mean: f64,
    /// The time factor of the kernel (static: time does not matter).
    #[serde(default = "static_kernel")]
    pub time_kernel: TimeKernel,
    /// ℓt, seconds: the time scale of a Gaussian or exponential time factor.
    #[serde(default = "default_time_scale")]
    pub time_scale: f64,
}

fn static_kernel() -> TimeKernel {
    TimeKernel::Static
}

fn default_time_scale() -> f64 {
    DEFAULT_TIME_SCALE
}

impl Default for GpHyper {
    /// The defaults of `amg map`'s spatial kernel (its `--help` says why each is what it
    /// is), with the paper's static time factor: answers need no time.
    fn default() -> Self {
        GpHyper {
            signal_var: 0.25,
            length_scale: 3.0,
            noise_var: 0.05,
            prior_mean: 0.0,
            time_kernel: TimeKernel::Static,
            time_scale: DEFAULT_TIME_SCALE,
        }
    }
}

impl GpHyper {
    /// Checks that every value is finite and in range.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidArgument(format!(
                    "{name} must be a positive number, got {v}"
                )))
            }
        };
        pos("signal variance", self.signal_var)?;
        pos("length scale", self.length_scale)?;
        if !(self.noise_var.is_finite() && self.noise_var >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "noise variance must be zero or positive, got {}",
                self.noise_var
            )));
        }
        if !self.prior_mean.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "prior mean must be finite, got {}",
                self.prior_mean
            )));
        }
        if self.time_kernel.is_timed() {
            pos("time scale", self.time_scale)?;
        }
        Ok(())
    }

    /// The spatial kernel these hyperparameters define.
    pub fn kernel(&self) -> Rbf {
        Rbf::new(self.signal_var, self.length_scale)
    }

    /// Whether an answer at time `t` stays in the training set at prediction time `at`:
    /// always under the static kernel, else while its time weight is at least
    /// [`RETIRE_WEIGHT`].
    pub fn in_window(&self, at: f64, t: f64) -> bool {
        !self.time_kernel.is_timed() || self.time_factor(at - t) >= RETIRE_WEIGHT
    }

    /// How far an answer's time may lie from the prediction time and stay in the window
    /// ([`GpHyper::in_window`] holds within it, the factor falling with `|dt|`): infinite
    /// for the static kernel.
    pub fn window_radius(&self) -> f64 {
        match self.time_kernel {
            TimeKernel::Static => f64::INFINITY,
            TimeKernel::Gaussian => self.time_scale * (-2.0 * RETIRE_WEIGHT.ln()).sqrt(),
            TimeKernel::Exponential => -self.time_scale * RETIRE_WEIGHT.ln(),
        }
    }

    /// The time factor `kt(dt)` (1 for the static kernel).
    #[inline]
    pub fn time_factor(&self, dt: f64) -> f64 {
        self.time_kernel.factor(dt, self.time_scale)
    }
}

/// The diagonal noise term of an answer of weight `w`: `σn²/w`, floored at
/// [`MIN_RELATIVE_NOISE`]`·σf²` (the jitter policy's floor).
pub(crate) fn noise_term(hyper: &GpHyper, w: f64) -> f64 {
    (hyper.noise_var / w).max(MIN_RELATIVE_NOISE * hyper.signal_var)
}

/// An answer's time as the training set keeps it: NaN for none.
fn finite_or_nan(t: Option<f64>) -> f64 {
    t.unwrap_or(f64::NAN)
}

/// Points, targets, weights and times to fit.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrainingSet {
    points: FrontVec<[f64; 2]>,
    targets: FrontVec<f64>,
    weights: FrontVec<f64>,
    /// Seconds; NaN where an answer has no time (allowed under the static kernel only).
    times: FrontVec<f64>,
    /// The 1-based line each point was read from (0 when made in code), for errors.
    lines: FrontVec<usize>,
}

impl TrainingSet {
    /// Points with targets, every weight 1.
    pub fn new(points: Vec<[f64; 2]>, targets: Vec<f64>) -> Result<Self> {
        let weights = vec![1.0; points.len()];
        Self::with_weights(points, targets, weights)
    }

    /// Points with targets and weights (the noise of point i is σn²/wᵢ).
    pub fn with_weights(
        points: Vec<[f64; 2]>,
        targets: Vec<f64>,
        weights: Vec<f64>,
    ) -> Result<Self> {
        if points.len() != targets.len() || points.len() != weights.len() {
            return Err(Error::InvalidArgument(format!(
                "{} points, {} targets and {} weights: they must be as many",
                points.len(),
                targets.len(),
                weights.len()
            )));
        }
        for (i, ((p, t), w)) in points.iter().zip(&targets).zip(&weights).enumerate() {
            if !(p[0].is_finite() && p[1].is_finite() && t.is_finite()) {
                return Err(Error::InvalidArgument(format!(
                    "training point {i} is not finite: ({}, {}) -> {t}",
                    p[0], p[1]
                )));
            }
            if !(w.is_finite() && *w > 0.0) {
                return Err(Error::InvalidArgument(format!(
                    "training point {i} has weight {w}; weights must be positive"
                )));
            }
        }
        let n = points.len();
        Ok(TrainingSet {
            points: points.into(),
            targets: targets.into(),
            weights: weights.into(),
            times: vec![f64::NAN; n].into(),
            lines: vec![0; n].into(),
        })
    }

    /// Points with targets, weights and times (seconds; NaN for none).
    pub fn with_times(
        points: Vec<[f64; 2]>,
        targets: Vec<f64>,
        weights: Vec<f64>,
        times: Vec<f64>,
    ) -> Result<Self> {
        let mut set = Self::with_weights(points, targets, weights)?;
        if times.len() != set.len() {
            return Err(Error::InvalidArgument(format!(
                "{} points and {} times: they must be as many",
                set.len(),
                times.len()
            )));
        }
        if let Some(i) = times.iter().position(|t| t.is_infinite()) {
            return Err(Error::InvalidArgument(format!(
                "training point {i} has time {}; times must be finite",
                times[i]
            )));
        }
        set.times = times.into();
        Ok(set)
    }

    /// The observations that carry a label (crowd = 1, free = 0); `unknown` ones are left out.
    pub fn from_observations(obs: &[Observation]) -> Result<Self> {
        let known: Vec<&Observation> = obs.iter().filter(|o| o.label.value().is_some()).collect();
        let mut set = Self::with_times(
            known.iter().map(|o| [o.x, o.y]).collect(),
            known.iter().filter_map(|o| o.label.value()).collect(),
            known.iter().map(|o| o.weight).collect(),
            known.iter().map(|o| finite_or_nan(o.t)).collect(),
        )?;
        set.lines = known.iter().map(|o| o.line).collect();
        Ok(set)
    }

    /// Appends one point (read from no file).
    pub(crate) fn push(&mut self, point: [f64; 2], target: f64, weight: f64, time: f64) {
        self.points.push(point);
        self.targets.push(target);
        self.weights.push(weight);
        self.times.push(time);
        self.lines.push(0);
    }

    /// Removes the first point, in amortised O(1) ([`FrontVec`]).
    pub(crate) fn remove_first(&mut self) {
        self.points.remove_first();
        self.targets.remove_first();
        self.weights.remove_first();
        self.times.remove_first();
        self.lines.remove_first();
    }

    /// The times, seconds (NaN where an answer has none).
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The newest time, or `None` when no point has one.
    pub fn newest(&self) -> Option<f64> {
        self.times
            .iter()
            .copied()
            .filter(|t| t.is_finite())
            .reduce(f64::max)
    }

    /// Fails unless every point has a time when `kernel` needs one, naming the first
    /// that has none (its line where it was read from a file).
    pub fn check_times(&self, kernel: TimeKernel) -> Result<()> {
        if !kernel.is_timed() {
            return Ok(());
        }
        match self.times.iter().position(|t| !t.is_finite()) {
            None => Ok(()),
            Some(i) => Err(Error::MissingTime {
                index: i,
                line: self.lines[i],
                kernel,
            }),
        }
    }

    /// The points whose time weight at `at` is at least [`RETIRE_WEIGHT`] (all of them
    /// under the static kernel), and how many were retired. See the module docs for what
    /// the retirement allows.
    pub fn window(&self, hyper: &GpHyper, at: f64) -> Result<(TrainingSet, usize)> {
        self.check_times(hyper.time_kernel)?;
        if !hyper.time_kernel.is_timed() {
            return Ok((self.clone(), 0));
        }
        let keep: Vec<usize> = (0..self.len())
            .filter(|&i| hyper.in_window(at, self.times[i]))
            .collect();
        let pick = |v: &[f64]| keep.iter().map(|&i| v[i]).collect::<FrontVec<f64>>();
        let set = TrainingSet {
            points: keep.iter().map(|&i| self.points[i]).collect(),
            targets: pick(&self.targets),
            weights: pick(&self.weights),
            times: pick(&self.times),
            lines: keep.iter().map(|&i| self.lines[i]).collect(),
        };
        Ok((set, self.len() - keep.len()))
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points, metres.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// The targets.
    pub fn targets(&self) -> &[f64] {
        &self.targets
    }

    /// The weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The diagonal noise terms for `hyper`, floored by the jitter policy.
    fn noise_terms(&self, hyper: &GpHyper) -> Vec<f64> {
        self.weights.iter().map(|&w| noise_term(hyper, w)).collect()
    }

    /// The space-time kernel between points i and j.
    #[inline]
    fn kernel_between(&self, k: &Rbf, hyper: &GpHyper, i: usize, j: usize) -> f64 {
        k.eval(self.points[i], self.points[j]) * hyper.time_factor(self.times[i] - self.times[j])
    }

    /// `K + diag(noise) + jitter·I`.
    fn covariance(&self, hyper: &GpHyper, jitter: f64) -> Mat<f64> {
        let k = hyper.kernel();
        let noise = self.noise_terms(hyper);
        Mat::from_fn(self.len(), self.len(), |i, j| {
            self.kernel_between(&k, hyper, i, j) + if i == j { noise[i] + jitter } else { 0.0 }
        })
    }

    fn check_memory(&self) -> Result<()> {
        let n = self.len() as u128;
        // The covariance, its factor and its inverse.
        memory::check_answers(
            format!("a fit of {} observations", self.len()),
            3 * n * n * 8,
        )
    }
}

/// Factors `K + diag + jitter` by the jitter policy; returns the factorisation and the jitter.
fn factor(data: &TrainingSet, hyper: &GpHyper) -> Result<(Llt<f64>, f64)> {
    let mut jitter = 0.0;
    loop {
        crate::simd::clear_upper_vector_state();
        let a = data.covariance(hyper, jitter);
        match Llt::new(a.as_ref(), Side::Lower) {
            Ok(llt) => return Ok((llt, jitter)),
            Err(_) if jitter < MAX_JITTER * hyper.signal_var => {
                jitter = if jitter == 0.0 {
                    FIRST_JITTER * hyper.signal_var
                } else {
                    jitter * 100.0
                };
            }
            Err(e) => {
                return Err(Error::Numerical(format!(
                    "the covariance of {} observations does not factor even with a jitter of {jitter:e} ({e:?}); \
                     raise the noise variance or drop duplicate observations",
                    data.len()
                )));
            }
        }
    }
}

/// A fitted crowd layer.
#[derive(Debug, Clone)]
pub struct GpModel {
    hyper: GpHyper,
    data: TrainingSet,
    alpha: FrontVec<f64>,
    /// `(K + diag)⁻¹`, symmetric; the variance needs its blocks.
    inverse: Mat<f64>,
    /// L, the lower Cholesky factor of `K + diag`, for extending by one answer.
    chol: Mat<f64>,
    log_det_half: f64,
    jitter: f64,
    min_noise: f64,
    /// T, the prediction time.
    at: f64,
    /// `wᵢ = kt(T − tᵢ)` for every point.
    time_weights: FrontVec<f64>,
    /// The sparse solve of a local model ([`GpModel::fit_local`]); `None` for the exact
    /// dense model (then `inverse` and `chol` hold it).
    local: Option<std::sync::Arc<local::LocalFit>>,
    /// A local model grown or retired answer by answer since its fit ([`growing`]): its
    /// truncated system and residual. Its `local` fit is then of fewer answers, and a
    /// full prediction fits again.
    growing: Option<Box<growing::Growing>>,
}

/// How a layer's model is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FitMethod {
    /// The dense exact model up to [`LOCAL_ABOVE`] answers, the local one beyond, and for
    /// any fit whose dense matrices would not fit in memory. In a session the
    /// threshold is [`SESSION_LOCAL_ABOVE`]: a layer's dense model is extended answer by
    /// answer (O(n²) each) until its answers pass it, then fitted again local and grown
    /// from there ([`growing`], O(answers near) each); a fit of the hyperparameters is
    /// dense.
    #[default]
    Auto,
    /// The exact GP: a dense Cholesky of all the answers (O(n³), 16n² bytes).
    Dense,
    /// The local model of [`local`]: a sparse factor of the truncated covariance and its
    /// selected inverse, within a computed bound of the exact GP.
    Local,
}

impl std::fmt::Display for FitMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FitMethod::Auto => "auto",
            FitMethod::Dense => "dense",
            FitMethod::Local => "local",
        })
    }
}

impl std::str::FromStr for FitMethod {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(FitMethod::Auto),
            "dense" => Ok(FitMethod::Dense),
            "local" => Ok(FitMethod::Local),
            _ => Err(Error::InvalidArgument(format!(
                "fit method `{s}` is not one of auto, dense, local"
            ))),
        }
    }
}

/// Above this many answers [`FitMethod::Auto`] fits the local model.
pub const LOCAL_ABOVE: usize = 4096;

/// The answers beyond which a session on a backend that grows local models
/// (`Backend::grows_local`: the CPU, and the GPU, which grows them on the host) takes the local model under [`FitMethod::Auto`]: the
/// dense model's extension costs O(n²) an answer, the local one's the answers near it (the
/// `scale` bench's live rows on 4096²: at 1,000 answers 7.3 ms against 0.6 ms, at 4,000
/// 78 ms against 4.5 ms).
pub const SESSION_LOCAL_ABOVE: usize = 1024;

/// An answer of a block ([`GpModel::extend_block`]): its point, time (NaN for none under
/// the static kernel), target and weight.
pub type BlockAnswer = ([f64; 2], f64, f64, f64);

/// A chunk of at least this many answers, and at least [`CHUNK_REFIT_SHARE`]⁻¹ of the
/// model's answers after it, enters a session's grown local model at once rather than
/// answer by answer (a local solve and a layer update each, 25–100 times an answer's share
/// of a batch fit and prediction: 38 ms an answer at 10⁵ answers on 16384² against the
/// batch's 0.39 ms). Where the cost map reads the mean alone (risk 0) it is a block
/// ([`GpModel::extend_block`]: one local solve over the answers near the chunk, the mean
/// brought up in the tiles where it moved, the variance left stale until it is read);
/// where it reads the variance too, or the layer is on a device, the layer is fitted again
/// with every answer. Either way a survey handed to a live session in chunks costs about
/// what fitting it does (the `scale` bench's feed rows); fewer answers stay answer by
/// answer (a live answer, an `amg live` batch of held ones).
pub const CHUNK_REFIT_MIN: usize = 512;

/// See [`CHUNK_REFIT_MIN`]: a chunk of `m` answers into a model of `n` after it enters at
/// once where `m · CHUNK_REFIT_SHARE ≥ n`.
pub const CHUNK_REFIT_SHARE: usize = 32;

/// Whether a chunk of `m` answers, leaving a grown local model `n` answers, enters it at
/// once, as a block or a batch fit (see [`CHUNK_REFIT_MIN`]).
///
/// ```
/// use amg_engine::gp::chunk_is_batch;
/// assert!(chunk_is_batch(5_000, 100_000));
/// assert!(!chunk_is_batch(1, 2_000));
/// assert!(!chunk_is_batch(600, 40_000));
/// ```
pub fn chunk_is_batch(m: usize, n: usize) -> bool {
    m >= CHUNK_REFIT_MIN && m.saturating_mul(CHUNK_REFIT_SHARE) >= n
}

impl FitMethod {
    /// Whether a fit of `n` answers with this method is local (the exact mode needs the
    /// dense model). `keep_dense`: under [`FitMethod::Auto`], stay dense while the dense
    /// matrices fit in memory (see there).
    ///
    /// ```
    /// use amg_engine::gp::{FitMethod, LOCAL_ABOVE, PredictMode};
    /// let compact = PredictMode::default();
    /// assert!(!FitMethod::Auto.is_local(LOCAL_ABOVE, compact, false));
    /// assert!(FitMethod::Auto.is_local(LOCAL_ABOVE + 1, compact, false));
    /// // A fit of the hyperparameters keeps the dense model past the threshold.
    /// assert!(!FitMethod::Auto.is_local(LOCAL_ABOVE + 1, compact, true));
    /// // Beyond memory it goes local all the same: 3·(10⁷)² f64 is 2.4 PB.
    /// assert!(FitMethod::Auto.is_local(10_000_000, compact, true));
    /// assert!(!FitMethod::Local.is_local(10, PredictMode::Exact, false));
    /// assert!(!FitMethod::Dense.is_local(10_000_000, compact, false));
    /// ```
    pub fn is_local(self, n: usize, mode: PredictMode, keep_dense: bool) -> bool {
        self.is_local_above(n, mode, keep_dense, LOCAL_ABOVE)
    }

    /// [`FitMethod::is_local`] with `above` for [`LOCAL_ABOVE`] (a session growing its
    /// layers on the CPU takes [`SESSION_LOCAL_ABOVE`]).
    pub fn is_local_above(
        self,
        n: usize,
        mode: PredictMode,
        keep_dense: bool,
        above: usize,
    ) -> bool {
        match (self, mode) {
            (_, PredictMode::Exact) | (FitMethod::Dense, _) => false,
            (FitMethod::Local, _) => true,
            (FitMethod::Auto, _) => {
                let fits = memory::check(String::new(), 3 * (n as u128).pow(2) * 8).is_ok();
                !fits || (!keep_dense && n > above)
            }
        }
    }
}

/// How to predict on a grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PredictMode {
    /// Every observation enters every cell.
    Exact,
    /// Observations whose effect on a tile is provably below `tolerance` (see the module
    /// documentation) are skipped.
    Compact {
        /// τ: the largest difference from [`PredictMode::Exact`] allowed in μ and in σ.
        tolerance: f64,
    },
}

impl Default for PredictMode {
    fn default() -> Self {
        PredictMode::Compact {
            tolerance: DEFAULT_TOLERANCE,
        }
    }
}

/// The default τ of the compact path: the agreement the project promises with an exact
/// GP (1e-6) is then guaranteed, not merely observed.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;

/// A predicted layer: mean and variance, row-major, row 0 at the top.
#[derive(Debug, Clone)]
pub struct GpLayer {
    /// μ at every cell centre.
    pub mean: Vec<f64>,
    /// σ² at every cell centre.
    pub variance: Vec<f64>,
    /// The neighbourhood radius used, metres (`None` for the exact mode).
    pub radius: Option<f64>,
    /// The mean number of observations that entered a tile.
    pub mean_neighbours: f64,
    /// For a local model, the computed bounds `(|Δμ|, |Δσ²|)` against the exact GP at
    /// every cell (see [`local`]); `None` for the dense model, whose bound is its τ.
    pub bounds: Option<[f64; 2]>,
}

impl GpModel {
    /// Fits the model, to predict at the newest answer's time (see [`GpModel::at`]).
    pub fn fit(data: &TrainingSet, hyper: GpHyper) -> Result<Self> {
        hyper.validate()?;
        if data.is_empty() {
            return Err(Error::NoObservations(
                "the training set is empty".to_string(),
            ));
        }
        data.check_times(hyper.time_kernel)?;
        data.check_memory()?;
        let (llt, jitter) = factor(data, &hyper)?;
        let n = data.len();
        let mut rhs = Mat::from_fn(n, 1, |i, _| data.targets[i] - hyper.prior_mean);
        llt.solve_in_place(rhs.as_mut());
        let alpha: Vec<f64> = (0..n).map(|i| rhs[(i, 0)]).collect();
        let mut inverse = llt.inverse();
        crate::simd::clear_upper_vector_state();
        // Symmetrise: the blocks taken from it must be exactly symmetric to factor.
        for j in 0..n {
            for i in j + 1..n {
                let v = 0.5 * (inverse[(i, j)] + inverse[(j, i)]);
                inverse[(i, j)] = v;
                inverse[(j, i)] = v;
            }
        }
        let l = llt.L();
        let log_det_half = (0..n).map(|i| l[(i, i)].ln()).sum();
        let chol = l.to_owned();
        let min_noise = data
            .noise_terms(&hyper)
            .into_iter()
            .fold(f64::INFINITY, f64::min)
            + jitter;
        let at = data.newest().unwrap_or(0.0);
        Ok(GpModel {
            hyper,
            data: data.clone(),
            alpha: alpha.into(),
            inverse,
            chol,
            log_det_half,
            jitter,
            min_noise,
            at,
            time_weights: time_weights(&hyper, data.times(), at),
            local: None,
            growing: None,
        })
    }

    /// Fits the local model of [`local`] (to predict at the newest answer's time within
    /// `tolerance`): a sparse factor of the truncated covariance, α̃ and the selected
    /// inverse; no dense matrix.
    pub fn fit_local(data: &TrainingSet, hyper: GpHyper, tolerance: f64) -> Result<Self> {
        hyper.validate()?;
        check_tolerance(tolerance)?;
        if data.is_empty() {
            return Err(Error::NoObservations(
                "the training set is empty".to_string(),
            ));
        }
        data.check_times(hyper.time_kernel)?;
        let noise = data.noise_terms(&hyper);
        let min_noise = noise.iter().copied().fold(f64::INFINITY, f64::min);
        let at = data.newest().unwrap_or(0.0);
        let mut model = GpModel {
            hyper,
            data: data.clone(),
            alpha: vec![0.0; data.len()].into(),
            inverse: Mat::new(),
            chol: Mat::new(),
            log_det_half: f64::NAN,
            jitter: 0.0,
            min_noise,
            at,
            time_weights: time_weights(&hyper, data.times(), at),
            local: None,
            growing: None,
        };
        let (alpha, fit) = local::fit(data, &hyper, &noise, min_noise, tolerance)?;
        model.alpha = alpha.into();
        model.local = Some(std::sync::Arc::new(fit));
        Ok(model)
    }

    /// For a local model grown answer by answer since its fit: the bound on `|Δμ|` its
    /// solves leave at any cell and the variance's extra bound (see [`growing`]).
    pub(crate) fn grown_bounds(&self) -> Option<[f64; 2]> {
        self.growing
            .as_ref()
            .map(|g| g.bounds(&self.hyper, &self.alpha, self.min_noise))
    }

    /// For a local model grown answer by answer: the last local solve's answers, reach
    /// (metres), conjugate-gradient iterations and relative residual.
    pub fn last_local_solve(&self) -> Option<(usize, f64, usize, f64)> {
        self.growing.as_ref().map(|g| g.last_solve)
    }

    /// Whether this is a local model ([`GpModel::fit_local`]).
    pub fn is_local(&self) -> bool {
        self.local.is_some()
    }

    /// A local model's fit: the sparse factor's values, the solve's residual and the
    /// bound on `‖α − α̃‖₂` it gives.
    pub fn local_solve(&self) -> Option<(usize, f64, f64)> {
        self.local
            .as_ref()
            .map(|f| (f.factor_values, f.residual, f.alpha_error))
    }

    /// The prediction time T, seconds: the newest answer's time unless set by
    /// [`GpModel::set_at`] (0, and of no effect, under the static kernel without times).
    pub fn at(&self) -> f64 {
        self.at
    }

    /// Predicts at time `t` from now on. Fails on a time that is not finite.
    pub fn set_at(&mut self, t: f64) -> Result<()> {
        if !t.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "the prediction time must be finite, got {t}"
            )));
        }
        self.at = t;
        // The static kernel's weights are all 1 whatever the time: no walk of the answers.
        if self.hyper.time_kernel.is_timed() || self.time_weights.len() != self.data.len() {
            self.time_weights = time_weights(&self.hyper, self.data.times(), t);
        }
        Ok(())
    }

    /// `wᵢ = kt(T − tᵢ)` for every training point, at the prediction time.
    pub fn time_weights(&self) -> &[f64] {
        &self.time_weights
    }

    /// A bound on how far retiring training point `i` moves the posterior at the
    /// prediction time, anywhere: `(|Δμ|, Δσ²) ≤ (b·|αᵢ|/Bᵢᵢ, b²/Bᵢᵢ)` with
    /// `b = σf²·Σⱼ|Bᵢⱼ|wⱼ` (see "Answers retired by age" in the module docs).
    /// A local model keeps no inverse: its bound comes from [`GpModel::retire_oldest`]
    /// (here infinite).
    pub fn retire_bound(&self, i: usize) -> (f64, f64) {
        if self.local.is_some() {
            return (f64::INFINITY, f64::INFINITY);
        }
        let b: f64 = self.hyper.signal_var
            * (0..self.data.len())
                .map(|j| self.inverse[(i, j)].abs() * self.time_weights[j])
                .sum::<f64>();
        let bii = self.inverse[(i, i)];
        (b * self.alpha[i].abs() / bii, b * b / bii)
    }

    /// The hyperparameters.
    pub fn hyper(&self) -> GpHyper {
        self.hyper
    }

    /// α = (K + diag)⁻¹(y − m).
    pub fn alpha(&self) -> &[f64] {
        &self.alpha
    }

    /// The jitter added to the diagonal by the jitter policy (0 when none was needed).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// `(K + diag)⁻¹`, symmetric n×n (the GPU backend uploads it).
    pub(crate) fn inverse(&self) -> &Mat<f64> {
        &self.inverse
    }

    /// The training set.
    pub fn data(&self) -> &TrainingSet {
        &self.data
    }

    /// The log marginal likelihood of the data under the hyperparameters.
    pub fn log_marginal_likelihood(&self) -> f64 {
        let n = self.data.len() as f64;
        let fit: f64 = self
            .data
            .targets
            .iter()
            .zip(&self.alpha)
            .map(|(y, a)| (y - self.hyper.prior_mean) * a)
            .sum();
        -0.5 * fit - self.log_det_half - 0.5 * n * (2.0 * std::f64::consts::PI).ln()
    }

    /// Exact posterior mean and variance at one point, at the prediction time. A local
    /// model has no dense inverse for the variance (its layer is predicted on a grid,
    /// [`GpModel::predict_grid`]): an error.
    pub fn predict_point(&self, q: [f64; 2]) -> Result<(f64, f64)> {
        if self.inverse.nrows() != self.data.len() {
            return Err(Error::InvalidArgument(format!(
                "a point's exact variance needs the dense model's inverse; this model of {} answers is local: predict it on a grid",
                self.data.len()
            )));
        }
        let k = self.hyper.kernel();
        let ks: Vec<f64> = self
            .data
            .points
            .iter()
            .zip(&self.time_weights)
            .map(|(p, w)| k.eval(q, *p) * w)
            .collect();
        let mean =
            self.hyper.prior_mean + ks.iter().zip(&self.alpha).map(|(a, b)| a * b).sum::<f64>();
        let n = ks.len();
        let mut quad = 0.0;
        for j in 0..n {
            let col = self.inverse.col(j);
            let mut s = 0.0;
            for i in 0..n {
                s += col[i] * ks[i];
            }
            quad += s * ks[j];
        }
        Ok((mean, (self.hyper.signal_var - quad).max(0.0)))
    }

    /// The neighbourhood radius, metres, that guarantees `tolerance` (see the module docs)
    /// for an answer of time weight 1: the largest of [`GpModel::answer_radii`].
    pub fn compact_radius(&self, tolerance: f64) -> f64 {
        self.hyper.kernel().radius_for(self.compact_eps(tolerance))
    }

    /// ε of the compact path for `tolerance`: a skipped answer's kernel at a cell is
    /// below `ε·σf²`.
    fn compact_eps(&self, tolerance: f64) -> f64 {
        self.mean_eps(tolerance).min(self.deviation_eps(tolerance))
    }

    /// ε for the mean alone: `|Δμ| ≤ ε·σf²·‖α‖₁ ≤ τ`.
    fn mean_eps(&self, tolerance: f64) -> f64 {
        let alpha_l1: f64 = self.alpha.iter().map(|a| a.abs()).sum();
        if alpha_l1 > 0.0 {
            tolerance / (self.hyper.signal_var * alpha_l1)
        } else {
            1.0
        }
    }

    /// ε for the standard deviation (see the module docs).
    fn deviation_eps(&self, tolerance: f64) -> f64 {
        let sf2 = self.hyper.signal_var;
        let sf = sf2.sqrt();
        let n = self.data.len() as f64;
        // Deviation: e(2σf + e) ≤ τ², e = √n·ε·σf²/σn,min.
        let e_max = -sf + (sf2 + tolerance * tolerance).sqrt();
        e_max * self.min_noise.sqrt() / (n.sqrt() * sf2)
    }

    /// Each answer's radius for `tolerance`, metres: `ℓ·√(2 ln(wᵢ/ε))`, or −1 (it enters
    /// no cell) when its time weight wᵢ is at most ε.
    pub fn answer_radii(&self, tolerance: f64) -> Vec<f64> {
        self.radii_for(self.compact_eps(tolerance))
    }

    /// Each answer's radius for ε (see [`GpModel::answer_radii`]).
    fn radii_for(&self, eps: f64) -> Vec<f64> {
        let k = self.hyper.kernel();
        self.time_weights
            .iter()
            .map(|w| {
                if *w > eps {
                    k.radius_for(eps / w)
                } else {
                    -1.0
                }
            })
            .collect()
    }

    /// The answers' radii of a prediction mode, metres (infinite for the exact mode), and
    /// the largest of them.
    pub fn mode_radii(&self, mode: PredictMode) -> Result<(Vec<f64>, f64)> {
        match mode {
            PredictMode::Exact => Ok((vec![f64::INFINITY; self.data.len()], f64::INFINITY)),
            PredictMode::Compact { tolerance } => {
                check_tolerance(tolerance)?;
                let radii = self.answer_radii(tolerance);
                let max = radii.iter().copied().fold(0.0, f64::max);
                Ok((radii, max))
            }
        }
    }

    /// The mean alone at every cell centre of `grid`, into `mean` (row-major), within the
    /// mode's τ of the exact mean (the compact rule with the mean's own ε,
    /// `|Δμ| ≤ ε·σf²·‖α‖₁ ≤ τ`, whose radius is smaller than the deviation's), at a
    /// fraction of [`GpModel::predict_grid`]'s cost: a cost map of risk 0 needs the mean
    /// only. Returns, per 32×32 tile (row-major), whether any answer reaches it (the
    /// others hold the prior mean exactly).
    pub fn predict_mean_into(
        &self,
        grid: &GridSpec,
        mode: PredictMode,
        mean: &mut [f64],
    ) -> Result<Vec<bool>> {
        self.predict_mean_tiles(grid, mode, mean, None)
    }

    /// [`GpModel::predict_mean_into`] on the tiles marked in `only` (row-major over the
    /// 32×32 tiles; all of them for `None`), the other cells of `mean` left as they are
    /// (and reported as reached by no answer).
    pub(crate) fn predict_mean_tiles(
        &self,
        grid: &GridSpec,
        mode: PredictMode,
        mean: &mut [f64],
        only: Option<&[bool]>,
    ) -> Result<Vec<bool>> {
        if mean.len() != grid.cells() {
            return Err(Error::InvalidArgument(format!(
                "{} means for a grid of {} cells",
                mean.len(),
                grid.cells()
            )));
        }
        // The mean's own bound, wider than the deviation's: far fewer answers per tile.
        let radii = match mode {
            PredictMode::Exact => vec![f64::INFINITY; self.data.len()],
            PredictMode::Compact { tolerance } => {
                check_tolerance(tolerance)?;
                self.radii_for(self.mean_eps(tolerance))
            }
        };
        let (w, h) = (grid.width(), grid.height());
        let tw = w.div_ceil(TILE);
        let hyper = &self.hyper;
        let k = hyper.kernel();
        let pts = &self.data.points;
        let lists = tile_lists(grid, pts, &radii, only);
        let marked = |t: usize| only.is_none_or(|o| o[t]);
        // Each answer that reaches a tile to predict: its kernel's axis factors over the
        // columns and rows of every tile it reaches, computed once (not once a tile).
        let mut needed = vec![false; pts.len()];
        for (t, l) in lists.iter().enumerate() {
            if marked(t) {
                for &i in l {
                    needed[i as usize] = true;
                }
            }
        }
        let tables: Vec<Option<AxisTable>> = (0..pts.len())
            .into_par_iter()
            .map(|i| needed[i].then(|| AxisTable::new(grid, &k, pts[i], radii[i])))
            .collect();
        mean.par_chunks_mut(TILE * w)
            .zip(lists.par_chunks(tw))
            .enumerate()
            .for_each(|(ty, (band, band_lists))| {
                let r0 = ty * TILE;
                let r1 = (r0 + TILE).min(h);
                let nr = r1 - r0;
                // Scratch kept across the band's tiles (each use overwrites what it reads).
                let (mut gx, mut gy, mut out) =
                    (Mat::<f64>::new(), Mat::<f64>::new(), Mat::<f64>::new());
                for (tx, near) in band_lists.iter().enumerate() {
                    if !marked(ty * tw + tx) {
                        continue;
                    }
                    let c0 = tx * TILE;
                    let c1 = (c0 + TILE).min(w);
                    let nc = c1 - c0;
                    let ns = near.len();
                    // The tile's μ − m = Σᵢ aᵢ·gxᵢ·gyᵢᵀ, transposed (one column a tile row):
                    // one product (columns × answers) · (answers × rows).
                    gx.resize_with(nc, ns, |_, _| 0.0);
                    gy.resize_with(nr, ns, |_, _| 0.0);
                    for (j, &i) in near.iter().enumerate() {
                        let i = i as usize;
                        let t = tables[i]
                            .as_ref()
                            .expect("every answer of a tile to predict has its table");
                        let a = self.alpha[i] * hyper.signal_var * self.time_weights[i];
                        gx.col_as_slice_mut(j)
                            .copy_from_slice(&t.x[c0 - t.c0..c1 - t.c0]);
                        for (d, y) in gy
                            .col_as_slice_mut(j)
                            .iter_mut()
                            .zip(&t.y[r0 - t.r0..r1 - t.r0])
                        {
                            *d = a * y;
                        }
                    }
                    out.resize_with(nc, nr, |_, _| 0.0);
                    if ns == 0 {
                        out.fill(0.0);
                    } else {
                        faer::linalg::matmul::matmul(
                            out.as_mut(),
                            Accum::Replace,
                            gx.as_ref(),
                            gy.as_ref().transpose(),
                            1.0,
                            Par::Seq,
                        );
                        crate::simd::clear_upper_vector_state();
                    }
                    for rr in 0..nr {
                        let row = &mut band[rr * w + c0..rr * w + c1];
                        for (v, d) in row.iter_mut().zip(out.col_as_slice(rr)) {
                            *v = hyper.prior_mean + d;
                        }
                    }
                }
            });
        Ok(lists.iter().map(|l| !l.is_empty()).collect())
    }

    /// Mean and variance at every cell centre of `grid`. `progress`, when given, is called
    /// with the number of cells finished as each tile completes.
    pub fn predict_grid(
        &self,
        grid: &GridSpec,
        mode: PredictMode,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<GpLayer> {
        memory::check(
            format!(
                "a {} layer (mean and variance, f64)",
                crate::memory::dims(grid)
            ),
            grid.cells() as u128 * 16,
        )?;
        if let Some(fit) = &self.local {
            if self.growing.is_some() {
                // Grown answer by answer: the selected inverse the variance needs is the
                // batch fit's, so fit the answers as they now stand.
                let PredictMode::Compact { tolerance } = mode else {
                    return self.predict_grid_local(fit, grid, mode, progress);
                };
                let mut fresh = GpModel::fit_local(&self.data, self.hyper, tolerance)?;
                fresh.set_at(self.at)?;
                return fresh.predict_grid(grid, mode, progress);
            }
            return self.predict_grid_local(fit, grid, mode, progress);
        }
        let (radii, radius) = self.mode_radii(mode)?;
        let (w, h) = (grid.width(), grid.height());
        let mut mean = vec![0.0; grid.cells()];
        let mut variance = vec![0.0; grid.cells()];
        let neighbours: usize = mean
            .par_chunks_mut(TILE * w)
            .zip(variance.par_chunks_mut(TILE * w))
            .enumerate()
            .map(|(ty, (mband, vband))| {
                let r0 = ty * TILE;
                let r1 = (r0 + TILE).min(h);
                let mut used = 0;
                let mut scratch = TileScratch::new();
                for c0 in (0..w).step_by(TILE) {
                    let c1 = (c0 + TILE).min(w);
                    used +=
                        self.predict_tile(grid, r0..r1, c0..c1, &radii, mband, vband, &mut scratch);
                    if let Some(p) = progress {
                        p(((r1 - r0) * (c1 - c0)) as u64);
                    }
                }
                used
            })
            .sum();
        let tiles = h.div_ceil(TILE) * w.div_ceil(TILE);
        Ok(GpLayer {
            mean,
            variance,
            radius: radius.is_finite().then_some(radius),
            mean_neighbours: neighbours as f64 / tiles as f64,
            bounds: None,
        })
    }

    /// [`GpModel::predict_grid`] for a local model: the mean from α̃ with half of τ for
    /// its compact rule, the variance of [`local::predict_variance`].
    fn predict_grid_local(
        &self,
        fit: &local::LocalFit,
        grid: &GridSpec,
        mode: PredictMode,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<GpLayer> {
        let PredictMode::Compact { tolerance } = mode else {
            return Err(Error::InvalidArgument(
                "a local model predicts within a tolerance: the exact mode needs the dense model"
                    .to_string(),
            ));
        };
        check_tolerance(tolerance)?;
        let mut mean = vec![0.0; grid.cells()];
        self.predict_mean_tiles(
            grid,
            PredictMode::Compact {
                tolerance: 0.5 * tolerance,
            },
            &mut mean,
            None,
        )?;
        let (_, radius) = self.mode_radii(mode)?;
        // The interpolant's radii: where an answer's kernel may reach δ.
        let radii = self.radii_for(fit.delta / self.hyper.signal_var);
        let mut variance = vec![0.0; grid.cells()];
        let (vbound, neighbours) = local::predict_variance(
            &self.data,
            &self.hyper,
            &self.time_weights,
            self.min_noise,
            fit,
            &radii,
            grid,
            tolerance,
            &mut variance,
            progress,
        )?;
        Ok(GpLayer {
            mean,
            variance,
            radius: radius.is_finite().then_some(radius),
            mean_neighbours: neighbours,
            bounds: Some([0.5 * tolerance + fit.mean_solve_bound(), vbound]),
        })
    }

    /// Predicts one tile into the band buffers (whose row 0 is grid row `rows.start`);
    /// returns the number of observations used.
    #[allow(clippy::too_many_arguments)]
    fn predict_tile(
        &self,
        grid: &GridSpec,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
        radii: &[f64],
        mband: &mut [f64],
        vband: &mut [f64],
        s: &mut TileScratch,
    ) -> usize {
        let w = grid.width();
        let hyper = &self.hyper;
        let k = hyper.kernel();
        let tile = TileBox::new(grid, rows.clone(), cols.clone());
        s.gather_near(&self.data.points, radii, &tile);
        let ns = s.near.len();
        let (nr, nc) = (rows.len(), cols.len());
        let band_cell = |rr: usize, cc: usize| rr * w + cols.start + cc;
        if ns == 0 {
            for rr in 0..nr {
                for cc in 0..nc {
                    mband[band_cell(rr, cc)] = hyper.prior_mean;
                    vband[band_cell(rr, cc)] = hyper.signal_var;
                }
            }
            return 0;
        }
        let pts = &self.data.points;
        let res = grid.resolution();
        let nt = nr * nc;
        // k* for every cell of the tile, one column per observation. The kernel is
        // separable, so a column costs one exponential per tile row and per tile column.
        let mut kt = Mat::<f64>::zeros(nt, ns);
        for (j, &i) in s.near.iter().enumerate() {
            let p = pts[i];
            let sw = hyper.signal_var * self.time_weights[i];
            k.axis_factors(grid.col_x(cols.start) - p[0], res, nc, &mut s.gx);
            k.axis_factors(grid.row_y(rows.start) - p[1], -res, nr, &mut s.gy);
            let col = kt.col_as_slice_mut(j);
            for rr in 0..nr {
                let gy = sw * s.gy[rr];
                for (d, gx) in col[rr * nc..(rr + 1) * nc].iter_mut().zip(&s.gx) {
                    *d = gy * gx;
                }
            }
        }
        self.tile_moments(&kt, s);
        for rr in 0..nr {
            let t = rr * nc;
            mband[band_cell(rr, 0)..band_cell(rr, 0) + nc].copy_from_slice(&s.mu[t..t + nc]);
            vband[band_cell(rr, 0)..band_cell(rr, 0) + nc].copy_from_slice(&s.var[t..t + nc]);
        }
        ns
    }

    /// The tile's moments from its k* (`kt`, one row per place, one column per answer of
    /// `s.near`): the mean into `s.mu` and the variance σf² − k*ᵀB_SS k* (clamped at 0)
    /// into `s.var`.
    fn tile_moments(&self, kt: &Mat<f64>, s: &mut TileScratch) {
        let hyper = &self.hyper;
        let (nt, ns) = (kt.nrows(), kt.ncols());
        // B_SS, the block of (K + diag)⁻¹ over the tile's observations, and its Cholesky
        // factor; neighbouring tiles often see the same observations, so it is kept.
        if s.block_for != s.near {
            let gather = || Mat::from_fn(ns, ns, |a, b| self.inverse[(s.near[a], s.near[b])]);
            s.block = gather();
            let req =
                llt_factor::cholesky_in_place_scratch::<f64>(ns, Par::Seq, Default::default());
            let mut mem = MemBuffer::new(req);
            s.factored = llt_factor::cholesky_in_place(
                s.block.as_mut(),
                Default::default(),
                Par::Seq,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .is_ok();
            if !s.factored {
                // Rounding made the block indefinite: keep it whole for the product kᵀ(Bk).
                s.block = gather();
            }
            s.block_for.clone_from(&s.near);
        }
        let factored = s.factored;
        let mut v = Mat::<f64>::zeros(nt, ns);
        // kᵀBk = |Rᵀk|² with B = RRᵀ: one triangular product (or kᵀ(Bk) unfactored).
        triangular::matmul(
            v.as_mut(),
            BlockStructure::Rectangular,
            Accum::Replace,
            kt.as_ref(),
            BlockStructure::Rectangular,
            s.block.as_ref(),
            if factored {
                BlockStructure::TriangularLower
            } else {
                BlockStructure::Rectangular
            },
            1.0,
            Par::Seq,
        );
        // The product above may leave the vector unit in a state that slows the plain
        // loops below and the next tile's exponentials fourfold (see `simd`).
        crate::simd::clear_upper_vector_state();
        s.mu.clear();
        s.mu.resize(nt, hyper.prior_mean);
        s.var.clear();
        s.var.resize(nt, 0.0);
        for (j, &i) in s.near.iter().enumerate() {
            let a = self.alpha[i];
            let (kc, vc) = (kt.col_as_slice(j), v.col_as_slice(j));
            for (m, kv) in s.mu.iter_mut().zip(kc) {
                *m += a * kv;
            }
            if factored {
                for (q, vv) in s.var.iter_mut().zip(vc) {
                    *q += vv * vv;
                }
            } else {
                for ((q, vv), kv) in s.var.iter_mut().zip(vc).zip(kc) {
                    *q += vv * kv;
                }
            }
        }
        for q in &mut s.var {
            *q = (hyper.signal_var - *q).max(0.0);
        }
    }

    /// k* for the points `run` (rows) and the answers `near` (columns). Where the points
    /// share few distinct x and y values (a grid's cells, a row of samples) the kernel is
    /// the product of its x and y factors, one exponential per distinct value and answer;
    /// scattered points take one exponential per pair.
    fn points_kt(&self, k: &Rbf, points: &[[f64; 2]], run: &[u32], near: &[usize]) -> Mat<f64> {
        let distinct = |axis: usize| {
            let mut v: Vec<f64> = run.iter().map(|&i| points[i as usize][axis]).collect();
            v.sort_unstable_by(f64::total_cmp);
            v.dedup();
            v
        };
        let (ux, uy) = (distinct(0), distinct(1));
        if ux.len() + uy.len() >= run.len() {
            return Mat::from_fn(run.len(), near.len(), |a, j| {
                let i = near[j];
                k.eval(points[run[a] as usize], self.data.points[i]) * self.time_weights[i]
            });
        }
        let factors = |u: &[f64], axis: usize| {
            Mat::from_fn(u.len(), near.len(), |a, j| {
                k.axis_factor(u[a] - self.data.points[near[j]][axis])
            })
        };
        let (fx, fy) = (factors(&ux, 0), factors(&uy, 1));
        let index = |u: &[f64], v: f64| u.partition_point(|w| w.total_cmp(&v).is_lt());
        let at: Vec<(usize, usize)> = run
            .iter()
            .map(|&i| {
                let p = points[i as usize];
                (index(&ux, p[0]), index(&uy, p[1]))
            })
            .collect();
        let sw = near
            .iter()
            .map(|&i| self.hyper.signal_var * self.time_weights[i]);
        let mut kt = Mat::<f64>::zeros(run.len(), near.len());
        for (j, w) in sw.enumerate() {
            let (cx, cy) = (fx.col_as_slice(j), fy.col_as_slice(j));
            for (d, &(a, b)) in kt.col_as_slice_mut(j).iter_mut().zip(&at) {
                *d = w * cy[b] * cx[a];
            }
        }
        kt
    }

    /// Mean and variance at each of `points` (metres), at the prediction time, within the
    /// mode's τ of the exact posterior as [`GpModel::predict_grid`] (the same compact rule
    /// and the same product, on runs of nearby points instead of tiles): the results in
    /// the points' order. A local model has no dense inverse for the variance: an error,
    /// as [`GpModel::predict_point`].
    pub fn predict_points(
        &self,
        points: &[[f64; 2]],
        mode: PredictMode,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        if self.inverse.nrows() != self.data.len() {
            return Err(Error::InvalidArgument(format!(
                "points' variances need the dense model's inverse; this model of {} answers is local: predict it on a grid",
                self.data.len()
            )));
        }
        if let Some((i, p)) = points
            .iter()
            .enumerate()
            .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(Error::InvalidArgument(format!(
                "point {i} is ({}, {}): every point needs finite coordinates",
                p[0], p[1]
            )));
        }
        memory::check(
            format!("the mean and variance of {} points (f64)", points.len()),
            points.len() as u128 * 24,
        )?;
        let (radii, _) = self.mode_radii(mode)?;
        // Buckets a length scale wide, row by row, cut into runs of at most POINTS_PER_RUN
        // points: a run's answers are those within their radius of its points' box.
        let side = self.hyper.length_scale;
        let keys: Vec<(i64, i64)> = points
            .iter()
            .map(|p| ((p[1] / side).floor() as i64, (p[0] / side).floor() as i64))
            .collect();
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        order.sort_unstable_by_key(|&i| (keys[i as usize], i));
        let mut runs: Vec<&[u32]> = Vec::new();
        for bucket in order.chunk_by(|a, b| keys[*a as usize] == keys[*b as usize]) {
            runs.extend(bucket.chunks(POINTS_PER_RUN));
        }
        let k = self.hyper.kernel();
        let done: Vec<(Vec<f64>, Vec<f64>)> = runs
            .par_iter()
            .map_init(TileScratch::new, |s, run| {
                let mut bbox = TileBox {
                    x: [f64::INFINITY, f64::NEG_INFINITY],
                    y: [f64::INFINITY, f64::NEG_INFINITY],
                };
                for &i in run.iter() {
                    let p = points[i as usize];
                    bbox.x = [bbox.x[0].min(p[0]), bbox.x[1].max(p[0])];
                    bbox.y = [bbox.y[0].min(p[1]), bbox.y[1].max(p[1])];
                }
                s.gather_near(&self.data.points, &radii, &bbox);
                if s.near.is_empty() {
                    let n = run.len();
                    return (
                        vec![self.hyper.prior_mean; n],
                        vec![self.hyper.signal_var; n],
                    );
                }
                let kt = self.points_kt(&k, points, run, &s.near);
                self.tile_moments(&kt, s);
                (s.mu.clone(), s.var.clone())
            })
            .collect();
        let mut mean = vec![0.0; points.len()];
        let mut variance = vec![0.0; points.len()];
        for (run, (m, v)) in runs.iter().zip(done) {
            for (a, &i) in run.iter().enumerate() {
                mean[i as usize] = m[a];
                variance[i as usize] = v[a];
            }
        }
        Ok((mean, variance))
    }
}

/// The most points [`GpModel::predict_points`] predicts in one product (a tile's cells).
const POINTS_PER_RUN: usize = TILE * TILE;

/// Fails unless `tolerance` is a positive number.
fn check_tolerance(tolerance: f64) -> Result<()> {
    if tolerance.is_finite() && tolerance > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "tolerance must be a positive number, got {tolerance}"
        )))
    }
}

/// For every 32×32 tile of `grid` (row-major), the points (indices, ascending) within
/// their own radius of the tile (`TileBox::within`; a negative radius reaches none), found
/// from each point's box of tiles: linear in the points and the tiles they reach, not in
/// points × tiles. With `only`, the tiles not marked there keep empty lists.
pub(crate) fn tile_lists(
    grid: &GridSpec,
    points: &[[f64; 2]],
    radii: &[f64],
    only: Option<&[bool]>,
) -> Vec<Vec<u32>> {
    let (w, h) = (grid.width(), grid.height());
    let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let mut lists: Vec<Vec<u32>> = vec![Vec::new(); tw * th];
    for (i, p) in points.iter().enumerate() {
        tiles_within(grid, *p, radii[i], only, |t| lists[t].push(i as u32));
    }
    lists
}

/// Calls `visit` with every tile (row-major index) within radius `r` of `p` (none for a
/// negative radius), of those `only` marks where it is given.
pub(crate) fn tiles_within(
    grid: &GridSpec,
    p: [f64; 2],
    r: f64,
    only: Option<&[bool]>,
    mut visit: impl FnMut(usize),
) {
    let (w, h) = (grid.width(), grid.height());
    let tw = w.div_ceil(TILE);
    let Some((tx0, tx1, ty0, ty1)) = answer_tiles(grid, p, r) else {
        return;
    };
    for ty in ty0..=ty1 {
        let rows = ty * TILE..((ty + 1) * TILE).min(h);
        for tx in tx0..=tx1 {
            if only.is_some_and(|o| !o[ty * tw + tx]) {
                continue;
            }
            let tile = TileBox::new(grid, rows.clone(), tx * TILE..((tx + 1) * TILE).min(w));
            if tile.within(p, r) {
                visit(ty * tw + tx);
            }
        }
    }
}

/// The tiles an answer at `p` with radius `r` may reach, `(tx0, tx1, ty0, ty1)` inclusive
/// (every tile for an infinite radius); `None` for a negative radius.
pub(crate) fn answer_tiles(
    grid: &GridSpec,
    p: [f64; 2],
    r: f64,
) -> Option<(usize, usize, usize, usize)> {
    let (w, h) = (grid.width(), grid.height());
    let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let (o, res) = (grid.origin(), grid.resolution());
    let tile_of_col = |x: f64| (((x - o[0]) / res).floor().max(0.0) as usize / TILE).min(tw - 1);
    let tile_of_row = |y: f64| {
        let r = h as f64 - 1.0 - ((y - o[1]) / res).floor();
        (r.max(0.0) as usize / TILE).min(th - 1)
    };
    if r < 0.0 {
        None
    } else if r.is_finite() {
        Some((
            tile_of_col(p[0] - r),
            tile_of_col(p[0] + r),
            tile_of_row(p[1] + r),
            tile_of_row(p[1] - r),
        ))
    } else {
        Some((0, tw - 1, 0, th - 1))
    }
}

/// One answer's kernel axis factors ([`Rbf::axis_factors`]) over the columns and the rows
/// of the tiles it reaches.
struct AxisTable {
    c0: usize,
    x: Vec<f64>,
    r0: usize,
    y: Vec<f64>,
}

impl AxisTable {
    fn new(grid: &GridSpec, k: &Rbf, p: [f64; 2], radius: f64) -> Self {
        let (w, h, res) = (grid.width(), grid.height(), grid.resolution());
        let (tx0, tx1, ty0, ty1) = answer_tiles(grid, p, radius).unwrap_or((0, 0, 0, 0));
        let (c0, c1) = (tx0 * TILE, ((tx1 + 1) * TILE).min(w));
        let (r0, r1) = (ty0 * TILE, ((ty1 + 1) * TILE).min(h));
        let (mut x, mut y) = (Vec::new(), Vec::new());
        k.axis_factors(grid.col_x(c0) - p[0], res, c1 - c0, &mut x);
        k.axis_factors(grid.row_y(r0) - p[1], -res, r1 - r0, &mut y);
        AxisTable { c0, x, r0, y }
    }
}

/// `kt(at − tᵢ)` for every time.
fn time_weights(hyper: &GpHyper, times: &[f64], at: f64) -> FrontVec<f64> {
    times.iter().map(|t| hyper.time_factor(at - t)).collect()
}

/// The bounding box of a tile's cell centres, metres: the compact path's neighbourhood
/// rule (an observation enters a tile when it is within the radius of this box), shared by
/// the CPU path and the GPU's neighbour lists.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TileBox {
    /// x of the first and last column's centres.
    pub(crate) x: [f64; 2],
    /// y of the last and first row's centres (bottom, top).
    pub(crate) y: [f64; 2],
}

impl TileBox {
    /// The box of grid rows `rows` × columns `cols`.
    pub(crate) fn new(
        grid: &GridSpec,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
    ) -> Self {
        TileBox {
            x: [grid.col_x(cols.start), grid.col_x(cols.end - 1)],
            y: [grid.row_y(rows.end - 1), grid.row_y(rows.start)],
        }
    }

    /// The distance from `p` to the box, metres (0 inside).
    pub(crate) fn distance(&self, p: [f64; 2]) -> f64 {
        let dx = gap(self.x, p[0]);
        let dy = gap(self.y, p[1]);
        dx.hypot(dy)
    }

    /// Whether `p` is within `radius` of the box (never for a negative radius).
    pub(crate) fn within(&self, p: [f64; 2], radius: f64) -> bool {
        if radius < 0.0 {
            return false;
        }
        let dx = gap(self.x, p[0]);
        let dy = gap(self.y, p[1]);
        dx * dx + dy * dy <= radius * radius
    }
}

/// The distance from `v` to the interval `[span[0], span[1]]` (0 inside).
#[inline]
pub(crate) fn gap(span: [f64; 2], v: f64) -> f64 {
    (span[0] - v).max(v - span[1]).max(0.0)
}

/// Buffers reused from tile to tile within one band.
struct TileScratch {
    near: Vec<usize>,
    /// The observations `block` was made for.
    block_for: Vec<usize>,
    /// B_SS's Cholesky factor (lower), or B_SS itself when it did not factor.
    block: Mat<f64>,
    factored: bool,
    gx: Vec<f64>,
    gy: Vec<f64>,
    mu: Vec<f64>,
    /// The variance a place (the quadratic form k*ᵀB_SS k* while it is summed).
    var: Vec<f64>,
}

impl TileScratch {
    /// `near` := the answers (indices, ascending) within their own radius of `place`.
    fn gather_near(&mut self, answers: &[[f64; 2]], radii: &[f64], place: &TileBox) {
        self.near.clear();
        self.near.extend(
            answers
                .iter()
                .enumerate()
                .filter_map(|(i, p)| place.within(*p, radii[i]).then_some(i)),
        );
    }

    fn new() -> Self {
        TileScratch {
            near: Vec::new(),
            block_for: Vec::new(),
            block: Mat::new(),
            factored: false,
            gx: Vec::new(),
            gy: Vec::new(),
            mu: Vec::new(),
            var: Vec::new(),
        }
    }
}
