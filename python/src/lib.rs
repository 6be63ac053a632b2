//! amg-py: the native half of the Python package `amg` (`amg._amg`). It holds an engine
//! [`Session`] behind a mutex and calls it with Python's GIL released; the GP functions
//! fit and predict with the engine's dense model. Arguments arrive already checked and
//! converted by the Python half (`amg/__init__.py`: dtypes, shapes, NaN, names), as
//! float64 arrays read in place; results leave as NumPy arrays that take over the engine's
//! buffers (moved, not copied). Engine errors become the `amg` exception hierarchy.

use amg_engine::costmap::Inflation;
use amg_engine::formats::{self as fmt, OccupancyGrid};
use amg_engine::gp::{self, GpHyper, GpModel, PredictMode, TrainingSet};
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::{Label, Observation};
use amg_engine::plan::Route;
use amg_engine::session::{self, LayerSpec, Rejection, Session, SessionParams};
use amg_engine::{Error, GridSpec, PlanFailure, backend};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::IntoPyObjectExt;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyMemoryError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;

create_exception!(
    _amg,
    AmgError,
    PyException,
    "Every error amg raises of its own (bad arguments are ValueError)."
);
create_exception!(
    _amg,
    PlanError,
    AmgError,
    "A planning query has no route; `.endpoint` and `.cell` (row, col) say where."
);
create_exception!(
    _amg,
    OutsideError,
    PlanError,
    "A start or goal outside the map."
);
create_exception!(
    _amg,
    BlockedError,
    PlanError,
    "A start or goal on a cell that cannot be entered."
);
create_exception!(
    _amg,
    UnreachableError,
    PlanError,
    "No passable path joins start and goal; `.cell` is the goal's, `.start` the start's."
);
create_exception!(
    _amg,
    AnswerError,
    AmgError,
    "An answer cannot enter the map (outside it, no time under a time kernel, a time jump); `.index` names it and none of its batch was taken."
);
create_exception!(
    _amg,
    MapError,
    AmgError,
    "A map that cannot be read, or an occupancy array that is not a map."
);

/// (mean, variance) at points.
type Moments1<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);
/// (mean, variance) on a grid, (h, w) each.
type Moments2<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// Sets attributes on a new exception of type `T`.
fn raise<T: pyo3::PyTypeInfo>(
    py: Python<'_>,
    message: String,
    attrs: &[(&str, Py<PyAny>)],
) -> PyErr {
    let err = PyErr::new::<T, _>(message);
    let value = err.value(py);
    for (k, v) in attrs {
        // An attribute that cannot be set leaves the message, which says it all.
        let _ = value.setattr(*k, v.bind(py));
    }
    err
}

/// `v` as a Python object (None if it cannot be made, which for these plain values is
/// never).
fn any<'py, T: IntoPyObjectExt<'py>>(py: Python<'py>, v: T) -> Py<PyAny> {
    v.into_py_any(py).unwrap_or_else(|_| py.None())
}

/// The engine's error as the Python exception a user catches.
fn to_py(py: Python<'_>, e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Plan(f) => match f {
            PlanFailure::OutsidePoint {
                endpoint, point, ..
            } => raise::<OutsideError>(
                py,
                msg,
                &[
                    ("endpoint", any(py, endpoint.to_string())),
                    ("point", any(py, (point[0], point[1]))),
                    ("cell", py.None()),
                ],
            ),
            PlanFailure::OutsideCell { endpoint, cell, .. } => raise::<OutsideError>(
                py,
                msg,
                &[
                    ("endpoint", any(py, endpoint.to_string())),
                    ("cell", any(py, cell)),
                ],
            ),
            PlanFailure::Blocked { endpoint, cell } => raise::<BlockedError>(
                py,
                msg,
                &[
                    ("endpoint", any(py, endpoint.to_string())),
                    ("cell", any(py, cell)),
                ],
            ),
            PlanFailure::Unreachable { start, goal } => raise::<UnreachableError>(
                py,
                msg,
                &[
                    ("endpoint", any(py, "goal")),
                    ("cell", any(py, goal)),
                    ("start", any(py, start)),
                ],
            ),
            _ => PlanError::new_err(msg),
        },
        Error::Answer {
            index, rejection, ..
        } => {
            let cell = match rejection {
                Rejection::Outside { cell, .. } => any(py, cell),
                _ => py.None(),
            };
            raise::<AnswerError>(py, msg, &[("index", any(py, index)), ("cell", cell)])
        }
        Error::MissingTime { index, .. } => {
            raise::<AnswerError>(py, msg, &[("index", any(py, index)), ("cell", py.None())])
        }
        Error::Io { .. } | Error::Format { .. } => MapError::new_err(msg),
        Error::TooLarge { .. } => PyMemoryError::new_err(msg),
        Error::InvalidArgument(_) | Error::NoObservations(_) => PyValueError::new_err(msg),
        _ => AmgError::new_err(msg),
    }
}

