//! `amg live` as a subprocess, driven over its JSON-RPC protocol: every method and every
//! error it must answer without ending the session; its plan against the batch pipeline
//! (`amg map` → `amg cost` → `amg plan`) on the same answers; and a session killed with
//! SIGKILL and restarted on its journal, against an uninterrupted one.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

/// A running `amg live`: requests in, one response line out per request.
struct Live {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
}

impl Live {
    fn start(map: &Path, journal: &Path, extra: &[&str]) -> Live {
        Self::start_in(Command::new(env!("CARGO_BIN_EXE_amg")), map, journal, extra)
    }

    /// [`Live::start`] by `command` (the binary, or a shell that runs it under limits).
    fn start_in(mut command: Command, map: &Path, journal: &Path, extra: &[&str]) -> Live {
        let mut child = command
            .args(["live", "--map", map.to_str().unwrap(), "--backend", "cpu"])
            .arg("--journal")
            .arg(journal)
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                if tx.send(line.unwrap()).is_err() {
                    break;
                }
            }
        });
        Live {
            stdin: child.stdin.take(),
            child,
            lines: rx,
        }
    }

    fn send_raw(&mut self, line: &str) {
        let stdin = self.stdin.as_mut().unwrap();
        stdin.write_all(line.as_bytes()).unwrap();
        stdin.write_all(b"\n").unwrap();
        stdin.flush().unwrap();
    }

    /// The next response line, as JSON.
    fn response(&self) -> Value {
        let line = self
            .lines
            .recv_timeout(Duration::from_secs(60))
            .expect("a response within 60 s");
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("not JSON: {line}: {e}"))
    }

    /// Sends a raw line and reads its response.
    fn ask_raw(&mut self, line: &str) -> Value {
        self.send_raw(line);
        self.response()
    }

    /// Calls `method` with `params` (id 1); the whole response.
    fn call(&mut self, method: &str, params: Value) -> Value {
        let r = self.ask_raw(
            &json!({ "jsonrpc": "2.0", "id": 1, "method": method, "params": params }).to_string(),
        );
        assert_eq!(r["jsonrpc"], "2.0", "{r}");
        assert_eq!(r["id"], 1, "{r}");
        r
    }

    /// The result of a call that must succeed.
    fn ok(&mut self, method: &str, params: Value) -> Value {
        let r = self.call(method, params);
        assert!(r.get("error").is_none(), "{method}: {r}");
        r["result"].clone()
    }

    /// The error of a call that must fail with `code`; its message must contain every
    /// fragment.
    fn fails(&mut self, method: &str, params: Value, code: i64, fragments: &[&str]) -> Value {
        let r = self.call(method, params.clone());
        let e = &r["error"];
        assert_eq!(e["code"], code, "{method} {params}: {r}");
        let msg = e["message"].as_str().unwrap();
        for f in fragments {
            assert!(msg.contains(f), "{method} {params}: `{msg}` lacks `{f}`");
        }
        e.clone()
    }

    /// Closes stdin and waits: the exit status.
    fn finish(mut self) -> std::process::ExitStatus {
        drop(self.stdin.take());
        self.child.wait().unwrap()
    }
}

/// Answers every 3 s along the yard's lower edge and back, a crowd around x = 10 m.
fn answers() -> Vec<Value> {
    (0..24)
        .map(|i| {
            let x = 2.0 + 1.5 * i as f64;
            let y = 4.0 + (i % 3) as f64;
            let crowd = (8.0..=13.0).contains(&x);
            json!({ "x": x, "y": y, "label": if crowd { "crowd" } else { "free" }, "t": 3.0 * i as f64 })
        })
        .collect()
}

