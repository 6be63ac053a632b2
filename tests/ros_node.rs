//! `amg ros` against an independent DDS stack: Eclipse Cyclone DDS (PyPI `cyclonedds`,
//! `tests/oracles/ros_peer.py`) as the peer, both inside a private network namespace
//! (`unshare -n`, loopback up with multicast on), so no packet leaves the machine. The
//! peer decodes the published cost map cell by cell to `amg cost`'s (through the nav2
//! mask encoding and the row flip), receives the path `amg plan` plans, and sees a crowd
//! answer it publishes reach the map, while answers in another frame, NaN or off the map
//! are logged and dropped.
#![cfg(any(feature = "ros", feature = "ros-humble"))]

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

/// A command run in a private network namespace with loopback up and multicast on: the
/// only place a test starts a DDS participant.
fn in_namespace() -> Command {
    let mut c = Command::new("unshare");
    c.args([
        "-n",
        "sh",
        "-c",
        "ip link set lo up && ip link set lo multicast on && exec \"$@\"",
        "sh",
    ]);
    c
}

/// The peers' Python, or `None` (said) where this machine cannot run them.
fn peer_python() -> Option<std::path::PathBuf> {
    let python = common::oracle_python()?;
    if !have_namespace() {
        assert!(
            !common::data_required(),
            "AMG_REQUIRE_DATA=1 but `unshare -n` cannot make a network namespace here"
        );
        println!("skipped: `unshare -n` cannot make a network namespace here");
        return None;
    }
    Some(python)
}

#[test]
fn a_cyclone_dds_peer_reads_the_cost_map_and_the_route_and_sends_answers() {
    let Some(python) = peer_python() else {
        return;
    };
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
    let mut peer = in_namespace()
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
    // The journal's 16, the crowd answer and the burst of 200 free ones.
    assert!(log.contains("amg ros: stopped, 217 answers held"), "{log}");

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
        "an answer at (20, 24) dropped: has time t = 0 s,",
        "/goal_pose: a goal in frame `odom`",
        "no route, the goal dropped: goal (1000000, 5) m is outside the map",
        "no route, the goal dropped: goal cell (row 3, col 74) cannot be reached",
    ] {
        assert!(log.contains(what), "no log of {what}:\n{log}");
    }
    let journal = std::fs::read_to_string(d.join("journal.csv")).expect("journal");
    assert_eq!(journal.lines().count(), 1 + 16 + 1 + 200, "{journal}");
    assert!(
        journal.lines().any(|l| l.starts_with("20,24,crowd")),
        "{journal}"
    );
}

