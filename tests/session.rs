//! The live session against a from-scratch batch computation at the same time: answers
//! arriving one by one along loops with plans between them, under each time kernel, with
//! answers retiring by age, on the CPU (to 1e-9 in the exact mode, within the stated
//! bound in the compact mode) and on the GPU (the GPU tolerances).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::GridSpec;
use amg_engine::backend::{Backend, CpuBackend};
use amg_engine::costmap::{self, CostMap, Inflation};
use amg_engine::formats::OccupancyGrid;
use amg_engine::gp::{GpHyper, GpModel, PredictMode, TrainingSet};
use amg_engine::kernel::TimeKernel;
use amg_engine::observation::Observation;
use amg_engine::plan::{PlanParams, Planner};
use amg_engine::session::{LayerSpec, Session, SessionParams};
use common::{GPU_FIELD_TOL, GPU_GP_TOL, max_abs_diff};

/// The session's agreement with a batch computation in the exact mode: rounding only.
const EXACT_TOL: f64 = 1e-9;

/// `n` answers every 3 s (and ~3 m) along loops around the centre of a `side`-metre
/// square, crowd/free by a seeded draw that favours one corner.
fn answers(n: usize, side: f64, seed: u64) -> Vec<Observation> {
    let mut r = common::xorshift(seed);
    (0..n)
        .map(|i| {
            let loop_len = 24;
            let a = std::f64::consts::TAU * (i % loop_len) as f64 / loop_len as f64;
            let radius = side * (0.18 + 0.06 * ((i / loop_len) % 4) as f64);
            let (x, y) = (side / 2.0 + radius * a.cos(), side / 2.0 + radius * a.sin());
            let p = if x > side / 2.0 && y > side / 2.0 {
                0.7
            } else {
                0.15
            };
            let crowd = (r() % 1000) as f64 / 1000.0 < p;
            let mut o = Observation::new(x, y, if crowd { 1.0 } else { 0.0 });
            o.t = Some(3.0 * i as f64);
            o
        })
        .collect()
}

fn yard(cells: usize, res: f64) -> OccupancyGrid {
    let spec = GridSpec::new(cells, cells, res, [0.0, 0.0]).unwrap();
    let side = cells as f64 * res;
    // One block in the middle, for the routes to go round.
    OccupancyGrid::from_blocks(
        spec,
        0.0,
        &[[0.45 * side, 0.55 * side, 0.3 * side, 0.7 * side]],
    )
}

/// The batch computation at `at`: fit the window's answers from scratch, predict, fuse.
fn batch(
    occ: &OccupancyGrid,
    hyper: GpHyper,
    mode: PredictMode,
    obs: &[Observation],
    at: f64,
) -> (Vec<f64>, Vec<f64>, CostMap, usize) {
    batch_at_risk(occ, hyper, mode, obs, at, 0.0)
}

/// [`batch`] with the layer fused as `clamp(μ + κσ, 0, 1)`.
fn batch_at_risk(
    occ: &OccupancyGrid,
    hyper: GpHyper,
    mode: PredictMode,
    obs: &[Observation],
    at: f64,
    risk: f64,
) -> (Vec<f64>, Vec<f64>, CostMap, usize) {
    let all = TrainingSet::from_observations(obs).unwrap();
    let (window, _) = all.window(&hyper, at).unwrap();
    let mut model = GpModel::fit(&window, hyper).unwrap();
    model.set_at(at).unwrap();
    let layer = model.predict_grid(occ.spec(), mode, None).unwrap();
    let geo = CostMap::geometric(occ, &Inflation::default()).unwrap();
    let fused = costmap::fuse_gp(&geo, 1.0, &[(&layer, 1.0)], risk).unwrap();
    (layer.mean, layer.variance, fused, window.len())
}

/// Answers one by one into a session, planning every `plan_every` answers from the newest
/// answer's position to a fixed goal; returns the session.
fn drive(
    occ: &OccupancyGrid,
    backend: Box<dyn Backend>,
    spec: LayerSpec,
    obs: &[Observation],
    plan_every: usize,
) -> Session {
    let mut s = Session::new(occ, SessionParams::default(), backend).unwrap();
    let layer = s.add_gp_layer(spec);
    let side = occ.spec().width() as f64 * occ.spec().resolution();
    let goal = [0.95 * side, 0.5 * side];
    for (i, o) in obs.iter().enumerate() {
        s.observe(layer, vec![o.clone()]).unwrap();
        if i % plan_every == plan_every - 1 {
            match s.plan([o.x, o.y], goal) {
                Ok(r) => assert!(r.cost > 0.0),
                // An answer on the block's inflated edge: its cell cannot be a start.
                Err(amg_engine::Error::Plan(_)) => {}
                Err(e) => panic!("{e}"),
            }
        }
    }
    s
}

/// Fails unless the session's cost map equals the batch's except in cells whose batch
/// value, before rounding, lies within what `bound` on μ allows of a rounding edge
/// (weights 1:1: a level is 2/252 of μ), and unless its route costs what the optimum on
/// its own cost map does.
fn check_costs(s: &mut Session, batch: &CostMap, batch_mean: &[f64], bound: f64, what: &str) {
    let live = s.cost_map().unwrap();
    let geo = s.geometric().clone();
    let mut off = 0;
    for (i, (a, b)) in live.data().iter().zip(batch.data()).enumerate() {
        if a != b {
            off += 1;
            let g = geo.data()[i];
            assert!(
                g <= costmap::MAX_NON_OBSTACLE,
                "{what}: obstacle cell {i} differs"
            );
            let v = (g as f64 + 252.0 * batch_mean[i].clamp(0.0, 1.0)) / 2.0;
            let edge = (v - v.floor() - 0.5).abs();
            assert!(
                edge <= 126.0 * bound + 1e-12,
                "{what}: cell {i}: {a} vs {b}, batch value {v} is {edge:e} from a rounding edge"
            );
        }
    }
    println!(
        "{what}: {off} of {} cells differ, each within the bound of a rounding edge",
        live.data().len()
    );
    let side = live.spec().width() as f64 * live.spec().resolution();
    let (start, goal) = ([0.05 * side, 0.5 * side], [0.95 * side, 0.5 * side]);
    let route = s.plan(start, goal).unwrap();
    let planner = Planner::new(&live, PlanParams::default()).unwrap();
    let sc = live.spec().world_to_cell(start[0], start[1]).unwrap();
    let gc = live.spec().world_to_cell(goal[0], goal[1]).unwrap();
    let field = planner.field(sc).unwrap();
    let optimum = field.cost[live.spec().index(gc.0, gc.1)];
    assert!(
        (route.cost - optimum).abs() <= 1e-9 * optimum,
        "{what}: route {} vs optimum {optimum}",
        route.cost
    );
}

