//! The engine's one pipeline: a [`Session`] holds the geometric map and its inflation,
//! the crowd layers (their answers, GP fit, mean and variance), the fusion weights, the
//! fused cost map and the planner's parameters, on one [`Backend`]. Data flow one way —
//! answers → layers → fuse → plan — and on the GPU stay on the device between stages.
//! `amg map`, `cost`, `plan`, `demo` and `live` are thin clients of it.
//!
//! A session recomputes lazily: [`Session::observe`], [`Session::set_time`] and
//! [`Session::set_weights`] mark what they change as stale, and the next
//! [`Session::update`] (which [`Session::plan`] and the readers call) refits and
//! re-predicts the stale layers and re-fuses.
//!
//! # Example
//!
//! ```
//! use amg_engine::backend::CpuBackend;
//! use amg_engine::costmap::Inflation;
//! use amg_engine::formats::OccupancyGrid;
//! use amg_engine::gp::GpHyper;
//! use amg_engine::observation::Observation;
//! use amg_engine::session::{LayerSpec, Session, SessionParams};
//! use amg_engine::GridSpec;
//!
//! // A 20 m × 10 m yard of 0.25 m cells with a wall across its middle, gap at the top.
//! let grid = GridSpec::new(80, 40, 0.25, [0.0, 0.0]).unwrap();
//! let occ = OccupancyGrid::from_blocks(grid, 0.0, &[[9.5, 10.5, 0.0, 7.0]]);
//! let params = SessionParams { inflation: Some(Inflation::default()), ..Default::default() };
//! let mut session = Session::new(&occ, params, Box::new(CpuBackend)).unwrap();
//! let crowd = session.add_gp_layer(LayerSpec::new("crowd", GpHyper::default()));
//!
//! let before = session.plan([2.0, 5.0], [18.0, 5.0]).unwrap();
//! // A crowd seen at the gap: the route still has to pass it, but it costs more now.
//! let answers = vec![Observation::new(10.0, 8.5, 1.0), Observation::new(10.0, 9.0, 1.0)];
//! assert_eq!(session.observe(crowd, answers).unwrap().accepted, 2);
//! let after = session.plan([2.0, 5.0], [18.0, 5.0]).unwrap();
//! assert!(after.cost > before.cost);
//! assert_eq!(session.update(None).unwrap().layers[0].used, 2);
//! ```

use crate::backend::{Backend, CostsData, FuseInputs, LayerData};
use crate::costmap::{CostMap, Inflation};
use crate::formats::OccupancyGrid;
use crate::formats::layer::{self, LayerInfo, LayerPaths};
use crate::gp::{
    self, FitMethod, FitReport, GpHyper, GpLayer, GpModel, HyperBounds, PredictMode, TrainingSet,
};
use crate::kernel::TimeKernel;
use crate::observation::Observation;
use crate::plan::{self, Cell, PlanParams, Route};
use crate::{Endpoint, Error, GridSpec, PlanFailure, Result, render};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Instant;

/// A crowd layer's fusion weight by default, against the geometric layer's 1 (the crowd
/// replay, `amg_replay`, chose 2 over the paper's 1:1).
pub const DEFAULT_CROWD_WEIGHT: f64 = 2.0;

/// How far an answer's time may lie from the newest answer's, ahead or behind, in a
/// session that limits it ([`Session::set_time_jump_limit`]; `amg live` and `amg ros` do):
/// a week, seconds. A robot switched off over a weekend comes back within it; the common
/// clock mistakes do not: nanoseconds read as seconds (10⁹× the stamp), a clock from the
/// epoch after one from boot (~1.7·10⁹ s), a zero stamp after real ones. Under the default
/// Gaussian time kernel (ℓt 480 s) a jump of an hour already retires every earlier answer.
pub const DEFAULT_TIME_JUMP_S: f64 = 7.0 * 86_400.0;

/// κ by default: the mean alone enters the fusion (the paper's setting; the crowd replay
/// kept it).
pub const DEFAULT_RISK: f64 = 0.0;

/// How the session builds and fuses its cost map, and plans on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionParams {
    /// The geometric layer's inflation; `None` plans on the occupancy map as it is
    /// (occupied = lethal, no inflation), as the Moving AI benchmark does.
    pub inflation: Option<Inflation>,
    /// The geometric layer's fusion weight.
    pub geometric_weight: f64,
    /// κ: a GP layer enters the fusion as `clamp(μ + κ·σ, 0, 1)`.
    pub risk: f64,
    /// How costs become traversal weights.
    pub plan: PlanParams,
}

impl Default for SessionParams {
    fn default() -> Self {
        SessionParams {
            inflation: Some(Inflation::default()),
            geometric_weight: 1.0,
            risk: DEFAULT_RISK,
            plan: PlanParams::default(),
        }
    }
}

/// A crowd layer fitted by the GP from its answers.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSpec {
    /// Its name (files, reports).
    pub name: String,
    /// Its fusion weight.
    pub weight: f64,
    /// The hyperparameters (the start of the fit when `fit_hyper`).
    pub hyper: GpHyper,
    /// Fit the hyperparameters by the log marginal likelihood at each refit.
    pub fit_hyper: bool,
    /// Exact or compact prediction.
    pub mode: PredictMode,
    /// The dense exact model, the local one, or by the number of answers.
    pub method: FitMethod,
}

impl LayerSpec {
    /// A layer of weight 1 with `hyper`, not fitted, compact prediction.
    pub fn new(name: &str, hyper: GpHyper) -> Self {
        LayerSpec {
            name: name.to_string(),
            weight: 1.0,
            hyper,
            fit_hyper: gp::DEFAULT_FIT_HYPER,
            mode: PredictMode::default(),
            method: FitMethod::default(),
        }
    }
}

/// Why an answer cannot enter a layer.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Rejection {
    /// Its position or time is NaN or infinite.
    #[error("its position or time is not finite")]
    NotFinite,
    /// It lies outside the map, whose extent is `[x0, x1, y0, y1]`; `cell` is where it
    /// would be, `(row, col)`, row 0 at the top.
    #[error("({}, {}) lies outside the map ({} … {} m, {} … {} m), at cell (row {}, col {})", point[0], point[1], extent[0], extent[1], extent[2], extent[3], cell.0, cell.1)]
    Outside {
        /// The answer's position, metres.
        point: [f64; 2],
        /// The cell it would fall in.
        cell: (i64, i64),
        /// The map's extent, metres.
        extent: [f64; 4],
    },
    /// It has no time, and the layer's time kernel needs one.
    #[error("has no time t, and the {0} time kernel needs one (the static kernel does not)")]
    NoTime(TimeKernel),
    /// Its time lies farther from the newest answer's than the session allows
    /// ([`Session::set_time_jump_limit`]).
    #[error("has time t = {t} s, {} s {} the newest answer's ({newest} s): more than the {limit} s a stamp may jump (nanoseconds read as seconds, or another clock?)", (t - newest).abs(), if t > newest { "ahead of" } else { "behind" })]
    TimeJump {
        /// The answer's time, seconds.
        t: f64,
        /// The newest answer's time before it, seconds.
        newest: f64,
        /// The limit, seconds.
        limit: f64,
    },
}

/// What [`Session::observe`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Observed {
    /// Answers accepted.
    pub accepted: usize,
    /// Answers the layer holds now.
    pub held: usize,
}