/// The paper's loop: a Cyclone DDS peer drives past a crowd publishing amcl poses and JPEG
/// images; `amg ros --camera` asks a model server (Python, in the namespace) every 3 m,
/// places each answer 2.5 m ahead and puts it in the map. The model is down when the drive
/// starts (its port closed); an image in the drive does not decode; the peer leaves and a
/// new one comes back. Nothing is lost; Ctrl-C (SIGINT) ends the node with status 0.
#[test]
fn the_camera_loop_asks_the_model_every_spacing_through_outages_and_bad_images() {
    let Some(python) = peer_python() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let map = common::write_yard(d);
    let s = |p: &str| d.join(p).to_string_lossy().into_owned();
    let result = d.join("camera.json");
    let script = format!("{}/tests/oracles/ros_camera.py", env!("CARGO_MANIFEST_DIR"));
    let status = in_namespace()
        .arg(&python)
        .arg(&script)
        .arg("run")
        .arg(&result)
        .arg("5")
        .arg(env!("CARGO_BIN_EXE_amg"))
        .args(["ros", "--map"])
        .arg(&map)
        .args(["--journal", &s("journal.csv")])
        .args(["--camera", "/camera/image/compressed", "--vlm", "openai"])
        .args(["--model", "test-vlm", "--retries", "1", "--max-wait", "0.5"])
        .args(["--cache", &s("answers.jsonl")])
        .env("OPENAI_API_KEY", "")
        .status()
        .expect("the peers start");
    assert!(status.success(), "the peers failed: {status}");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(&result).expect("result")).expect("json");
    let log = r["amg_stderr"].as_str().unwrap_or("");
    for k in ["errors", "drive", "rejoin"] {
        let errors = if k == "errors" {
            &r[k]
        } else {
            &r[k]["errors"]
        };
        assert_eq!(errors, &serde_json::json!([]), "{k}; amg ros said:\n{log}");
    }
    assert_eq!(r["amg_status"], 0, "{log}");
    println!("amg ros said:\n{log}");

    // Every answer came back on /amg/camera/*, from a frame it names by stamp: placed
    // 2.5 m ahead of the pose at that stamp (heading east), labelled as the image shows.
    let frames = r["drive"]["frames"].as_array().expect("frames");
    let mut answers = r["drive"]["answers"].as_array().expect("answers").clone();
    answers.sort_by(|a, b| a["t"].as_f64().partial_cmp(&b["t"].as_f64()).expect("t"));
    let mut asked = Vec::new();
    for a in &answers {
        let t = a["t"].as_f64().expect("t");
        let f = frames
            .iter()
            .find(|f| (f["t"].as_f64().expect("t") - t).abs() < 1e-6)
            .unwrap_or_else(|| panic!("an answer stamped {t} names no frame:\n{log}"));
        let x = f["x"].as_f64().expect("x");
        let want = match f["kind"].as_str() {
            Some("red") => "crowd",
            Some("blue") => "free",
            other => panic!("an answer for a {other:?} frame at x = {x}:\n{log}"),
        };
        assert_eq!(a["label"], want, "the frame at x = {x}");
        assert_eq!(a["frame"], "map");
        assert!(
            (a["x"].as_f64().expect("x") - (x + 2.5)).abs() < 1e-6
                && (a["y"].as_f64().expect("y") - 12.0).abs() < 1e-6,
            "the frame at x = {x} answered at {a}"
        );
        asked.push((x, f["jpeg"].as_str().expect("jpeg").to_string()));
    }
    // Every 3 m of travel from the first frame: x = 22, 25, then 28 (or the first frame
    // after it) falls on the bytes that do not decode, so the next good image, 28.4, is
    // asked instead; then 31.4 and 34.4 (each up to one frame, 0.2 m, later).
    let xs: Vec<f64> = asked.iter().map(|a| a.0).collect();
    assert_eq!(xs.len(), 5, "frames asked at {xs:?}:\n{log}");
    assert!((xs[0] - 22.0).abs() < 1e-9, "{xs:?}");
    for w in xs.windows(2) {
        let gap = w[1] - w[0];
        assert!(gap > 3.0 - 1e-6, "{xs:?}");
    }
    assert!((28.4 - 1e-6..28.6).contains(&xs[2]), "{xs:?}");
    assert!(
        xs.windows(2)
            .filter(|w| !(28.0..28.6).contains(&w[1]))
            .all(|w| w[1] - w[0] < 3.2 + 1e-6),
        "{xs:?}"
    );
    assert!(log.contains("does not decode"), "{log}");
    // The model was down when the first frame was asked: held and asked again, never
    // lost; each frame reached the server once, its JPEG as the camera sent it, with the
    // paper's prompt.
    assert!(
        log.contains("the model is down") && log.contains("asked again in 0.5 s"),
        "{log}"
    );
    let requests = r["requests"].as_array().expect("requests");
    assert_eq!(requests.len(), asked.len(), "{requests:?}");
    for (x, jpeg) in &asked {
        assert!(
            requests.iter().any(|q| q["jpeg"].as_str() == Some(jpeg)),
            "the frame at x = {x} did not reach the model as it was sent"
        );
    }
    for q in requests {
        assert_eq!(q["path"], "/v1/chat/completions");
        assert_eq!(q["model"], "test-vlm");
        assert_eq!(q["prompt"], amg_label::answer::DEFAULT_PROMPT);
    }
    // In the journal (with the model's text), and in the cache as `amg label` keeps it.
    let journal = std::fs::read_to_string(d.join("journal.csv")).expect("journal");
    let camera_rows: Vec<&str> = journal.lines().filter(|l| l.contains("camera@")).collect();
    assert_eq!(camera_rows.len(), 5, "{journal}");
    for a in &answers {
        let t = a["t"].as_f64().expect("t");
        let row: Vec<&str> = camera_rows
            .iter()
            .map(|r| r.split(',').collect::<Vec<_>>())
            .find(|r| r[3].parse::<f64>().is_ok_and(|rt| (rt - t).abs() < 1e-6))
            .unwrap_or_else(|| panic!("no journal row for the answer at {t}:\n{journal}"));
        // x,y,label,t,yaw,layer,weight,image,raw: the model's text is the raw answer.
        let label = a["label"].as_str().expect("label");
        assert_eq!((row[2], row[8]), (label, label), "{row:?}");
        assert_eq!(row[4], "0", "{row:?}");
    }
    let cache = std::fs::read_to_string(d.join("answers.jsonl")).expect("cache");
    assert_eq!(cache.lines().count(), 5, "{cache}");

    // The peer left and a new one came back: it got the latched map as the drive left it,
    // and its answer reached the map.
    assert_eq!(r["rejoin"]["costmap"], r["drive"]["costmap"]);
    let cell = r["rejoin"]["cell"].as_array().expect("cell");
    assert!(cell[1].as_i64() > cell[0].as_i64(), "{cell:?}");
    assert!(log.contains("amg ros: stopped, 6 answers held"), "{log}");
}