/// 1000 answers one by one, plans between them, exact mode, static kernel (the paper's):
/// the layer equals the batch's to 1e-9 and the cost map is identical.
#[test]
fn incremental_equals_batch_exact_static_1000_answers() {
    let occ = yard(48, 0.5);
    let obs = answers(1000, 24.0, 3);
    let hyper = GpHyper::default();
    let spec = LayerSpec {
        mode: PredictMode::Exact,
        ..LayerSpec::new("crowd", hyper)
    };
    let mut s = drive(&occ, Box::new(CpuBackend), spec, &obs, 25);
    let layer = s.layer(0).unwrap();
    let (bm, bv, bc, used) = batch(&occ, hyper, PredictMode::Exact, &obs, s.at());
    let (dm, dv) = (
        max_abs_diff(&layer.mean, &bm),
        max_abs_diff(&layer.variance, &bv),
    );
    println!("static, exact, 1000 answers: |Δμ| {dm:.2e}, |Δσ²| {dv:.2e}");
    assert!(
        dm <= EXACT_TOL && dv <= EXACT_TOL,
        "|Δμ| {dm:e} |Δσ²| {dv:e}"
    );
    assert_eq!(s.update(None).unwrap().layers[0].used, used);
    check_costs(&mut s, &bc, &bm, EXACT_TOL, "static exact");
}

/// The compact mode at τ = 1e-6 with updates in dirty windows: within the stated bound
/// (2τ of the exact posterior, 3τ of a batch at τ) after 1000 answers, and the windows are
/// smaller than the grid.
#[test]
fn incremental_within_the_bound_compact_1000_answers() {
    // A 102 m square: a window (the kernel's reach at τ, ~20 m each way at ℓ = 3 m) is a
    // part of it.
    let occ = yard(256, 0.4);
    let obs = answers(1000, 102.4, 5);
    let hyper = GpHyper::default();
    let tau = 1e-6;
    let spec = LayerSpec {
        mode: PredictMode::Compact { tolerance: tau },
        ..LayerSpec::new("crowd", hyper)
    };
    let mut s = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).unwrap();
    let layer = s.add_gp_layer(spec);
    let mut windows = Vec::new();
    for o in &obs {
        s.observe(layer, vec![o.clone()]).unwrap();
        let r = s.update(None).unwrap();
        if let Some([r0, r1, c0, c1]) = r.dirty {
            windows.push((r1 - r0) * (c1 - c0));
        }
    }
    let cells = occ.spec().cells();
    let small = windows.iter().filter(|w| **w < cells).count();
    let mean_window = windows.iter().sum::<usize>() as f64 / windows.len() as f64;
    println!(
        "compact: {} updates, {small} in a window smaller than the grid, mean window {mean_window:.0} of {cells} cells",
        windows.len()
    );
    assert!(small > 900, "{small} windows smaller than the grid");
    let live = s.layer(0).unwrap();
    let (em, ev, _, _) = batch(&occ, hyper, PredictMode::Exact, &obs, s.at());
    let (bm, bv, bc, _) = batch(
        &occ,
        hyper,
        PredictMode::Compact { tolerance: tau },
        &obs,
        s.at(),
    );
    let sd = |v: &[f64]| v.iter().map(|x| x.max(0.0).sqrt()).collect::<Vec<_>>();
    let (dm, ds) = (
        max_abs_diff(&live.mean, &em),
        max_abs_diff(&sd(&live.variance), &sd(&ev)),
    );
    let (bdm, bds) = (
        max_abs_diff(&live.mean, &bm),
        max_abs_diff(&sd(&live.variance), &sd(&bv)),
    );
    println!(
        "compact: vs exact |Δμ| {dm:.2e} |Δσ| {ds:.2e}; vs batch |Δμ| {bdm:.2e} |Δσ| {bds:.2e}"
    );
    assert!(
        dm <= 2.0 * tau && ds <= 2.0 * tau,
        "vs exact: {dm:e} {ds:e}"
    );
    assert!(
        bdm <= 3.0 * tau && bds <= 3.0 * tau,
        "vs batch: {bdm:e} {bds:e}"
    );
    check_costs(&mut s, &bc, &bm, 3.0 * tau, "compact");
}

/// How far a chunk fitted as a batch may be from a batch fit of the same answers: the same
/// fit and prediction, so rounding of the sums' order at most.
const CHUNK_BATCH_TOL: f64 = 1e-12;

