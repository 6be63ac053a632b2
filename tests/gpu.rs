//! The GPU kernels against the CPU reference, on whatever adapter wgpu finds (the
//! software adapter lavapipe in CI, `AMG_REQUIRE_GPU=1`): one test body per kernel runs
//! both backends on seeded random inputs at several sizes, most of them not multiples of
//! the 16-cell workgroup tile. Every output buffer is poisoned (NaN) before each run.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_cpu_ref::rbf_predict as reference;
use amg_engine::GridSpec;
use amg_engine::costmap::{self, CostMap, FusionLayer, LETHAL};
use amg_engine::gp::{GpHyper, GpLayer, GpModel, PredictMode, TrainingSet};
use amg_engine::gpu::FieldSolver;
use amg_engine::plan::{Cell, PlanParams, Planner};
use common::{GPU_FIELD_TOL, GPU_GP_TOL, gpu, xorshift};

fn uniform(r: &mut impl FnMut() -> u64) -> f64 {
    (r() % 1_000_000) as f64 / 1_000_000.0
}

/// A seeded training set over a `w×h` grid of `res` metres (some points off the grid).
fn random_model(seed: u64, n: usize, spec: &GridSpec, hyper: GpHyper) -> GpModel {
    let mut r = xorshift(seed);
    let (wm, hm) = (
        spec.width() as f64 * spec.resolution(),
        spec.height() as f64 * spec.resolution(),
    );
    let [ox, oy] = spec.origin();
    let points: Vec<[f64; 2]> = (0..n)
        .map(|_| {
            [
                ox - 2.0 + uniform(&mut r) * (wm + 4.0),
                oy - 2.0 + uniform(&mut r) * (hm + 4.0),
            ]
        })
        .collect();
    let targets: Vec<f64> = (0..n).map(|_| (r() % 2) as f64).collect();
    GpModel::fit(&TrainingSet::new(points, targets).unwrap(), hyper).unwrap()
}

/// Fails unless the device layer's mean and variance are within [`GPU_GP_TOL`] of the
/// reference's; prints and returns the largest differences.
fn check_layer(what: &str, layer: &GpLayer, rm: &[f64], rv: &[f64]) -> (f64, f64) {
    common::assert_all_close(&format!("{what} mean"), &layer.mean, rm, GPU_GP_TOL);
    common::assert_all_close(&format!("{what} variance"), &layer.variance, rv, GPU_GP_TOL);
    let d = (
        common::max_abs_diff(&layer.mean, rm),
        common::max_abs_diff(&layer.variance, rv),
    );
    eprintln!(
        "{what}: |Δμ| {:.2e} |Δσ²| {:.2e}, {:.1} answers a tile",
        d.0, d.1, layer.mean_neighbours
    );
    d
}

#[test]
fn rbf_predict_matches_the_reference() {
    let Some(gpu) = gpu() else { return };
    let cases = [
        // (width, height, resolution, observations, length scale)
        (1, 1, 0.5, 1, 3.0),
        (17, 23, 0.25, 5, 1.0),
        (64, 48, 0.1, 40, 0.7),
        (100, 37, 0.2, 150, 3.0),
        (33, 70, 0.3, 300, 2.0),
        // Dense: 1000 observations, 1.1 per m² (a tile sees all of them, 32 chunks of 32).
        (64, 64, 0.4, 1000, 3.0),
        (48, 80, 0.5, 700, 1.5),
        // Denser: 1.9 per m² (cond(K + σn²I) ~ 1800).
        (64, 64, 0.3, 1000, 3.0),
    ];
    let mut worst = (0.0f64, 0.0f64);
    for (k, &(w, h, res, n, ell)) in cases.iter().enumerate() {
        let spec = GridSpec::new(w, h, res, [-3.5, 12.25]).unwrap();
        let hyper = GpHyper {
            signal_var: 1.0,
            length_scale: ell,
            noise_var: 0.05,
            prior_mean: 0.1,
            ..GpHyper::default()
        };
        let model = random_model(k as u64 + 7, n, &spec, hyper);
        let refh = common::ref_hyper(&hyper);
        let data = model.data();
        let fitted = reference::fit(data.points(), data.targets(), data.weights(), refh).unwrap();
        let (rm, rv) = fitted.predict_grid(w, h, res, spec.origin());
        for mode in [PredictMode::Exact, PredictMode::Compact { tolerance: 1e-6 }] {
            let layer = gpu.predict(&model, &spec, mode).unwrap();
            let what = format!("case {k} ({w}×{h}, {n} obs, {mode:?})");
            let d = check_layer(&what, &layer, &rm, &rv);
            worst = (worst.0.max(d.0), worst.1.max(d.1));
        }
    }
    eprintln!(
        "rbf_predict: worst |Δμ| {:.2e}, |Δσ²| {:.2e} (limit {GPU_GP_TOL:e})",
        worst.0, worst.1
    );
}

