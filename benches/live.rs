//! Criterion group `live`: one new answer → a new route, through the live session
//! (`Session::observe` then `Session::plan`: the factor extended by one row, the layer
//! updated in its dirty window, the cost map re-fused there, the cells whose cost changed
//! into the planner, which repairs its last search from them: D* Lite), beside the batch pipeline on the same inputs in
//! the same run (`batch`: a session made from scratch on the same answers: fit → predict
//! → fuse → plan).
//!
//! A campus of four buildings around two avenues (0.1 m cells) at 1024², 2048² and 4096²
//! cells with 300, 1000 and 1000 answers gathered every 3 m (and 3 s) along a loop of the
//! avenues, a crowd near one; each new answer continues the loop and the robot replans
//! from it to the east end of the avenue. Kernels: `static` (the paper's: the layer is
//! updated in its window), `exponential` ℓt 240 s (the Markov shortcut scales the layer
//! to the new time, then the window), `gaussian` ℓt 240 s (amg's default: re-predicted as
//! the time moves). A sample times `iters` consecutive answers of one session (made,
//! untimed, with the answers so far), so the answers held grow by at most a sample's
//! iterations.
//!
//! **The worst case** (`worst/…`): amg's live defaults (Gaussian ℓt 480 s, crowd weight 2),
//! answers every 3 m and 3 s along both avenues, and after each new answer a route from a
//! fixed start at the west end of the east–west avenue to its east end — a robot about to
//! cross the campus, whose route runs past every change. At 1024²/300, 4096²/1000 and
//! 8192²/1000, in-process (`worst/session`) and through `amg live` as a subprocess, one
//! JSON line each way per request (`worst/amg_live`: the `observe` and the `plan` round
//! trips). One session a row serves every sample (made once, untimed), so its answers grow
//! by the row's iterations; after the row the bench prints where the time went (medians of
//! the session's own report: fit, predict, fuse, plan; cells whose cost changed; cells the
//! planner expanded). `worst/planner` then times the planner alone on the cost maps of the
//! next 15 answers, interleaved in one run: the kept planner's repair, A* from scratch on
//! a warm planner (what `Session::plan` ran before D* Lite) and a new planner's first
//! search (a first plan). With the GPU rows, `worst/gpu_session` times the same on the GPU
//! backend in-process (on a software adapter at 1024² only): the answer's tiles predicted
//! again on the device, its rows fused again in place, the kept field repaired; the bench
//! prints its stages and its ratio to a full recompute (a new session's first plan).
//!
//! **The stream case** (`stream/…`): the same start, goal, campus and defaults, with the
//! answers a fleet sends instead of the loop's: at random places along both avenues,
//! jittered ±1.5 m across them, 5% of the labels wrong, seeded (`stream_answers`). The
//! loop's answers land, after a few passes, on points already answered and are never
//! wrong, so a new one changes few cells; these change many.
//!
//! Run: `cargo bench --bench live` (`AMG_LIVE_SIZES=1024` for the smallest case only;
//! `AMG_LIVE_WORST=1024,4096,8192` for the worst and stream cases' sizes,
//! `AMG_LIVE_CASES=worst`, `=stream` or `=loop` for one case alone; `AMG_LIVE_GPU=1` to add the GPU rows, which on a software
//! adapter take minutes; `AMG_LIVE_CPU=0` for the GPU rows alone; `AMG_LIVE_RISK=κ` for
//! the worst case's rows at risk κ instead of 0).

mod common;

