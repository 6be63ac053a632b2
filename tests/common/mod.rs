//! Helpers shared by the integration tests: named tolerances, a comparison that reports
//! the worst cell, and access to the shared external data.

#![allow(dead_code, unreachable_pub)]

use std::path::PathBuf;

/// The reference against scikit-learn: both are exact f64 GPs, so they differ by rounding.
pub const REFERENCE_TOL: f64 = 1e-9;
/// The engine against scikit-learn: the compact path is within its τ = 1e-6 by construction.
pub const ENGINE_TOL: f64 = 1e-6;

/// Fails unless every `actual[i]` is within `tol` of `expected[i]` (NaN fails), printing
/// the worst index, the values and their difference.
pub fn assert_all_close(what: &str, actual: &[f64], expected: &[f64], tol: f64) {
    assert_eq!(actual.len(), expected.len(), "{what}: lengths differ");
    let mut worst = (0usize, 0.0f64);
    for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
        let d = (a - e).abs();
        if d.is_nan() || d > worst.1 {
            worst = (i, if d.is_nan() { f64::INFINITY } else { d });
        }
    }
    let (i, d) = worst;
    assert!(
        d <= tol,
        "{what}: index {i}: actual {}, expected {}, difference {d:e} > tolerance {tol:e}",
        actual[i],
        expected[i]
    );
}

/// The reference's hyperparameters for the engine's, time factor included.
pub fn ref_hyper(h: &amg_engine::gp::GpHyper) -> amg_cpu_ref::rbf_predict::Hyper {
    use amg_cpu_ref::rbf_predict::{Hyper, Time};
    use amg_engine::kernel::TimeKernel;
    Hyper {
        signal_var: h.signal_var,
        length_scale: h.length_scale,
        noise_var: h.noise_var,
        prior_mean: h.prior_mean,
        time: match h.time_kernel {
            TimeKernel::Static => Time::Static,
            TimeKernel::Gaussian => Time::Gaussian(h.time_scale),
            TimeKernel::Exponential => Time::Exponential(h.time_scale),
        },
    }
}

/// The largest absolute difference (NaN counts as infinite).
pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = (x - y).abs();
            if d.is_nan() { f64::INFINITY } else { d }
        })
        .fold(0.0, f64::max)
}

/// Whether external data and oracles are required (`AMG_REQUIRE_DATA=1`, which the
/// test command sets): a test that lacks them then fails instead of skipping.
pub fn data_required() -> bool {
    std::env::var("AMG_REQUIRE_DATA").is_ok_and(|v| v == "1")
}

/// Skips (printing `reason`) or, when external data are required, fails.
fn skip_or_fail(reason: String) {
    assert!(!data_required(), "AMG_REQUIRE_DATA=1 but {reason}");
    println!("skipped: {reason}");
}

/// `../shared/data/<sub>` beside the project, or `None` (with a printed reason) when
/// absent; a failure when absent under `AMG_REQUIRE_DATA=1`.
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if p.exists() {
        Some(p)
    } else {
        skip_or_fail(format!(
            "{} is absent (the shared data folder is not beside the project)",
            p.display()
        ));
        None
    }
}

/// The Python with the outside readers (Pillow, NumPy) that the test command installs in
/// a venv of its own and names in `AMG_PYTHON`; `None` (printed) when it is not set, a
/// failure then under `AMG_REQUIRE_DATA=1`.
pub fn oracle_python() -> Option<PathBuf> {
    match std::env::var_os("AMG_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            skip_or_fail("AMG_PYTHON (a Python with Pillow and NumPy) is not set".into());
            None
        }
    }
}

/// The path of a committed fixture.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// A seeded xorshift generator of u64s (no crate needed, the same on every machine).
pub fn xorshift(seed: u64) -> impl FnMut() -> u64 {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    }
}

/// Runs the `amg` binary.
pub fn amg(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_amg"))
        .args(args)
        .output()
        .expect("amg runs")
}

/// The standard error of a run, as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `amg` and expects success.
pub fn ok(args: &[&str]) -> std::process::Output {
    let o = amg(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    o
}

/// Runs `amg` and expects exit code 1 (not a panic) with every fragment in the message.
pub fn fails_with(args: &[&str], fragments: &[&str]) {
    let o = amg(args);
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "exit code for {args:?}; stderr: {err}"
    );
    assert!(!err.contains("panicked"), "panic for {args:?}: {err}");
    for f in fragments {
        assert!(err.contains(f), "stderr for {args:?} lacks {f:?}: {err}");
    }
}

/// f32 on the device against the f64 reference: mean and variance, absolute, σf² = 1.
pub const GPU_GP_TOL: f64 = 1e-4;
/// The device field against f64 Dijkstra, relative.
pub const GPU_FIELD_TOL: f64 = 1e-5;

/// A device of the test's own (poisoned outputs, as the shared one), for tests that change
/// its limits or watch its buffer pool; `None` where the shared one is (reason printed).
pub fn own_gpu() -> Option<amg_engine::gpu::Gpu> {
    gpu()?;
    let mut g = amg_engine::gpu::Gpu::open(true).ok()??;
    g.set_poison(true);
    Some(g)
}