/// A result of the engine's, its error raised in Python.
fn check<T>(py: Python<'_>, r: amg_engine::Result<T>) -> PyResult<T> {
    r.map_err(|e| to_py(py, e))
}

fn slice<'a>(a: &'a PyReadonlyArray1<'_, f64>, name: &str) -> PyResult<&'a [f64]> {
    a.as_slice()
        .map_err(|_| PyValueError::new_err(format!("{name} must be a contiguous float64 array")))
}

fn time_kernel(name: &str) -> PyResult<TimeKernel> {
    name.parse()
        .map_err(|e: Error| PyValueError::new_err(format!("time_kernel: {e}")))
}

/// The hyperparameters from Python's keywords (validated by the engine when fitted).
fn hyper(
    length_scale: f64,
    signal_var: f64,
    noise_var: f64,
    prior_mean: f64,
    time_kernel_name: &str,
    time_scale: f64,
) -> PyResult<GpHyper> {
    let h = GpHyper {
        signal_var,
        length_scale,
        noise_var,
        prior_mean,
        time_kernel: time_kernel(time_kernel_name)?,
        time_scale,
    };
    h.validate()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(h)
}

/// The engine's defaults, for the Python half's signatures.
#[pyfunction]
fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let h = GpHyper::default();
    let i = Inflation::default();
    d.set_item("length_scale", h.length_scale)?;
    d.set_item("signal_var", h.signal_var)?;
    d.set_item("noise_var", h.noise_var)?;
    d.set_item("prior_mean", h.prior_mean)?;
    d.set_item("time_kernel", gp::DEFAULT_TIME_KERNEL.to_string())?;
    d.set_item("time_scale", gp::DEFAULT_TIME_SCALE)?;
    d.set_item("tolerance", gp::DEFAULT_TOLERANCE)?;
    d.set_item("inflation_radius", i.inflation_radius)?;
    d.set_item("inscribed_radius", i.inscribed_radius)?;
    d.set_item("cost_scaling", i.cost_scaling)?;
    d.set_item("crowd_weight", session::DEFAULT_CROWD_WEIGHT)?;
    d.set_item("risk", session::DEFAULT_RISK)?;
    Ok(d)
}

/// The prediction mode: exact, or compact to `tolerance`.
fn mode(tolerance: Option<f64>) -> PredictMode {
    match tolerance {
        None => PredictMode::Exact,
        Some(t) => PredictMode::Compact { tolerance: t },
    }
}

/// Labels as given: strings read as the engine reads them (`Label::parse`: crowd, free,
/// unknown, 1, 0), or numbers.
enum Labels {
    Words(Vec<Label>),
    Values(Vec<f64>),
}

fn labels_of(labels: &Bound<'_, PyAny>) -> PyResult<Labels> {
    if let Ok(words) = labels.extract::<Vec<String>>() {
        let parsed = words
            .iter()
            .enumerate()
            .map(|(i, s)| {
                Label::parse(s).ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "labels[{i}] is {s:?}: use \"crowd\", \"free\" or \"unknown\" (or 1 and 0)"
                    ))
                })
            })
            .collect::<PyResult<_>>()?;
        return Ok(Labels::Words(parsed));
    }
    let values: PyReadonlyArray1<'_, f64> = labels.extract()?;
    Ok(Labels::Values(slice(&values, "labels")?.to_vec()))
}

