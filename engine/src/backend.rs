//! One `Backend` trait for the heavy stages — `rbf_predict` (a crowd layer's mean and
//! variance), `fuse` (the cost map), `path_field` + `path_route` (the route) — with two
//! implementations: [`CpuBackend`] (the engine's CPU paths) and the GPU ([`Gpu`], WGSL
//! through wgpu). A [`crate::session::Session`] holds one as `Box<dyn Backend>`, so no
//! front end branches on the backend.
//!
//! Results stay where their backend made them: a [`LayerData`] or [`CostsData`] is a host
//! value on the CPU and a device buffer on the GPU, read back only when asked
//! ([`Backend::read_layer`], [`Backend::read_costs`]). A layer the GPU cannot compute — a
//! local model's (`gp::local`: no kernel for its selected inverse), or a dense model's whose
//! inverse is larger than a device binding — is made and grown on the host exactly as on the
//! CPU, each window it changes copied to the device, which fuses from that copy; its report
//! says so ([`LayerData::on_host`]), and no answer meets a device error for a model the
//! device cannot hold.

use crate::costmap::{self, CostMap};
use crate::gp::{Extension, GpLayer, GpModel, HostLayer, PredictMode, TILE, mode_tolerance};
#[cfg(feature = "gpu")]
use crate::gpu::{Gpu, fuse::DeviceCosts, rbf_predict::DeviceLayer};
use crate::plan::{Cell, PlanParams, Planner, Route};
use crate::{Error, GridSpec, Result};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::{Arc, Mutex};

/// A crowd layer's mean and variance where the backend keeps them.
#[derive(Debug)]
pub struct LayerData(LayerRepr);

#[derive(Debug)]
enum LayerRepr {
    Host(HostLayer),
    #[cfg(feature = "gpu")]
    Device(DeviceLayer),
    /// A layer the device cannot compute (a local model's; a dense model whose inverse is
    /// larger than a device binding): made and updated on the host exactly as the CPU
    /// backend does, each window it changes copied to the device, which fuses from that
    /// copy. `why` says so in the layer's report.
    #[cfg(feature = "gpu")]
    Mirrored {
        host: Box<HostLayer>,
        device: DeviceLayer,
        why: String,
    },
}

impl LayerData {
    /// Whether the variance is behind the mean (a mean-only update); it is predicted again
    /// before it is read.
    pub fn variance_stale(&self) -> bool {
        match &self.0 {
            LayerRepr::Host(l) => l.variance_stale(),
            #[cfg(feature = "gpu")]
            LayerRepr::Mirrored { host, .. } => host.variance_stale(),
            #[cfg(feature = "gpu")]
            LayerRepr::Device(d) => d.variance_stale,
        }
    }

    /// Whether an extension in place updates this layer's mean while its variance is
    /// stale (a layer on the host: `HostLayer::try_extend`); elsewhere a stale layer is
    /// predicted again first.
    pub(crate) fn extends_stale_mean(&self) -> bool {
        matches!(self.0, LayerRepr::Host(_))
    }

    /// A local model's computed bounds `[|Δμ|, |Δσ²|]` against the exact GP.
    pub fn bounds(&self) -> Option<[f64; 2]> {
        match &self.0 {
            LayerRepr::Host(l) => l.layer.bounds,
            #[cfg(feature = "gpu")]
            LayerRepr::Mirrored { host, .. } => host.layer.bounds,
            #[cfg(feature = "gpu")]
            LayerRepr::Device(d) => d.bounds,
        }
    }

    /// Why this layer is computed on the host although its backend is a device (`None`
    /// where the backend computes it itself).
    pub fn on_host(&self) -> Option<&str> {
        match &self.0 {
            #[cfg(feature = "gpu")]
            LayerRepr::Mirrored { why, .. } => Some(why),
            _ => None,
        }
    }

    /// Answers that entered a tile of the prediction, on average.
    pub fn mean_neighbours(&self) -> f64 {
        match &self.0 {
            LayerRepr::Host(l) => l.layer.mean_neighbours,
            #[cfg(feature = "gpu")]
            LayerRepr::Mirrored { host, .. } => host.layer.mean_neighbours,
            #[cfg(feature = "gpu")]
            LayerRepr::Device(d) => d.mean_neighbours,
        }
    }
}

/// A cost map where the backend keeps it.
#[derive(Debug)]
pub struct CostsData(CostsRepr);

/// The planner made from a host cost map, for the parameters it was made with; it keeps
/// its last search, which the next query repairs (`Planner::replan`).
type PlannerCache = Mutex<Option<(PlanParams, Planner)>>;

