//! ROS map_server maps: a YAML (`image, resolution, origin [x, y, yaw], negate,
//! occupied_thresh, free_thresh, mode`) and a PGM or PNG, read with nav2's semantics:
//!
//! * `image` is relative to the YAML's folder unless absolute.
//! * `shade` is the mean of a pixel's R, G and B (a grey pixel's value), on 0..1; in
//!   trinary mode an alpha channel is averaged in as a fourth channel (opaque = 1).
//! * `occ = shade` when `negate` is set, else `1 − shade`.
//! * trinary: `occ > occupied_thresh` → 100, `occ < free_thresh` → 0, else −1.
//! * scale: a pixel that is not opaque → −1; then as trinary, except that values
//!   between the thresholds become `rint((occ − free)/(occupied − free)·100)`.
//! * raw: `round(shade·255)` when in 0..=100, else −1.
//! * `mode` defaults to trinary; `negate` may be 0/1 or a boolean. A non-zero yaw is an
//!   error: amg's grids are axis-aligned.
//!
//! Writing inverts the reading exactly: every value read back equals the value written,
//! for every mode and `negate` (scale mode needs `occupied_thresh − free_thresh > 100/255`
//! so that each of its 101 levels has its own grey, and a PNG for unknown cells).

use super::{OCCUPIED, OccupancyGrid, UNKNOWN, read_text};
use crate::{Error, GridSpec, Result, memory};
use serde_yaml_ng::Value;
use std::path::{Path, PathBuf};

/// How pixel values map to occupancy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapMode {
    /// Occupied, free or unknown by the two thresholds.
    Trinary,
    /// Linear between the thresholds; transparency means unknown.
    Scale,
    /// The grey value is the occupancy.
    Raw,
}

impl MapMode {
    /// The name used in the YAML.
    pub fn as_str(&self) -> &'static str {
        match self {
            MapMode::Trinary => "trinary",
            MapMode::Scale => "scale",
            MapMode::Raw => "raw",
        }
    }
}

/// The fields of a map_server YAML.
#[derive(Debug, Clone, PartialEq)]
pub struct MapYaml {
    /// The image, resolved against the YAML's folder.
    pub image: PathBuf,
    /// Metres per pixel.
    pub resolution: f64,
    /// Lower-left corner of the lower-left pixel and yaw: `[x, y, yaw]`.
    pub origin: [f64; 3],
    /// Whether white means occupied.
    pub negate: bool,
    /// Above it a cell is occupied.
    pub occupied_thresh: f64,
    /// Below it a cell is free.
    pub free_thresh: f64,
    /// How pixels map to occupancy.
    pub mode: MapMode,
}

impl MapYaml {
    /// A description with nav2's usual thresholds (0.65, 0.25), trinary, not negated.
    pub fn new(image: PathBuf, resolution: f64, origin: [f64; 2]) -> Self {
        MapYaml {
            image,
            resolution,
            origin: [origin[0], origin[1], 0.0],
            negate: false,
            occupied_thresh: 0.65,
            free_thresh: 0.25,
            mode: MapMode::Trinary,
        }
    }
}

fn yaml_line(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|l| l.trim_start().starts_with(&format!("{key}:")))
        .map(|i| i + 1)
}

