//! The fuzz targets' kept corpora (`fuzz/corpus/<target>/`) and every input that once
//! crashed one (`fuzz/regressions/<target>/`), run through the same target bodies as
//! libFuzzer runs (`fuzz/src/targets.rs`, included here) on the stable toolchain: what the
//! fuzzer found stays fixed, and the corpus's coverage of each reader stays tested, with
//! no nightly toolchain in CI. `fuzz/README.md` says how the corpora were grown.

/// `amg live`'s log line (as `src/main.rs` has it).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

#[allow(dead_code, unreachable_pub)]
#[path = "../src/live_rpc.rs"]
mod live_rpc;

#[allow(unreachable_pub)]
#[path = "../fuzz/src/targets.rs"]
mod targets;

use std::path::Path;

/// Runs every input kept for `target` through `body`: the corpus, which must hold at least
/// `min` inputs (a corpus gone missing must not pass), and the regressions.
fn run(target: &str, min: usize, body: fn(&[u8])) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut ran = 0;
    for (kind, need) in [("corpus", min), ("regressions", 0)] {
        let dir = root.join(kind).join(target);
        let mut files: Vec<_> = match std::fs::read_dir(&dir) {
            Ok(d) => d.map(|e| e.expect("a corpus entry").path()).collect(),
            Err(_) if need == 0 => continue,
            Err(e) => panic!("{}: {e}", dir.display()),
        };
        files.sort();
        assert!(
            files.len() >= need,
            "{}: {} inputs, at least {need} kept",
            dir.display(),
            files.len()
        );
        for f in files {
            let bytes = std::fs::read(&f).expect("a corpus file");
            let outcome = std::panic::catch_unwind(|| body(&bytes));
            assert!(outcome.is_ok(), "{target}: {} fails", f.display());
            ran += 1;
        }
    }
    eprintln!("{target}: {ran} kept inputs ran");
}

#[test]
fn map_server_yaml_and_images() {
    run("map_server", 100, targets::map_server);
}

#[test]
fn moving_ai_maps() {
    run("movingai", 100, targets::movingai);
}

#[test]
fn observations_csv() {
    run("observations", 100, targets::observations);
}

#[test]
fn poses_csv() {
    run("poses", 50, targets::poses);
}

#[test]
fn frames_csv() {
    run("frames", 50, targets::frames);
}

#[test]
fn eth_ucy_tracks() {
    run("tracks", 50, targets::tracks);
}

#[test]
fn npy_arrays() {
    run("npy", 50, targets::npy);
}

#[test]
fn amg_layers() {
    run("layer", 50, targets::layer);
}

#[test]
fn live_json_rpc() {
    run("live_rpc", 100, targets::live_rpc);
}

#[test]
fn ros_messages() {
    run("ros_msg", 50, targets::ros_msg);
}