use amg_engine::backend::{Backend, CpuBackend};
use amg_engine::costmap::{CostMap, Inflation};
use amg_engine::gp::GpHyper;
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::Observation;
use amg_engine::plan::{PlanWork, Planner};
use amg_engine::session::{DEFAULT_CROWD_WEIGHT, LayerSpec, Session, SessionParams};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::cell::RefCell;
use std::io::{BufRead, BufReader, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

const RES: f64 = 0.1;

/// The campus's geometric layer and `count` answers along its loop, then as many more.
fn campus(n: usize, count: usize) -> (CostMap, Vec<Observation>, [f64; 2]) {
    let (occ, loop_points) = common::campus(n, RES);
    let geo = CostMap::geometric(&occ, &Inflation::default()).expect("geometric");
    let answers = (0..2 * count)
        .map(|i| {
            let (p, crowd) = loop_points[i % loop_points.len()];
            let mut o = Observation::new(p[0], p[1], f64::from(crowd));
            o.t = Some(3.0 * i as f64);
            o
        })
        .collect();
    let side = n as f64 * RES;
    (geo, answers, [0.97 * side, 0.5 * side])
}

/// A session holding `answers`, updated, and planned on once (so the planner exists, as it
/// does on a robot that has been replanning): the state a new answer finds.
fn session(
    geo: &CostMap,
    backend: Arc<dyn Backend>,
    hyper: GpHyper,
    answers: &[Observation],
    goal: [f64; 2],
) -> Session {
    let mut s = Session::from_costs(geo.clone(), SessionParams::default(), Box::new(backend))
        .expect("session");
    let l = s.add_gp_layer(LayerSpec::new("crowd", hyper));
    s.observe(l, answers.to_vec()).expect("answers");
    s.update(None).expect("update");
    let last = answers.last().expect("an answer");
    s.plan([last.x, last.y], goal).expect("route");
    s
}

fn sizes(var: &str, default: &[usize]) -> Vec<usize> {
    std::env::var(var)
        .ok()
        .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
        .unwrap_or_else(|| default.to_vec())
}

fn case_on(name: &str) -> bool {
    std::env::var("AMG_LIVE_CASES").map_or(true, |v| v.split(',').any(|c| c.trim() == name))
}

/// The worst case's answers: the loop of `benches/common` (both avenues), every 3 m and 3 s.
fn worst_answers(n: usize, count: usize) -> (amg_engine::formats::OccupancyGrid, Vec<Observation>) {
    let (occ, loop_points) = common::campus(n, RES);
    let answers = (0..count)
        .map(|i| {
            let (p, crowd) = loop_points[i % loop_points.len()];
            let mut o = Observation::new(p[0], p[1], f64::from(crowd));
            o.t = Some(3.0 * i as f64);
            o
        })
        .collect();
    (occ, answers)
}

/// The answers a fleet sends (the stream case): at random places along both avenues (the
/// loop's lanes, uniform along them), jittered ±1.5 m across, every 3 s, labelled by the
/// loop's crowd disk with 5% of the labels wrong; seeded, so every run sends the same.
fn stream_answers(
    n: usize,
    count: usize,
) -> (amg_engine::formats::OccupancyGrid, Vec<Observation>) {
    let (occ, _) = common::campus(n, RES);
    let side = n as f64 * RES;
    let (a, z) = (0.05 * side, 0.95 * side);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        // xorshift64*: fast and good enough to place answers.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let answers = (0..count)
        .map(|i| {
            let along = a + uniform() * (z - a);
            // The two lanes of the loop on each avenue, 2 m apart, and the jitter.
            let lane = if uniform() < 0.5 {
                0.5 * side
            } else {
                0.5 * side - 2.0
            };
            let across = lane + (2.0 * uniform() - 1.0) * 1.5;
            let p = if uniform() < 0.5 {
                [along, across]
            } else {
                [across, along]
            };
            let wrong = uniform() < 0.05;
            let mut o = Observation::new(p[0], p[1], f64::from(common::in_crowd(p, side) != wrong));
            o.t = Some(3.0 * i as f64);
            o
        })
        .collect();
    (occ, answers)
}

/// The two cases of a fixed start: the loop (`worst`: the bench's deterministic loop, whose
/// answers after a few passes land on points already answered and are never wrong) and the
/// stream a fleet sends (`stream`: [`stream_answers`]).
#[derive(Clone, Copy, PartialEq)]
enum Case {
    Worst,
    Stream,
}

impl Case {
    fn name(self) -> &'static str {
        match self {
            Case::Worst => "worst",
            Case::Stream => "stream",
        }
    }

    fn answers(
        self,
        n: usize,
        count: usize,
    ) -> (amg_engine::formats::OccupancyGrid, Vec<Observation>) {
        match self {
            Case::Worst => worst_answers(n, count),
            Case::Stream => stream_answers(n, count),
        }
    }
}

/// The fixed start (west end of the east–west avenue) and goal (its east end).
fn worst_endpoints(n: usize) -> ([f64; 2], [f64; 2]) {
    let side = n as f64 * RES;
    ([0.03 * side, 0.5 * side], [0.97 * side, 0.5 * side])
}

