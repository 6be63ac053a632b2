//! The recorded run: camera frames and the robot's poses, the pose at each frame's time,
//! and the frames chosen every so many metres of travel.

use amg_engine::formats::{csv_error, csv_reader, required_columns};
use amg_engine::{Error, Result};
use std::path::{Path, PathBuf};

/// A pose: time (s), position (m), heading (rad, counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Seconds.
    pub t: f64,
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians.
    pub yaw: f64,
}

impl Pose {
    /// The point `d` metres ahead along the heading: where an answer is placed.
    pub fn ahead(&self, d: f64) -> [f64; 2] {
        [self.x + d * self.yaw.cos(), self.y + d * self.yaw.sin()]
    }
}

/// A camera frame: its time and image file.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Seconds.
    pub t: f64,
    /// The image file (as resolved on disk).
    pub path: PathBuf,
    /// The image as named in the input (the frames CSV's `image`, or the file name), and
    /// as written to the observations CSV.
    pub name: String,
    /// Where the frame was listed: `file:line`, or the image's path for a folder.
    pub source: String,
}

/// A frame chosen for labelling, at its interpolated pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Chosen {
    /// The frame.
    pub frame: Frame,
    /// The robot's pose at the frame's time.
    pub pose: Pose,
    /// Where the answer is placed: the pose moved `look_ahead` metres along its heading.
    pub at: [f64; 2],
    /// Metres travelled since the first pose.
    pub travelled: f64,
}

fn number(path: &Path, line: usize, name: &str, s: Option<&str>) -> Result<f64> {
    let s = s
        .filter(|s| !s.is_empty())
        .ok_or_else(|| Error::format(path, Some(line), format!("`{name}` is empty")))?;
    let v: f64 = s
        .parse()
        .map_err(|_| Error::format(path, Some(line), format!("`{name}` is not a number: {s:?}")))?;
    if !v.is_finite() {
        return Err(Error::format(
            path,
            Some(line),
            format!("`{name}` is not finite: {s:?}"),
        ));
    }
    Ok(v)
}

/// Times must rise strictly: an error naming the first line that does not.
fn check_order(path: &Path, what: &str, times: &[(f64, usize)]) -> Result<()> {
    for w in times.windows(2) {
        let ((t0, l0), (t1, l1)) = (w[0], w[1]);
        if t1 == t0 {
            return Err(Error::format(
                path,
                Some(l1),
                format!("duplicate {what} time {t1} (also on line {l0})"),
            ));
        }
        if t1 < t0 {
            return Err(Error::format(
                path,
                Some(l1),
                format!("{what} times are not sorted: {t1} after {t0} on line {l0}"),
            ));
        }
    }
    Ok(())
}

/// Reads a poses CSV (`t,x,y,yaw`; metres, radians; times strictly rising).
pub fn read_poses(path: &Path) -> Result<Vec<Pose>> {
    let mut rdr = csv_reader(path)?;
    let headers = rdr.headers().map_err(|e| csv_error(path, e))?.clone();
    let idx = required_columns(path, &headers, &["t", "x", "y", "yaw"])?;
    let mut poses = Vec::new();
    let mut lines = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| csv_error(path, e))?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let get = |k: usize, name: &str| number(path, line, name, rec.get(idx[k]));
        let pose = Pose {
            t: get(0, "t")?,
            x: get(1, "x")?,
            y: get(2, "y")?,
            yaw: get(3, "yaw")?,
        };
        lines.push((pose.t, line));
        poses.push(pose);
    }
    if poses.len() < 2 {
        return Err(Error::format(
            path,
            None,
            format!("{} poses; a run needs at least two", poses.len()),
        ));
    }
    check_order(path, "pose", &lines)?;
    Ok(poses)
}

