//! Criterion group `live`: one new answer → a new route, through the live session
//! (`Session::observe` then `Session::plan`: the factor extended by one row, the layer
//! updated in its dirty window, the cost map re-fused there, the planner's weights patched
//! there, A* from the robot's position), beside the batch pipeline on the same inputs in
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
//! Run: `cargo bench --bench live` (`AMG_LIVE_SIZES=1024` for the smallest case only;
//! `AMG_LIVE_GPU=1` to add the GPU rows, which on a software adapter take minutes).

mod common;

use amg_engine::backend::{Backend, CpuBackend};
use amg_engine::costmap::{CostMap, Inflation};
use amg_engine::gp::GpHyper;
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::Observation;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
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

fn bench(c: &mut Criterion) {
    let sizes: Vec<usize> = std::env::var("AMG_LIVE_SIZES")
        .ok()
        .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1024, 2048, 4096]);
    let mut backends: Vec<(&str, Arc<dyn Backend>)> = vec![("cpu", Arc::new(CpuBackend))];
    if std::env::var("AMG_LIVE_GPU").is_ok_and(|v| v == "1")
        && let Some(gpu) = common::open_gpu("live")
    {
        backends.push(("gpu", Arc::new(gpu)));
    }
    let mut g = c.benchmark_group("live");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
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
