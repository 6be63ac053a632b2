//! A fitted model extended by one answer, and its oldest answer retired, each in O(n²)
//! rather than a refit's O(n³).
//!
//! **Extension.** `A' = [A k; kᵀ a]` (k the new answer's covariance with the others, a its
//! variance plus noise): the factor grows by one row, `L' = [L 0; lᵀ d]` with `l = L⁻¹k` and
//! `d = √s`, `s = a − lᵀl` the Schur complement. With `b = A⁻¹k = L⁻ᵀl`,
//! `B' = [B + bbᵀ/s, −b/s; −bᵀ/s, 1/s]`, and with `c = (r − kᵀα)/s` (r the new residual),
//! `α' = [α − c·b; c]`. At any prediction time the mean then moves by `c·k_post(q)` and the
//! variance by `−k_post(q)²/s`, where `k_post(q) = k*(q, new) − k*(q)ᵀb` is the posterior
//! covariance of a cell with the new answer ([`Extension`] carries b, c and s).
//!
//! **Retirement** of the oldest answer (index 0, `A = [a₁₁ a₂₁ᵀ; a₂₁ A₂₂]`): since
//! `A₂₂ = L₂₂L₂₂ᵀ + l₂₁l₂₁ᵀ`, the remaining factor is a rank-one *update* of L₂₂ by l₂₁
//! (not a downdate: no cancellation, so it is as stable as the factorisation itself), and
//! `B' = B₂₂ − B₂₁B₁₂/B₁₁`, `α' = α₂ − (α₁/B₁₁)·B₂₁`. Answers arrive in time order, so the
//! ones a time window retires are the oldest; a session refits from scratch when they are
//! not (an answer from the past arriving late), which keeps it equal to a batch fit.

use super::growing::Growing;
use super::{GpModel, noise_term, time_weights};
use crate::{Error, Result};
use faer::Mat;
use rayon::prelude::*;

/// What extending a model by one answer changed: enough to update a predicted layer
/// without re-predicting it (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Extension {
    /// `b = A⁻¹k`: over every answer before the new one, or (a local model's) over
    /// `support` alone, zero elsewhere.
    pub b: Vec<f64>,
    /// A local model's: the answers (indices, increasing) `b` is given over; `None`: every
    /// answer before the new one.
    pub support: Option<Vec<usize>>,
    /// `c = (r − kᵀα)/s`: the mean moves by `c·k_post`.
    pub c: f64,
    /// `s`, the new answer's variance given the others (plus its noise).
    pub s: f64,
}

