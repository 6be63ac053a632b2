//! What a live session holds as its answers pile up, counted by this test's own global
//! allocator (bytes allocated less bytes freed, the whole process): under the static kernel
//! a local layer grown answer by answer (`gp::growing`) holds a constant few hundred bytes
//! more an answer at most — its point, target and weight, α̃, its residual, its place in
//! the cell hash and the layer's account of it — whatever the answers already heard; a
//! dense one holds its (n+1)² factor and inverse, 16 bytes × 2n more an answer. (The
//! vectors that grow by doubling take their room at the first answer after a batch, before
//! the first sample: the slope here is what each answer allocates and keeps beyond them;
//! the `scale` bench's grow rows, over several doublings, amortise them: 440 bytes.)

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::GridSpec;
use amg_engine::backend::CpuBackend;
use amg_engine::formats::OccupancyGrid;
use amg_engine::gp::{FitMethod, GpHyper};
use amg_engine::observation::Observation;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use stats_alloc::{INSTRUMENTED_SYSTEM, StatsAlloc};
use std::alloc::System;

#[global_allocator]
static ALLOCATOR: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Heap bytes the process holds now.
fn heap() -> f64 {
    let s = ALLOCATOR.stats();
    // A reallocation's growth or shrinkage is counted in the two totals as well.
    s.bytes_allocated as f64 - s.bytes_deallocated as f64
}

/// Answers every 3 m along streets every 30 m of a `side` m square, pass after pass, each
/// pass jittered by up to ½ m, a third of them crowd.
fn streets(side: f64, n: usize) -> Vec<Observation> {
    let mut r = common::xorshift(17);
    let mut u = move || (r() >> 11) as f64 / (1u64 << 53) as f64;
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let mut street = 15.0;
        while street < side && out.len() < n {
            let mut t = 1.5;
            while t < side && out.len() < n {
                for p in [[t, street], [street, t]] {
                    if out.len() < n {
                        let q = [p[0] + u() - 0.5, p[1] + u() - 0.5];
                        let crowd = u() < 0.33;
                        out.push(Observation::new(q[0], q[1], f64::from(u8::from(crowd))));
                    }
                }
                t += 3.0;
            }
            street += 30.0;
        }
    }
    out
}

/// The session given `batch` answers at once, then the rest one by one, each updated:
/// the least-squares slope of the heap held (bytes an answer), sampled every `every`
/// answers after the first sample.
fn slope(method: FitMethod, obs: &[Observation], batch: usize, every: usize) -> f64 {
    let spec = GridSpec::new(512, 512, 0.5, [0.0, 0.0]).unwrap();
    let occ = OccupancyGrid::from_blocks(spec, 0.0, &[]);
    let mut s = Session::new(&occ, SessionParams::default(), Box::new(CpuBackend)).unwrap();
    let layer = s.add_gp_layer(LayerSpec {
        method,
        ..LayerSpec::new("crowd", GpHyper::default())
    });
    s.observe(layer, obs[..batch].to_vec()).unwrap();
    s.update(None).unwrap();
    let mut rows = Vec::new();
    for (k, a) in obs[batch..].iter().enumerate() {
        s.observe(layer, vec![a.clone()]).unwrap();
        let r = s.update(None).unwrap();
        assert_eq!(r.layers[0].method, method);
        if (k + 1) % every == 0 {
            rows.push(((batch + k + 1) as f64, heap()));
        }
    }
    let m = rows.len() as f64;
    let (mx, my) = rows
        .iter()
        .fold((0.0, 0.0), |(a, b), r| (a + r.0 / m, b + r.1 / m));
    let (sxy, sxx) = rows.iter().fold((0.0, 0.0), |(a, b), r| {
        (a + (r.0 - mx) * (r.1 - my), b + (r.0 - mx) * (r.0 - mx))
    });
    sxy / sxx
}

/// The bytes a grown local layer may hold per answer: 63 measured here, 440 with the
/// vectors' doubling amortised (the `scale` bench's grow rows); an O(n) state would hold
/// at least 8n.
const LOCAL_BYTES_AN_ANSWER: f64 = 2048.0;

#[test]
fn a_grown_local_layer_holds_a_constant_few_hundred_bytes_an_answer() {
    // 256 m square: one pass over its streets is ~1,400 answers (the answers' density, not
    // their number, sets a local update's cost).
    let obs = streets(256.0, 1700);
    let local = slope(FitMethod::Local, &obs, 1100, 100);
    // The dense model over fewer answers (its extension is O(n²) an answer).
    let dense = slope(FitMethod::Dense, &obs[..900], 600, 50);
    println!(
        "heap held an answer: local {local:.0} B (1,100 → 1,700 answers), dense {dense:.0} B (600 → 900; 16·2n = {:.0} at 750)",
        32.0 * 750.0
    );
    assert!(
        (0.0..=LOCAL_BYTES_AN_ANSWER).contains(&local),
        "a grown local layer holds {local:.0} bytes an answer, more than {LOCAL_BYTES_AN_ANSWER}"
    );
    // The counter sees what an O(n) state holds: the dense model's factor and inverse.
    assert!(
        dense > 16.0 * 600.0,
        "the dense model's (n+1)² matrices were not counted: {dense:.0} bytes an answer"
    );
}