/// The space-time kernel on the device: every answer's time weight at T scales its k*.
#[test]
fn rbf_predict_in_space_time_matches_the_reference() {
    use amg_engine::kernel::TimeKernel;
    let Some(gpu) = gpu() else { return };
    let mut worst = (0.0f64, 0.0f64);
    // (time kernel, width, height, resolution, answers, T past the newest answer)
    let cases = [
        (TimeKernel::Gaussian, 40, 31, 0.25, 120, 0.0),
        (TimeKernel::Gaussian, 64, 48, 0.2, 400, 90.0),
        (TimeKernel::Exponential, 37, 50, 0.3, 200, 0.0),
        (TimeKernel::Exponential, 64, 64, 0.4, 700, 300.0),
    ];
    for (k, &(tk, w, h, res, n, past)) in cases.iter().enumerate() {
        let spec = GridSpec::new(w, h, res, [2.0, -7.5]).unwrap();
        let hyper = GpHyper {
            signal_var: 0.5,
            length_scale: 1.5,
            noise_var: 0.05,
            prior_mean: 0.05,
            time_kernel: tk,
            time_scale: 120.0,
        };
        let plain = random_model(k as u64 + 31, n, &spec, GpHyper::default());
        let data = plain.data();
        // Answers every 3 s along the run, so the oldest have time weights far below ε.
        let times: Vec<f64> = (0..n).map(|i| 3.0 * i as f64).collect();
        let timed = TrainingSet::with_times(
            data.points().to_vec(),
            data.targets().to_vec(),
            data.weights().to_vec(),
            times.clone(),
        )
        .unwrap();
        let mut model = GpModel::fit(&timed, hyper).unwrap();
        let at = model.at() + past;
        model.set_at(at).unwrap();
        let fitted = reference::fit_timed(
            data.points(),
            &times,
            data.targets(),
            data.weights(),
            common::ref_hyper(&hyper),
        )
        .unwrap();
        let (rm, rv) = fitted.predict_grid_at(w, h, res, spec.origin(), at);
        for mode in [PredictMode::Exact, PredictMode::default()] {
            let layer = gpu.predict(&model, &spec, mode).unwrap();
            let what = format!("case {k} ({tk}, {w}×{h}, {n} answers, T + {past} s, {mode:?})");
            let d = check_layer(&what, &layer, &rm, &rv);
            worst = (worst.0.max(d.0), worst.1.max(d.1));
        }
    }
    eprintln!(
        "rbf_predict in space-time: worst |Δμ| {:.2e}, |Δσ²| {:.2e} (limit {GPU_GP_TOL:e})",
        worst.0, worst.1
    );
}

#[test]
fn rbf_predict_and_fuse_in_bands_match_one_band() {
    let Some(gpu) = gpu() else { return };
    let spec = GridSpec::new(75, 130, 0.2, [0.0, 0.0]).unwrap();
    let model = random_model(
        3,
        30,
        &spec,
        GpHyper {
            signal_var: 1.0,
            ..GpHyper::default()
        },
    );
    let whole = gpu.predict(&model, &spec, PredictMode::default()).unwrap();
    // A binding limit of 32 rows of (μ, σ²) forces 5 bands.
    let mut small = common::own_gpu().unwrap();
    small.set_binding_limit(75 * 32 * 8);
    let device = small
        .predict_on_device(&model, &spec, PredictMode::default())
        .unwrap();
    assert_eq!(device.bands(), 5);
    let banded = small.read_layer(&device).unwrap();
    common::assert_all_close("banded mean", &banded.mean, &whole.mean, 1e-6);
    common::assert_all_close("banded variance", &banded.variance, &whole.variance, 1e-6);
    let cpu = model
        .predict_grid(&spec, PredictMode::default(), None)
        .unwrap();
    common::assert_all_close("banded vs cpu mean", &banded.mean, &cpu.mean, GPU_GP_TOL);
    common::assert_all_close(
        "banded vs cpu variance",
        &banded.variance,
        &cpu.variance,
        GPU_GP_TOL,
    );
    // The banded layer fused on the device equals the CPU's fusion within a level.
    let mut r = xorshift(9);
    let geo = CostMap::new(spec, random_costs(&mut r, spec.cells(), 10)).unwrap();
    let fused = small
        .fuse_on_device(
            &small.upload_costs(&geo).unwrap(),
            1.0,
            &[(&device, 3.0)],
            1.0,
        )
        .unwrap();
    let dev = small.read_costs(&fused).unwrap();
    let cpu_fused = cpu_fuse(&geo, &cpu, 3.0, 1.0);
    let off = (0..spec.cells())
        .filter(|i| dev.data()[*i] != cpu_fused.data()[*i])
        .count();
    assert!((0..spec.cells()).all(|i| dev.data()[i].abs_diff(cpu_fused.data()[i]) <= 1));
    assert!(
        off as f64 <= 1e-3 * spec.cells() as f64,
        "{off} cells off by one"
    );
}

