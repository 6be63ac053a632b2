//! `rbf_predict` on the device: the GP layer's mean and variance at every cell.
//!
//! The model is fitted on the host (faer); its α and `(K + diag)⁻¹` go to the device in
//! f32, each observation with its time weight `wᵢ = kt(T − tᵢ)` at the prediction time.
//! In the compact mode the host lists, per 16×16 tile, the observations within their own
//! radius of [`GpModel::answer_radii`] (a bucket grid keeps that linear in the tiles and
//! their neighbours), exactly the CPU path's rule; the kernel stages each tile's
//! neighbours through workgroup memory. The grid is processed in bands of rows, each
//! band's output its own buffer within the device's binding limit.

use super::{Gpu, band_rows};
use crate::gp::local::AnswerGrid;
use crate::gp::{GpLayer, GpModel, PredictMode, TileBox};
use crate::{Error, GridSpec, Result};

/// The kernel's tile side, cells (`T` in `shaders/rbf_predict.wgsl`).
pub const TILE: usize = 16;
/// Observations per chunk (`C` in `shaders/rbf_predict.wgsl`).
const CHUNK: usize = 32;

/// Keep in sync with `shaders/rbf_predict.wgsl` `Params`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct RbfParams {
    width: u32,
    rows: u32,
    row0: u32,
    tiles_x: u32,
    n: u32,
    exact: u32,
    pair0: u32,
    pair1: u32,
    res: f32,
    sf2: f32,
    inv_two_l2: f32,
    prior_mean: f32,
    listed: u32,
    mean_only: u32,
    pad: [u32; 2],
}

/// One band of a layer on the device: grid rows `row0..row0 + rows`, (μ, σ²) per cell.
#[derive(Debug)]
pub(crate) struct Band {
    pub(crate) row0: usize,
    pub(crate) rows: usize,
    pub(crate) buffer: super::Pooled,
}

/// A GP layer resident on the device, band by band.
#[derive(Debug)]
pub struct DeviceLayer {
    pub(crate) spec: GridSpec,
    pub(crate) bands: Vec<Band>,
    radius: Option<f64>,
    pub(crate) mean_neighbours: f64,
    /// How it was predicted (its tolerance τ is what the updates keep it within).
    pub(crate) mode: PredictMode,
    /// Per 32×32 tile (as [`crate::gp::HostLayer`]'s): the μ and σ² bounds its extensions
    /// spent, and whether any answer reached it.
    pub(crate) spent: Vec<[f64; 2]>,
    pub(crate) support: Vec<bool>,
    /// Whether the variance is behind the mean (after a new time re-predicted the mean
    /// alone).
    pub(crate) variance_stale: bool,
    /// A local model's bounds (its layer predicted on the host and uploaded).
    pub(crate) bounds: Option<[f64; 2]>,
    /// The mean's drift bound since each 32×32 tile was predicted (as the host's).
    pub(crate) mean_drift: crate::gp::MeanDrift,
    /// The variance's, where a cost map reads it ([`Gpu::advance_both_on_device`]).
    pub(crate) var_drift: crate::gp::VarDrift,
}

/// How far a device prediction's mean may be from the exact posterior's (f32 sums of the
/// answers' terms; the bound the GPU tests hold the device to against the CPU reference).
pub(crate) const DEVICE_MEAN_ERROR: f64 = 1e-4;

/// How far a device prediction's variance may be from the exact posterior's (f32 sums of
/// the chunk pairs' terms; the bound the GPU tests hold it to, as the mean's).
pub(crate) const DEVICE_VARIANCE_ERROR: f64 = 1e-4;

impl DeviceLayer {
    /// A layer given as it is (uploaded), kept exactly.
    pub(crate) fn new(spec: GridSpec, bands: Vec<Band>) -> Self {
        let tiles =
            spec.height().div_ceil(crate::gp::TILE) * spec.width().div_ceil(crate::gp::TILE);
        DeviceLayer {
            spec,
            bands,
            radius: None,
            mean_neighbours: 0.0,
            mode: PredictMode::Exact,
            spent: vec![[0.0; 2]; tiles],
            support: vec![true; tiles],
            variance_stale: false,
            bounds: None,
            mean_drift: crate::gp::MeanDrift::new(None, tiles),
            var_drift: crate::gp::VarDrift::new(tiles),
        }
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// How many bands the layer was split into (1 when it fits one binding).
    pub fn bands(&self) -> usize {
        self.bands.len()
    }
}

/// The tiles (16×16, row-major over the grid) a prediction into an existing layer computes,
/// and whether the mean alone.
struct Subset<'a> {
    tiles: &'a [bool],
    mean_only: bool,
}