impl GpModel {
    /// Adds one answer at `point`, time `t` (NaN for none under the static kernel), with
    /// target `target` and weight `weight`, extending the factor, the inverse and α by one
    /// row. Fails (leaving the model as it was) when the answer's Schur complement is not
    /// positive, which a refit's jitter policy handles.
    pub fn extend(
        &mut self,
        point: [f64; 2],
        t: f64,
        target: f64,
        weight: f64,
    ) -> Result<Extension> {
        let n = self.data.len();
        let h = self.hyper;
        if h.time_kernel.is_timed() && !t.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "an answer without time under the {} time kernel",
                h.time_kernel
            )));
        }
        if self.local.is_some() {
            return self.extend_local(point, t, target, weight);
        }
        let kernel = h.kernel();
        let k: Vec<f64> = (0..n)
            .map(|i| {
                kernel.eval(self.data.points[i], point) * h.time_factor(self.data.times[i] - t)
            })
            .collect();
        let noise = noise_term(&h, weight) + self.jitter;
        let a = h.signal_var + noise;
        // l = L⁻¹k, column-oriented forward substitution (each column's update a slice
        // operation, so that it runs in vector registers).
        let mut l = k.clone();
        for j in 0..n {
            let col = self.chol.col_as_slice(j);
            l[j] /= col[j];
            let (head, tail) = l.split_at_mut(j + 1);
            let lj = head[j];
            for (li, ci) in tail.iter_mut().zip(&col[j + 1..n]) {
                *li -= ci * lj;
            }
        }
        let s = a - l.iter().map(|v| v * v).sum::<f64>();
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::Numerical(format!(
                "the answer's variance given the others is {s:e}; refit"
            )));
        }
        // b = L⁻ᵀl, backward substitution along columns: each a dot product of a column
        // below its diagonal with what is solved, in four running sums.
        let mut b = l.clone();
        for j in (0..n).rev() {
            let col = self.chol.col_as_slice(j);
            let v = b[j] - dot(&col[j + 1..n], &b[j + 1..n]);
            b[j] = v / col[j];
        }
        let r = target - h.prior_mean;
        let c = (r - k.iter().zip(&self.alpha).map(|(x, y)| x * y).sum::<f64>()) / s;
        let d = s.sqrt();
        // In place: the factor gains a row, the inverse a rank-one term and a row and a
        // column (room for 64 more answers is kept, so that an answer copies nothing).
        let cap = (n + 1).next_multiple_of(64);
        if n.is_multiple_of(64) {
            // The room grows: two new cap² buffers before the old ones go.
            crate::memory::check_answers(
                format!("the GP's factor and inverse for {} answers", n + 1),
                2 * 8 * (cap as u128).pow(2),
            )?;
        }
        self.chol.reserve(cap, cap);
        self.inverse.reserve(cap, cap);
        self.chol
            .resize_with(n + 1, n + 1, |i, j| match (i < n, j < n) {
                (false, true) => l[j],
                (false, false) => d,
                _ => 0.0,
            });
        let inv_s = 1.0 / s;
        rank_one(&mut self.inverse, &b, &b, |v, bb| v + bb * inv_s);
        self.inverse
            .resize_with(n + 1, n + 1, |i, j| match (i < n, j < n) {
                (true, false) => -b[i] * inv_s,
                (false, true) => -b[j] * inv_s,
                _ => inv_s,
            });
        for (ai, bi) in self.alpha.iter_mut().zip(&b) {
            *ai -= c * bi;
        }
        self.alpha.push(c);
        self.log_det_half += d.ln();
        self.min_noise = self.min_noise.min(noise);
        self.data.push(point, target, weight, t);
        self.time_weights.push(h.time_factor(self.at - t));
        Ok(Extension {
            b,
            support: None,
            c,
            s,
        })
    }

    /// Makes a local model's growing system, once, and lets go of its fit's factor and
    /// selected inverse (a grown model's prediction fits again).
    fn start_growing(&mut self) -> Result<()> {
        if self.growing.is_none() {
            let h = self.hyper;
            self.growing = Some(Box::new(Growing::new(&self.data, &h, &self.alpha)?));
            if let Some(fit) = &self.local {
                self.local = Some(std::sync::Arc::new(fit.without_factor()));
            }
        }
        Ok(())
    }

    /// [`GpModel::extend`] for a local model, by [`super::growing`].
    fn extend_local(
        &mut self,
        point: [f64; 2],
        t: f64,
        target: f64,
        weight: f64,
    ) -> Result<Extension> {
        let h = self.hyper;
        self.start_growing()?;
        let g = self.growing.as_mut().expect("made above");
        let ext = g.extend(
            &mut self.data,
            &mut self.alpha,
            &h,
            point,
            t,
            target,
            weight,
            self.min_noise,
        )?;
        self.min_noise = self.min_noise.min(noise_term(&h, weight));
        self.time_weights.push(h.time_factor(self.at - t));
        Ok(ext)
    }

    /// Adds a block of answers to a local model at once (a chunk handed to a live session),
    /// each `(point, time, target, weight)`: α̃ by one local solve over the answers near
    /// the block ([`super::growing`]), its mean within the grown model's bound. The
    /// variance is not followed: a layer updated from this model must leave its variance
    /// stale (`Backend::predict_mean`). Fails on a dense model (extend it answer by answer)
    /// and, under a time kernel, on an answer without a time.
    pub fn extend_block(&mut self, block: &[super::BlockAnswer]) -> Result<()> {
        let h = self.hyper;
        if self.local.is_none() {
            return Err(Error::InvalidArgument(
                "a block of answers extends a local model only".into(),
            ));
        }
        if h.time_kernel.is_timed() && block.iter().any(|a| !a.1.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "an answer without time under the {} time kernel",
                h.time_kernel
            )));
        }
        self.start_growing()?;
        let g = self.growing.as_mut().expect("made above");
        g.extend_block(&mut self.data, &mut self.alpha, &h, block);
        for &(_, t, _, w) in block {
            self.min_noise = self.min_noise.min(noise_term(&h, w));
            self.time_weights.push(h.time_factor(self.at - t));
        }
        Ok(())
    }

    /// Removes the oldest answer (the first of the training set): from the dense model by
    /// a rank-one update of the factor, from a local one by [`super::growing`]. Returns the
    /// bound of [`GpModel::retire_bound`] on how far that moves the posterior (for a local
    /// model from its solve of `Ã⁻¹e₁`, within the solve's residual). Fails on a model of
    /// one answer (nothing would be left to predict with).
    pub fn retire_oldest(&mut self) -> Result<[f64; 2]> {
        let n = self.data.len();
        if n < 2 {
            return Err(Error::InvalidArgument(
                "cannot retire the only answer of a model".into(),
            ));
        }
        if self.local.is_some() {
            let h = self.hyper;
            self.start_growing()?;
            let a0 = self.alpha[0];
            let g = self.growing.as_mut().expect("made above");
            let z = g.retire_oldest(&mut self.data, &mut self.alpha, &h)?;
            let z0 = z
                .iter()
                .find(|(i, _)| *i == 0)
                .map_or(f64::NAN, |(_, v)| *v);
            let b = h.signal_var
                * z.iter()
                    .map(|(i, v)| v.abs() * self.time_weights[*i])
                    .sum::<f64>();
            self.time_weights.remove_first();
            return Ok([b * a0.abs() / z0, b * b / z0]);
        }
        let (bm, bv) = self.retire_bound(0);
        // In place, one pass each: both matrices lose their first row and column (each
        // column moves one to the left and one up) as L₂₂ is updated by x = l₂₁ and B₂₂ by
        // −B₂₁B₁₂/B₁₁.
        let m = n - 1;
        let mut x: Vec<f64> = (1..n).map(|i| self.chol[(i, 0)]).collect();
        let b21: Vec<f64> = (1..n).map(|i| self.inverse[(i, 0)]).collect();
        let b12: Vec<f64> = (1..n).map(|j| self.inverse[(0, j)]).collect();
        let b11 = self.inverse[(0, 0)];
        for k in 0..m {
            // Column k of L₂₂: old column k + 1 from its diagonal down (above it both are
            // the zeros of a lower factor), rotated, written straight into column k.
            let (dst, src) = columns(&mut self.chol, k);
            let lkk = src[k + 1];
            let r = lkk.hypot(x[k]);
            // The rotation (c, s) = (r, x_k)/l_kk, its 1/c taken once: no division in the
            // O(n²) sweep.
            let (c, s, inv_c) = (r / lkk, x[k] / lkk, lkk / r);
            dst[k] = r;
            for ((di, &si), xi) in dst[k + 1..m]
                .iter_mut()
                .zip(&src[k + 2..n])
                .zip(&mut x[k + 1..m])
            {
                let v = (si + s * *xi) * inv_c;
                *di = v;
                *xi = c * *xi - s * v;
            }
        }
        self.chol.truncate(m, m);
        for (j, &bj) in b12.iter().enumerate() {
            let f = bj / b11;
            let (dst, src) = columns(&mut self.inverse, j);
            for ((t, v), bi) in dst[..m].iter_mut().zip(&src[1..n]).zip(&b21) {
                *t = v - bi * f;
            }
        }
        self.inverse.truncate(m, m);
        let a1 = self.alpha[0] / b11;
        let alpha: Vec<f64> = (1..n).map(|i| self.alpha[i] - a1 * b21[i - 1]).collect();
        self.alpha = alpha.into();
        self.log_det_half = (0..n - 1).map(|i| self.chol[(i, i)].ln()).sum();
        self.data.remove_first();
        self.min_noise = self
            .data
            .noise_terms(&self.hyper)
            .into_iter()
            .fold(f64::INFINITY, f64::min)
            + self.jitter;
        self.time_weights = time_weights(&self.hyper, self.data.times(), self.at);
        Ok([bm, bv])
    }
}