/// Random costs, some lethal, inscribed and unknown.
fn random_costs(r: &mut impl FnMut() -> u64, cells: usize, blocked_pct: u64) -> Vec<u8> {
    (0..cells)
        .map(|_| match r() % 100 {
            x if x < blocked_pct => [LETHAL, 253, 255][(r() % 3) as usize],
            _ => (r() % 253) as u8,
        })
        .collect()
}

#[test]
fn fuse_matches_the_reference() {
    let Some(gpu) = gpu() else { return };
    let mut off_by_one = 0usize;
    let mut cells_total = 0usize;
    for (k, &(w, h, layers)) in [
        (1usize, 1usize, 1usize),
        (13, 7, 0),
        (50, 31, 1),
        (129, 65, 2),
        (255, 17, 3),
    ]
    .iter()
    .enumerate()
    {
        let mut r = xorshift(100 + k as u64);
        let spec = GridSpec::new(w, h, 0.1, [0.0, 0.0]).unwrap();
        let geo = CostMap::new(spec, random_costs(&mut r, w * h, 15)).unwrap();
        let values: Vec<Vec<f64>> = (0..layers)
            .map(|_| (0..w * h).map(|_| uniform(&mut r) * 1.2 - 0.1).collect())
            .collect();
        for weights in [
            [1.0, 1.0, 1.0, 1.0],
            [9.0, 1.0, 0.5, 2.0],
            [4.0, 4.0, 1.0, 0.0],
        ] {
            let fl: Vec<FusionLayer> = values
                .iter()
                .zip(&weights[1..])
                .map(|(v, w)| FusionLayer {
                    values: v,
                    weight: *w,
                })
                .collect();
            let cpu = costmap::fuse(&geo, weights[0], &fl).unwrap();
            let dev = gpu.fuse(&geo, weights[0], &fl).unwrap();
            for i in 0..w * h {
                let layer_pairs: Vec<(f64, f64)> =
                    fl.iter().map(|l| (l.values[i], l.weight)).collect();
                let oracle = amg_cpu_ref::fuse::fuse_cell(geo.data()[i], weights[0], &layer_pairs);
                assert_eq!(cpu.data()[i], oracle);
                let d = (dev.data()[i] as i32 - oracle as i32).abs();
                assert!(
                    d <= 1,
                    "case {k} cell {i}: device {} vs reference {oracle}",
                    dev.data()[i]
                );
                if d == 1 {
                    assert!(oracle <= 252, "an obstacle cost changed at cell {i}");
                    off_by_one += 1;
                }
            }
            cells_total += w * h;
        }
    }
    let share = off_by_one as f64 / cells_total as f64;
    eprintln!(
        "fuse: {off_by_one} of {cells_total} cells off by one level ({:.4}%)",
        share * 100.0
    );
    assert!(
        share <= 1e-3,
        "{off_by_one} of {cells_total} cells off by one"
    );
}

/// The CPU side of a fusion of `geo` (weight 1) with one GP layer of weight `weight` at `risk`.
fn cpu_fuse(geo: &CostMap, layer: &amg_engine::gp::GpLayer, weight: f64, risk: f64) -> CostMap {
    let values: Vec<f64> = layer
        .mean
        .iter()
        .zip(&layer.variance)
        .map(|(m, v)| costmap::gp_value(*m, *v, risk))
        .collect();
    costmap::fuse(
        geo,
        1.0,
        &[FusionLayer {
            values: &values,
            weight,
        }],
    )
    .unwrap()
}