/// Per 32×32 tile (`gp::TILE`): whether some answer of `model` reaches it within its
/// radius of `radii`.
fn reached(model: &GpModel, grid: &GridSpec, radii: &[f64]) -> Vec<bool> {
    crate::gp::tile_lists(grid, model.data().points(), radii, None)
        .iter()
        .map(|l| !l.is_empty())
        .collect()
}

/// The 16×16 tiles (this kernel's, row-major) inside the marked 32×32 ones.
fn device_tiles(grid: &GridSpec, marked: &[bool]) -> Vec<bool> {
    let big = crate::gp::TILE;
    let (tw, th) = (grid.width().div_ceil(TILE), grid.height().div_ceil(TILE));
    let btw = grid.width().div_ceil(big);
    (0..tw * th)
        .map(|t| {
            let (ty, tx) = (t / tw, t % tw);
            marked[(ty * TILE / big) * btw + tx * TILE / big]
        })
        .collect()
}

impl Gpu {
    /// Predicts `model` on `grid` and leaves the layer on the device.
    pub fn predict_on_device(
        &self,
        model: &GpModel,
        grid: &GridSpec,
        mode: PredictMode,
    ) -> Result<DeviceLayer> {
        let (radii, radius) = model.mode_radii(mode)?;
        let mut bands = Vec::new();
        let used = self.predict_into(model, grid, &radii, radius, &mut bands, None)?;
        let tiles = grid.height().div_ceil(TILE) * grid.width().div_ceil(TILE);
        let support = reached(model, grid, &radii);
        let tiles32 = support.len();
        Ok(DeviceLayer {
            spec: *grid,
            bands,
            radius: radius.is_finite().then_some(radius),
            mean_neighbours: used as f64 / tiles as f64,
            mode,
            spent: vec![[0.0; 2]; support.len()],
            support,
            variance_stale: false,
            bounds: None,
            mean_drift: crate::gp::MeanDrift::new(Some(model), tiles32),
            var_drift: crate::gp::VarDrift::new(tiles32),
        })
    }

    /// Applies `model`'s extension `ext` to `layer` on the device: the 32×32 tiles that
    /// the host's layer would update or predict again (`gp::plan_extension`, the same
    /// budgets) are predicted again, mean and variance; the windows changed.
    pub(crate) fn extend_on_device(
        &self,
        layer: &mut DeviceLayer,
        model: &GpModel,
        ext: &crate::gp::Extension,
    ) -> Result<Vec<[usize; 4]>> {
        let grid = layer.spec;
        let plan = crate::gp::plan_extension(
            model,
            ext,
            &grid,
            crate::gp::mode_tolerance(layer.mode),
            &mut layer.spent,
            &mut layer.support,
            false,
        );
        if !plan.windows.is_empty() {
            self.repredict_tiles(layer, model, &plan.changed(), false)?;
        }
        // The mean follows the extended model (within the budgets charged); the variance's
        // account is of a model before.
        layer.mean_drift.follow_extension(model, &plan.answers);
        layer.var_drift.forget();
        Ok(plan.windows)
    }