/// Reads a frames CSV (`t,image`; image paths relative to the CSV's folder; times strictly
/// rising).
pub fn read_frames(path: &Path) -> Result<Vec<Frame>> {
    let mut rdr = csv_reader(path)?;
    let headers = rdr.headers().map_err(|e| csv_error(path, e))?.clone();
    let idx = required_columns(path, &headers, &["t", "image"])?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut frames = Vec::new();
    let mut lines = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| csv_error(path, e))?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let t = number(path, line, "t", rec.get(idx[0]))?;
        let name = rec.get(idx[1]).unwrap_or("").to_string();
        if name.is_empty() {
            return Err(Error::format(path, Some(line), "`image` is empty"));
        }
        lines.push((t, line));
        frames.push(Frame {
            t,
            path: dir.join(&name),
            name,
            source: format!("{}:{line}", path.display()),
        });
    }
    if frames.is_empty() {
        return Err(Error::format(path, None, "no frames"));
    }
    check_order(path, "frame", &lines)?;
    Ok(frames)
}

/// The image files of a folder (`.jpg`, `.jpeg`, `.png`), each timed by the last number in
/// its name (`1700000123.250.jpg`, `frame_0042_17.5.png`), sorted by time. A name without
/// a number, or two images of one time, is an error naming the file.
pub fn read_frame_folder(dir: &Path) -> Result<Vec<Frame>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut frames = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("jpg" | "jpeg" | "png")) {
            continue;
        }
        let name = entry.file_name().to_string_lossy().into_owned();
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let t = last_number(&stem).ok_or_else(|| {
            Error::format(&path, None, "the file name carries no timestamp (a number)")
        })?;
        frames.push(Frame {
            t,
            source: path.display().to_string(),
            path,
            name,
        });
    }
    if frames.is_empty() {
        return Err(Error::format(dir, None, "no .jpg, .jpeg or .png images"));
    }
    frames.sort_by(|a, b| a.t.total_cmp(&b.t));
    for w in frames.windows(2) {
        if w[0].t == w[1].t {
            return Err(Error::format(
                &w[1].path,
                None,
                format!("the same timestamp {} as {}", w[1].t, w[0].name),
            ));
        }
    }
    Ok(frames)
}

/// The last decimal number in `s` (digits with at most one point).
fn last_number(s: &str) -> Option<f64> {
    let bytes = s.as_bytes();
    let mut end = bytes.len();
    while end > 0 && !bytes[end - 1].is_ascii_digit() {
        end -= 1;
    }
    if end == 0 {
        return None;
    }
    let mut start = end;
    let mut point = false;
    while start > 0 {
        let c = bytes[start - 1];
        if c.is_ascii_digit() {
            start -= 1;
        } else if c == b'.' && !point && start > 1 && bytes[start - 2].is_ascii_digit() {
            point = true;
            start -= 1;
        } else {
            break;
        }
    }
    s[start..end].parse().ok()
}

