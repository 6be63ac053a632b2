//! Bench `scale` (issue 20): the crowd layer fitted and predicted at campus scale, the
//! local model (`FitMethod::Local`) beside the exact dense one where that fits.
//!
//! Answers every 3 m along a street grid (streets every 30 m over the grid's square),
//! as many passes as the count needs, each pass shifted and jittered by up to ½ m, a third
//! of them crowd; under the Gaussian kernel the passes are a day apart (3 s between
//! answers within one), so only the newest pass is in the time window. Per case: fit,
//! predict (mean and variance, every cell), the process's peak memory over the case
//! (`VmHWM`, reset through `/proc/self/clear_refs`), the local model's bounds, and where
//! the dense model fits (≤ 8,000 answers) its own fit and predict and the local layer's
//! measured difference from it on a 400×400-cell window around the middle answer.
//!
//! **Live** (`AMG_SCALE_LIVE=CELLS:N/N/...[:KERNEL],...`, default `4096:1000/4000/10000`): a
//! `Session` on a free CELLS² map (static kernel, or `gaussian`: the answers' times as
//! above, the session's clock the newest answer's; the default `auto` method: dense up to
//! 4,096 answers, then local and grown answer by answer) given the first N answers as a
//! batch, then 30 more one by one, each `observe` → `update` → `plan` from the west end
//! of a street to its east end timed; per N the median answer → route with its split
//! (fit, predict, fuse, plan), the largest local solve, and the process's resident memory;
//! and, counted by this bench's allocator (bytes allocated less bytes freed, every heap
//! allocation of the process), the heap held after those answers, and what it gained
//! over them after the first (which lets the batch fit's factor go), per answer.
//! `AMG_SCALE_LIVE_ANSWERS` (default 30) sets how many.
//!
//! **Grow** (`AMG_SCALE_GROW=CELLS:FROM:TO:STEP`, none by default): one such session given
//! FROM answers as a batch, then every answer up to TO one by one, each → route; every
//! STEP answers a row: the medians over the last STEP (answer → route and its split), the
//! heap held and the resident memory; then the heap's least-squares slope per answer over
//! the rows (a vector's doubling shows as a step; the slope amortises it).
//! `AMG_SCALE_METHOD=local` (or `dense`) fixes the layer's method.
//!
//! **Feed** (`AMG_SCALE_FEED=CELLS:CHUNK:N/N/...`, none by default; issue 38's fixed-density
//! rows are `16384:5000:1000/10000/100000`): one session on the free CELLS² street grid,
//! static kernel, fed the answers in chunks of CHUNK (`observe` then `update_layers`, as
//! `amg live` admits them) up to each N, and at each N the live answers one by one, each →
//! route; a row per N (the feed's time since the last row, the answer → route and its split,
//! the heap held), then the heap's slope per answer, and the same answers fitted and
//! predicted in one batch (`amg map`'s work) for the feed's time beside it.
//!
//! Run: `cargo bench --bench scale` (the default cases, ~15 min on the 2-core machine);
//! `AMG_SCALE=CELLS:ANSWERS:KERNEL,...` picks cases (KERNEL `static` or `gaussian`), e.g.
//! `AMG_SCALE=4096:20000:static`; `AMG_SCALE=` (empty) runs the live cases alone.

use amg_engine::GridSpec;
use amg_engine::backend::CpuBackend;
use amg_engine::formats::OccupancyGrid;
use amg_engine::gp::{DEFAULT_TIME_SCALE, FitMethod, GpHyper, GpModel, PredictMode, TrainingSet};
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::Observation;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use stats_alloc::{INSTRUMENTED_SYSTEM, StatsAlloc};
use std::alloc::System;
use std::time::Instant;

/// The system allocator, counting what it holds out.
#[global_allocator]
static ALLOCATOR: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Heap bytes the process holds now.
fn heap() -> isize {
    let s = ALLOCATOR.stats();
    // A reallocation's growth or shrinkage is counted in the two totals as well.
    s.bytes_allocated as isize - s.bytes_deallocated as isize
}

const RES: f64 = 0.1;
const TOLERANCE: f64 = 1e-6;

