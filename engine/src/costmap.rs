//! The cost map: u8 per cell with nav2's values (0 free … 252, 253 inscribed, 254 lethal,
//! 255 unknown), row 0 at the top.

use crate::formats::{OCCUPIED, OccupancyGrid, UNKNOWN};
use crate::{Error, GridSpec, Result};

/// Free space.
pub const FREE_SPACE: u8 = 0;
/// The highest cost of a cell the robot may enter.
pub const MAX_NON_OBSTACLE: u8 = 252;
/// Within the robot's inscribed radius of an obstacle.
pub const INSCRIBED: u8 = 253;
/// An obstacle.
pub const LETHAL: u8 = 254;
/// Nothing is known.
pub const NO_INFORMATION: u8 = 255;

/// A cost map.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMap {
    spec: GridSpec,
    data: Vec<u8>,
}

impl CostMap {
    /// A cost map from its grid and row-major costs.
    pub fn new(spec: GridSpec, data: Vec<u8>) -> Result<Self> {
        if data.len() != spec.cells() {
            return Err(Error::InvalidArgument(format!(
                "{} costs for a {}×{} grid",
                data.len(),
                spec.width(),
                spec.height()
            )));
        }
        Ok(CostMap { spec, data })
    }

    /// Lethal where occupied (100), unknown where unknown (−1), free elsewhere: nav2's
    /// static layer with `trinary_costmap: true`.
    pub fn from_occupancy(occ: &OccupancyGrid) -> Self {
        let data = occ
            .data()
            .iter()
            .map(|v| match *v {
                OCCUPIED => LETHAL,
                UNKNOWN => NO_INFORMATION,
                _ => FREE_SPACE,
            })
            .collect();
        CostMap {
            spec: *occ.spec(),
            data,
        }
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Row-major costs.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The cost at (row, col).
    pub fn get(&self, row: usize, col: usize) -> u8 {
        self.data[self.spec.index(row, col)]
    }

    /// The rows `rows` as mutable slices, for updating them in parallel.
    pub(crate) fn rows_mut(&mut self, rows: std::ops::Range<usize>) -> Vec<&mut [u8]> {
        let w = self.spec.width();
        self.data[rows.start * w..rows.end * w]
            .chunks_mut(w)
            .collect()
    }
}

/// Exact Euclidean distance, in cells, from every cell centre to the nearest cell where
/// `site` is true (infinite when there is none): Felzenszwalb and Huttenlocher's
/// separable lower-envelope transform, linear in the number of cells. Squared distances
/// are integers and are computed exactly.
pub fn distance_transform(site: &[bool], width: usize, height: usize) -> Vec<f64> {
    assert_eq!(site.len(), width * height, "one flag per cell");
    let mut sq: Vec<f64> = site
        .iter()
        .map(|s| if *s { 0.0 } else { f64::INFINITY })
        .collect();
    let n = width.max(height);
    let (mut f, mut d) = (vec![0.0; n], vec![0.0; n]);
    let (mut v, mut z) = (vec![0usize; n], vec![0.0; n + 1]);
    // Columns, then rows.
    for c in 0..width {
        for r in 0..height {
            f[r] = sq[r * width + c];
        }
        squared_dt_1d(&f[..height], &mut d[..height], &mut v, &mut z);
        for r in 0..height {
            sq[r * width + c] = d[r];
        }
    }
    for r in 0..height {
        let row = &mut sq[r * width..(r + 1) * width];
        f[..width].copy_from_slice(row);
        squared_dt_1d(&f[..width], row, &mut v, &mut z);
    }
    sq.into_iter().map(f64::sqrt).collect()
}

/// `d[q] = min_p ((q − p)² + f[p])` over the finite `f[p]`: the lower envelope of parabolas.
fn squared_dt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    // k: the index of the rightmost parabola in the envelope, None before the first site.
    let mut k: Option<usize> = None;
    for (q, &fq) in f.iter().enumerate() {
        if !fq.is_finite() {
            continue;
        }
        let qf = q as f64;
        let Some(mut kk) = k else {
            (v[0], z[0], z[1], k) = (q, f64::NEG_INFINITY, f64::INFINITY, Some(0));
            continue;
        };
        // z[0] = −∞ stops the loop at the first parabola.
        let s = loop {
            let p = v[kk] as f64;
            let s = ((fq + qf * qf) - (f[v[kk]] + p * p)) / (2.0 * (qf - p));
            if s > z[kk] {
                break s;
            }
            kk -= 1;
        };
        (v[kk + 1], z[kk + 1], z[kk + 2], k) = (q, s, f64::INFINITY, Some(kk + 1));
    }
    if k.is_none() {
        d.iter_mut().for_each(|x| *x = f64::INFINITY);
        return;
    }
    let mut k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        let qf = q as f64;
        while z[k + 1] < qf {
            k += 1;
        }
        let p = v[k] as f64;
        *out = (qf - p) * (qf - p) + f[v[k]];
    }
}