/// A chunk of answers into a session's local layer (issue 38, item 5): one at least
/// `gp::CHUNK_REFIT_MIN` strong and a `CHUNK_REFIT_SHARE`-th of the model enters as a
/// block where the cost map reads the mean alone (risk 0: one local solve, the mean
/// brought up where it moved; the cost map then as the batch's within the bound, and the
/// layer, once read, the batch fit's), and as a batch fit where it reads the variance too
/// (the layer then the batch's exactly); a small chunk grows the model answer by answer.
#[test]
fn a_large_chunk_enters_a_local_layer_as_a_block_or_a_batch_fit_and_a_small_one_grows_it() {
    use amg_engine::gp::{CHUNK_REFIT_MIN, FitMethod, chunk_is_batch};
    let occ = yard(256, 0.4);
    let obs = answers(1201 + CHUNK_REFIT_MIN + 20, 102.4, 11);
    let tau = 1e-6;
    let hyper = GpHyper::default();
    let mode = PredictMode::Compact { tolerance: tau };
    let spec = LayerSpec {
        mode,
        method: FitMethod::Local,
        ..LayerSpec::new("crowd", hyper)
    };
    let params = |risk: f64| SessionParams {
        risk,
        ..SessionParams::default()
    };
    let fresh = |n: usize, risk: f64| {
        let mut b = Session::new(&occ, params(risk), Box::new(CpuBackend)).unwrap();
        let l = b.add_gp_layer(spec.clone());
        b.observe(l, obs[..n].to_vec()).unwrap();
        b.update(None).unwrap();
        b.layer(l).unwrap()
    };
    let (big, all) = (1201 + CHUNK_REFIT_MIN, 1201 + CHUNK_REFIT_MIN + 20);
    assert!(chunk_is_batch(CHUNK_REFIT_MIN, big));
    assert!(!chunk_is_batch(20, all));
    for risk in [0.0, 0.5] {
        let mut s = Session::new(&occ, params(risk), Box::new(CpuBackend)).unwrap();
        let layer = s.add_gp_layer(spec.clone());
        s.observe(layer, obs[..1200].to_vec()).unwrap();
        s.update(None).unwrap();
        // One answer grows the model in place, so that the chunk meets a grown model.
        s.observe(layer, obs[1200..1201].to_vec()).unwrap();
        s.update(None).unwrap();
        // A grown model reports its last local solve; a batch fit has none.
        let grown = |s: &Session| s.model(layer).unwrap().last_local_solve().is_some();
        assert!(grown(&s));
        s.observe(layer, obs[1201..big].to_vec()).unwrap();
        let r = s.update(None).unwrap().layers[0].clone();
        assert_eq!(r.method, FitMethod::Local);
        if risk == 0.0 {
            assert!(grown(&s), "risk 0: the chunk is a block of the grown model");
            let (bm, _, bc, _) = batch(&occ, hyper, mode, &obs[..big], s.at());
            check_costs(&mut s, &bc, &bm, 3.0 * tau, "a block of 512");
        } else {
            assert!(!grown(&s), "risk {risk}: the chunk is a batch fit");
            assert_eq!(r.predicted_cells, occ.spec().cells() as u64);
            let (live, b) = (s.layer(layer).unwrap(), fresh(big, risk));
            let dm = max_abs_diff(&live.mean, &b.mean);
            let dv = max_abs_diff(&live.variance, &b.variance);
            println!("risk {risk}: a chunk of 512 vs its batch |Δμ| {dm:e} |Δσ²| {dv:e}");
            assert!(
                dm <= CHUNK_BATCH_TOL && dv <= CHUNK_BATCH_TOL,
                "{dm:e} {dv:e}"
            );
        }
        // Twenty more: grown in place, within the compact bound of the batch.
        s.observe(layer, obs[big..all].to_vec()).unwrap();
        s.update(None).unwrap();
        assert!(grown(&s), "risk {risk}: twenty answers grow the model");
        let (bm, _, bc, _) = batch_at_risk(&occ, hyper, mode, &obs[..all], s.at(), risk);
        if risk == 0.0 {
            // The variance left stale by the block, the twenty bring the mean alone.
            check_costs(&mut s, &bc, &bm, 3.0 * tau, "twenty after the block");
            // Read, the layer is predicted again: the batch local fit of every answer.
            let (live, b) = (s.layer(layer).unwrap(), fresh(all, risk));
            let dm = max_abs_diff(&live.mean, &b.mean);
            let dv = max_abs_diff(&live.variance, &b.variance);
            println!(
                "risk 0: read after the block and twenty, vs their batch |Δμ| {dm:e} |Δσ²| {dv:e}"
            );
            assert!(
                dm <= CHUNK_BATCH_TOL && dv <= CHUNK_BATCH_TOL,
                "{dm:e} {dv:e}"
            );
        } else {
            let dm = max_abs_diff(&s.layer(layer).unwrap().mean, &bm);
            println!("risk {risk}: twenty grown, vs the batch |Δμ| {dm:e}");
            assert!(dm <= 3.0 * tau, "risk {risk}: {dm:e}");
        }
    }
}

/// The same chunk on the GPU backend: its layer is the device's (or mirrored), so the chunk
/// is a batch fit there; the layer and the cost map as the batch's within the GPU's
/// tolerances, and twenty answers after it too.
#[test]
fn a_large_chunk_on_the_gpu_is_within_its_tolerance_of_the_batch() {
    use amg_engine::gp::{CHUNK_REFIT_MIN, FitMethod};
    let Some(_) = common::gpu() else { return };
    let occ = yard(256, 0.4);
    let obs = answers(1201 + CHUNK_REFIT_MIN + 20, 102.4, 11);
    let hyper = GpHyper::default();
    let spec = LayerSpec {
        method: FitMethod::Local,
        ..LayerSpec::new("crowd", hyper)
    };
    let mut s = Session::new(
        &occ,
        SessionParams::default(),
        Box::new(common::own_gpu().unwrap()),
    )
    .unwrap();
    let layer = s.add_gp_layer(spec);
    let (big, all) = (1201 + CHUNK_REFIT_MIN, 1201 + CHUNK_REFIT_MIN + 20);
    for (from, to) in [(0, 1200), (1200, 1201), (1201, big), (big, all)] {
        s.observe(layer, obs[from..to].to_vec()).unwrap();
        s.update(None).unwrap();
        let (bm, bv, bc, _) = batch(&occ, hyper, PredictMode::default(), &obs[..to], s.at());
        within_a_level(&s.cost_map().unwrap(), &bc, "gpu chunk");
        let l = s.layer(layer).unwrap();
        let (dm, dv) = (max_abs_diff(&l.mean, &bm), max_abs_diff(&l.variance, &bv));
        println!(
            "gpu, {to} answers (the last {}): |Δμ| {dm:.2e}, |Δσ²| {dv:.2e}",
            to - from
        );
        assert!(
            dm <= GPU_GP_TOL && dv <= GPU_GP_TOL,
            "{to}: |Δμ| {dm:e} |Δσ²| {dv:e}"
        );
    }
}