#[derive(Debug)]
enum CostsRepr {
    /// The map, the planner made from it, and per 32×32 tile the fusion's margins
    /// (`Backend::fuse_margins`; empty for a map not fused here).
    Host(CostMap, PlannerCache, Vec<f64>),
    #[cfg(feature = "gpu")]
    Device(DeviceCosts),
}

impl CostsData {
    fn host(map: CostMap) -> Self {
        CostsData(CostsRepr::Host(map, Mutex::new(None), Vec::new()))
    }
}

/// Where the heavy stages run.
pub trait Backend: std::fmt::Debug + Send + Sync {
    /// `cpu` or `gpu`.
    fn name(&self) -> &'static str;

    /// The device's name, for status reports (`cpu` on the CPU).
    fn device(&self) -> String;

    /// `rbf_predict`: `model`'s mean and variance at every cell of `grid`, at the model's
    /// prediction time. `progress` (CPU only) is called with cells finished.
    fn predict(
        &self,
        model: &GpModel,
        grid: &GridSpec,
        mode: PredictMode,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<LayerData>;

    /// A layer given as mean and variance (a layer file), where the backend keeps layers.
    fn upload_layer(&self, grid: &GridSpec, mean: &[f64], variance: &[f64]) -> Result<LayerData>;

    /// A layer's mean and variance, read back (borrowed where the backend keeps layers on
    /// the host: a 16384² layer is 4 GiB).
    fn read_layer<'a>(&self, layer: &'a LayerData) -> Result<Cow<'a, GpLayer>>;

    /// A cost map, where the backend keeps cost maps.
    fn upload_costs(&self, costs: &CostMap) -> Result<CostsData>;

    /// A cost map, read back.
    fn read_costs(&self, costs: &CostsData) -> Result<CostMap>;

    /// `fuse`: `C = round(252·(w_g·G + Σ wₖ·Lₖ)/(w_g + Σ wₖ))`, a layer entering as
    /// `clamp(μ + risk·σ, 0, 1)`; inscribed, lethal and unknown cells keep their cost.
    fn fuse(
        &self,
        geometric: &CostsData,
        geometric_weight: f64,
        layers: &[(&LayerData, f64)],
        risk: f64,
    ) -> Result<CostsData>;

    /// `path_field` + `path_route`: the least-cost route from `start` to `goal`.
    fn route(
        &self,
        costs: &CostsData,
        params: PlanParams,
        start: Cell,
        goal: Cell,
    ) -> Result<Route>;

    /// The cost-to-go from `start` to every cell (infinite where unreachable).
    fn field(&self, costs: &CostsData, params: PlanParams, start: Cell) -> Result<Vec<f64>>;

    /// Applies `model`'s last extension `ext` to `layer` (predicted at the model's time)
    /// where it changes cells beyond the layer's bound, returning the windows changed
    /// (none: no cell); `Ok(None)` where this backend keeps no such layer, and the caller
    /// re-predicts.
    fn extend_layer(
        &self,
        _layer: &mut LayerData,
        _model: &GpModel,
        _ext: &Extension,
        _grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        Ok(None)
    }

    /// Whether this backend updates a local model's layer in place as the model grows
    /// (`gp::growing`; both backends do, the GPU on the host); where not, a local layer is
    /// fitted again with each answer, and a session keeps a layer dense longer (see
    /// [`crate::gp::SESSION_LOCAL_ABOVE`]).
    fn grows_local(&self) -> bool {
        false
    }

    /// Brings `layer`'s mean to `model` (the model it followed less its `retired` oldest
    /// answers, then new ones, at a new time), leaving its variance stale
    /// (`LayerData::variance_stale`), and returns the windows predicted again: with
    /// `allowance` (per 32×32 tile, how far the mean may move before a fused cost could
    /// change) only the tiles whose drift bound reaches it (`HostLayer::advance_mean`).
    /// `None` where this backend cannot, and the caller re-predicts the whole layer.
    fn predict_mean(
        &self,
        _layer: &mut LayerData,
        _model: &GpModel,
        _grid: &GridSpec,
        _retired: usize,
        _allowance: Option<&[f64]>,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        Ok(None)
    }

    /// [`Backend::predict_mean`] for a cost map that reads the variance (κ = `risk` ≠ 0):
    /// mean and variance brought to `model` in the tiles where their drift could move a
    /// fused value by `allowance` (`HostLayer::advance_both`). `None` where this backend
    /// cannot, and the caller re-predicts the whole layer.
    fn predict_both(
        &self,
        _layer: &mut LayerData,
        _model: &GpModel,
        _grid: &GridSpec,
        _retired: usize,
        _allowance: &[f64],
        _risk: f64,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        Ok(None)
    }