/// nav2's inflation parameters, named as nav2 names them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inflation {
    /// Beyond this distance from an obstacle (metres) a cell is free.
    pub inflation_radius: f64,
    /// The robot's inscribed radius (metres): closer than this to an obstacle is 253.
    pub inscribed_radius: f64,
    /// `a` in `252·exp(−a·(d − r_inscribed))`, 1/metres.
    pub cost_scaling: f64,
}

impl Default for Inflation {
    /// nav2's `inflation_radius` (0.55 m) and `cost_scaling_factor` (10); the inscribed
    /// radius of the paper's robot (0.58 m wide: 0.29 m).
    fn default() -> Self {
        Inflation {
            inflation_radius: 0.55,
            inscribed_radius: 0.29,
            cost_scaling: 10.0,
        }
    }
}

impl Inflation {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(self.inflation_radius) && ok(self.inscribed_radius) && ok(self.cost_scaling)) {
            return Err(Error::InvalidArgument(format!(
                "inflation radius, inscribed radius and cost scaling must be zero or positive, got {}, {}, {}",
                self.inflation_radius, self.inscribed_radius, self.cost_scaling
            )));
        }
        Ok(())
    }

    /// nav2's `computeCost` for a cell `distance` metres from the nearest obstacle:
    /// 254 on it, 253 within the inscribed radius, `⌊252·exp(−a·(d − r))⌋` out to the
    /// inflation radius, 0 beyond.
    pub fn cost(&self, distance: f64) -> u8 {
        if distance == 0.0 {
            LETHAL
        } else if distance <= self.inscribed_radius {
            INSCRIBED
        } else if distance > self.inflation_radius {
            FREE_SPACE
        } else {
            let factor = (-self.cost_scaling * (distance - self.inscribed_radius)).exp();
            ((INSCRIBED - 1) as f64 * factor) as u8
        }
    }
}

impl CostMap {
    /// The geometric layer: lethal cells from the occupancy map, inflated with nav2's decay
    /// over an exact Euclidean distance transform. Unknown cells stay 255 unless they fall
    /// within the inscribed radius (nav2's `inflate_unknown: false`).
    pub fn geometric(occ: &OccupancyGrid, inflation: &Inflation) -> Result<Self> {
        inflation.validate()?;
        let spec = *occ.spec();
        let lethal: Vec<bool> = occ.data().iter().map(|v| *v == OCCUPIED).collect();
        let dist = distance_transform(&lethal, spec.width(), spec.height());
        let res = spec.resolution();
        let data = occ
            .data()
            .iter()
            .zip(&dist)
            .map(|(v, d)| {
                let c = inflation.cost(d * res);
                if *v == UNKNOWN && c < INSCRIBED {
                    NO_INFORMATION
                } else {
                    c
                }
            })
            .collect();
        Ok(CostMap { spec, data })
    }
}

/// One abstraction layer entering the fusion: its value in [0, 1] at every cell, and its weight.
#[derive(Debug, Clone)]
pub struct FusionLayer<'a> {
    /// `Lₖ` at every cell, row-major (clamped to [0, 1] by the fusion).
    pub values: &'a [f64],
    /// `wₖ`.
    pub weight: f64,
}

/// A GP layer's fusion value `clamp(μ + κ·σ, 0, 1)`.
pub fn gp_value(mean: f64, variance: f64, risk: f64) -> f64 {
    if risk == 0.0 {
        // The paper's setting: the mean alone (the variance is not read).
        return mean.clamp(0.0, 1.0);
    }
    (mean + risk * variance.max(0.0).sqrt()).clamp(0.0, 1.0)
}

