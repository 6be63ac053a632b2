//! The crowd layer against scikit-learn's `GaussianProcessRegressor` (fixtures made by
//! `tests/fixtures/gen_gp.py`): the reference to 1e-9 and the engine (compact and exact) to
//! 1e-6 on mean and standard deviation, with the static kernel and with the space-time
//! kernel (Gaussian in time: scikit-learn's RBF over (x, y, t); exponential in time: the
//! closed form in NumPy); fitted hyperparameters reach an LML no worse than
//! scikit-learn's optimiser from the same start.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_cpu_ref::rbf_predict as reference;
use amg_engine::GridSpec;
use amg_engine::gp::{self, GpHyper, GpModel, HyperBounds, PredictMode, TrainingSet};
use common::{ENGINE_TOL, REFERENCE_TOL, assert_all_close, fixture, ref_hyper};
use serde::Deserialize;

#[derive(Deserialize)]
struct Grid {
    width: usize,
    height: usize,
    resolution: f64,
    origin: [f64; 2],
}

#[derive(Deserialize)]
struct PredictCase {
    seed: u64,
    grid: Grid,
    hyper: GpHyper,
    points: Vec<[f64; 2]>,
    targets: Vec<f64>,
    mean: Vec<f64>,
    std: Vec<f64>,
}

/// A space-time case: answers with times, the posterior at time `at`.
#[derive(Deserialize)]
struct SpaceTimeCase {
    seed: u64,
    grid: Grid,
    hyper: GpHyper,
    at: f64,
    points: Vec<[f64; 2]>,
    times: Vec<f64>,
    targets: Vec<f64>,
    mean: Vec<f64>,
    std: Vec<f64>,
}

#[derive(Deserialize, Clone, Copy)]
struct Hyper3 {
    signal_var: f64,
    length_scale: f64,
    noise_var: f64,
}

#[derive(Deserialize)]
struct FitCase {
    seed: u64,
    points: Vec<[f64; 2]>,
    targets: Vec<f64>,
    start: Hyper3,
    start_lml: f64,
    sklearn: Hyper3,
    sklearn_lml: f64,
}

#[derive(Deserialize)]
struct Fixture<T> {
    cases: Vec<T>,
}

fn load<T: for<'a> Deserialize<'a>>(name: &str) -> Vec<T> {
    let text = std::fs::read_to_string(fixture(name)).expect("fixture present");
    serde_json::from_str::<Fixture<T>>(&text)
        .expect("fixture parses")
        .cases
}

fn with_mean(h: Hyper3, prior_mean: f64) -> GpHyper {
    GpHyper {
        signal_var: h.signal_var,
        length_scale: h.length_scale,
        noise_var: h.noise_var,
        prior_mean,
        ..GpHyper::default()
    }
}

fn sqrt_all(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x.sqrt()).collect()
}

#[test]
fn reference_matches_sklearn() {
    let cases: Vec<PredictCase> = load("gp_predict.json");
    assert!(
        cases.iter().any(|c| c.points.len() == 1) && cases.iter().any(|c| c.points.len() == 500)
    );
    for c in &cases {
        let n = c.points.len();
        let f = reference::fit(&c.points, &c.targets, &vec![1.0; n], ref_hyper(&c.hyper))
            .expect("fits");
        let g = &c.grid;
        let (mean, var) = f.predict_grid(g.width, g.height, g.resolution, g.origin);
        let what = format!("seed {} ({n} obs)", c.seed);
        println!(
            "{what}: reference max |Δμ| {:.2e}, max |Δσ| {:.2e}",
            common::max_abs_diff(&mean, &c.mean),
            common::max_abs_diff(&sqrt_all(&var), &c.std)
        );
        assert_all_close(
            &format!("{what} reference mean"),
            &mean,
            &c.mean,
            REFERENCE_TOL,
        );
        assert_all_close(
            &format!("{what} reference std"),
            &sqrt_all(&var),
            &c.std,
            REFERENCE_TOL,
        );
    }
}

#[test]
fn engine_matches_sklearn() {
    for c in &load::<PredictCase>("gp_predict.json") {
        let n = c.points.len();
        let data = TrainingSet::new(c.points.clone(), c.targets.clone()).expect("finite");
        let model = GpModel::fit(&data, c.hyper).expect("fits");
        let g = &c.grid;
        let grid = GridSpec::new(g.width, g.height, g.resolution, g.origin).expect("grid");
        for mode in [PredictMode::default(), PredictMode::Exact] {
            let layer = model.predict_grid(&grid, mode, None).expect("predicts");
            let what = format!("seed {} ({n} obs, {mode:?})", c.seed);
            println!(
                "{what}: engine max |Δμ| {:.2e}, max |Δσ| {:.2e}",
                common::max_abs_diff(&layer.mean, &c.mean),
                common::max_abs_diff(&sqrt_all(&layer.variance), &c.std)
            );
            assert_all_close(
                &format!("{what} engine mean"),
                &layer.mean,
                &c.mean,
                ENGINE_TOL,
            );
            assert_all_close(
                &format!("{what} engine std"),
                &sqrt_all(&layer.variance),
                &c.std,
                ENGINE_TOL,
            );
        }
    }
}

#[test]
fn lml_matches_sklearn_at_the_start() {
    for c in &load::<FitCase>("gp_fit.json") {
        let data = TrainingSet::new(c.points.clone(), c.targets.clone()).expect("finite");
        let h = with_mean(c.start, 0.0);
        let engine = GpModel::fit(&data, h)
            .expect("fits")
            .log_marginal_likelihood();
        let (grad_lml, _) = gp::lml_and_gradient(&data, h).expect("evaluates");
        let n = c.points.len();
        let refv =
            reference::log_marginal_likelihood(&c.points, &c.targets, &vec![1.0; n], ref_hyper(&h))
                .expect("fits");
        let tol = 1e-9 * c.start_lml.abs().max(1.0);
        for (name, v) in [
            ("engine", engine),
            ("engine gradient path", grad_lml),
            ("reference", refv),
        ] {
            assert!(
                (v - c.start_lml).abs() <= tol,
                "seed {}: {name} LML {v}, sklearn {}",
                c.seed,
                c.start_lml
            );
        }
    }
}