    /// Brings `layer`'s mean to `model` (the model it followed less its `retired` oldest
    /// answers, then new ones, at a new time) on the device, the variance left stale: with
    /// `allowance` (per 32×32 tile, how far the mean may move before a fused cost could
    /// change: the device fusion's margins) the tiles an answer reaches, now or before,
    /// whose drift bound (`gp::MeanDrift`, as the host's) plus the budgets, τ and the two
    /// device predictions' [`DEVICE_MEAN_ERROR`] reaches it; without, every such tile.
    /// Returns the windows of the tiles predicted again.
    pub(crate) fn advance_mean_on_device(
        &self,
        layer: &mut DeviceLayer,
        model: &GpModel,
        retired: usize,
        allowance: Option<&[f64]>,
    ) -> Result<Vec<[usize; 4]>> {
        let grid = layer.spec;
        let (radii, _) = model.mode_radii(layer.mode)?;
        let tiles = layer.spent.len();
        let bound = layer.mean_drift.bound(model, &grid, retired, allowance);
        // Each prediction, the tile's and a new one, within τ and the device's f32 error.
        let error = crate::gp::mode_tolerance(layer.mode) + DEVICE_MEAN_ERROR;
        let now = reached(model, &grid, &radii);
        let marked: Vec<bool> = (0..tiles)
            .map(|t| {
                if !(now[t] || layer.support[t]) {
                    // No answer reaches it, then or now: the prior, exactly.
                    return false;
                }
                match bound {
                    Some((a, _)) => layer.mean_drift.error(t, layer.spent[t][0], error) >= a[t],
                    None => true,
                }
            })
            .collect();
        self.repredict_tiles(layer, model, &marked, true)?;
        // The tiles predicted again start their budgets and drift afresh, as the host's do.
        for t in (0..tiles).filter(|&t| marked[t]) {
            layer.spent[t] = [0.0; 2];
            layer.mean_drift.reset(t);
        }
        for (s, n) in layer.support.iter_mut().zip(&now) {
            *s = *s || *n;
        }
        layer.variance_stale = true;
        layer.var_drift.forget();
        Ok(crate::gp::tile_windows(&marked, &grid))
    }

    /// [`Gpu::advance_mean_on_device`] for a cost map that reads the variance too (κ =
    /// `risk` ≠ 0): mean and variance predicted again on the device in the tiles an answer
    /// reaches, now or before, where either's drift could move a fused value by the
    /// allowance (the device fusion's margins; the bound of the host's
    /// [`crate::gp::VarDrift::marks`], each prediction's errors τ plus
    /// [`DEVICE_MEAN_ERROR`] and [`DEVICE_VARIANCE_ERROR`]), each such tile's least
    /// variance taken on the device (`tile_least`). Returns the windows of the tiles
    /// predicted again; `None` where it cannot (a stale variance, a local model): the
    /// caller predicts the layer again.
    pub(crate) fn advance_both_on_device(
        &self,
        layer: &mut DeviceLayer,
        model: &GpModel,
        retired: usize,
        allowance: &[f64],
        risk: f64,
    ) -> Result<Option<Vec<[usize; 4]>>> {
        if layer.variance_stale || model.is_local() || layer.bounds.is_some() {
            return Ok(None);
        }
        let grid = layer.spec;
        let tau = crate::gp::mode_tolerance(layer.mode);
        let error = crate::gp::PredictionError {
            mean: tau + DEVICE_MEAN_ERROR,
            tau,
            variance: DEVICE_VARIANCE_ERROR,
        };
        let Some((mut marked, account)) = layer.var_drift.marks(
            &mut layer.mean_drift,
            model,
            &grid,
            retired,
            allowance,
            risk,
            &layer.spent,
            &layer.support,
            error,
        ) else {
            return Ok(None);
        };
        let (radii, _) = model.mode_radii(layer.mode)?;
        let now = reached(model, &grid, &radii);
        for (t, m) in marked.iter_mut().enumerate() {
            // No answer reaches it, then or now: the prior, exactly.
            *m = *m && (now[t] || layer.support[t]);
        }
        self.repredict_tiles(layer, model, &marked, false)?;
        for (t, least) in self.tile_least(layer, &marked)? {
            layer.var_drift.predicted(t, least);
            layer.mean_drift.reset(t);
            layer.spent[t] = [0.0; 2];
        }
        for (s, n) in layer.support.iter_mut().zip(&now) {
            *s = *s || *n;
        }
        layer.var_drift.follow(account);
        Ok(Some(crate::gp::tile_windows(&marked, &grid)))
    }