/// Parses a map_server YAML (the `image` is not opened).
pub fn read_yaml(path: &Path) -> Result<MapYaml> {
    let text = read_text(path)?;
    let doc: Value = serde_yaml_ng::from_str(&text).map_err(|e| {
        Error::format(
            path,
            e.location().map(|l| l.line()),
            format!("not valid YAML: {e}"),
        )
    })?;
    let map = doc
        .as_mapping()
        .ok_or_else(|| Error::format(path, None, "expected a YAML mapping of map_server fields"))?;
    let get = |key: &str| -> Result<&Value> {
        map.get(key)
            .ok_or_else(|| Error::format(path, None, format!("missing field `{key}`")))
    };
    let bad = |key: &str, want: &str| {
        Error::format(
            path,
            yaml_line(&text, key),
            format!("field `{key}` must be {want}"),
        )
    };
    let num = |key: &str| -> Result<f64> {
        get(key)?
            .as_f64()
            .filter(|v| v.is_finite())
            .ok_or_else(|| bad(key, "a finite number"))
    };
    let image = get("image")?
        .as_str()
        .filter(|s| !s.is_empty())
        .ok_or_else(|| bad("image", "a non-empty file name"))?;
    let image = {
        let p = PathBuf::from(image);
        if p.is_absolute() {
            p
        } else {
            path.parent().unwrap_or(Path::new("")).join(p)
        }
    };
    let resolution = num("resolution")?;
    if resolution <= 0.0 {
        return Err(bad("resolution", "positive (metres per pixel)"));
    }
    let origin: Vec<f64> = get("origin")?
        .as_sequence()
        .ok_or_else(|| bad("origin", "a list [x, y, yaw]"))?
        .iter()
        .map(|v| v.as_f64().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| bad("origin", "a list of three finite numbers [x, y, yaw]"))?;
    let origin: [f64; 3] = origin.try_into().map_err(|v: Vec<f64>| {
        bad(
            "origin",
            &format!("three numbers [x, y, yaw], not {}", v.len()),
        )
    })?;
    if origin[2] != 0.0 {
        return Err(Error::format(
            path,
            yaml_line(&text, "origin"),
            format!(
                "origin yaw is {} rad; amg supports axis-aligned maps only (yaw 0)",
                origin[2]
            ),
        ));
    }
    let negate = match get("negate")? {
        Value::Bool(b) => *b,
        v => match v.as_i64() {
            Some(0) => false,
            Some(1) => true,
            _ => return Err(bad("negate", "0, 1, true or false")),
        },
    };
    let occupied_thresh = num("occupied_thresh")?;
    let free_thresh = num("free_thresh")?;
    let mode = match map.get("mode") {
        None => MapMode::Trinary,
        Some(v) => match v.as_str().map(str::to_ascii_lowercase).as_deref() {
            Some("trinary") => MapMode::Trinary,
            Some("scale") => MapMode::Scale,
            Some("raw") => MapMode::Raw,
            _ => return Err(bad("mode", "trinary, scale or raw")),
        },
    };
    Ok(MapYaml {
        image,
        resolution,
        origin,
        negate,
        occupied_thresh,
        free_thresh,
        mode,
    })
}

/// Reads a map_server YAML and its image into an occupancy grid.
pub fn read(path: &Path) -> Result<OccupancyGrid> {
    let meta = read_yaml(path)?;
    let data = read_image(&meta)?;
    let (w, h, values) = data;
    OccupancyGrid::new(
        GridSpec::new(w, h, meta.resolution, [meta.origin[0], meta.origin[1]])?,
        values,
    )
}

fn image_error(path: &Path, e: image::ImageError) -> Error {
    match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => Error::format(path, None, format!("cannot decode the image: {other}")),
    }
}

/// Decodes an image, checking its size against the memory first.
fn decode(path: &Path) -> Result<image::DynamicImage> {
    let reader = || -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
        image::ImageReader::open(path)
            .map_err(|e| Error::io(path, e))?
            .with_guessed_format()
            .map_err(|e| Error::io(path, e))
    };
    let guessed = reader()?;
    let format = guessed.format();
    let (w, h) = guessed
        .into_dimensions()
        .map_err(|e| image_error(path, e))?;
    let (w, h) = (w as usize, h as usize);
    // The decoded image (at most 8 bytes a pixel) and the grid.
    memory::check(
        format!("the {w}×{h} map image {}", path.display()),
        w as u128 * h as u128 * 9,
    )?;
    // A header that promises more pixels than the file can hold is refused before the
    // decoder allocates for them (found by the `map_server` fuzz target: a few hundred
    // bytes asked for 2.3 GB). PGM/PPM/PBM store every pixel, a bit at least; PNG's
    // deflate compresses at most 1032:1, and no pixel takes less than a bit (JPEG's
    // smallest 8×8 block takes bits, not a byte, for 64 pixels): so a file of n bytes
    // holds at most 8n pixels as PNM, 8·1032·n otherwise.
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    let per_byte: u128 = if format == Some(image::ImageFormat::Pnm) {
        8
    } else {
        8 * 1032
    };
    if w as u128 * h as u128 > per_byte * u128::from(len) + 4096 {
        return Err(Error::format(
            path,
            None,
            format!(
                "the image data is truncated: the header says {w}×{h} pixels, the file has {len} bytes"
            ),
        ));
    }
    let mut r = reader()?;
    r.no_limits();
    r.decode().map_err(|e| match e {
        image::ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            Error::format(
                path,
                None,
                format!("the image data is truncated: the header says {w}×{h} pixels"),
            )
        }
        other => image_error(path, other),
    })
}

