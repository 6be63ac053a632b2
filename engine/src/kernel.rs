//! The covariance kernel, as small types that every backend evaluates: the spatial RBF
//! [`Rbf`] and the time factor [`TimeKernel`], whose product is the space-time kernel
//! `k((x,t),(x′,t′)) = σf²·exp(−|x−x′|²/2ℓ²)·kt(t−t′)`.
//!
//! At a prediction time T the time factor of answer i, `wᵢ = kt(T − tᵢ)`, is one number per
//! answer: every backend multiplies answer i's spatial kernel by it (the CPU path in its
//! per-answer column, `rbf_predict.wgsl` through the fourth component of its observation
//! record), so the cross-covariance stays separable and no loop repeats the formula.

/// The squared-exponential (RBF) kernel `k(a,b) = σf²·exp(−|a−b|²/(2ℓ²))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rbf {
    signal_var: f64,
    length_scale: f64,
    inv_two_l2: f64,
}

impl Rbf {
    /// A kernel with prior variance σf² = `signal_var` and length scale ℓ metres.
    pub fn new(signal_var: f64, length_scale: f64) -> Self {
        Rbf {
            signal_var,
            length_scale,
            inv_two_l2: 1.0 / (2.0 * length_scale * length_scale),
        }
    }

    /// σf².
    pub fn signal_var(&self) -> f64 {
        self.signal_var
    }

    /// ℓ, metres.
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }

    /// The kernel at squared distance `d2`.
    #[inline]
    pub fn at_sq_dist(&self, d2: f64) -> f64 {
        self.signal_var * (-d2 * self.inv_two_l2).exp()
    }

    /// The kernel between two points.
    #[inline]
    pub fn eval(&self, a: [f64; 2], b: [f64; 2]) -> f64 {
        let dx = a[0] - b[0];
        let dy = a[1] - b[1];
        self.at_sq_dist(dx * dx + dy * dy)
    }

    /// The unit-variance factor along one axis, `exp(−d²/(2ℓ²))`: the kernel is the
    /// product of the x and y factors times σf², which lets a grid evaluate one
    /// exponential per row and per column instead of one per cell.
    #[inline]
    pub fn axis_factor(&self, d: f64) -> f64 {
        (-d * d * self.inv_two_l2).exp()
    }

    /// [`Rbf::axis_factor`] at the `n` distances `d0 + k·h` (`k = 0..n`, a row or column
    /// of cells), into `out`, by the recurrence `f(k+1) = f(k)·r(k)`, `r(k+1) = r(k)·q`
    /// (`r(k) = exp(−(2·dₖ·h + h²)/2ℓ²)`, `q = exp(−h²/ℓ²)`), restarted from the
    /// exponential every [`AXIS_RESTART`] terms: two exponentials a restart and one for `q`
    /// instead of one a cell, each value within ~40 ulps (`AXIS_RESTART²/2` roundings) of
    /// [`Rbf::axis_factor`]'s.
    pub fn axis_factors(&self, d0: f64, h: f64, n: usize, out: &mut Vec<f64>) {
        out.clear();
        let c = self.inv_two_l2;
        let q = (-2.0 * h * h * c).exp();
        let mut k = 0;
        while k < n {
            let d = d0 + k as f64 * h;
            let mut f = (-d * d * c).exp();
            let mut r = (-(2.0 * d * h + h * h) * c).exp();
            let end = (k + AXIS_RESTART).min(n);
            for _ in k..end {
                out.push(f);
                f *= r;
                r *= q;
            }
            k = end;
        }
    }

    /// The distance beyond which the kernel is below `eps·σf²`: `ℓ·√(2 ln(1/eps))`.
    pub fn radius_for(&self, eps: f64) -> f64 {
        if eps >= 1.0 {
            0.0
        } else {
            self.length_scale * (2.0 * (1.0 / eps).ln()).sqrt()
        }
    }
}

/// How many consecutive [`Rbf::axis_factors`] one exponential starts.
pub const AXIS_RESTART: usize = 8;

/// The time factor `kt(Δt)` of the space-time kernel.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TimeKernel {
    /// `kt = 1`: time does not matter (the paper's kernel). Answers need no `t`.
    Static,
    /// `kt = exp(−Δt²/(2ℓt²))`: smooth in time.
    Gaussian,
    /// `kt = exp(−|Δt|/ℓt)`: Markov in time (an Ornstein–Uhlenbeck process), so past the
    /// newest answer time passing scales `μ − m` by `exp(−Δ/ℓt)` and `σf² − σ²` by its
    /// square, for the whole map at once.
    Exponential,
}

