//! `--backend` end to end: `amg adapters`, the same files from `--backend gpu` as from
//! `--backend cpu` within the GPU tolerances, and a 6000×6000 grid (over the software
//! adapter's 128 MiB binding limit in f32) mapped and costed on the GPU in bands.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::costmap::CostMap;
use amg_engine::formats::npy;
use common::{GPU_FIELD_TOL, GPU_GP_TOL, gpu, ok};
use std::path::{Path, PathBuf};

/// A `w×h` map of `res` m cells with three buildings, as map_server YAML + PGM.
fn write_map(dir: &Path, w: u32, h: u32, res: f64) -> PathBuf {
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let (fx, fy) = (x as f64 / w as f64, y as f64 / h as f64);
        let inside =
            |x0: f64, x1: f64, y0: f64, y1: f64| fx >= x0 && fx < x1 && fy >= y0 && fy < y1;
        let wall = inside(0.1, 0.35, 0.1, 0.25)
            || inside(0.55, 0.9, 0.5, 0.65)
            || inside(0.05, 0.2, 0.75, 0.95);
        image::Luma([if wall { 0 } else { 254 }])
    });
    img.save(dir.join("map.pgm")).unwrap();
    let yaml = dir.join("map.yaml");
    std::fs::write(
        &yaml,
        format!("image: map.pgm\nresolution: {res}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"),
    )
    .unwrap();
    yaml
}

/// `n` seeded answers over a `size_m` square.
fn write_obs(dir: &Path, n: usize, size_m: f64) -> PathBuf {
    let mut r = common::xorshift(42);
    let mut text = String::from("x,y,label,t\n");
    for i in 0..n {
        let x = (r() % 1_000_000) as f64 / 1e6 * size_m;
        let y = (r() % 1_000_000) as f64 / 1e6 * size_m;
        text.push_str(&format!(
            "{x:.3},{y:.3},{},{}\n",
            if r().is_multiple_of(3) {
                "crowd"
            } else {
                "free"
            },
            3 * i
        ));
    }
    let p = dir.join("obs.csv");
    std::fs::write(&p, text).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Maps and costs on both backends and compares the files they write.
fn map_and_cost_agree(dir: &Path, map: &Path, obs: &Path) {
    for b in ["cpu", "gpu"] {
        let layer = dir.join(format!("{b}_layer"));
        ok(&[
            "map",
            "--map",
            s(map),
            "--observations",
            s(obs),
            "--out",
            s(&layer),
            "--backend",
            b,
            "-q",
        ]);
    }
    for k in ["mean", "var"] {
        let (h, w, cpu) = npy::read(&dir.join(format!("cpu_layer_{k}.npy"))).unwrap();
        let (h2, w2, dev) = npy::read(&dir.join(format!("gpu_layer_{k}.npy"))).unwrap();
        assert_eq!((h, w), (h2, w2));
        common::assert_all_close(&format!("--backend gpu {k}"), &dev, &cpu, GPU_GP_TOL);
        eprintln!(
            "{w}×{h} {k}: max |gpu − cpu| {:.2e}",
            common::max_abs_diff(&dev, &cpu)
        );
    }
    for b in ["cpu", "gpu"] {
        let layer = dir.join("cpu_layer.yaml");
        let out = dir.join(format!("{b}_cost"));
        ok(&[
            "cost",
            "--map",
            s(map),
            "--layer",
            &format!("{}=2", s(&layer)),
            "--out",
            s(&out),
            "--backend",
            b,
        ]);
    }
    let cpu = CostMap::read(&dir.join("cpu_cost.yaml")).unwrap();
    let dev = CostMap::read(&dir.join("gpu_cost.yaml")).unwrap();
    let off: Vec<usize> = (0..cpu.data().len())
        .filter(|i| cpu.data()[*i] != dev.data()[*i])
        .collect();
    assert!(
        off.iter()
            .all(|i| cpu.data()[*i].abs_diff(dev.data()[*i]) == 1),
        "a cost differs by more than one level"
    );
    let share = off.len() as f64 / cpu.data().len() as f64;
    eprintln!(
        "cost: {} of {} cells off by one level",
        off.len(),
        cpu.data().len()
    );
    assert!(share <= 1e-3);
}

#[test]
fn adapters_lists_what_wgpu_sees() {
    let o = ok(&["adapters", "--json"]);
    let list: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let list = list.as_array().unwrap();
    if gpu().is_some() {
        assert!(!list.is_empty());
        for key in [
            "name",
            "backend",
            "device_type",
            "max_storage_buffer_binding_size",
        ] {
            assert!(list[0].get(key).is_some(), "{key} missing from {}", list[0]);
        }
    }
    let text = String::from_utf8(ok(&["adapters"]).stdout).unwrap();
    assert!(!text.is_empty());
}

#[test]
fn an_unknown_backend_is_refused() {
    // A usage error: clap's exit code 2, with the choices named.
    let o = common::amg(&["demo", "--backend", "cuda"]);
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("unknown backend") && err.contains("auto, gpu or cpu"),
        "{err}"
    );
}