/// The time kernels: Gaussian (re-predicted as the time moves), exponential (the Markov
/// shortcut), each with answers retiring by age, and a time moved back that brings
/// retired answers into the window again; equal to the batch at the same time.
#[test]
fn incremental_equals_batch_in_time_with_retirement() {
    let occ = yard(40, 0.5);
    let obs = answers(400, 20.0, 9);
    for (tk, scale) in [(TimeKernel::Gaussian, 20.0), (TimeKernel::Exponential, 8.0)] {
        let hyper = GpHyper {
            time_kernel: tk,
            time_scale: scale,
            ..GpHyper::default()
        };
        let spec = LayerSpec {
            mode: PredictMode::Exact,
            ..LayerSpec::new("crowd", hyper)
        };
        let mut s = drive(&occ, Box::new(CpuBackend), spec, &obs, 7);
        // Also a plan at a later time than the newest answer, and one five minutes back,
        // where answers retired long ago are in the window again.
        let later = s.at() + 30.0;
        let earlier = s.at() - 300.0;
        for at in [s.at(), later, earlier] {
            s.set_time(Some(at)).unwrap();
            let layer = s.layer(0).unwrap();
            let (bm, bv, bc, used) = batch(&occ, hyper, PredictMode::Exact, &obs, at);
            let report = s.update(None).unwrap().layers[0].clone();
            let (dm, dv) = (
                max_abs_diff(&layer.mean, &bm),
                max_abs_diff(&layer.variance, &bv),
            );
            println!(
                "{tk} ℓt {scale} s at {at}: {} answers fitted, {} retired; |Δμ| {dm:.2e}, |Δσ²| {dv:.2e}",
                report.used, report.retired
            );
            assert!(report.retired > 250, "{tk}: {} retired", report.retired);
            assert_eq!(report.used, used, "{tk}");
            assert!(
                dm <= EXACT_TOL && dv <= EXACT_TOL,
                "{tk}: |Δμ| {dm:e} |Δσ²| {dv:e}"
            );
            check_costs(&mut s, &bc, &bm, EXACT_TOL, &format!("{tk}"));
        }
    }
}

/// Fails unless `live` equals `batch` but for cells one level off, on at most 0.1% of them
/// (the GPU tolerance of a fused cost map).
fn within_a_level(live: &CostMap, batch: &CostMap, what: &str) {
    let off = live
        .data()
        .iter()
        .zip(batch.data())
        .filter(|(a, b)| a != b)
        .inspect(|(a, b)| assert_eq!(a.abs_diff(**b), 1, "{what}"))
        .count();
    println!("{what}: {off} of {} cells one level off", live.data().len());
    assert!(
        off as f64 <= 0.001 * live.data().len() as f64,
        "{what}: {off} cells off"
    );
}

/// On the GPU backend the same sequence equals the CPU batch within the GPU issue's
/// tolerances: μ and σ² within 1e-4, the cost map within a level on ≤ 0.1% of cells.
#[test]
fn incremental_on_the_gpu_equals_batch() {
    let Some(_) = common::gpu() else { return };
    let gpu = common::own_gpu().unwrap();
    let occ = yard(40, 0.5);
    let obs = answers(1000, 20.0, 11);
    let hyper = GpHyper {
        time_kernel: TimeKernel::Gaussian,
        time_scale: 240.0,
        ..GpHyper::default()
    };
    let mut s = drive(
        &occ,
        Box::new(gpu),
        LayerSpec::new("crowd", hyper),
        &obs,
        50,
    );
    let (bm, bv, bc, _) = batch(&occ, hyper, PredictMode::default(), &obs, s.at());
    // The cost map as the answers left it (means re-predicted on the device at each new
    // time, fused again in place), before reading the layer predicts its variance anew.
    let kept = s.cost_map().unwrap();
    within_a_level(&kept, &bc, "gpu, as kept");
    let layer = s.layer(0).unwrap();
    let (dm, dv) = (
        max_abs_diff(&layer.mean, &bm),
        max_abs_diff(&layer.variance, &bv),
    );
    println!("gpu, 1000 answers: |Δμ| {dm:.2e}, |Δσ²| {dv:.2e}");
    assert!(
        dm <= GPU_GP_TOL && dv <= GPU_GP_TOL,
        "|Δμ| {dm:e} |Δσ²| {dv:e}"
    );
    let live = s.cost_map().unwrap();
    within_a_level(&live, &bc, "gpu");
}