/// Columns `k` (to write) and `k + 1` (to read) of `m`, whole.
fn columns(m: &mut Mat<f64>, k: usize) -> (&mut [f64], &[f64]) {
    let (left, right) = m.as_mut().split_at_col_mut(k + 1);
    let dst = left
        .col_mut(k)
        .try_as_col_major_mut()
        .expect("a column of an owned matrix")
        .as_slice_mut();
    let src = right
        .col(0)
        .try_as_col_major()
        .expect("a column of an owned matrix")
        .as_slice();
    (dst, src)
}

/// `Σ xᵢyᵢ` over two slices of one length, in four running sums (which a compiler may keep
/// in vector registers, as it may not reorder one sum).
fn dot(x: &[f64], y: &[f64]) -> f64 {
    debug_assert_eq!(x.len(), y.len());
    let mut acc = [0.0f64; 4];
    let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
    let tail: f64 = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in xc.zip(yc) {
        for k in 0..4 {
            acc[k] += a[k] * b[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `m[i, j] = op(m[i, j], x[i]·y[j])` over the square matrix `m`, its columns in parallel.
fn rank_one(m: &mut Mat<f64>, x: &[f64], y: &[f64], op: impl Fn(f64, f64) -> f64 + Sync) {
    m.as_mut()
        .par_col_iter_mut()
        .zip(y.par_iter())
        .for_each(|(col, &yj)| {
            let col = col
                .try_as_col_major_mut()
                .expect("a column of an owned matrix");
            for (v, xi) in col.as_slice_mut().iter_mut().zip(x) {
                *v = op(*v, xi * yj);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::super::{GpHyper, GpModel, TrainingSet};
    use crate::kernel::TimeKernel;

    fn set(n: usize, offset: usize) -> TrainingSet {
        let pts: Vec<[f64; 2]> = (offset..offset + n)
            .map(|i| [(i as f64 * 0.37).sin() * 9.0, (i as f64 * 0.23).cos() * 7.0])
            .collect();
        let y = (offset..offset + n)
            .map(|i| (i % 3 == 0) as u8 as f64)
            .collect();
        let t = (offset..offset + n).map(|i| 3.0 * i as f64).collect();
        TrainingSet::with_times(pts, y, vec![1.0; n], t).unwrap()
    }

    /// Extending one answer at a time, then retiring the oldest, equals a fit from scratch
    /// on the same answers: α, the inverse, the LML and a prediction to 1e-9.
    #[test]
    fn extend_and_retire_equal_a_refit() {
        for tk in [
            TimeKernel::Static,
            TimeKernel::Gaussian,
            TimeKernel::Exponential,
        ] {
            let hyper = GpHyper {
                time_kernel: tk,
                time_scale: 40.0,
                ..GpHyper::default()
            };
            let all = set(120, 0);
            let mut m = GpModel::fit(&set(1, 0), hyper).unwrap();
            for i in 1..120 {
                let e = m
                    .extend(all.points()[i], all.times()[i], all.targets()[i], 1.0)
                    .unwrap();
                assert_eq!(e.b.len(), i);
            }
            m.set_at(360.0).unwrap();
            for _ in 0..30 {
                // What retiring the oldest moves, against the bound on it.
                let (bm, bv) = m.retire_bound(0);
                let probes: Vec<[f64; 2]> = (0..40)
                    .map(|j| [j as f64 * 0.5 - 10.0, (j % 7) as f64 - 3.0])
                    .collect();
                let before: Vec<(f64, f64)> = probes
                    .iter()
                    .map(|q| m.predict_point(*q).unwrap())
                    .collect();
                m.retire_oldest().unwrap();
                for (q, (mu, var)) in probes.iter().zip(before) {
                    let (mu2, var2) = m.predict_point(*q).unwrap();
                    assert!(
                        (mu2 - mu).abs() <= bm * (1.0 + 1e-9) + 1e-15,
                        "{tk}: Δμ at {q:?}"
                    );
                    assert!(
                        (var2 - var).abs() <= bv * (1.0 + 1e-9) + 1e-15,
                        "{tk}: Δσ² at {q:?}"
                    );
                }
            }
            m.set_at(0.0).unwrap();
            let fresh = GpModel::fit(&set(90, 30), hyper).unwrap();
            let (a, b) = (m.alpha(), fresh.alpha());
            let da = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(da < 1e-9, "{tk}: |Δα| {da:e}");
            let n = 90;
            let mut di = 0.0f64;
            for i in 0..n {
                for j in 0..n {
                    di = di.max((m.inverse()[(i, j)] - fresh.inverse()[(i, j)]).abs());
                }
            }
            assert!(di < 1e-9, "{tk}: |ΔB| {di:e}");
            let dl = (m.log_marginal_likelihood() - fresh.log_marginal_likelihood()).abs();
            assert!(dl < 1e-9, "{tk}: |ΔLML| {dl:e}");
            let mut m = m;
            let mut fresh = fresh;
            m.set_at(300.0).unwrap();
            fresh.set_at(300.0).unwrap();
            let (p, q) = (
                m.predict_point([1.0, 2.0]).unwrap(),
                fresh.predict_point([1.0, 2.0]).unwrap(),
            );
            assert!(
                (p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9,
                "{tk}: {p:?} {q:?}"
            );
        }
    }
}