/// An 8-bit grey image, exactly as stored (for files amg wrote itself).
pub(crate) fn read_grey(path: &Path) -> Result<image::GrayImage> {
    match decode(path)? {
        image::DynamicImage::ImageLuma8(g) => Ok(g),
        other => Err(Error::format(
            path,
            None,
            format!("expected an 8-bit grey image, found {:?}", other.color()),
        )),
    }
}

/// Decodes the image of `meta` into occupancy values with nav2's rules.
fn read_image(meta: &MapYaml) -> Result<(usize, usize, Vec<i8>)> {
    let img = decode(&meta.image)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let has_alpha = img.color().has_alpha();
    let classify = |p: &image::Rgba<u16>| -> i8 {
        let [r, g, b, a] = p.0.map(|c| c as f64 / 65535.0);
        let shade = if meta.mode == MapMode::Trinary && has_alpha {
            (r + g + b + a) / 4.0
        } else {
            (r + g + b) / 3.0
        };
        let occ = if meta.negate { shade } else { 1.0 - shade };
        match meta.mode {
            MapMode::Trinary => {
                if meta.occupied_thresh < occ {
                    OCCUPIED
                } else if occ < meta.free_thresh {
                    0
                } else {
                    UNKNOWN
                }
            }
            MapMode::Scale => {
                if p.0[3] != u16::MAX {
                    UNKNOWN
                } else if meta.occupied_thresh < occ {
                    OCCUPIED
                } else if occ < meta.free_thresh {
                    0
                } else {
                    ((occ - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh) * 100.0)
                        .round_ties_even() as i8
                }
            }
            MapMode::Raw => {
                let v = (shade * 255.0).round();
                if (0.0..=100.0).contains(&v) {
                    v as i8
                } else {
                    UNKNOWN
                }
            }
        }
    };
    // 8-bit grey (a map_server map as written) through a table of its 256 (or, with
    // alpha, 65,536) pixels classified as their 16-bit RGBA would be: no 8-byte copy of
    // the image (2 GiB at 16384²).
    let wide = |v: u8| u16::from(v) * 257;
    let values = match &img {
        image::DynamicImage::ImageLuma8(g) => {
            let table: Vec<i8> = (0..=255u8)
                .map(|v| classify(&image::Rgba([wide(v), wide(v), wide(v), u16::MAX])))
                .collect();
            g.as_raw().iter().map(|&v| table[v as usize]).collect()
        }
        image::DynamicImage::ImageLumaA8(g) => {
            let table: Vec<i8> = (0..=u16::MAX)
                .map(|k| {
                    let (v, a) = ((k >> 8) as u8, k as u8);
                    classify(&image::Rgba([wide(v), wide(v), wide(v), wide(a)]))
                })
                .collect();
            g.as_raw()
                .chunks_exact(2)
                .map(|p| table[(usize::from(p[0]) << 8) | usize::from(p[1])])
                .collect()
        }
        _ => img.into_rgba16().pixels().map(classify).collect(),
    };
    Ok((w, h, values))
}

/// The grey (0..255) and alpha that read back as `value` under `meta`, or an error saying
/// why the value cannot be written in that mode.
fn encode(meta: &MapYaml, value: i8) -> Result<(u8, u8)> {
    let from_occ = |occ: f64| {
        let shade = if meta.negate { occ } else { 1.0 - occ };
        (shade * 255.0).round().clamp(0.0, 255.0) as u8
    };
    let unwritable = |why: String| {
        Error::InvalidArgument(format!(
            "cannot write occupancy {value} in {} mode: {why}",
            meta.mode.as_str()
        ))
    };
    let (lo, hi) = (meta.free_thresh, meta.occupied_thresh);
    Ok(match meta.mode {
        MapMode::Raw => (if value == UNKNOWN { 255 } else { value as u8 }, 255),
        MapMode::Trinary => {
            let free_int = (lo * 100.0).round_ties_even() as i32;
            let occ_int = (hi * 100.0).round_ties_even() as i32;
            let v = value as i32;
            if value == UNKNOWN || (v > free_int && v < occ_int) {
                // nav2's 205 where the thresholds read it back as unknown, else their midpoint.
                let g = if (lo..=hi).contains(&(1.0 - 205.0 / 255.0)) && !meta.negate {
                    205
                } else {
                    from_occ(0.5 * (lo + hi))
                };
                (g, 255)
            } else if v <= free_int {
                if lo <= 0.0 {
                    return Err(unwritable(format!(
                        "free_thresh {lo} leaves no grey that reads as free"
                    )));
                }
                (from_occ(0.0), 255)
            } else {
                if hi >= 1.0 {
                    return Err(unwritable(format!(
                        "occupied_thresh {hi} leaves no grey that reads as occupied"
                    )));
                }
                (from_occ(1.0), 255)
            }
        }
        MapMode::Scale => {
            if value == UNKNOWN {
                (from_occ(0.5 * (lo + hi)), 0)
            } else {
                (from_occ(lo + value as f64 / 100.0 * (hi - lo)), 255)
            }
        }
    })
}

