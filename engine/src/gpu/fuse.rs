//! `fuse` on the device: the geometric cost map and any number of layers, with weights,
//! into the u8 cost map. The cost maps live on the device packed four cells to a word; the
//! layers (μ, σ²) and the f32 accumulator go band by band, like the layers `rbf_predict`
//! leaves there, so a prediction is fused without coming back to the host.

use super::rbf_predict::{Band, DeviceLayer, TILE};
use super::{Gpu, band_rows};
use crate::costmap::{CostMap, FusionLayer, fusion_total};
use crate::gp::GpLayer;
use crate::{Error, GridSpec, Result};

/// Keep in sync with `shaders/fuse.wgsl` `Params`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct FuseParams {
    cells: u32,
    word0: u32,
    mode: u32,
    cell0: u32,
    weight: f32,
    risk: f32,
    total: f32,
    pad1: f32,
    width: u32,
    tiles_w: u32,
    pad2: u32,
    pad3: u32,
}

/// The tiles of a fusion's margins: the host's 32×32 (`shaders/fuse.wgsl` has it too).
const MARGIN_TILE: usize = crate::gp::TILE;

/// What a device fusion's margins give up for f32 (cost units): the fused value is
/// accumulated, divided and rounded in f32 (each within a few ulps of 252, ~1e-5), so a
/// margin is trusted only beyond this.
pub(crate) const FUSE_SLACK: f64 = 1e-3;

/// A u8 cost map on the device, four cells to a u32 word, row-major.
#[derive(Debug)]
pub struct DeviceCosts {
    pub(crate) spec: GridSpec,
    pub(crate) buffer: super::Pooled,
    /// For a fused map: per 32×32 tile (row-major) its least distance of a cell's fused
    /// value from a rounding edge less [`FUSE_SLACK`] (cost units, 0 at least; infinite
    /// for a tile of obstacles alone), on the device and as read back.
    pub(crate) margins: Option<(super::Pooled, Vec<f64>)>,
}

impl DeviceCosts {
    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }
}

/// Workgroups for `words` invocations of 256, as (x, y) under the per-dimension limit.
pub(crate) fn groups(invocations: usize) -> (u32, u32) {
    let g = invocations.div_ceil(256).max(1);
    let x = g.min(32768);
    (x as u32, g.div_ceil(x) as u32)
}

impl Gpu {
    /// Uploads a cost map.
    pub fn upload_costs(&self, costs: &CostMap) -> Result<DeviceCosts> {
        let mut words = vec![0u32; costs.data().len().div_ceil(4)];
        for (i, c) in costs.data().iter().enumerate() {
            words[i / 4] |= (*c as u32) << (8 * (i % 4));
        }
        if words.len() as u64 * 4 > self.binding_limit {
            return Err(Error::Gpu(format!(
                "a {}×{} cost map is larger than the device's {}-byte binding limit",
                costs.spec().width(),
                costs.spec().height(),
                self.binding_limit
            )));
        }
        Ok(DeviceCosts {
            spec: *costs.spec(),
            buffer: self.upload("costs", &words),
            margins: None,
        })
    }

    /// Reads a cost map back.
    pub fn read_costs(&self, costs: &DeviceCosts) -> Result<CostMap> {
        let cells = costs.spec.cells();
        crate::memory::check(
            format!(
                "reading a {} cost map back from the device (its staging and its copy)",
                crate::memory::dims(&costs.spec)
            ),
            cells as u128 * 3,
        )?;
        let words: Vec<u32> = self.read(&costs.buffer, 0, (cells.div_ceil(4) * 4) as u64)?;
        let data = (0..cells)
            .map(|i| (words[i / 4] >> (8 * (i % 4))) as u8)
            .collect();
        CostMap::new(costs.spec, data)
    }

