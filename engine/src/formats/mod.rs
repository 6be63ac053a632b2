//! File formats, read and written, all in the grid convention of [`crate::grid`]:
//! map_server YAML + PGM/PNG, Moving AI `.map`, the observations CSV, and float layers as
//! `.npy` beside a YAML that names their grid.

pub mod layer;
pub mod map_server;
pub mod movingai;
pub mod npy;
pub mod observations;

use crate::{Error, GridSpec, Result};
use std::path::Path;

/// An occupancy grid with nav2's values: −1 unknown, 0 free … 100 occupied; row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    spec: GridSpec,
    data: Vec<i8>,
}

/// The value of an unknown cell.
pub const UNKNOWN: i8 = -1;
/// The value of a free cell.
pub const FREE: i8 = 0;
/// The value of an occupied cell.
pub const OCCUPIED: i8 = 100;

impl OccupancyGrid {
    /// A grid from its spec and row-major values (−1 or 0..=100).
    pub fn new(spec: GridSpec, data: Vec<i8>) -> Result<Self> {
        if data.len() != spec.cells() {
            return Err(Error::InvalidArgument(format!(
                "{} values for a {}×{} grid",
                data.len(),
                spec.width(),
                spec.height()
            )));
        }
        if let Some(i) = data.iter().position(|v| *v < -1 || *v > 100) {
            return Err(Error::InvalidArgument(format!(
                "cell (row {}, col {}) has value {}; occupancy is -1 or 0..=100",
                i / spec.width(),
                i % spec.width(),
                data[i]
            )));
        }
        Ok(OccupancyGrid { spec, data })
    }

    /// A map of axis-aligned blocks: cells whose centre lies within `border` metres of the
    /// grid's edge or inside one of `blocks` (`[x0, y0, x1, y1]`, metres, edges included)
    /// are occupied, the rest free.
    pub fn from_blocks(spec: GridSpec, border: f64, blocks: &[[f64; 4]]) -> Self {
        let [ox, x1, oy, y1] = spec.extent();
        let mut data = vec![FREE; spec.cells()];
        for r in 0..spec.height() {
            for c in 0..spec.width() {
                let [x, y] = spec.cell_center(r, c);
                let edge = x < ox + border || y < oy + border || x > x1 - border || y > y1 - border;
                if edge
                    || blocks
                        .iter()
                        .any(|b| x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3])
                {
                    data[spec.index(r, c)] = OCCUPIED;
                }
            }
        }
        OccupancyGrid { spec, data }
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Row-major values.
    pub fn data(&self) -> &[i8] {
        &self.data
    }

    /// The value at (row, col).
    pub fn get(&self, row: usize, col: usize) -> i8 {
        self.data[self.spec.index(row, col)]
    }

    /// Number of free cells (value 0).
    pub fn free_cells(&self) -> usize {
        self.data.iter().filter(|v| **v == FREE).count()
    }
}

/// Reads a geometric map: map_server YAML (`.yaml`/`.yml`) or Moving AI (`.map`, 1 m cells).
pub fn read_geometric_map(path: &Path) -> Result<OccupancyGrid> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("map") => movingai::read(path, 1.0),
        Some("yaml") | Some("yml") => map_server::read(path),
        _ => Err(Error::format(
            path,
            None,
            "unknown map format: expected a map_server .yaml or a Moving AI .map",
        )),
    }
}

/// Reads a whole file into a string, naming the file on failure.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        Error::format(
            path,
            None,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// Opens a CSV with a header row: fields trimmed, lines starting with `#` skipped.
pub fn csv_reader(path: &Path) -> Result<csv::Reader<std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    Ok(csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(std::io::BufReader::new(file)))
}

/// A CSV reader's error as the engine's, naming the file and line.
pub fn csv_error(path: &Path, e: csv::Error) -> Error {
    let line = e.position().map(|p| p.line() as usize);
    match e.into_kind() {
        csv::ErrorKind::Io(io) => Error::io(path, io),
        csv::ErrorKind::Utf8 { err, .. } => {
            Error::format(path, line, format!("not UTF-8 text: {err}"))
        }
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => Error::format(
            path,
            line,
            format!("{len} fields, the header has {expected_len}"),
        ),
        other => Error::format(path, line, format!("{other:?}")),
    }
}

/// The header's index of each required column (case-insensitive), or an error naming the
/// first missing one, the required set and the header as found.
pub fn required_columns(
    path: &Path,
    headers: &csv::StringRecord,
    want: &[&str],
) -> Result<Vec<usize>> {
    want.iter()
        .map(|c| {
            headers
                .iter()
                .position(|h| h.eq_ignore_ascii_case(c))
                .ok_or_else(|| {
                    Error::format(
                        path,
                        Some(1),
                        format!(
                            "the header has no `{c}` column (required: {}; found: {})",
                            want.join(","),
                            headers.iter().collect::<Vec<_>>().join(",")
                        ),
                    )
                })
        })
        .collect()
}

/// Creates a file for writing, naming it on failure.
pub(crate) fn create(path: &Path) -> Result<std::io::BufWriter<std::fs::File>> {
    std::fs::File::create(path)
        .map(std::io::BufWriter::new)
        .map_err(|e| Error::io(path, e))
}

/// Writes an 8-bit grey image: binary PGM (`P5`) when `path` ends in `.pgm`, as nav2's
/// map_saver writes and as every PGM reader opens (Pillow, ROS 1's map_server through
/// SDL_image, which read P1–P6 and not the `image` crate's default PAM `P7`); PNG
/// otherwise.
pub fn write_grey(path: &Path, width: u32, height: u32, data: &[u8]) -> Result<()> {
    use image::codecs::pnm::{PnmEncoder, PnmSubtype, SampleEncoding};
    use image::{ExtendedColorType, ImageEncoder};
    if data.len() != width as usize * height as usize {
        return Err(Error::InvalidArgument(format!(
            "{}: {} bytes for a {width}×{height} image",
            path.display(),
            data.len()
        )));
    }
    let is_pgm = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("pgm"));
    let err = |e: image::ImageError| Error::format(path, None, format!("cannot write: {e}"));
    if is_pgm {
        let mut out = create(path)?;
        PnmEncoder::new(&mut out)
            .with_subtype(PnmSubtype::Graymap(SampleEncoding::Binary))
            .write_image(data, width, height, ExtendedColorType::L8)
            .map_err(err)?;
        std::io::Write::flush(&mut out).map_err(|e| Error::io(path, e))
    } else {
        image::save_buffer_with_format(
            path,
            data,
            width,
            height,
            ExtendedColorType::L8,
            image::ImageFormat::Png,
        )
        .map_err(err)
    }
}
