//! An 8-hour robot day through `amg live`, simulated without waiting: a robot drives the
//! bench campus's loop (`benches/common`, 1024² cells of 0.2 m), answering every 3 s of its
//! clock (9,600 answers in 8 hours) and replanning after each to the point 180 m ahead; a
//! bad request every 50 answers; every hour a SIGKILL (while a plan is in flight) and a
//! restart on the journal. Answers are fed as fast as `amg live` takes them.
//!
//! Prints, hour by hour: the answers held, the resident memory (VmRSS, and VmHWM, the
//! process's peak), the answer → route latency (an `observe` and the `plan` after it, p50
//! and p99), the restart's replay time, and the bad requests answered with the error they
//! called for (on stderr, each hour's mean milliseconds of the fit, the prediction, the
//! fusion and the search); then checks that the journal holds every acknowledged answer
//! once, in the order sent. `verify JOURNAL` checks a journal left by a day stopped early
//! against the day's first answers.
//!
//! ```text
//! cargo build --release && cargo run --release --example robot_day -- [static|gaussian] [HOURS]
//! cargo run --release --example robot_day -- [static|gaussian] [HOURS] [FROM]
//! cargo run --release --example robot_day -- verify JOURNAL
//! ```
//! With `FROM`, the day's first `FROM` hours are written to the journal as `amg live`
//! would have journalled them (their answers count as sent) and the day goes on from
//! hour `FROM + 1` with a start on that journal, timed as the hourly restarts are: the
//! later hours of a day too long for one sitting.
//! (the time kernel: `gaussian` is `amg live`'s default.) BENCHMARKS.md has the table.

#![allow(clippy::unwrap_used, missing_docs)]

#[path = "../benches/common/mod.rs"]
mod common;

use amg_engine::formats::{map_server, observations};
use amg_engine::observation::{Label, Observation};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

const SPACING_S: f64 = 3.0;
const PER_HOUR: usize = 1200;

/// A splitmix64 stream: the day's label noise, the same every run.
struct Noise(u64);

impl Noise {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Whether a crowd stands at `p` at `t` (seconds into the day): one on the west avenue in
/// hours 0–2 and 4–6, one on the north avenue in hours 1–5.
fn crowd(side: f64, p: [f64; 2], t: f64) -> bool {
    let hour = (t / 3600.0) as usize;
    let near = |c: [f64; 2], r: f64| (p[0] - c[0]).hypot(p[1] - c[1]) < r;
    (matches!(hour, 0..=2 | 4..=6) && near([0.3 * side, 0.5 * side], 0.08 * side))
        || ((1..=5).contains(&hour) && near([0.5 * side, 0.7 * side], 0.06 * side))
}

struct Live {
    child: Child,
    input: ChildStdin,
    output: BufReader<ChildStdout>,
    id: u64,
}

impl Live {
    fn start(
        exe: &std::path::Path,
        map: &std::path::Path,
        journal: &std::path::Path,
        kernel: &str,
        log: &std::path::Path,
    ) -> Live {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .unwrap();
        let mut child = Command::new(exe)
            .args(["live", "--map"])
            .arg(map)
            .arg("--journal")
            .arg(journal)
            .args(["--time-kernel", kernel])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .unwrap();
        let input = child.stdin.take().unwrap();
        let output = BufReader::new(child.stdout.take().unwrap());
        Live {
            child,
            input,
            output,
            id: 0,
        }
    }

    fn send(&mut self, method: &str, params: Value) {
        self.id += 1;
        let r = json!({ "jsonrpc": "2.0", "id": self.id, "method": method, "params": params });
        self.send_line(&r.to_string());
    }

    fn send_line(&mut self, line: &str) {
        writeln!(self.input, "{line}").unwrap();
        self.input.flush().unwrap();
    }

    fn response(&mut self) -> Value {
        let mut line = String::new();
        assert!(
            self.output.read_line(&mut line).unwrap() > 0,
            "amg live ended"
        );
        serde_json::from_str(&line).unwrap()
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        self.send(method, params);
        self.response()
    }

