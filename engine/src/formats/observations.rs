//! The observations CSV: a header, then one answer a row. Required columns `x,y,label`
//! (metres; label `crowd|free|1|0|unknown`, case-insensitive); optional
//! `t,yaw,layer,weight,image,raw`, in any order. Other columns are ignored. `unknown`
//! answers are kept (and written back) but never fitted. `weight` (default 1, > 0) divides
//! the noise variance of that answer.

use super::{create, csv_error, csv_reader, required_columns};
use crate::observation::{Label, Observation};
use crate::{Error, Result};
use std::path::Path;

/// The columns, in the order amg writes them (the one schema of every observations file
/// amg writes: `amg label`'s output, `amg live`'s journal, [`write()`]).
pub const COLUMNS: [&str; 9] = [
    "x", "y", "label", "t", "yaw", "layer", "weight", "image", "raw",
];

/// An observation's fields in [`COLUMNS`] order, empty where a value is absent.
pub fn record(o: &Observation) -> [String; 9] {
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    [
        o.x.to_string(),
        o.y.to_string(),
        o.label.as_str().to_string(),
        opt(o.t),
        opt(o.yaw),
        o.layer.clone().unwrap_or_default(),
        o.weight.to_string(),
        o.image.clone().unwrap_or_default(),
        o.raw.clone().unwrap_or_default(),
    ]
}

/// CSV text of one row of fields (quoted as needed), ending in a newline: what a writer
/// that appends row by row (and flushes each) writes.
pub fn line_bytes<S: AsRef<[u8]>>(fields: &[S]) -> Vec<u8> {
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    // Writing to memory cannot fail.
    let _ = w.write_record(fields);
    w.into_inner().unwrap_or_default()
}

/// Reads an observations CSV. Every malformed row is an error naming its line.
pub fn read(path: &Path) -> Result<Vec<Observation>> {
    let mut rdr = csv_reader(path)?;
    let csv_err = |e: csv::Error| csv_error(path, e);
    let headers = rdr.headers().map_err(csv_err)?.clone();
    required_columns(path, &headers, &COLUMNS[..3])?;
    let col = |name: &str| headers.iter().position(|h| h.eq_ignore_ascii_case(name));
    let idx: Vec<Option<usize>> = COLUMNS.iter().map(|c| col(c)).collect();
    let mut out = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(csv_err)?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let field = |k: usize| idx[k].and_then(|i| rec.get(i)).filter(|s| !s.is_empty());
        let number = |k: usize| -> Result<Option<f64>> {
            match field(k) {
                None => Ok(None),
                Some(s) => match s.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(Some(v)),
                    Ok(_) => Err(Error::format(
                        path,
                        Some(line),
                        format!("{} is `{s}`, not a finite number", COLUMNS[k]),
                    )),
                    Err(_) => Err(Error::format(
                        path,
                        Some(line),
                        format!("{} is `{s}`, not a number", COLUMNS[k]),
                    )),
                },
            }
        };
        let required = |k: usize| -> Result<f64> {
            number(k)?
                .ok_or_else(|| Error::format(path, Some(line), format!("{} is empty", COLUMNS[k])))
        };
        let x = required(0)?;
        let y = required(1)?;
        let label_text = field(2).unwrap_or("");
        let label = Label::parse(label_text).ok_or_else(|| {
            Error::format(
                path,
                Some(line),
                format!("label is `{label_text}`, not crowd, free, 1, 0 or unknown"),
            )
        })?;
        let weight = number(6)?.unwrap_or(1.0);
        if weight <= 0.0 {
            return Err(Error::format(
                path,
                Some(line),
                format!("weight is {weight}; it must be positive"),
            ));
        }
        out.push(Observation {
            x,
            y,
            label,
            t: number(3)?,
            yaw: number(4)?,
            layer: field(5).map(str::to_string),
            weight,
            image: field(7).map(str::to_string),
            raw: field(8).map(str::to_string),
            line,
        });
    }
    Ok(out)
}

/// Writes observations with every column, empty where a value is absent.
pub fn write(path: &Path, obs: &[Observation]) -> Result<()> {
    let mut w = csv::Writer::from_writer(create(path)?);
    let err = |e: csv::Error| Error::format(path, None, format!("cannot write: {e}"));
    w.write_record(COLUMNS).map_err(err)?;
    for o in obs {
        w.write_record(record(o)).map_err(err)?;
    }
    w.flush().map_err(|e| Error::io(path, e))
}