    /// Per 32×32 tile of a fused cost map (row-major), the least distance of a cell's
    /// fused value (`252·(w_g·G + Σ wₖ·Lₖ)/(w_g + Σ wₖ)`, before rounding) from a rounding
    /// edge, in cost units (infinite for a tile of obstacles alone); `None` where this
    /// backend keeps no such margins.
    fn fuse_margins<'a>(&self, _fused: &'a CostsData) -> Option<&'a [f64]> {
        None
    }

    /// Moves `layer` to time `at` by the exponential kernel's Markov property (see
    /// `HostLayer::advance_markov`), returning the windows that moved; `None` where this
    /// backend cannot, and the caller re-predicts.
    fn advance_layer(
        &self,
        _layer: &mut LayerData,
        _model: &GpModel,
        _at: f64,
        _grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        Ok(None)
    }

    /// Re-fuses `fused` in the cells of `windows` (each `[row0, row1, col0, col1]`) only;
    /// `false` where this backend cannot, and the caller fuses it whole.
    fn refuse_windows(
        &self,
        _fused: &mut CostsData,
        _inputs: FuseInputs<'_>,
        _windows: &[[usize; 4]],
    ) -> Result<bool> {
        Ok(false)
    }
}

/// A backend shared between sessions (benches and tests open one device for many).
impl<B: Backend + ?Sized> Backend for Arc<B> {
    fn grows_local(&self) -> bool {
        (**self).grows_local()
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn device(&self) -> String {
        (**self).device()
    }
    fn predict(
        &self,
        model: &GpModel,
        grid: &GridSpec,
        mode: PredictMode,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<LayerData> {
        (**self).predict(model, grid, mode, progress)
    }
    fn upload_layer(&self, grid: &GridSpec, mean: &[f64], variance: &[f64]) -> Result<LayerData> {
        (**self).upload_layer(grid, mean, variance)
    }
    fn read_layer<'a>(&self, layer: &'a LayerData) -> Result<Cow<'a, GpLayer>> {
        (**self).read_layer(layer)
    }
    fn upload_costs(&self, costs: &CostMap) -> Result<CostsData> {
        (**self).upload_costs(costs)
    }
    fn read_costs(&self, costs: &CostsData) -> Result<CostMap> {
        (**self).read_costs(costs)
    }
    fn fuse(
        &self,
        geometric: &CostsData,
        geometric_weight: f64,
        layers: &[(&LayerData, f64)],
        risk: f64,
    ) -> Result<CostsData> {
        (**self).fuse(geometric, geometric_weight, layers, risk)
    }
    fn route(
        &self,
        costs: &CostsData,
        params: PlanParams,
        start: Cell,
        goal: Cell,
    ) -> Result<Route> {
        (**self).route(costs, params, start, goal)
    }
    fn field(&self, costs: &CostsData, params: PlanParams, start: Cell) -> Result<Vec<f64>> {
        (**self).field(costs, params, start)
    }
    fn extend_layer(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        ext: &Extension,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        (**self).extend_layer(layer, model, ext, grid)
    }
    fn advance_layer(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        at: f64,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        (**self).advance_layer(layer, model, at, grid)
    }
    fn predict_mean(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: Option<&[f64]>,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        (**self).predict_mean(layer, model, grid, retired, allowance)
    }
    fn predict_both(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: &[f64],
        risk: f64,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        (**self).predict_both(layer, model, grid, retired, allowance, risk)
    }
    fn fuse_margins<'a>(&self, fused: &'a CostsData) -> Option<&'a [f64]> {
        (**self).fuse_margins(fused)
    }
    fn refuse_windows(
        &self,
        fused: &mut CostsData,
        inputs: FuseInputs<'_>,
        windows: &[[usize; 4]],
    ) -> Result<bool> {
        (**self).refuse_windows(fused, inputs, windows)
    }
}

/// Which compute backend runs the heavy stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// A hardware adapter when there is one, the CPU otherwise.
    #[default]
    Auto,
    /// Any adapter, software ones included; an error when there is none.
    Gpu,
    /// The CPU.
    Cpu,
}

impl std::str::FromStr for BackendChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(BackendChoice::Auto),
            "gpu" => Ok(BackendChoice::Gpu),
            "cpu" => Ok(BackendChoice::Cpu),
            other => Err(Error::InvalidArgument(format!(
                "unknown backend {other:?}: use auto, gpu or cpu"
            ))),
        }
    }
}

/// What a fusion takes: the geometric layer and its weight, the layers and theirs, κ.
#[derive(Debug, Clone, Copy)]
pub struct FuseInputs<'a> {
    /// The geometric layer.
    pub geometric: &'a CostsData,
    /// Its weight.
    pub geometric_weight: f64,
    /// The layers and their weights.
    pub layers: &'a [(&'a LayerData, f64)],
    /// κ.
    pub risk: f64,
}

