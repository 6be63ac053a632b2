//! Reference Gaussian-process regression with an RBF kernel in space and a time factor:
//! the fit by Cholesky (nalgebra), the exact posterior mean and variance at every cell
//! centre at one time, and the log marginal likelihood.
//!
//! `k((a,s),(b,t)) = σf²·exp(−|a−b|²/(2ℓ²))·kt(s−t)` with `kt = 1` (static),
//! `exp(−Δt²/(2ℓt²))` (Gaussian) or `exp(−|Δt|/ℓt)` (exponential); fit `K + diag(σn²/wᵢ) = LLᵀ`, `α = (K + diag)⁻¹(y − m)`;
//! predict `μ = m + k*ᵀα`, `σ² = σf² − |L⁻¹k*|²`, clamped at 0.
//!
//! Jitter policy (the same as the engine's): each diagonal noise term is at least
//! [`MIN_RELATIVE_NOISE`]`·σf²`, so duplicate points with zero noise still factor.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use rayon::prelude::*;

/// The smallest noise variance, relative to σf², put on the diagonal of `K`. Below it a
/// duplicate observation point makes `K` singular to working precision.
pub const MIN_RELATIVE_NOISE: f64 = 1e-8;

/// The time factor of the kernel, with its time scale ℓt in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Time {
    /// `kt = 1`.
    #[default]
    Static,
    /// `kt = exp(−Δt²/(2ℓt²))`.
    Gaussian(f64),
    /// `kt = exp(−|Δt|/ℓt)`.
    Exponential(f64),
}

impl Time {
    /// `kt(dt)`.
    pub fn factor(&self, dt: f64) -> f64 {
        match *self {
            Time::Static => 1.0,
            Time::Gaussian(l) => (-(dt * dt) / (2.0 * l * l)).exp(),
            Time::Exponential(l) => (-dt.abs() / l).exp(),
        }
    }
}

/// Hyperparameters: σf² (`signal_var`), ℓ (`length_scale`, metres), σn² (`noise_var`), the
/// prior mean m and the time factor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hyper {
    /// σf², the prior variance of the latent field.
    pub signal_var: f64,
    /// ℓ, metres.
    pub length_scale: f64,
    /// σn², the noise variance of one observation of weight 1.
    pub noise_var: f64,
    /// m, the prior mean.
    pub prior_mean: f64,
    /// The time factor.
    pub time: Time,
}

/// The kernel value for two points at times `ta` and `tb`.
pub fn kernel(h: &Hyper, a: [f64; 2], ta: f64, b: [f64; 2], tb: f64) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    h.signal_var
        * (-(dx * dx + dy * dy) / (2.0 * h.length_scale * h.length_scale)).exp()
        * h.time.factor(ta - tb)
}

/// A fitted model.
#[derive(Debug, Clone)]
pub struct Fitted {
    points: Vec<[f64; 2]>,
    times: Vec<f64>,
    alpha: DVector<f64>,
    chol: Cholesky<f64, Dyn>,
    hyper: Hyper,
}

fn noise_terms(h: &Hyper, weights: &[f64]) -> Vec<f64> {
    weights
        .iter()
        .map(|w| (h.noise_var / w).max(MIN_RELATIVE_NOISE * h.signal_var))
        .collect()
}

fn covariance(points: &[[f64; 2]], times: &[f64], weights: &[f64], h: &Hyper) -> DMatrix<f64> {
    let n = points.len();
    let noise = noise_terms(h, weights);
    DMatrix::from_fn(n, n, |i, j| {
        kernel(h, points[i], times[i], points[j], times[j]) + if i == j { noise[i] } else { 0.0 }
    })
}

/// Fits the model to `targets` at `points`, each with a `weight` (the noise variance of
/// point i is σn²/wᵢ), every point at time 0. Fails with a message if the covariance does
/// not factor.
pub fn fit(
    points: &[[f64; 2]],
    targets: &[f64],
    weights: &[f64],
    hyper: Hyper,
) -> Result<Fitted, String> {
    fit_timed(points, &vec![0.0; points.len()], targets, weights, hyper)
}

/// [`fit`] with a time (seconds) for every point.
pub fn fit_timed(
    points: &[[f64; 2]],
    times: &[f64],
    targets: &[f64],
    weights: &[f64],
    hyper: Hyper,
) -> Result<Fitted, String> {
    assert_eq!(points.len(), targets.len());
    assert_eq!(points.len(), weights.len());
    assert_eq!(points.len(), times.len());
    let a = covariance(points, times, weights, &hyper);
    let chol = Cholesky::new(a).ok_or("covariance is not positive definite")?;
    let resid = DVector::from_iterator(targets.len(), targets.iter().map(|y| y - hyper.prior_mean));
    let alpha = chol.solve(&resid);
    Ok(Fitted {
        points: points.to_vec(),
        times: times.to_vec(),
        alpha,
        chol,
        hyper,
    })
}

