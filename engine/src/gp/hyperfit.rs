//! Hyperparameters fitted by maximising the log marginal likelihood (LML).
//!
//! The optimiser works on `θ = (ln σf², ln ℓ, ln σn²)`, and `ln ℓt` under a time kernel
//! (the prior mean and the kind of time kernel stay as given),
//! with the analytic gradient `∂LML/∂θⱼ = ½ tr((ααᵀ − A⁻¹) ∂A/∂θⱼ)`, `A = K + diag`.
//! It is a projected L-BFGS (memory 10) with an Armijo backtracking line search inside
//! box bounds, the same bounds scikit-learn puts on its kernels by default (1e-5 … 1e5
//! for each of σf², ℓ, σn² and ℓt). It stops when the projected gradient is below 1e-9 in
//! every coordinate, or when ten steps in a row change the LML by less than 1e-13
//! relative, or after 300 iterations. It runs from the given start and from four more
//! (ℓ/4, 4ℓ, σn²/10, 10σn², and ℓt/4, 4ℓt under a time kernel), and keeps the best, since the LML of a GP can have several
//! local maxima.

use super::{GpHyper, GpModel, TrainingSet, factor};
use crate::{Error, Result};

/// Box bounds on the fitted hyperparameters (in their own units, not logs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HyperBounds {
    /// Bounds on σf².
    pub signal_var: (f64, f64),
    /// Bounds on ℓ, metres.
    pub length_scale: (f64, f64),
    /// Bounds on σn².
    pub noise_var: (f64, f64),
    /// Bounds on ℓt, seconds (fitted under a time kernel only).
    pub time_scale: (f64, f64),
}

impl Default for HyperBounds {
    /// scikit-learn's default kernel bounds, so that a fit here and one there search the
    /// same space.
    fn default() -> Self {
        HyperBounds {
            signal_var: (1e-5, 1e5),
            length_scale: (1e-5, 1e5),
            noise_var: (1e-5, 1e5),
            time_scale: (1e-5, 1e5),
        }
    }
}

impl HyperBounds {
    /// The bounds of `(σf², ℓ, σn², ℓt)`, θ's order.
    fn pairs(&self) -> [(f64, f64); 4] {
        [
            self.signal_var,
            self.length_scale,
            self.noise_var,
            self.time_scale,
        ]
    }
}

/// The result of [`fit_hyper`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FitReport {
    /// The best hyperparameters found.
    pub hyper: GpHyper,
    /// Their log marginal likelihood.
    pub lml: f64,
    /// LML evaluations, over all starts.
    pub evaluations: usize,
}

/// θ of the first `N` coordinates `(ln σf², ln ℓ, ln σn², ln ℓt)`.
fn to_theta<const N: usize>(h: &GpHyper) -> [f64; N] {
    let all = [
        h.signal_var.ln(),
        h.length_scale.ln(),
        h.noise_var.ln(),
        h.time_scale.ln(),
    ];
    std::array::from_fn(|i| all[i])
}

/// The hyperparameters at θ, the others (prior mean, time kernel, and ℓt when N = 3) from
/// `base`.
fn from_theta<const N: usize>(t: &[f64; N], base: &GpHyper) -> GpHyper {
    GpHyper {
        signal_var: t[0].exp(),
        length_scale: t[1].exp(),
        noise_var: t[2].exp(),
        time_scale: if N > 3 { t[3].exp() } else { base.time_scale },
        ..*base
    }
}