/// `n` answers along the street grid of a `side` m square (see the module docs).
fn streets(side: f64, n: usize, timed: bool) -> TrainingSet {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut pts, mut ys, mut ts) = (Vec::new(), Vec::new(), Vec::new());
    let mut pass = 0;
    'all: loop {
        let mut street = 15.0;
        let mut k = 0.0;
        while street < side {
            let mut t = 3.0 * rnd();
            while t < side {
                for p in [[t, street], [street, t]] {
                    if pts.len() == n {
                        break 'all;
                    }
                    let q = [
                        (p[0] + rnd() - 0.5).clamp(0.0, side),
                        (p[1] + rnd() - 0.5).clamp(0.0, side),
                    ];
                    pts.push(q);
                    ys.push(if rnd() < 0.33 { 1.0 } else { 0.0 });
                    ts.push(pass as f64 * 86_400.0 + 3.0 * k);
                    k += 1.0;
                }
                t += 3.0;
            }
            street += 30.0;
        }
        pass += 1;
    }
    let weights = vec![1.0; pts.len()];
    let times = if timed { ts } else { vec![f64::NAN; pts.len()] };
    TrainingSet::with_times(pts, ys, weights, times).expect("answers")
}

/// `amg map`'s defaults with the Gaussian time kernel when `timed`, else the static one.
fn hyper_for(timed: bool) -> GpHyper {
    GpHyper {
        time_kernel: if timed {
            TimeKernel::Gaussian
        } else {
            TimeKernel::Static
        },
        time_scale: DEFAULT_TIME_SCALE,
        ..GpHyper::default()
    }
}

/// The process's peak resident memory since the last reset, bytes.
fn peak_rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// The process's resident memory now, bytes.
fn rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A free `cells`² map, `n` street answers on it (with their times when `timed`), and
/// the route's ends: along the street nearest the middle, from end to end.
fn live_map(
    cells: usize,
    n: usize,
    timed: bool,
) -> (Vec<Observation>, OccupancyGrid, [f64; 2], [f64; 2]) {
    let side = cells as f64 * RES;
    let all = streets(side, n, timed);
    let obs: Vec<Observation> = all
        .points()
        .iter()
        .zip(all.targets())
        .zip(all.times())
        .map(|((p, y), t)| Observation {
            t: timed.then_some(*t),
            ..Observation::new(p[0], p[1], *y)
        })
        .collect();
    let grid = GridSpec::new(cells, cells, RES, [0.0, 0.0]).expect("grid");
    let occ = OccupancyGrid::from_blocks(grid, 0.0, &[]);
    let street = 15.0 + 30.0 * ((side / 2.0 - 15.0) / 30.0).floor();
    (obs, occ, [1.0, street], [side - 1.0, street])
}

/// A live session's answers, each observed, updated and routed: its answer → route time
/// and the update's split (ms).
#[derive(Default)]
struct Samples {
    total: Vec<f64>,
    fit: Vec<f64>,
    pred: Vec<f64>,
    fuse: Vec<f64>,
    plan: Vec<f64>,
}

impl Samples {
    /// One answer `a` into layer `layer` of `s`, updated, then the route `start` → `goal`.
    fn answer(
        &mut self,
        s: &mut Session,
        layer: usize,
        a: &Observation,
        start: [f64; 2],
        goal: [f64; 2],
    ) {
        let t = Instant::now();
        s.observe(layer, vec![a.clone()]).expect("answer");
        let r = s.update(None).expect("update").clone();
        let tp = Instant::now();
        s.plan(start, goal).expect("route");
        self.plan.push(tp.elapsed().as_secs_f64() * 1e3);
        self.total.push(t.elapsed().as_secs_f64() * 1e3);
        self.fit.push(r.layers[0].fit_ms);
        self.pred.push(r.layers[0].predict_ms);
        self.fuse.push(r.fuse_ms);
    }

    /// A row's cells: answer → route, median (p90), then the medians of fit, predict,
    /// fuse and plan.
    fn cells(&mut self) -> String {
        let mut sorted = self.total.clone();
        sorted.sort_by(f64::total_cmp);
        format!(
            "{:.1} ms ({:.1}) | {:.1} | {:.1} | {:.1} | {:.1}",
            median(&mut self.total),
            sorted[sorted.len() * 9 / 10],
            median(&mut self.fit),
            median(&mut self.pred),
            median(&mut self.fuse),
            median(&mut self.plan),
        )
    }
}