fn field_case(
    gpu: &amg_engine::gpu::Gpu,
    what: &str,
    map: &CostMap,
    params: PlanParams,
    start: Cell,
    goals: &[Cell],
) -> u32 {
    let w = map.spec().width();
    let (dj, _) = common::Reference::new(map, &params)
        .grid()
        .dijkstra(start.0 * w + start.1);
    let costs = gpu.upload_costs(map).unwrap();
    let mut passes = 0;
    for solver in [FieldSolver::Sweeps, FieldSolver::Ordered] {
        let what = format!("{what}, {solver:?}");
        let field = gpu.field_with(&costs, params, start, solver).unwrap();
        check_field(gpu, &what, map, &costs, &field, &dj, params, start, goals);
        passes = field.passes;
    }
    passes
}

#[allow(clippy::too_many_arguments)]
fn check_field(
    gpu: &amg_engine::gpu::Gpu,
    what: &str,
    map: &CostMap,
    costs: &amg_engine::gpu::fuse::DeviceCosts,
    field: &amg_engine::gpu::path_field::DeviceField,
    dj: &[f64],
    params: PlanParams,
    start: Cell,
    goals: &[Cell],
) {
    let (w, h) = (map.spec().width(), map.spec().height());
    let dev = gpu.read_field(field).unwrap();
    // The CPU planner's integer costs: the device's field equals its Dijkstra to the unit.
    let planner = Planner::new(map, params).unwrap();
    let cpu = planner.field(start).unwrap().cost;
    for i in 0..w * h {
        let (a, b) = (dev[i], dj[i]);
        let ok = (a.is_infinite() && b.is_infinite())
            || (a - b).abs() <= GPU_FIELD_TOL * b.abs().max(1e-30);
        assert!(ok, "{what}: cell {i} device {a} vs Dijkstra {b}");
        assert_eq!(
            a.to_bits(),
            cpu[i].to_bits(),
            "{what}: cell {i} device vs CPU field"
        );
    }
    for &goal in goals {
        let gi = goal.0 * w + goal.1;
        // The descent from each goal down the start's field (steps cost the same both ways).
        match gpu.route_on_device(costs, field, params, goal) {
            Ok(route) => {
                assert_eq!(route.cells.first(), Some(&goal));
                assert_eq!(route.cells.last(), Some(&start));
                common::check_route(&route.cells, map.data(), w, &params, what);
                // The canonical route of a search from scratch, the CPU's cell for cell.
                let ours = planner.route_from_goal(goal, start).unwrap();
                assert_eq!(
                    (&route.cells, route.units),
                    (&ours.cells, ours.units),
                    "{what}: device vs CPU route to {goal:?}"
                );
                let summed = common::route_units(
                    &route.cells,
                    map.data(),
                    w,
                    &params,
                    map.spec().resolution(),
                );
                assert_eq!(summed, route.units, "{what}: the route's steps vs its cost");
                let rel = (route.cost - dj[gi]).abs() / dj[gi].max(1e-30);
                assert!(
                    rel <= GPU_FIELD_TOL,
                    "{what}: route to {goal:?} costs {} vs optimum {}",
                    route.cost,
                    dj[gi]
                );
            }
            Err(e) => assert!(
                dj[gi].is_infinite(),
                "{what}: no route to {goal:?} ({e}) but Dijkstra reaches it"
            ),
        }
    }
}

#[test]
fn path_field_and_path_route_match_dijkstra() {
    let Some(gpu) = gpu() else { return };
    for (k, &(w, h, blocked)) in [
        (1usize, 1usize, 0u64),
        (5, 3, 10),
        (17, 33, 20),
        (100, 61, 30),
        (130, 129, 10),
        (64, 64, 0),
    ]
    .iter()
    .enumerate()
    {
        let mut r = xorshift(500 + k as u64);
        let spec = GridSpec::new(w, h, 0.05 + uniform(&mut r), [0.0, 0.0]).unwrap();
        let map = CostMap::new(spec, random_costs(&mut r, w * h, blocked)).unwrap();
        let free: Vec<usize> = (0..w * h).filter(|i| map.data()[*i] <= 252).collect();
        if free.is_empty() {
            continue;
        }
        let start = free[(r() % free.len() as u64) as usize];
        let goals: Vec<Cell> = (0..6)
            .map(|_| free[(r() % free.len() as u64) as usize])
            .map(|i| (i / w, i % w))
            .collect();
        for corner_cutting in [false, true] {
            for allow_unknown in [false, true] {
                let params = PlanParams {
                    corner_cutting,
                    allow_unknown,
                    ..PlanParams::default()
                };
                let what = format!(
                    "case {k} ({w}×{h}, cutting {corner_cutting}, unknown {allow_unknown})"
                );
                let passes = field_case(gpu, &what, &map, params, (start / w, start % w), &goals);
                eprintln!("{what}: {passes} passes");
            }
        }
    }
}