/// One layer's part of the last update.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LayerReport {
    /// The layer's name.
    pub name: String,
    /// Answers it holds.
    pub answers: usize,
    /// Answers fitted (crowd/free within the time window).
    pub used: usize,
    /// Answers left out as older than the time window at the prediction time.
    pub retired: usize,
    /// The largest bound (`GpModel::retire_bound`: |Δμ|, Δσ²) on what retiring one answer
    /// moved the layer, over the answers this update retired from the fitted model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retire_bound: Option<[f64; 2]>,
    /// `unknown` answers (held, never fitted).
    pub unknown: usize,
    /// The hyperparameters predicted with (fitted when asked).
    pub hyper: GpHyper,
    /// Log marginal likelihood of the fit (`None` with no answer to fit).
    pub log_marginal_likelihood: Option<f64>,
    /// LML evaluations of the hyperparameter fit (`None` when not fitted).
    pub lml_evaluations: Option<usize>,
    /// The jitter the factorisation needed.
    pub jitter: f64,
    /// The prediction time, seconds.
    pub at: f64,
    /// The compact path's largest radius, metres (`None`: exact).
    pub radius_m: Option<f64>,
    /// Answers that entered a tile, on average.
    pub mean_neighbours: f64,
    /// Milliseconds to fit (hyperparameters included).
    pub fit_ms: f64,
    /// Milliseconds to predict.
    pub predict_ms: f64,
    /// Cells whose mean (or mean and variance) this update predicted or updated again:
    /// the whole grid after a refit, the tiles a new answer or time reached otherwise
    /// (fewer where the drift bound showed a tile's fused costs could not change).
    pub predicted_cells: u64,
    /// Whether the last update recomputed this layer.
    pub recomputed: bool,
    /// How the model was fitted: dense (exact) or local.
    pub method: FitMethod,
    /// A local model's computed bounds `[|Δμ|, |Δσ²|]` against the exact GP (see
    /// [`gp::local`]); `None` for the dense model, within its τ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bounds: Option<[f64; 2]>,
    /// Why the layer is computed on the host although the backend is a device (a local
    /// model; a dense inverse larger than a device binding); `None` where the backend
    /// computes it.
    pub on_host: Option<String>,
}

/// What the last [`Session::update`] did.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct UpdateReport {
    /// Per crowd layer.
    pub layers: Vec<LayerReport>,
    /// Whether the cost map was re-fused.
    pub fused: bool,
    /// Milliseconds to fuse.
    pub fuse_ms: f64,
    /// The rows and columns recomputed, `[row0, row1, col0, col1]` (end exclusive); the
    /// whole grid after a full recomputation, `None` when nothing was.
    pub dirty: Option<[usize; 4]>,
}

/// Where a session stands ([`Session::status`]): what `amg live`'s `status` answers and
/// Python's `Session.status()` returns.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Status {
    /// Answers the layer asked about holds.
    pub answers: usize,
    /// The grid's cells, width and height.
    pub cells: usize,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Metres a cell.
    pub resolution: f64,
    /// `cpu` or `gpu`.
    pub backend: &'static str,
    /// The device's name (`cpu` on the CPU).
    pub device: String,
    /// The prediction time, seconds.
    pub at: f64,
    /// The last update's dirty window `[row0, row1, col0, col1]`, `None` when nothing was.
    pub dirty: Option<[usize; 4]>,
    /// Whether the last update re-fused the cost map.
    pub fused: bool,
    /// Milliseconds the last fusion took.
    pub fuse_ms: f64,
    /// Per crowd layer, the last update's report.
    pub layers: Vec<LayerReport>,
}

/// Where a layer's values come from.
#[derive(Debug)]
#[allow(
    clippy::large_enum_variant,
    reason = "a session holds a handful of layers, each once"
)]
enum Source {
    /// Fitted from answers.
    Gp {
        spec: LayerSpec,
        answers: Vec<Observation>,
        model: Option<GpModel>,
        report: Option<LayerReport>,
        /// The answers the model is fitted to, against the time window.
        fitted: Window,
        /// The crowd/free answers among `answers` (the rest are `unknown`).
        known: usize,
        /// How many of `answers` the model and the layer have taken in.
        incorporated: usize,
    },
    /// Given (a layer file's mean and variance).
    Fixed { name: String, weight: f64 },
}

#[derive(Debug)]
struct Layer {
    source: Source,
    /// `None`: to be predicted whole.
    data: Option<LayerData>,
    /// The time `data` was predicted at.
    data_at: f64,
    /// New answers or a new time since `data`: to be brought up to date.
    pending: bool,
}

/// What of the fused cost map is stale.
#[derive(Debug, Clone, PartialEq)]
enum Refuse {
    Nothing,
    /// These windows `[row0, row1, col0, col1]` (they may overlap).
    Windows(Vec<[usize; 4]>),
    All,
}

impl Refuse {
    fn merge(self, other: Refuse) -> Refuse {
        match (self, other) {
            (Refuse::All, _) | (_, Refuse::All) => Refuse::All,
            (Refuse::Nothing, x) | (x, Refuse::Nothing) => x,
            (Refuse::Windows(mut a), Refuse::Windows(b)) => {
                a.extend(b);
                Refuse::Windows(a)
            }
        }
    }
}

/// The smallest window holding both.
fn union(a: [usize; 4], b: [usize; 4]) -> [usize; 4] {
    [
        a[0].min(b[0]),
        a[1].max(b[1]),
        a[2].min(b[2]),
        a[3].max(b[3]),
    ]
}

impl Layer {
    fn weight(&self) -> f64 {
        match &self.source {
            Source::Gp { spec, .. } => spec.weight,
            Source::Fixed { weight, .. } => *weight,
        }
    }

    fn set_weight(&mut self, w: f64) {
        match &mut self.source {
            Source::Gp { spec, .. } => spec.weight = w,
            Source::Fixed { weight, .. } => *weight = w,
        }
    }

    fn name(&self) -> &str {
        match &self.source {
            Source::Gp { spec, .. } => &spec.name,
            Source::Fixed { name, .. } => name,
        }
    }
}

/// The pipeline: see the module documentation.
#[derive(Debug)]
pub struct Session {
    backend: Box<dyn Backend>,
    occupancy: Option<OccupancyGrid>,
    geometric: CostMap,
    geometric_data: CostsData,
    params: SessionParams,
    at: Option<f64>,
    /// How far an answer's time may lie from the newest answer's (`None`: any).
    time_jump_limit: Option<f64>,
    /// The newest answer's time over every layer (kept as answers come and go, so that no
    /// observe or plan walks the answers held to find it).
    newest: Option<f64>,
    layers: Vec<Layer>,
    /// `None` with layers: to be fused whole (no layer: the geometric map is planned on).
    fused: Option<CostsData>,
    /// What of `fused` is stale.
    refuse: Refuse,
    report: UpdateReport,
}

impl Session {
    /// A session on an occupancy map: its geometric layer is the map inflated by
    /// `params.inflation` (or the map as it is without one).
    pub fn new(
        occupancy: &OccupancyGrid,
        params: SessionParams,
        backend: Box<dyn Backend>,
    ) -> Result<Self> {
        let geometric = match &params.inflation {
            Some(inf) => CostMap::geometric(occupancy, inf)?,
            None => CostMap::from_occupancy(occupancy),
        };
        let mut s = Self::from_costs(geometric, params, backend)?;
        s.occupancy = Some(occupancy.clone());
        Ok(s)
    }

