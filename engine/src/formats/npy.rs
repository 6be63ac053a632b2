//! `.npy` arrays of shape (height, width), through the `npyz` crate: f32 and f64 read
//! (little or big endian, C or Fortran order), f64 or f32 written in C order.

use super::create;
use crate::{Error, Result, memory};
use std::path::Path;

/// Reads a 2-D float array; returns `(height, width, row-major values)`.
pub fn read(path: &Path) -> Result<(usize, usize, Vec<f64>)> {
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