/// A serpentine maze: walls across the grid with one gap, alternating sides, so the
/// shortest path winds through every corridor (the tile worklist's worst case).
fn serpentine(w: usize, h: usize, period: usize) -> CostMap {
    let mut costs = vec![0u8; w * h];
    for (k, r) in (period - 1..h).step_by(period).enumerate() {
        for c in 0..w {
            let gap = if k % 2 == 0 { c == w - 1 } else { c == 0 };
            if !gap {
                costs[r * w + c] = LETHAL;
            }
        }
    }
    CostMap::new(GridSpec::new(w, h, 1.0, [0.0, 0.0]).unwrap(), costs).unwrap()
}

const UNIT_STEPS: PlanParams = PlanParams {
    neutral: 1.0,
    factor: 0.0,
    corner_cutting: false,
    allow_unknown: false,
};

#[test]
fn path_field_on_a_maze_matches_dijkstra() {
    let Some(gpu) = gpu() else { return };
    let (w, h) = (97, 90);
    let map = serpentine(w, h, 4);
    let params = UNIT_STEPS;
    let passes = field_case(
        gpu,
        "maze",
        &map,
        params,
        (0, 0),
        &[(h - 1, w - 1), (h - 1, 0), (40, 50)],
    );
    eprintln!("maze {w}×{h}: {passes} passes");
    // The planner agrees with its own CPU field too.
    let planner = Planner::new(&map, params).unwrap();
    let route = planner.route((0, 0), (h - 1, w - 1)).unwrap();
    assert!(route.cost > 22.0 * w as f64);
}

/// A route of ~80,000 cells: longer than one invocation of the software adapter may walk
/// in a dispatch (its loop limiter), so the descent must go on over dispatches.
#[test]
fn path_route_descends_a_long_route_whole() {
    let Some(gpu) = gpu() else { return };
    let (w, h) = (400, 401);
    let map = serpentine(w, h, 2);
    // 201 corridors; the last is entered from column 0.
    let goal = (h - 1, w - 1);
    let costs = gpu.upload_costs(&map).unwrap();
    let field = gpu.field_on_device(&costs, UNIT_STEPS, goal).unwrap();
    let route = gpu
        .route_on_device(&costs, &field, UNIT_STEPS, (0, 0))
        .unwrap();
    assert_eq!(route.cells.first(), Some(&(0, 0)));
    assert_eq!(route.cells.last(), Some(&goal));
    common::check_route(&route.cells, map.data(), w, &UNIT_STEPS, "serpentine");
    let planner = Planner::new(&map, UNIT_STEPS).unwrap();
    let cpu = planner.route((0, 0), goal).unwrap();
    assert!(cpu.cells.len() > 80_000, "{} cells", cpu.cells.len());
    assert!(
        (route.cost - cpu.cost).abs() <= GPU_FIELD_TOL * cpu.cost,
        "device route {} vs CPU {}",
        route.cost,
        cpu.cost
    );
}

/// A field larger than one binding is split into bands (here forced with a 4 KiB binding
/// limit: 512 cells a band, routes of more than 511 cells walked over several dispatches),
/// with the same values and routes; a field past three bands is refused with a message.
#[test]
fn path_field_larger_than_a_binding_is_banded() {
    let Some(mut gpu) = common::own_gpu() else {
        return;
    };
    gpu.set_binding_limit(4096);
    let mut r = xorshift(77);
    for (w, h, blocked) in [(31usize, 20usize, 20u64), (40, 35, 10), (64, 24, 0)] {
        let spec = GridSpec::new(w, h, 0.5, [0.0, 0.0]).unwrap();
        let map = CostMap::new(spec, random_costs(&mut r, w * h, blocked)).unwrap();
        let free: Vec<usize> = (0..w * h).filter(|i| map.data()[*i] <= 252).collect();
        let pick = |r: &mut dyn FnMut() -> u64| {
            let i = free[(r() % free.len() as u64) as usize];
            (i / w, i % w)
        };
        let start = pick(&mut r);
        let goals: Vec<Cell> = (0..4).map(|_| pick(&mut r)).collect();
        let params = PlanParams {
            corner_cutting: true,
            ..PlanParams::default()
        };
        field_case(
            &gpu,
            &format!("banded {w}×{h}"),
            &map,
            params,
            start,
            &goals,
        );
    }
    let map = serpentine(40, 38, 2);
    field_case(
        &gpu,
        "banded serpentine",
        &map,
        UNIT_STEPS,
        (0, 0),
        &[(37, 39), (20, 5)],
    );
    let big = CostMap::new(
        GridSpec::new(50, 40, 1.0, [0.0, 0.0]).unwrap(),
        vec![0; 2000],
    )
    .unwrap();
    let costs = gpu.upload_costs(&big).unwrap();
    let err = gpu.field_on_device(&costs, UNIT_STEPS, (0, 0)).unwrap_err();
    assert!(err.to_string().contains("bands"), "{err}");
}

