//! Criterion group `plan`: the engine's planners on the CPU.
//!
//! * `field/2048x2048_random`: Dijkstra from the centre to every cell of a 2048² grid of
//!   random costs 0..252 (NavFn weights 50 + 0.8·c), corner cutting allowed (the setting in
//!   which scikit-image's `MCP_Geometric` is the same computation; `benches/plan_vs_skimage.py`
//!   times that side by side).
//! * `boston_1024_every_10th`: A* on every 10th scenario of Moving AI's `Boston_0_1024`
//!   (384 problems, neutral 1, factor 0, no corner cutting), the engine against the
//!   `pathfinding` crate's `astar` with the same octile heuristic, costs in fixed point
//!   (1e-6 m) since it needs an `Ord` cost. Needs `../shared/data/movingai/`; skipped
//!   with a message when absent.
//!
//! The planner and the inputs are built outside the timed loop.
//! Run: `cargo bench --bench plan`.

use amg_engine::GridSpec;
use amg_engine::costmap::{CostMap, LETHAL};
use amg_engine::formats::movingai;
use amg_engine::plan::{PlanParams, Planner};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::path::PathBuf;
use std::time::Duration;

fn random_costs(n: usize) -> CostMap {
    let mut s: u64 = 0x1234_5678_9ABC_DEF1;
    let costs = (0..n * n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 253) as u8
        })
        .collect();
    CostMap::new(GridSpec::new(n, n, 1.0, [0.0, 0.0]).expect("grid"), costs).expect("costs")
}

struct Problem {
    start: (usize, usize),
    goal: (usize, usize),
}

fn boston() -> Option<(CostMap, Vec<Problem>)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/movingai");
    if !dir.exists() {
        println!(
            "plan/boston_1024_every_10th: skipped, {} is absent",
            dir.display()
        );
        return None;
    }
    let occ = movingai::read(&dir.join("Boston_0_1024.map"), 1.0).expect("map reads");
    let scen = std::fs::read_to_string(dir.join("Boston_0_1024.map.scen")).expect("scenarios read");
    let problems = scen
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with("version"))
        .step_by(10)
        .map(|l| {
            let f: Vec<usize> = l
                .split('\t')
                .skip(4)
                .take(4)
                .map(|v| v.parse().expect("integer"))
                .collect();
            Problem {
                start: (f[1], f[0]),
                goal: (f[3], f[2]),
            }
        })
        .collect();
    Some((CostMap::from_occupancy(&occ), problems))
}

/// The pathfinding crate's A* on the same grid and rules, costs in micrometres.
fn pathfinding_astar(costs: &CostMap, p: &Problem) -> u64 {
    const STRAIGHT: u64 = 1_000_000;
    const DIAGONAL: u64 = 1_414_214;
    let (w, h) = (
        costs.spec().width() as isize,
        costs.spec().height() as isize,
    );
    let free = |r: isize, c: isize| {
        r >= 0 && c >= 0 && r < h && c < w && costs.get(r as usize, c as usize) != LETHAL
    };
    let goal = (p.goal.0 as isize, p.goal.1 as isize);
    let (_, cost) = pathfinding::prelude::astar(
        &(p.start.0 as isize, p.start.1 as isize),
        |&(r, c)| {
            let mut next = Vec::with_capacity(8);
            for (dr, dc) in [
                (-1, 0),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (-1, 1),
                (1, -1),
                (1, 1),
            ] {
                if !free(r + dr, c + dc) {
                    continue;
                }
                if dr != 0 && dc != 0 {
                    if !(free(r + dr, c) && free(r, c + dc)) {
                        continue;
                    }
                    next.push(((r + dr, c + dc), DIAGONAL));
                } else {
                    next.push(((r + dr, c + dc), STRAIGHT));
                }
            }
            next
        },
        |&(r, c)| {
            let (dr, dc) = (
                (r - goal.0).unsigned_abs() as u64,
                (c - goal.1).unsigned_abs() as u64,
            );
            STRAIGHT * dr.max(dc) + (DIAGONAL - STRAIGHT) * dr.min(dc)
        },
        |&n| n == goal,
    )
    .expect("every scenario is solvable");
    cost
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("plan");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));

    let costs = random_costs(2048);
    let planner = Planner::new(
        &costs,
        PlanParams {
            corner_cutting: true,
            ..PlanParams::default()
        },
    )
    .expect("planner");
    g.throughput(Throughput::Elements(costs.data().len() as u64));
    g.bench_function("field/2048x2048_random/engine", |b| {
        b.iter(|| planner.field((1024, 1024)).expect("field"))
    });

    if let Some((costs, problems)) = boston() {
        let params = PlanParams {
            neutral: 1.0,
            factor: 0.0,
            ..PlanParams::default()
        };
        let planner = Planner::new(&costs, params).expect("planner");
        // The two must agree before their times mean anything.
        for p in &problems {
            let ours = planner.route(p.start, p.goal).expect("route").cost;
            let theirs = pathfinding_astar(&costs, p) as f64 * 1e-6;
            assert!(
                (ours - theirs).abs() < 1e-3,
                "{:?}→{:?}: engine {ours}, pathfinding {theirs}",
                p.start,
                p.goal
            );
        }
        g.throughput(Throughput::Elements(problems.len() as u64));
        g.bench_function("boston_1024_every_10th/engine_astar", |b| {
            b.iter(|| {
                problems
                    .iter()
                    .map(|p| planner.route(p.start, p.goal).expect("route").cost)
                    .sum::<f64>()
            })
        });
        g.bench_function("boston_1024_every_10th/pathfinding_astar", |b| {
            b.iter(|| {
                problems
                    .iter()
                    .map(|p| pathfinding_astar(&costs, p))
                    .sum::<u64>()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