/// The live cases (see the module docs).
fn live(spec: &str) {
    let method: FitMethod = std::env::var("AMG_SCALE_METHOD")
        .unwrap_or_else(|_| "auto".to_string())
        .parse()
        .expect("AMG_SCALE_METHOD: auto, dense or local");
    println!(
        "| cells | answers | kernel | answer → route, median (p90) | fit | predict | fuse | plan | largest local solve | method | resident memory | heap held | heap gained a live answer |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let fed = live_answers();
    for case in spec.split(',').filter(|c| !c.trim().is_empty()) {
        let f: Vec<&str> = case.trim().split(':').collect();
        let cells: usize = f[0].parse().expect("CELLS:N/N/...[:KERNEL]");
        let counts: Vec<usize> = f
            .get(1)
            .expect("CELLS:N/N/...[:KERNEL]")
            .split('/')
            .map(|n| n.parse().expect("answers"))
            .collect();
        let timed = match f.get(2) {
            None | Some(&"static") => false,
            Some(&"gaussian") => true,
            Some(k) => panic!("AMG_SCALE_LIVE: kernel {k}: static or gaussian"),
        };
        let hyper = hyper_for(timed);
        let most = counts.iter().copied().max().unwrap_or(0) + fed;
        let (obs, occ, start, goal) = live_map(cells, most, timed);
        for n in counts {
            let mut s = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend))
                .expect("session");
            let layer = s.add_gp_layer(LayerSpec {
                method,
                ..LayerSpec::new("crowd", hyper)
            });
            s.observe(layer, obs[..n].to_vec()).expect("answers");
            s.plan(start, goal).expect("first route");
            let mut samples = Samples::default();
            let mut solve = (0usize, 0.0f64);
            let mut before = heap();
            for (k, a) in obs[n..n + fed].iter().enumerate() {
                if k == 1 {
                    // After the first: it lets go of the batch fit's factor and makes the
                    // grown model's own state (the answers' vectors take room to grow).
                    before = heap();
                }
                samples.answer(&mut s, layer, a, start, goal);
                if let Some((m, reach, _, _)) = s.model(0).and_then(|m| m.last_local_solve()) {
                    solve = (solve.0.max(m), solve.1.max(reach));
                }
            }
            let held = heap();
            let gained = (held as f64 - before as f64) / (fed - 1).max(1) as f64;
            let method = s.last_report().layers[0].method;
            println!(
                "| {cells}² | {n} | {} | {} | {} | {method} | {:.2} GiB | {:.1} MiB | {gained:.0} B |",
                if timed { "gaussian" } else { "static" },
                samples.cells(),
                if solve.0 > 0 {
                    format!("{} answers, {:.0} m", solve.0, solve.1)
                } else {
                    "—".to_string()
                },
                rss() as f64 / (1u64 << 30) as f64,
                held as f64 / (1u64 << 20) as f64,
            );
        }
    }
}

/// The grow case (see the module docs): `CELLS:FROM:TO:STEP`.
fn grow(spec: &str) {
    let f: Vec<usize> = spec
        .split(':')
        .map(|v| {
            v.trim()
                .parse()
                .expect("AMG_SCALE_GROW: CELLS:FROM:TO:STEP")
        })
        .collect();
    let [cells, from, to, step] = f[..] else {
        panic!("AMG_SCALE_GROW: CELLS:FROM:TO:STEP");
    };
    let (obs, occ, start, goal) = live_map(cells, to, false);
    let mut s =
        Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).expect("session");
    let layer = s.add_gp_layer(LayerSpec::new("crowd", GpHyper::default()));
    s.observe(layer, obs[..from].to_vec()).expect("answers");
    s.plan(start, goal).expect("first route");
    println!(
        "| cells | answers | answer → route, median (p90) | fit | predict | fuse | plan | method | heap held | resident memory |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut rows: Vec<(f64, f64)> = Vec::new();
    let mut samples = Samples::default();
    for (k, a) in obs[from..to].iter().enumerate() {
        samples.answer(&mut s, layer, a, start, goal);
        let n = from + k + 1;
        if (n - from) % step == 0 {
            let held = heap() as f64;
            if k >= step {
                // The first row holds what the batch fit let go of at the first answer.
                rows.push((n as f64, held));
            }
            println!("| {cells}² | {n} | {} |", row_tail(&mut samples, &s, held));
            samples = Samples::default();
        }
    }
    if rows.len() >= 2 {
        println!(
            "heap slope over the rows: {:.0} bytes an answer (least squares over {} rows)",
            slope(&rows),
            rows.len()
        );
    }
}

