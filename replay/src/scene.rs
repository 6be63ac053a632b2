//! A recorded scene: the pedestrians' tracks, the static obstacles as an occupancy grid
//! around them, and who stands where at any time.

use crate::tracks::Tracks;
use amg_engine::formats::{FREE, OCCUPIED, OccupancyGrid, read_text};
use amg_engine::{Error, GridSpec, Result};
use std::path::Path;

/// The five ETH/UCY scenes of the benchmark, in the order the replay reports them.
pub const SCENES: [&str; 5] = ["eth", "hotel", "zara01", "zara02", "univ"];

/// Seconds between annotated frames in every scene's tracks file (`SOURCES.md`: 0.4 s for
/// UCY, hotel and `eth_native.txt`).
pub const FRAME_DT: f64 = 0.4;

/// How far the map reaches beyond the farthest pedestrian, metres.
pub const MARGIN: f64 = 1.0;

/// Where the obstacles are drawn as polygons (the UCY scenes), ground within this many
/// metres of a place a pedestrian stood is free, whatever the polygons say (a person's
/// half-width): they are approximate, and zara02 reuses zara01's drawing with other
/// parked cars (`SOURCES.md`), so 9.6% of zara02's positions fall on its obstacles as
/// drawn. Pixel masks (ETH, hotel) are the authors' own, with no position on them, and are
/// kept as they are.
pub const WALKED_RADIUS: f64 = 0.25;

/// A scene to replay.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Its name (`eth`, `hotel`, …).
    pub name: String,
    /// The pedestrians.
    pub tracks: Tracks,
    /// The static obstacles on a grid covering every track with [`MARGIN`] around; where
    /// they are drawn as polygons, cleared within [`WALKED_RADIUS`] of every pedestrian
    /// position.
    pub occupancy: OccupancyGrid,
    /// Occupied cells that clearing freed.
    pub cleared: usize,
}

/// How an obstacles file's polygon is painted.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Class {
    Obstacle,
    /// Kerbs and façade strips: people walk there (univ), so it is free ground.
    Boundary,
    Walkable,
}

impl Scene {
    /// Loads scene `name` from the crowd data directory (`tracks` files at its top,
    /// `scene/NAME/obstacles_world.txt` below it) on a grid of `resolution` metres. ETH
    /// reads `eth_native.txt`, the original 0.4 s annotation (`SOURCES.md`: the benchmark's
    /// `eth.txt` is resampled at 0.667 s).
    pub fn load(dir: &Path, name: &str, resolution: f64) -> Result<Scene> {
        if !SCENES.contains(&name) {
            return Err(Error::InvalidArgument(format!(
                "no scene `{name}`; the scenes are {}",
                SCENES.join(", ")
            )));
        }
        let file = if name == "eth" { "eth_native" } else { name };
        let tracks = Tracks::read(&dir.join(format!("{file}.txt")), FRAME_DT)?;
        let e = tracks.extent();
        let x0 = ((e[0] - MARGIN) / resolution).floor() * resolution;
        let y0 = ((e[2] - MARGIN) / resolution).floor() * resolution;
        let w = ((e[1] + MARGIN - x0) / resolution).ceil() as usize;
        let h = ((e[3] + MARGIN - y0) / resolution).ceil() as usize;
        let spec = GridSpec::new(w, h, resolution, [x0, y0])?;
        let obstacles = dir.join("scene").join(name).join("obstacles_world.txt");
        let (raw, drawn) = read_obstacles(&obstacles, spec)?;
        let mut data = raw.data().to_vec();
        let mut cleared = 0;
        if drawn == Drawing::Polygons {
            for (_, p) in tracks.frames.iter().flat_map(|f| &f.people) {
                for i in cells_within(&spec, *p, WALKED_RADIUS) {
                    if data[i] == OCCUPIED {
                        data[i] = FREE;
                        cleared += 1;
                    }
                }
            }
        }
        Ok(Scene {
            name: name.to_string(),
            tracks,
            occupancy: OccupancyGrid::new(spec, data)?,
            cleared,
        })
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        self.occupancy.spec()
    }

    /// The pedestrians in view at time `t` (seconds from the first frame): the positions
    /// of the annotated frame nearest `t`, none where no frame lies within half a frame
    /// step (nobody was in view).
    pub fn people_at(&self, t: f64) -> &[(u32, [f64; 2])] {
        let f = &self.tracks.frames;
        let i = f.partition_point(|fr| fr.t < t);
        let best = [i.checked_sub(1), (i < f.len()).then_some(i)]
            .into_iter()
            .flatten()
            .min_by(|a, b| (f[*a].t - t).abs().total_cmp(&(f[*b].t - t).abs()));
        match best {
            Some(k) if (f[k].t - t).abs() <= 0.5 * self.tracks.dt + 1e-9 => &f[k].people,
            _ => &[],
        }
    }

