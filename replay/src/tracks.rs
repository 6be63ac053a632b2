//! Pedestrian tracks: the ETH/UCY benchmark files (`frame  ped_id  x  y`, whitespace
//! separated, metres on the ground plane, sorted by frame), read as a sequence of frames
//! in time with each pedestrian's position, for replaying real crowds through a session.

use amg_engine::formats::read_text;
use amg_engine::{Error, Result};
use std::path::Path;

/// The largest frame number read: 2⁵³, the last of the whole numbers an f64 holds exactly.
const MAX_FRAME: f64 = 9_007_199_254_740_992.0;

/// One annotated frame: its time and the pedestrians in view.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The frame number in the file.
    pub frame: i64,
    /// Seconds from the first frame.
    pub t: f64,
    /// `(pedestrian id, [x, y])` in metres.
    pub people: Vec<(u32, [f64; 2])>,
}

/// A recording: its frames in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracks {
    /// Seconds between consecutive annotated frames.
    pub dt: f64,
    /// The frames, in order.
    pub frames: Vec<Frame>,
}

impl Tracks {
    /// Reads a tracks file whose annotated frames are `dt` seconds apart (0.4 s for UCY,
    /// hotel and `eth_native.txt`; `SOURCES.md` beside the data says which). Every row
    /// that is not four numbers, a frame number that goes back, or a pedestrian twice in a
    /// frame is an error naming its line.
    pub fn read(path: &Path, dt: f64) -> Result<Tracks> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "the time between frames must be positive, got {dt}"
            )));
        }
        let text = read_text(path)?;
        let mut frames: Vec<Frame> = Vec::new();
        for (k, line) in text.lines().enumerate() {
            let n = k + 1;
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.is_empty() {
                continue;
            }
            let bad = |what: &str| Error::format(path, Some(n), what.to_string());
            if fields.len() != 4 {
                return Err(bad(&format!(
                    "{} fields; a row is `frame ped_id x y`",
                    fields.len()
                )));
            }
            let num = |i: usize, name: &str| -> Result<f64> {
                fields[i]
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(&format!("{name} is `{}`, not a number", fields[i])))
            };
            let frame = num(0, "frame")?;
            let id = num(1, "ped_id")?;
            if frame.fract() != 0.0 || id.fract() != 0.0 || id < 0.0 {
                return Err(bad("frame and ped_id must be whole numbers"));
            }
            // Whole numbers a float holds exactly (so that frames a step apart stay a step
            // apart, and their differences fit), and ids that fit the u32 they are kept in.
            if frame.abs() > MAX_FRAME || id > f64::from(u32::MAX) {
                return Err(bad(&format!(
                    "frame {} or ped_id {} is out of range (|frame| ≤ 2⁵³, ped_id < 2³²)",
                    fields[0], fields[1]
                )));
            }
            let (frame, id) = (frame as i64, id as u32);
            let p = [num(2, "x")?, num(3, "y")?];
            match frames.last_mut() {
                Some(f) if f.frame == frame => {
                    if f.people.iter().any(|(i, _)| *i == id) {
                        return Err(bad(&format!("pedestrian {id} twice in frame {frame}")));
                    }
                    f.people.push((id, p));
                }
                Some(f) if f.frame > frame => {
                    return Err(bad(&format!(
                        "frame {frame} after frame {}: the rows must be sorted by frame",
                        f.frame
                    )));
                }
                _ => {
                    frames.push(Frame {
                        frame,
                        t: 0.0,
                        people: vec![(id, p)],
                    });
                }
            }
        }
        if frames.is_empty() {
            return Err(Error::format(path, None, "no rows"));
        }
        // Annotated frames are `step` frame numbers apart, the most common difference
        // (gaps where nobody is in view are longer; a few annotations sit a frame off).
        let mut diffs: Vec<i64> = frames.windows(2).map(|w| w[1].frame - w[0].frame).collect();
        diffs.sort_unstable();
        let mut step = 1i64;
        let mut best = 0usize;
        for run in diffs.chunk_by(|a, b| a == b) {
            if run.len() > best {
                best = run.len();
                step = run[0];
            }
        }
        let step = step.max(1) as f64;
        let f0 = frames[0].frame as f64;
        for f in &mut frames {
            f.t = (f.frame as f64 - f0) / step * dt;
        }
        Ok(Tracks { dt, frames })
    }

    /// The recording's length, seconds (first to last frame).
    pub fn duration(&self) -> f64 {
        self.frames.last().map_or(0.0, |f| f.t)
    }

    /// How many rows (pedestrian positions) the recording holds.
    pub fn rows(&self) -> usize {
        self.frames.iter().map(|f| f.people.len()).sum()
    }

    /// How many distinct pedestrians it holds.
    pub fn pedestrians(&self) -> usize {
        let mut ids: Vec<u32> = self
            .frames
            .iter()
            .flat_map(|f| f.people.iter().map(|(i, _)| *i))
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    }

    /// The extent of every position, `[x0, x1, y0, y1]`.
    pub fn extent(&self) -> [f64; 4] {
        let mut e = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for (_, p) in self.frames.iter().flat_map(|f| &f.people) {
            e = [
                e[0].min(p[0]),
                e[1].max(p[0]),
                e[2].min(p[1]),
                e[3].max(p[1]),
            ];
        }
        e
    }
}