/// The fixed-density live rows (issue 38; `AMG_SCALE_FEED=CELLS:CHUNK:N/N/...`, none by
/// default): one session on the free CELLS² street grid, static kernel, fed the answers in
/// chunks of CHUNK (each `observe` then `update_layers`, as `amg live` takes them) up to
/// each N, and at each N `AMG_SCALE_LIVE_ANSWERS` answers one by one, each → route (the
/// same start and goal); then a new session given all the answers held in one `observe`
/// (what `amg map` fits and predicts) for the feed's time beside it, and the heap's slope
/// per answer over the rows.
fn feed(spec: &str) {
    let f: Vec<&str> = spec.split(':').collect();
    let [cells, chunk, counts] = f[..] else {
        panic!("AMG_SCALE_FEED: CELLS:CHUNK:N/N/...");
    };
    let cells: usize = cells.trim().parse().expect("AMG_SCALE_FEED: CELLS");
    let chunk: usize = chunk.trim().parse().expect("AMG_SCALE_FEED: CHUNK");
    let counts: Vec<usize> = counts
        .split('/')
        .map(|n| n.trim().parse().expect("AMG_SCALE_FEED: N"))
        .collect();
    let fed = live_answers();
    let most = counts.iter().copied().max().unwrap_or(0) + fed * counts.len();
    let (obs, occ, start, goal) = live_map(cells, most, false);
    let mut s =
        Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).expect("session");
    let layer = s.add_gp_layer(LayerSpec::new("crowd", hyper_for(false)));
    println!(
        "| cells | answers held | fed since the last row (chunks of {chunk}) | answer → route, median (p90) | fit | predict | fuse | plan | method | heap held | resident memory |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let (mut held, mut feeding) = (0usize, 0.0f64);
    let mut rows: Vec<(f64, f64)> = Vec::new();
    let mut planned = false;
    for n in counts {
        let t = Instant::now();
        let mut chunks = 0;
        while held < n {
            let next = (held + chunk).min(n);
            s.observe(layer, obs[held..next].to_vec()).expect("answers");
            s.update_layers(None).expect("update");
            held = next;
            chunks += 1;
        }
        let fed_s = t.elapsed().as_secs_f64();
        feeding += fed_s;
        if !planned {
            let t = Instant::now();
            s.plan(start, goal).expect("first route");
            println!(
                "feed {cells}²: the first plan {:.1} s",
                t.elapsed().as_secs_f64()
            );
            planned = true;
        }
        let mut samples = Samples::default();
        for a in &obs[held..held + fed] {
            samples.answer(&mut s, layer, a, start, goal);
        }
        held += fed;
        let heap_held = heap() as f64;
        rows.push((held as f64, heap_held));
        println!(
            "| {cells}² | {held} | {fed_s:.1} s ({chunks}) | {} |",
            row_tail(&mut samples, &s, heap_held)
        );
    }
    drop(s);
    println!("feed {cells}²: {feeding:.1} s feeding, the measured answers' own time aside");
    println!(
        "heap slope: {:.0} bytes an answer over {} rows",
        slope(&rows),
        rows.len()
    );
    // The same answers in one batch, as `amg map` fits and predicts them.
    let t = Instant::now();
    let mut b =
        Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).expect("session");
    let layer = b.add_gp_layer(LayerSpec::new("crowd", hyper_for(false)));
    b.observe(layer, obs[..held].to_vec()).expect("answers");
    b.update_layers(None).expect("update");
    let batch = t.elapsed().as_secs_f64();
    println!(
        "feed {cells}²: {held} answers in one batch {batch:.1} s (fit {:.1} s, predict {:.1} s); fed in chunks / batch {:.2}",
        b.last_report().layers[0].fit_ms / 1e3,
        b.last_report().layers[0].predict_ms / 1e3,
        feeding / batch
    );
}

/// A grow or feed row's last cells: the answers' times (see [`Samples::cells`]), the layer's
/// method, the heap held (`held` bytes) and the resident memory.
fn row_tail(samples: &mut Samples, s: &Session, held: f64) -> String {
    format!(
        "{} | {} | {:.1} MiB | {:.2} GiB",
        samples.cells(),
        s.last_report().layers[0].method,
        held / (1u64 << 20) as f64,
        rss() as f64 / (1u64 << 30) as f64,
    )
}