    /// A session whose geometric layer is a cost map given as it is (`params.inflation`
    /// is not applied).
    pub fn from_costs(
        geometric: CostMap,
        params: SessionParams,
        backend: Box<dyn Backend>,
    ) -> Result<Self> {
        params.plan.validate()?;
        crate::costmap::fusion_total(params.geometric_weight, &[])
            .or_else(|_| crate::costmap::fusion_total(params.geometric_weight, &[1.0]))?;
        if !params.risk.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "the risk κ must be finite, got {}",
                params.risk
            )));
        }
        let geometric_data = backend.upload_costs(&geometric)?;
        Ok(Session {
            backend,
            occupancy: None,
            geometric,
            geometric_data,
            params,
            at: None,
            time_jump_limit: None,
            newest: None,
            layers: Vec::new(),
            fused: None,
            refuse: Refuse::Nothing,
            report: UpdateReport::default(),
        })
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        self.geometric.spec()
    }

    /// The backend's name (`cpu`, `gpu`) and device.
    pub fn backend(&self) -> (&'static str, String) {
        (self.backend.name(), self.backend.device())
    }

    /// The parameters.
    pub fn params(&self) -> &SessionParams {
        &self.params
    }

    /// The geometric layer.
    pub fn geometric(&self) -> &CostMap {
        &self.geometric
    }

    /// The occupancy map the session was made from, if any.
    pub fn occupancy(&self) -> Option<&OccupancyGrid> {
        self.occupancy.as_ref()
    }

    /// Adds a crowd layer fitted from answers; returns its index.
    pub fn add_gp_layer(&mut self, spec: LayerSpec) -> usize {
        self.layers.push(Layer {
            source: Source::Gp {
                spec,
                answers: Vec::new(),
                model: None,
                report: None,
                fitted: Window::default(),
                known: 0,
                incorporated: 0,
            },
            data: None,
            data_at: 0.0,
            pending: false,
        });
        self.refuse = Refuse::All;
        self.layers.len() - 1
    }

    /// Adds a layer given as mean and variance (variance 0 for a plain [0, 1] layer);
    /// returns its index.
    pub fn add_fixed_layer(
        &mut self,
        name: &str,
        weight: f64,
        mean: &[f64],
        variance: &[f64],
    ) -> Result<usize> {
        let data = self.backend.upload_layer(self.spec(), mean, variance)?;
        self.layers.push(Layer {
            source: Source::Fixed {
                name: name.to_string(),
                weight,
            },
            data: Some(data),
            data_at: 0.0,
            pending: false,
        });
        self.refuse = Refuse::All;
        Ok(self.layers.len() - 1)
    }

    /// The number of layers.
    pub fn layer_count(&self) -> usize {
        self.layers.len()
    }

    fn layer_at(&self, i: usize) -> Result<&Layer> {
        self.layers.get(i).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "layer {i} does not exist (the session has {})",
                self.layers.len()
            ))
        })
    }

    /// Why `answer` cannot enter GP layer `layer`, if it cannot.
    pub fn check_answer(&self, layer: usize, answer: &Observation) -> Result<Option<Rejection>> {
        let time_kernel = match &self.layer_at(layer)?.source {
            Source::Gp { spec, .. } => spec.hyper.time_kernel,
            Source::Fixed { name, .. } => {
                return Err(Error::InvalidArgument(format!(
                    "layer {name} is given, not fitted from answers"
                )));
            }
        };
        if !(answer.x.is_finite() && answer.y.is_finite() && answer.t.is_none_or(f64::is_finite)) {
            return Ok(Some(Rejection::NotFinite));
        }
        let spec = self.spec();
        if !spec.contains(answer.x, answer.y) {
            let o = spec.origin();
            let res = spec.resolution();
            let col = ((answer.x - o[0]) / res).floor() as i64;
            // Saturating: a point 1e300 m away names a cell beyond i64, not an overflow.
            let row =
                (spec.height() as i64 - 1).saturating_sub(((answer.y - o[1]) / res).floor() as i64);
            return Ok(Some(Rejection::Outside {
                point: [answer.x, answer.y],
                cell: (row, col),
                extent: spec.extent(),
            }));
        }
        // An `unknown` answer is held but never fitted, so it needs no time.
        if time_kernel.is_timed() && answer.t.is_none() && answer.label.value().is_some() {
            return Ok(Some(Rejection::NoTime(time_kernel)));
        }
        Ok(None)
    }

    /// Refuses answers whose time lies more than `limit` seconds from the newest answer's
    /// held (or before them in the same [`Session::observe`]), ahead or behind
    /// ([`Rejection::TimeJump`]); `None` (a new session's setting) takes any time. A live
    /// session sets it after replaying what it had ([`DEFAULT_TIME_JUMP_S`]), so that one
    /// wrong stamp cannot move its clock and, under a time kernel, forget every answer.
    pub fn set_time_jump_limit(&mut self, limit: Option<f64>) -> Result<()> {
        if let Some(l) = limit
            && !(l.is_finite() && l > 0.0)
        {
            return Err(Error::InvalidArgument(format!(
                "the time jump limit must be a positive number of seconds, got {l}"
            )));
        }
        self.time_jump_limit = limit;
        Ok(())
    }

    /// The limit of [`Session::set_time_jump_limit`].
    pub fn time_jump_limit(&self) -> Option<f64> {
        self.time_jump_limit
    }

    /// Adds answers to GP layer `layer`: all of them, or none when one cannot enter
    /// ([`Error::Answer`] names the first such, by its index in `answers`).
    pub fn observe(&mut self, layer: usize, answers: Vec<Observation>) -> Result<Observed> {
        let mut newest = self.time_jump_limit.and_then(|_| self.newest());
        for (index, a) in answers.iter().enumerate() {
            let mut rejection = self.check_answer(layer, a)?;
            if let (None, Some(t)) = (rejection, a.t) {
                rejection = time_jump(t, newest, self.time_jump_limit);
                if rejection.is_none() {
                    newest = Some(newest.map_or(t, |n| n.max(t)));
                }
            }
            if let Some(rejection) = rejection {
                return Err(Error::Answer {
                    index,
                    line: a.line,
                    rejection,
                });
            }
        }
        let accepted = answers.len();
        let new_known = known_count(&answers);
        if let Some(t) = answers.iter().filter_map(|a| a.t).reduce(f64::max) {
            self.newest = Some(self.newest.map_or(t, |n| n.max(t)));
        }
        let held = match &mut self.layers[layer].source {
            Source::Gp {
                answers: held,
                known,
                ..
            } => {
                held.extend(answers);
                *known += new_known;
                held.len()
            }
            Source::Fixed { .. } => unreachable!("check_answer refuses given layers"),
        };
        if accepted > 0 {
            self.layers[layer].pending = true;
        }
        Ok(Observed { accepted, held })
    }

    /// Adds answers to GP layer `layer` as [`Session::observe`] does and brings the layers
    /// up to date ([`Session::update_layers`]): the session holds them once this returns
    /// `Ok`. Where the update fails (memory, the device), the answers are taken out again
    /// ([`Session::withdraw_newest`]) and the error returned: an answer the session cannot
    /// hold is refused, not kept to fail every later update.
    pub fn admit(&mut self, layer: usize, answers: Vec<Observation>) -> Result<Observed> {
        let n = answers.len();
        let done = self.observe(layer, answers)?;
        let before = self.progress(layer);
        if let Err(e) = self.update_layers(None) {
            // Where the update stopped half way (answers retired, some taken in), the layer
            // is fitted and predicted anew; where it changed nothing (a memory check before
            // the model grew), it stands as it was.
            let moved = self.progress(layer) != before;
            self.withdraw_newest(layer, n)?;
            if moved {
                self.reset_layer(layer);
            }
            return Err(e);
        }
        Ok(done)
    }

    /// How far a GP layer's model has come: its answers, those fitted, those taken in.
    fn progress(&self, layer: usize) -> (usize, usize, usize) {
        match self.layers.get(layer).map(|l| &l.source) {
            Some(Source::Gp {
                model,
                fitted,
                incorporated,
                ..
            }) => (
                model.as_ref().map_or(0, |m| m.data().len()),
                fitted.len(),
                *incorporated,
            ),
            _ => (0, 0, 0),
        }
    }

    /// Drops a GP layer's model and prediction: the next update fits and predicts it whole.
    fn reset_layer(&mut self, layer: usize) {
        let Some(l) = self.layers.get_mut(layer) else {
            return;
        };
        if let Source::Gp {
            model,
            report,
            fitted,
            incorporated,
            ..
        } = &mut l.source
        {
            *model = None;
            *report = None;
            fitted.clear();
            *incorporated = 0;
            l.data = None;
            l.pending = true;
            self.fused = None;
            self.refuse = Refuse::All;
        }
    }

    /// Takes the newest `count` answers out of GP layer `layer` (those a caller could not
    /// keep: an update or a journal that failed). Where the layer's model had taken any of
    /// them in, the layer is fitted and predicted anew at the next update.
    pub fn withdraw_newest(&mut self, layer: usize, count: usize) -> Result<()> {
        self.layer_at(layer)?;
        let l = &mut self.layers[layer];
        let Source::Gp {
            answers,
            fitted,
            incorporated,
            known,
            ..
        } = &mut l.source
        else {
            return Err(Error::InvalidArgument(format!(
                "layer {layer} is given, not fitted from answers"
            )));
        };
        let keep = answers.len().saturating_sub(count);
        answers.truncate(keep);
        *known = known_count(answers);
        // The fitted indices rise: the last is the newest fitted.
        let taken_in = *incorporated > keep || fitted.fitted.back().is_some_and(|&i| i >= keep);
        l.pending = true;
        if taken_in {
            self.reset_layer(layer);
        }
        // Rare (a failed update or journal): the newest time found again.
        self.newest = self.scan_newest();
        Ok(())
    }

    /// A GP layer's answers.
    pub fn answers(&self, layer: usize) -> Result<&[Observation]> {
        match &self.layer_at(layer)?.source {
            Source::Gp { answers, .. } => Ok(answers),
            Source::Fixed { .. } => Ok(&[]),
        }
    }

    /// The newest answer's time over every layer, if any answer has one.
    pub fn newest(&self) -> Option<f64> {
        self.newest
    }

    fn scan_newest(&self) -> Option<f64> {
        self.layers
            .iter()
            .filter_map(|l| match &l.source {
                Source::Gp { answers, .. } => answers.iter().filter_map(|a| a.t).reduce(f64::max),
                Source::Fixed { .. } => None,
            })
            .reduce(f64::max)
    }

    /// The prediction time: as set, or the newest answer's (0 when none has a time).
    pub fn at(&self) -> f64 {
        self.at.or(self.newest()).unwrap_or(0.0)
    }

    /// Predicts at time `t` (seconds) from now on; `None`: at the newest answer's time.
    /// Under a time-jump limit ([`Session::set_time_jump_limit`]) a time farther than it
    /// from the newest answer's is refused as an answer's would be: a plan at a stamp in
    /// nanoseconds would otherwise retire every answer.
    pub fn set_time(&mut self, t: Option<f64>) -> Result<()> {
        if let Some(t) = t
            && !t.is_finite()
        {
            return Err(Error::InvalidArgument(format!(
                "the prediction time must be finite, got {t}"
            )));
        }
        if let Some(t) = t
            && let Some(jump) = time_jump(t, self.newest, self.time_jump_limit)
        {
            return Err(Error::InvalidArgument(format!(
                "the prediction time asked for {jump}"
            )));
        }
        if t == self.at {
            return Ok(());
        }
        self.at = t;
        for l in &mut self.layers {
            if let Source::Gp { spec, .. } = &l.source
                && spec.hyper.time_kernel.is_timed()
            {
                l.pending = true;
            }
        }
        Ok(())
    }

    /// Sets the fusion weights: the geometric layer's and one per layer, in order.
    pub fn set_weights(&mut self, geometric: f64, layers: &[f64]) -> Result<()> {
        if layers.len() != self.layers.len() {
            return Err(Error::InvalidArgument(format!(
                "{} layer weights for {} layers",
                layers.len(),
                self.layers.len()
            )));
        }
        crate::costmap::fusion_total(geometric, layers)?;
        self.params.geometric_weight = geometric;
        for (l, w) in self.layers.iter_mut().zip(layers) {
            l.set_weight(*w);
        }
        self.refuse = Refuse::All;
        Ok(())
    }

    /// Brings what is stale up to date: a GP layer with new answers is extended answer by
    /// answer (a dense factor by one row each, O(n²); a local model by a solve over the
    /// answers near the new one, `gp::growing`) and its layer updated in the tiles where
    /// that matters (within the bound of `gp::HostLayer`), answers retired by age are
    /// removed (from a dense factor by a rank-one update), a new prediction time is taken by
    /// the exponential kernel's Markov shortcut where it holds; otherwise a layer is
    /// refitted and re-predicted. Then the cost map is re-fused in the dirty window (or
    /// whole). `progress` (on the CPU) is called with cells predicted.
    pub fn update(&mut self, progress: Option<&(dyn Fn(u64) + Sync)>) -> Result<&UpdateReport> {
        self.bring_up(progress, true)
    }

    /// [`Session::update`] of the layers alone, the cost map left to fuse (what changed is
    /// kept, and fused by the next [`Session::update`], [`Session::cost_map`] or
    /// [`Session::plan`]): for a caller that reads layers and no cost map (`amg map`).
    pub fn update_layers(
        &mut self,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<&UpdateReport> {
        self.bring_up(progress, false)
    }

    fn bring_up(
        &mut self,
        progress: Option<&(dyn Fn(u64) + Sync)>,
        fuse: bool,
    ) -> Result<&UpdateReport> {
        let layers_stale = self.layers.iter().any(|l| l.data.is_none() || l.pending);
        let stale = layers_stale
            || (fuse
                && (self.refuse != Refuse::Nothing
                    || (self.fused.is_none() && !self.layers.is_empty())));
        if !stale {
            // Nothing to do: the report stays the last update's that did something.
            return Ok(&self.report);
        }
        let at = self.at();
        let spec = *self.spec();
        // How far each tile's fused value may move (in a layer's units): a cost map of
        // risk 0 takes the mean alone, any other the variance too.
        let allowances = self.allowances();
        let risk = self.params.risk;
        let mut reports = Vec::new();
        let mut refuse = self.refuse.clone();
        // What an update of the layers alone left to fuse is dirty too.
        let mut dirty: Option<[usize; 4]> = match &refuse {
            Refuse::Windows(ws) => ws.iter().copied().reduce(union),
            _ => None,
        };
        for (li, l) in self.layers.iter_mut().enumerate() {
            let Source::Gp {
                spec: ls,
                answers,
                model,
                report,
                fitted,
                incorporated,
                known,
            } = &mut l.source
            else {
                continue;
            };
            let change = if l.data.is_none() || l.pending {
                let mut state = GpState {
                    model,
                    fitted,
                    known: *known,
                    incorporated,
                    data: &mut l.data,
                    data_at: &mut l.data_at,
                };
                let allowance = allowances.as_ref().map(|a| a[li].as_slice());
                let reads = if risk == 0.0 {
                    Reads::Mean(allowance)
                } else {
                    Reads::Both(allowance, risk)
                };
                let (change, r) = state.bring_up_to_date(
                    &*self.backend,
                    &spec,
                    ls,
                    answers,
                    at,
                    reads,
                    progress,
                )?;
                *report = Some(r);
                l.pending = false;
                change
            } else {
                if let Some(r) = report {
                    r.recomputed = false;
                }
                Refuse::Nothing
            };
            match &change {
                Refuse::All => dirty = Some([0, spec.height(), 0, spec.width()]),
                Refuse::Windows(ws) => {
                    for w in ws {
                        dirty = Some(dirty.map_or(*w, |d| union(d, *w)));
                    }
                }
                Refuse::Nothing => {}
            }
            refuse = refuse.merge(change);
            if let Some(r) = report {
                reports.push(r.clone());
            }
        }
        if !fuse {
            self.refuse = refuse;
            self.report = UpdateReport {
                layers: reports,
                fused: false,
                fuse_ms: 0.0,
                dirty,
            };
            return Ok(&self.report);
        }
        let mut fused = false;
        let mut fuse_ms = 0.0;
        if !self.layers.is_empty() && (self.fused.is_none() || refuse != Refuse::Nothing) {
            let t = Instant::now();
            let inputs: Vec<(&LayerData, f64)> = self
                .layers
                .iter()
                .map(|l| {
                    l.data
                        .as_ref()
                        .map(|d| (d, l.weight()))
                        .ok_or_else(|| Error::Numerical("a layer was not computed".into()))
                })
                .collect::<Result<_>>()?;
            let fuse_inputs = FuseInputs {
                geometric: &self.geometric_data,
                geometric_weight: self.params.geometric_weight,
                layers: &inputs,
                risk: self.params.risk,
            };
            // In place where the backend can (the planner's weights patched with it), the
            // whole grid when every cell may have moved.
            let whole = [0, spec.height(), 0, spec.width()];
            let windowed = match (&mut self.fused, &refuse) {
                (Some(f), Refuse::Windows(ws)) => {
                    self.backend.refuse_windows(f, fuse_inputs, ws)?
                }
                (Some(f), Refuse::All) => self.backend.refuse_windows(f, fuse_inputs, &[whole])?,
                _ => false,
            };
            if !windowed {
                self.fused = Some(self.backend.fuse(
                    &self.geometric_data,
                    self.params.geometric_weight,
                    &inputs,
                    self.params.risk,
                )?);
                if dirty.is_none() {
                    dirty = Some([0, spec.height(), 0, spec.width()]);
                }
            }
            if refuse == Refuse::All && dirty.is_none() {
                dirty = Some(whole);
            }
            fused = true;
            fuse_ms = t.elapsed().as_secs_f64() * 1e3;
        }
        self.refuse = Refuse::Nothing;
        self.report = UpdateReport {
            layers: reports,
            fused,
            fuse_ms,
            dirty,
        };
        Ok(&self.report)
    }

    /// Per GP layer, per 32×32 tile, how far its mean may drift before a fused cost could
    /// round to another value: the fused map's margin there (cost units) turned into the
    /// layer's μ (`× Σw / (252·wₖ)`) and shared evenly among the GP layers. `None` where
    /// the fused map is to be made again (whole or in windows an update of the layers alone
    /// left) or the backend keeps no margins.
    fn allowances(&self) -> Option<Vec<Vec<f64>>> {
        // Margins are of the costs as fused: none while a change waits to be fused.
        if self.refuse != Refuse::Nothing {
            return None;
        }
        let margins = self.backend.fuse_margins(self.fused.as_ref()?)?;
        let weights: Vec<f64> = self.layers.iter().map(Layer::weight).collect();
        let total = crate::costmap::fusion_total(self.params.geometric_weight, &weights).ok()?;
        let gp = self
            .layers
            .iter()
            .filter(|l| matches!(l.source, Source::Gp { .. }))
            .count()
            .max(1) as f64;
        Some(
            self.layers
                .iter()
                .map(|l| {
                    let scale = total / (crate::costmap::MAX_NON_OBSTACLE as f64 * l.weight() * gp);
                    margins.iter().map(|m| m * scale).collect()
                })
                .collect(),
        )
    }

    /// Where the session stands, without updating: the grid, the backend, the answers
    /// `layer` holds and the last update's report (an unknown layer holds 0 answers).
    pub fn status(&self, layer: usize) -> Status {
        let spec = self.spec();
        let (backend, device) = self.backend();
        let report = self.last_report();
        Status {
            answers: self.answers(layer).map_or(0, <[Observation]>::len),
            cells: spec.cells(),
            width: spec.width(),
            height: spec.height(),
            resolution: spec.resolution(),
            backend,
            device,
            at: self.at(),
            dirty: report.dirty,
            fused: report.fused,
            fuse_ms: report.fuse_ms,
            layers: report.layers.clone(),
        }
    }

    /// The last update's report as it stands, without updating.
    pub fn last_report(&self) -> &UpdateReport {
        &self.report
    }

    /// A layer's mean and variance, read back (after updating).
    pub fn layer(&mut self, i: usize) -> Result<GpLayer> {
        self.layer_view(i).map(std::borrow::Cow::into_owned)
    }

    /// [`Session::layer`], borrowed where the backend keeps layers on the host (no copy of
    /// a layer that may take gigabytes).
    pub fn layer_view(&mut self, i: usize) -> Result<std::borrow::Cow<'_, GpLayer>> {
        self.layer_ready(i)?;
        self.layer_as_is(i)
    }

    /// Brings a layer up to date for reading: the session updated, the variance
    /// predicted again where a mean-only update left it behind.
    fn layer_ready(&mut self, i: usize) -> Result<()> {
        self.layer_at(i)?;
        self.update_layers(None)?;
        let l = &mut self.layers[i];
        let data = l
            .data
            .as_mut()
            .ok_or_else(|| Error::Numerical("a layer was not computed".into()))?;
        if data.variance_stale()
            && let Source::Gp {
                spec,
                model: Some(model),
                ..
            } = &l.source
        {
            *data = self
                .backend
                .predict(model, self.geometric.spec(), spec.mode, None)?;
            // The fused costs were rounded from the mean as it stood, which a tile skip may
            // have left behind by its drift: fuse again from the mean just predicted, so
            // that the drift bound starts afresh from the costs it protects.
            self.refuse = Refuse::All;
        }
        Ok(())
    }

    /// A layer as it stands (see [`Session::layer_ready`]).
    fn layer_as_is(&self, i: usize) -> Result<std::borrow::Cow<'_, GpLayer>> {
        let l = self.layer_at(i)?;
        let data = l
            .data
            .as_ref()
            .ok_or_else(|| Error::Numerical(format!("layer {} was not computed", l.name())))?;
        self.backend.read_layer(data)
    }

    /// A GP layer's fitted model (after an update; `None` for a given layer or one with no
    /// answer to fit).
    pub fn model(&self, i: usize) -> Option<&GpModel> {
        match &self.layers.get(i)?.source {
            Source::Gp { model, .. } => model.as_ref(),
            Source::Fixed { .. } => None,
        }
    }

    /// The fused cost map, read back (after updating); the geometric layer when the
    /// session has no crowd layer.
    pub fn cost_map(&mut self) -> Result<CostMap> {
        self.update(None)?;
        match &self.fused {
            Some(f) => self.backend.read_costs(f),
            None => Ok(self.geometric.clone()),
        }
    }

    fn planned_on(&self) -> &CostsData {
        self.fused.as_ref().unwrap_or(&self.geometric_data)
    }

    /// Checks that a cell can be an endpoint: on the grid and passable. The fusion never
    /// turns a passable cell into an obstacle or back, so the geometric layer decides.
    pub fn check_cell(&self, cell: Cell, endpoint: Endpoint) -> Result<()> {
        plan::check_on_grid(self.spec(), cell, endpoint)?;
        let c = self.geometric.get(cell.0, cell.1);
        if self.params.plan.weight(c).is_none() {
            return Err(Error::Plan(PlanFailure::Blocked { endpoint, cell }));
        }
        Ok(())
    }

    /// The least-cost route between two points in metres, on the fused cost map (after
    /// updating). Failures are [`Error::Plan`].
    pub fn plan(&mut self, start: [f64; 2], goal: [f64; 2]) -> Result<Route> {
        let s = plan::cell_of(self.spec(), start, Endpoint::Start)?;
        let g = plan::cell_of(self.spec(), goal, Endpoint::Goal)?;
        self.plan_cells(s, g)
    }

    /// [`Session::plan`] between cells.
    pub fn plan_cells(&mut self, start: Cell, goal: Cell) -> Result<Route> {
        self.check_cell(start, Endpoint::Start)?;
        self.check_cell(goal, Endpoint::Goal)?;
        self.update(None)?;
        self.backend
            .route(self.planned_on(), self.params.plan, start, goal)
    }

    /// The cost-to-go from `start` to every cell, row-major, infinite where unreachable.
    pub fn field(&mut self, start: Cell) -> Result<Vec<f64>> {
        self.check_cell(start, Endpoint::Start)?;
        self.update(None)?;
        self.backend
            .field(self.planned_on(), self.params.plan, start)
    }

    /// Writes layer `i` as `amg map` does: `PREFIX_mean.npy`, `PREFIX_var.npy`,
    /// `PREFIX.yaml` + `PREFIX.pgm` and the picture `PREFIX.png`.
    pub fn write_layer(&mut self, i: usize, prefix: &Path) -> Result<LayerPaths> {
        self.layer_ready(i)?;
        let values = self.layer_as_is(i)?;
        let spec = *self.spec();
        let paths = LayerPaths::new(prefix);
        create_parent(prefix)?;
        let (name, hyper, used, at, answers, method, bounds) = match &self.layers[i].source {
            Source::Gp {
                spec: ls,
                answers,
                report,
                ..
            } => (
                ls.name.clone(),
                report.as_ref().map_or(ls.hyper, |r| r.hyper),
                report.as_ref().map_or(0, |r| r.used),
                ls.hyper.time_kernel.is_timed().then(|| self.at()),
                answers.as_slice(),
                report.as_ref().map(|r| r.method),
                report.as_ref().and_then(|r| r.bounds),
            ),
            Source::Fixed { name, .. } => (
                name.clone(),
                GpHyper::default(),
                0,
                None,
                &[][..],
                None,
                None,
            ),
        };
        let info = LayerInfo {
            name,
            width: spec.width(),
            height: spec.height(),
            mean: String::new(),
            variance: None,
            hyper: Some(hyper),
            observations: used,
            at,
            method,
            bounds,
            storage: None,
        };
        // The picture is drawn while the files are written.
        let (written, img) = rayon::join(
            || layer::write_gp_layer(&paths, &spec, &values.mean, &values.variance, info),
            || {
                render::gp_layer_image(
                    &spec,
                    &values.mean,
                    &values.variance,
                    hyper.signal_var,
                    self.occupancy.as_ref(),
                    answers,
                )
            },
        );
        written?;
        render::save_png(&img, &paths.png)?;
        Ok(paths)
    }

    /// Writes what the session holds under `prefix` (a path prefix, not a folder): crowd
    /// layer `layer` as `amg map` does (`PREFIX_crowd_mean.npy`, `_crowd_var.npy`,
    /// `_crowd.yaml`, `_crowd.pgm`, `_crowd.png`) and the fused cost map as `amg cost`
    /// does (`PREFIX_cost.yaml`, `_cost.pgm`, `_cost.png`); returns the paths in that
    /// order. `amg live`'s `save` and Python's `Session.save`.
    pub fn save(&mut self, layer: usize, prefix: &str) -> Result<Vec<std::path::PathBuf>> {
        if prefix.is_empty() {
            return Err(Error::InvalidArgument(
                "the prefix to save under is empty".into(),
            ));
        }
        let with = |suffix: &str| std::path::PathBuf::from(format!("{prefix}{suffix}"));
        let l = self.write_layer(layer, &with("_crowd"))?;
        let (c, _) = self.write_cost_map(&with("_cost"))?;
        let mut files = vec![l.mean, l.variance, l.yaml, l.pgm, l.png];
        files.extend(c);
        Ok(files)
    }

    /// Writes the fused cost map as `amg cost` does: `PREFIX.yaml` + `PREFIX.pgm` (a
    /// map_server map, grey = 255 − cost) and the picture `PREFIX.png`; returns the three
    /// paths and the map.
    pub fn write_cost_map(&mut self, prefix: &Path) -> Result<([std::path::PathBuf; 3], CostMap)> {
        let costs = self.cost_map()?;
        create_parent(prefix)?;
        let with = |suffix: &str| {
            let mut s = prefix.as_os_str().to_owned();
            s.push(suffix);
            std::path::PathBuf::from(s)
        };
        let (yaml, pgm, png) = (with(".yaml"), with(".pgm"), with(".png"));
        costs.write(&yaml, &pgm)?;
        render::save_png(&render::costmap_image(&costs, &[]), &png)?;
        Ok(([yaml, pgm, png], costs))
    }

    /// A layer's name.
    pub fn layer_name(&self, i: usize) -> Result<&str> {
        Ok(self.layer_at(i)?.name())
    }
}