/// Writes `grid` as `meta.image` (PGM or PNG by extension) and the YAML at `yaml_path`,
/// with `meta.image` written relative to the YAML's folder when it lies inside it.
/// `extra` is appended to the YAML (amg's own keys, which map_server ignores).
pub fn write(yaml_path: &Path, meta: &MapYaml, grid: &OccupancyGrid, extra: &str) -> Result<()> {
    if meta.origin[2] != 0.0 {
        return Err(Error::InvalidArgument(
            "amg writes axis-aligned maps only (yaw 0)".into(),
        ));
    }
    if meta.mode == MapMode::Scale && meta.occupied_thresh - meta.free_thresh <= 100.0 / 255.0 {
        return Err(Error::InvalidArgument(format!(
            "scale mode needs occupied_thresh − free_thresh > 100/255 to keep 101 levels apart, got {} − {}",
            meta.occupied_thresh, meta.free_thresh
        )));
    }
    let is_png = meta
        .image
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let need_alpha = meta.mode == MapMode::Scale && grid.data().contains(&UNKNOWN);
    if need_alpha && !is_png {
        return Err(Error::InvalidArgument(format!(
            "{}: scale mode marks unknown cells as transparent, which needs a .png image",
            meta.image.display()
        )));
    }
    let mut table = [(0u8, 0u8); 102];
    for v in -1..=100i8 {
        table[(v + 1) as usize] = encode(meta, v)?;
    }
    let (w, h) = (grid.spec().width() as u32, grid.spec().height() as u32);
    let px = |v: i8| table[(v + 1) as usize];
    if need_alpha {
        let buf: Vec<u8> = grid
            .data()
            .iter()
            .flat_map(|v| {
                let (g, a) = px(*v);
                [g, a]
            })
            .collect();
        image::GrayAlphaImage::from_raw(w, h, buf)
            .ok_or_else(|| Error::InvalidArgument("image buffer does not match the grid".into()))?
            .save(&meta.image)
            .map_err(|e| image_error(&meta.image, e))?;
    } else {
        let buf: Vec<u8> = grid.data().iter().map(|v| px(*v).0).collect();
        super::write_grey(&meta.image, w, h, &buf)?;
    }
    write_yaml(yaml_path, meta, extra)
}

/// A number as YAML that reads back as the same number: as Rust writes it (`0.05`, `-12`)
/// where that is a float or an integer within i64, in exponent form (`-9.223372036854776e18`)
/// where it would be an integer literal beyond i64, which YAML readers refuse or round
/// (found by the `map_server` fuzz target: an origin of −2⁶³ m written, then refused).
fn yaml_number(v: f64) -> String {
    let text = v.to_string();
    if text.contains(['.', 'e', 'N', 'i']) || v.abs() < 9.2e18 {
        text
    } else {
        format!("{v:e}")
    }
}

/// Writes the map_server YAML for an image already written.
pub fn write_yaml(yaml_path: &Path, meta: &MapYaml, extra: &str) -> Result<()> {
    let dir = yaml_path.parent().unwrap_or(Path::new(""));
    let image = meta.image.strip_prefix(dir).unwrap_or(&meta.image);
    let text = format!(
        "image: {}\nmode: {}\nresolution: {}\norigin: [{}, {}, {}]\nnegate: {}\noccupied_thresh: {}\nfree_thresh: {}\n{extra}",
        serde_yaml_ng::to_string(&image.to_string_lossy())
            .map_err(|e| Error::InvalidArgument(e.to_string()))?
            .trim_end(),
        meta.mode.as_str(),
        yaml_number(meta.resolution),
        yaml_number(meta.origin[0]),
        yaml_number(meta.origin[1]),
        yaml_number(meta.origin[2]),
        u8::from(meta.negate),
        yaml_number(meta.occupied_thresh),
        yaml_number(meta.free_thresh),
    );
    std::fs::write(yaml_path, text).map_err(|e| Error::io(yaml_path, e))
}