/// Opens the backend `choice` names: the CPU, a GPU adapter (`gpu`: any, software ones
/// included), or for `auto` a hardware adapter when there is one and the CPU otherwise.
/// Returns it with a one-line notice for the user where a choice was made for them.
///
/// Built without the `gpu` feature, `auto` is the CPU (and says so) and `gpu` an error.
#[cfg(feature = "gpu")]
pub fn open(choice: BackendChoice) -> Result<(Box<dyn Backend>, Option<String>)> {
    let (compute, note) = crate::gpu::Compute::select(choice)?;
    let backend: Box<dyn Backend> = match compute {
        crate::gpu::Compute::Cpu => Box::new(CpuBackend),
        crate::gpu::Compute::Gpu(g) => g,
    };
    Ok((backend, note))
}

/// Opens the backend `choice` names (see the `gpu` build's `open`): this build has no GPU.
#[cfg(not(feature = "gpu"))]
pub fn open(choice: BackendChoice) -> Result<(Box<dyn Backend>, Option<String>)> {
    match choice {
        BackendChoice::Cpu => Ok((Box::new(CpuBackend), None)),
        BackendChoice::Auto => Ok((
            Box::new(CpuBackend),
            Some("backend auto: amg-engine was built without its `gpu` feature, computing on the CPU".into()),
        )),
        BackendChoice::Gpu => Err(Error::Gpu(
            "the gpu backend: amg-engine was built without its `gpu` feature (default-features = false)"
                .into(),
        )),
    }
}

/// The engine's CPU paths.
#[derive(Debug, Clone, Copy, Default)]
pub struct CpuBackend;

/// Runs `query` on the planner for `map` and `params`, made once per cost map and
/// parameters and kept (with its search) between queries.
fn with_planner<T>(
    map: &CostMap,
    cache: &PlannerCache,
    params: PlanParams,
    query: impl FnOnce(&mut Planner) -> Result<T>,
) -> Result<T> {
    let mut slot = cache
        .lock()
        .map_err(|_| Error::Numerical("a planner cache was poisoned".into()))?;
    if !matches!(slot.as_ref(), Some((p, _)) if *p == params) {
        *slot = Some((params, Planner::new(map, params)?));
    }
    match slot.as_mut() {
        Some((_, planner)) => query(planner),
        None => Err(Error::Numerical("a planner cache was emptied".into())),
    }
}

fn host_layer(layer: &LayerData) -> Result<&GpLayer> {
    match &layer.0 {
        LayerRepr::Host(l) => Ok(&l.layer),
        #[cfg(feature = "gpu")]
        LayerRepr::Device(_) | LayerRepr::Mirrored { .. } => Err(Error::InvalidArgument(
            "a device layer was handed to the CPU backend".into(),
        )),
    }
}

/// Checks the memory for a new cost map of `spec` (one byte a cell) made in `doing`.
fn check_cost_copy(spec: &GridSpec, doing: &str) -> Result<()> {
    crate::memory::check(
        format!("{doing} a {} cost map", crate::memory::dims(spec)),
        spec.cells() as u128,
    )
}

fn host_costs(costs: &CostsData) -> Result<(&CostMap, &PlannerCache)> {
    match &costs.0 {
        CostsRepr::Host(m, c, _) => Ok((m, c)),
        #[cfg(feature = "gpu")]
        CostsRepr::Device(_) => Err(Error::InvalidArgument(
            "a device cost map was handed to the CPU backend".into(),
        )),
    }
}

fn check_layer_size(grid: &GridSpec, mean: &[f64], variance: &[f64]) -> Result<()> {
    if mean.len() != grid.cells() || variance.len() != grid.cells() {
        return Err(Error::InvalidArgument(format!(
            "a layer has {} means and {} variances, the grid {} cells",
            mean.len(),
            variance.len(),
            grid.cells()
        )));
    }
    Ok(())
}

/// What one band of tile rows of a re-fusion found: the cells whose cost changed, and
/// (tile, least margin) for each of its tiles.
type BandFuse = (Vec<u32>, Vec<(usize, f64)>);