fn create_parent(prefix: &Path) -> Result<()> {
    if let Some(dir) = prefix.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    Ok(())
}

/// What of a layer an incremental update has to predict again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Redo {
    Nothing,
    Mean,
    /// Mean and variance, in the tiles where their drift could move a fused cost.
    Both,
    All,
}

/// What the cost map reads of a layer, with each tile's allowance (how far its fused value
/// may move before a cost could round to another, `None` where none is kept).
#[derive(Debug, Clone, Copy)]
enum Reads<'a> {
    /// The mean alone (κ = 0): a new time predicts the mean again, the variance left stale.
    Mean(Option<&'a [f64]>),
    /// The mean and the deviation, at κ ≠ 0.
    Both(Option<&'a [f64]>, f64),
}

/// The crowd/free answers among `answers` (the rest are `unknown`).
fn known_count(answers: &[Observation]) -> usize {
    answers.iter().filter(|a| a.label.value().is_some()).count()
}

/// Time `t`'s jump from the `newest` answer's beyond `limit`, where both are set.
fn time_jump(t: f64, newest: Option<f64>, limit: Option<f64>) -> Option<Rejection> {
    let (newest, limit) = (newest?, limit?);
    ((t - newest).abs() > limit).then_some(Rejection::TimeJump { t, newest, limit })
}

/// A GP layer's account of its answers against the time window, kept as answers come and
/// retire so that an update costs what enters and leaves, not a walk of every answer held:
/// the answers the model is fitted to (indices, in order: a queue, retired from the front,
/// extended at the back), the least and greatest time among them (monotone deques), and the
/// times of the crowd/free answers taken in but not fitted (retired, or outside the window
/// when they came), to see whether a new time brings one back.
#[derive(Debug, Default)]
struct Window {
    fitted: VecDeque<usize>,
    /// (index, t) candidates for the least time of `fitted`, times rising front to back.
    lows: VecDeque<(usize, f64)>,
    /// (index, t) candidates for the greatest, times falling front to back.
    highs: VecDeque<(usize, f64)>,
    /// Times of the answers outside the model, as ordered keys ([`time_key`]), counted.
    outside: BTreeMap<i64, usize>,
}

/// An f64's bits as an i64 that orders as the f64 does (finite values): the bits of a
/// negative value but its sign flipped. Its own inverse.
fn order_bits(b: i64) -> i64 {
    b ^ (((b >> 63) as u64) >> 1) as i64
}

/// An f64 as an i64 that orders as the f64 does.
fn time_key(t: f64) -> i64 {
    order_bits(t.to_bits() as i64)
}

/// [`time_key`] undone.
fn key_time(k: i64) -> f64 {
    f64::from_bits(order_bits(k) as u64)
}

impl Window {
    fn clear(&mut self) {
        *self = Window::default();
    }

    fn len(&self) -> usize {
        self.fitted.len()
    }

    /// Fits `i` (time `t`, `None` under the static kernel) after the others.
    fn push(&mut self, i: usize, t: Option<f64>) {
        self.fitted.push_back(i);
        if let Some(t) = t {
            while self.lows.back().is_some_and(|l| l.1 >= t) {
                self.lows.pop_back();
            }
            self.lows.push_back((i, t));
            while self.highs.back().is_some_and(|h| h.1 <= t) {
                self.highs.pop_back();
            }
            self.highs.push_back((i, t));
        }
    }

    /// Retires the oldest fitted answer, its time (`time` of its index) then counted
    /// outside.
    fn pop_front(&mut self, time: impl Fn(usize) -> Option<f64>) -> Option<usize> {
        let i = self.fitted.pop_front()?;
        if self.lows.front().is_some_and(|l| l.0 == i) {
            self.lows.pop_front();
        }
        if self.highs.front().is_some_and(|h| h.0 == i) {
            self.highs.pop_front();
        }
        self.exclude(time(i));
        Some(i)
    }

    /// Counts a crowd/free answer outside the model.
    fn exclude(&mut self, t: Option<f64>) {
        if let Some(t) = t {
            *self.outside.entry(time_key(t)).or_default() += 1;
        }
    }

    /// The least and greatest time of the fitted answers after the first `k` (whose
    /// indices are below `fitted[k]`): `None` where none is timed.
    fn span_after(&self, k: usize) -> Option<(f64, f64)> {
        let first = *self.fitted.get(k)?;
        let lo = self.lows.iter().find(|l| l.0 >= first)?.1;
        let hi = self.highs.iter().find(|h| h.0 >= first)?.1;
        Some((lo, hi))
    }

    /// The newest time of the fitted answers (−∞ for none).
    fn newest(&self) -> f64 {
        self.highs.front().map_or(f64::NEG_INFINITY, |h| h.1)
    }

    /// Whether an answer outside the model lies in the window at `at`.
    fn outside_in_window(&self, hyper: &GpHyper, at: f64) -> bool {
        if self.outside.is_empty() {
            return false;
        }
        let r = hyper.window_radius();
        if !r.is_finite() {
            return true;
        }
        // A little wider than the window, then each candidate by the rule itself.
        let slack = 1e-9 * (r + at.abs()) + 1e-9;
        let (lo, hi) = (time_key(at - r - slack), time_key(at + r + slack));
        self.outside
            .range(lo..=hi)
            .any(|(&k, _)| hyper.in_window(at, key_time(k)))
    }

    /// The window a batch fit takes: `idx` fitted, every other crowd/free answer outside.
    fn reset(&mut self, idx: &[usize], answers: &[Observation], timed: bool) {
        self.clear();
        let mut next = idx.iter().peekable();
        for (i, a) in answers.iter().enumerate() {
            if a.label.value().is_none() {
                continue;
            }
            let t = if timed { a.t } else { None };
            if next.peek() == Some(&&i) {
                next.next();
                self.push(i, t);
            } else {
                self.exclude(t);
            }
        }
    }
}

/// A GP layer's fit and prediction, borrowed from the session to bring up to date.
struct GpState<'a> {
    model: &'a mut Option<GpModel>,
    fitted: &'a mut Window,
    known: usize,
    incorporated: &'a mut usize,
    data: &'a mut Option<LayerData>,
    data_at: &'a mut f64,
}

