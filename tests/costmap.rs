//! The geometric layer and the fusion against direct evaluation: the distance transform
//! equals brute force exactly, the inflated costs equal nav2's formula cell by cell, and the
//! fused u8 map equals the fusion formula exactly.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed
#![allow(clippy::needless_range_loop)] // cell indices name the cell in failure messages

mod common;

use amg_cpu_ref::fuse as reference;
use amg_engine::GridSpec;
use amg_engine::costmap::{self, CostMap, FusionLayer, Inflation};
use amg_engine::formats::OccupancyGrid;

use common::xorshift as rng;

#[test]
fn distance_transform_equals_brute_force_exactly() {
    for seed in 0..60u64 {
        let mut r = rng(seed + 3);
        let (w, h) = (1 + (r() % 40) as usize, 1 + (r() % 30) as usize);
        let density = r() % 30;
        let site: Vec<bool> = (0..w * h).map(|_| r() % 100 < density).collect();
        let fast = costmap::distance_transform(&site, w, h);
        let slow = reference::brute_distance(&site, w, h);
        for i in 0..w * h {
            assert!(
                fast[i] == slow[i],
                "seed {seed} ({w}×{h}): cell (row {}, col {}): transform {}, brute force {}",
                i / w,
                i % w,
                fast[i],
                slow[i]
            );
        }
    }
}

fn random_map(seed: u64) -> OccupancyGrid {
    let mut r = rng(seed);
    let (w, h) = (10 + (r() % 50) as usize, 8 + (r() % 40) as usize);
    let data = (0..w * h)
        .map(|_| match r() % 100 {
            0..=5 => 100,
            6..=8 => -1,
            _ => 0,
        })
        .collect();
    OccupancyGrid::new(GridSpec::new(w, h, 0.05, [1.0, 2.0]).unwrap(), data).unwrap()
}

#[test]
fn inflation_equals_nav2_formula_cell_by_cell() {
    let params = [
        Inflation::default(),
        Inflation {
            inflation_radius: 1.0,
            inscribed_radius: 0.1,
            cost_scaling: 3.0,
        },
    ];
    for seed in 0..20u64 {
        let occ = random_map(seed + 11);
        let (w, h) = (occ.spec().width(), occ.spec().height());
        let lethal: Vec<bool> = occ.data().iter().map(|v| *v == 100).collect();
        let dist = reference::brute_distance(&lethal, w, h);
        for p in params {
            let geo = CostMap::geometric(&occ, &p).unwrap();
            for i in 0..w * h {
                let c = reference::inflation_cost(
                    dist[i] * 0.05,
                    p.inflation_radius,
                    p.inscribed_radius,
                    p.cost_scaling,
                );
                let expected = if occ.data()[i] == -1 && c < 253 {
                    255
                } else {
                    c
                };
                assert_eq!(
                    geo.data()[i],
                    expected,
                    "seed {seed}, {p:?}: cell {i} at {} cells",
                    dist[i]
                );
            }
        }
    }
}

#[test]
fn fusion_equals_the_formula_exactly() {
    // The paper's weightings, and a positive risk.
    let weightings: [&[f64]; 5] = [
        &[1.0, 1.0],
        &[9.0, 1.0],
        &[1.0, 1.0, 1.0],
        &[2.0, 2.0, 1.0],
        &[4.0, 4.0, 1.0],
    ];
    for (seed, wts) in weightings.iter().enumerate() {
        let occ = random_map(seed as u64 + 100);
        let geo = CostMap::geometric(&occ, &Inflation::default()).unwrap();
        let n = geo.data().len();
        let mut r = rng(seed as u64 + 7);
        let mut u = move || (r() % 1_000_001) as f64 / 1e6;
        let layers: Vec<Vec<f64>> = (1..wts.len())
            .map(|_| (0..n).map(|_| u() * 1.4 - 0.2).collect())
            .collect();
        for risk in [0.0, 1.5] {
            let vars: Vec<Vec<f64>> = layers
                .iter()
                .map(|l| l.iter().map(|_| u() * 0.25).collect())
                .collect();
            let values: Vec<Vec<f64>> = layers
                .iter()
                .zip(&vars)
                .map(|(m, v)| {
                    m.iter()
                        .zip(v)
                        .map(|(m, v)| costmap::gp_value(*m, *v, risk))
                        .collect()
                })
                .collect();
            let fl: Vec<FusionLayer> = values
                .iter()
                .zip(&wts[1..])
                .map(|(v, w)| FusionLayer {
                    values: v,
                    weight: *w,
                })
                .collect();
            let fused = costmap::fuse(&geo, wts[0], &fl).unwrap();
            for i in 0..n {
                let direct: Vec<(f64, f64)> = layers
                    .iter()
                    .zip(&vars)
                    .zip(&wts[1..])
                    .map(|((m, v), w)| ((m[i] + risk * v[i].sqrt()).clamp(0.0, 1.0), *w))
                    .collect();
                assert_eq!(
                    fused.data()[i],
                    reference::fuse_cell(geo.data()[i], wts[0], &direct),
                    "weights {wts:?}, risk {risk}, cell {i}"
                );
            }
        }
    }
}
