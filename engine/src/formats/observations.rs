//! The observations CSV: a header, then one answer a row. Required columns `x,y,label`
//! (metres; label `crowd|free|1|0|unknown`, case-insensitive); optional
//! `t,yaw,layer,weight,image,raw`, in any order. Other columns are ignored. `unknown`
//! answers are kept (and written back) but never fitted. `weight` (default 1, > 0) divides
//! the noise variance of that answer.

use super::{create, csv_error, csv_reader, required_columns};
use crate::{Error, Result};
use std::path::Path;

/// What the VLM answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// A crowd: 1.
    Crowd,
    /// No crowd: 0.
    Free,
    /// No usable answer: not fitted.
    Unknown,
}

impl Label {
    /// Parses `crowd|free|1|0|unknown`, case-insensitive.
    pub fn parse(s: &str) -> Option<Label> {
        match s.trim().to_ascii_lowercase().as_str() {
            "crowd" | "1" => Some(Label::Crowd),
            "free" | "0" => Some(Label::Free),
            "unknown" => Some(Label::Unknown),
            _ => None,
        }
    }

    /// The regression target: 1, 0, or `None` for unknown.
    pub fn value(&self) -> Option<f64> {
        match self {
            Label::Crowd => Some(1.0),
            Label::Free => Some(0.0),
            Label::Unknown => None,
        }
    }

    /// The name written to the CSV.
    pub fn as_str(&self) -> &'static str {
        match self {
            Label::Crowd => "crowd",
            Label::Free => "free",
            Label::Unknown => "unknown",
        }
    }
}

/// One pose-stamped answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// The answer.
    pub label: Label,
    /// Time, seconds.
    pub t: Option<f64>,
    /// Heading, radians.
    pub yaw: Option<f64>,
    /// The layer it belongs to.
    pub layer: Option<String>,
    /// Divides the noise variance; 1 by default.
    pub weight: f64,
    /// The camera frame it came from.
    pub image: Option<String>,
    /// The model's raw answer.
    pub raw: Option<String>,
    /// The 1-based line of the CSV it was read from (0 when made in code).
    pub line: usize,
}

impl Observation {
    /// An observation at (x, y) with a label value of 1 (crowd) or otherwise 0 (free).
    pub fn new(x: f64, y: f64, value: f64) -> Self {
        Observation {
            x,
            y,
            label: if value >= 0.5 {
                Label::Crowd
            } else {
                Label::Free
            },
            t: None,
            yaw: None,
            layer: None,
            weight: 1.0,
            image: None,
            raw: None,
            line: 0,
        }
    }
}

const COLUMNS: [&str; 9] = [
    "x", "y", "label", "t", "yaw", "layer", "weight", "image", "raw",
];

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
    let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    for o in obs {
        w.write_record([
            o.x.to_string(),
            o.y.to_string(),
            o.label.as_str().to_string(),
            opt(o.t),
            opt(o.yaw),
            o.layer.clone().unwrap_or_default(),
            o.weight.to_string(),
            o.image.clone().unwrap_or_default(),
            o.raw.clone().unwrap_or_default(),
        ])
        .map_err(err)?;
    }
    w.flush().map_err(|e| Error::io(path, e))
}