    /// Per marked 32×32 tile of `layer`, its least variance on the device: the
    /// `tile_least` kernel over each band the tile overlaps (each band's entries at their
    /// own offset of one output, read back once), the least of those.
    fn tile_least(&self, layer: &DeviceLayer, marked: &[bool]) -> Result<Vec<(usize, f64)>> {
        let big = crate::gp::TILE;
        let w = layer.spec.width();
        let btw = w.div_ceil(big);
        // Per band, the marked tiles it overlaps.
        let lists: Vec<Vec<u32>> = layer
            .bands
            .iter()
            .map(|band| {
                (band.row0 / big * btw..(band.row0 + band.rows).div_ceil(big) * btw)
                    .filter(|&t| marked.get(t).copied().unwrap_or(false))
                    .map(|t| t as u32)
                    .collect()
            })
            .collect();
        let total: usize = lists.iter().map(Vec::len).sum();
        if total == 0 {
            return Ok(Vec::new());
        }
        let out = self.storage(
            "tile_least output",
            (total * 4) as u64,
            wgpu::BufferUsages::empty(),
        )?;
        let mut enc = self.device.create_command_encoder(&Default::default());
        let mut base = 0;
        for (band, list) in layer.bands.iter().zip(&lists) {
            if list.is_empty() {
                continue;
            }
            let params = RbfParams {
                width: w as u32,
                rows: band.rows as u32,
                row0: band.row0 as u32,
                tiles_x: btw as u32,
                n: list.len() as u32,
                pair0: base as u32,
                ..bytemuck::Zeroable::zeroed()
            };
            let uni = self.uniform("tile_least params", &params);
            let list_buf = self.upload("tile_least tiles", list);
            let bg = self.bind_at(
                &self.pipelines.tile_least,
                &[(0, &uni), (4, &band.buffer), (5, &list_buf), (6, &out)],
            );
            let x = list.len().min(65_535);
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipelines.tile_least);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(x as u32, list.len().div_ceil(x) as u32, 1);
            drop(pass);
            base += list.len();
        }
        self.queue.submit([enc.finish()]);
        let values: Vec<f32> = self.read(&out, 0, (total * 4) as u64)?;
        let mut least = vec![f64::INFINITY; marked.len()];
        for (t, v) in lists.iter().flatten().zip(values) {
            let t = *t as usize;
            least[t] = least[t].min(f64::from(v));
        }
        Ok((0..marked.len())
            .filter(|&t| marked[t])
            .map(|t| (t, least[t].max(0.0)))
            .collect())
    }

    /// Predicts `model` again, in `layer`'s mode, in the marked 32×32 tiles of `layer`
    /// (the mean alone, or mean and variance), in place: those tiles as
    /// [`Gpu::predict_on_device`] computes them.
    fn repredict_tiles(
        &self,
        layer: &mut DeviceLayer,
        model: &GpModel,
        marked: &[bool],
        mean_only: bool,
    ) -> Result<()> {
        let (radii, radius) = model.mode_radii(layer.mode)?;
        let grid = layer.spec;
        let tiles = device_tiles(&grid, marked);
        let subset = Subset {
            tiles: &tiles,
            mean_only,
        };
        self.predict_into(model, &grid, &radii, radius, &mut layer.bands, Some(subset))?;
        Ok(())
    }

    /// The prediction: new bands where `bands` is empty, else into them, all tiles or those
    /// of `subset`. Returns the neighbours entered, summed over the tiles computed.
    fn predict_into(
        &self,
        model: &GpModel,
        grid: &GridSpec,
        radii: &[f64],
        radius: f64,
        bands: &mut Vec<Band>,
        subset: Option<Subset<'_>>,
    ) -> Result<usize> {
        let data = model.data();
        let n = data.len();
        let mean_only = subset.as_ref().is_some_and(|s| s.mean_only);
        let inv_bytes = (n * n * 4) as u64;
        if inv_bytes > self.binding_limit && !mean_only {
            return Err(Error::Gpu(format!(
                "{n} observations need a {inv_bytes}-byte (K + σn²I)⁻¹ on the device, more than its {}-byte binding limit; \
                 the CPU backend has no such limit",
                self.binding_limit
            )));
        }
        let hyper = model.hyper();
        let (w, h) = (grid.width(), grid.height());
        let res = grid.resolution();
        // Coordinates relative to the centre of cell (0, 0), y growing with the row.
        let (cx0, cy0) = (grid.col_x(0), grid.row_y(0));
        let obs: Vec<[f32; 4]> = data
            .points()
            .iter()
            .zip(model.alpha())
            .zip(model.time_weights())
            .map(|((p, a), w)| {
                [
                    (p[0] - cx0) as f32,
                    (cy0 - p[1]) as f32,
                    *a as f32,
                    *w as f32,
                ]
            })
            .collect();
        let obs_buf = self.upload("observations", &obs);
        let inv_buf = if mean_only {
            self.upload("no inverse", &[0.0f32])
        } else {
            let inverse = model.inverse();
            let inv: Vec<f32> = (0..n)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .map(|(i, j)| inverse[(i, j)] as f32)
                .collect();
            self.upload("inverse", &inv)
        };
        let exact = !radius.is_finite();
        let buckets =
            (!exact).then(|| AnswerGrid::new(data.points(), radius.max(TILE as f64 * res)));
        let tiles_x = w.div_ceil(TILE);
        let fresh = bands.is_empty();
        let layout: Vec<(usize, usize)> = if fresh {
            let rows_per_band = band_rows(self, w, 8, h, TILE);
            (0..h)
                .step_by(rows_per_band)
                .map(|row0| (row0, rows_per_band.min(h - row0)))
                .collect()
        } else {
            bands.iter().map(|b| (b.row0, b.rows)).collect()
        };
        let placeholder = self.upload("all tiles", &[0u32]);
        let mut used_total = 0usize;
        for (band_index, &(row0, rows)) in layout.iter().enumerate() {
            let tiles_y = rows.div_ceil(TILE);
            // The band's tiles to compute (row-major within the band): all, or the subset's.
            let list: Option<Vec<u32>> = subset.as_ref().map(|s| {
                (0..tiles_y * tiles_x)
                    .filter(|&t| s.tiles[(row0 / TILE + t / tiles_x) * tiles_x + t % tiles_x])
                    .map(|t| t as u32)
                    .collect()
            });
            if list.as_ref().is_some_and(Vec::is_empty) {
                continue;
            }
            let computed = list.as_ref().map_or(tiles_x * tiles_y, Vec::len);
            // The most chunk pairs any tile of the band has (a tile of c observations has
            // ⌈c/32⌉·(⌈c/32⌉ + 1)/2), to split them over dispatches.
            let pairs_of = |c: usize| {
                let k = c.div_ceil(CHUNK);
                k * (k + 1) / 2
            };
            let mut max_pairs = if exact { pairs_of(n) } else { 0 };
            let nbr: Vec<u32> = match &buckets {
                None => vec![0],
                Some(b) => {
                    let mut offsets = Vec::with_capacity(computed + 1);
                    let mut lists = Vec::new();
                    offsets.push(0u32);
                    let mut near = Vec::new();
                    let all: Vec<u32>;
                    let tiles: &[u32] = match &list {
                        Some(l) => l,
                        None => {
                            all = (0..(tiles_x * tiles_y) as u32).collect();
                            &all
                        }
                    };
                    for &t in tiles {
                        let (ty, tx) = (t as usize / tiles_x, t as usize % tiles_x);
                        let tile = TileBox::new(
                            grid,
                            row0 + ty * TILE..(row0 + (ty + 1) * TILE).min(h),
                            tx * TILE..((tx + 1) * TILE).min(w),
                        );
                        let ([x0, x1], [y0, y1]) = (tile.x, tile.y);
                        near.clear();
                        b.candidates([x0 - radius, x1 + radius, y0 - radius, y1 + radius], |i| {
                            if tile.within(data.points()[i], radii[i]) {
                                near.push(i as u32);
                            }
                        });
                        near.sort_unstable();
                        max_pairs = max_pairs.max(pairs_of(near.len()));
                        lists.extend_from_slice(&near);
                        offsets.push(lists.len() as u32);
                    }
                    used_total += lists.len();
                    offsets.extend(lists);
                    offsets
                }
            };
            if exact {
                used_total += n * computed;
            }
            let nbr_buf = self.upload("neighbours", &nbr);
            let list_buf = list.as_ref().map(|l| self.upload("tiles", l));
            if fresh {
                let out = self.storage(
                    "rbf_predict output",
                    (w * rows * 8) as u64,
                    wgpu::BufferUsages::empty(),
                )?;
                if self.poison {
                    self.fill(&out, super::POISON);
                }
                bands.push(Band {
                    row0,
                    rows,
                    buffer: out,
                });
            }
            let out = &bands[band_index].buffer;
            // The mean alone is one pass over the chunks; the pairs may be split.
            let per = if mean_only {
                usize::MAX / 2
            } else {
                self.rbf_pairs_per_dispatch
            };
            let (gx, gy) = match &list {
                Some(l) => {
                    let x = l.len().min(65_535);
                    (x as u32, l.len().div_ceil(x) as u32)
                }
                None => (tiles_x as u32, tiles_y as u32),
            };
            let mut enc = self.device.create_command_encoder(&Default::default());
            for pair0 in (0..max_pairs.max(1)).step_by(per) {
                let params = RbfParams {
                    width: w as u32,
                    rows: rows as u32,
                    row0: row0 as u32,
                    tiles_x: tiles_x as u32,
                    n: n as u32,
                    exact: exact as u32,
                    pair0: pair0 as u32,
                    pair1: (pair0 + per).min(u32::MAX as usize) as u32,
                    res: res as f32,
                    sf2: hyper.signal_var as f32,
                    inv_two_l2: (0.5 / (hyper.length_scale * hyper.length_scale)) as f32,
                    prior_mean: hyper.prior_mean as f32,
                    listed: list.is_some() as u32,
                    mean_only: mean_only as u32,
                    pad: [0; 2],
                };
                let uni = self.uniform("rbf_predict params", &params);
                let bg = self.bind(
                    &self.pipelines.rbf_predict,
                    &[
                        &uni,
                        &obs_buf,
                        &inv_buf,
                        &nbr_buf,
                        out,
                        list_buf.as_deref().unwrap_or(&placeholder),
                    ],
                );
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&self.pipelines.rbf_predict);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
                if mean_only {
                    break;
                }
            }
            // Submitted band by band, so one band's neighbour lists are freed before the next.
            self.queue.submit([enc.finish()]);
        }
        Ok(used_total)
    }

    /// Reads a device layer back as mean and variance in f64.
    pub fn read_layer(&self, layer: &DeviceLayer) -> Result<GpLayer> {
        let w = layer.spec.width();
        let band_cells = layer.bands.iter().map(|b| w * b.rows).max().unwrap_or(0);
        crate::memory::check(
            format!(
                "reading a {} layer back from the device (mean and variance in f64, and a band's staging)",
                crate::memory::dims(&layer.spec)
            ),
            layer.spec.cells() as u128 * 16 + band_cells as u128 * 16,
        )?;
        let mut mean = Vec::with_capacity(layer.spec.cells());
        let mut variance = Vec::with_capacity(layer.spec.cells());
        for b in &layer.bands {
            let v: Vec<[f32; 2]> = self.read(&b.buffer, 0, (w * b.rows * 8) as u64)?;
            mean.extend(v.iter().map(|x| x[0] as f64));
            variance.extend(v.iter().map(|x| x[1] as f64));
        }
        Ok(GpLayer {
            mean,
            variance,
            radius: layer.radius,
            mean_neighbours: layer.mean_neighbours,
            bounds: layer.bounds,
        })
    }

    /// Predicts `model` on `grid` and reads the layer back.
    pub fn predict(&self, model: &GpModel, grid: &GridSpec, mode: PredictMode) -> Result<GpLayer> {
        let layer = self.predict_on_device(model, grid, mode)?;
        self.read_layer(&layer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader_layout() {
        // 8 u32, 4 f32, then 4 u32: the WGSL struct is 64 bytes.
        assert_eq!(std::mem::size_of::<RbfParams>(), 64);
    }

    #[test]
    fn the_answer_grid_finds_every_point_in_a_box() {
        let pts: Vec<[f64; 2]> = (0..200)
            .map(|i| [((i * 37) % 101) as f64 * 0.7, ((i * 53) % 89) as f64 * 0.3])
            .collect();
        let b = AnswerGrid::new(&pts, 5.0);
        let bx = [10.0, 30.0, 3.0, 12.0];
        let mut got = Vec::new();
        b.candidates(bx, |i| got.push(i));
        for (i, p) in pts.iter().enumerate() {
            if p[0] >= bx[0] && p[0] <= bx[1] && p[1] >= bx[2] && p[1] <= bx[3] {
                assert!(got.contains(&i), "point {i} {p:?} missed");
            }
        }
    }
}
