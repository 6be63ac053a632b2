//! Criterion group `replan`: what a robot pays when one new answer arrives — refit the
//! GP with it, predict the crowd layer, fuse it with the geometric map, plan the route —
//! on a campus-like map (four buildings, 0.1 m cells) at 512², 1024² and 2048² cells,
//! with answers every 3 m along a loop through it.
//!
//! * `cpu`: fit (faer) → `predict_grid` (compact) → `gp_value` + `fuse` → `Planner::new`
//!   + A*.
//! * `gpu`: fit (faer, on the host) → `predict_on_device` → `fuse_on_device` →
//!   `plan` (the field and the descent on the device): only the route comes back. The geometric map
//!   is uploaded once, outside the timed loop, as a robot would keep it there.
//!
//! Run: `cargo bench --bench replan`.

mod common;

use amg_engine::costmap::{self, CostMap, Inflation};
use amg_engine::gp::{GpHyper, GpModel, PredictMode, TrainingSet};
use amg_engine::plan::{PlanParams, Planner};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::time::Duration;

const RES: f64 = 0.1;

/// The map, the answers so far and the new one, the start and the goal.
#[allow(clippy::type_complexity)]
fn campus(
    n: usize,
) -> (
    CostMap,
    Vec<[f64; 2]>,
    Vec<f64>,
    (usize, usize),
    (usize, usize),
) {
    let side = n as f64 * RES;
    let (occ, points) = common::campus(n, RES);
    let spec = *occ.spec();
    let geo = CostMap::geometric(&occ, &Inflation::default()).expect("geometric");
    let pts: Vec<[f64; 2]> = points.iter().map(|(p, _)| *p).collect();
    let y: Vec<f64> = points.iter().map(|(_, c)| f64::from(*c)).collect();
    let cell = |x: f64, y: f64| spec.world_to_cell(x, y).expect("inside");
    (
        geo,
        pts,
        y,
        cell(0.03 * side, 0.5 * side),
        cell(0.97 * side, 0.5 * side),
    )
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("replan");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    let gpu = common::open_gpu("replan");
    let hyper = GpHyper::default();
    let params = PlanParams::default();
    for n in [512usize, 1024, 2048] {
        let (geo, pts, y, start, goal) = campus(n);
        let spec = *geo.spec();
        let label = format!("{n}x{n}/{}obs", pts.len());
        g.throughput(Throughput::Elements((n * n) as u64));
        // Both paths refit from the answers each iteration, as a replan does.
        let fit = || {
            GpModel::fit(
                &TrainingSet::new(pts.clone(), y.clone()).expect("data"),
                hyper,
            )
            .expect("fit")
        };
        let cpu = || {
            let model = fit();
            let layer = model
                .predict_grid(&spec, PredictMode::default(), None)
                .expect("predict");
            let fused = costmap::fuse_gp(&geo, 1.0, &[(&layer, 1.0)], 0.0).expect("fuse");
            Planner::new(&fused, params)
                .expect("planner")
                .route(start, goal)
                .expect("route")
        };
        let cpu_route = cpu();
        g.bench_function(BenchmarkId::new("cpu", &label), |b| b.iter(cpu));
        let Some(gpu) = &gpu else { continue };
        let d_geo = gpu.upload_costs(&geo).expect("upload");
        let on_gpu = || {
            let model = fit();
            let layer = gpu
                .predict_on_device(&model, &spec, PredictMode::default())
                .expect("predict");
            let fused = gpu
                .fuse_on_device(&d_geo, 1.0, &[(&layer, 1.0)], 0.0)
                .expect("fuse");
            gpu.plan(&fused, params, start, goal).expect("route")
        };
        let gpu_route = on_gpu();
        // Within a level of fusion rounding the two plan the same route.
        let rel = (gpu_route.cost - cpu_route.cost).abs() / cpu_route.cost;
        println!(
            "replan/{label}: route cost cpu {:.3}, gpu {:.3} (relative {rel:.1e})",
            cpu_route.cost, gpu_route.cost
        );
        assert!(
            rel < 1e-3,
            "{label}: the backends' routes differ by {rel:e}"
        );
        g.bench_function(BenchmarkId::new("gpu", &label), |b| b.iter(on_gpu));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
