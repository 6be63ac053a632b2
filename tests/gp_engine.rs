//! The engine's crowd layer against the CPU reference on seeded random inputs that the
//! scikit-learn fixtures do not cover: weighted observations, grids that are not multiples
//! of the tile, the compact path's error bound at a loose tolerance, and the jitter policy.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_cpu_ref::rbf_predict as reference;
use amg_engine::GridSpec;
use amg_engine::gp::{GpHyper, GpModel, PredictMode, TILE, TrainingSet};
use common::{ENGINE_TOL, assert_all_close, max_abs_diff};

/// Exact engine against the exact reference: both f64, so only rounding separates them.
const EXACT_TOL: f64 = 1e-9;

fn rng(seed: u64) -> impl FnMut() -> f64 {
    let mut next = common::xorshift(seed);
    move || (next() >> 11) as f64 / (1u64 << 53) as f64
}

struct Case {
    grid: GridSpec,
    hyper: GpHyper,
    points: Vec<[f64; 2]>,
    targets: Vec<f64>,
    weights: Vec<f64>,
}

fn case(seed: u64, n: usize) -> Case {
    let mut r = rng(seed);
    let (w, h) = (TILE + 1 + (r() * 70.0) as usize, 5 + (r() * 60.0) as usize);
    let res = 0.1 + r() * 0.4;
    let grid = GridSpec::new(w, h, res, [r() * 10.0 - 5.0, r() * 10.0 - 5.0]).unwrap();
    let ext = [w as f64 * res, h as f64 * res];
    let o = grid.origin();
    let points: Vec<[f64; 2]> = (0..n)
        .map(|_| [o[0] + r() * ext[0], o[1] + r() * ext[1]])
        .collect();
    let targets = (0..n).map(|_| f64::from(r() < 0.3)).collect();
    let weights = (0..n).map(|_| 0.5 + r() * 2.0).collect();
    let hyper = GpHyper {
        signal_var: 0.2 + r(),
        length_scale: 0.5 + r() * 2.0,
        noise_var: 0.01 + r() * 0.1,
        prior_mean: r() * 0.3,
        ..GpHyper::default()
    };
    Case {
        grid,
        hyper,
        points,
        targets,
        weights,
    }
}

fn reference_layer(c: &Case) -> (Vec<f64>, Vec<f64>) {
    let h = common::ref_hyper(&c.hyper);
    let f = reference::fit(&c.points, &c.targets, &c.weights, h).unwrap();
    let g = &c.grid;
    f.predict_grid(g.width(), g.height(), g.resolution(), g.origin())
}

fn model(c: &Case) -> GpModel {
    let data =
        TrainingSet::with_weights(c.points.clone(), c.targets.clone(), c.weights.clone()).unwrap();
    GpModel::fit(&data, c.hyper).unwrap()
}

fn sd(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x.sqrt()).collect()
}

#[test]
fn engine_matches_reference_with_weights_and_ragged_grids() {
    for (seed, n) in [(1, 1), (2, 7), (3, 40), (4, 150), (5, 400)] {
        let c = case(seed, n);
        let (rm, rv) = reference_layer(&c);
        let m = model(&c);
        let exact = m.predict_grid(&c.grid, PredictMode::Exact, None).unwrap();
        let what = format!(
            "seed {seed}, {n} obs, {}×{}",
            c.grid.width(),
            c.grid.height()
        );
        assert_all_close(&format!("{what}: exact mean"), &exact.mean, &rm, EXACT_TOL);
        assert_all_close(
            &format!("{what}: exact var"),
            &exact.variance,
            &rv,
            EXACT_TOL,
        );
        let compact = m
            .predict_grid(&c.grid, PredictMode::default(), None)
            .unwrap();
        assert_all_close(
            &format!("{what}: compact mean"),
            &compact.mean,
            &rm,
            ENGINE_TOL,
        );
        assert_all_close(
            &format!("{what}: compact sd"),
            &sd(&compact.variance),
            &sd(&rv),
            ENGINE_TOL,
        );
    }
}