/// κ of the worst case's rows: 0 (amg live's default, the case) unless
/// `AMG_LIVE_RISK` says otherwise (then the cost map reads the deviation too, and a new
/// time brings mean and variance up in the tiles where either could move a cost).
fn worst_risk() -> f64 {
    std::env::var("AMG_LIVE_RISK")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0)
}

/// The worst case's session: the defaults at [`worst_risk`].
fn worst_params() -> SessionParams {
    SessionParams {
        risk: worst_risk(),
        ..SessionParams::default()
    }
}

/// amg live's defaults: the Gaussian time kernel at ℓt 480 s, crowd weight 2.
fn live_layer() -> LayerSpec {
    let mut spec = LayerSpec::new(
        "crowd",
        GpHyper {
            time_kernel: amg_engine::gp::DEFAULT_TIME_KERNEL,
            time_scale: amg_engine::gp::DEFAULT_TIME_SCALE,
            ..GpHyper::default()
        },
    );
    spec.weight = DEFAULT_CROWD_WEIGHT;
    spec
}

/// Per answer: total, fit, predict, fuse, plan (ms), cells changed, cells expanded, cells
/// whose mean was predicted again (NaN where the reply does not say), and through `amg
/// live` what its two replies' `ms` add to (NaN in-process).
#[derive(Default)]
struct Stages(Vec<[f64; 9]>);