    /// Uploads a layer's mean and variance, in the bands `rbf_predict` would use.
    pub fn upload_layer(
        &self,
        spec: &GridSpec,
        mean: &[f64],
        variance: &[f64],
    ) -> Result<DeviceLayer> {
        let (w, h) = (spec.width(), spec.height());
        if mean.len() != spec.cells() || variance.len() != spec.cells() {
            return Err(Error::InvalidArgument(format!(
                "a layer has {} means and {} variances, the grid {} cells",
                mean.len(),
                variance.len(),
                spec.cells()
            )));
        }
        let rows_per_band = band_rows(self, w, 8, h, TILE);
        let bands = (0..h)
            .step_by(rows_per_band)
            .map(|row0| {
                let rows = rows_per_band.min(h - row0);
                let cells = row0 * w..(row0 + rows) * w;
                let v: Vec<[f32; 2]> = mean[cells.clone()]
                    .iter()
                    .zip(&variance[cells])
                    .map(|(m, s)| [*m as f32, *s as f32])
                    .collect();
                Band {
                    row0,
                    rows,
                    buffer: self.upload("layer", &v),
                }
            })
            .collect();
        Ok(DeviceLayer::new(*spec, bands))
    }

    /// Copies the cells of `windows` (each `[row0, row1, col0, col1]`, end exclusive) of
    /// `from` into `layer` (a layer of the same grid), as f32 as [`Gpu::upload_layer`].
    pub(crate) fn write_windows(
        &self,
        layer: &mut DeviceLayer,
        from: &GpLayer,
        windows: &[[usize; 4]],
    ) -> Result<()> {
        let w = layer.spec.width();
        if from.mean.len() != layer.spec.cells() || from.variance.len() != layer.spec.cells() {
            return Err(Error::InvalidArgument(format!(
                "a layer of {} cells was copied into a device layer of {}",
                from.mean.len(),
                layer.spec.cells()
            )));
        }
        for &[r0, r1, c0, c1] in windows {
            let (r1, c1) = (r1.min(layer.spec.height()), c1.min(w));
            if r0 >= r1 || c0 >= c1 {
                continue;
            }
            for b in &layer.bands {
                let (lo, hi) = (r0.max(b.row0), r1.min(b.row0 + b.rows));
                // Whole rows go as one block; otherwise a row's span at a time.
                let spans: Vec<(usize, usize)> = if c0 == 0 && c1 == w {
                    (lo < hi).then_some((lo * w, hi * w)).into_iter().collect()
                } else {
                    (lo..hi).map(|r| (r * w + c0, r * w + c1)).collect()
                };
                for (i0, i1) in spans {
                    let v: Vec<[f32; 2]> = from.mean[i0..i1]
                        .iter()
                        .zip(&from.variance[i0..i1])
                        .map(|(m, s)| [*m as f32, *s as f32])
                        .collect();
                    let offset = ((i0 - b.row0 * w) * 8) as u64;
                    self.queue
                        .write_buffer(&b.buffer, offset, bytemuck::cast_slice(&v));
                }
            }
        }
        Ok(())
    }

    /// Fuses on the device: `geometric` with weight `geometric_weight` and each layer
    /// `(layer, weight)` entering as `clamp(μ + risk·σ, 0, 1)`.
    pub fn fuse_on_device(
        &self,
        geometric: &DeviceCosts,
        geometric_weight: f64,
        layers: &[(&DeviceLayer, f64)],
        risk: f64,
    ) -> Result<DeviceCosts> {
        let spec = geometric.spec;
        let out = self.storage(
            "fused costs",
            spec.cells().div_ceil(4) as u64 * 4,
            wgpu::BufferUsages::empty(),
        )?;
        if self.poison {
            self.fill(&out, super::POISON);
        }
        let tiles = spec.width().div_ceil(MARGIN_TILE) * spec.height().div_ceil(MARGIN_TILE);
        let margins = self.storage(
            "fuse margins",
            tiles as u64 * 4,
            wgpu::BufferUsages::empty(),
        )?;
        let mut fused = DeviceCosts {
            spec,
            buffer: out,
            margins: Some((margins, Vec::new())),
        };
        self.fuse_rows(&mut fused, geometric, geometric_weight, layers, risk, None)?;
        Ok(fused)
    }