/// At a loose τ the compact path really drops observations, and stays within τ.
#[test]
fn compact_path_stays_within_its_tolerance() {
    let mut r = rng(99);
    let grid = GridSpec::new(150, 110, 0.25, [0.0, 0.0]).unwrap();
    let points: Vec<[f64; 2]> = (0..300).map(|_| [r() * 37.5, r() * 27.5]).collect();
    let targets: Vec<f64> = points
        .iter()
        .map(|p| f64::from(p[0] > 20.0 && p[1] < 12.0))
        .collect();
    let hyper = GpHyper {
        signal_var: 1.0,
        length_scale: 1.2,
        noise_var: 0.02,
        prior_mean: 0.0,
        ..GpHyper::default()
    };
    let m = GpModel::fit(&TrainingSet::new(points, targets).unwrap(), hyper).unwrap();
    let exact = m.predict_grid(&grid, PredictMode::Exact, None).unwrap();
    for tol in [1e-1, 1e-2, 1e-4, 1e-6] {
        let c = m
            .predict_grid(&grid, PredictMode::Compact { tolerance: tol }, None)
            .unwrap();
        let (dm, ds) = (
            max_abs_diff(&c.mean, &exact.mean),
            max_abs_diff(&sd(&c.variance), &sd(&exact.variance)),
        );
        println!(
            "τ {tol:e}: radius {:.2} m, {:.1} observations a tile of 300, max |Δμ| {dm:.2e}, max |Δσ| {ds:.2e}",
            c.radius.unwrap(),
            c.mean_neighbours
        );
        assert!(c.mean_neighbours < 300.0, "τ {tol}: nothing was skipped");
        assert!(dm <= tol && ds <= tol, "τ {tol}: |Δμ| {dm}, |Δσ| {ds}");
    }
}