/// The paper's static kernel on the GPU backend: each answer's extension predicted again
/// on the device in the tiles it reaches (mean and variance), the rows fused again in
/// place, the kept field repaired: the layer equals the CPU batch within the GPU
/// tolerances, the cost map within a level on ≤ 0.1% of cells, and the routes are the
/// optimum of the session's own cost map.
#[test]
fn incremental_static_on_the_gpu_equals_batch() {
    let Some(_) = common::gpu() else { return };
    let gpu = common::own_gpu().unwrap();
    // 256² cells of 0.3125 m (80 m), 256 tiles of the device field: an answer touches a
    // few of them.
    let occ = yard(256, 0.3125);
    let obs = answers(120, 80.0, 12);
    let hyper = GpHyper::default();
    let mut s = Session::new(&occ, SessionParams::default(), Box::new(gpu)).unwrap();
    let layer = s.add_gp_layer(LayerSpec::new("crowd", hyper));
    let (start, goal) = ([2.0, 40.0], [78.0, 40.0]);
    let mut repaired = 0;
    for (i, o) in obs.iter().enumerate() {
        s.observe(layer, vec![o.clone()]).unwrap();
        if i % 4 == 3 {
            let route = s.plan(start, goal).unwrap();
            repaired += usize::from(route.work.changed.is_some());
            let costs = s.cost_map().unwrap();
            let planner = Planner::new(&costs, PlanParams::default()).unwrap();
            let (sc, gc) = (
                costs.spec().world_to_cell(start[0], start[1]).unwrap(),
                costs.spec().world_to_cell(goal[0], goal[1]).unwrap(),
            );
            let optimum = planner.field(gc).unwrap().cost[costs.spec().index(sc.0, sc.1)];
            assert!(
                (route.cost - optimum).abs() <= GPU_FIELD_TOL * optimum,
                "answer {i}: route {} vs optimum {optimum}",
                route.cost
            );
        }
    }
    println!("gpu static: {repaired} of 30 plans repaired the kept field");
    assert!(
        repaired >= 15,
        "{repaired} of 30 plans repaired the kept field"
    );
    let (bm, bv, bc, _) = batch(&occ, hyper, PredictMode::default(), &obs, s.at());
    let kept = s.cost_map().unwrap();
    within_a_level(&kept, &bc, "gpu static");
    let l = s.layer(0).unwrap();
    let (dm, dv) = (max_abs_diff(&l.mean, &bm), max_abs_diff(&l.variance, &bv));
    println!("gpu static, 120 answers: |Δμ| {dm:.2e}, |Δσ²| {dv:.2e}");
    assert!(
        dm <= GPU_GP_TOL && dv <= GPU_GP_TOL,
        "|Δμ| {dm:e} |Δσ²| {dv:e}"
    );
}

/// The compact mode under the Gaussian kernel, where the time moving re-predicts the mean
/// only in the tiles an answer reaches (the rest hold the prior): after 600 answers (most
/// retired) and a plan 30 s past the newest, within the bound of the exact posterior, and
/// the cost map as the batch's.
#[test]
fn incremental_within_the_bound_compact_in_time() {
    let occ = yard(160, 0.5);
    let obs = answers(600, 80.0, 13);
    let tau = 1e-6;
    let hyper = GpHyper {
        time_kernel: TimeKernel::Gaussian,
        time_scale: 60.0,
        ..GpHyper::default()
    };
    let spec = LayerSpec {
        mode: PredictMode::Compact { tolerance: tau },
        ..LayerSpec::new("crowd", hyper)
    };
    let mut s = drive(&occ, Box::new(CpuBackend), spec, &obs, 5);
    let at = s.at() + 30.0;
    s.set_time(Some(at)).unwrap();
    let cost = s.cost_map().unwrap();
    let window = s.update(None).unwrap().dirty.unwrap();
    let (em, _, _, _) = batch(&occ, hyper, PredictMode::Exact, &obs, at);
    let (bm, _, bc, used) = batch(
        &occ,
        hyper,
        PredictMode::Compact { tolerance: tau },
        &obs,
        at,
    );
    let live = s.layer(0).unwrap();
    let r = s.update(None).unwrap().layers[0].clone();
    let (dm, bdm) = (max_abs_diff(&live.mean, &em), max_abs_diff(&live.mean, &bm));
    println!(
        "gaussian compact: {} fitted, {} retired; |Δμ| {dm:.2e} vs exact, {bdm:.2e} vs batch; last window {window:?}",
        r.used, r.retired
    );
    assert_eq!(r.used, used);
    assert!(dm <= 2.0 * tau && bdm <= 3.0 * tau, "{dm:e} {bdm:e}");
    assert_eq!(cost.data().len(), bc.data().len());
    check_costs(&mut s, &bc, &bm, 3.0 * tau, "gaussian compact");
}

/// The drift bound's tile skips (`HostLayer::advance_mean`): under the Gaussian kernel a
/// new time moves the mean everywhere an answer reaches, yet the session predicts again
/// only the tiles where a fused cost could change; after every answer its cost map must
/// equal a batch computation's at the same time (but for cells within 3τ of a rounding
/// edge), and over the drive it must have skipped most of what a full re-prediction of
/// the reached tiles would do.
#[test]
fn tile_skips_keep_every_cost_map_equal_to_the_batch() {
    tile_skips(Box::new(CpuBackend), 0.0, yard(256, 0.25), 240, 0.0, false);
}

/// The same on the GPU backend: the device layer's drift bound against the device
/// fusion's margins (`advance_mean_on_device`); the cost map the CPU batch's but for cells
/// within `126·(3τ + 3·1e-4)` (the device mean's error, twice, and the batch's) of an
/// edge, + 2e-3 cost units (f32 fusion). Before, every tile an answer reaches was
/// predicted again at each new time.
#[test]
fn tile_skips_on_the_gpu_keep_every_cost_map_equal_to_the_batch() {
    let Some(_) = common::gpu() else { return };
    let gpu = common::own_gpu().unwrap();
    tile_skips(Box::new(gpu), 0.0, yard(256, 0.25), 240, GPU_GP_TOL, false);
}

/// The same where the cost map reads the deviation too (κ = 1, `clamp(μ + σ, 0, 1)`):
/// the mean and the variance drift together (`HostLayer::advance_both`), and the tiles
/// skipped keep every cost map the batch's but for cells within `3τ·(1 + κ)` of an edge.
/// Before, each new time predicted the whole layer again (share 1.0).
#[test]
fn tile_skips_at_risk_keep_every_cost_map_equal_to_the_batch() {
    tile_skips(Box::new(CpuBackend), 1.0, yard(256, 0.25), 240, 0.0, false);
}