/// Beyond how many answers a layer under `auto` is local, on this backend.
fn local_above(backend: &dyn Backend) -> usize {
    if backend.grows_local() {
        gp::SESSION_LOCAL_ABOVE
    } else {
        gp::LOCAL_ABOVE
    }
}

/// The answers (indices) a batch fit at `at` takes: crowd/free ones within the window.
fn window_indices(hyper: &GpHyper, answers: &[Observation], at: f64) -> Vec<usize> {
    answers
        .iter()
        .enumerate()
        .filter(|(_, a)| a.label.value().is_some() && hyper.in_window(at, a.t.unwrap_or(f64::NAN)))
        .map(|(i, _)| i)
        .collect()
}

impl LayerReport {
    /// What a fitted `model` and its layer `data` (predicted in `mode`) say of themselves:
    /// the log marginal likelihood, the jitter, the neighbours a tile, where the layer is
    /// computed, the method and its bounds, the compact radius.
    fn describe(&mut self, model: &GpModel, data: &LayerData, mode: PredictMode) -> Result<()> {
        self.log_marginal_likelihood =
            Some(model.log_marginal_likelihood()).filter(|v| v.is_finite());
        self.jitter = model.jitter();
        self.mean_neighbours = data.mean_neighbours();
        self.on_host = data.on_host().map(str::to_owned);
        if model.is_local() {
            self.method = FitMethod::Local;
            self.bounds = data.bounds();
        }
        let (_, radius) = model.mode_radii(mode)?;
        self.radius_m = radius.is_finite().then_some(radius);
        Ok(())
    }
}