/// The LML and its gradient with respect to `(ln σf², ln ℓ, ln σn², ln ℓt)` (the last 0
/// under the static kernel).
pub fn lml_and_gradient(data: &TrainingSet, hyper: GpHyper) -> Result<(f64, [f64; 4])> {
    hyper.validate()?;
    data.check_times(hyper.time_kernel)?;
    let (llt, jitter) = factor(data, &hyper)?;
    let n = data.len();
    let mut rhs = faer::Mat::from_fn(n, 1, |i, _| data.targets[i] - hyper.prior_mean);
    use faer::linalg::solvers::{DenseSolveCore, Solve};
    llt.solve_in_place(rhs.as_mut());
    let alpha: Vec<f64> = (0..n).map(|i| rhs[(i, 0)]).collect();
    let inv = llt.inverse();
    crate::simd::clear_upper_vector_state();
    let l = llt.L();
    let fit: f64 = data
        .targets
        .iter()
        .zip(&alpha)
        .map(|(y, a)| (y - hyper.prior_mean) * a)
        .sum();
    let log_det_half: f64 = (0..n).map(|i| l[(i, i)].ln()).sum();
    let lml = -0.5 * fit - log_det_half - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();

    let k = hyper.kernel();
    let inv_l2 = 1.0 / (hyper.length_scale * hyper.length_scale);
    let floor = super::MIN_RELATIVE_NOISE * hyper.signal_var;
    let (mut gs, mut gl, mut gn, mut gt) = (0.0, 0.0, 0.0, 0.0);
    let p = &data.points;
    let times = data.times();
    let (tk, ts) = (hyper.time_kernel, hyper.time_scale);
    for j in 0..n {
        for i in 0..n {
            let w = alpha[i] * alpha[j] - 0.5 * (inv[(i, j)] + inv[(j, i)]);
            let dx = p[i][0] - p[j][0];
            let dy = p[i][1] - p[j][1];
            let d2 = dx * dx + dy * dy;
            let ks = k.at_sq_dist(d2);
            let dt = times[i] - times[j];
            let kf = ks * tk.factor(dt, ts);
            gs += w * kf;
            gl += w * kf * d2 * inv_l2;
            if tk.is_timed() {
                gt += w * ks * tk.dfactor_dlog_scale(dt, ts);
            }
        }
        let noise = hyper.noise_var / data.weights[j];
        if noise > floor && jitter == 0.0 {
            gn += (alpha[j] * alpha[j] - inv[(j, j)]) * noise;
        }
    }
    Ok((lml, [0.5 * gs, 0.5 * gl, 0.5 * gn, 0.5 * gt]))
}

/// An objective: value and gradient at a point.
type Objective<'a, const N: usize> = dyn FnMut(&[f64; N]) -> Result<(f64, [f64; N])> + 'a;

/// One projected L-BFGS run maximising `f` from `x0` inside `[lo, hi]`.
fn maximise<const N: usize>(
    f: &mut Objective<'_, N>,
    x0: [f64; N],
    lo: [f64; N],
    hi: [f64; N],
) -> Result<([f64; N], f64)> {
    const MEMORY: usize = 10;
    const MAX_ITER: usize = 300;
    let clamp = |x: [f64; N]| std::array::from_fn::<f64, N, _>(|i| x[i].clamp(lo[i], hi[i]));
    let dot = |a: &[f64; N], b: &[f64; N]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    // Minimise φ = −LML.
    let mut eval = |x: &[f64; N]| -> Result<(f64, [f64; N])> {
        let (v, g) = f(x)?;
        Ok((-v, g.map(|x| -x)))
    };
    let mut x = clamp(x0);
    let (mut fx, mut g) = eval(&x)?;
    let mut hist: Vec<([f64; N], [f64; N])> = Vec::new();
    let mut flat_steps = 0;
    for _ in 0..MAX_ITER {
        let active = |i: usize, g: &[f64; N], x: &[f64; N]| {
            (x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0)
        };
        let pg: [f64; N] = std::array::from_fn(|i| if active(i, &g, &x) { 0.0 } else { g[i] });
        if pg.iter().all(|v| v.abs() < 1e-9) {
            break;
        }
        // Two-loop recursion on the free coordinates.
        let mut q = pg;
        let mut a = Vec::with_capacity(hist.len());
        for (s, y) in hist.iter().rev() {
            let rho = 1.0 / dot(s, y);
            let ai = rho * dot(s, &q);
            for i in 0..N {
                q[i] -= ai * y[i];
            }
            a.push((ai, rho));
        }
        if let Some((s, y)) = hist.last() {
            let gamma = dot(s, y) / dot(y, y);
            q.iter_mut().for_each(|v| *v *= gamma);
        }
        for ((s, y), (ai, rho)) in hist.iter().zip(a.iter().rev()) {
            let b = rho * dot(y, &q);
            for i in 0..N {
                q[i] += s[i] * (ai - b);
            }
        }
        let mut d: [f64; N] = std::array::from_fn(|i| if pg[i] == 0.0 { 0.0 } else { -q[i] });
        if dot(&d, &pg) >= 0.0 {
            d = pg.map(|v| -v);
            hist.clear();
        }
        // The first step moves at most one unit in log space.
        let dmax = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut t = if hist.is_empty() {
            (1.0 / dmax).min(1.0)
        } else {
            1.0
        };
        let mut accepted = None;
        for _ in 0..50 {
            let xn = clamp(std::array::from_fn(|i| x[i] + t * d[i]));
            let step: [f64; N] = std::array::from_fn(|i| xn[i] - x[i]);
            if step.iter().all(|v| *v == 0.0) {
                break;
            }
            match eval(&xn) {
                Ok((fnew, gnew)) if fnew.is_finite() && fnew <= fx + 1e-4 * dot(&g, &step) => {
                    accepted = Some((xn, fnew, gnew, step));
                    break;
                }
                // A point where the covariance does not factor counts as a failed step.
                Ok(_) | Err(Error::Numerical(_)) => t *= 0.5,
                Err(e) => return Err(e),
            }
        }
        let Some((xn, fnew, gnew, s)) = accepted else {
            if hist.is_empty() {
                break;
            }
            hist.clear();
            continue;
        };
        let y: [f64; N] = std::array::from_fn(|i| gnew[i] - g[i]);
        if dot(&s, &y) > 1e-12 * dot(&y, &y).sqrt() * dot(&s, &s).sqrt() {
            hist.push((s, y));
            if hist.len() > MEMORY {
                hist.remove(0);
            }
        }
        flat_steps = if (fx - fnew).abs() <= 1e-13 * fx.abs().max(1.0) {
            flat_steps + 1
        } else {
            0
        };
        x = xn;
        fx = fnew;
        g = gnew;
        if flat_steps >= 10 {
            break;
        }
    }
    Ok((x, -fx))
}