/// A replan reuses the buffers of the last plan (the pool neither grows nor drains), and
/// the stale contents of reused buffers do not leak into the result.
#[test]
fn a_replan_reuses_pooled_buffers() {
    // A device of its own: the shared one's pool moves with the tests running beside.
    let Some(gpu) = common::own_gpu() else {
        return;
    };
    let gpu = &gpu;
    // The serpentine, and the same with a wall opened: replans alternate between them, so
    // that each repairs the kept field.
    let map = serpentine(70, 45, 4);
    let mut opened = map.data().to_vec();
    for r in 0..45 {
        if opened[r * 70 + 30] == LETHAL {
            opened[r * 70 + 30] = 0;
        }
    }
    let opened = CostMap::new(*map.spec(), opened).unwrap();
    let plan = |m: &CostMap| {
        let costs = gpu.upload_costs(m).unwrap();
        gpu.plan(&costs, UNIT_STEPS, (0, 0), (44, 69)).unwrap()
    };
    let first = plan(&map);
    let open = plan(&opened);
    assert!(open.work.changed.unwrap() > 0, "{:?}", open.work);
    assert!(open.cost < first.cost);
    let pooled = gpu.pooled_bytes();
    assert!(pooled > 0, "nothing pooled after a plan");
    for _ in 0..3 {
        let again = plan(&map);
        assert_eq!(again.cells, first.cells);
        assert_eq!(again.cost, first.cost);
        let again = plan(&opened);
        assert_eq!(again.cells, open.cells);
        assert_eq!(again.cost, open.cost);
    }
    assert_eq!(
        gpu.pooled_bytes(),
        pooled,
        "the pool changed across replans"
    );
}

/// predict → fuse → field → route on the device, nothing read back but the route; the
/// same stages on the CPU give the same cost map (within one level) and route cost.
#[test]
fn the_stages_chain_on_the_device() {
    let Some(gpu) = gpu() else { return };
    let mut r = xorshift(77);
    let spec = GridSpec::new(150, 97, 0.2, [1.0, -2.0]).unwrap();
    let geo = CostMap::new(spec, random_costs(&mut r, spec.cells(), 8)).unwrap();
    let hyper = GpHyper {
        signal_var: 1.0,
        ..GpHyper::default()
    };
    let model = random_model(78, 60, &spec, hyper);
    let params = PlanParams::default();
    let free: Vec<usize> = (0..spec.cells())
        .filter(|i| geo.data()[*i] <= 252)
        .collect();
    let (start, goal) = (free[3], free[free.len() - 5]);
    let (start, goal) = ((start / 150, start % 150), (goal / 150, goal % 150));

    let layer = gpu
        .predict_on_device(&model, &spec, PredictMode::default())
        .unwrap();
    let g = gpu.upload_costs(&geo).unwrap();
    let fused = gpu.fuse_on_device(&g, 1.0, &[(&layer, 2.0)], 0.5).unwrap();
    let route = gpu.plan(&fused, params, start, goal).unwrap();

    let cpu_layer = model
        .predict_grid(&spec, PredictMode::default(), None)
        .unwrap();
    let cpu_fused = cpu_fuse(&geo, &cpu_layer, 2.0, 0.5);
    // Read back here only to check; the chain above needed none of it.
    let dev_fused = gpu.read_costs(&fused).unwrap();
    let off = (0..spec.cells())
        .filter(|i| cpu_fused.data()[*i] != dev_fused.data()[*i])
        .count();
    assert!(
        (0..spec.cells()).all(|i| cpu_fused.data()[i].abs_diff(dev_fused.data()[i]) <= 1),
        "a fused cost differs by more than one level"
    );
    assert!(
        off as f64 <= 1e-3 * spec.cells() as f64,
        "{off} cells off by one"
    );
    common::check_route(&route.cells, dev_fused.data(), 150, &params, "chain");
    let reference = common::Reference::new(&dev_fused, &params);
    let grid = reference.grid();
    let optimum = grid.cost_to(start.0 * 150 + start.1, goal.0 * 150 + goal.1);
    assert!(
        (route.cost - optimum).abs() <= GPU_FIELD_TOL * optimum,
        "chain route {} vs optimum {optimum}",
        route.cost
    );
    let cpu_route = Planner::new(&cpu_fused, params)
        .unwrap()
        .route(start, goal)
        .unwrap();
    eprintln!(
        "chain: {off} fused cells off by one; route {} (device) vs {} (CPU stages)",
        route.cost, cpu_route.cost
    );
    if off == 0 {
        assert!((route.cost - cpu_route.cost).abs() <= GPU_FIELD_TOL * cpu_route.cost);
    }
}