/// Bad flags are refused with a message naming the flag and a non-zero exit, before DDS
/// announces the node (run in a namespace all the same).
#[test]
fn bad_flags_are_refused_before_the_node_starts() {
    if !have_namespace() {
        assert!(
            !common::data_required(),
            "AMG_REQUIRE_DATA=1 but `unshare -n` cannot make a network namespace here"
        );
        println!("skipped: `unshare -n` cannot make a network namespace here");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let map = common::write_yard(dir.path());
    let m = map.to_string_lossy().into_owned();
    let camera = ["--camera", "/camera/image/compressed"];
    for (extra, want) in [
        (vec![camera[0], camera[1]], "--vlm <VLM>"),
        (vec!["--vlm", "openai"], "--camera <TOPIC>"),
        (
            vec![camera[0], camera[1], "--vlm", "openai", "--spacing", "0"],
            "the spacing must be a positive number of metres, not 0",
        ),
        (
            vec![camera[0], camera[1], "--vlm", "openai", "--max-side", "8"],
            "--max-side must be at least 16 pixels, not 8",
        ),
        (
            vec![camera[0], camera[1], "--vlm", "replay"],
            "--vlm replay needs --replay LABELS.csv",
        ),
        (
            vec![camera[0], camera[1], "--vlm", "openai", "--max-wait", "0"],
            "--max-wait must be a positive number of seconds, not 0",
        ),
        (
            vec!["--publish-rate", "0"],
            "--publish-rate must be a positive number of Hz",
        ),
    ] {
        let out = in_namespace()
            .arg(env!("CARGO_BIN_EXE_amg"))
            .args(["ros", "--map", &m])
            .args(&extra)
            .output()
            .expect("amg runs");
        let err = stderr(&out);
        assert!(!out.status.success(), "{extra:?} was taken:\n{err}");
        assert!(err.contains(want), "{extra:?}: no `{want}` in:\n{err}");
        assert!(
            !err.contains("node /amg"),
            "{extra:?} started the node:\n{err}"
        );
    }
}
