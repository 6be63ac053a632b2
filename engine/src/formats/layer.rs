//! Float layers: `PREFIX_mean.npy` and `PREFIX_var.npy` (shape (height, width), row 0 at
//! the top; f64, or f32 for a local model's layer, whose bounds already stand far above
//! f32's rounding: `storage: float32`, the rounding measured and added to `bounds`) beside
//! `PREFIX.yaml`, which is at once a map_server YAML for `PREFIX.pgm`
//! (the mean as an 8-bit map: `mode: scale`, thresholds 0 and 1, so map_server reads the
//! mean clamped to [0, 1] as occupancy 0..100) and amg's description of the layer under
//! the key `amg_layer`, which map_server ignores.

use super::map_server::{self, MapMode, MapYaml};
use super::{OccupancyGrid, npy, read_text};
use crate::gp::GpHyper;
use crate::{Error, GridSpec, Result};
use std::path::{Path, PathBuf};

/// amg's part of a layer YAML.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LayerInfo {
    /// The layer's name (`crowd` unless told).
    pub name: String,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The mean, relative to the YAML.
    pub mean: String,
    /// The variance, relative to the YAML (GP layers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variance: Option<String>,
    /// The hyperparameters the layer was predicted with (GP layers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hyper: Option<GpHyper>,
    /// Observations fitted.
    #[serde(default)]
    pub observations: usize,
    /// The time the layer was predicted at, seconds (under a time kernel).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<f64>,
    /// How the model was fitted: `dense` (the exact GP, within the compact path's τ) or
    /// `local` (within `bounds`). Absent in files written before the local model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<crate::gp::FitMethod>,
    /// A local model's computed bounds `[|Δμ|, |Δσ²|]` against the exact GP at every cell
    /// (of the arrays as stored: with their rounding to f32 where `storage` says so).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds: Option<[f64; 2]>,
    /// `float32` where the arrays are stored as f32 (a layer with `bounds`); absent: f64.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub storage: Option<String>,
}

#[derive(serde::Deserialize)]
struct LayerDoc {
    amg_layer: LayerInfo,
}

/// A layer read back.
#[derive(Debug, Clone)]
pub struct Layer {
    /// Its grid.
    pub grid: GridSpec,
    /// Its description.
    pub info: LayerInfo,
    /// The mean, row-major.
    pub mean: Vec<f64>,
    /// The variance, row-major (GP layers).
    pub variance: Option<Vec<f64>>,
}

/// The files a layer prefix names.
#[derive(Debug, Clone)]
pub struct LayerPaths {
    /// `PREFIX.yaml`.
    pub yaml: PathBuf,
    /// `PREFIX.pgm`.
    pub pgm: PathBuf,
    /// `PREFIX_mean.npy`.
    pub mean: PathBuf,
    /// `PREFIX_var.npy`.
    pub variance: PathBuf,
    /// `PREFIX.png`.
    pub png: PathBuf,
}

impl LayerPaths {
    /// The paths for `prefix` (`out/crowd` gives `out/crowd.yaml`, `out/crowd_mean.npy`, …).
    pub fn new(prefix: &Path) -> Self {
        let with = |suffix: &str| {
            let mut s = prefix.as_os_str().to_owned();
            s.push(suffix);
            PathBuf::from(s)
        };
        LayerPaths {
            yaml: with(".yaml"),
            pgm: with(".pgm"),
            mean: with("_mean.npy"),
            variance: with("_var.npy"),
            png: with(".png"),
        }
    }
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Writes a GP layer's `.npy` files, PGM and YAML (not the PNG).
pub fn write_gp_layer(
    paths: &LayerPaths,
    grid: &GridSpec,
    mean: &[f64],
    variance: &[f64],
    mut info: LayerInfo,
) -> Result<()> {
    let (w, h) = (grid.width(), grid.height());
    // A layer within stated bounds (a local model's, ≥ 1e-7 in practice) is stored as
    // f32, its rounding (≤ 6e-8 on values within [−1, 1]) measured and added to the
    // bounds: half the bytes (a 16384² layer is 2 GiB a file instead of 4).
    // The two files are written side by side (the conversion is most of the time).
    if let Some([bm, bv]) = info.bounds {
        let (rm, rv) = rayon::join(
            || npy::write_f32(&paths.mean, h, w, mean),
            || npy::write_f32(&paths.variance, h, w, variance),
        );
        info.bounds = Some([bm + rm?, bv + rv?]);
        info.storage = Some("float32".to_string());
    } else {
        let (m, v) = rayon::join(
            || npy::write(&paths.mean, h, w, mean),
            || npy::write(&paths.variance, h, w, variance),
        );
        m?;
        v?;
        info.storage = None;
    }
    info.width = w;
    info.height = h;
    info.mean = file_name(&paths.mean);
    info.variance = Some(file_name(&paths.variance));
    let occupancy: Vec<i8> = mean
        .iter()
        .map(|m| (m.clamp(0.0, 1.0) * 100.0).round() as i8)
        .collect();
    let mut meta = MapYaml::new(paths.pgm.clone(), grid.resolution(), grid.origin());
    meta.mode = MapMode::Scale;
    meta.free_thresh = 0.0;
    meta.occupied_thresh = 1.0;
    let doc = serde_yaml_ng::to_string(&serde_json::json!({ "amg_layer": info }))
        .map_err(|e| Error::InvalidArgument(format!("cannot describe the layer: {e}")))?;
    map_server::write(
        &paths.yaml,
        &meta,
        &OccupancyGrid::new(*grid, occupancy)?,
        &doc,
    )
}

/// Reads a layer from its YAML.
pub fn read(yaml: &Path) -> Result<Layer> {
    let meta = map_server::read_yaml(yaml)?;
    let text = read_text(yaml)?;
    let doc: LayerDoc = serde_yaml_ng::from_str(&text).map_err(|e| {
        Error::format(
            yaml,
            e.location().map(|l| l.line()),
            format!("not an amg layer: {e}"),
        )
    })?;
    let info = doc.amg_layer;
    let grid = GridSpec::new(
        info.width,
        info.height,
        meta.resolution,
        [meta.origin[0], meta.origin[1]],
    )?;
    let dir = yaml.parent().unwrap_or(Path::new(""));
    let load = |name: &str| -> Result<Vec<f64>> {
        let p = dir.join(name);
        let (h, w, v) = npy::read(&p)?;
        if (h, w) != (info.height, info.width) {
            return Err(Error::format(
                &p,
                None,
                format!(
                    "shape ({h}, {w}) does not match the layer's {}×{} (height {}, width {})",
                    info.width, info.height, info.height, info.width
                ),
            ));
        }
        Ok(v)
    };
    let mean = load(&info.mean)?;
    let variance = info.variance.as_deref().map(load).transpose()?;
    Ok(Layer {
        grid,
        info,
        mean,
        variance,
    })
}