impl Backend for CpuBackend {
    fn grows_local(&self) -> bool {
        true
    }
    fn name(&self) -> &'static str {
        "cpu"
    }

    fn device(&self) -> String {
        "cpu".into()
    }

    fn predict(
        &self,
        model: &GpModel,
        grid: &GridSpec,
        mode: PredictMode,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<LayerData> {
        Ok(LayerData(LayerRepr::Host(HostLayer::predict(
            model,
            grid,
            mode_tolerance(mode),
            progress,
        )?)))
    }

    fn upload_layer(&self, grid: &GridSpec, mean: &[f64], variance: &[f64]) -> Result<LayerData> {
        check_layer_size(grid, mean, variance)?;
        Ok(LayerData(LayerRepr::Host(HostLayer::given(
            grid,
            GpLayer {
                mean: mean.to_vec(),
                variance: variance.to_vec(),
                radius: None,
                mean_neighbours: 0.0,
                bounds: None,
            },
        ))))
    }

    fn read_layer<'a>(&self, layer: &'a LayerData) -> Result<Cow<'a, GpLayer>> {
        host_layer(layer).map(Cow::Borrowed)
    }

    fn upload_costs(&self, costs: &CostMap) -> Result<CostsData> {
        Ok(CostsData::host(costs.clone()))
    }

    fn read_costs(&self, costs: &CostsData) -> Result<CostMap> {
        let (map, _) = host_costs(costs)?;
        check_cost_copy(map.spec(), "a copy of")?;
        Ok(map.clone())
    }

    fn fuse(
        &self,
        geometric: &CostsData,
        geometric_weight: f64,
        layers: &[(&LayerData, f64)],
        risk: f64,
    ) -> Result<CostsData> {
        // The geometric layer, fused over the whole grid in place (with the margins).
        let (geo, _) = host_costs(geometric)?;
        let spec = *geo.spec();
        check_cost_copy(&spec, "fusing")?;
        let mut fused = CostsData::host(geo.clone());
        let inputs = FuseInputs {
            geometric,
            geometric_weight,
            layers,
            risk,
        };
        self.refuse_windows(&mut fused, inputs, &[[0, spec.height(), 0, spec.width()]])?;
        Ok(fused)
    }

    fn route(
        &self,
        costs: &CostsData,
        params: PlanParams,
        start: Cell,
        goal: Cell,
    ) -> Result<Route> {
        let (map, cache) = host_costs(costs)?;
        with_planner(map, cache, params, |p| p.replan(start, goal))
    }

    fn field(&self, costs: &CostsData, params: PlanParams, start: Cell) -> Result<Vec<f64>> {
        let (map, cache) = host_costs(costs)?;
        with_planner(map, cache, params, |p| Ok(p.field(start)?.cost))
    }

    fn extend_layer(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        ext: &Extension,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        match &mut layer.0 {
            LayerRepr::Host(l) => l.try_extend(model, ext, grid),
            #[cfg(feature = "gpu")]
            LayerRepr::Device(_) | LayerRepr::Mirrored { .. } => Ok(None),
        }
    }

    fn predict_mean(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: Option<&[f64]>,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        match &mut layer.0 {
            LayerRepr::Host(l) => Ok(Some(l.advance_mean(model, grid, retired, allowance)?)),
            #[cfg(feature = "gpu")]
            LayerRepr::Device(_) | LayerRepr::Mirrored { .. } => Ok(None),
        }
    }

    fn predict_both(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: &[f64],
        risk: f64,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        match &mut layer.0 {
            LayerRepr::Host(l) => l.advance_both(model, grid, retired, allowance, risk),
            #[cfg(feature = "gpu")]
            LayerRepr::Device(_) | LayerRepr::Mirrored { .. } => Ok(None),
        }
    }

    fn fuse_margins<'a>(&self, fused: &'a CostsData) -> Option<&'a [f64]> {
        match &fused.0 {
            CostsRepr::Host(_, _, margins) if !margins.is_empty() => Some(margins),
            _ => None,
        }
    }

    fn advance_layer(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        at: f64,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        match &mut layer.0 {
            LayerRepr::Host(l) => Ok(Some(l.advance_markov(model, at, grid))),
            #[cfg(feature = "gpu")]
            LayerRepr::Device(_) | LayerRepr::Mirrored { .. } => Ok(None),
        }
    }

    fn refuse_windows(
        &self,
        fused: &mut CostsData,
        inputs: FuseInputs<'_>,
        windows: &[[usize; 4]],
    ) -> Result<bool> {
        let (geo, _) = host_costs(inputs.geometric)?;
        let layers: Vec<(&GpLayer, f64)> = inputs
            .layers
            .iter()
            .map(|(l, w)| Ok((host_layer(l)?, *w)))
            .collect::<Result<_>>()?;
        let weights: Vec<f64> = layers.iter().map(|l| l.1).collect();
        let total = costmap::fusion_total(inputs.geometric_weight, &weights)?;
        #[cfg_attr(not(feature = "gpu"), allow(irrefutable_let_patterns))]
        let CostsRepr::Host(map, cache, margins) = &mut fused.0 else {
            return Ok(false);
        };
        let spec = *map.spec();
        let (w, h) = (spec.width(), spec.height());
        let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
        if margins.len() != tw * th {
            *margins = vec![0.0; tw * th];
        }
        // Whole tiles, so that each tile's margin is taken over all its cells: per row of
        // tiles, the runs of tile columns that some window covers.
        let mut runs: Vec<Vec<(usize, usize)>> = vec![Vec::new(); th];
        for &[r0, r1, c0, c1] in windows {
            if r0 >= r1 || c0 >= c1 {
                continue;
            }
            let (tx0, tx1) = (c0 / TILE, c1.div_ceil(TILE).min(tw));
            for row in &mut runs[r0 / TILE..r1.div_ceil(TILE).min(th)] {
                row.push((tx0, tx1));
            }
        }
        for row in &mut runs {
            row.sort_unstable();
            let mut merged: Vec<(usize, usize)> = Vec::with_capacity(row.len());
            for &(a, b) in row.iter() {
                match merged.last_mut() {
                    Some(last) if a <= last.1 => last.1 = last.1.max(b),
                    _ => merged.push((a, b)),
                }
            }
            *row = merged;
        }
        // Bands of tile rows in parallel: each fuses its cells, listing those whose cost
        // changed, and takes each tile's least distance from a rounding edge.
        let results: Vec<BandFuse> = map
            .rows_mut(0..h)
            .par_chunks_mut(TILE)
            .zip(runs.par_iter())
            .enumerate()
            .filter(|(_, (_, runs))| !runs.is_empty())
            .map(|(ty, (band, runs))| {
                let mut changed = Vec::new();
                let mut least = Vec::new();
                // Σ wₖ·Lₖ of a run's cells in a row, layer after layer (the order of the
                // whole fusion's sum, so the same bits).
                let mut acc: Vec<f64> = Vec::new();
                for &(tx0, tx1) in runs {
                    let (c0, c1) = (tx0 * TILE, (tx1 * TILE).min(w));
                    let mut tiles = vec![f64::INFINITY; tx1 - tx0];
                    for (rr, row) in band.iter_mut().enumerate() {
                        let base = (ty * TILE + rr) * w;
                        let cells = base + c0..base + c1;
                        acc.clear();
                        acc.resize(c1 - c0, 0.0);
                        for (l, wk) in &layers {
                            let mean = &l.mean[cells.clone()];
                            if inputs.risk == 0.0 {
                                // The mean alone: the variance is not read.
                                for (a, &m) in acc.iter_mut().zip(mean) {
                                    *a += wk * m.clamp(0.0, 1.0);
                                }
                            } else {
                                let var = &l.variance[cells.clone()];
                                for ((a, &m), &v) in acc.iter_mut().zip(mean).zip(var) {
                                    *a += wk * costmap::gp_value(m, v, inputs.risk);
                                }
                            }
                        }
                        let geo_row = &geo.data()[cells.clone()];
                        let out = &mut row[c0..c1];
                        for (k, ((out, geo_row), acc)) in out
                            .chunks_mut(TILE)
                            .zip(geo_row.chunks(TILE))
                            .zip(acc.chunks(TILE))
                            .enumerate()
                        {
                            let m = &mut tiles[k];
                            for (j, ((o, &g), &sum)) in
                                out.iter_mut().zip(geo_row).zip(acc).enumerate()
                            {
                                let Some(x) =
                                    costmap::fuse_value(g, inputs.geometric_weight, total, sum)
                                else {
                                    continue;
                                };
                                let (v, margin) = costmap::round_with_margin(x);
                                *m = m.min(margin);
                                if *o != v {
                                    *o = v;
                                    changed.push((cells.start + k * TILE + j) as u32);
                                }
                            }
                        }
                    }
                    least.extend(
                        tiles
                            .into_iter()
                            .enumerate()
                            .map(|(k, m)| (ty * tw + tx0 + k, m)),
                    );
                }
                (changed, least)
            })
            .collect();
        let mut changed = Vec::new();
        for (c, least) in results {
            changed.extend(c);
            for (t, m) in least {
                margins[t] = m;
            }
        }
        if !changed.is_empty() {
            // Only the cells whose cost changed enter the planner (and its search's repair).
            let slot = cache
                .get_mut()
                .map_err(|_| Error::Numerical("a planner cache was poisoned".into()))?;
            if let Some((params, planner)) = slot {
                planner.update_cells(map, *params, &changed);
            }
        }
        Ok(true)
    }
}

