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

/// `../shared/data/<sub>` beside the project, or `None` (with a printed reason) when absent.
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if p.exists() {
        Some(p)
    } else {
        println!(
            "skipped: {} is absent (the shared data folder is not beside the project)",
            p.display()
        );
        None
    }
}

/// The path of a committed fixture.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}