    /// Whether the straight line between two points crosses no occupied cell (the
    /// camera's line of sight), sampled at a quarter of a cell.
    pub fn visible(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let spec = self.spec();
        let d = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (d / (0.25 * spec.resolution())).ceil().max(1.0) as usize;
        (0..=n).all(|k| {
            let s = k as f64 / n as f64;
            let (x, y) = (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]));
            spec.world_to_cell(x, y)
                .is_none_or(|(r, c)| self.occupancy.get(r, c) != OCCUPIED)
        })
    }
}

/// How an obstacles file draws its obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drawing {
    /// `x y` points, a mask's pixels.
    Points,
    /// `polygon_id class x y` polygons.
    Polygons,
}

/// The row-major indices of the cells of `spec` whose centres lie within `radius` metres
/// of `p`.
pub fn cells_within(spec: &GridSpec, p: [f64; 2], radius: f64) -> impl Iterator<Item = usize> + '_ {
    let reach = (radius / spec.resolution()).ceil() as i64;
    let (h, w) = (spec.height() as i64, spec.width() as i64);
    spec.world_to_cell(p[0], p[1])
        .into_iter()
        .flat_map(move |(r, c)| {
            (-reach..=reach).flat_map(move |dr| {
                (-reach..=reach).filter_map(move |dc| {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr < 0 || cc < 0 || rr >= h || cc >= w {
                        return None;
                    }
                    let (rr, cc) = (rr as usize, cc as usize);
                    let q = spec.cell_center(rr, cc);
                    ((q[0] - p[0]).hypot(q[1] - p[1]) <= radius).then(|| spec.index(rr, cc))
                })
            })
        })
}

/// Reads `obstacles_world.txt` onto `spec`, as drawn (nothing cleared), and how it drew
/// them: `x y` rows are obstacle points (ETH, hotel:
/// every obstacle pixel of the authors' mask, a few centimetres apart), each occupying its
/// cell; `polygon_id class x y` rows are closed polygons (UCY) painted in file order,
/// each cell taking the class of the last polygon holding its centre (`obstacle` is
/// occupied; `boundary` and `walkable` are free).
pub fn read_obstacles(path: &Path, spec: GridSpec) -> Result<(OccupancyGrid, Drawing)> {
    let text = read_text(path)?;
    let mut data = vec![FREE; spec.cells()];
    let mut polygons: Vec<(Class, Vec<[f64; 2]>)> = Vec::new();
    let mut last_id: Option<String> = None;
    for (k, line) in text.lines().enumerate() {
        let n = k + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let num = |s: &str| -> Result<f64> {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| Error::format(path, Some(n), format!("`{s}` is not a number")))
        };
        match fields.as_slice() {
            [x, y] => {
                let (x, y) = (num(x)?, num(y)?);
                if let Some((r, c)) = spec.world_to_cell(x, y) {
                    data[spec.index(r, c)] = OCCUPIED;
                }
            }
            [id, class, x, y] => {
                let class = match *class {
                    "obstacle" => Class::Obstacle,
                    "boundary" => Class::Boundary,
                    "walkable" => Class::Walkable,
                    other => {
                        return Err(Error::format(
                            path,
                            Some(n),
                            format!("class `{other}`; a polygon is obstacle, boundary or walkable"),
                        ));
                    }
                };
                let p = [num(x)?, num(y)?];
                if last_id.as_deref() == Some(*id) {
                    if let Some(poly) = polygons.last_mut() {
                        poly.1.push(p);
                    }
                } else {
                    polygons.push((class, vec![p]));
                    last_id = Some(id.to_string());
                }
            }
            _ => {
                return Err(Error::format(
                    path,
                    Some(n),
                    format!(
                        "{} fields; a row is `x y` or `polygon_id class x y`",
                        fields.len()
                    ),
                ));
            }
        }
    }
    for (class, poly) in &polygons {
        let value = if *class == Class::Obstacle {
            OCCUPIED
        } else {
            FREE
        };
        // Only the rows and columns under the polygon's bounding box.
        let (mut bx0, mut bx1, mut by0, mut by1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in poly {
            (bx0, bx1, by0, by1) = (bx0.min(p[0]), bx1.max(p[0]), by0.min(p[1]), by1.max(p[1]));
        }
        for r in 0..spec.height() {
            let y = spec.row_y(r);
            if y < by0 || y > by1 {
                continue;
            }
            for c in 0..spec.width() {
                let x = spec.col_x(c);
                if x >= bx0 && x <= bx1 && inside(poly, [x, y]) {
                    data[spec.index(r, c)] = value;
                }
            }
        }
    }
    let drawing = if polygons.is_empty() {
        Drawing::Points
    } else {
        Drawing::Polygons
    };
    Ok((OccupancyGrid::new(spec, data)?, drawing))
}

/// Even–odd point-in-polygon test.
fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut odd = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            odd = !odd;
        }
        j = i;
    }
    odd
}