/// Duplicate points with zero noise: the jitter floor lets the fit go through, and the
/// layer is finite and interpolates the (consistent) duplicates.
#[test]
fn duplicates_with_zero_noise_fit_by_the_jitter_policy() {
    let pts = vec![[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [3.0, 2.0], [3.0, 2.0]];
    let y = vec![1.0, 1.0, 1.0, 0.0, 0.0];
    let hyper = GpHyper {
        noise_var: 0.0,
        ..GpHyper::default()
    };
    let m = GpModel::fit(&TrainingSet::new(pts, y).unwrap(), hyper).unwrap();
    let (mu, var) = m.predict_point([1.0, 1.0]).unwrap();
    assert!((mu - 1.0).abs() < 1e-6 && var < 1e-6, "μ {mu}, σ² {var}");
    let grid = GridSpec::new(40, 20, 0.1, [0.0, 0.5]).unwrap();
    let layer = m.predict_grid(&grid, PredictMode::default(), None).unwrap();
    assert!(
        layer
            .mean
            .iter()
            .chain(&layer.variance)
            .all(|v| v.is_finite())
    );
    // Contradicting duplicates with zero noise: still no crash, the mean is their average.
    let m = GpModel::fit(
        &TrainingSet::new(vec![[0.0, 0.0], [0.0, 0.0]], vec![1.0, 0.0]).unwrap(),
        hyper,
    )
    .unwrap();
    let (mu, _) = m.predict_point([0.0, 0.0]).unwrap();
    assert!((mu - 0.5).abs() < 1e-6, "μ {mu}");
    // A local model has no dense inverse for a point's variance: an error, not a panic.
    let local = GpModel::fit_local(
        &TrainingSet::new(vec![[0.0, 0.0], [3.0, 0.0]], vec![1.0, 0.0]).unwrap(),
        GpHyper::default(),
        1e-6,
    )
    .unwrap();
    let e = local.predict_point([1.0, 0.0]).unwrap_err().to_string();
    assert!(e.contains("local"), "{e}");
}

/// The progress callback sees every cell exactly once.
#[test]
fn progress_counts_every_cell() {
    let c = case(7, 30);
    let done = std::sync::atomic::AtomicU64::new(0);
    let cb = |n: u64| {
        done.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    };
    model(&c)
        .predict_grid(&c.grid, PredictMode::default(), Some(&cb))
        .unwrap();
    assert_eq!(done.into_inner(), c.grid.cells() as u64);
}

/// The mean alone (what a live session of risk 0 re-predicts as the time moves) is within
/// the compact path's τ of the exact mean, under the Gaussian time kernel too.
#[test]
fn the_mean_alone_stays_within_its_tolerance() {
    use amg_engine::kernel::TimeKernel;
    for seed in 0..6u64 {
        let c = case(40 + seed, 60 + 40 * seed as usize);
        let timed = seed % 2 == 1;
        let hyper = GpHyper {
            time_kernel: if timed {
                TimeKernel::Gaussian
            } else {
                TimeKernel::Static
            },
            time_scale: 30.0,
            ..c.hyper
        };
        let n = c.points.len();
        let times = (0..n).map(|i| 2.0 * i as f64).collect();
        let data = TrainingSet::with_times(
            c.points.clone(),
            c.targets.clone(),
            c.weights.clone(),
            times,
        )
        .unwrap();
        let mut m = GpModel::fit(&data, hyper).unwrap();
        m.set_at(2.0 * n as f64 + 10.0).unwrap();
        let exact = m.predict_grid(&c.grid, PredictMode::Exact, None).unwrap();
        for tol in [1e-3, 1e-6] {
            let mut mean = vec![0.0; c.grid.cells()];
            m.predict_mean_into(&c.grid, PredictMode::Compact { tolerance: tol }, &mut mean)
                .unwrap();
            let d = max_abs_diff(&mean, &exact.mean);
            println!("seed {seed} ({n} answers, timed {timed}) τ {tol:e}: |Δμ| {d:.2e}");
            assert!(d <= tol, "seed {seed}, τ {tol:e}: |Δμ| {d:e}");
        }
        let mut mean = vec![0.0; c.grid.cells()];
        m.predict_mean_into(&c.grid, PredictMode::Exact, &mut mean)
            .unwrap();
        assert_all_close("exact mean alone", &mean, &exact.mean, 1e-12);
    }
}

/// Scattered points: `predict_points` at every cell centre, in a shuffled order, equals the
/// reference's grid (exact mode, to rounding), and the compact mode stays within τ of it;
/// a point that is not finite is an error naming it.
#[test]
fn points_in_any_order_match_the_reference_grid() {
    let mut r = rng(7);
    for seed in [3, 11] {
        let c = case(seed, 120);
        let (ref_mean, ref_var) = reference_layer(&c);
        let m = model(&c);
        let g = &c.grid;
        let mut order: Vec<usize> = (0..g.cells()).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, (r() * (i + 1) as f64) as usize % (i + 1));
        }
        let points: Vec<[f64; 2]> = order
            .iter()
            .map(|&i| [g.col_x(i % g.width()), g.row_y(i / g.width())])
            .collect();
        let back = |v: &[f64]| {
            let mut out = vec![0.0; v.len()];
            for (k, &i) in order.iter().enumerate() {
                out[i] = v[k];
            }
            out
        };
        let (mean, var) = m.predict_points(&points, PredictMode::Exact).unwrap();
        assert_all_close("exact mean at points", &back(&mean), &ref_mean, EXACT_TOL);
        assert_all_close("exact variance at points", &back(&var), &ref_var, EXACT_TOL);
        let tol = 1e-4;
        let (mean, var) = m
            .predict_points(&points, PredictMode::Compact { tolerance: tol })
            .unwrap();
        let (dm, ds) = (
            max_abs_diff(&back(&mean), &ref_mean),
            max_abs_diff(&sd(&back(&var)), &sd(&ref_var)),
        );
        println!(
            "seed {seed}: {} points, compact τ {tol:e}: max |Δμ| {dm:.2e}, max |Δσ| {ds:.2e}",
            points.len()
        );
        assert!(dm <= tol && ds <= tol, "|Δμ| {dm}, |Δσ| {ds}");
    }
    // Scattered points (one exponential a pair, not the grid's factors) against the
    // dense model's point-by-point posterior.
    let c = case(5, 150);
    let m = model(&c);
    let (o, ext) = (c.grid.origin(), 30.0);
    let scattered: Vec<[f64; 2]> = (0..3000)
        .map(|_| [o[0] - 2.0 + r() * ext, o[1] - 2.0 + r() * ext])
        .collect();
    let (mean, var) = m.predict_points(&scattered, PredictMode::Exact).unwrap();
    let (pm, pv): (Vec<f64>, Vec<f64>) = scattered
        .iter()
        .map(|q| m.predict_point(*q).unwrap())
        .unzip();
    assert_all_close("scattered mean", &mean, &pm, EXACT_TOL);
    assert_all_close("scattered variance", &var, &pv, EXACT_TOL);
    let c = case(5, 20);
    let e = model(&c)
        .predict_points(&[[0.0, 0.0], [f64::NAN, 1.0]], PredictMode::Exact)
        .unwrap_err()
        .to_string();
    assert!(e.contains("point 1"), "{e}");
}
