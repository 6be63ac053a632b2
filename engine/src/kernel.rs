//! The covariance kernel, as one small type that every backend evaluates (the CPU
//! path here; the WGSL kernels later), so that a space-time kernel can replace it in
//! one place rather than in every loop.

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

    /// The distance beyond which the kernel is below `eps·σf²`: `ℓ·√(2 ln(1/eps))`.
    pub fn radius_for(&self, eps: f64) -> f64 {
        if eps >= 1.0 {
            0.0
        } else {
            self.length_scale * (2.0 * (1.0 / eps).ln()).sqrt()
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
}