/// `C = round(252·(w_g·G + Σ wₖ·Lₖ)/(w_g + Σ wₖ))` with `G = cost/252` of the geometric
/// layer; cells that are inscribed, lethal or unknown keep 253/254/255.
///
/// # Example
///
/// ```
/// use amg_engine::GridSpec;
/// use amg_engine::costmap::{fuse, CostMap, FusionLayer, LETHAL};
///
/// let spec = GridSpec::new(3, 1, 0.5, [0.0, 0.0]).unwrap();
/// let geometric = CostMap::new(spec, vec![0, 100, LETHAL]).unwrap();
/// let crowd = [1.0, 0.5, 1.0];
/// // The paper's 1:1 weighting: free ground in a crowd costs 126, a lethal cell stays.
/// let fused = fuse(&geometric, 1.0, &[FusionLayer { values: &crowd, weight: 1.0 }]).unwrap();
/// assert_eq!(fused.data(), &[126, 113, LETHAL]);
/// ```
pub fn fuse(
    geometric: &CostMap,
    geometric_weight: f64,
    layers: &[FusionLayer<'_>],
) -> Result<CostMap> {
    let weights: Vec<f64> = layers.iter().map(|l| l.weight).collect();
    let total = fusion_total(geometric_weight, &weights)?;
    if let Some(l) = layers
        .iter()
        .find(|l| l.values.len() != geometric.data.len())
    {
        return Err(Error::InvalidArgument(format!(
            "a layer has {} cells, the map {}",
            l.values.len(),
            geometric.data.len()
        )));
    }
    let data = geometric
        .data
        .iter()
        .enumerate()
        .map(|(i, &g)| {
            if g > MAX_NON_OBSTACLE {
                return g;
            }
            let mut s = 0.0;
            for l in layers {
                s += l.weight * l.values[i].clamp(0.0, 1.0);
            }
            fuse_cell(g, geometric_weight, total, s)
        })
        .collect();
    Ok(CostMap {
        spec: geometric.spec,
        data,
    })
}

/// [`fuse`] with GP layers, each `(layer, weight)` entering as `clamp(μ + κ·σ, 0, 1)`.
pub fn fuse_gp(
    geometric: &CostMap,
    geometric_weight: f64,
    layers: &[(&crate::gp::GpLayer, f64)],
    risk: f64,
) -> Result<CostMap> {
    let values: Vec<Vec<f64>> = layers
        .iter()
        .map(|(l, _)| {
            l.mean
                .iter()
                .zip(&l.variance)
                .map(|(m, v)| gp_value(*m, *v, risk))
                .collect()
        })
        .collect();
    let fl: Vec<FusionLayer> = values
        .iter()
        .zip(layers)
        .map(|(v, (_, w))| FusionLayer {
            values: v,
            weight: *w,
        })
        .collect();
    fuse(geometric, geometric_weight, &fl)
}

/// One cell of the fusion: geometric cost `g` of weight `geometric_weight`, the layers'
/// `Σ wₖ·Lₖ` as `layers`, the weights' sum `total`. Inscribed, lethal and unknown cells keep
/// their cost.
pub(crate) fn fuse_cell(g: u8, geometric_weight: f64, total: f64, layers: f64) -> u8 {
    match fuse_value(g, geometric_weight, total, layers) {
        Some(x) => x.round() as u8,
        None => g,
    }
}

/// [`fuse_cell`]'s value before rounding, `None` for the cells that keep their cost.
pub(crate) fn fuse_value(g: u8, geometric_weight: f64, total: f64, layers: f64) -> Option<f64> {
    if g > MAX_NON_OBSTACLE {
        return None;
    }
    // 252·(w_g·G + Σ wₖ·Lₖ) summed as w_g·cost + 252·Σ wₖ·Lₖ: integer costs and weights with
    // layers at 0 or 1 then sum exactly, so exact halves round up.
    let s = geometric_weight * g as f64 + MAX_NON_OBSTACLE as f64 * layers;
    Some(s / total)
}

/// A fused value `0 ≤ x ≤ 252` rounded as [`fuse_cell`] rounds it (`x.round()`, halves
/// up), and its distance from a rounding edge, `|x − ⌊x⌋ − ½|`: exact (`x − ⌊x⌋` is, for
/// these x) and without a call into libm, for the per-cell loop of a re-fusion.
#[inline]
pub(crate) fn round_with_margin(x: f64) -> (u8, f64) {
    let floor = x as u8;
    let frac = x - f64::from(floor);
    let v = if frac >= 0.5 {
        floor.saturating_add(1)
    } else {
        floor
    };
    (v, (frac - 0.5).abs())
}

/// Checks fusion weights (zero or positive, not all zero) and returns their sum.
pub(crate) fn fusion_total(geometric_weight: f64, weights: &[f64]) -> Result<f64> {
    let total: f64 = geometric_weight + weights.iter().sum::<f64>();
    if !(geometric_weight >= 0.0
        && weights.iter().all(|w| *w >= 0.0)
        && total > 0.0
        && total.is_finite())
    {
        return Err(Error::InvalidArgument(format!(
            "weights must be zero or positive and not all zero, got geometric {geometric_weight} and layers {weights:?}"
        )));
    }
    Ok(total)
}

/// `occupied_thresh` of a cost map's YAML: map_server reads 253, 254 and 255 as occupied
/// and 0..252 as occupancy ≈ cost·100/252.
const COSTMAP_OCCUPIED_THRESH: f64 = 252.5 / 255.0;

/// amg's part of a cost map YAML.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct CostMapInfo {
    /// How a grey value encodes a cost: always `255 - cost`.
    encoding: String,
    width: usize,
    height: usize,
}