#[test]
fn every_method_and_every_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let journal = d.join("journal.csv");
    let mut live = Live::start(&map, &journal, &[]);

    let s = live.ok("status", json!({}));
    assert_eq!(
        (s["answers"].as_u64(), s["cells"].as_u64()),
        (Some(0), Some(4800))
    );
    assert_eq!(s["backend"], "cpu");

    // Answers, then a plan on them.
    let all = answers();
    let r = live.ok("observe", json!({ "answers": all[..20] }));
    assert_eq!(
        (r["accepted"].as_u64(), r["answers"].as_u64()),
        (Some(20), Some(20))
    );
    assert!(r["ms"].is_f64());
    let start = [2.0, 2.0];
    let goal = [38.0, 2.0];
    let p = live.ok("plan", json!({ "start": start, "goal": goal }));
    let route = p["route"].as_array().unwrap();
    assert!(route.len() > 10);
    let first: Vec<f64> = serde_json::from_value(route[0].clone()).unwrap();
    assert!(
        (first[0] - 2.25).abs() < 1e-9 && (first[1] - 2.25).abs() < 1e-9,
        "{first:?}"
    );
    assert!(p["length"].as_f64().unwrap() > 36.0);
    assert_eq!(p["t"], 57.0);
    for stage in ["fit", "predict", "fuse", "plan", "total"] {
        assert!(p["ms"][stage].is_f64(), "{stage}: {p}");
    }
    let s = live.ok("status", json!({}));
    assert_eq!(s["answers"], 20);
    assert_eq!(s["dirty"], json!([0, 60, 0, 80]));
    assert_eq!(s["layers"][0]["used"], 20);

    // Not JSON, not a request, an unknown method: answered, and the session goes on.
    let r = live.ask_raw("{\"jsonrpc\": \"2.0\", \"method\": ");
    assert_eq!(
        (r["error"]["code"].as_i64(), &r["id"]),
        (Some(-32700), &Value::Null)
    );
    let r = live.ask_raw("42");
    assert_eq!(r["error"]["code"], -32600);
    let r = live.ask_raw(r#"{"jsonrpc": "1.0", "id": 7, "method": "status"}"#);
    assert_eq!(
        (r["error"]["code"].as_i64(), &r["id"]),
        (Some(-32600), &json!(7))
    );
    let r = live.ask_raw(r#"{"jsonrpc": "2.0", "id": [1], "method": "status"}"#);
    assert_eq!(
        (r["error"]["code"].as_i64(), &r["id"]),
        (Some(-32600), &Value::Null)
    );
    let r = live.ask_raw(r#"{"jsonrpc": "2.0", "id": 8, "method": 3}"#);
    assert_eq!(r["error"]["code"], -32600);
    let r = live.ask_raw("[]");
    assert_eq!(r["error"]["code"], -32600);
    live.fails("fly", json!({}), -32601, &["unknown method `fly`"]);

    // Bad params.
    live.fails("observe", json!({}), -32602, &["missing param `answers`"]);
    live.fails(
        "observe",
        json!({ "answers": 3 }),
        -32602,
        &["must be an array"],
    );
    live.fails(
        "observe",
        json!({ "answers": [{ "x": "abc", "y": 1, "label": "crowd", "t": 1 }] }),
        -32602,
        &["answers[0].x must be a finite number"],
    );
    live.fails(
        "observe",
        json!({ "answers": [{ "x": 1, "y": 1, "label": "busy", "t": 1 }] }),
        -32602,
        &["answers[0].label is \"busy\""],
    );
    live.fails(
        "observe",
        json!({ "answers": [{ "x": 1, "y": 1, "label": "free", "t": 60 }, { "x": 1, "y": 1, "label": "free" }] }),
        -32602,
        &["answers[1]", "no time t", "gaussian"],
    );
    live.fails(
        "observe",
        json!({ "answers": [{ "x": 1, "y": 1, "t": 60 }] }),
        -32602,
        &["answers[0] has no `label`"],
    );
    let r = live.ask_raw(r#"{"jsonrpc": "2.0", "id": 9, "method": "observe", "params": [1, 2]}"#);
    assert_eq!(r["error"]["code"], -32602);
    live.fails(
        "plan",
        json!({ "start": [1, 2] }),
        -32602,
        &["missing param `goal`"],
    );
    live.fails(
        "plan",
        json!({ "start": [1], "goal": [3, 3] }),
        -32602,
        &["start must be [x, y]"],
    );
    live.fails(
        "plan",
        json!({ "start": [1, 1], "goal": [3, 3], "t": "soon" }),
        -32602,
        &["t must be a finite number"],
    );
    live.fails("save", json!({ "prefix": 3 }), -32602, &["`prefix`"]);

    // An answer outside the map: application error 1001 with the cell; none of its batch
    // is taken.
    let e = live.fails(
        "observe",
        json!({ "answers": [{ "x": 5, "y": 5, "label": "crowd", "t": 60 }, { "x": 45, "y": 5, "label": "crowd", "t": 61 }] }),
        1001,
        &["answers[1]", "(45, 5) lies outside the map (0 … 40 m, 0 … 30 m)"],
    );
    assert_eq!(e["data"]["cell"], json!([49, 90]));
    assert_eq!(live.ok("status", json!({}))["answers"], 20);

    // Start or goal outside (1002), blocked (1003), unreachable (1004).
    let e = live.fails(
        "plan",
        json!({ "start": [-1, 2], "goal": goal }),
        1002,
        &["start (-1, 2) m is outside the map"],
    );
    assert_eq!(e["data"]["endpoint"], "start");
    let e = live.fails(
        "plan",
        json!({ "start": start, "goal": [20.25, 10.25] }),
        1003,
        &["goal cell (row 39, col 40) is blocked"],
    );
    assert_eq!(e["data"]["cell"], json!([39, 40]));
    let e = live.fails(
        "plan",
        json!({ "start": start, "goal": [37, 27] }),
        1004,
        &["cannot be reached"],
    );
    assert_eq!(e["data"]["kind"], "unreachable");

    // A notification is carried out and not answered; an id of null is answered.
    live.send_raw(
        &json!({ "jsonrpc": "2.0", "method": "observe", "params": { "answers": all[20..22] } })
            .to_string(),
    );
    let r = live.ask_raw(r#"{"jsonrpc": "2.0", "id": null, "method": "status"}"#);
    assert_eq!(
        (&r["id"], r["result"]["answers"].as_u64()),
        (&Value::Null, Some(22))
    );
    // A batch: one response each, in order.
    let r = live.ask_raw(
        &json!([
            { "jsonrpc": "2.0", "id": "a", "method": "observe", "params": { "answers": all[22..] } },
            { "jsonrpc": "2.0", "method": "status" },
            { "jsonrpc": "2.0", "id": "b", "method": "status" },
        ])
        .to_string(),
    );
    let r = r.as_array().unwrap();
    assert_eq!(r.len(), 2);
    assert_eq!(
        (&r[0]["id"], r[0]["result"]["answers"].as_u64()),
        (&json!("a"), Some(24))
    );
    assert_eq!(r[1]["id"], "b");

    // save: the files amg map and amg cost write, readable by amg's own readers.
    let prefix = d.join("saved/now");
    let files = live.ok("save", json!({ "prefix": prefix }))["files"].clone();
    assert_eq!(files.as_array().unwrap().len(), 8);
    let layer = amg_engine::formats::layer::read(&d.join("saved/now_crowd.yaml")).unwrap();
    assert_eq!(layer.info.observations, 24);
    let costs = amg_engine::costmap::CostMap::read(&d.join("saved/now_cost.yaml")).unwrap();
    assert_eq!(costs.data().len(), 4800);
    let e = live.fails(
        "save",
        json!({ "prefix": d.join("yard.yaml/inside") }),
        1005,
        &["yard.yaml"],
    );
    assert!(e.get("data").is_none());

    // The live plan equals the batch pipeline's on the same answers (the journal).
    let p = live.ok("plan", json!({ "start": start, "goal": goal }));
    assert!(live.finish().success());
    let jt = journal.to_str().unwrap();
    let out = |n: &str| d.join(n).to_str().unwrap().to_string();
    for args in [
        vec![
            "map",
            "--map",
            map.to_str().unwrap(),
            "--observations",
            jt,
            "--out",
            &out("b_crowd"),
            "-q",
        ],
        vec![
            "cost",
            "--map",
            map.to_str().unwrap(),
            "--layer",
            &out("b_crowd.yaml"),
            "--out",
            &out("b_cost"),
        ],
    ] {
        let o = common::amg(&args);
        assert!(o.status.success(), "{args:?}: {}", common::stderr(&o));
    }
    let o = common::amg(&[
        "plan",
        "--cost",
        &out("b_cost.yaml"),
        "--start",
        "2,2",
        "--goal",
        "38,2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let batch: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(batch["cost"], p["cost"], "live {p}\nbatch {batch}");
    assert_eq!(batch["length_m"], p["length"]);
}

/// A session killed with SIGKILL mid-run (and a journal line cut short) restarts on its
/// journal and answers the next plan exactly as an uninterrupted session does.
/// At 0.1 m cells, `(c + ½)·0.1` is float noise (`3.0500000000000003`); the route's
/// centres come as the shortest decimals to the micrometre, each within 1e-9 m of the
/// centre.
#[test]
fn route_centres_are_short_decimals() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    common::write_yard(d);
    let map = d.join("yard_fine.yaml");
    std::fs::write(
        &map,
        "image: yard.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    )
    .unwrap();
    let mut live = Live::start(&map, &d.join("journal.csv"), &[]);
    let p = live.ok("plan", json!({ "start": [0.3, 5.5], "goal": [6.5, 4.5] }));
    let route = p["route"].as_array().unwrap();
    assert!(route.len() > 40, "{p}");
    for (k, point) in route.iter().enumerate() {
        for v in point.as_array().unwrap() {
            let x = v.as_f64().unwrap();
            assert_eq!((x * 1e6).round() / 1e6, x, "point {k}: {point}");
            assert!(v.to_string().len() <= 10, "point {k}: {point}");
            let cell = (x / 0.1 - 0.5).round();
            assert!((x - (cell + 0.5) * 0.1).abs() < 1e-9, "point {k}: {point}");
        }
    }
}

#[test]
fn killed_session_restarts_from_its_journal() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let all = answers();
    let (start, goal) = ([2.0, 2.0], [38.0, 8.0]);
    let step = |live: &mut Live, i: usize| {
        let r = live.ok("observe", json!({ "answers": [all[i]] }));
        assert_eq!(r["answers"], i + 1);
        live.ok("plan", json!({ "start": start, "goal": goal }))
    };

    let whole = d.join("whole.csv");
    let mut a = Live::start(&map, &whole, &[]);
    let mut last = Value::Null;
    for i in 0..all.len() {
        last = step(&mut a, i);
    }
    assert!(a.finish().success());

    let cut = d.join("cut.csv");
    let mut b = Live::start(&map, &cut, &[]);
    for i in 0..15 {
        step(&mut b, i);
    }
    b.child.kill().unwrap();
    b.child.wait().unwrap();
    // As if killed in the middle of writing one more answer.
    std::fs::OpenOptions::new()
        .append(true)
        .open(&cut)
        .unwrap()
        .write_all(b"31.5,4,fr")
        .unwrap();
    let mut c = Live::start(&map, &cut, &[]);
    assert_eq!(c.ok("status", json!({}))["answers"], 15);
    let mut resumed = Value::Null;
    for i in 15..all.len() {
        resumed = step(&mut c, i);
    }
    assert!(c.finish().success());
    for key in ["route", "cost", "length", "t"] {
        assert_eq!(resumed[key], last[key], "{key}");
    }
    assert_eq!(
        std::fs::read(&cut).unwrap(),
        std::fs::read(&whole).unwrap(),
        "the journals are byte-equal"
    );
}

/// A stamp far from the session's clock (nanoseconds read as seconds, a zero after real
/// stamps) is refused with code 1006, nothing of its request accepted or journalled, and
/// the session's clock and answers as they were; `"accept_time_jump": true` takes it, and
/// `--accept-time-jump` takes any, also after a restart on the journal.
#[test]
fn a_stamp_far_from_the_clock_is_refused_unless_meant() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let journal = d.join("journal.csv");
    let mut live = Live::start(&map, &journal, &[]);
    let all = answers();
    live.ok("observe", json!({ "answers": all[..10] }));
    let before = live.ok("status", json!({}));
    let t9 = 27.0;
    // Ahead: 27 s in nanoseconds; behind: more than a week before the newest.
    for (t, side) in [(t9 * 1e9, "ahead of"), (t9 - 8.0 * 86_400.0, "behind")] {
        let bad = json!({ "x": 5.0, "y": 5.0, "label": "crowd", "t": t });
        let e = live.fails(
            "observe",
            json!({ "answers": [all[10], bad] }),
            1006,
            // The newest before it: answers[0] of the same call, at 30 s.
            &["answers[1]", side, "the newest answer's (30 s)", "604800 s"],
        );
        assert_eq!(e["data"]["index"], 1, "{e}");
        assert_eq!(e["data"]["newest"], 30.0, "{e}");
        assert_eq!(live.ok("status", json!({}))["answers"], before["answers"]);
    }
    // A day's gap is not a jump.
    let next_day = json!({ "x": 5.0, "y": 5.0, "label": "free", "t": t9 + 86_400.0 });
    assert_eq!(
        live.ok("observe", json!({ "answers": [next_day] }))["answers"],
        11
    );
    // A plan's time is held to the same limit, the clock left where it was; its route's
    // cost comes with the planner's integer.
    let (start, goal) = ([2.0, 2.0], [38.0, 2.0]);
    live.fails(
        "plan",
        json!({ "start": start, "goal": goal, "t": t9 * 1e9 }),
        1006,
        &["ahead of", "604800 s a stamp may jump"],
    );
    let p = live.ok("plan", json!({ "start": start, "goal": goal }));
    assert_eq!(p["t"], t9 + 86_400.0);
    assert!(p["units"].as_u64().is_some_and(|u| u > 0), "{p}");
    // Meant: taken, and the clock moves there.
    let far = json!({ "x": 6.0, "y": 5.0, "label": "free", "t": 1e12 });
    live.fails(
        "observe",
        json!({ "answers": [far], "accept_time_jump": "yes" }),
        -32602,
        &["`accept_time_jump` must be true or false"],
    );
    let r = live.ok(
        "observe",
        json!({ "answers": [far], "accept_time_jump": true }),
    );
    assert_eq!(r["answers"], 12);
    assert_eq!(live.ok("status", json!({}))["at"], 1e12);
    // The limit is back for the next request.
    let back = json!({ "x": 6.0, "y": 5.0, "label": "free", "t": 0.0 });
    live.fails("observe", json!({ "answers": [back] }), 1006, &["behind"]);
    assert!(live.finish().success());
    let lines = std::fs::read_to_string(&journal).unwrap().lines().count();
    assert_eq!(lines, 1 + 12, "the header and the twelve answers taken");
    // Restarted on the journal (which holds the jump): replayed whole; with
    // --accept-time-jump any stamp is taken.
    let mut again = Live::start(&map, &journal, &["--accept-time-jump"]);
    assert_eq!(again.ok("status", json!({}))["answers"], 12);
    assert_eq!(
        again.ok("observe", json!({ "answers": [back] }))["answers"],
        13
    );
    assert!(again.finish().success());
}

/// Answers `n` free ones every 3 s along rows of the yard's open half (no two alike).
fn many(n: usize) -> Vec<Value> {
    (0..n)
        .map(|i| {
            let x = 1.0 + (i % 36) as f64;
            let y = 1.0 + 0.5 * (i / 36) as f64;
            json!({ "x": x, "y": y, "label": if i % 5 == 0 { "crowd" } else { "free" }, "t": 3.0 * i as f64 })
        })
        .collect()
}

/// Answers the session cannot hold (its memory, forced small by AMG_MEMORY_LIMIT_MIB) are
/// refused with 1007 before they are acknowledged or journalled; the session goes on with
/// what it held, plans on it, and a restart on its journal holds exactly that.
#[test]
fn answers_the_session_cannot_hold_are_refused_not_journalled() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let journal = d.join("journal.csv");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_amg"));
    // 1 MiB: a dense fit of 200 answers (24n² bytes) fits, the factor's and inverse's room
    // for 320 (16·320² bytes, taken at the 257th) does not.
    cmd.env("AMG_MEMORY_LIMIT_MIB", "1");
    let all = many(300);
    let mut live = Live::start_in(
        cmd,
        &map,
        &journal,
        &["--gp-method", "dense", "--time-kernel", "static"],
    );
    assert_eq!(
        live.ok("observe", json!({ "answers": all[..200] }))["answers"],
        200
    );
    let mut held = 200;
    let mut refused = None;
    for (i, a) in all.iter().enumerate().skip(200) {
        let r = live.call("observe", json!({ "answers": [a] }));
        if r.get("error").is_some() {
            assert_eq!(r["error"]["code"], 1007, "{r}");
            let msg = r["error"]["message"].as_str().unwrap();
            assert!(
                msg.contains("none was accepted") && msg.contains("for 257 answers"),
                "{msg}"
            );
            refused = Some(i);
            break;
        }
        held += 1;
        assert_eq!(r["result"]["answers"], held, "{r}");
    }
    assert_eq!(refused, Some(256), "the 257th answer is the one refused");
    assert_eq!(live.ok("status", json!({}))["answers"], 256);
    // The session goes on: a route on the answers it holds, and the next refusal alike.
    let route = live.ok("plan", json!({ "start": [2.0, 2.0], "goal": [38.0, 8.0] }));
    assert!(route["cost"].as_f64().unwrap() > 0.0, "{route}");
    live.fails(
        "observe",
        json!({ "answers": [all[256]] }),
        1007,
        &["none was accepted"],
    );
    assert!(live.finish().success());
    let lines = std::fs::read_to_string(&journal).unwrap().lines().count();
    assert_eq!(lines, 1 + 256, "the header and the answers held, no more");
    let mut again = Live::start(
        &map,
        &journal,
        &["--gp-method", "dense", "--time-kernel", "static"],
    );
    assert_eq!(again.ok("status", json!({}))["answers"], 256);
    assert!(again.finish().success());
}

/// A journal that cannot be written (a file-size limit stands for a full disk): the
/// answer is refused with 1005, neither held nor left in part in the file; once room
/// returns, answers are journalled again, and a restart holds exactly what was
/// acknowledged, none lost, none twice.
#[test]
fn a_journal_that_cannot_be_written_refuses_the_answer_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let journal = d.join("journal.csv");
    // Writes past 1 KiB fail with EFBIG (SIGXFSZ ignored, so the write returns an error);
    // the soft limit alone, so that it can be lifted from outside. Its log goes to a file
    // under the same limit: a log that cannot be written must not end it either.
    let mut cmd = Command::new("sh");
    cmd.current_dir(d).args([
        "-c",
        "trap '' XFSZ; ulimit -S -f 2 && exec \"$@\" 2>>amg.log",
        "sh",
        env!("CARGO_BIN_EXE_amg"),
    ]);
    let all = many(120);
    let mut live = Live::start_in(cmd, &map, &journal, &[]);
    let mut held = 0;
    let mut refused = None;
    for (i, a) in all.iter().enumerate() {
        let r = live.call("observe", json!({ "answers": [a] }));
        if r.get("error").is_some() {
            assert_eq!(r["error"]["code"], 1005, "{r}");
            assert!(
                r["error"]["message"]
                    .as_str()
                    .unwrap()
                    .contains("none of the answers was accepted"),
                "{r}"
            );
            refused = Some(i);
            break;
        }
        held += 1;
    }
    let refused = refused.expect("the journal filled up");
    assert_eq!(live.ok("status", json!({}))["answers"], held);
    let text = std::fs::read_to_string(&journal).unwrap();
    assert!(text.ends_with('\n'), "no partial line is left: {text:?}");
    assert_eq!(text.lines().count(), 1 + held);
    // Still full: refused again, the session going on.
    live.fails(
        "observe",
        json!({ "answers": [all[refused]] }),
        1005,
        &["cannot be written"],
    );
    // Room again: the soft limit lifted.
    let pid = live.child.id().to_string();
    let st = Command::new("prlimit")
        .args(["--pid", &pid, "--fsize=unlimited"])
        .status()
        .unwrap();
    assert!(st.success(), "prlimit");
    for a in &all[refused..] {
        held += 1;
        assert_eq!(
            live.ok("observe", json!({ "answers": [a] }))["answers"],
            held
        );
    }
    assert!(live.finish().success());
    assert_eq!(held, all.len());
    let log = std::fs::read_to_string(d.join("amg.log")).unwrap();
    assert!(
        log.contains("amg live: ") && log.len() <= 1024,
        "the log, cut at the limit: {log:?}"
    );
    let mut again = Live::start(&map, &journal, &[]);
    assert_eq!(again.ok("status", json!({}))["answers"], all.len());
    assert!(again.finish().success());
    let journal_text = std::fs::read_to_string(&journal).unwrap();
    let ts: Vec<String> = journal_text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().to_string())
        .collect();
    let sent: Vec<String> = all.iter().map(|a| a["t"].to_string()).collect();
    assert_eq!(ts.len(), sent.len());
    for (a, b) in ts.iter().zip(&sent) {
        assert_eq!(a.parse::<f64>().unwrap(), b.parse::<f64>().unwrap());
    }
}

/// A request line longer than amg live reads (64 MiB) is answered -32600 and skipped to its
/// end, never held whole; the next line is read as sent.
#[test]
fn an_overlong_request_line_is_refused_and_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let mut live = Live::start(&map, &d.join("journal.csv"), &[]);
    let long = format!(
        "{{\"jsonrpc\": \"2.0\", \"id\": 7, \"method\": \"status\", \"pad\": \"{}\"}}",
        "x".repeat(64 << 20)
    );
    let r = live.ask_raw(&long);
    assert_eq!(r["error"]["code"], -32600, "{r}");
    assert!(
        r["error"]["message"]
            .as_str()
            .unwrap()
            .contains("longer than 64 MiB"),
        "{r}"
    );
    assert_eq!(live.ok("status", json!({}))["answers"], 0);
    assert!(live.finish().success());
}