impl Fitted {
    /// The weights α = (K + diag)⁻¹(y − m).
    pub fn alpha(&self) -> &[f64] {
        self.alpha.as_slice()
    }

    /// Posterior mean and variance at one point, at time 0.
    pub fn predict(&self, q: [f64; 2]) -> (f64, f64) {
        self.predict_at(q, 0.0)
    }

    /// Posterior mean and variance at one point at time `t`.
    pub fn predict_at(&self, q: [f64; 2], t: f64) -> (f64, f64) {
        let n = self.points.len();
        let ks = DVector::from_iterator(
            n,
            self.points
                .iter()
                .zip(&self.times)
                .map(|(p, tp)| kernel(&self.hyper, q, t, *p, *tp)),
        );
        let mean = self.hyper.prior_mean + ks.dot(&self.alpha);
        let v = self
            .chol
            .l_dirty()
            .solve_lower_triangular(&ks)
            .expect("the Cholesky factor has a positive diagonal");
        let var = (self.hyper.signal_var - v.dot(&v)).max(0.0);
        (mean, var)
    }

    /// Posterior mean and variance at every cell centre of a `width × height` grid of
    /// `res`-metre cells with lower-left corner `origin`, row 0 at the top; row-major; at
    /// time 0.
    pub fn predict_grid(
        &self,
        width: usize,
        height: usize,
        res: f64,
        origin: [f64; 2],
    ) -> (Vec<f64>, Vec<f64>) {
        self.predict_grid_at(width, height, res, origin, 0.0)
    }

    /// [`Fitted::predict_grid`] at time `t`.
    pub fn predict_grid_at(
        &self,
        width: usize,
        height: usize,
        res: f64,
        origin: [f64; 2],
        t: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let rows: Vec<Vec<(f64, f64)>> = (0..height)
            .into_par_iter()
            .map(|r| {
                let y = origin[1] + ((height - 1 - r) as f64 + 0.5) * res;
                (0..width)
                    .map(|c| self.predict_at([origin[0] + (c as f64 + 0.5) * res, y], t))
                    .collect()
            })
            .collect();
        rows.into_iter().flatten().unzip()
    }
}

/// The log marginal likelihood `−½(y−m)ᵀα − Σ log Lᵢᵢ − n/2·log 2π`, every point at time 0.
pub fn log_marginal_likelihood(
    points: &[[f64; 2]],
    targets: &[f64],
    weights: &[f64],
    hyper: Hyper,
) -> Result<f64, String> {
    log_marginal_likelihood_timed(points, &vec![0.0; points.len()], targets, weights, hyper)
}

/// [`log_marginal_likelihood`] with a time for every point.
pub fn log_marginal_likelihood_timed(
    points: &[[f64; 2]],
    times: &[f64],
    targets: &[f64],
    weights: &[f64],
    hyper: Hyper,
) -> Result<f64, String> {
    let f = fit_timed(points, times, targets, weights, hyper)?;
    let n = targets.len() as f64;
    let fit_term: f64 = targets
        .iter()
        .zip(f.alpha.iter())
        .map(|(y, a)| (y - hyper.prior_mean) * a)
        .sum();
    let log_det: f64 = f.chol.l_dirty().diagonal().iter().map(|d| d.ln()).sum();
    Ok(-0.5 * fit_term - log_det - 0.5 * n * (2.0 * std::f64::consts::PI).ln())
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: Hyper = Hyper {
        signal_var: 1.0,
        length_scale: 1.5,
        noise_var: 0.1,
        prior_mean: 0.0,
        time: Time::Static,
    };

    #[test]
    fn one_point_posterior_matches_closed_form() {
        let f = fit(&[[0.0, 0.0]], &[1.0], &[1.0], H).unwrap();
        let (m, v) = f.predict([0.0, 0.0]);
        assert!((m - 1.0 / 1.1).abs() < 1e-15);
        assert!((v - (1.0 - 1.0 / 1.1)).abs() < 1e-15);
        let (m, v) = f.predict([100.0, 0.0]);
        assert_eq!(m, 0.0);
        assert!((v - 1.0).abs() < 1e-15);
    }

    #[test]
    fn lml_of_one_point_matches_closed_form() {
        let lml = log_marginal_likelihood(&[[0.0, 0.0]], &[0.5], &[1.0], H).unwrap();
        let s2: f64 = 1.1;
        let expected = -0.5 * 0.25 / s2 - 0.5 * s2.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        assert!((lml - expected).abs() < 1e-14);
    }

    #[test]
    fn duplicate_points_with_zero_noise_factor() {
        let h = Hyper {
            noise_var: 0.0,
            ..H
        };
        let f = fit(&[[1.0, 1.0], [1.0, 1.0]], &[1.0, 1.0], &[1.0, 1.0], h).unwrap();
        let (m, _) = f.predict([1.0, 1.0]);
        assert!((m - 1.0).abs() < 1e-6);
    }
}