/// The GP's targets: numbers as given (scikit-learn's `y`), crowd 1 and free 0.
fn targets_of(labels: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    match labels_of(labels)? {
        Labels::Values(values) => Ok(values),
        Labels::Words(words) => words
            .iter()
            .enumerate()
            .map(|(i, l)| {
                l.value().ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "labels[{i}] is {:?}: amg.gp fits \"crowd\" (1) and \"free\" (0), or numbers",
                        l.as_str()
                    ))
                })
            })
            .collect(),
    }
}

/// Fits the dense model to the answers at (`x`, `y`) with `labels` (times `t`) at time
/// `at`, then runs `predict` on it, with the GIL released.
#[allow(clippy::too_many_arguments)]
fn fit_then<T: Send>(
    py: Python<'_>,
    x: &PyReadonlyArray1<'_, f64>,
    y: &PyReadonlyArray1<'_, f64>,
    labels: &Bound<'_, PyAny>,
    t: Option<&PyReadonlyArray1<'_, f64>>,
    h: GpHyper,
    at: Option<f64>,
    predict: impl FnOnce(&GpModel) -> amg_engine::Result<T> + Send,
) -> PyResult<T> {
    let (x, y) = (slice(x, "x")?, slice(y, "y")?);
    let targets = targets_of(labels)?;
    let t = t.map(|t| slice(t, "t")).transpose()?;
    let result = py.detach(|| {
        let points: Vec<[f64; 2]> = x.iter().zip(y).map(|(a, b)| [*a, *b]).collect();
        let weights = vec![1.0; points.len()];
        let data = match t {
            Some(t) => TrainingSet::with_times(points, targets, weights, t.to_vec())?,
            None => TrainingSet::with_weights(points, targets, weights)?,
        };
        let mut model = GpModel::fit(&data, h)?;
        if let Some(at) = at {
            model.set_at(at)?;
        }
        predict(&model)
    });
    check(py, result)
}

/// `amg.gp.predict`'s native half: mean and variance at `points` ((m, 2) float64).
#[pyfunction]
#[pyo3(signature = (x, y, labels, t, length_scale, signal_var, noise_var, prior_mean, time_kernel, time_scale, at, tolerance, points))]
#[allow(clippy::too_many_arguments)]
fn gp_predict<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    labels: Bound<'py, PyAny>,
    t: Option<PyReadonlyArray1<'py, f64>>,
    length_scale: f64,
    signal_var: f64,
    noise_var: f64,
    prior_mean: f64,
    time_kernel: &str,
    time_scale: f64,
    at: Option<f64>,
    tolerance: Option<f64>,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<Moments1<'py>> {
    let h = hyper(
        length_scale,
        signal_var,
        noise_var,
        prior_mean,
        time_kernel,
        time_scale,
    )?;
    let pts = points
        .as_slice()
        .map_err(|_| PyValueError::new_err("points must be a contiguous (m, 2) float64 array"))?;
    let (mean, var) = fit_then(py, &x, &y, &labels, t.as_ref(), h, at, |model| {
        let q: Vec<[f64; 2]> = pts.chunks_exact(2).map(|p| [p[0], p[1]]).collect();
        model.predict_points(&q, mode(tolerance))
    })?;
    Ok((mean.into_pyarray(py), var.into_pyarray(py)))
}

