//! `amg ros` against an independent DDS stack: Eclipse Cyclone DDS (PyPI `cyclonedds`,
//! `tests/oracles/ros_peer.py`) as the peer, both inside a private network namespace
//! (`unshare -n`, loopback up with multicast on), so no packet leaves the machine. The
//! peer decodes the published cost map cell by cell to `amg cost`'s (through the nav2
//! mask encoding and the row flip), receives the path `amg plan` plans, and sees a crowd
//! answer it publishes reach the map, while answers in another frame, NaN or off the map
//! are logged and dropped.
#![cfg(feature = "ros")]

mod common;

use amg_engine::costmap::CostMap;
use common::{amg, stderr};
use serde_json::Value;
use std::io::Write as _;
use std::process::{Command, Stdio};

/// Whether this machine can make a private network namespace.
fn have_namespace() -> bool {
    Command::new("unshare")
        .args(["-n", "true"])
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn a_cyclone_dds_peer_reads_the_cost_map_and_the_route_and_sends_answers() {
    let Some(python) = common::oracle_python() else {
        return;
    };
    if !have_namespace() {
        assert!(
            !common::data_required(),
            "AMG_REQUIRE_DATA=1 but `unshare -n` cannot make a network namespace here"
        );
        println!("skipped: `unshare -n` cannot make a network namespace here");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let map = common::write_yard(d);
    // Answers of a minute ago, every 3 s along y = 12 m, a crowd around x = 30 m.
    let t0 = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_secs_f64()
        .floor()
        - 60.0;
    let mut obs = String::from("x,y,label,t,yaw,layer,weight,image,raw\n");
    for i in 0..16 {
        let x = 22.0 + i as f64;
        let label = if (28.0..=33.0).contains(&x) {
            "crowd"
        } else {
            "free"
        };
        obs.push_str(&format!("{x},12,{label},{},,,,,\n", t0 + 3.0 * i as f64));
    }
    std::fs::write(d.join("obs.csv"), &obs).expect("obs");
    std::fs::write(d.join("journal.csv"), &obs).expect("journal");
    let s = |p: &str| d.join(p).to_string_lossy().into_owned();
    let (m, o) = (map.to_string_lossy().into_owned(), s("obs.csv"));
    for args in [
        vec![
            "map",
            "--map",
            &m,
            "--observations",
            &o,
            "--out",
            &s("crowd"),
            "-q",
        ],
        vec![
            "cost",
            "--map",
            &m,
            "--layer",
            &s("crowd.yaml"),
            "--out",
            &s("cost"),
        ],
    ] {
        let out = amg(&args);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let (start, goal) = ([25.0, 5.0], [35.0, 25.0]);
    let route_csv = s("route.csv");
    let out = amg(&[
        "plan",
        "--cost",
        &s("cost.yaml"),
        "--start",
        &format!("{},{}", start[0], start[1]),
        "--goal",
        &format!("{},{}", goal[0], goal[1]),
        "--out",
        &route_csv,
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let costs = CostMap::read(&d.join("cost.yaml")).expect("cost map");

    // The peer, in a namespace of its own, starts `amg ros` there.
    let result = d.join("peer.json");
    let script = format!("{}/tests/oracles/ros_peer.py", env!("CARGO_MANIFEST_DIR"));
    let mut peer = Command::new("unshare")
        .args([
            "-n",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$@\"",
            "sh",
        ])
        .arg(&python)
        .arg(&script)
        .arg(&result)
        .arg(env!("CARGO_BIN_EXE_amg"))
        .args(["ros", "--map", &m, "--journal", &s("journal.csv")])
        .stdin(Stdio::piped())
        .spawn()
        .expect("the peer starts");
    {
        let mut stdin = peer.stdin.take().expect("stdin");
        writeln!(stdin, "[{start:?}, {goal:?}]").expect("write");
        writeln!(stdin, "[20.0, 24.0]").expect("write");
    }
    let status = peer.wait().expect("the peer ends");
    assert!(status.success(), "the peer failed: {status}");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(&result).expect("result")).expect("json");
    let log = r["amg_stderr"].as_str().unwrap_or("");
    assert_eq!(r["errors"], serde_json::json!([]), "amg ros said:\n{log}");
    // Stopped by the peer's SIGTERM: a clean exit, the answers counted.
    assert_eq!(r["amg_status"], 0, "{log}");
    assert!(log.contains("amg ros: stopped, 17 answers held"), "{log}");

    // The cost map, decoded: nav2's mask encoding, row 0 at the bottom.
    let g = &r["costmap"];
    let spec = costs.spec();
    assert_eq!(g["width"], spec.width());
    assert_eq!(g["height"], spec.height());
    assert_eq!(g["frame"], "map");
    assert!((g["resolution"].as_f64().expect("res") - 0.5).abs() < 1e-6);
    assert_eq!(g["origin"], serde_json::json!([0.0, 0.0]));
    let data: Vec<i64> = serde_json::from_value(g["data"].clone()).expect("data");
    let (w, h) = (spec.width(), spec.height());
    for row_up in 0..h {
        for col in 0..w {
            let c = costs.get(h - 1 - row_up, col) as f64;
            let expected = if c == 255.0 {
                -1
            } else {
                (c * 100.0 / 254.0).round() as i64
            };
            assert_eq!(
                data[row_up * w + col],
                expected,
                "cell (row {row_up} from the bottom, col {col}), cost {c}"
            );
        }
    }
    let f = &r["filter_info"];
    assert_eq!(
        (&f["type"], &f["topic"]),
        (&serde_json::json!(0), &serde_json::json!("/amg/costmap"))
    );
    assert_eq!(
        (f["base"].as_f64(), f["multiplier"].as_f64()),
        (Some(0.0), Some(1.0))
    );

    // The route equals `amg plan`'s.
    let planned: Vec<[f64; 2]> = std::fs::read_to_string(&route_csv)
        .expect("route")
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .take(2)
                .map(|x| x.parse().expect("number"))
                .collect();
            [v[0], v[1]]
        })
        .collect();
    let got: Vec<[f64; 2]> = serde_json::from_value(r["plan"]["poses"].clone()).expect("poses");
    assert_eq!(r["plan"]["frame"], "map");
    assert_eq!(got.len(), planned.len());
    for (a, b) in got.iter().zip(&planned) {
        assert!(
            (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9,
            "{a:?} vs {b:?}"
        );
    }

    // The crowd answer reached the map; the bad ones were logged and dropped.
    assert!(
        r["after_crowd"].is_object(),
        "the crowd answer never reached the map:\n{log}"
    );
    for what in [
        "/amg/crowd: a point in frame `odom`",
        "an answer dropped: (NaN, 1): its position or time is not finite",
        "an answer dropped: (1000000, 1) lies outside the map",
        "/goal_pose: a goal in frame `odom`",
        "no route, the goal dropped: goal (1000000, 5) m is outside the map",
        "no route, the goal dropped: goal cell (row 3, col 74) cannot be reached",
    ] {
        assert!(log.contains(what), "no log of {what}:\n{log}");
    }
    let journal = std::fs::read_to_string(d.join("journal.csv")).expect("journal");
    assert_eq!(journal.lines().count(), 16 + 2, "{journal}");
    assert!(
        journal
            .lines()
            .last()
            .is_some_and(|l| l.starts_with("20,24,crowd")),
        "{journal}"
    );
}
