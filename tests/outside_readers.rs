//! Every image and array amg writes, opened by readers amg did not write: Pillow for the
//! PNG and PGM pictures and maps, NumPy for the `.npy` layers and fields
//! (`tests/oracles/read_outputs.py`, run by the Python the test command installs). Grey
//! images must carry the same pixels for Pillow as for the `image` crate, a PGM must be
//! binary PGM (`P5`, which map_server and Pillow read; not the PAM `P7`), and the cost
//! map's PGM must hold exactly 255 − cost.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::costmap::CostMap;
use common::{amg, stderr};
use std::path::{Path, PathBuf};

fn ok(args: &[&str]) {
    let o = amg(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files_under(&p, out);
        } else if ["png", "pgm", "npy"]
            .iter()
            .any(|x| p.extension().is_some_and(|e| e == *x))
        {
            out.push(p);
        }
    }
}

#[test]
fn pillow_and_numpy_open_every_file_amg_writes() {
    let Some(python) = common::oracle_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: &str| d.join(p).to_str().unwrap().to_string();
    let root = env!("CARGO_MANIFEST_DIR");
    let map = format!("{root}/examples/campus/map.yaml");
    let obs = format!("{root}/examples/campus/observations.csv");
    ok(&[
        "map",
        "--map",
        &map,
        "--observations",
        &obs,
        "--layer",
        "trial1",
        "--out",
        &s("crowd"),
        "-q",
    ]);
    ok(&[
        "cost",
        "--map",
        &map,
        "--layer",
        &s("crowd.yaml"),
        "--out",
        &s("cost"),
    ]);
    ok(&[
        "plan",
        "--cost",
        &s("cost.yaml"),
        "--start",
        "3,3",
        "--goal",
        "9,28",
        "--png",
        &s("route.png"),
        "--field-out",
        &s("field.npy"),
        "--out",
        &s("route.csv"),
    ]);
    ok(&["demo", "--out", &s("demo")]);
    let mut files = Vec::new();
    files_under(d, &mut files);
    files.sort();
    let count = |ext: &str| {
        files
            .iter()
            .filter(|p| p.extension().unwrap() == ext)
            .count()
    };
    assert!(
        count("pgm") >= 2 && count("png") >= 4 && count("npy") >= 3,
        "{files:?}"
    );

    let script = format!("{root}/tests/oracles/read_outputs.py");
    let o = std::process::Command::new(&python)
        .arg(&script)
        .args(&files)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{text}\n{}", stderr(&o));
    let seen: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(seen.len(), files.len());
    for (path, info) in files.iter().zip(&seen) {
        let ext = path.extension().unwrap().to_str().unwrap();
        println!("{info}");
        if ext == "npy" {
            let (h, w, values) = amg_engine::formats::npy::read(path).unwrap();
            assert_eq!(
                info["shape"],
                serde_json::json!([h, w]),
                "{}",
                path.display()
            );
            let sum: f64 = values.iter().filter(|v| v.is_finite()).sum();
            let numpy_sum = info["finite_sum"].as_f64().unwrap();
            assert!(
                (sum - numpy_sum).abs() <= 1e-9 * sum.abs().max(1.0),
                "{}: sum {sum} here, {numpy_sum} in NumPy",
                path.display()
            );
            continue;
        }
        let ours = image::open(path).unwrap();
        assert_eq!(
            info["size"],
            serde_json::json!([ours.width(), ours.height()]),
            "{}",
            path.display()
        );
        if ext == "pgm" {
            let head = std::fs::read(path).unwrap();
            assert_eq!(&head[..2], b"P5", "{}: binary PGM", path.display());
            assert_eq!(info["mode"], "L", "{}", path.display());
        }
        if info["mode"] == "L" {
            let raw = std::fs::read(format!("{}.raw", path.display())).unwrap();
            assert_eq!(
                raw,
                ours.to_luma8().into_raw(),
                "{}: pixels",
                path.display()
            );
        }
    }
    // The cost map's picture is 255 − cost, cell by cell, for Pillow too.
    let cost = CostMap::read(&d.join("cost.yaml")).unwrap();
    let raw = std::fs::read(d.join("cost.pgm.raw")).unwrap();
    let expected: Vec<u8> = cost.data().iter().map(|c| 255 - c).collect();
    assert_eq!(raw, expected);
}