impl Stages {
    /// The median of column `k` (the rows must not be empty).
    fn median(&self, k: usize) -> f64 {
        let mut v: Vec<f64> = self.0.iter().map(|s| s[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    fn print(&self, row: &str) {
        if self.0.is_empty() {
            return;
        }
        let median = |k: usize| self.median(k);
        let p90 = {
            let mut v: Vec<f64> = self.0.iter().map(|s| s[0]).collect();
            v.sort_by(f64::total_cmp);
            v[(v.len() * 9 / 10).min(v.len() - 1)]
        };
        if std::env::var_os("AMG_LIVE_ROWS").is_some() {
            for s in &self.0 {
                println!(
                    "{row}: answer → route {:.2} ms: fit {:.2}, predict {:.2}, fuse {:.2}, plan {:.2} ms; changed {}, expanded {}, predicted {}",
                    s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]
                );
            }
        }
        // Through `amg live`: what its replies say it spent on the two requests, the rest
        // being the pipes and JSON on both sides.
        let served = median(8);
        let served = if served.is_finite() {
            format!("; amg live's own handling {served:.2} ms")
        } else {
            String::new()
        };
        println!(
            "{row}: {} answers, median answer → route {:.2} ms (p90 {p90:.2}): fit {:.2}, predict {:.2}, fuse {:.2}, plan {:.2} ms; cells changed {:.0}, expanded {:.0}, predicted {:.0}{served}",
            self.0.len(),
            median(0),
            median(1),
            median(2),
            median(3),
            median(4),
            median(5),
            median(6),
            median(7),
        );
    }
}

fn worst_case(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    gpu: Option<(Arc<dyn Backend>, bool)>,
    case: Case,
) {
    let name = case.name();
    for n in sizes("AMG_LIVE_WORST", &[1024, 4096, 8192]) {
        // A software adapter emulates the GPU on the CPU: its rows at 1024² alone.
        if let Some((gpu, software)) = &gpu
            && (n <= 1024 || !software)
        {
            worst_case_gpu(g, n, gpu.clone());
        }
        if !cpu_rows() {
            continue;
        }
        let count = if n <= 1024 { 300 } else { 1000 };
        let (occ, answers) = case.answers(n, count + 2000);
        let (start, goal) = worst_endpoints(n);
        let label = format!("{n}x{n}/{count}answers");
        g.throughput(Throughput::Elements((n * n) as u64));
        // In-process.
        let mut session =
            Session::new(&occ, worst_params(), Box::new(CpuBackend)).expect("session");
        let layer = session.add_gp_layer(live_layer());
        session
            .observe(layer, answers[..count].to_vec())
            .expect("answers");
        let t = Instant::now();
        let first = session.plan(start, goal).expect("first route");
        println!(
            "{name}/session {label}: first plan (batch fit, predict, fuse, plan) {:.0} ms, {}",
            t.elapsed().as_secs_f64() * 1e3,
            first.work
        );
        let mut from = count;
        let row = BenchmarkId::new(format!("{name}/session"), &label);
        let work = |w: &PlanWork| w.expanded.unwrap_or(0);
        let stages = session_row(
            g,
            row,
            &mut session,
            layer,
            &answers,
            &mut from,
            (start, goal),
            work,
        );
        stages.print(&format!("{name}/session {label}"));
        // The planner alone, on the cost maps of the next answers, interleaved in one run:
        // the kept planner's repair, against A* from scratch (`Planner::route`, what
        // `Session::plan` ran before) and a new D* Lite search on a new planner. In a block
        // of its own: its planners (gigabytes at 8192²) are let go before `amg live` runs.
        {
            let params = session.params().plan;
            let mut prev = session.cost_map().expect("costs");
            let mut kept = Planner::new(&prev, params).expect("planner");
            // A* from scratch as `Session::plan` ran it before: its weights patched, its search
            // buffers warm.
            let mut astar_planner = Planner::new(&prev, params).expect("planner");
            let (sc, gc) = (cell(&session, start), cell(&session, goal));
            kept.replan(sc, gc).expect("route");
            astar_planner.route(sc, gc).expect("route");
            let mut rows: Vec<[f64; 5]> = Vec::new();
            for a in &answers[from..from + 15] {
                session.observe(layer, vec![a.clone()]).expect("answer");
                let costs = session.cost_map().expect("costs");
                // The cells whose cost changed, as the fusion lists them for the session's own.
                let changed: Vec<u32> = (0..costs.data().len())
                    .filter(|&i| costs.data()[i] != prev.data()[i])
                    .map(|i| i as u32)
                    .collect();
                kept.update_cells(&costs, params, &changed);
                astar_planner.update_cells(&costs, params, &changed);
                let t = Instant::now();
                let repaired = kept.replan(sc, gc).expect("route");
                let repair = t.elapsed().as_secs_f64() * 1e3;
                let t = Instant::now();
                let astar = astar_planner.route(sc, gc).expect("route");
                let astar_ms = t.elapsed().as_secs_f64() * 1e3;
                let mut fresh = Planner::new(&costs, params).expect("planner");
                let t = Instant::now();
                let dstar = fresh.replan(sc, gc).expect("route");
                let dstar_ms = t.elapsed().as_secs_f64() * 1e3;
                assert_eq!(repaired.units, dstar.units);
                assert_eq!(repaired.units, astar.units);
                prev = costs;
                rows.push([
                    repair,
                    astar_ms,
                    dstar_ms,
                    repaired.work.changed.unwrap_or(0) as f64,
                    repaired.work.expanded.unwrap_or(0) as f64,
                ]);
            }
            let median = |i: usize| {
                let mut v: Vec<f64> = rows.iter().map(|r| r[i]).collect();
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            println!(
                "{name}/planner {label}: median kept planner {:.2} ms ({:.0} cells changed, {:.0} expanded), A* from scratch (warm) {:.2} ms, a new planner's first D* Lite search {:.2} ms",
                median(0),
                median(3),
                median(4),
                median(1),
                median(2)
            );
        }
        drop(session);
        // Through `amg live`, a subprocess.
        let dir = tempdir();
        let yaml = dir.join("campus.yaml");
        amg_engine::formats::map_server::write(
            &yaml,
            &amg_engine::formats::map_server::MapYaml::new(dir.join("campus.pgm"), RES, [0.0, 0.0]),
            &occ,
            "",
        )
        .expect("campus map");
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
            .args(["live", "--map"])
            .arg(&yaml)
            .args(["--backend", "cpu", "--risk", &worst_risk().to_string()])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("amg live");
        let mut stdin = child.stdin.take().expect("stdin");
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        let mut id = 0u64;
        let mut call = |method: &str, params: serde_json::Value| -> serde_json::Value {
            id += 1;
            let req =
                serde_json::json!({"jsonrpc": "2.0", "id": id, "method": method, "params": params});
            writeln!(stdin, "{req}").expect("request");
            stdin.flush().expect("flush");
            let mut line = String::new();
            stdout.read_line(&mut line).expect("response");
            let mut v: serde_json::Value = serde_json::from_str(&line).expect("JSON");
            assert!(v.get("error").is_none(), "amg live: {v}");
            // Taken, not copied: a client reads its route once.
            v["result"].take()
        };
        let wire = |a: &Observation| serde_json::json!({"x": a.x, "y": a.y, "label": if a.label.value() == Some(1.0) { "crowd" } else { "free" }, "t": a.t});
        let first: Vec<serde_json::Value> = answers[..count].iter().map(wire).collect();
        call("observe", serde_json::json!({ "answers": first }));
        call("plan", serde_json::json!({"start": start, "goal": goal}));
        let call = RefCell::new(call);
        let next = RefCell::new(count);
        let stages = RefCell::new(Stages::default());
        g.bench_function(BenchmarkId::new(format!("{name}/amg_live"), &label), |b| {
            b.iter_custom(|iters| {
                let mut call = call.borrow_mut();
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let mut k = next.borrow_mut();
                    let a = wire(&answers[*k]);
                    *k += 1;
                    let t = Instant::now();
                    let o = call("observe", serde_json::json!({ "answers": [a] }));
                    let r = call("plan", serde_json::json!({"start": start, "goal": goal}));
                    let dt = t.elapsed();
                    total += dt;
                    let ms = &r["ms"];
                    // The layer's stages run in the observe (it holds the answers once
                    // the layer took them), the rest in the plan.
                    let f = |k: &str| {
                        ms[k].as_f64().unwrap_or(0.0) + o["stages"][k].as_f64().unwrap_or(0.0)
                    };
                    let w = |k: &str| r["work"][k].as_f64().unwrap_or(0.0);
                    stages.borrow_mut().0.push([
                        dt.as_secs_f64() * 1e3,
                        f("fit"),
                        f("predict"),
                        f("fuse"),
                        f("plan"),
                        w("changed"),
                        w("expanded"),
                        f64::NAN,
                        o["ms"].as_f64().unwrap_or(f64::NAN) + f("total"),
                    ]);
                }
                total
            })
        });
        stages.borrow().print(&format!("{name}/amg_live {label}"));
        let _ = child.kill();
        let _ = child.wait();
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The worst case on the GPU backend, in-process (on a software adapter only at 1024²):
/// an answer's incremental step (the tiles it reaches predicted again on the device, the
/// rows fused again in place, the kept field repaired) against a full recompute (a new
/// session: fit, predict, fuse and a new field), and their ratio.
fn worst_case_gpu(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    n: usize,
    gpu: Arc<dyn Backend>,
) {
    let count = if n <= 1024 { 300 } else { 1000 };
    let (occ, answers) = worst_answers(n, count + 2000);
    let (start, goal) = worst_endpoints(n);
    let label = format!("{n}x{n}/{count}answers");
    let fresh = |k: usize| {
        let mut s = Session::new(&occ, worst_params(), Box::new(gpu.clone())).expect("session");
        let layer = s.add_gp_layer(live_layer());
        s.observe(layer, answers[..k].to_vec()).expect("answers");
        let t = Instant::now();
        s.plan(start, goal).expect("first route");
        (s, t.elapsed().as_secs_f64() * 1e3)
    };
    let mut full: Vec<f64> = (0..3).map(|k| fresh(count + k).1).collect();
    full.sort_by(f64::total_cmp);
    let (mut session, first) = fresh(count);
    println!("worst/gpu {label}: first plan (batch fit, predict, fuse, plan) {first:.0} ms");
    let mut from = count;
    let row = BenchmarkId::new("worst/gpu_session", &label);
    let work = |w: &PlanWork| w.tile_visits.unwrap_or(0) as usize;
    let st = session_row(
        g,
        row,
        &mut session,
        0,
        &answers,
        &mut from,
        (start, goal),
        work,
    );
    st.print(&format!(
        "worst/gpu {label} (expanded: the field's tile visits)"
    ));
    if !st.0.is_empty() {
        let step = st.median(0);
        println!(
            "worst/gpu {label}: incremental step {step:.0} ms vs full recompute {:.0} ms (median of 3): ratio {:.3}",
            full[1],
            step / full[1]
        );
    }
}

/// Times one answer → route an iteration on `session`, the answers taken from `answers`
/// at `next` on, and keeps each answer's stages (`work` reads the planner's work off the
/// route: nodes expanded on the CPU, the field's tile visits on the GPU).
#[allow(clippy::too_many_arguments)]
fn session_row(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: BenchmarkId,
    session: &mut Session,
    layer: usize,
    answers: &[Observation],
    next: &mut usize,
    (start, goal): ([f64; 2], [f64; 2]),
    work: impl Fn(&PlanWork) -> usize,
) -> Stages {
    let mut stages = Stages::default();
    g.bench_function(id, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let a = answers[*next].clone();
                *next += 1;
                let t = Instant::now();
                session.observe(layer, vec![a]).expect("answer");
                let route = session.plan(start, goal).expect("route");
                let dt = t.elapsed();
                total += dt;
                let r = session.last_report();
                let l = &r.layers[0];
                let plan = dt.as_secs_f64() * 1e3 - l.fit_ms - l.predict_ms - r.fuse_ms;
                stages.0.push([
                    dt.as_secs_f64() * 1e3,
                    l.fit_ms,
                    l.predict_ms,
                    r.fuse_ms,
                    plan,
                    route.work.changed.unwrap_or(0) as f64,
                    work(&route.work) as f64,
                    l.predicted_cells as f64,
                    f64::NAN,
                ]);
            }
            total
        })
    });
    stages
}