/// `a` wrapped into (−π, π].
fn wrap(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let w = a - two_pi * (a / two_pi).round();
    if w <= -std::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

/// The pose a fraction `s` of the way from `a` to `b`, stamped `t`: linear in position,
/// along the shorter arc in heading.
pub(crate) fn interpolate(a: &Pose, b: &Pose, s: f64, t: f64) -> Pose {
    Pose {
        t,
        x: a.x + s * (b.x - a.x),
        y: a.y + s * (b.y - a.y),
        yaw: wrap(a.yaw + s * wrap(b.yaw - a.yaw)),
    }
}

/// A run's poses with the distance travelled up to each.
#[derive(Debug, Clone)]
pub struct Trajectory {
    poses: Vec<Pose>,
    travelled: Vec<f64>,
}

impl Trajectory {
    /// A trajectory from poses of strictly rising times (as [`read_poses`] returns).
    pub fn new(poses: Vec<Pose>) -> Result<Self> {
        if poses.len() < 2
            || poses
                .windows(2)
                .any(|w| w[1].t.partial_cmp(&w[0].t) != Some(std::cmp::Ordering::Greater))
        {
            return Err(Error::InvalidArgument(
                "a trajectory needs at least two poses of strictly rising times".into(),
            ));
        }
        let mut travelled = Vec::with_capacity(poses.len());
        let mut d = 0.0;
        travelled.push(0.0);
        for w in poses.windows(2) {
            d += (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
            travelled.push(d);
        }
        Ok(Trajectory { poses, travelled })
    }

    /// The time range the poses cover.
    pub fn span(&self) -> (f64, f64) {
        (self.poses[0].t, self.poses[self.poses.len() - 1].t)
    }

    /// Whether `t` lies within the poses' time range (ends included).
    pub fn covers(&self, t: f64) -> bool {
        let (t0, t1) = self.span();
        t >= t0 && t <= t1
    }

    /// The pose at time `t` (linear in position, along the shorter arc in heading) and the
    /// distance travelled by then; `None` outside the poses' time range.
    pub fn at(&self, t: f64) -> Option<(Pose, f64)> {
        if !self.covers(t) {
            return None;
        }
        let i = self
            .poses
            .partition_point(|p| p.t <= t)
            .clamp(1, self.poses.len() - 1);
        let (a, b) = (self.poses[i - 1], self.poses[i]);
        let s = (t - a.t) / (b.t - a.t);
        let pose = interpolate(&a, &b, s, t);
        let d = self.travelled[i - 1] + s * (self.travelled[i] - self.travelled[i - 1]);
        Some((pose, d))
    }
}

/// The spacing must be a positive number of metres and the look-ahead a finite one (a
/// labelling run's and the live camera loop's).
pub(crate) fn check_spacing(spacing: f64, look_ahead: f64) -> Result<()> {
    if !(spacing > 0.0 && spacing.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "the spacing must be a positive number of metres, not {spacing}"
        )));
    }
    if !look_ahead.is_finite() {
        return Err(Error::InvalidArgument(format!(
            "the look-ahead must be a finite number of metres, not {look_ahead}"
        )));
    }
    Ok(())
}

/// The frames to label: the first frame, then each first frame at least `spacing` metres
/// of travel after the last one chosen, at its interpolated pose, the answer placed
/// `look_ahead` metres ahead along the heading. A frame outside the poses' time range is
/// an error naming it (before anything is sent).
pub fn choose(
    frames: &[Frame],
    traj: &Trajectory,
    spacing: f64,
    look_ahead: f64,
) -> Result<Vec<Chosen>> {
    check_spacing(spacing, look_ahead)?;
    let (t0, t1) = traj.span();
    let mut chosen: Vec<Chosen> = Vec::new();
    for f in frames {
        let Some((pose, travelled)) = traj.at(f.t) else {
            return Err(Error::InvalidArgument(format!(
                "{}: frame {} at t = {} is outside the poses' time range [{t0}, {t1}]",
                f.source, f.name, f.t
            )));
        };
        if chosen
            .last()
            .is_some_and(|c| travelled < c.travelled + spacing)
        {
            continue;
        }
        chosen.push(Chosen {
            frame: f.clone(),
            pose,
            at: pose.ahead(look_ahead),
            travelled,
        });
    }
    Ok(chosen)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_is_interpolated_on_the_circle() {
        let traj = Trajectory::new(vec![
            Pose {
                t: 0.0,
                x: 0.0,
                y: 0.0,
                yaw: 3.0,
            },
            Pose {
                t: 1.0,
                x: 1.0,
                y: 0.0,
                yaw: -3.0,
            },
        ])
        .unwrap();
        let (p, d) = traj.at(0.5).unwrap();
        // 3 and −3 rad are 0.283 rad apart across ±π: the middle is π, not 0.
        assert!(
            (p.yaw.abs() - std::f64::consts::PI).abs() < 1e-12,
            "{}",
            p.yaw
        );
        assert!((p.x - 0.5).abs() < 1e-12 && (d - 0.5).abs() < 1e-12);
        assert!(traj.at(-0.1).is_none() && traj.at(1.1).is_none());
    }

    #[test]
    fn timestamps_are_read_from_names() {
        assert_eq!(last_number("1700000123.250"), Some(1700000123.25));
        assert_eq!(last_number("frame_0042_17.5"), Some(17.5));
        assert_eq!(last_number("img-12"), Some(12.0));
        assert_eq!(last_number("v1.2.3"), Some(2.3));
        assert_eq!(last_number("cover"), None);
    }
}