#[test]
fn fitted_lml_is_no_worse_than_sklearn() {
    for c in &load::<FitCase>("gp_fit.json") {
        let data = TrainingSet::new(c.points.clone(), c.targets.clone()).expect("finite");
        let r =
            gp::fit_hyper(&data, with_mean(c.start, 0.0), HyperBounds::default()).expect("fits");
        // The LML of scikit-learn's optimum, evaluated here, must equal what it reported.
        let at_sklearn = GpModel::fit(&data, with_mean(c.sklearn, 0.0))
            .expect("fits")
            .log_marginal_likelihood();
        assert!(
            (at_sklearn - c.sklearn_lml).abs() <= 1e-9 * c.sklearn_lml.abs().max(1.0),
            "seed {}: LML at sklearn's optimum {at_sklearn}, sklearn says {}",
            c.seed,
            c.sklearn_lml
        );
        println!(
            "seed {} ({} obs): amg LML {:.9} (S {:.5}, L {:.5}, N {:.5}), sklearn {:.9} (S {:.5}, L {:.5}, N {:.5})",
            c.seed,
            c.points.len(),
            r.lml,
            r.hyper.signal_var,
            r.hyper.length_scale,
            r.hyper.noise_var,
            c.sklearn_lml,
            c.sklearn.signal_var,
            c.sklearn.length_scale,
            c.sklearn.noise_var
        );
        assert!(
            r.lml >= c.sklearn_lml - 1e-6,
            "seed {}: amg reached {}, sklearn {}",
            c.seed,
            r.lml,
            c.sklearn_lml
        );
    }
}

/// The space-time fixture: both time kernels, 1 to 500 answers.
fn spacetime_cases() -> Vec<SpaceTimeCase> {
    let cases: Vec<SpaceTimeCase> = load("gp_spacetime.json");
    use amg_engine::kernel::TimeKernel;
    for tk in [TimeKernel::Gaussian, TimeKernel::Exponential] {
        let sizes: Vec<usize> = cases
            .iter()
            .filter(|c| c.hyper.time_kernel == tk)
            .map(|c| c.points.len())
            .collect();
        assert!(
            sizes.contains(&1) && sizes.contains(&500),
            "{tk}: {sizes:?}"
        );
    }
    cases
}

#[test]
fn reference_matches_sklearn_in_space_time() {
    for c in &spacetime_cases() {
        let n = c.points.len();
        let f = reference::fit_timed(
            &c.points,
            &c.times,
            &c.targets,
            &vec![1.0; n],
            ref_hyper(&c.hyper),
        )
        .expect("fits");
        let g = &c.grid;
        let (mean, var) = f.predict_grid_at(g.width, g.height, g.resolution, g.origin, c.at);
        let what = format!("seed {} ({n} answers, {})", c.seed, c.hyper.time_kernel);
        println!(
            "{what}: reference max |Δμ| {:.2e}, max |Δσ| {:.2e}",
            common::max_abs_diff(&mean, &c.mean),
            common::max_abs_diff(&sqrt_all(&var), &c.std)
        );
        assert_all_close(&format!("{what} mean"), &mean, &c.mean, REFERENCE_TOL);
        assert_all_close(
            &format!("{what} std"),
            &sqrt_all(&var),
            &c.std,
            REFERENCE_TOL,
        );
    }
}

#[test]
fn engine_matches_sklearn_in_space_time() {
    for c in &spacetime_cases() {
        let n = c.points.len();
        let data = TrainingSet::with_times(
            c.points.clone(),
            c.targets.clone(),
            vec![1.0; n],
            c.times.clone(),
        )
        .expect("finite");
        let mut model = GpModel::fit(&data, c.hyper).expect("fits");
        model.set_at(c.at).expect("finite time");
        let g = &c.grid;
        let grid = GridSpec::new(g.width, g.height, g.resolution, g.origin).expect("grid");
        for mode in [PredictMode::default(), PredictMode::Exact] {
            let layer = model.predict_grid(&grid, mode, None).expect("predicts");
            let what = format!(
                "seed {} ({n} answers, {}, {mode:?})",
                c.seed, c.hyper.time_kernel
            );
            println!(
                "{what}: engine max |Δμ| {:.2e}, max |Δσ| {:.2e}, {:.1} answers a tile",
                common::max_abs_diff(&layer.mean, &c.mean),
                common::max_abs_diff(&sqrt_all(&layer.variance), &c.std),
                layer.mean_neighbours
            );
            assert_all_close(&format!("{what} mean"), &layer.mean, &c.mean, ENGINE_TOL);
            assert_all_close(
                &format!("{what} std"),
                &sqrt_all(&layer.variance),
                &c.std,
                ENGINE_TOL,
            );
        }
        // One point at a time agrees with the grid (the exact posterior).
        let q = [
            g.origin[0] + 0.5 * g.resolution,
            g.origin[1] + 0.5 * g.resolution,
        ];
        let (mu, var) = model.predict_point(q).unwrap();
        let last = (g.height - 1) * g.width;
        assert!(
            (mu - c.mean[last]).abs() < ENGINE_TOL,
            "point mean {mu} vs {}",
            c.mean[last]
        );
        assert!((var.sqrt() - c.std[last]).abs() < ENGINE_TOL);
    }
}