/// `amg.gp.predict_grid`'s native half: mean and variance at every cell of a grid, row 0
/// at the top.
#[pyfunction]
#[pyo3(signature = (x, y, labels, t, length_scale, signal_var, noise_var, prior_mean, time_kernel, time_scale, at, tolerance, shape, resolution, origin))]
#[allow(clippy::too_many_arguments)]
fn gp_predict_grid<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    labels: Bound<'py, PyAny>,
    t: Option<PyReadonlyArray1<'py, f64>>,
    length_scale: f64,
    signal_var: f64,
    noise_var: f64,
    prior_mean: f64,
    time_kernel: &str,
    time_scale: f64,
    at: Option<f64>,
    tolerance: Option<f64>,
    shape: (usize, usize),
    resolution: f64,
    origin: (f64, f64),
) -> PyResult<Moments2<'py>> {
    let h = hyper(
        length_scale,
        signal_var,
        noise_var,
        prior_mean,
        time_kernel,
        time_scale,
    )?;
    let grid = GridSpec::new(shape.1, shape.0, resolution, [origin.0, origin.1])
        .map_err(|e| PyValueError::new_err(format!("shape, resolution, origin: {e}")))?;
    let layer = fit_then(py, &x, &y, &labels, t.as_ref(), h, at, |model| {
        model.predict_grid(&grid, mode(tolerance), None)
    })?;
    Ok((
        grid_array(py, &grid, layer.mean)?,
        grid_array(py, &grid, layer.variance)?,
    ))
}

/// Row-major `values` as a (rows, cols) array that owns them (moved, not copied).
fn array2<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: (usize, usize),
    values: Vec<T>,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    Array2::from_shape_vec(shape, values)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| AmgError::new_err(format!("values do not fill a {shape:?} array: {e}")))
}

/// A row-major grid of values as an (h, w) array that owns them.
fn grid_array<'py, T: numpy::Element>(
    py: Python<'py>,
    grid: &GridSpec,
    values: Vec<T>,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    array2(py, (grid.height(), grid.width()), values)
}

/// An occupancy grid: `occupied` row-major (row 0 at the top), True for occupied.
#[pyclass(module = "amg._amg", frozen)]
struct Map {
    occ: OccupancyGrid,
}

#[pymethods]
impl Map {
    #[new]
    #[pyo3(signature = (occupied, resolution, origin))]
    fn new(
        occupied: PyReadonlyArray2<'_, bool>,
        resolution: f64,
        origin: (f64, f64),
    ) -> PyResult<Self> {
        let shape = occupied.as_array().dim();
        let spec = GridSpec::new(shape.1, shape.0, resolution, [origin.0, origin.1])
            .map_err(|e| PyValueError::new_err(format!("occupancy, resolution, origin: {e}")))?;
        let data: Vec<i8> = occupied
            .as_array()
            .iter()
            .map(|o| if *o { fmt::OCCUPIED } else { fmt::FREE })
            .collect();
        let occ = OccupancyGrid::new(spec, data).map_err(|e| MapError::new_err(e.to_string()))?;
        Ok(Map { occ })
    }

    /// Reads a map_server YAML (+ PGM/PNG) or a Moving AI `.map`.
    #[staticmethod]
    fn read(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let occ = py
            .detach(|| fmt::read_geometric_map(&path))
            .map_err(|e| MapError::new_err(e.to_string()))?;
        Ok(Map { occ })
    }

    /// (rows, columns).
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.occ.spec().height(), self.occ.spec().width())
    }

    /// Metres a cell.
    #[getter]
    fn resolution(&self) -> f64 {
        self.occ.spec().resolution()
    }

    /// The lower-left corner (x, y), metres.
    #[getter]
    fn origin(&self) -> (f64, f64) {
        let o = self.occ.spec().origin();
        (o[0], o[1])
    }

    /// The occupancy as a bool (h, w) array, row 0 at the top (a copy).
    fn occupied<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        let v: Vec<bool> = self
            .occ
            .data()
            .iter()
            .map(|v| *v == fmt::OCCUPIED)
            .collect();
        grid_array(py, self.occ.spec(), v)
    }
}

/// The live session: the engine's [`Session`] with one crowd layer, as `amg live` keeps.
#[pyclass(module = "amg._amg", frozen)]
struct NativeSession {
    inner: Mutex<Session>,
    layer: usize,
}