fn new_report(
    ls: &LayerSpec,
    answers: &[Observation],
    known: usize,
    hyper: GpHyper,
    at: f64,
) -> LayerReport {
    LayerReport {
        name: ls.name.clone(),
        answers: answers.len(),
        used: 0,
        retired: 0,
        retire_bound: None,
        unknown: answers.len() - known,
        hyper,
        log_marginal_likelihood: None,
        lml_evaluations: None,
        jitter: 0.0,
        at,
        radius_m: None,
        mean_neighbours: 0.0,
        fit_ms: 0.0,
        predict_ms: 0.0,
        predicted_cells: 0,
        recomputed: true,
        method: FitMethod::Dense,
        bounds: None,
        on_host: None,
    }
}

impl GpState<'_> {
    /// Brings the layer to time `at` with every answer: incrementally where the model can
    /// be extended and retired into what a batch fit would be, else by a refit.
    #[allow(clippy::too_many_arguments)]
    fn bring_up_to_date(
        &mut self,
        backend: &dyn Backend,
        grid: &GridSpec,
        ls: &LayerSpec,
        answers: &[Observation],
        at: f64,
        reads: Reads<'_>,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<(Refuse, LayerReport)> {
        if self.data.is_some()
            && !ls.fit_hyper
            && let Some(done) = self.incremental(backend, grid, ls, answers, at, reads)?
        {
            return Ok(done);
        }
        self.refit(backend, grid, ls, answers, at, progress)
    }

    /// The incremental path, or `None` where it does not apply (then the caller refits).
    /// Where the cost map reads the mean alone (risk 0) a new time under the Gaussian
    /// kernel re-predicts the mean alone, the variance left stale until it is read; with
    /// an allowance per tile (`Backend::predict_mean`), only in the tiles where the mean's
    /// drift could move a fused cost. Where it reads the variance too, with an allowance,
    /// mean and variance in the tiles where either's drift could (`Backend::predict_both`).
    fn incremental(
        &mut self,
        backend: &dyn Backend,
        grid: &GridSpec,
        ls: &LayerSpec,
        answers: &[Observation],
        at: f64,
        reads: Reads<'_>,
    ) -> Result<Option<(Refuse, LayerReport)>> {
        let (Some(model), Some(data)) = (self.model.as_mut(), self.data.as_mut()) else {
            return Ok(None);
        };
        let hyper = model.hyper();
        // The batch's answers must be ours less the k oldest, then new ones in order: the
        // k oldest out of the window, the rest of ours in it (their least and greatest
        // time are), none of those outside the model back in it, and the new answers in
        // it. Each found from what enters and leaves, not from every answer held.
        let timed = hyper.time_kernel.is_timed();
        let t_of = |i: usize| answers[i].t.unwrap_or(f64::NAN);
        let w = &*self.fitted;
        let k = w
            .fitted
            .iter()
            .take_while(|&&i| !hyper.in_window(at, t_of(i)))
            .count();
        let kept = w.len() - k;
        if kept == 0 {
            return Ok(None);
        }
        if timed
            && let Some((lo, hi)) = w.span_after(k)
            && !(hyper.in_window(at, lo) && hyper.in_window(at, hi))
        {
            return Ok(None);
        }
        if w.outside_in_window(&hyper, at) {
            return Ok(None);
        }
        let (entering, left_out): (Vec<usize>, Vec<usize>) = (*self.incorporated..answers.len())
            .filter(|&i| answers[i].label.value().is_some())
            .partition(|&i| hyper.in_window(at, t_of(i)));
        let window_len = kept + entering.len();
        if !model.is_local()
            && ls
                .method
                .is_local_above(window_len, ls.mode, ls.fit_hyper, local_above(backend))
        {
            // Past the dense model's reach: fitted again, local, and grown from there.
            return Ok(None);
        }
        // A chunk as large as this enters as a block where the cost map reads the mean
        // alone and the layer is the host's (one local solve, the mean brought up where it
        // moved, the variance left stale), and is fitted with the rest otherwise: either
        // costs less than answer by answer.
        let block = model.is_local() && gp::chunk_is_batch(entering.len(), window_len);
        if block && !(matches!(reads, Reads::Mean(_)) && data.extends_stale_mean()) {
            return Ok(None);
        }
        let time = |i: usize| if timed { answers[i].t } else { None };
        let t_fit = Instant::now();
        let mut t_predict = 0.0;
        let mut change = Refuse::Nothing;
        // What to predict again: nothing, the mean alone (where that is all the cost map
        // needs; the variance is left stale), or the whole layer.
        let predict_again = match reads {
            Reads::Mean(_) => Redo::Mean,
            Reads::Both(Some(_), _) => Redo::Both,
            Reads::Both(None, _) => Redo::All,
        };
        let mut redo = Redo::Nothing;
        let mut retire_bound: Option<[f64; 2]> = None;
        for _ in 0..k {
            let [m, v] = match model.retire_oldest() {
                Ok(b) => b,
                Err(Error::Numerical(_)) => return Ok(None),
                Err(e) => return Err(e),
            };
            let b = retire_bound.get_or_insert([0.0; 2]);
            *b = [b[0].max(m), b[1].max(v)];
        }
        // A retired answer moves cells everywhere it reached.
        if k > 0 {
            redo = redo.max(predict_again);
        }
        for _ in 0..k {
            self.fitted.pop_front(time);
        }
        for &i in &left_out {
            self.fitted.exclude(time(i));
        }
        let newest_fitted = self.fitted.newest();
        model.set_at(at)?;
        if hyper.time_kernel.is_timed() && *self.data_at != at && k == 0 {
            let markov = hyper.time_kernel == TimeKernel::Exponential
                && at >= *self.data_at
                && *self.data_at >= newest_fitted;
            let t = Instant::now();
            if markov && let Some(ws) = backend.advance_layer(data, model, at, grid)? {
                change = change.merge(Refuse::Windows(ws));
            } else {
                redo = redo.max(predict_again);
            }
            t_predict += t.elapsed().as_secs_f64() * 1e3;
        }
        if block {
            let chunk: Vec<gp::BlockAnswer> = entering
                .iter()
                .map(|&i| {
                    let a = &answers[i];
                    let target = a.label.value().unwrap_or(0.0);
                    ([a.x, a.y], a.t.unwrap_or(f64::NAN), target, a.weight)
                })
                .collect();
            match model.extend_block(&chunk) {
                Ok(()) => {}
                Err(Error::Numerical(_)) => return Ok(None),
                Err(e) => return Err(e),
            }
            for &i in &entering {
                self.fitted.push(i, time(i));
            }
            redo = redo.max(Redo::Mean);
        }
        // A block's answers are in already.
        let one_by_one: &[usize] = if block { &[] } else { &entering };
        for &i in one_by_one {
            let a = &answers[i];
            let target = a.label.value().unwrap_or(0.0);
            let ext = match model.extend([a.x, a.y], a.t.unwrap_or(f64::NAN), target, a.weight) {
                Ok(e) => e,
                Err(Error::Numerical(_)) => return Ok(None),
                Err(e) => return Err(e),
            };
            self.fitted.push(i, time(i));
            if redo == Redo::Nothing
                && data.variance_stale()
                && !(matches!(reads, Reads::Mean(_)) && data.extends_stale_mean())
            {
                // An update in place needs the variance it updates, unless the cost map
                // reads the mean alone and the layer's mean can be updated by itself.
                redo = predict_again;
            }
            if redo == Redo::Nothing {
                let t = Instant::now();
                match backend.extend_layer(data, model, &ext, grid)? {
                    Some(ws) if ws.is_empty() => {}
                    Some(ws) => change = change.merge(Refuse::Windows(ws)),
                    None => redo = Redo::All,
                }
                t_predict += t.elapsed().as_secs_f64() * 1e3;
            }
        }
        let fit_ms = t_fit.elapsed().as_secs_f64() * 1e3 - t_predict;
        if redo == Redo::Mean {
            let t = Instant::now();
            let allowance = match reads {
                Reads::Mean(a) => a,
                Reads::Both(..) => None,
            };
            match backend.predict_mean(data, model, grid, k, allowance)? {
                Some(ws) => change = change.merge(Refuse::Windows(ws)),
                None => redo = Redo::All,
            }
            t_predict += t.elapsed().as_secs_f64() * 1e3;
        }
        if redo == Redo::Both {
            let t = Instant::now();
            let step = match reads {
                Reads::Both(Some(a), risk) => {
                    backend.predict_both(data, model, grid, k, a, risk)?
                }
                _ => None,
            };
            match step {
                Some(ws) => change = change.merge(Refuse::Windows(ws)),
                None => redo = Redo::All,
            }
            t_predict += t.elapsed().as_secs_f64() * 1e3;
        }
        if redo == Redo::All {
            if model.is_local() {
                // The variance of a grown local model needs a fit of the answers as they
                // stand (`gp::growing`): the refit is that, with its report.
                return Ok(None);
            }
            let t = Instant::now();
            *data = backend.predict(model, grid, ls.mode, None)?;
            t_predict += t.elapsed().as_secs_f64() * 1e3;
            change = Refuse::All;
        }
        *self.data_at = at;
        *self.incorporated = answers.len();
        let mut report = new_report(ls, answers, self.known, hyper, at);
        report.used = self.fitted.len();
        report.retired = self.known - self.fitted.len();
        report.retire_bound = retire_bound;
        report.describe(model, data, ls.mode)?;
        report.fit_ms = fit_ms;
        report.predict_ms = t_predict;
        report.predicted_cells = match &change {
            Refuse::All => grid.cells() as u64,
            Refuse::Windows(ws) => ws
                .iter()
                .map(|w| ((w[1] - w[0]) * (w[3] - w[2])) as u64)
                .sum(),
            Refuse::Nothing => 0,
        };
        Ok(Some((change, report)))
    }

    /// Fits the answers within the time window at `at` (the hyperparameters too when
    /// asked) and predicts; with no answer to fit, the prior (m, σf²) everywhere.
    fn refit(
        &mut self,
        backend: &dyn Backend,
        grid: &GridSpec,
        ls: &LayerSpec,
        answers: &[Observation],
        at: f64,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<(Refuse, LayerReport)> {
        let t_fit = Instant::now();
        let pick = |hyper: &GpHyper| -> Result<(Vec<usize>, TrainingSet)> {
            let idx = window_indices(hyper, answers, at);
            let chosen: Vec<Observation> = idx.iter().map(|&i| answers[i].clone()).collect();
            Ok((idx, TrainingSet::from_observations(&chosen)?))
        };
        let known = self.known;
        let (idx, window) = pick(&ls.hyper)?;
        let mut report = new_report(ls, answers, known, ls.hyper, at);
        report.retired = known - idx.len();
        *self.data_at = at;
        *self.incorporated = answers.len();
        if window.is_empty() {
            let h = ls.hyper;
            *self.data = Some(backend.upload_layer(
                grid,
                &vec![h.prior_mean; grid.cells()],
                &vec![h.signal_var; grid.cells()],
            )?);
            *self.model = None;
            // Every crowd/free answer is outside the (empty) model.
            self.fitted
                .reset(&[], answers, ls.hyper.time_kernel.is_timed());
            return Ok((Refuse::All, report));
        }
        let (hyper, evaluations) = if ls.fit_hyper {
            let r: FitReport = gp::fit_hyper(&window, ls.hyper, HyperBounds::default())?;
            (r.hyper, Some(r.evaluations))
        } else {
            (ls.hyper, None)
        };
        // A fitted ℓt moves the time window: take it again with the fitted value.
        let (idx, window) = if ls.fit_hyper {
            pick(&hyper)?
        } else {
            (idx, window)
        };
        let local =
            ls.method
                .is_local_above(window.len(), ls.mode, ls.fit_hyper, local_above(backend));
        let mut model = match (local, ls.mode) {
            (true, PredictMode::Compact { tolerance }) => {
                GpModel::fit_local(&window, hyper, tolerance)?
            }
            _ => GpModel::fit(&window, hyper)?,
        };
        model.set_at(at)?;
        report.fit_ms = t_fit.elapsed().as_secs_f64() * 1e3;
        let t_pred = Instant::now();
        let data = backend.predict(&model, grid, ls.mode, progress)?;
        report.predict_ms = t_pred.elapsed().as_secs_f64() * 1e3;
        report.predicted_cells = grid.cells() as u64;
        report.used = window.len();
        report.retired = known - idx.len();
        report.hyper = hyper;
        report.lml_evaluations = evaluations;
        report.describe(&model, &data, ls.mode)?;
        *self.data = Some(data);
        *self.model = Some(model);
        self.fitted
            .reset(&idx, answers, hyper.time_kernel.is_timed());
        Ok((Refuse::All, report))
    }
}