/// A journal this session cannot hold whole (its memory, forced small) is not replayed into
/// a failure at every start: the session says which lines it leaves out, starts with the
/// newest it can hold, and serves requests.
#[test]
fn a_journal_too_large_to_hold_starts_with_what_it_can() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let map = common::write_yard(d);
    let journal = d.join("journal.csv");
    let dense = ["--gp-method", "dense", "--time-kernel", "static"];
    // 300 answers, journalled by a session without the limit.
    let mut live = Live::start(&map, &journal, &dense);
    assert_eq!(
        live.ok("observe", json!({ "answers": many(300) }))["answers"],
        300
    );
    assert!(live.finish().success());
    // Under 1 MiB a dense fit of 300 answers (24n² bytes, 2.2 MB) does not fit, of 150 it
    // does: the newest half is replayed, the lines before it named.
    let out = Command::new(env!("CARGO_BIN_EXE_amg"))
        .args([
            "live",
            "--map",
            map.to_str().unwrap(),
            "--backend",
            "cpu",
            "--journal",
        ])
        .arg(&journal)
        .args(dense)
        .env("AMG_MEMORY_LIMIT_MIB", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = out;
    {
        let mut stdin = out.stdin.take().unwrap();
        writeln!(
            stdin,
            r#"{{"jsonrpc": "2.0", "id": 1, "method": "status"}}"#
        )
        .unwrap();
    }
    let o = out.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("cannot hold the journal's 300 answers from line 2")
            && err.contains("starting from line 152 instead")
            && err.contains("replayed 150 of the 300 answers"),
        "{err}"
    );
    let status: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(status["result"]["answers"], 150, "{status}");
}