impl NativeSession {
    /// Runs `f` on the session with the GIL released.
    fn with<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut Session, usize) -> amg_engine::Result<T> + Send,
    ) -> PyResult<T> {
        let r = py.detach(|| match self.inner.lock() {
            Ok(mut s) => f(&mut s, self.layer),
            Err(_) => Err(Error::Numerical(
                "the session was left in a broken state by an earlier panic".into(),
            )),
        });
        check(py, r)
    }
}

#[pymethods]
impl NativeSession {
    #[new]
    #[pyo3(signature = (map, backend, geometric_weight, crowd_weight, risk, inflation_radius, inscribed_radius, cost_scaling, length_scale, signal_var, noise_var, prior_mean, time_kernel, time_scale, tolerance))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        map: &Map,
        backend: &str,
        geometric_weight: f64,
        crowd_weight: f64,
        risk: f64,
        inflation_radius: f64,
        inscribed_radius: f64,
        cost_scaling: f64,
        length_scale: f64,
        signal_var: f64,
        noise_var: f64,
        prior_mean: f64,
        time_kernel: &str,
        time_scale: f64,
        tolerance: Option<f64>,
    ) -> PyResult<Self> {
        let h = hyper(
            length_scale,
            signal_var,
            noise_var,
            prior_mean,
            time_kernel,
            time_scale,
        )?;
        let choice: backend::BackendChoice = backend
            .parse()
            .map_err(|e: Error| PyValueError::new_err(format!("backend: {e}")))?;
        let inflation = Inflation {
            inflation_radius,
            inscribed_radius,
            cost_scaling,
        };
        inflation
            .validate()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let occ = map.occ.clone();
        let r = py.detach(move || {
            let (backend, _) = backend::open(choice)?;
            let params = SessionParams {
                inflation: Some(inflation),
                geometric_weight,
                risk,
                ..Default::default()
            };
            let mut s = Session::new(&occ, params, backend)?;
            let layer = s.add_gp_layer(LayerSpec {
                weight: crowd_weight,
                mode: mode(tolerance),
                ..LayerSpec::new("crowd", h)
            });
            s.set_weights(geometric_weight, &[crowd_weight])?;
            s.set_time_jump_limit(Some(session::DEFAULT_TIME_JUMP_S))?;
            Ok((s, layer))
        });
        let (s, layer) = check(py, r)?;
        Ok(NativeSession {
            inner: Mutex::new(s),
            layer,
        })
    }

    /// Takes answers: `labels` as strings (crowd/free/unknown) or values (1/0).
    #[pyo3(signature = (x, y, labels, t, accept_time_jump))]
    fn observe(
        &self,
        py: Python<'_>,
        x: PyReadonlyArray1<'_, f64>,
        y: PyReadonlyArray1<'_, f64>,
        labels: Bound<'_, PyAny>,
        t: Option<PyReadonlyArray1<'_, f64>>,
        accept_time_jump: bool,
    ) -> PyResult<usize> {
        let (xs, ys) = (slice(&x, "x")?, slice(&y, "y")?);
        let ts = t.as_ref().map(|t| slice(t, "t")).transpose()?;
        let label_of: Vec<Label> = match labels_of(&labels)? {
            Labels::Words(words) => words,
            Labels::Values(values) => values
                .iter()
                .enumerate()
                .map(|(i, v)| match *v {
                    1.0 => Ok(Label::Crowd),
                    0.0 => Ok(Label::Free),
                    other => Err(PyValueError::new_err(format!(
                        "label[{i}] is {other}: a label value is 1 (crowd) or 0 (free)"
                    ))),
                })
                .collect::<PyResult<_>>()?,
        };
        let answers: Vec<Observation> = (0..xs.len())
            .map(|i| {
                Observation::labelled(
                    xs[i],
                    ys[i],
                    label_of[i],
                    ts.map(|t| t[i]).filter(|t| !t.is_nan()),
                )
            })
            .collect();
        self.with(py, move |s, layer| {
            let limit = s.time_jump_limit();
            if accept_time_jump {
                s.set_time_jump_limit(None)?;
            }
            let r = s.observe(layer, answers);
            if accept_time_jump {
                s.set_time_jump_limit(limit)?;
            }
            Ok(r?.accepted)
        })
    }

    /// The route from `start` to `goal` (metres) at time `t` (the newest answer's when
    /// None): (cells (n, 2) int64 row/col, points (n, 2) metres, cost, units, length).
    #[pyo3(signature = (start, goal, t))]
    #[allow(clippy::type_complexity)]
    fn plan<'py>(
        &self,
        py: Python<'py>,
        start: (f64, f64),
        goal: (f64, f64),
        t: Option<f64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<i64>>,
        Bound<'py, PyArray2<f64>>,
        f64,
        u64,
        f64,
    )> {
        let (route, spec): (Route, GridSpec) = self.with(py, move |s, _| {
            if t.is_some() {
                s.set_time(t)?;
            }
            Ok((s.plan([start.0, start.1], [goal.0, goal.1])?, *s.spec()))
        })?;
        let n = route.cells.len();
        let cells: Vec<i64> = route
            .cells
            .iter()
            .flat_map(|c| [c.0 as i64, c.1 as i64])
            .collect();
        let points: Vec<f64> = route
            .cells
            .iter()
            .flat_map(|c| spec.cell_center(c.0, c.1))
            .collect();
        Ok((
            array2(py, (n, 2), cells)?,
            array2(py, (n, 2), points)?,
            route.cost,
            route.units,
            route.length,
        ))
    }

    /// Layer `i`'s mean and variance, (h, w) float64 each, row 0 at the top.
    fn layer<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Moments2<'py>> {
        let (layer, spec) = self.with(py, move |s, _| Ok((s.layer(i)?, *s.spec())))?;
        Ok((
            grid_array(py, &spec, layer.mean)?,
            grid_array(py, &spec, layer.variance)?,
        ))
    }

    /// The fused cost map, uint8 (h, w), row 0 at the top.
    fn cost_map<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u8>>> {
        let (data, spec) = self.with(py, |s, _| {
            let c = s.cost_map()?;
            Ok((c.data().to_vec(), *c.spec()))
        })?;
        grid_array(py, &spec, data)
    }

    /// The session's status as JSON text (the dict `amg live`'s `status` answers).
    fn status_json(&self, py: Python<'_>) -> PyResult<String> {
        let status = self.with(py, |s, layer| Ok(s.status(layer)))?;
        serde_json::to_string(&status).map_err(|e| AmgError::new_err(e.to_string()))
    }

    /// Writes the crowd layer (as `amg map`) and the cost map (as `amg cost`) under
    /// `prefix` (`PREFIX_crowd_mean.npy`, …, `PREFIX_cost.png`); returns the paths written.
    fn save(&self, py: Python<'_>, prefix: String) -> PyResult<Vec<PathBuf>> {
        self.with(py, move |s, layer| s.save(layer, &prefix))
    }

    /// How many answers the crowd layer holds.
    fn answers(&self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |s, layer| Ok(s.answers(layer)?.len()))
    }
}

/// The native module `amg._amg`.
#[pymodule]
fn _amg(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(defaults, m)?)?;
    m.add_function(wrap_pyfunction!(gp_predict, m)?)?;
    m.add_function(wrap_pyfunction!(gp_predict_grid, m)?)?;
    m.add_class::<Map>()?;
    m.add_class::<NativeSession>()?;
    m.add("AmgError", py.get_type::<AmgError>())?;
    m.add("PlanError", py.get_type::<PlanError>())?;
    m.add("OutsideError", py.get_type::<OutsideError>())?;
    m.add("BlockedError", py.get_type::<BlockedError>())?;
    m.add("UnreachableError", py.get_type::<UnreachableError>())?;
    m.add("AnswerError", py.get_type::<AnswerError>())?;
    m.add("MapError", py.get_type::<MapError>())?;
    Ok(())
}
