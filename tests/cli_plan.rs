//! `amg cost` and `amg plan` end to end: the files they write, cost maps read back exactly,
//! the field against the reference Dijkstra, batches against Moving AI optimal lengths, and
//! the bad inputs they must refuse with a clear message and a non-zero exit.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::GridSpec;
use amg_engine::costmap::CostMap;
use amg_engine::formats::npy;
use amg_engine::plan::{PlanParams, Planner};
use common::{fails_with, ok};
use std::path::Path;

/// A 30×20 map of 0.5 m cells: a wall at column 12 from row 0 to row 14, a closed box at
/// rows 2..5, cols 20..25 with a free cell inside it (row 3, col 22).
fn write_map(dir: &Path) -> String {
    let img = image::GrayImage::from_fn(30, 20, |x, y| {
        let wall = x == 12 && y < 15;
        let boxed = (20..=24).contains(&x) && (2..=4).contains(&y) && !(x == 22 && y == 3);
        image::Luma([if wall || boxed { 0 } else { 254 }])
    });
    img.save(dir.join("m.pgm")).unwrap();
    let yaml = dir.join("m.yaml");
    std::fs::write(&yaml, "image: m.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n").unwrap();
    yaml.to_str().unwrap().to_string()
}

#[test]
fn cost_then_plan_round_trip_and_field_matches_reference() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    let obs = d.join("o.csv");
    std::fs::write(&obs, "x,y,label,t\n8,3,crowd,0\n9,4,crowd,3\n3,3,free,6\n").unwrap();
    let s = |p: &str| d.join(p).to_str().unwrap().to_string();
    ok(&[
        "map",
        "--map",
        &map,
        "--observations",
        obs.to_str().unwrap(),
        "--out",
        &s("crowd"),
        "-q",
    ]);
    ok(&[
        "cost",
        "--map",
        &map,
        "--layer",
        &format!("{}=1", s("crowd.yaml")),
        "--out",
        &s("cost"),
    ]);
    for f in ["cost.yaml", "cost.pgm", "cost.png"] {
        assert!(d.join(f).is_file(), "{f}");
    }
    let costs = CostMap::read(&d.join("cost.yaml")).unwrap();
    assert_eq!(
        costs.spec(),
        &GridSpec::new(30, 20, 0.5, [0.0, 0.0]).unwrap()
    );
    assert_eq!(costs.get(0, 12), 254);
    // Cost maps round-trip exactly.
    costs
        .write(&d.join("again.yaml"), &d.join("again.pgm"))
        .unwrap();
    assert_eq!(CostMap::read(&d.join("again.yaml")).unwrap(), costs);

    let o = ok(&[
        "plan",
        "--cost",
        &s("cost.yaml"),
        "--start",
        "1,1",
        "--goal",
        "14,9",
        "--field-out",
        &s("field.npy"),
        "--out",
        &s("route.csv"),
        "--png",
        &s("route.png"),
        "--json",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (h, w, field) = npy::read(&d.join("field.npy")).unwrap();
    assert_eq!((h, w), (20, 30));
    let params = PlanParams::default();
    let reference = common::Reference::new(&costs, &params);
    let g = reference.grid();
    let start = costs.spec().world_to_cell(1.0, 1.0).unwrap();
    let (reference, _) = g.dijkstra(start.0 * 30 + start.1);
    // The planner's costs are integer units: each step within one unit of the exact sum.
    let tol = Planner::new(&costs, params).unwrap().rounding();
    for i in 0..600 {
        let (a, b) = (field[i], reference[i]);
        assert!(
            (a.is_infinite() && b.is_infinite()) || (a - b).abs() <= tol * b.max(1.0),
            "cell {i}: {a} vs {b}"
        );
    }
    let goal = costs.spec().world_to_cell(14.0, 9.0).unwrap();
    let want = reference[goal.0 * 30 + goal.1];
    assert!((j["cost"].as_f64().unwrap() - want).abs() <= tol * want);
    assert!(
        field[3 * 30 + 22].is_infinite(),
        "the boxed cell is unreachable"
    );
    let route = std::fs::read_to_string(d.join("route.csv")).unwrap();
    assert!(route.starts_with("x,y,row,col\n"));
    assert_eq!(
        route.lines().count() as u64,
        j["cells"].as_u64().unwrap() + 1
    );
}

#[test]
fn batch_on_movingai_matches_optimal_lengths() {
    let Some(dir) = common::shared_data("movingai") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let scen = std::fs::read_to_string(dir.join("den312d.map.scen")).unwrap();
    let mut q = String::from("sx,sy,gx,gy\n");
    let mut optimal = Vec::new();
    for l in scen.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = l.split('\t').collect();
        q.push_str(&format!("{},{},{},{}\n", f[4], f[5], f[6], f[7]));
        optimal.push(f[8].parse::<f64>().unwrap());
    }
    let qp = tmp.path().join("q.csv");
    std::fs::write(&qp, q).unwrap();
    let out = tmp.path().join("r.csv");
    let map = dir.join("den312d.map");
    ok(&[
        "plan",
        "--map",
        map.to_str().unwrap(),
        "--batch",
        qp.to_str().unwrap(),
        "--cells",
        "--neutral",
        "1",
        "--factor",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("sx,sy,gx,gy,status,cost,length"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert_eq!(rows.len(), optimal.len());
    for (row, opt) in rows.iter().zip(&optimal) {
        assert_eq!(row[4], "ok");
        let length: f64 = row[6].parse().unwrap();
        assert!((length - opt).abs() <= 1e-4, "{row:?} vs optimal {opt}");
    }
}

#[test]
fn bad_inputs_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = write_map(d);
    let s = |p: &str| d.join(p).to_str().unwrap().to_string();
    // Start or goal outside the map, on a blocked cell, or unreachable.
    fails_with(
        &["plan", "--map", &map, "--start", "-1,2", "--goal", "3,3"],
        &["start (-1, 2) m is outside the map"],
    );
    fails_with(
        &["plan", "--map", &map, "--start", "1,1", "--goal", "40,3"],
        &["goal (40, 3) m is outside the map"],
    );
    fails_with(
        &["plan", "--map", &map, "--start", "6.2,9.9", "--goal", "1,1"],
        &["start cell (row 0, col 12) is blocked"],
    );
    fails_with(
        &[
            "plan", "--map", &map, "--start", "1,1", "--goal", "22,3", "--cells",
        ],
        &["goal cell (row 3, col 22) cannot be reached"],
    );
    fails_with(
        &[
            "plan", "--map", &map, "--start", "1,1", "--goal", "31,3", "--cells",
        ],
        &["goal cell (col 31, row 3) is outside"],
    );
    fails_with(
        &["plan", "--map", &map, "--start", "a,b", "--goal", "1,1"],
        &["--start `a,b`: expected two numbers"],
    );
    fails_with(
        &[
            "plan",
            "--map",
            &map,
            "--start",
            "1,1",
            "--goal",
            "2,2",
            "--neutral",
            "0",
        ],
        &["neutral must be positive"],
    );
    // A cost file that is not a cost map.
    fails_with(
        &["plan", "--cost", &map, "--start", "1,1", "--goal", "2,2"],
        &["not an amg cost map"],
    );
    // A batch without the right columns.
    std::fs::write(d.join("q.csv"), "a,b\n1,2\n").unwrap();
    fails_with(
        &[
            "plan",
            "--map",
            &map,
            "--batch",
            &s("q.csv"),
            "--out",
            &s("r.csv"),
        ],
        &["q.csv:1", "no `sx` column"],
    );
    // Cost: weights that do not match the layers, a bad layer weight, a layer on another grid.
    fails_with(
        &["cost", "--map", &map, "--weights", "1:1", "--out", &s("c")],
        &["--weights 1:1 gives 2 weights; with 0 --layer flags it needs 1"],
    );
    fails_with(
        &[
            "cost",
            "--map",
            &map,
            "--layer",
            "x.yaml=heavy",
            "--out",
            &s("c"),
        ],
        &["the weight `heavy` is not a number"],
    );
    let obs = d.join("o.csv");
    std::fs::write(&obs, "x,y,label,t\n1,1,crowd,0\n").unwrap();
    let movingai = d.join("t.map");
    std::fs::write(&movingai, "type octile\nheight 2\nwidth 3\nmap\n...\n...\n").unwrap();
    ok(&[
        "map",
        "--map",
        movingai.to_str().unwrap(),
        "--observations",
        obs.to_str().unwrap(),
        "--out",
        &s("other"),
        "-q",
    ]);
    fails_with(
        &[
            "cost",
            "--map",
            &map,
            "--layer",
            &s("other.yaml"),
            "--out",
            &s("c"),
        ],
        &["other.yaml: the layer's grid", "is not the map's"],
    );
    fails_with(
        &[
            "cost",
            "--map",
            &map,
            "--inflation-radius",
            "-1",
            "--out",
            &s("c"),
        ],
        &["must be zero or positive"],
    );
}

/// The incremental planner's search state (20 bytes a cell beside the planner's 8) is
/// checked against the memory available before it is allocated: with room for the
/// planner but not for its search, `amg plan` fails naming it, with exit status 1.
#[test]
fn the_incremental_search_checks_memory_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // 1022² free cells: 1024² padded, 8 MiB for the planner, 20 MiB for its search.
    let img = image::GrayImage::from_pixel(1022, 1022, image::Luma([254]));
    img.save(d.join("big.pgm")).unwrap();
    let yaml = d.join("big.yaml");
    std::fs::write(&yaml, "image: big.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n").unwrap();
    let run = |limit: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
            .env("AMG_MEMORY_LIMIT_MIB", limit)
            .args(["plan", "--backend", "cpu", "--map"])
            .arg(&yaml)
            .args(["--start", "1,1", "--goal", "50,50", "--out"])
            .arg(d.join("p.csv"))
            .output()
            .unwrap()
    };
    let o = run("16");
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("the incremental planner's search on a 1022×1022 grid needs 20 MiB")
            && err.contains("more than the 16 MiB available"),
        "{err}"
    );
    let o = run("64");
    assert!(o.status.success(), "{}", common::stderr(&o));
    // Dijkstra's field to every cell (--field-out): 32 bytes a padded cell, checked too.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
        .env("AMG_MEMORY_LIMIT_MIB", "24")
        .args(["plan", "--backend", "cpu", "--map"])
        .arg(&yaml)
        .args(["--start", "1,1", "--goal", "50,50", "--out"])
        .arg(d.join("p.csv"))
        .arg("--field-out")
        .arg(d.join("f.npy"))
        .output()
        .unwrap();
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("Dijkstra's field on a 1022×1022 grid needs 32 MiB")
            && err.contains("more than the 24 MiB available"),
        "{err}"
    );
}