/// The least-squares slope of `(x, y)` rows (0 with fewer than two).
fn slope(rows: &[(f64, f64)]) -> f64 {
    if rows.len() < 2 {
        return 0.0;
    }
    let m = rows.len() as f64;
    let (sx, sy) = rows.iter().fold((0.0, 0.0), |(a, b), r| (a + r.0, b + r.1));
    let (mx, my) = (sx / m, sy / m);
    let (sxy, sxx) = rows.iter().fold((0.0, 0.0), |(a, b), r| {
        (a + (r.0 - mx) * (r.1 - my), b + (r.0 - mx) * (r.0 - mx))
    });
    sxy / sxx
}

/// Answers timed one by one at each row (`AMG_SCALE_LIVE_ANSWERS`, default 30).
fn live_answers() -> usize {
    std::env::var("AMG_SCALE_LIVE_ANSWERS")
        .ok()
        .map(|v| v.parse().expect("AMG_SCALE_LIVE_ANSWERS: a count"))
        .unwrap_or(30)
}

fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn worst(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn main() {
    let cases: Vec<(usize, usize, bool)> = std::env::var("AMG_SCALE")
        .unwrap_or_else(|_| {
            "4096:1000:static,4096:8000:static,4096:20000:static,4096:20000:gaussian,16384:100000:static"
                .to_string()
        })
        .split(',')
        .filter(|c| !c.trim().is_empty())
        .map(|c| {
            let f: Vec<&str> = c.trim().split(':').collect();
            (
                f[0].parse().expect("cells"),
                f[1].parse().expect("answers"),
                f.get(2) == Some(&"gaussian"),
            )
        })
        .collect();
    if !cases.is_empty() {
        println!(
            "| cells | answers (in the window) | kernel | local fit | local predict | peak memory | bounds (μ, σ²) | dense fit + predict | measured vs dense (μ, σ²) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
    }
    for (cells, n, timed) in cases {
        let side = cells as f64 * RES;
        let hyper = hyper_for(timed);
        let all = streets(side, n, timed);
        let at = all.newest().unwrap_or(0.0);
        let (data, _) = all.window(&hyper, at).expect("window");
        let grid = GridSpec::new(cells, cells, RES, [0.0, 0.0]).expect("grid");
        let mode = PredictMode::Compact {
            tolerance: TOLERANCE,
        };
        reset_peak();
        let t = Instant::now();
        let local = GpModel::fit_local(&data, hyper, TOLERANCE).expect("local fit");
        let fit = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let layer = local
            .predict_grid(&grid, mode, None)
            .expect("local predict");
        let predict = t.elapsed().as_secs_f64();
        let peak = peak_rss() as f64 / (1u64 << 30) as f64;
        let bounds = layer.bounds.expect("a local layer has bounds");
        drop(layer);
        let dense = if data.len() <= 8000 {
            let t = Instant::now();
            let exact = GpModel::fit(&data, hyper).expect("dense fit");
            let fit_d = t.elapsed().as_secs_f64();
            // 40 m × 40 m around the middle answer: streets, a crossing and blocks.
            let mid = data.points()[data.len() / 2];
            let corner = |v: f64| (v - 20.0).clamp(0.0, side - 40.0);
            let window =
                GridSpec::new(400, 400, RES, [corner(mid[0]), corner(mid[1])]).expect("window");
            let t = Instant::now();
            let e = exact
                .predict_grid(&window, mode, None)
                .expect("dense predict");
            let pred_d = t.elapsed().as_secs_f64() * (grid.cells() as f64 / window.cells() as f64);
            let l = local
                .predict_grid(&window, mode, None)
                .expect("local window");
            let (dm, dv) = (worst(&l.mean, &e.mean), worst(&l.variance, &e.variance));
            assert!(dm <= bounds[0] + TOLERANCE && dv <= bounds[1] + 2.0 * TOLERANCE);
            format!("{fit_d:.2} s + {pred_d:.1} s (window, scaled) | {dm:.1e}, {dv:.1e} |")
        } else {
            "— | — |".to_string()
        };
        println!(
            "| {cells}² | {n} ({}) | {} | {fit:.2} s | {predict:.1} s | {peak:.2} GiB | {:.1e}, {:.1e} | {dense}",
            data.len(),
            if timed { "gaussian" } else { "static" },
            bounds[0],
            bounds[1],
        );
    }
    live(&std::env::var("AMG_SCALE_LIVE").unwrap_or_else(|_| "4096:1000/4000/10000".to_string()));
    if let Ok(g) = std::env::var("AMG_SCALE_GROW") {
        grow(&g);
    }
    if let Ok(f) = std::env::var("AMG_SCALE_FEED") {
        feed(&f);
    }
}