/// κ = 1 where every answer is `free`, the prior mean: the mean stays the prior exactly,
/// and what moves a cost is the deviation alone (σ falling where answers come, rising
/// again as they age), so a tile is predicted again only where the variance's drift bound
/// (`VarDrift::marks`) reaches the margins. On the CPU, then on the GPU backend (the device
/// layer's bound, each tile's least variance taken on the device; the cost map the CPU
/// batch's but for cells within `126·(3τ + 3·GPU_GP_TOL)·(1 + κ)` of an edge, + 2e-3).
/// Before, the device predicted the whole layer at each new time (share 1.0).
#[test]
fn tile_skips_of_the_deviation_alone_keep_every_cost_map_equal_to_the_batch() {
    tile_skips(Box::new(CpuBackend), 1.0, yard(256, 0.25), 120, 0.0, true);
}

#[test]
fn tile_skips_at_risk_on_the_gpu_keep_every_cost_map_equal_to_the_batch() {
    let Some(_) = common::gpu() else { return };
    let gpu = common::own_gpu().unwrap();
    tile_skips(Box::new(gpu), 1.0, yard(256, 0.25), 120, GPU_GP_TOL, true);
}

/// The same where the model outgrows what the device binds (a 64 KB binding limit: past
/// 128 answers the inverse no longer fits, and the layer is the host's, mirrored to the
/// device): the host's layer brings mean and variance up in the tiles its bound marks
/// (`HostLayer::advance_both`), the windows copied to the device. Before, such a layer was
/// predicted whole at each new time (share 1.0 over the 112 answers past 128 of the 200
/// counted).
#[test]
fn tile_skips_at_risk_of_a_mirrored_layer_keep_every_cost_map_equal_to_the_batch() {
    let Some(_) = common::gpu() else { return };
    let mut gpu = common::own_gpu().unwrap();
    gpu.set_binding_limit(64 * 1024);
    tile_skips(Box::new(gpu), 1.0, yard(256, 0.25), 240, GPU_GP_TOL, true);
}

/// Answers one at a time (every one `free` where asked) into a session on `backend` at
/// risk κ, checking every 20th cost map from the 40th against a batch on the CPU: cells
/// may differ only where the batch's value is within `126·(3τ + 3·device_err)·(1 + κ)` of
/// a rounding edge (+ 2e-3 where the device fuses in f32).
fn tile_skips(
    backend: Box<dyn Backend>,
    risk: f64,
    occ: OccupancyGrid,
    count: usize,
    device_err: f64,
    free: bool,
) {
    let side = occ.spec().width() as f64 * occ.spec().resolution();
    let mut obs = answers(count, side, 21);
    if free {
        for o in &mut obs {
            o.label = Observation::new(o.x, o.y, 0.0).label;
        }
    }
    let tau = 1e-6;
    let hyper = GpHyper {
        time_kernel: TimeKernel::Gaussian,
        time_scale: 120.0,
        ..GpHyper::default()
    };
    let spec = LayerSpec {
        mode: PredictMode::Compact { tolerance: tau },
        ..LayerSpec::new("crowd", hyper)
    };
    let params = SessionParams {
        risk,
        ..SessionParams::default()
    };
    let mut s = Session::new(&occ, params, backend).unwrap();
    let layer = s.add_gp_layer(spec);
    let (mut predicted, mut reached) = (0u64, 0u64);
    let slack = if device_err > 0.0 { 2e-3 } else { 1e-9 };
    let cells = occ.spec().cells() as u64;
    let mut checked = 0;
    for (i, o) in obs.iter().enumerate() {
        s.observe(layer, vec![o.clone()]).unwrap();
        let r = s.update(None).unwrap().layers[0].clone();
        if i < 40 {
            continue;
        }
        predicted += r.predicted_cells;
        reached += cells;
        if i % 20 == 0 {
            let at = s.at();
            let live = s.cost_map().unwrap();
            let (bm, bv, bc, _) = batch_at_risk(
                &occ,
                hyper,
                PredictMode::Compact { tolerance: tau },
                &obs[..=i],
                at,
                risk,
            );
            let geo = s.geometric().clone();
            for (k, (a, b)) in live.data().iter().zip(bc.data()).enumerate() {
                if a != b {
                    let l = (bm[k] + risk * bv[k].max(0.0).sqrt()).clamp(0.0, 1.0);
                    let v = (geo.data()[k] as f64 + 252.0 * l) / 2.0;
                    let edge = (v - v.floor() - 0.5).abs();
                    assert!(
                        edge <= 126.0 * 3.0 * (tau + device_err) * (1.0 + risk) + slack,
                        "answer {i}: cell {k}: {a} vs batch {b}, batch value {v} is {edge:e} from a rounding edge"
                    );
                }
            }
            checked += 1;
        }
    }
    assert!(checked >= (count - 40) / 20);
    let share = predicted as f64 / reached as f64;
    println!(
        "tile skips at κ = {risk}: the layer predicted again on {share:.3} of the grid per answer"
    );
    assert!(share < 0.9, "the drift bound skipped too little: {share}");
}