impl TimeKernel {
    /// The names `--time-kernel` takes.
    pub const NAMES: [&'static str; 3] = ["static", "gaussian", "exponential"];

    /// The factor at time difference `dt` for time scale `scale` (seconds); 1 for
    /// [`TimeKernel::Static`] whatever `dt` is (even NaN, an answer without time).
    #[inline]
    pub fn factor(&self, dt: f64, scale: f64) -> f64 {
        match self {
            TimeKernel::Static => 1.0,
            TimeKernel::Gaussian => (-dt * dt / (2.0 * scale * scale)).exp(),
            TimeKernel::Exponential => (-dt.abs() / scale).exp(),
        }
    }

    /// `∂kt/∂ln ℓt` at `dt`: the time factor's derivative with respect to the log of the
    /// time scale (0 for the static kernel), for the fit of the hyperparameters.
    #[inline]
    pub fn dfactor_dlog_scale(&self, dt: f64, scale: f64) -> f64 {
        match self {
            TimeKernel::Static => 0.0,
            TimeKernel::Gaussian => self.factor(dt, scale) * dt * dt / (scale * scale),
            TimeKernel::Exponential => self.factor(dt, scale) * dt.abs() / scale,
        }
    }

    /// Whether answers need a time: every kernel but the static one.
    pub fn is_timed(&self) -> bool {
        *self != TimeKernel::Static
    }

    /// The largest |Δt| at which the factor is still at least `bound` (infinite for the
    /// static kernel): `ℓt·√(2 ln(1/bound))` (Gaussian), `ℓt·ln(1/bound)` (exponential).
    pub fn horizon(&self, scale: f64, bound: f64) -> f64 {
        if bound <= 0.0 {
            return f64::INFINITY;
        }
        let l = (1.0 / bound).ln().max(0.0);
        match self {
            TimeKernel::Static => f64::INFINITY,
            TimeKernel::Gaussian => scale * (2.0 * l).sqrt(),
            TimeKernel::Exponential => scale * l,
        }
    }
}

impl std::fmt::Display for TimeKernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let i = *self as usize;
        f.write_str(Self::NAMES[i])
    }
}

impl std::str::FromStr for TimeKernel {
    type Err = crate::Error;

    fn from_str(s: &str) -> crate::Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "static" => Ok(TimeKernel::Static),
            "gaussian" => Ok(TimeKernel::Gaussian),
            "exponential" => Ok(TimeKernel::Exponential),
            _ => Err(crate::Error::InvalidArgument(format!(
                "time kernel `{s}` is not one of {}",
                Self::NAMES.join(", ")
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separable_product_equals_the_kernel() {
        let k = Rbf::new(0.7, 2.5);
        let (a, b) = ([1.0, -2.0], [3.5, 0.25]);
        let prod = 0.7 * k.axis_factor(a[0] - b[0]) * k.axis_factor(a[1] - b[1]);
        assert!((prod - k.eval(a, b)).abs() < 1e-15);
        let r = k.radius_for(1e-12);
        assert!((k.at_sq_dist(r * r) / 0.7 - 1e-12).abs() < 1e-24);
    }

    #[test]
    fn time_factors_and_their_horizons() {
        let (s, b) = (120.0, 1e-6);
        for tk in [TimeKernel::Gaussian, TimeKernel::Exponential] {
            let h = tk.horizon(s, b);
            assert!((tk.factor(h, s) - b).abs() < 1e-18, "{tk}");
            assert!((tk.factor(-h, s) - b).abs() < 1e-18, "{tk}");
            let d = 1e-6;
            let fd = (tk.factor(37.0, s * (1.0 + d)) - tk.factor(37.0, s * (1.0 - d))) / (2.0 * d);
            assert!((fd - tk.dfactor_dlog_scale(37.0, s)).abs() < 1e-9, "{tk}");
            assert_eq!(tk.to_string().parse::<TimeKernel>().unwrap(), tk);
        }
        assert_eq!(TimeKernel::Static.factor(f64::NAN, s), 1.0);
        assert_eq!(TimeKernel::Static.horizon(s, b), f64::INFINITY);
    }
}