#[cfg(feature = "gpu")]
impl Gpu {
    fn device_layer<'a>(&self, layer: &'a LayerData) -> Result<&'a DeviceLayer> {
        match &layer.0 {
            LayerRepr::Device(d) | LayerRepr::Mirrored { device: d, .. } => Ok(d),
            LayerRepr::Host(_) => Err(Error::InvalidArgument(
                "a host layer was handed to the GPU backend".into(),
            )),
        }
    }

    fn device_layer_mut<'a>(&self, layer: &'a mut LayerData) -> Result<&'a mut DeviceLayer> {
        match &mut layer.0 {
            LayerRepr::Device(d) => Ok(d),
            LayerRepr::Host(_) | LayerRepr::Mirrored { .. } => Err(Error::InvalidArgument(
                "a host layer was handed to the GPU backend".into(),
            )),
        }
    }

    /// Why `model`'s layer is to be made on the host (see [`LayerRepr::Mirrored`]), or
    /// `None` where the device predicts it.
    fn host_reason(&self, model: &GpModel) -> Option<String> {
        let n = model.data().len();
        let bytes = (n * n * 4) as u64;
        if model.is_local() {
            Some(
                "a local model: its layer is predicted and grown on the host as the CPU backend \
                 does (the device has no kernel for its selected inverse), the windows it \
                 changes copied to the device"
                    .into(),
            )
        } else if bytes > self.binding_limit() {
            Some(format!(
                "{n} answers need a {bytes}-byte (K + σn²I)⁻¹, more than the device's {}-byte \
                 binding limit: the layer is predicted on the host, the windows it changes \
                 copied to the device",
                self.binding_limit()
            ))
        } else {
            None
        }
    }

    fn device_costs<'a>(&self, costs: &'a CostsData) -> Result<&'a DeviceCosts> {
        match &costs.0 {
            CostsRepr::Device(d) => Ok(d),
            CostsRepr::Host(..) => Err(Error::InvalidArgument(
                "a host cost map was handed to the GPU backend".into(),
            )),
        }
    }
}

