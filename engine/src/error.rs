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
    #[error(
        "{what} needs {needed_mib} MiB, more than the {available_mib} MiB available; use a coarser resolution or a smaller map"
    )]
    TooLarge {
        /// What was about to be allocated.
        what: String,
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
    /// A numerical step failed even after the stated remedies.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The GPU backend failed (no adapter, a device error, a limit the device cannot meet).
    #[error("GPU: {0}")]
    Gpu(String),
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
