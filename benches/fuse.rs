//! Criterion group `fuse`: the geometric cost map and two GP layers (μ, σ²) at weights
//! 2:1:1 and risk 0.5 into the u8 cost map, at 1024², 2048² and 4096² cells.
//!
//! * `cpu`: `costmap::gp_value` for each layer and `costmap::fuse`, all in RAM.
//! * `gpu`: `Gpu::fuse_on_device` on layers and a map already on the device (as a chain
//!   leaves them), the cost map left there.
//! * `gpu_upload`: uploading the map and the two layers; `gpu_readback`: reading the
//!   cost map back. Without an adapter the GPU rows are skipped with a message.
//!
//! Run: `cargo bench --bench fuse`.

mod common;

use amg_engine::GridSpec;
use amg_engine::costmap::{self, CostMap, FusionLayer};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::time::Duration;

/// A layer's mean and variance.
type Layer = (Vec<f64>, Vec<f64>);

fn inputs(n: usize) -> (CostMap, Vec<Layer>) {
    let mut s: u64 = 0x5DEE_CE66_D1CE_4E5B ^ n as u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let spec = GridSpec::new(n, n, 0.1, [0.0, 0.0]).expect("grid");
    let geo: Vec<u8> = (0..n * n)
        .map(|_| match next() % 100 {
            0..5 => 254,
            5..7 => 253,
            _ => (next() % 253) as u8,
        })
        .collect();
    let layers = (0..2)
        .map(|_| {
            let m = (0..n * n)
                .map(|_| (next() % 1000) as f64 / 1000.0)
                .collect();
            let v = (0..n * n).map(|_| (next() % 250) as f64 / 1000.0).collect();
            (m, v)
        })
        .collect();
    (CostMap::new(spec, geo).expect("costs"), layers)
}

/// The CPU side: each layer's `clamp(μ + 0.5σ, 0, 1)`, fused at 2:1:1.
fn cpu_fuse(geo: &CostMap, layers: &[Layer]) -> CostMap {
    let values: Vec<Vec<f64>> = layers
        .iter()
        .map(|(m, v)| {
            m.iter()
                .zip(v)
                .map(|(m, v)| costmap::gp_value(*m, *v, 0.5))
                .collect()
        })
        .collect();
    let fl: Vec<FusionLayer> = values
        .iter()
        .map(|v| FusionLayer {
            values: v,
            weight: 1.0,
        })
        .collect();
    costmap::fuse(geo, 2.0, &fl).expect("fuse")
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("fuse");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    let gpu = common::open_gpu("fuse");
    for n in [1024usize, 2048, 4096] {
        let (geo, layers) = inputs(n);
        let label = format!("{n}x{n}");
        g.throughput(Throughput::Elements((n * n) as u64));
        g.bench_function(BenchmarkId::new("cpu", &label), |b| {
            b.iter(|| cpu_fuse(&geo, &layers))
        });
        let Some(gpu) = &gpu else { continue };
        let spec = *geo.spec();
        let upload = || {
            let d_geo = gpu.upload_costs(&geo).expect("upload");
            let d_layers: Vec<_> = layers
                .iter()
                .map(|(m, v)| gpu.upload_layer(&spec, m, v).expect("upload"))
                .collect();
            gpu.finish().expect("finish");
            (d_geo, d_layers)
        };
        let (d_geo, d_layers) = upload();
        let on: Vec<_> = d_layers.iter().map(|l| (l, 1.0)).collect();
        // The two must agree before their times mean anything.
        let dev = gpu
            .read_costs(&gpu.fuse_on_device(&d_geo, 2.0, &on, 0.5).expect("fuse"))
            .expect("read");
        let cpu = cpu_fuse(&geo, &layers);
        let off = cpu
            .data()
            .iter()
            .zip(dev.data())
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            off as f64 <= 1e-3 * (n * n) as f64,
            "{label}: {off} cells differ"
        );
        g.bench_function(BenchmarkId::new("gpu", &label), |b| {
            b.iter(|| {
                let f = gpu.fuse_on_device(&d_geo, 2.0, &on, 0.5).expect("fuse");
                gpu.finish().expect("finish");
                f
            })
        });
        g.bench_function(BenchmarkId::new("gpu_upload", &label), |b| b.iter(upload));
        let fused = gpu.fuse_on_device(&d_geo, 2.0, &on, 0.5).expect("fuse");
        g.bench_function(BenchmarkId::new("gpu_readback", &label), |b| {
            b.iter(|| gpu.read_costs(&fused).expect("read"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
