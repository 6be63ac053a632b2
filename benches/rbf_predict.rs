//! Criterion group `rbf_predict`: the crowd layer's mean and variance at every cell, for
//! the CPU reference (exact, nalgebra) and the engine's CPU path (compact, faer + rayon),
//! at 256², 1024² and 2048² cells of 0.1 m with 100 and 1000 observations spread over the
//! map, and for the GPU (`gpu`: `predict_on_device`, compact, the layer left on the
//! device; `gpu_readback`: reading μ and σ² back), plus 4096² with 1000 observations for
//! the engine's CPU path and the GPU. The fit is done outside the timed loop. Sizes whose
//! iteration would take more than a minute (the GPU: more than 20 s, measured once) are
//! left out, and the bench prints which.
//!
//! Run: `cargo bench --bench rbf_predict` (filters as usual, e.g. `-- engine`).

mod common;

use amg_cpu_ref::rbf_predict as reference;
use amg_engine::GridSpec;
use amg_engine::gp::{GpHyper, GpModel, PredictMode, TrainingSet};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::time::Duration;

/// Metres per cell.
const RES: f64 = 0.1;

/// Deterministic points spread over a `side`-metre square, labels from a crowd disc.
fn observations(n: usize, side: f64) -> (Vec<[f64; 2]>, Vec<f64>) {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15 ^ n as u64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let pts: Vec<[f64; 2]> = (0..n).map(|_| [next() * side, next() * side]).collect();
    let y = pts
        .iter()
        .map(|p| {
            let (dx, dy) = (p[0] - 0.4 * side, p[1] - 0.6 * side);
            f64::from(dx * dx + dy * dy < (0.15 * side).powi(2))
        })
        .collect();
    (pts, y)
}

/// The reference's cost model: it does n²/2 multiply-adds per cell, ~1.5 ns each here.
fn reference_seconds(cells: usize, n: usize) -> f64 {
    cells as f64 * (n * n) as f64 * 0.5 * 1.5e-9
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("rbf_predict");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    let hyper = GpHyper::default();
    let gpu = common::open_gpu("rbf_predict");
    for (side, n) in [
        (256usize, 100usize),
        (256, 1000),
        (1024, 100),
        (1024, 1000),
        (2048, 100),
        (2048, 1000),
        (4096, 1000),
    ] {
        {
            let grid = GridSpec::new(side, side, RES, [0.0, 0.0]).expect("valid grid");
            let (pts, y) = observations(n, side as f64 * RES);
            g.throughput(Throughput::Elements(grid.cells() as u64));
            let label = format!("{side}x{side}/{n}obs");

            let data = TrainingSet::new(pts.clone(), y.clone()).expect("finite data");
            let model = GpModel::fit(&data, hyper).expect("fits");
            g.bench_function(BenchmarkId::new("engine_cpu", &label), |b| {
                b.iter(|| {
                    model
                        .predict_grid(&grid, PredictMode::default(), None)
                        .expect("predicts")
                })
            });
            if let Some(gpu) = &gpu {
                let t = std::time::Instant::now();
                let layer = gpu
                    .predict_on_device(&model, &grid, PredictMode::default())
                    .expect("predicts");
                gpu.finish().expect("finish");
                let once = t.elapsed().as_secs_f64();
                // The two must agree before their times mean anything.
                let dev = gpu.read_layer(&layer).expect("readback");
                let cpu = model
                    .predict_grid(&grid, PredictMode::default(), None)
                    .expect("predicts");
                let worst = dev
                    .mean
                    .iter()
                    .zip(&cpu.mean)
                    .chain(dev.variance.iter().zip(&cpu.variance))
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= 1e-4, // the tests' f32 tolerance (GPU_GP_TOL)
                    "rbf_predict/gpu/{label}: differs by {worst:e}"
                );
                if once > 20.0 {
                    println!("rbf_predict/gpu/{label}: left out, {once:.0} s an iteration");
                } else {
                    g.bench_function(BenchmarkId::new("gpu", &label), |b| {
                        b.iter(|| {
                            let l = gpu
                                .predict_on_device(&model, &grid, PredictMode::default())
                                .expect("predicts");
                            gpu.finish().expect("finish");
                            l
                        })
                    });
                    g.bench_function(BenchmarkId::new("gpu_readback", &label), |b| {
                        b.iter(|| gpu.read_layer(&layer).expect("readback"))
                    });
                }
            }
            if side > 2048 {
                continue;
            }

            if reference_seconds(grid.cells(), n) > 60.0 {
                println!(
                    "rbf_predict/reference/{label}: left out, about {:.0} s an iteration",
                    reference_seconds(grid.cells(), n)
                );
                continue;
            }
            let h = reference::Hyper {
                signal_var: hyper.signal_var,
                length_scale: hyper.length_scale,
                noise_var: hyper.noise_var,
                prior_mean: hyper.prior_mean,
                time: reference::Time::Static,
            };
            let fitted = reference::fit(&pts, &y, &vec![1.0; n], h).expect("fits");
            g.bench_function(BenchmarkId::new("reference", &label), |b| {
                b.iter(|| fitted.predict_grid(side, side, RES, [0.0, 0.0]))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