/// The kept field is repaired when the cost map changes under plans to the same goal:
/// random windows raised, lowered, made lethal and given back, the start moving and now and
/// then a new goal. After each plan the kept field equals a field made from scratch on the
/// same map bit for bit, the route is that field's, cell for cell and cost, and its cost is
/// Dijkstra's on the CPU within the GPU tolerance.
#[test]
fn a_replan_repairs_the_kept_field() {
    // A device of its own, so that no test beside takes its kept field between plans.
    let Some(gpu) = common::own_gpu() else {
        return;
    };
    for (seed, (w, h)) in [(901u64, (90usize, 70usize)), (902, (37, 120))] {
        let mut r = xorshift(seed);
        let spec = GridSpec::new(w, h, 0.1, [0.0, 0.0]).unwrap();
        let original = random_costs(&mut r, w * h, 12);
        let mut costs = original.clone();
        let params = PlanParams::default();
        let free = |costs: &[u8], r: &mut dyn FnMut() -> u64| loop {
            let i = (r() % (w * h) as u64) as usize;
            if costs[i] <= 252 {
                break (i / w, i % w);
            }
        };
        let mut goal = free(&original, &mut r);
        let mut start = free(&original, &mut r);
        let (mut repairs, mut changed_total) = (0, 0);
        for step in 0..24 {
            let (r0, c0) = ((r() % h as u64) as usize, (r() % w as u64) as usize);
            let (r1, c1) = (
                (r0 + 1 + (r() % 10) as usize).min(h),
                (c0 + 1 + (r() % 10) as usize).min(w),
            );
            let mode = r() % 4;
            for rr in r0..r1 {
                for cc in c0..c1 {
                    let i = rr * w + cc;
                    // The endpoints stay passable (their costs may move).
                    if mode >= 2 && ((rr, cc) == start || (rr, cc) == goal) {
                        continue;
                    }
                    costs[i] = match mode {
                        0 => (costs[i] as u64 + 1 + r() % 120).min(252) as u8,
                        1 if costs[i] <= 252 => {
                            (costs[i] as u64).saturating_sub(1 + r() % 120) as u8
                        }
                        2 => LETHAL,
                        _ => original[i],
                    };
                }
            }
            if step % 3 == 1 {
                start = free(&costs, &mut r);
            }
            if step % 8 == 7 {
                goal = free(&costs, &mut r);
            }
            let map = CostMap::new(spec, costs.clone()).unwrap();
            let dev = gpu.upload_costs(&map).unwrap();
            let what =
                format!("seed {seed} step {step} (mode {mode}, window {r0}..{r1} × {c0}..{c1})");
            let kept = gpu.plan(&dev, params, start, goal);
            let fresh_field = gpu.field_on_device(&dev, params, goal).unwrap();
            let fresh_values = gpu.read_field(&fresh_field).unwrap();
            let kept_values = gpu.read_kept_field().unwrap().unwrap();
            let off = (0..w * h)
                .filter(|&i| kept_values[i].to_bits() != fresh_values[i].to_bits())
                .count();
            assert_eq!(
                off, 0,
                "{what}: {off} cells of the kept field differ from a new field"
            );
            let cpu = Planner::new(&map, params).unwrap();
            let dj = cpu.field(goal).unwrap().cost;
            let best = dj[start.0 * w + start.1];
            match (kept, gpu.route_on_device(&dev, &fresh_field, params, start)) {
                (Ok(a), Ok(b)) => {
                    assert_eq!((&a.cells, a.cost), (&b.cells, b.cost), "{what}");
                    // The device's route is always the canonical one: the CPU's from scratch.
                    let ours = cpu.route_from_goal(start, goal).unwrap();
                    assert_eq!((&a.cells, a.units), (&ours.cells, ours.units), "{what}");
                    assert!(
                        (a.cost - best).abs() <= GPU_FIELD_TOL * best,
                        "{what}: {} vs Dijkstra {best}",
                        a.cost
                    );
                    if let Some(n) = a.work.changed {
                        repairs += 1;
                        changed_total += n;
                    }
                }
                (Err(_), Err(_)) => {
                    assert!(best.is_infinite(), "{what}: no route, Dijkstra {best}")
                }
                (a, b) => panic!("{what}: kept {a:?} vs fresh {b:?}"),
            }
        }
        println!(
            "{w}×{h}: {repairs} of 24 plans repaired the kept field, {changed_total} cells changed in all"
        );
        assert!(repairs >= 15, "{repairs} repairs");
    }
}

