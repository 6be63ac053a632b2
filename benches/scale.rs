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
//! Run: `cargo bench --bench scale` (the default cases, ~15 min on the 2-core machine);
//! `AMG_SCALE=CELLS:ANSWERS:KERNEL,...` picks cases (KERNEL `static` or `gaussian`), e.g.
//! `AMG_SCALE=4096:20000:static`.

use amg_engine::GridSpec;
use amg_engine::gp::{DEFAULT_TIME_SCALE, GpHyper, GpModel, PredictMode, TrainingSet};
use amg_engine::kernel::TimeKernel;
use std::time::Instant;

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

/// The process's peak resident memory since the last reset, bytes.
fn peak_rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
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
        .map(|c| {
            let f: Vec<&str> = c.trim().split(':').collect();
            (
                f[0].parse().expect("cells"),
                f[1].parse().expect("answers"),
                f.get(2) == Some(&"gaussian"),
            )
        })
        .collect();
    println!(
        "| cells | answers (in the window) | kernel | local fit | local predict | peak memory | bounds (μ, σ²) | dense fit + predict | measured vs dense (μ, σ²) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (cells, n, timed) in cases {
        let side = cells as f64 * RES;
        let hyper = GpHyper {
            time_kernel: if timed {
                TimeKernel::Gaussian
            } else {
                TimeKernel::Static
            },
            time_scale: DEFAULT_TIME_SCALE,
            ..GpHyper::default()
        };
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
}