/// Fits σf², ℓ and σn² (and ℓt under a time kernel) by maximising the LML from `start`
/// (see the module docs for the optimiser); the prior mean and the kind of time kernel
/// are kept as given.
pub fn fit_hyper(data: &TrainingSet, start: GpHyper, bounds: HyperBounds) -> Result<FitReport> {
    start.validate()?;
    if data.is_empty() {
        return Err(Error::NoObservations("the training set is empty".into()));
    }
    data.check_times(start.time_kernel)?;
    if start.time_kernel.is_timed() {
        fit_n::<4>(data, start, bounds)
    } else {
        fit_n::<3>(data, start, bounds)
    }
}

/// [`fit_hyper`] over the first `N` coordinates of θ.
fn fit_n<const N: usize>(
    data: &TrainingSet,
    start: GpHyper,
    bounds: HyperBounds,
) -> Result<FitReport> {
    let all_bounds = bounds.pairs();
    let bound_pairs: [(f64, f64); N] = std::array::from_fn(|i| all_bounds[i]);
    let names = [
        "signal variance",
        "length scale",
        "noise variance",
        "time scale",
    ];
    for (name, (a, b)) in names.iter().zip(bound_pairs) {
        if !(a > 0.0 && b >= a && b.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "bounds on the {name} must be 0 < low ≤ high, got ({a}, {b})"
            )));
        }
    }
    let lo = bound_pairs.map(|(a, _)| a.ln());
    let hi = bound_pairs.map(|(_, b)| b.ln());
    let mut evaluations = 0;
    let mut f = |t: &[f64; N]| {
        evaluations += 1;
        let (v, g) = lml_and_gradient(data, from_theta(t, &start))?;
        Ok((v, std::array::from_fn(|i| g[i])))
    };
    let noise0 = start.noise_var.max(bounds.noise_var.0);
    let s0 = GpHyper {
        noise_var: noise0,
        ..start
    };
    // (length-scale factor, noise factor, time-scale factor) of each start.
    let factors = [
        (1.0, 1.0, 1.0),
        (0.25, 1.0, 1.0),
        (4.0, 1.0, 1.0),
        (1.0, 0.1, 1.0),
        (1.0, 10.0, 1.0),
        (1.0, 1.0, 0.25),
        (1.0, 1.0, 4.0),
    ];
    let starts = factors
        .iter()
        .take(if N > 3 { 7 } else { 5 })
        .map(|&(l, n, t)| GpHyper {
            length_scale: s0.length_scale * l,
            noise_var: s0.noise_var * n,
            time_scale: s0.time_scale * t,
            ..s0
        });
    let mut best: Option<([f64; N], f64)> = None;
    for s in starts {
        let (x, v) = maximise(&mut f, to_theta(&s), lo, hi)?;
        if best.is_none_or(|(_, bv)| v > bv) {
            best = Some((x, v));
        }
    }
    let (x, _) = best.ok_or_else(|| Error::Numerical("no start could be evaluated".into()))?;
    let hyper = from_theta(&x, &start);
    // Report the LML of the model the caller will get.
    let lml = GpModel::fit(data, hyper)?.log_marginal_likelihood();
    Ok(FitReport {
        hyper,
        lml,
        evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::TimeKernel;

    fn data() -> TrainingSet {
        let pts: Vec<[f64; 2]> = (0..25)
            .map(|i| {
                [
                    (i % 5) as f64 * 1.7,
                    (i / 5) as f64 * 1.3 + 0.1 * (i % 3) as f64,
                ]
            })
            .collect();
        let y: Vec<f64> = pts
            .iter()
            .map(|p| (0.7 * p[0]).sin() * (0.4 * p[1]).cos())
            .collect();
        TrainingSet::new(pts, y).unwrap()
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let d = data();
        let h = GpHyper {
            signal_var: 0.8,
            length_scale: 1.9,
            noise_var: 0.03,
            prior_mean: 0.1,
            ..GpHyper::default()
        };
        check_gradient(&d, h);
        let timed = timed(&d);
        for tk in [TimeKernel::Gaussian, TimeKernel::Exponential] {
            check_gradient(
                &timed,
                GpHyper {
                    time_kernel: tk,
                    time_scale: 7.0,
                    ..h
                },
            );
        }
    }

    /// The training set with times 0, 1.5, 3, … (seconds).
    fn timed(d: &TrainingSet) -> TrainingSet {
        let times = (0..d.len()).map(|i| 1.5 * i as f64).collect();
        TrainingSet::with_times(
            d.points().to_vec(),
            d.targets().to_vec(),
            d.weights().to_vec(),
            times,
        )
        .unwrap()
    }

    fn check_gradient(d: &TrainingSet, h: GpHyper) {
        let (_, g) = lml_and_gradient(d, h).unwrap();
        let t = to_theta::<4>(&h);
        for i in 0..4 {
            let step = 1e-5;
            let mut tp = t;
            tp[i] += step;
            let mut tm = t;
            tm[i] -= step;
            let fp = lml_and_gradient(d, from_theta(&tp, &h)).unwrap().0;
            let fm = lml_and_gradient(d, from_theta(&tm, &h)).unwrap().0;
            let fd = (fp - fm) / (2.0 * step);
            assert!(
                (fd - g[i]).abs() < 1e-6 * (1.0 + g[i].abs()),
                "{}: coordinate {i}: fd {fd}, analytic {}",
                h.time_kernel,
                g[i]
            );
        }
    }

    #[test]
    fn fit_finds_a_stationary_point() {
        let d = data();
        check_stationary(&d, GpHyper::default());
        check_stationary(
            &timed(&d),
            GpHyper {
                time_kernel: TimeKernel::Gaussian,
                time_scale: 10.0,
                ..GpHyper::default()
            },
        );
    }

    fn check_stationary(d: &TrainingSet, start: GpHyper) {
        let r = fit_hyper(d, start, HyperBounds::default()).unwrap();
        let (v, g) = lml_and_gradient(d, r.hyper).unwrap();
        assert!((v - r.lml).abs() < 1e-9);
        // A coordinate at a bound may still have its gradient pointing out of the box.
        let t = to_theta::<4>(&r.hyper);
        let b = HyperBounds::default().pairs();
        let (lo, hi) = (b.map(|p| p.0.ln()), b.map(|p| p.1.ln()));
        let n = if start.time_kernel.is_timed() { 4 } else { 3 };
        for i in 0..n {
            let at_lo = (t[i] - lo[i]).abs() < 1e-9 && g[i] < 0.0;
            let at_hi = (t[i] - hi[i]).abs() < 1e-9 && g[i] > 0.0;
            assert!(
                at_lo || at_hi || g[i].abs() < 1e-5,
                "coordinate {i}: θ {}, gradient {}",
                t[i],
                g[i]
            );
        }
    }
}