/// The device the GPU tests share (opened once per test binary, software adapters
/// included, outputs poisoned before every kernel), or `None` with the reason printed.
/// With `AMG_REQUIRE_GPU=1` a missing adapter fails the test instead.
pub fn gpu() -> Option<&'static amg_engine::gpu::Gpu> {
    use std::sync::OnceLock;
    static GPU: OnceLock<Option<amg_engine::gpu::Gpu>> = OnceLock::new();
    let g = GPU.get_or_init(|| match amg_engine::gpu::Gpu::open(true) {
        Ok(Some(mut g)) => {
            g.set_poison(true);
            eprintln!(
                "GPU tests on {} ({}, {})",
                g.adapter().name,
                g.adapter().backend,
                g.adapter().device_type
            );
            Some(g)
        }
        Ok(None) => None,
        Err(e) => {
            eprintln!("opening the GPU failed: {e}");
            None
        }
    });
    if g.is_none() {
        let required = std::env::var("AMG_REQUIRE_GPU").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "AMG_REQUIRE_GPU=1 but wgpu finds no adapter (install mesa-vulkan-drivers)"
        );
        eprintln!(
            "skipping a GPU test: wgpu finds no adapter (set AMG_REQUIRE_GPU=1 to require one)"
        );
    }
    g.as_ref()
}

/// Traversal weights of a cost map's cells for the reference planner (infinite = blocked).
pub fn traversal_weights(costs: &[u8], params: &amg_engine::plan::PlanParams) -> Vec<f64> {
    costs
        .iter()
        .map(|c| params.weight(*c).unwrap_or(f64::INFINITY))
        .collect()
}

/// The reference planner's view of a cost map under `params` (it owns the weights that
/// [`Reference::grid`] lends).
pub struct Reference {
    weights: Vec<f64>,
    spec: amg_engine::GridSpec,
    corner_cutting: bool,
}

impl Reference {
    pub fn new(map: &amg_engine::costmap::CostMap, params: &amg_engine::plan::PlanParams) -> Self {
        Reference {
            weights: traversal_weights(map.data(), params),
            spec: *map.spec(),
            corner_cutting: params.corner_cutting,
        }
    }

    pub fn grid(&self) -> amg_cpu_ref::path_field::Grid<'_> {
        amg_cpu_ref::path_field::Grid {
            width: self.spec.width(),
            height: self.spec.height(),
            resolution: self.spec.resolution(),
            weights: &self.weights,
            corner_cutting: self.corner_cutting,
        }
    }
}

/// Checks a route: 8-connected, no blocked cell, no cut corner unless allowed.
/// `n` random costs, about `blocked_pct` % of them lethal, the rest 0 … 252.
#[allow(dead_code, reason = "each test uses what it needs")]
pub fn random_costs(r: &mut impl FnMut() -> u64, n: usize, blocked_pct: u64) -> Vec<u8> {
    (0..n)
        .map(|_| {
            if r() % 100 < blocked_pct {
                amg_engine::costmap::LETHAL
            } else {
                (r() % 253) as u8
            }
        })
        .collect()
}

pub fn check_route(
    cells: &[(usize, usize)],
    planner_costs: &[u8],
    w: usize,
    params: &amg_engine::plan::PlanParams,
    what: &str,
) {
    let passable = |(r, c): (usize, usize)| params.weight(planner_costs[r * w + c]).is_some();
    for &cell in cells {
        assert!(
            passable(cell),
            "{what}: the route crosses blocked cell {cell:?}"
        );
    }
    for pair in cells.windows(2) {
        let ((r0, c0), (r1, c1)) = (pair[0], pair[1]);
        let (dr, dc) = (r0.abs_diff(r1), c0.abs_diff(c1));
        assert!(
            dr <= 1 && dc <= 1 && dr + dc > 0,
            "{what}: {:?} → {:?} is not a step",
            pair[0],
            pair[1]
        );
        if dr == 1 && dc == 1 && !params.corner_cutting {
            assert!(
                passable((r0, c1)) && passable((r1, c0)),
                "{what}: {:?} → {:?} cuts a corner",
                pair[0],
                pair[1]
            );
        }
    }
}

/// A route's cost summed from its own steps by the planners' integer rule
/// (`StepUnits::step`, at the unit of the cost map's resolution and `params`): what its
/// reported `units` must equal. Panics at a step into a blocked cell.
pub fn route_units(
    cells: &[(usize, usize)],
    planner_costs: &[u8],
    w: usize,
    params: &amg_engine::plan::PlanParams,
    resolution: f64,
) -> u64 {
    let rule = amg_engine::plan::StepUnits::new(resolution, *params).expect("plan parameters");
    cells
        .windows(2)
        .map(|p| {
            let ((r0, c0), (r1, c1)) = (p[0], p[1]);
            let diagonal = r0 != r1 && c0 != c1;
            rule.step(
                planner_costs[r0 * w + c0],
                planner_costs[r1 * w + c1],
                diagonal,
            )
            .expect("a step into a blocked cell")
        })
        .sum()
}

/// A 40 m × 30 m yard of 0.5 m cells: a wall at x = 20 m from the bottom to y = 20 m, and
/// a closed 4 m box in the top-right corner (its inside cannot be reached).
pub fn write_yard(dir: &std::path::Path) -> PathBuf {
    let (w, h) = (80u32, 60u32);
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let wall = x == 40 && y >= 20;
        let box_edge =
            (x == 70 || x == 78) && y <= 8 || (y == 0 || y == 8) && (70..=78).contains(&x);
        image::Luma([if wall || box_edge { 0 } else { 254 }])
    });
    img.save(dir.join("yard.pgm")).expect("write yard.pgm");
    let yaml = dir.join("yard.yaml");
    std::fs::write(
        &yaml,
        "image: yard.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n",
    )
    .expect("write yard.yaml");
    yaml
}
