//! amg's fuzz targets: the bodies are in `targets.rs`, which the kept-corpus test of the
//! main crate (`tests/fuzz_corpus.rs`) includes as well, so that what the fuzzer found runs
//! on the stable toolchain under the test command.

/// The log line of `amg live` (`src/main.rs` has the same): here to stderr, best effort.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

#[allow(dead_code, unreachable_pub)]
#[path = "../../src/live_rpc.rs"]
mod live_rpc;

#[path = "targets.rs"]
pub mod targets;