/// A session crosses threads (a Python caller releases the GIL around it): every field,
/// the backend (`Backend: Send + Sync`) included, must be `Send`.
const _: () = {
    const fn send<T: Send>() {}
    send::<Session>();
};

#[cfg(test)]
mod tests {
    use super::*;

    /// The window's account against a walk of the answers: the span of the fitted times
    /// after any prefix, the newest, and whether an answer outside the model is back in
    /// the window, as the answers come and the oldest retire.
    #[test]
    fn the_window_account_agrees_with_a_walk_of_the_answers() {
        for (a, b) in [
            (-3.5, -1.0),
            (-0.0, 0.0),
            (0.0, 1e-300),
            (2.0, 1e9),
            (-1e9, 3.0),
        ] {
            assert!(time_key(a) <= time_key(b), "{a} {b}");
            assert_eq!(key_time(time_key(a)), a);
        }
        let hyper = GpHyper {
            time_kernel: TimeKernel::Gaussian,
            time_scale: 10.0,
            ..GpHyper::default()
        };
        let r = hyper.window_radius();
        assert!(
            hyper.in_window(0.0, r * (1.0 - 1e-12)) && !hyper.in_window(0.0, r * (1.0 + 1e-12))
        );
        // Times that wander (several robots' clocks), fitted in order, the oldest retired.
        let times: Vec<f64> = (0..200)
            .map(|i| 3.0 * i as f64 + 17.0 * ((i * 7) % 5) as f64)
            .collect();
        let mut w = Window::default();
        let mut outside = Vec::new();
        for (i, &t) in times.iter().enumerate() {
            w.push(i, Some(t));
            if w.len() > 30 {
                let j = w.fitted[0];
                w.pop_front(|i| Some(times[i]));
                outside.push(times[j]);
            }
            for k in [0, 3, 10] {
                let rest: Vec<f64> = w.fitted.iter().skip(k).map(|&j| times[j]).collect();
                let want = (!rest.is_empty()).then(|| {
                    (
                        rest.iter().copied().fold(f64::INFINITY, f64::min),
                        rest.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    )
                });
                assert_eq!(w.span_after(k), want, "answer {i}, after {k}");
            }
            let fitted: Vec<f64> = w.fitted.iter().map(|&j| times[j]).collect();
            assert_eq!(
                w.newest(),
                fitted.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            );
            for at in [t, t - 100.0, t - 40.0, t + 50.0] {
                let walked = outside.iter().any(|&u| hyper.in_window(at, u));
                assert_eq!(
                    w.outside_in_window(&hyper, at),
                    walked,
                    "answer {i} at {at}"
                );
            }
        }
    }
}