/// The device fusion's per-tile margins (`Backend::fuse_margins`: each 32×32 tile's least
/// distance of a fused value from a rounding edge, less the f32 slack) against the CPU
/// fusion's: never more room than the CPU's exact margin (+ f32 rounding of the value,
/// 1e-4 cost units), never less than it by more than the slack (1e-3) + that rounding;
/// after a re-fusion in place of some rows (a new layer there) the same, tile by tile.
/// On a grid whose sides are not multiples of 32, at κ = 0 and κ = 1.
#[test]
fn fusion_margins_match_the_cpu() {
    use amg_engine::backend::{Backend, CpuBackend, FuseInputs};
    let Some(gpu) = gpu() else { return };
    let spec = GridSpec::new(150, 70, 0.5, [0.0, 0.0]).unwrap();
    let mut r = xorshift(7);
    let geo_map = CostMap::new(spec, random_costs(&mut r, spec.cells(), 10)).unwrap();
    let first = random_model(11, 40, &spec, GpHyper::default());
    let second = random_model(12, 40, &spec, GpHyper::default());
    let mode = PredictMode::Compact { tolerance: 1e-6 };
    let (tw, th) = (150usize.div_ceil(32), 70usize.div_ceil(32));
    for risk in [0.0, 1.0] {
        let mut margins: Vec<Vec<Vec<f64>>> = Vec::new();
        for backend in [&CpuBackend as &dyn Backend, gpu as &dyn Backend] {
            let geo = backend.upload_costs(&geo_map).unwrap();
            let a = backend.predict(&first, &spec, mode, None).unwrap();
            let b = backend.predict(&second, &spec, mode, None).unwrap();
            let mut fused = backend.fuse(&geo, 1.0, &[(&a, 2.0)], risk).unwrap();
            let whole = backend.fuse_margins(&fused).expect("margins").to_vec();
            // Rows 40..50 (tile row 1) again, from the second layer, the whole width.
            let inputs = FuseInputs {
                geometric: &geo,
                geometric_weight: 1.0,
                layers: &[(&b, 2.0)],
                risk,
            };
            assert!(
                backend
                    .refuse_windows(&mut fused, inputs, &[[40, 50, 0, 150]])
                    .unwrap()
            );
            let again = backend.fuse_margins(&fused).expect("margins").to_vec();
            margins.push(vec![whole, again]);
        }
        for (step, (cpu, dev)) in margins[0].iter().zip(&margins[1]).enumerate() {
            assert_eq!((cpu.len(), dev.len()), (tw * th, tw * th));
            for t in 0..tw * th {
                let (c, d) = (cpu[t], dev[t]);
                if c.is_infinite() {
                    assert!(d.is_infinite(), "κ {risk} step {step} tile {t}: {d} vs ∞");
                    continue;
                }
                assert!(
                    d <= c + 1e-4 && d >= c - 1e-3 - 1e-4,
                    "κ {risk} step {step} tile {t}: device {d} vs CPU {c}"
                );
            }
        }
        // The re-fusion moved the margins of tile row 1 (and only there).
        let moved: Vec<usize> = (0..tw * th)
            .filter(|&t| margins[0][0][t] != margins[0][1][t])
            .collect();
        assert!(
            !moved.is_empty() && moved.iter().all(|t| t / tw == 1),
            "{moved:?}"
        );
    }
}