/// A local layer (`FitMethod::Local`) in a session. On the CPU its model grows answer by
/// answer (`gp::growing`): fitted on 300 answers, then 100 more one at a time, each an
/// update in place of part of the grid, the layer within the reported bounds of the exact
/// GP of all 400 (the dense fit, its compact path at τ = 1e-11). The GPU backend takes the
/// same method on the host and says so in the report (`on_host`): the same 100 updates in
/// place, its layer bit-identical to the CPU session's, its cost map (fused on the device
/// from an f32 copy of the windows changed) within a level of the CPU's on ≤ 0.1% of cells.
#[test]
fn a_local_layer_is_the_local_model_on_both_backends() {
    // 100 m square, the answers in its 40 m corner: an answer reaches part of it.
    let occ = yard(400, 0.25);
    let obs = answers(400, 40.0, 5);
    let hyper = GpHyper::default();
    let spec = LayerSpec {
        method: amg_engine::gp::FitMethod::Local,
        ..LayerSpec::new("crowd", hyper)
    };
    let data = TrainingSet::from_observations(&obs).unwrap();
    let cells = occ.spec().cells() as u64;
    // Fits 300 answers, then grows by 100 one at a time: the session, and how many of
    // those updates changed part of the grid only.
    let grow = |backend: Box<dyn Backend>, what: &str| {
        let mut s = Session::new(&occ, SessionParams::default(), backend).unwrap();
        let layer = s.add_gp_layer(spec.clone());
        s.observe(layer, obs[..300].to_vec()).unwrap();
        s.update(None).unwrap();
        let mut partial = 0;
        for a in &obs[300..] {
            s.observe(layer, vec![a.clone()]).unwrap();
            let r = &s.update(None).unwrap().layers[0];
            assert_eq!(r.method, amg_engine::gp::FitMethod::Local);
            assert_eq!(
                r.on_host.is_some(),
                what == "gpu",
                "{what}: {:?}",
                r.on_host
            );
            partial += usize::from(r.predicted_cells < cells);
        }
        assert_eq!(s.last_report().layers[0].used, 400);
        assert_eq!(
            partial, 100,
            "{what}: every new answer updated part of the grid in place"
        );
        s.plan([1.0, 20.0], [39.0, 20.0]).unwrap();
        s
    };
    let mut cpu = grow(Box::new(CpuBackend), "cpu");
    let b = cpu.last_report().layers[0]
        .bounds
        .expect("a local layer's bounds");
    let exact = GpModel::fit(&data, hyper)
        .unwrap()
        .predict_grid(occ.spec(), PredictMode::Compact { tolerance: 1e-11 }, None)
        .unwrap();
    // The layer as the session holds it (its variance is not stale: risk 0 but no new
    // time under the static kernel).
    let l = cpu.layer(0).unwrap();
    let (dm, dv) = (
        max_abs_diff(&l.mean, &exact.mean),
        max_abs_diff(&l.variance, &exact.variance),
    );
    println!(
        "cpu: grown local layer |Δμ| {dm:.2e} (bound {:.2e}), |Δσ²| {dv:.2e} (bound {:.2e}) from the exact GP",
        b[0], b[1]
    );
    assert!(
        dm <= b[0] + 1e-11 && dv <= b[1] + 2e-11,
        "|Δμ| {dm:e}, |Δσ²| {dv:e} beyond {b:?}"
    );
    assert!(b[0] <= 3e-6 && b[1] <= 3e-6, "bounds {b:?}");
    if common::gpu().is_none() {
        return;
    }
    let mut gpu = grow(Box::new(common::own_gpu().unwrap()), "gpu");
    let report = gpu.last_report().layers[0].clone();
    assert_eq!(report.bounds, Some(b));
    let g = gpu.layer(0).unwrap();
    assert!(
        g.mean == l.mean && g.variance == l.variance,
        "gpu: the layer made on the host differs from the CPU session's"
    );
    within_a_level(
        &gpu.cost_map().unwrap(),
        &cpu.cost_map().unwrap(),
        "gpu local, fused",
    );
}

/// A dense model that outgrows what the device binds: past 200 answers the GPU's binding
/// limit (set to 200² f32) no longer holds the model's inverse, and the layer goes to the
/// host (`on_host` says why), answer by answer, never an error after an answer was
/// accepted; it equals the CPU batch within the GPU tolerances, its cost map within a level.
#[test]
fn a_dense_model_the_device_cannot_hold_goes_to_the_host() {
    let Some(_) = common::gpu() else { return };
    let mut gpu = common::own_gpu().unwrap();
    gpu.set_binding_limit(200 * 200 * 4);
    let occ = yard(80, 0.25);
    let obs = answers(240, 20.0, 7);
    let hyper = GpHyper::default();
    let spec = LayerSpec {
        method: amg_engine::gp::FitMethod::Dense,
        ..LayerSpec::new("crowd", hyper)
    };
    let mut s = Session::new(&occ, SessionParams::default(), Box::new(gpu)).unwrap();
    let layer = s.add_gp_layer(spec);
    s.observe(layer, obs[..190].to_vec()).unwrap();
    assert_eq!(s.update(None).unwrap().layers[0].on_host, None);
    for (i, a) in obs.iter().enumerate().skip(190) {
        s.observe(layer, vec![a.clone()]).unwrap();
        let r = s.update(None).unwrap().layers[0].clone();
        assert_eq!(r.used, i + 1);
        let why = r.on_host.as_deref().unwrap_or("");
        assert_eq!(
            why.contains("binding limit"),
            i + 1 > 200,
            "{} answers: {why:?}",
            i + 1
        );
        if i % 10 == 9 {
            s.plan([1.0, 10.0], [19.0, 10.0]).unwrap();
        }
    }
    let (bm, bv, bc, _) = batch(&occ, hyper, PredictMode::default(), &obs, s.at());
    let l = s.layer(0).unwrap();
    let (dm, dv) = (max_abs_diff(&l.mean, &bm), max_abs_diff(&l.variance, &bv));
    println!("gpu, dense on the host past the binding: |Δμ| {dm:.2e}, |Δσ²| {dv:.2e}");
    assert!(
        dm <= GPU_GP_TOL && dv <= GPU_GP_TOL,
        "|Δμ| {dm:e} |Δσ²| {dv:e}"
    );
    within_a_level(&s.cost_map().unwrap(), &bc, "gpu, dense on the host");
}