    /// Fuses `fused` again in place in the rows of `windows` (`[row0, row1, col0, col1]`;
    /// whole rows are fused, every cell the value a whole fusion gives).
    pub(crate) fn refuse_rows_on_device(
        &self,
        fused: &mut DeviceCosts,
        geometric: &DeviceCosts,
        geometric_weight: f64,
        layers: &[(&DeviceLayer, f64)],
        risk: f64,
        windows: &[[usize; 4]],
    ) -> Result<()> {
        // Whole rows of tiles, so that each tile's margin is taken over all its cells.
        let h = fused.spec.height();
        let mut rows: Vec<(usize, usize)> = windows
            .iter()
            .filter(|w| w[0] < w[1] && w[2] < w[3])
            .map(|w| {
                (
                    w[0] / MARGIN_TILE * MARGIN_TILE,
                    w[1].min(h)
                        .div_ceil(MARGIN_TILE)
                        .saturating_mul(MARGIN_TILE)
                        .min(h),
                )
            })
            .collect();
        rows.sort_unstable();
        let mut merged: Vec<(usize, usize)> = Vec::with_capacity(rows.len());
        for (a, b) in rows {
            match merged.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        if geometric.spec != fused.spec {
            return Err(Error::InvalidArgument(
                "a fused cost map is not on the geometric layer's grid".into(),
            ));
        }
        self.fuse_rows(
            fused,
            geometric,
            geometric_weight,
            layers,
            risk,
            Some(&merged),
        )
    }

    /// The fusion into `fused`, band by band: every row, or the row ranges given (sorted,
    /// disjoint, whole rows of tiles), and the margins of the tiles fused, read back.
    fn fuse_rows(
        &self,
        fused: &mut DeviceCosts,
        geometric: &DeviceCosts,
        geometric_weight: f64,
        layers: &[(&DeviceLayer, f64)],
        risk: f64,
        ranges: Option<&[(usize, usize)]>,
    ) -> Result<()> {
        let weights: Vec<f64> = layers.iter().map(|l| l.1).collect();
        let total = fusion_total(geometric_weight, &weights)?;
        let spec = geometric.spec;
        let w = spec.width();
        let rows_per_band = band_rows(self, w, 8, spec.height(), TILE);
        for (l, _) in layers {
            let same = l.spec == spec
                && l.bands
                    .iter()
                    .enumerate()
                    .all(|(i, b)| b.row0 == i * rows_per_band);
            if !same {
                return Err(Error::InvalidArgument(
                    "a layer is not on the cost map's grid (or was banded for another device)"
                        .to_string(),
                ));
            }
        }
        let placeholder = self.upload("no layer", &[0.0f32; 2]);
        let tiles_w = w.div_ceil(MARGIN_TILE);
        let tiles = tiles_w * spec.height().div_ceil(MARGIN_TILE);
        let Some((margins, _)) = &fused.margins else {
            return Err(Error::InvalidArgument(
                "a cost map with no margins was handed to the fusion".into(),
            ));
        };
        // The tiles to fuse start from +∞ (each tile row's words are contiguous).
        let inf = f32::INFINITY.to_bits();
        let tile_rows: Vec<(usize, usize)> = match ranges {
            None => vec![(0, spec.height().div_ceil(MARGIN_TILE))],
            Some(rs) => rs
                .iter()
                .map(|&(a, b)| (a / MARGIN_TILE, b.div_ceil(MARGIN_TILE)))
                .collect(),
        };
        for &(t0, t1) in &tile_rows {
            let words = vec![inf; (t1 - t0) * tiles_w];
            self.queue.write_buffer(
                margins,
                (t0 * tiles_w * 4) as u64,
                bytemuck::cast_slice(&words),
            );
        }
        let out = &fused.buffer;
        let mut enc = self.device.create_command_encoder(&Default::default());
        for row0 in (0..spec.height()).step_by(rows_per_band) {
            let rows = rows_per_band.min(spec.height() - row0);
            let band_end = (row0 + rows) * w;
            // The band's cells to fuse: whole, or the words over each range's rows (a
            // band starts on a word: its first row is a multiple of 16).
            let spans: Vec<(usize, usize)> = match ranges {
                None => vec![(row0 * w, band_end)],
                Some(rs) => rs
                    .iter()
                    .filter(|(a, b)| *a < row0 + rows && *b > row0)
                    .map(|&(a, b)| {
                        // Whole words: the mode-2 pass writes every cell of each word.
                        let first = (a.max(row0) * w) / 4 * 4;
                        (
                            first,
                            (b.min(row0 + rows) * w)
                                .div_ceil(4)
                                .saturating_mul(4)
                                .min(band_end),
                        )
                    })
                    .collect(),
            };
            let band_index = row0 / rows_per_band;
            // Mode 0 and 2 bind some layer buffer too (the layout asks for one); a fusion
            // with no layers binds a placeholder.
            let any = layers
                .first()
                .map(|(l, _)| &*l.bands[band_index].buffer)
                .unwrap_or(&placeholder);
            for (first, end) in spans {
                let cells = end - first;
                let acc = self.storage(
                    "fuse accumulator",
                    cells as u64 * 4,
                    wgpu::BufferUsages::empty(),
                )?;
                let run = |enc: &mut wgpu::CommandEncoder,
                           mode: u32,
                           weight: f64,
                           layer: &wgpu::Buffer| {
                    let params = FuseParams {
                        cells: cells as u32,
                        word0: (first / 4) as u32,
                        mode,
                        cell0: (first - row0 * w) as u32,
                        weight: weight as f32,
                        risk: risk as f32,
                        total: total as f32,
                        pad1: 0.0,
                        width: w as u32,
                        tiles_w: tiles_w as u32,
                        pad2: 0,
                        pad3: 0,
                    };
                    let uni = self.uniform("fuse params", &params);
                    let bg = self.bind(
                        &self.pipelines.fuse,
                        &[&uni, &geometric.buffer, layer, &acc, out, margins],
                    );
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    pass.set_pipeline(&self.pipelines.fuse);
                    pass.set_bind_group(0, &bg, &[]);
                    let (x, y) = groups(cells.div_ceil(4));
                    pass.dispatch_workgroups(x, y, 1);
                };
                run(&mut enc, 0, geometric_weight, any);
                for (l, weight) in layers {
                    run(&mut enc, 1, *weight, &l.bands[band_index].buffer);
                }
                run(&mut enc, 2, 0.0, any);
            }
        }
        self.queue.submit([enc.finish()]);
        let bits: Vec<u32> = self.read(margins, 0, tiles as u64 * 4)?;
        let host: Vec<f64> = bits
            .iter()
            .map(|b| (f64::from(f32::from_bits(*b)) - FUSE_SLACK).max(0.0))
            .collect();
        if let Some((_, kept)) = &mut fused.margins {
            *kept = host;
        }
        Ok(())
    }

    /// [`crate::costmap::fuse`] on the device: the same inputs, the same cost map within
    /// one level where f32 rounding lands on the other side of a half.
    pub fn fuse(
        &self,
        geometric: &CostMap,
        geometric_weight: f64,
        layers: &[FusionLayer<'_>],
    ) -> Result<CostMap> {
        let spec = *geometric.spec();
        // The zero variances (8 bytes a cell), the cost words uploaded and read back (1 and
        // 1), the costs returned (1).
        crate::memory::check(
            format!(
                "fusing a {} cost map on the device",
                crate::memory::dims(&spec)
            ),
            spec.cells() as u128 * 11,
        )?;
        let zeros = vec![0.0; spec.cells()];
        let geo = self.upload_costs(geometric)?;
        let mut device_layers = Vec::with_capacity(layers.len());
        for l in layers {
            if l.values.len() != spec.cells() {
                return Err(Error::InvalidArgument(format!(
                    "a layer has {} cells, the map {}",
                    l.values.len(),
                    spec.cells()
                )));
            }
            device_layers.push((self.upload_layer(&spec, l.values, &zeros)?, l.weight));
        }
        let refs: Vec<(&DeviceLayer, f64)> = device_layers.iter().map(|(l, w)| (l, *w)).collect();
        let fused = self.fuse_on_device(&geo, geometric_weight, &refs, 0.0)?;
        self.read_costs(&fused)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_match_the_shader_layout() {
        assert_eq!(std::mem::size_of::<FuseParams>(), 48);
    }

    #[test]
    fn dispatch_fits_the_dimension_limit() {
        assert_eq!(groups(1), (1, 1));
        assert_eq!(groups(256 * 32768 + 1), (32768, 2));
    }
}
