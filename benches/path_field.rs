//! Criterion group `path_field`: the shortest-path field (`path_field` + `path_route` on
//! the device, Dijkstra on the CPU) and the engine's A* beside it.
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
//! * `field/1024x1024_random`, `field/1024x1024_maze`, `field/2048x2048_random`: the field
//!   from the centre (the maze: from a corner) on the CPU (`cpu_dijkstra`) and on the GPU
//!   (tile relaxation over the worklist, costs already on the device, the field left
//!   there, tiles swept in place in alternating orders, `gpu_ordered`, the software
//!   adapter's default, or double-buffered, `gpu_sweeps`, the hardware default;
//!   `gpu_readback`: reading that field back). The maze is a seeded depth-first
//!   maze with 1-cell corridors, the worklist's worst case. The GPU's global pass count
//!   is printed per case. Without an adapter the GPU rows are skipped with a message.
//! * `field/maze512-1-9`, `field/maze512-32-9`: the same on Moving AI's mazes (1-cell and
//!   32-cell corridors) from their first free cell; skipped when `../shared` is absent.
//!
//! The planner and the inputs are built outside the timed loop.
//! Run: `cargo bench --bench plan` (`-- field` for the field rows alone).

mod common;

use amg_engine::GridSpec;
use amg_engine::costmap::{CostMap, LETHAL};
use amg_engine::formats::movingai;
use amg_engine::gpu::{FieldSolver, Gpu};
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

/// A seeded depth-first maze on an `n`×`n` grid: cells with odd row and column are rooms,
/// walls between them knocked down along the DFS tree, so every corridor is 1 cell wide.
fn maze(n: usize) -> CostMap {
    let mut s: u64 = 0xDEAD_BEEF_1234_5678;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let mut costs = vec![LETHAL; n * n];
    let rooms = (n - 1) / 2;
    let mut seen = vec![false; rooms * rooms];
    let mut stack = vec![(0usize, 0usize)];
    seen[0] = true;
    costs[n + 1] = 0;
    while let Some(&(r, c)) = stack.last() {
        let mut next = Vec::with_capacity(4);
        for (dr, dc) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
            let (nr, nc) = (r as isize + dr, c as isize + dc);
            if nr >= 0
                && nc >= 0
                && (nr as usize) < rooms
                && (nc as usize) < rooms
                && !seen[nr as usize * rooms + nc as usize]
            {
                next.push((nr as usize, nc as usize));
            }
        }
        if next.is_empty() {
            stack.pop();
            continue;
        }
        let (nr, nc) = next[(rnd() % next.len() as u64) as usize];
        seen[nr * rooms + nc] = true;
        costs[(2 * nr + 1) * n + 2 * nc + 1] = 0;
        costs[(r + nr + 1) * n + c + nc + 1] = 0;
        stack.push((nr, nc));
    }
    CostMap::new(GridSpec::new(n, n, 1.0, [0.0, 0.0]).expect("grid"), costs).expect("costs")
}

/// CPU Dijkstra against the GPU field on one map.
fn field_rows(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    gpu: Option<&Gpu>,
    name: &str,
    costs: &CostMap,
    start: (usize, usize),
) {
    let params = PlanParams {
        corner_cutting: true,
        ..PlanParams::default()
    };
    let planner = Planner::new(costs, params).expect("planner");
    g.throughput(Throughput::Elements(costs.data().len() as u64));
    g.bench_function(format!("field/{name}/cpu_dijkstra"), |b| {
        b.iter(|| planner.field(start).expect("field"))
    });
    let Some(gpu) = gpu else {
        println!("plan/field/{name}/gpu: skipped, wgpu finds no adapter");
        return;
    };
    let device = gpu.upload_costs(costs).expect("upload");
    let cpu = planner.field(start).expect("field").cost;
    let mut last = None;
    for solver in [FieldSolver::Ordered, FieldSolver::Sweeps] {
        let tag = match solver {
            FieldSolver::Ordered => "gpu_ordered",
            FieldSolver::Sweeps => "gpu_sweeps",
        };
        let field = gpu
            .field_with(&device, params, start, solver)
            .expect("field");
        // The two must agree before their times mean anything.
        let dev = gpu.read_field(&field).expect("readback");
        let worst = cpu
            .iter()
            .zip(&dev)
            .filter(|(a, _)| a.is_finite())
            .map(|(a, b)| (a - b).abs() / a.max(1e-30))
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-5,
            "{name}: GPU field ({tag}) differs by {worst:e} relative"
        );
        println!(
            "plan/field/{name}/{tag}: {} global passes, {} tile visits ({} tiles), {} sweeps, worst relative difference {worst:.1e}",
            field.passes,
            field.tile_visits,
            costs.spec().width().div_ceil(16) * costs.spec().height().div_ceil(16),
            field.sweeps
        );
        g.bench_function(format!("field/{name}/{tag}"), |b| {
            b.iter(|| {
                gpu.field_with(&device, params, start, solver)
                    .expect("field")
                    .passes
            })
        });
        last = Some(field);
    }
    let field = last.expect("a field");
    g.bench_function(format!("field/{name}/gpu_readback"), |b| {
        b.iter(|| gpu.read_field(&field).expect("readback").len())
    });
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
    let mut g = c.benchmark_group("path_field");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));

    let gpu = common::open_gpu("plan");
    field_rows(
        &mut g,
        gpu.as_ref(),
        "1024x1024_random",
        &random_costs(1024),
        (512, 512),
    );
    field_rows(&mut g, gpu.as_ref(), "1024x1024_maze", &maze(1024), (1, 1));
    field_rows(
        &mut g,
        gpu.as_ref(),
        "2048x2048_random",
        &random_costs(2048),
        (1024, 1024),
    );
    // Moving AI's mazes: 1-cell and 32-cell corridors, from the first free cell.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/movingai");
    for name in ["maze512-1-9", "maze512-32-9"] {
        let path = dir.join(format!("{name}.map"));
        if !path.exists() {
            println!("plan/field/{name}: skipped, {} is absent", path.display());
            continue;
        }
        let occ = movingai::read(&path, 1.0).expect("map reads");
        let costs = CostMap::from_occupancy(&occ);
        let w = costs.spec().width();
        let first = costs
            .data()
            .iter()
            .position(|&c| c == 0)
            .expect("a free cell");
        field_rows(&mut g, gpu.as_ref(), name, &costs, (first / w, first % w));
    }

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
