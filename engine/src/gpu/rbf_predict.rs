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
}

impl DeviceLayer {
    pub(crate) fn new(spec: GridSpec, bands: Vec<Band>) -> Self {
        DeviceLayer {
            spec,
            bands,
            radius: None,
            mean_neighbours: 0.0,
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

/// Observations bucketed on a square grid of side `side` metres, for neighbour queries.
struct Buckets {
    x0: f64,
    y0: f64,
    side: f64,
    nx: usize,
    ny: usize,
    start: Vec<usize>,
    items: Vec<usize>,
}

impl Buckets {
    fn new(points: &[[f64; 2]], side: f64) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in points {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        let nx = (((x1 - x0) / side) as usize + 1).min(4096);
        let ny = (((y1 - y0) / side) as usize + 1).min(4096);
        let side = side.max((x1 - x0) / nx as f64).max((y1 - y0) / ny as f64) * (1.0 + 1e-12);
        let key = |p: &[f64; 2]| {
            let bx = (((p[0] - x0) / side) as usize).min(nx - 1);
            let by = (((p[1] - y0) / side) as usize).min(ny - 1);
            by * nx + bx
        };
        let mut count = vec![0usize; nx * ny + 1];
        for p in points {
            count[key(p) + 1] += 1;
        }
        for i in 1..count.len() {
            count[i] += count[i - 1];
        }
        let mut fill = count.clone();
        let mut items = vec![0; points.len()];
        for (i, p) in points.iter().enumerate() {
            let k = key(p);
            items[fill[k]] = i;
            fill[k] += 1;
        }
        Buckets {
            x0,
            y0,
            side,
            nx,
            ny,
            start: count,
            items,
        }
    }

    /// Calls `f` with every observation in a bucket that meets the box.
    fn query(&self, bx: [f64; 4], mut f: impl FnMut(usize)) {
        let clampx =
            |x: f64| (((x - self.x0) / self.side).floor().max(0.0) as usize).min(self.nx - 1);
        let clampy =
            |y: f64| (((y - self.y0) / self.side).floor().max(0.0) as usize).min(self.ny - 1);
        if bx[1] < self.x0 || bx[3] < self.y0 {
            return;
        }
        for by in clampy(bx[2])..=clampy(bx[3]) {
            for bxx in clampx(bx[0])..=clampx(bx[1]) {
                let k = by * self.nx + bxx;
                for &i in &self.items[self.start[k]..self.start[k + 1]] {
                    f(i);
                }
            }
        }
    }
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
        let data = model.data();
        let n = data.len();
        let inv_bytes = (n * n * 4) as u64;
        if inv_bytes > self.binding_limit {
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
        let inverse = model.inverse();
        let inv: Vec<f32> = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| inverse[(i, j)] as f32)
            .collect();
        let obs_buf = self.upload("observations", &obs);
        let inv_buf = self.upload("inverse", &inv);
        let exact = !radius.is_finite();
        let buckets = (!exact).then(|| Buckets::new(data.points(), radius.max(TILE as f64 * res)));
        let tiles_x = w.div_ceil(TILE);
        let rows_per_band = band_rows(self, w, 8, h, TILE);
        let mut bands = Vec::new();
        let mut used_total = 0usize;
        for row0 in (0..h).step_by(rows_per_band) {
            let rows = rows_per_band.min(h - row0);
            let tiles_y = rows.div_ceil(TILE);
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
                    let mut offsets = Vec::with_capacity(tiles_x * tiles_y + 1);
                    let mut lists = Vec::new();
                    offsets.push(0u32);
                    let mut near = Vec::new();
                    for ty in 0..tiles_y {
                        let tile_rows = row0 + ty * TILE..(row0 + (ty + 1) * TILE).min(h);
                        for tx in 0..tiles_x {
                            let tile = TileBox::new(
                                grid,
                                tile_rows.clone(),
                                tx * TILE..((tx + 1) * TILE).min(w),
                            );
                            let ([x0, x1], [y0, y1]) = (tile.x, tile.y);
                            near.clear();
                            b.query([x0 - radius, x1 + radius, y0 - radius, y1 + radius], |i| {
                                if tile.within(data.points()[i], radii[i]) {
                                    near.push(i as u32);
                                }
                            });
                            near.sort_unstable();
                            max_pairs = max_pairs.max(pairs_of(near.len()));
                            lists.extend_from_slice(&near);
                            offsets.push(lists.len() as u32);
                        }
                    }
                    used_total += lists.len();
                    offsets.extend(lists);
                    offsets
                }
            };
            if exact {
                used_total += n * tiles_x * tiles_y;
            }
            let nbr_buf = self.upload("neighbours", &nbr);
            let out = self.storage(
                "rbf_predict output",
                (w * rows * 8) as u64,
                wgpu::BufferUsages::empty(),
            )?;
            if self.poison {
                self.fill(&out, super::POISON);
            }
            let per = self.rbf_pairs_per_dispatch;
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
                };
                let uni = self.uniform("rbf_predict params", &params);
                let bg = self.bind(
                    &self.pipelines.rbf_predict,
                    &[&uni, &obs_buf, &inv_buf, &nbr_buf, &out],
                );
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&self.pipelines.rbf_predict);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(tiles_x as u32, tiles_y as u32, 1);
            }
            bands.push(Band {
                row0,
                rows,
                buffer: out,
            });
            // Submitted band by band, so one band's neighbour lists are freed before the next.
            self.queue.submit([enc.finish()]);
        }
        let tiles = h.div_ceil(TILE) * tiles_x;
        Ok(DeviceLayer {
            spec: *grid,
            bands,
            radius: radius.is_finite().then_some(radius),
            mean_neighbours: used_total as f64 / tiles as f64,
        })
    }

    /// Reads a device layer back as mean and variance in f64.
    pub fn read_layer(&self, layer: &DeviceLayer) -> Result<GpLayer> {
        let w = layer.spec.width();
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
        // 8 u32 then 4 f32: the WGSL struct is 48 bytes.
        assert_eq!(std::mem::size_of::<RbfParams>(), 48);
    }

    #[test]
    fn buckets_find_every_point_in_a_box() {
        let pts: Vec<[f64; 2]> = (0..200)
            .map(|i| [((i * 37) % 101) as f64 * 0.7, ((i * 53) % 89) as f64 * 0.3])
            .collect();
        let b = Buckets::new(&pts, 5.0);
        let bx = [10.0, 30.0, 3.0, 12.0];
        let mut got = Vec::new();
        b.query(bx, |i| got.push(i));
        for (i, p) in pts.iter().enumerate() {
            if p[0] >= bx[0] && p[0] <= bx[1] && p[1] >= bx[2] && p[1] <= bx[3] {
                assert!(got.contains(&i), "point {i} {p:?} missed");
            }
        }
    }
}
