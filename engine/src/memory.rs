//! Memory checks made *before* a large allocation, so that a map too large for the
//! machine is refused with a message rather than killed by the kernel.

use crate::{Error, GridSpec, Result};

/// Bytes of memory available to this process: `MemAvailable` from `/proc/meminfo` on
/// Linux, or `AMG_MEMORY_LIMIT_MIB` when set (tests use it to force the refusal); on
/// systems without either, 16 GiB is assumed.
pub fn available_bytes() -> u64 {
    if let Some(mib) = std::env::var("AMG_MEMORY_LIMIT_MIB")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
    {
        return mib.saturating_mul(1 << 20);
    }
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kib| kib.parse::<u64>().ok())
        })
        .map(|kib| kib * 1024)
        .unwrap_or(16 << 30)
}

/// Fails with [`Error::TooLarge`] when `bytes` exceed the available memory.
pub fn check(what: impl Into<String>, bytes: u128) -> Result<()> {
    check_with(what, bytes, GRID_HINT)
}

/// A grid's size as the messages name it, `W×H`.
pub(crate) fn dims(spec: &GridSpec) -> String {
    format!("{}×{}", spec.width(), spec.height())
}

/// What makes an allocation that grows with the grid fit.
pub const GRID_HINT: &str = "use a coarser resolution or a smaller map";

/// What makes an allocation that grows with the answers fit.
pub const ANSWERS_HINT: &str =
    "use fewer answers, or a time kernel, whose window keeps the newest answers alone";

/// [`check`] for an allocation that grows with the answers: its error says so.
pub fn check_answers(what: impl Into<String>, bytes: u128) -> Result<()> {
    check_with(what, bytes, ANSWERS_HINT)
}

fn check_with(what: impl Into<String>, bytes: u128, hint: &'static str) -> Result<()> {
    let available = available_bytes();
    if bytes > available as u128 {
        return Err(Error::TooLarge {
            what: what.into(),
            hint,
            needed_mib: u64::try_from(bytes >> 20).unwrap_or(u64::MAX),
            available_mib: available >> 20,
        });
    }
    Ok(())
}
