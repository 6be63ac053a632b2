//! Moving AI `.map` files: `type octile` / `height H` / `width W` / `map`, then H rows of W
//! characters; CRLF or LF. `.` `G` `S` are passable; `@` `O` `T` `W` are blocked. Row 0 is
//! the top row, as in the grid convention; x is the column.

use super::{FREE, OCCUPIED, OccupancyGrid, create, read_text};
use crate::{Error, GridSpec, Result, memory};
use std::io::Write;
use std::path::Path;

/// Reads a `.map` with `resolution`-metre cells and the origin at (0, 0).
pub fn read(path: &Path, resolution: f64) -> Result<OccupancyGrid> {
    let text = read_text(path)?;
    let mut lines = text
        .split('\n')
        .map(|l| l.strip_suffix('\r').unwrap_or(l))
        .enumerate();
    let mut header = |want: &str| -> Result<String> {
        let (i, line) = lines.next().ok_or_else(|| {
            Error::format(
                path,
                None,
                format!("file ends before the `{want}` header line"),
            )
        })?;
        let mut parts = line.split_whitespace();
        match (parts.next(), parts.next()) {
            (Some(k), v) if k == want => Ok(v.unwrap_or("").to_string()),
            _ => Err(Error::format(
                path,
                Some(i + 1),
                format!("expected `{want}`, found `{line}`"),
            )),
        }
    };
    let kind = header("type")?;
    if kind != "octile" {
        return Err(Error::format(
            path,
            Some(1),
            format!("map type `{kind}` is not supported (only `octile`)"),
        ));
    }
    let parse_dim = |s: String, line: usize, what: &str| -> Result<usize> {
        s.parse::<usize>().ok().filter(|v| *v > 0).ok_or_else(|| {
            Error::format(
                path,
                Some(line),
                format!("{what} `{s}` is not a positive integer"),
            )
        })
    };
    let height = parse_dim(header("height")?, 2, "height")?;
    let width = parse_dim(header("width")?, 3, "width")?;
    header("map")?;
    // Each cell is a byte of the file: a header that promises more is refused before any
    // allocation it asks for (a 9-byte `.map` cannot ask for gigabytes).
    let cells = width as u128 * height as u128;
    if cells > text.len() as u128 {
        return Err(Error::format(
            path,
            Some(3),
            format!(
                "the header says {width}×{height} cells; the file has {} bytes",
                text.len()
            ),
        ));
    }
    memory::check(format!("a {width}×{height} Moving AI map"), cells)?;
    let mut data = Vec::with_capacity(width * height);
    for row in 0..height {
        let (i, line) = lines.next().ok_or_else(|| {
            Error::format(
                path,
                None,
                format!("file ends after {row} of {height} map rows"),
            )
        })?;
        if line.len() != width {
            return Err(Error::format(
                path,
                Some(i + 1),
                format!(
                    "map row {row} has {} characters, the header says width {width}",
                    line.len()
                ),
            ));
        }
        for (col, ch) in line.bytes().enumerate() {
            data.push(match ch {
                b'.' | b'G' | b'S' => FREE,
                b'@' | b'O' | b'T' | b'W' => OCCUPIED,
                other => {
                    return Err(Error::format(
                        path,
                        Some(i + 1),
                        format!(
                            "cell (row {row}, col {col}) is `{}`, not one of . G S @ O T W",
                            other as char
                        ),
                    ));
                }
            });
        }
    }
    OccupancyGrid::new(GridSpec::new(width, height, resolution, [0.0, 0.0])?, data)
}

/// Writes a `.map` (LF line endings): free cells as `.`, every other cell as `@`.
pub fn write(path: &Path, grid: &OccupancyGrid) -> Result<()> {
    let (w, h) = (grid.spec().width(), grid.spec().height());
    let mut out = create(path)?;
    let io = |e| Error::io(path, e);
    write!(out, "type octile\nheight {h}\nwidth {w}\nmap\n").map_err(io)?;
    for row in grid.data().chunks(w) {
        let line: Vec<u8> = row
            .iter()
            .map(|v| if *v == FREE { b'.' } else { b'@' })
            .collect();
        out.write_all(&line).map_err(io)?;
        out.write_all(b"\n").map_err(io)?;
    }
    out.flush().map_err(io)
}