#[derive(serde::Deserialize)]
struct CostMapDoc {
    amg_costmap: CostMapInfo,
}

const ENCODING: &str = "255 - cost";

impl CostMap {
    /// Writes `yaml` and its PGM `image`: grey = 255 − cost (free is white, costly dark),
    /// a map_server YAML in scale mode (so nav2 and RViz load it as an occupancy map) that
    /// also says, under `amg_costmap`, how amg reads the exact costs back.
    pub fn write(&self, yaml: &std::path::Path, image: &std::path::Path) -> Result<()> {
        let (w, h) = (self.spec.width() as u32, self.spec.height() as u32);
        let grey: Vec<u8> = self.data.iter().map(|c| 255 - c).collect();
        crate::formats::write_grey(image, w, h, &grey)?;
        let mut meta = crate::formats::map_server::MapYaml::new(
            image.to_path_buf(),
            self.spec.resolution(),
            self.spec.origin(),
        );
        meta.mode = crate::formats::map_server::MapMode::Scale;
        meta.free_thresh = 0.0;
        meta.occupied_thresh = COSTMAP_OCCUPIED_THRESH;
        let info = CostMapInfo {
            encoding: ENCODING.into(),
            width: self.spec.width(),
            height: self.spec.height(),
        };
        let doc = serde_yaml_ng::to_string(&serde_json::json!({ "amg_costmap": info }))
            .map_err(|e| Error::InvalidArgument(format!("cannot describe the cost map: {e}")))?;
        crate::formats::map_server::write_yaml(yaml, &meta, &doc)
    }

    /// Reads a cost map written by [`CostMap::write`] (exact costs).
    pub fn read(yaml: &std::path::Path) -> Result<Self> {
        let meta = crate::formats::map_server::read_yaml(yaml)?;
        let text = crate::formats::read_text(yaml)?;
        let doc: CostMapDoc = serde_yaml_ng::from_str(&text).map_err(|_| {
            Error::format(yaml, None, "not an amg cost map (no `amg_costmap` key): make one with `amg cost`, or plan on an occupancy map")
        })?;
        if doc.amg_costmap.encoding != ENCODING {
            return Err(Error::format(
                yaml,
                None,
                format!("unknown cost encoding `{}`", doc.amg_costmap.encoding),
            ));
        }
        let grey = crate::formats::map_server::read_grey(&meta.image)?;
        let (w, h) = (grey.width() as usize, grey.height() as usize);
        if (w, h) != (doc.amg_costmap.width, doc.amg_costmap.height) {
            return Err(Error::format(
                &meta.image,
                None,
                format!(
                    "image is {w}×{h}, the YAML says {}×{}",
                    doc.amg_costmap.width, doc.amg_costmap.height
                ),
            ));
        }
        let spec = GridSpec::new(w, h, meta.resolution, [meta.origin[0], meta.origin[1]])?;
        CostMap::new(spec, grey.into_raw().into_iter().map(|g| 255 - g).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::round_with_margin;

    /// The re-fusion's rounding is `f64::round` and its margin `|x − ⌊x⌋ − ½|`, exactly,
    /// over the whole range of fused values, at the halves and one ulp either side.
    #[test]
    fn round_with_margin_is_round_and_the_distance_from_an_edge() {
        let mut xs = vec![0.0, 252.0];
        for k in 0..252 {
            let half = k as f64 + 0.5;
            xs.extend([
                half,
                half.next_up(),
                half.next_down(),
                k as f64 + 0.3,
                k as f64 + 0.77,
            ]);
        }
        for x in xs {
            let (v, m) = round_with_margin(x);
            assert_eq!(f64::from(v), x.round(), "{x}");
            assert_eq!(m.to_bits(), (x - x.floor() - 0.5).abs().to_bits(), "{x}");
        }
    }
}
