//! `.npy` arrays of shape (height, width), through the `npyz` crate: f32 and f64 read
//! (little or big endian, C or Fortran order), f64 or f32 written in C order.

use super::create;
use crate::{Error, Result, memory};
use std::path::Path;

/// Reads a 2-D float array; returns `(height, width, row-major values)`.
pub fn read(path: &Path) -> Result<(usize, usize, Vec<f64>)> {
    check_header(path)?;
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let npy = npyz::NpyFile::new(std::io::BufReader::new(file))
        .map_err(|e| Error::format(path, None, format!("not a .npy file: {e}")))?;
    let shape = npy.shape().to_vec();
    let [h, w] = shape[..] else {
        return Err(Error::format(
            path,
            None,
            format!("expected a 2-D array (height, width), got shape {shape:?}"),
        ));
    };
    let (h, w) = (h as usize, w as usize);
    let fortran = npy.order() == npyz::Order::Fortran;
    memory::check(
        format!("the {h}×{w} array {}", path.display()),
        h as u128 * w as u128 * 16,
    )?;
    let dtype = npy.dtype();
    let bad = |e: std::io::Error| Error::format(path, None, format!("cannot read the data: {e}"));
    let values: Vec<f64> = match &dtype {
        npyz::DType::Plain(ts) if ts.to_string().ends_with("f8") => {
            npy.into_vec::<f64>().map_err(bad)?
        }
        // Widened as read: no f32 copy beside the f64 one.
        npyz::DType::Plain(ts) if ts.to_string().ends_with("f4") => npy
            .data::<f32>()
            .map_err(|e| bad(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))?
            .map(|v| v.map(f64::from))
            .collect::<std::io::Result<Vec<f64>>>()
            .map_err(bad)?,
        other => {
            return Err(Error::format(
                path,
                None,
                format!("dtype {} is not f4 or f8", other.descr()),
            ));
        }
    };
    if values.len() != h * w {
        return Err(Error::format(
            path,
            None,
            format!("{} values for shape ({h}, {w})", values.len()),
        ));
    }
    let values = if fortran {
        (0..h * w).map(|i| values[(i % w) * h + i / w]).collect()
    } else {
        values
    };
    Ok((h, w, values))
}

/// The deepest nesting of brackets a header may have: its dict (1), the shape's tuple (2),
/// and a structured dtype's list of tuples (4), with room.
const MAX_HEADER_DEPTH: usize = 8;

/// Checks the header's text for what npyz cannot be trusted with (both found by the `npy`
/// fuzz target): brackets nested deeper than [`MAX_HEADER_DEPTH`], which its parser takes
/// time exponential in (20 levels in a 124-byte file: 44 s); and a `shape` whose element
/// count could overflow a u64, which it multiplies unchecked (a panic where overflow
/// checks are on, a wrong count where they are off). A scan, not a parse: a shape written
/// with more than 19 digits in all (in any base, any separators) is refused, which no array
/// that fits in memory needs; anything else is left to npyz, which says what is wrong.
fn check_header(path: &Path) -> Result<()> {
    use std::io::Read;
    let mut head = Vec::with_capacity(1 << 12);
    std::fs::File::open(path)
        .and_then(|f| f.take(1 << 16).read_to_end(&mut head))
        .map_err(|e| Error::io(path, e))?;
    let Some(text) = head
        .strip_prefix(b"\x93NUMPY")
        .and_then(|rest| rest.get(4..))
        .map(String::from_utf8_lossy)
    else {
        return Ok(());
    };
    let (mut depth, mut deepest, mut quote, mut escaped) = (0usize, 0usize, None, false);
    for c in text.chars() {
        match (quote, c) {
            (Some(_), _) if escaped => escaped = false,
            (Some(_), '\\') => escaped = true,
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '\'' | '"') => quote = Some(c),
            (None, '(' | '[' | '{') => {
                depth += 1;
                deepest = deepest.max(depth);
            }
            (None, ')' | ']' | '}') => depth = depth.saturating_sub(1),
            (None, '\n') => break,
            _ => {}
        }
    }
    if deepest > MAX_HEADER_DEPTH {
        return Err(Error::format(
            path,
            None,
            format!(
                "the header nests brackets {deepest} deep; a .npy header is a dict of descr, fortran_order and shape"
            ),
        ));
    }
    let Some(rest) = text.find("shape").map(|i| &text[i..]) else {
        return Ok(());
    };
    let Some(open) = rest.find(['(', '[']) else {
        return Ok(());
    };
    let close = rest[open..]
        .find([')', ']'])
        .map_or(rest.len(), |c| open + c + 1);
    let shape = &rest[open..close];
    if shape.chars().filter(char::is_ascii_alphanumeric).count() > 19 {
        return Err(Error::format(
            path,
            None,
            format!(
                "shape {shape} has more elements than a 64-bit count holds, or than any array amg reads"
            ),
        ));
    }
    Ok(())
}

/// Writes a (height, width) f64 array in C order.
pub fn write(path: &Path, height: usize, width: usize, values: &[f64]) -> Result<()> {
    write_as(path, height, width, values.iter().copied())
}

/// Writes a (height, width) array as f32 in C order; returns the largest rounding,
/// `max |v − f32(v)|`.
pub fn write_f32(path: &Path, height: usize, width: usize, values: &[f64]) -> Result<f64> {
    let mut rounding: f64 = 0.0;
    write_as(
        path,
        height,
        width,
        values.iter().map(|&v| {
            let f = v as f32;
            rounding = rounding.max((v - f64::from(f)).abs());
            f
        }),
    )?;
    Ok(rounding)
}

fn write_as<T: npyz::AutoSerialize>(
    path: &Path,
    height: usize,
    width: usize,
    values: impl ExactSizeIterator<Item = T>,
) -> Result<()> {
    use npyz::WriterBuilder;
    assert_eq!(
        values.len(),
        height * width,
        "array size does not match its shape"
    );
    let io = |e| Error::io(path, e);
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[height as u64, width as u64])
        .writer(create(path)?)
        .begin_nd()
        .map_err(io)?;
    w.extend(values).map_err(io)?;
    w.finish().map_err(io)
}
