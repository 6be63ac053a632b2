//! A library user's build: a program of its own on `amg-engine` with `default-features =
//! false` (no `gpu`) builds without wgpu and without an HTTP client, and its route on the
//! CPU equals the one this workspace's engine (GPU feature on, CPU backend) computes.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use amg_engine::GridSpec;
use amg_engine::backend::CpuBackend;
use amg_engine::costmap::Inflation;
use amg_engine::formats::OccupancyGrid;
use amg_engine::gp::GpHyper;
use amg_engine::observation::Observation;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The user's program: the session of the engine's own example, its route printed.
const PROGRAM: &str = r#"
use amg_engine::backend::{self, BackendChoice, CpuBackend};
use amg_engine::costmap::Inflation;
use amg_engine::formats::OccupancyGrid;
use amg_engine::gp::GpHyper;
use amg_engine::observation::Observation;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use amg_engine::GridSpec;

fn main() {
    // Without the `gpu` feature `auto` is the CPU and `gpu` an error.
    let (auto, note) = backend::open(BackendChoice::Auto).expect("auto opens");
    println!("auto {} {}", auto.name(), note.unwrap_or_default());
    match backend::open(BackendChoice::Gpu) {
        Ok(_) => println!("gpu opened"),
        Err(e) => println!("gpu error: {e}"),
    }
    let grid = GridSpec::new(80, 40, 0.25, [0.0, 0.0]).unwrap();
    let occ = OccupancyGrid::from_blocks(grid, 0.0, &[[9.5, 10.5, 0.0, 7.0]]);
    let params = SessionParams { inflation: Some(Inflation::default()), ..Default::default() };
    let mut session = Session::new(&occ, params, Box::new(CpuBackend)).unwrap();
    let crowd = session.add_gp_layer(LayerSpec::new("crowd", GpHyper::default()));
    let answers = vec![Observation::new(10.0, 8.5, 1.0), Observation::new(10.0, 9.0, 1.0)];
    session.observe(crowd, answers).unwrap();
    let route = session.plan([2.0, 5.0], [18.0, 5.0]).unwrap();
    println!("route {} {:.12e} {:.12e}", route.cells.len(), route.cost, route.length);
}
"#;

/// Crates a build without the GPU and the HTTP client must not contain.
const ABSENT: &[&str] = &[
    "wgpu",
    "wgpu-core",
    "wgpu-hal",
    "naga",
    "ash",
    "pollster",
    "ureq",
    "reqwest",
    "hyper",
    "rustls",
    "aws-lc-rs",
    "native-tls",
    "openssl",
];

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The target directory this test was built in (shared, so the engine's dependencies are
/// built once).
fn target_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("the target dir holds tmp/")
        .to_path_buf()
}

fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// The route this workspace's engine computes for the program's session.
fn expected_route() -> (usize, f64, f64) {
    let grid = GridSpec::new(80, 40, 0.25, [0.0, 0.0]).unwrap();
    let occ = OccupancyGrid::from_blocks(grid, 0.0, &[[9.5, 10.5, 0.0, 7.0]]);
    let params = SessionParams {
        inflation: Some(Inflation::default()),
        ..Default::default()
    };
    let mut session = Session::new(&occ, params, Box::new(CpuBackend)).unwrap();
    let crowd = session.add_gp_layer(LayerSpec::new("crowd", GpHyper::default()));
    let answers = vec![
        Observation::new(10.0, 8.5, 1.0),
        Observation::new(10.0, 9.0, 1.0),
    ];
    session.observe(crowd, answers).unwrap();
    let route = session.plan([2.0, 5.0], [18.0, 5.0]).unwrap();
    (route.cells.len(), route.cost, route.length)
}

#[test]
fn a_program_on_the_engine_without_default_features_has_no_gpu_and_no_http() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("engine-alone");
    std::fs::create_dir_all(dir.join("src")).unwrap();
    let manifest = format!(
        "[package]\nname = \"engine-alone\"\nversion = \"0.0.0\"\nedition = \"2024\"\n\
         publish = false\n\n[workspace]\n\n[dependencies]\n\
         amg-engine = {{ path = {:?}, default-features = false }}\n\n\
         [profile.release]\ndebug = \"line-tables-only\"\n",
        workspace().join("engine").display().to_string()
    );
    std::fs::write(dir.join("Cargo.toml"), manifest).unwrap();
    std::fs::write(dir.join("src/main.rs"), PROGRAM).unwrap();
    // The workspace's lock pins the same versions (cargo drops what this program lacks).
    std::fs::copy(workspace().join("Cargo.lock"), dir.join("Cargo.lock")).unwrap();

    let tree_of = |features: &[&str]| {
        let out = cargo()
            .current_dir(&dir)
            .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
            .args(features)
            .output()
            .expect("cargo tree runs");
        assert!(
            out.status.success(),
            "cargo tree failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let crates = |tree: &str| -> std::collections::BTreeSet<String> {
        tree.lines()
            .filter_map(|l| l.split_whitespace().next())
            .map(str::to_string)
            .collect()
    };
    // The check sees the GPU where it is: with the feature back on, wgpu is in the tree.
    let with_gpu = crates(&tree_of(&["--features", "amg-engine/gpu"]));
    assert!(with_gpu.contains("wgpu") && with_gpu.contains("pollster"));
    let tree = tree_of(&[]);
    let names = crates(&tree);
    assert!(names.contains("amg-engine"), "cargo tree:\n{tree}");
    assert!(names.contains("faer"), "cargo tree:\n{tree}");
    for absent in ABSENT {
        assert!(
            !names.contains(*absent),
            "{absent} is in the tree of amg-engine without default features:\n{tree}"
        );
    }
    println!("{} crates, none of {ABSENT:?}", names.len());

    let run = cargo()
        .current_dir(&dir)
        .env("CARGO_TARGET_DIR", target_dir())
        .args(["run", "--release", "--offline", "--quiet"])
        .output()
        .expect("cargo run runs");
    let out = String::from_utf8_lossy(&run.stdout).to_string();
    assert!(
        run.status.success(),
        "the program failed: {}\n{out}",
        String::from_utf8_lossy(&run.stderr)
    );
    println!("{out}");
    assert!(
        out.contains("auto cpu backend auto: amg-engine was built without its `gpu` feature"),
        "{out}"
    );
    assert!(
        out.contains("gpu error: ") && out.contains("built without its `gpu` feature"),
        "{out}"
    );
    let line = out
        .lines()
        .find_map(|l| l.strip_prefix("route "))
        .expect("a route line");
    let f: Vec<&str> = line.split_whitespace().collect();
    let (cells, cost, length) = expected_route();
    assert_eq!(f[0].parse::<usize>().unwrap(), cells);
    // The same code on the same machine: equal to the printed digits (13 significant).
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-11 * b.abs().max(1.0);
    assert!(close(f[1].parse().unwrap(), cost), "{line} vs cost {cost}");
    assert!(
        close(f[2].parse().unwrap(), length),
        "{line} vs length {length}"
    );
}