/// A fresh folder under the target directory for the subprocess's map.
fn tempdir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("amg-bench-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Whether the CPU rows run (`AMG_LIVE_CPU=0`: the GPU rows alone, for a device check).
fn cpu_rows() -> bool {
    std::env::var("AMG_LIVE_CPU").map_or(true, |v| v != "0")
}

fn bench(c: &mut Criterion) {
    let sizes = sizes("AMG_LIVE_SIZES", &[1024, 2048, 4096]);
    let mut backends: Vec<(&str, Arc<dyn Backend>)> = Vec::new();
    if cpu_rows() {
        backends.push(("cpu", Arc::new(CpuBackend)));
    }
    let mut software = true;
    if std::env::var("AMG_LIVE_GPU").is_ok_and(|v| v == "1")
        && let Some(gpu) = common::open_gpu("live")
    {
        software = gpu.adapter().is_software();
        backends.push(("gpu", Arc::new(gpu)));
    }
    let mut g = c.benchmark_group("live");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    if case_on("worst") {
        let gpu = backends
            .iter()
            .find(|b| b.0 == "gpu")
            .map(|b| (b.1.clone(), software));
        worst_case(&mut g, gpu, Case::Worst);
    }
    if case_on("stream") {
        worst_case(&mut g, None, Case::Stream);
    }
    let sizes = if case_on("loop") { sizes } else { Vec::new() };
    for n in sizes {
        let count = match n {
            ..=1024 => 300,
            _ => 1000,
        };
        let (geo, answers, goal) = campus(n, count);
        let label = format!("{n}x{n}/{count}answers");
        g.throughput(Throughput::Elements((n * n) as u64));
        for (name, backend) in &backends {
            for (tk, tag) in [
                (TimeKernel::Static, "static"),
                (TimeKernel::Exponential, "exponential"),
                (TimeKernel::Gaussian, "gaussian"),
            ] {
                let hyper = GpHyper {
                    time_kernel: tk,
                    ..GpHyper::default()
                };
                g.bench_function(
                    BenchmarkId::new(format!("{name}/{tag}/answer_to_route"), &label),
                    |b| {
                        b.iter_custom(|iters| {
                            let mut s =
                                session(&geo, backend.clone(), hyper, &answers[..count], goal);
                            let mut total = Duration::ZERO;
                            for k in 0..iters as usize {
                                let a = answers[count + k % count].clone();
                                let from = [a.x, a.y];
                                let t = Instant::now();
                                s.observe(0, vec![a]).expect("answer");
                                s.plan(from, goal).expect("route");
                                total += t.elapsed();
                            }
                            total
                        })
                    },
                );
            }
            let all = &answers[..count + 1];
            for (tk, tag) in [
                (TimeKernel::Static, "static"),
                (TimeKernel::Gaussian, "gaussian"),
            ] {
                let hyper = GpHyper {
                    time_kernel: tk,
                    ..GpHyper::default()
                };
                g.bench_function(
                    BenchmarkId::new(format!("{name}/{tag}/batch"), &label),
                    |b| {
                        // From scratch: fit → predict → fuse → plan (the plan is the
                        // session's first, from the newest answer).
                        b.iter(|| session(&geo, backend.clone(), hyper, all, goal))
                    },
                );
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

/// The cell of a point on the session's grid.
fn cell(session: &Session, p: [f64; 2]) -> (usize, usize) {
    session
        .spec()
        .world_to_cell(p[0], p[1])
        .expect("on the grid")
}
