//! The engine's one error type. Every variant names what is at fault (a file, a line, a
//! cell, a limit) so that the CLI can print it as it is and exit non-zero.

use std::path::{Path, PathBuf};

/// Errors returned by the engine.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file at fault.
        path: PathBuf,
        /// What the operating system said (in the message, so not repeated as a source).
        error: std::io::Error,
    },
    /// A file was read but its content is not what the format requires.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Format {
        /// The file at fault.
        path: PathBuf,
        /// The 1-based line at fault, where the format has lines.
        line: Option<usize>,
        /// What is wrong, in words.
        message: String,
    },
    /// A grid or a model would need more memory than this machine has.
    #[error("{what} needs {needed_mib} MiB, more than the {available_mib} MiB available; {hint}")]
    TooLarge {
        /// What was about to be allocated.
        what: String,
        /// What would make it fit: [`crate::memory::GRID_HINT`] or
        /// [`crate::memory::ANSWERS_HINT`].
        hint: &'static str,
        /// The memory it needs.
        needed_mib: u64,
        /// The memory available.
        available_mib: u64,
    },
    /// An argument is out of its allowed range.
    #[error("{0}")]
    InvalidArgument(String),
    /// There is nothing to fit.
    #[error("no observations to fit: {0}")]
    NoObservations(String),
    /// An answer has no time, and the kernel's time factor needs one.
    #[error(
        "{} has no time t, and the {kernel} time kernel needs one (the static kernel does not)",
        if *line > 0 { format!("the answer on line {line}") } else { format!("answer {index}") }
    )]
    MissingTime {
        /// Its index in the training set.
        index: usize,
        /// The 1-based line it was read from (0 when made in code).
        line: usize,
        /// The kernel that needs the time.
        kernel: crate::kernel::TimeKernel,
    },
    /// An answer cannot enter a crowd layer; none of its batch was taken.
    #[error("answer {index}{}: {rejection}", if *line > 0 { format!(" (line {line})") } else { String::new() })]
    Answer {
        /// Its index in the batch.
        index: usize,
        /// The 1-based line it was read from (0 when not read from a file).
        line: usize,
        /// Why.
        rejection: crate::session::Rejection,
    },
    /// A planning query has no route: an endpoint outside the grid or blocked, or the
    /// goal unreachable; typed so that no caller searches the message.
    #[error("{0}")]
    Plan(PlanFailure),
    /// A numerical step failed even after the stated remedies.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The GPU backend failed (no adapter, a device error, a limit the device cannot meet).
    #[error("GPU: {0}")]
    Gpu(String),
}

/// Which end of a route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// The start.
    Start,
    /// The goal.
    Goal,
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Endpoint::Start => "start",
            Endpoint::Goal => "goal",
        })
    }
}

/// Why a planning query has no route, with the point or cells at fault (cells are
/// `(row, col)`, row 0 at the top).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanFailure {
    /// A point in metres outside the map, whose extent is `[x0, x1, y0, y1]`.
    #[error("{endpoint} ({}, {}) m is outside the map ({} … {} m, {} … {} m)", point[0], point[1], extent[0], extent[1], extent[2], extent[3])]
    OutsidePoint {
        /// Which end.
        endpoint: Endpoint,
        /// The point, metres.
        point: [f64; 2],
        /// The map's extent, metres.
        extent: [f64; 4],
    },
    /// A cell outside a `width × height` grid.
    #[error("{endpoint} cell (row {}, col {}) is outside the {width}×{height} map", cell.0, cell.1)]
    OutsideCell {
        /// Which end.
        endpoint: Endpoint,
        /// The cell.
        cell: (usize, usize),
        /// Grid columns.
        width: usize,
        /// Grid rows.
        height: usize,
    },
    /// An endpoint on a cell that cannot be entered (lethal, inscribed, or unknown where
    /// unknown is not allowed).
    #[error("{endpoint} cell (row {}, col {}) is blocked", cell.0, cell.1)]
    Blocked {
        /// Which end.
        endpoint: Endpoint,
        /// The cell.
        cell: (usize, usize),
    },
    /// No passable path joins the two cells.
    #[error("goal cell (row {}, col {}) cannot be reached from start cell (row {}, col {})", goal.0, goal.1, start.0, start.1)]
    Unreachable {
        /// The start cell.
        start: (usize, usize),
        /// The goal cell.
        goal: (usize, usize),
    },
}

impl PlanFailure {
    /// A short name of the failure: `outside`, `blocked` or `unreachable`.
    pub fn kind(&self) -> &'static str {
        match self {
            PlanFailure::OutsidePoint { .. } | PlanFailure::OutsideCell { .. } => "outside",
            PlanFailure::Blocked { .. } => "blocked",
            PlanFailure::Unreachable { .. } => "unreachable",
        }
    }
}

/// The engine's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: &Path, error: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            error,
        }
    }

    /// A format error in `path`, optionally at a 1-based `line`.
    pub fn format(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}