#[cfg(feature = "gpu")]
impl Backend for Gpu {
    fn name(&self) -> &'static str {
        "gpu"
    }

    fn device(&self) -> String {
        self.adapter().name.clone()
    }

    fn predict(
        &self,
        model: &GpModel,
        grid: &GridSpec,
        mode: PredictMode,
        progress: Option<&(dyn Fn(u64) + Sync)>,
    ) -> Result<LayerData> {
        if let Some(why) = self.host_reason(model) {
            // Made as the CPU backend makes it, and copied to the device to fuse.
            let host = HostLayer::predict(model, grid, mode_tolerance(mode), progress)?;
            let device = Gpu::upload_layer(self, grid, &host.layer.mean, &host.layer.variance)?;
            return Ok(LayerData(LayerRepr::Mirrored {
                host: Box::new(host),
                device,
                why,
            }));
        }
        Ok(LayerData(LayerRepr::Device(
            self.predict_on_device(model, grid, mode)?,
        )))
    }

    fn upload_layer(&self, grid: &GridSpec, mean: &[f64], variance: &[f64]) -> Result<LayerData> {
        check_layer_size(grid, mean, variance)?;
        Ok(LayerData(LayerRepr::Device(Gpu::upload_layer(
            self, grid, mean, variance,
        )?)))
    }

    fn read_layer<'a>(&self, layer: &'a LayerData) -> Result<Cow<'a, GpLayer>> {
        match &layer.0 {
            LayerRepr::Mirrored { host, .. } => Ok(Cow::Borrowed(&host.layer)),
            _ => Gpu::read_layer(self, self.device_layer(layer)?).map(Cow::Owned),
        }
    }

    fn upload_costs(&self, costs: &CostMap) -> Result<CostsData> {
        Ok(CostsData(CostsRepr::Device(Gpu::upload_costs(
            self, costs,
        )?)))
    }

    fn read_costs(&self, costs: &CostsData) -> Result<CostMap> {
        Gpu::read_costs(self, self.device_costs(costs)?)
    }

    fn grows_local(&self) -> bool {
        true
    }

    /// On the device: the tiles the host's layer would touch are predicted again there. A
    /// mirrored layer is extended on the host and the window copied; a model grown past
    /// what the device holds is predicted again (then mirrored).
    fn extend_layer(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        ext: &Extension,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        if let LayerRepr::Mirrored { host, device, .. } = &mut layer.0 {
            let done = host.try_extend(model, ext, grid)?;
            if let Some(ws) = &done {
                self.write_windows(device, &host.layer, ws)?;
            }
            return Ok(done);
        }
        let fits = self.host_reason(model).is_none();
        let d = self.device_layer_mut(layer)?;
        if d.variance_stale || d.spec != *grid || !fits {
            return Ok(None);
        }
        Ok(Some(self.extend_on_device(d, model, ext)?))
    }

    /// On the device, the mean of the tiles whose drift bound reaches the allowance (the
    /// device fusion's margins; every tile an answer reaches without one); a mirrored
    /// layer's on the host, the windows copied.
    fn predict_mean(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: Option<&[f64]>,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        if let LayerRepr::Mirrored { host, device, .. } = &mut layer.0 {
            let ws = host.advance_mean(model, grid, retired, allowance)?;
            self.write_windows(device, &host.layer, &ws)?;
            return Ok(Some(ws));
        }
        let d = self.device_layer_mut(layer)?;
        if d.spec != *grid {
            return Ok(None);
        }
        Ok(Some(
            self.advance_mean_on_device(d, model, retired, allowance)?,
        ))
    }

    /// On the device, mean and variance of the tiles whose drift bounds reach the
    /// allowance (`advance_both_on_device`); a mirrored layer's on the host, the windows
    /// copied.
    fn predict_both(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        grid: &GridSpec,
        retired: usize,
        allowance: &[f64],
        risk: f64,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        if let LayerRepr::Mirrored { host, device, .. } = &mut layer.0 {
            let Some(ws) = host.advance_both(model, grid, retired, allowance, risk)? else {
                return Ok(None);
            };
            self.write_windows(device, &host.layer, &ws)?;
            return Ok(Some(ws));
        }
        let fits = self.host_reason(model).is_none();
        let d = self.device_layer_mut(layer)?;
        if d.spec != *grid || !fits {
            return Ok(None);
        }
        self.advance_both_on_device(d, model, retired, allowance, risk)
    }

    /// A mirrored layer by the exponential kernel's Markov property on the host (as the
    /// CPU backend), the windows copied; `None` for a layer on the device.
    fn advance_layer(
        &self,
        layer: &mut LayerData,
        model: &GpModel,
        at: f64,
        grid: &GridSpec,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        let LayerRepr::Mirrored { host, device, .. } = &mut layer.0 else {
            return Ok(None);
        };
        let ws = host.advance_markov(model, at, grid);
        self.write_windows(device, &host.layer, &ws)?;
        Ok(Some(ws))
    }

    /// The margins the last device fusion read back (less its f32 slack).
    fn fuse_margins<'a>(&self, fused: &'a CostsData) -> Option<&'a [f64]> {
        match &fused.0 {
            CostsRepr::Device(d) => d
                .margins
                .as_ref()
                .map(|(_, m)| m.as_slice())
                .filter(|m| !m.is_empty()),
            CostsRepr::Host(..) => None,
        }
    }

    /// In place on the device, whole rows of the windows' tiles.
    fn refuse_windows(
        &self,
        fused: &mut CostsData,
        inputs: FuseInputs<'_>,
        windows: &[[usize; 4]],
    ) -> Result<bool> {
        let refs: Vec<(&DeviceLayer, f64)> = inputs
            .layers
            .iter()
            .map(|(l, w)| Ok((self.device_layer(l)?, *w)))
            .collect::<Result<_>>()?;
        let geometric = self.device_costs(inputs.geometric)?;
        let CostsRepr::Device(out) = &mut fused.0 else {
            return Err(Error::InvalidArgument(
                "a host cost map was handed to the GPU backend".into(),
            ));
        };
        self.refuse_rows_on_device(
            out,
            geometric,
            inputs.geometric_weight,
            &refs,
            inputs.risk,
            windows,
        )?;
        Ok(true)
    }

    fn fuse(
        &self,
        geometric: &CostsData,
        geometric_weight: f64,
        layers: &[(&LayerData, f64)],
        risk: f64,
    ) -> Result<CostsData> {
        let refs: Vec<(&DeviceLayer, f64)> = layers
            .iter()
            .map(|(l, w)| Ok((self.device_layer(l)?, *w)))
            .collect::<Result<_>>()?;
        Ok(CostsData(CostsRepr::Device(self.fuse_on_device(
            self.device_costs(geometric)?,
            geometric_weight,
            &refs,
            risk,
        )?)))
    }

    /// On the device; where the grid's field is larger than the device binds
    /// ([`Gpu::fits_field`]) the cost map is read back and planned on the CPU (the route's
    /// [`crate::plan::PlanWork`] then counts nodes expanded).
    fn route(
        &self,
        costs: &CostsData,
        params: PlanParams,
        start: Cell,
        goal: Cell,
    ) -> Result<Route> {
        let dc = self.device_costs(costs)?;
        if !self.fits_field(dc.spec()) {
            let map = Gpu::read_costs(self, dc)?;
            // A search from scratch: the canonical route, as the device's field gives.
            return Planner::new(&map, params)?.replan(start, goal);
        }
        self.plan(dc, params, start, goal)
    }

    fn field(&self, costs: &CostsData, params: PlanParams, start: Cell) -> Result<Vec<f64>> {
        let dc = self.device_costs(costs)?;
        if !self.fits_field(dc.spec()) {
            let map = Gpu::read_costs(self, dc)?;
            return Ok(Planner::new(&map, params)?.field(start)?.cost);
        }
        let field = self.field_on_device(dc, params, start)?;
        self.read_field(&field)
    }
}