#[test]
fn map_cost_and_plan_agree_across_backends() {
    if gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), 203, 117, 0.2);
    let obs = write_obs(dir.path(), 80, 40.0);
    map_and_cost_agree(dir.path(), &map, &obs);
    let cost = dir.path().join("cpu_cost.yaml");
    let mut costs = Vec::new();
    for b in ["cpu", "gpu"] {
        let o = ok(&[
            "plan",
            "--cost",
            s(&cost),
            "--start",
            "1,1",
            "--goal",
            "39,22",
            "--backend",
            b,
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["backend"], b);
        // The work done is the backend's own: nodes expanded, or the field's passes.
        let work = &v["work"];
        if b == "gpu" {
            assert!(work["passes"].as_u64().unwrap() > 0, "{v}");
            assert!(work["tile_visits"].as_u64().unwrap() > 0, "{v}");
            assert!(work.get("expanded").is_none(), "{v}");
        } else {
            assert!(work["expanded"].as_u64().unwrap() > 0, "{v}");
        }
        costs.push(v["cost"].as_f64().unwrap());
    }
    let rel = (costs[0] - costs[1]).abs() / costs[0];
    assert!(
        rel <= GPU_FIELD_TOL,
        "route cost cpu {} vs gpu {}",
        costs[0],
        costs[1]
    );
}

#[test]
fn a_grid_over_the_binding_limit_is_banded_on_the_gpu() {
    let Some(g) = gpu() else { return };
    let (w, h) = (6000u32, 6000u32);
    let f32_bytes = w as u64 * h as u64 * 4;
    eprintln!(
        "{w}×{h}: {f32_bytes} bytes in f32; the adapter binds at most {}",
        g.binding_limit()
    );
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), w, h, 0.05);
    let obs = write_obs(dir.path(), 300, 300.0);
    map_and_cost_agree(dir.path(), &map, &obs);
}

/// With no Vulkan driver visible, `gpu` fails with a clear message and `auto` computes
/// on the CPU, saying so.
#[test]
fn no_adapter_fails_gpu_and_falls_back_for_auto() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), 40, 30, 0.5);
    let obs = write_obs(dir.path(), 10, 15.0);
    let run = |backend: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
            .args([
                "map",
                "--map",
                s(&map),
                "--observations",
                s(&obs),
                "-q",
                "--backend",
                backend,
            ])
            .arg("--out")
            .arg(dir.path().join(backend))
            .env("VK_ICD_FILENAMES", dir.path().join("none.json"))
            .env("VK_DRIVER_FILES", dir.path().join("none.json"))
            .output()
            .unwrap()
    };
    let o = run("gpu");
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("finds no adapter") && !err.contains("panicked"),
        "{err}"
    );
    let o = run("auto");
    let err = common::stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("computing on the CPU"), "{err}");
}

/// On a machine without a display, Mesa's device-select layer made libwayland print
/// "XDG_RUNTIME_DIR is invalid or not set" twice on every command; amg prints nothing
/// that is not its own.
#[test]
fn no_foreign_messages_without_a_display() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), 40, 30, 0.5);
    for (args, quiet) in [
        (vec!["adapters"], true),
        (
            vec!["cost", "--map", s(&map), "--out", s(&dir.path().join("c"))],
            false,
        ),
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
            .args(&args)
            .env_remove("XDG_RUNTIME_DIR")
            .env_remove("WAYLAND_DISPLAY")
            .env_remove("DISPLAY")
            .env_remove("NODEVICE_SELECT")
            .output()
            .unwrap();
        let err = common::stderr(&o);
        assert!(o.status.success(), "{args:?}: {err}");
        assert!(!err.contains("XDG_RUNTIME_DIR"), "{args:?}: {err}");
        if quiet {
            assert_eq!(err, "", "{args:?}");
        }
        // Whatever else is printed is amg's own: its backend notice.
        for line in err.lines() {
            assert!(
                line.starts_with("backend "),
                "{args:?}: a foreign line: {line}"
            );
        }
    }
}

/// One tie-break rule: `amg demo` walks the same routes on both backends, so its table is
/// the same to the last digit (before, the GPU's field from the start and descent from the
/// goal took another route of equal length for trial1 1:1: trial2 exposure 7.52 vs 5.53).
#[test]
fn the_demo_walks_the_same_routes_on_both_backends() {
    if gpu().is_none() {
        return;
    }
    let tables: Vec<String> = ["cpu", "gpu"]
        .iter()
        .map(|b| {
            let dir = tempfile::tempdir().unwrap();
            let o = ok(&["demo", "--out", s(dir.path()), "-q", "--backend", b]);
            // The table, less the line that names the (temporary) output folder.
            String::from_utf8(o.stdout)
                .unwrap()
                .lines()
                .filter(|l| !l.starts_with("amg demo:"))
                .collect::<Vec<_>>()
                .join("\n")
        })
        .collect();
    println!("{}", tables[1]);
    assert!(tables[0].lines().count() >= 7, "{}", tables[0]);
    assert_eq!(tables[0], tables[1], "the CPU's table, then the GPU's");
}

/// A layer read back from the device is checked against the memory before it is
/// allocated, as the host's prediction is: a 512² map (its layer 4 MiB in f64) under a
/// limit of 3 MiB is refused, exit 1, naming what it needed, on either backend.
#[test]
fn a_layer_read_back_is_checked_against_the_memory_first() {
    if gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d, 512, 512, 0.1);
    let obs = write_obs(d, 20, 51.2);
    for (backend, what) in [
        ("gpu", "reading a 512×512 layer back from the device"),
        ("cpu", "a 512×512 layer (mean and variance, f64)"),
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
            .args(["map", "--map", s(&map), "--observations", s(&obs)])
            .args(["--time-kernel", "static", "--backend", backend, "-q"])
            .arg("--out")
            .arg(d.join(backend))
            .env("AMG_MEMORY_LIMIT_MIB", "3")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "--backend {backend}: {err}");
        for part in [what, "more than the 3 MiB available"] {
            assert!(err.contains(part), "--backend {backend}: {err}");
        }
    }
}