    /// `(VmRSS, VmHWM)` in MiB.
    fn memory(&self) -> (f64, f64) {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        let kib = |key: &str| -> f64 {
            status
                .lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap()
        };
        (kib("VmRSS:") / 1024.0, kib("VmHWM:") / 1024.0)
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// The day's `i`-th answer: where, whether a crowd, when (each answer draws one number
/// from `noise`, in order).
fn day_answer(
    loop_points: &[([f64; 2], bool)],
    side: f64,
    noise: &mut Noise,
    i: usize,
) -> ([f64; 2], bool, f64) {
    let t = i as f64 * SPACING_S;
    let (p, _) = loop_points[i % loop_points.len()];
    (p, crowd(side, p, t) != (noise.unit() < 0.05), t)
}

/// `robot_day verify JOURNAL`: the journal holds the day's first answers, each once, in
/// order (for a day stopped before its end, whose own check did not run).
fn verify(journal: &std::path::Path) {
    let (n, res) = (1024, 0.2);
    let (_, loop_points) = common::campus(n, res);
    let got = observations::read(journal).unwrap();
    let mut noise = Noise(7);
    let bad = (0..got.len()).find(|&i| {
        let (p, is_crowd, t) = day_answer(&loop_points, n as f64 * res, &mut noise, i);
        let o = &got[i];
        !((o.x - p[0]).abs() < 1e-9
            && (o.y - p[1]).abs() < 1e-9
            && o.label.value() == Some(if is_crowd { 1.0 } else { 0.0 })
            && o.t == Some(t))
    });
    match bad {
        None => println!(
            "{}: the day's first {} answers, each once, in order",
            journal.display(),
            got.len()
        ),
        Some(i) => panic!("{}: answer {i} is not the day's", journal.display()),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("verify") {
        return verify(std::path::Path::new(&args[2]));
    }
    let kernel = args.get(1).map_or("gaussian", String::as_str).to_string();
    let hours: usize = args.get(2).map_or(8, |h| h.parse().unwrap());
    let from: usize = args.get(3).map_or(0, |h| h.parse().unwrap());
    assert!(from < hours, "FROM {from} is not before HOURS {hours}");
    let exe = std::env::current_exe()
        .unwrap()
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("amg");
    assert!(
        exe.exists(),
        "{} missing: cargo build --release first",
        exe.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let (n, res) = (1024, 0.2);
    let side = n as f64 * res;
    let (occ, loop_points) = common::campus(n, res);
    let map = dir.path().join("campus.yaml");
    map_server::write(
        &map,
        &map_server::MapYaml::new(dir.path().join("campus.pgm"), res, [0.0, 0.0]),
        &occ,
        "",
    )
    .unwrap();
    let journal = dir.path().join("journal.csv");
    let log = dir.path().join("amg.log");
    eprintln!("journal: {}", journal.display());
    println!(
        "robot day: {hours} h, {kernel} time kernel, {n}² cells of {res} m, a loop of {} points 3 m apart; an answer every {SPACING_S} s",
        loop_points.len()
    );
    let mut noise = Noise(7);
    let mut sent: Vec<[f64; 4]> = Vec::new();
    let mut lost_acks = 0;
    let (mut restarts, mut restart_s) = (0, f64::NAN);
    let first: Vec<Observation> = (0..from * PER_HOUR)
        .map(|i| {
            let (p, is_crowd, t) = day_answer(&loop_points, side, &mut noise, i);
            sent.push([p[0], p[1], if is_crowd { 1.0 } else { 0.0 }, t]);
            let label = if is_crowd { Label::Crowd } else { Label::Free };
            Observation::labelled(p[0], p[1], label, Some(t))
        })
        .collect();
    if from > 0 {
        observations::write(&journal, &first).unwrap();
        println!(
            "the first {from} h ({} answers) journalled before the start",
            first.len()
        );
    }
    let t0 = Instant::now();
    let mut live = Live::start(&exe, &map, &journal, &kernel, &log);
    if from > 0 {
        let held = live.call("status", json!({}))["result"]["answers"]
            .as_u64()
            .unwrap();
        assert_eq!(held as usize, first.len(), "the start holds the journal");
        restart_s = t0.elapsed().as_secs_f64();
        restarts += 1;
    }
    println!(
        "| hour | answers held | RSS MiB (peak) | p50 ms | p99 ms | restart s | restarts | bad requests answered |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let t_day = Instant::now();
    for hour in from..hours {
        let mut latencies = Vec::with_capacity(PER_HOUR);
        // The hour's mean milliseconds of the observe's fit and prediction, and the plan's
        // fuse and search.
        let mut stages = [0.0f64; 4];
        let (mut bad_sent, mut bad_answered) = (0, 0);
        for k in 0..PER_HOUR {
            let i = hour * PER_HOUR + k;
            let (p, is_crowd, t) = day_answer(&loop_points, side, &mut noise, i);
            let (goal, _) = loop_points[(i + 60) % loop_points.len()];
            let label = if is_crowd { "crowd" } else { "free" };
            let t0 = Instant::now();
            let r = live.call(
                "observe",
                json!({ "answers": [{ "x": p[0], "y": p[1], "label": label, "t": t }] }),
            );
            stages[0] += r["result"]["stages"]["fit"].as_f64().unwrap_or(0.0);
            stages[1] += r["result"]["stages"]["predict"].as_f64().unwrap_or(0.0);
            if r["result"]["accepted"] == 1 {
                sent.push([p[0], p[1], if is_crowd { 1.0 } else { 0.0 }, t]);
            } else {
                lost_acks += 1;
                eprintln!("answer {i} not accepted: {r}");
            }
            let r = live.call("plan", json!({ "start": p, "goal": goal }));
            latencies.push(t0.elapsed().as_secs_f64() * 1e3);
            assert!(r.get("result").is_some(), "plan {i}: {r}");
            stages[2] += r["result"]["ms"]["fuse"].as_f64().unwrap_or(0.0);
            stages[3] += r["result"]["ms"]["plan"].as_f64().unwrap_or(0.0);
            if k % 50 == 49 {
                bad_sent += 1;
                let (code, r) = match (k / 50) % 5 {
                    0 => {
                        live.send_line("{\"jsonrpc\": \"2.0\", \"id\": 1, \"method\":");
                        (-32700, live.response())
                    }
                    1 => (-32601, live.call("observ", json!({}))),
                    2 => (-32602, live.call("observe", json!({ "answers": 3 }))),
                    3 => (
                        1001,
                        live.call(
                            "observe",
                            json!({ "answers": [{ "x": -5.0, "y": 1.0, "label": "crowd", "t": t }] }),
                        ),
                    ),
                    _ => (
                        1006,
                        live.call(
                            "observe",
                            json!({ "answers": [{ "x": p[0], "y": p[1], "label": "crowd", "t": t * 1e9 }] }),
                        ),
                    ),
                };
                if r["error"]["code"] == code {
                    bad_answered += 1;
                } else {
                    eprintln!("bad request {k} of hour {hour}: expected {code}, got {r}");
                }
            }
        }
        let held = live.call("status", json!({}))["result"]["answers"]
            .as_u64()
            .unwrap();
        let (rss, peak) = live.memory();
        latencies.sort_by(f64::total_cmp);
        let [fit, predict, fuse, plan] = stages.map(|v| v / PER_HOUR as f64);
        eprintln!(
            "hour {}: mean ms fit {fit:.2}, predict {predict:.2}, fuse {fuse:.2}, plan {plan:.2}",
            hour + 1
        );
        println!(
            "| {} | {held} | {rss:.0} ({peak:.0}) | {:.2} | {:.2} | {} | {restarts} | {bad_answered} of {bad_sent} |",
            hour + 1,
            percentile(&latencies, 0.5),
            percentile(&latencies, 0.99),
            if restart_s.is_nan() {
                "–".to_string()
            } else {
                format!("{restart_s:.2}")
            },
        );
        // The hour's SIGKILL, while a plan is in flight, and the restart on the journal:
        // timed to the first response (`status` is answered after the replay).
        if hour + 1 < hours {
            let (p, _) = loop_points[0];
            let (goal, _) = loop_points[60];
            live.send("plan", json!({ "start": p, "goal": goal }));
            live.child.kill().unwrap();
            live.child.wait().unwrap();
            let t0 = Instant::now();
            live = Live::start(&exe, &map, &journal, &kernel, &log);
            let held_after = live.call("status", json!({}))["result"]["answers"]
                .as_u64()
                .unwrap();
            restart_s = t0.elapsed().as_secs_f64();
            restarts += 1;
            assert_eq!(held_after, held, "the restart holds what was held");
        }
    }
    drop(live.input);
    live.child.wait().unwrap();
    let journalled = observations::read(&journal).unwrap();
    let same = journalled.len() == sent.len()
        && journalled.iter().zip(&sent).all(|(o, s)| {
            (o.x - s[0]).abs() < 1e-9
                && (o.y - s[1]).abs() < 1e-9
                && o.label.value() == Some(s[2])
                && o.t == Some(s[3])
        });
    println!(
        "answers acknowledged {}, not acknowledged {lost_acks}; journal holds {} — {}; day simulated in {:.0} s",
        sent.len(),
        journalled.len(),
        if same {
            "every acknowledged answer once, in order: answers lost 0"
        } else {
            "NOT the answers sent"
        },
        t_day.elapsed().as_secs_f64()
    );
    assert!(same && lost_acks == 0);
}