/// `Session::update_layers` brings the layers up without fusing (what `amg map` needs): the
/// layer as `update` makes it, no cost map fused, and the next `cost_map` fuses the change
/// it left — the same cost map, cell for cell, as a session that fused at once.
#[test]
fn updating_the_layers_alone_leaves_the_fusion_to_the_next_read() {
    // 60 m square, the answers in its 20 m corner: an answer reaches part of it.
    let occ = yard(240, 0.25);
    let obs = answers(60, 20.0, 3);
    let hyper = GpHyper::default();
    let mut fused = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).unwrap();
    let mut alone = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).unwrap();
    for s in [&mut fused, &mut alone] {
        let layer = s.add_gp_layer(LayerSpec::new("crowd", hyper));
        s.observe(layer, obs[..40].to_vec()).unwrap();
    }
    fused.update(None).unwrap();
    assert!(!alone.update_layers(None).unwrap().fused);
    let (a, f) = (alone.layer(0).unwrap(), fused.layer(0).unwrap());
    assert!(a.mean == f.mean && a.variance == f.variance);
    assert_eq!(alone.cost_map().unwrap(), fused.cost_map().unwrap());
    // A change in place (one more answer each), fused by the next read.
    for s in [&mut fused, &mut alone] {
        s.observe(0, obs[40..41].to_vec()).unwrap();
    }
    fused.update(None).unwrap();
    let r = alone.update_layers(None).unwrap();
    assert!(!r.fused && r.layers[0].predicted_cells < occ.spec().cells() as u64);
    assert_eq!(alone.cost_map().unwrap(), fused.cost_map().unwrap());
    assert!(alone.last_report().fused);
}

/// A session that limits time jumps refuses an answer whose `t` lies beyond the limit
/// from the newest answer held or before it in the same call, names it, and holds nothing
/// of that call; without a limit (a new session, `amg map`) any times are taken.
#[test]
fn a_time_jump_beyond_the_limit_is_refused_whole() {
    use amg_engine::Error;
    use amg_engine::session::{DEFAULT_TIME_JUMP_S, Rejection};
    let occ = yard(40, 0.5);
    let mut s = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).unwrap();
    let l = s.add_gp_layer(LayerSpec::new("crowd", GpHyper::default()));
    let at = |t: f64| {
        let mut o = Observation::new(5.0, 5.0, 1.0);
        o.t = Some(t);
        o
    };
    // No limit: a batch spanning a month is taken.
    s.observe(l, vec![at(0.0), at(30.0 * 86_400.0)]).unwrap();
    assert!(s.set_time_jump_limit(Some(0.0)).is_err());
    assert!(s.set_time_jump_limit(Some(f64::NAN)).is_err());
    s.set_time_jump_limit(Some(DEFAULT_TIME_JUMP_S)).unwrap();
    let newest = 30.0 * 86_400.0;
    for (batch, index, t) in [
        (vec![at(newest + 1.0), at(newest * 1e9)], 1, newest * 1e9),
        (
            vec![at(newest - DEFAULT_TIME_JUMP_S - 1.0)],
            0,
            newest - DEFAULT_TIME_JUMP_S - 1.0,
        ),
        // Against the first of the same call: within a week of the held, not of it.
        (
            vec![at(newest + 6.0 * 86_400.0), at(newest - 2.0 * 86_400.0)],
            1,
            newest - 2.0 * 86_400.0,
        ),
    ] {
        match s.observe(l, batch) {
            Err(Error::Answer {
                index: i,
                rejection: Rejection::TimeJump { t: rt, limit, .. },
                ..
            }) => {
                assert_eq!((i, rt, limit), (index, t, DEFAULT_TIME_JUMP_S));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            s.answers(l).unwrap().len(),
            2,
            "nothing held of a refused call"
        );
        assert_eq!(s.newest(), Some(newest));
    }
    // Within the limit either way, and an answer with no time, pass.
    let mut unknown = Observation::new(6.0, 6.0, 0.0);
    unknown.label = amg_engine::observation::Label::Unknown;
    s.observe(
        l,
        vec![at(newest - 86_400.0), at(newest + 86_400.0), unknown],
    )
    .unwrap();
    assert_eq!(s.answers(l).unwrap().len(), 5);
    // The newest held is kept as answers come (and found again as they go).
    assert_eq!(s.newest(), Some(newest + 86_400.0));
    s.withdraw_newest(l, 2).unwrap();
    assert_eq!(s.newest(), Some(newest));
    // A plan's time is held to the same limit: refused beyond it, naming it, the clock
    // left as it was; within it, taken.
    let far = newest + DEFAULT_TIME_JUMP_S + 1.0;
    let e = s.set_time(Some(far)).unwrap_err().to_string();
    assert!(
        e.contains(&format!("the {DEFAULT_TIME_JUMP_S} s a stamp may jump")),
        "{e}"
    );
    assert_eq!(s.at(), newest);
    s.set_time(Some(newest + 3600.0)).unwrap();
    assert_eq!(s.at(), newest + 3600.0);
    s.plan([2.0, 2.0], [15.0, 15.0]).unwrap();
}

/// An answer astronomically far outside the map is refused naming a cell beyond the grid
/// on its side (found by the `live_rpc` fuzz target: y = −1e300 overflowed the row).
#[test]
fn an_answer_astronomically_far_is_outside_on_its_side() {
    use amg_engine::session::Rejection;
    let mut s = Session::new(
        &yard(16, 0.5),
        SessionParams::default(),
        Box::new(CpuBackend),
    )
    .unwrap();
    let layer = s.add_gp_layer(LayerSpec::new("crowd", GpHyper::default()));
    for (y, below) in [(-1e300, true), (1e300, false)] {
        match s
            .check_answer(layer, &Observation::new(1.0, y, 1.0))
            .unwrap()
        {
            Some(Rejection::Outside { cell: (row, _), .. }) => {
                assert!(if below { row >= 16 } else { row < 0 }, "y {y}: row {row}");
            }
            other => panic!("y {y}: {other:?}"),
        }
    }
}
