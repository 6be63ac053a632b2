//! On random small grids of random costs (some blocked), the engine's A* to every cell,
//! the engine's Dijkstra field, the reference Dijkstra and a brute-force Bellman–Ford agree
//! on every cell, with and without corner cutting (the engine's integer costs within the
//! planner's rounding, [`Planner::rounding`], of the references' f64 sums; A* and the
//! field to the unit); and every route is valid.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_cpu_ref::path_field::Grid;
use amg_engine::GridSpec;
use amg_engine::costmap::{CostMap, LETHAL};
use amg_engine::plan::{PlanParams, Planner};

/// The two f64 references sum the same path costs in different orders: rounding only.
const REL_TOL: f64 = 1e-12;

use common::xorshift as rng;

/// Bellman–Ford by brute force: relax every step of every cell until nothing changes.
fn bellman_ford(g: &Grid, start: usize) -> Vec<f64> {
    let n = g.width * g.height;
    let mut d = vec![f64::INFINITY; n];
    d[start] = 0.0;
    loop {
        let mut changed = false;
        for i in 0..n {
            if !d[i].is_finite() {
                continue;
            }
            for (j, step) in g.steps(i) {
                if d[i] + step < d[j] {
                    d[j] = d[i] + step;
                    changed = true;
                }
            }
        }
        if !changed {
            return d;
        }
    }
}

fn close_to(tol: f64, a: f64, b: f64) -> bool {
    (a.is_infinite() && b.is_infinite()) || (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
}

fn close(a: f64, b: f64) -> bool {
    close_to(REL_TOL, a, b)
}

#[test]
fn astar_dijkstra_and_bellman_ford_agree_on_every_cell() {
    for seed in 0..40u64 {
        let mut r = rng(seed + 1);
        let (w, h) = (2 + (r() % 13) as usize, 2 + (r() % 11) as usize);
        let blocked_pct = r() % 35;
        let costs = common::random_costs(&mut r, w * h, blocked_pct);
        let res = 0.05 + (r() % 100) as f64 / 100.0;
        let spec = GridSpec::new(w, h, res, [0.0, 0.0]).unwrap();
        let map = CostMap::new(spec, costs.clone()).unwrap();
        let Some(start) = (0..w * h).find(|i| costs[*i] != LETHAL) else {
            continue;
        };
        for corner_cutting in [false, true] {
            let params = PlanParams {
                corner_cutting,
                ..PlanParams::default()
            };
            let planner = Planner::new(&map, params).unwrap();
            let reference = common::Reference::new(&map, &params);
            let g = reference.grid();
            let bf = bellman_ford(&g, start);
            let (dj, _) = g.dijkstra(start);
            let field = planner.field((start / w, start % w)).unwrap();
            let tol = planner.rounding();
            for i in 0..w * h {
                let what = format!("seed {seed} ({w}×{h}, cutting {corner_cutting}) cell {i}");
                assert!(
                    close(dj[i], bf[i]),
                    "{what}: reference {} vs Bellman–Ford {}",
                    dj[i],
                    bf[i]
                );
                assert!(
                    close_to(tol, field.cost[i], bf[i]),
                    "{what}: field {} vs Bellman–Ford {}",
                    field.cost[i],
                    bf[i]
                );
                if costs[i] == LETHAL {
                    assert!(
                        planner
                            .route((start / w, start % w), (i / w, i % w))
                            .is_err()
                    );
                    continue;
                }
                match planner.route((start / w, start % w), (i / w, i % w)) {
                    Ok(route) => {
                        assert!(
                            close_to(tol, route.cost, bf[i]),
                            "{what}: A* {} vs Bellman–Ford {}",
                            route.cost,
                            bf[i]
                        );
                        // The same integer as Dijkstra's, and the steps' own sum.
                        assert_eq!(route.cost, field.cost[i], "{what}: A* vs the field");
                        assert_eq!(
                            common::route_units(&route.cells, &costs, w, &params, res),
                            route.units,
                            "{what}: the route's steps vs its cost"
                        );
                        common::check_route(&route.cells, &costs, w, &params, &what);
                        let via_field = planner.route_from_field(&field, (i / w, i % w)).unwrap();
                        assert_eq!(via_field.units, route.units, "{what}");
                        common::check_route(&via_field.cells, &costs, w, &params, &what);
                    }
                    Err(e) => {
                        assert!(
                            bf[i].is_infinite(),
                            "{what}: A* failed ({e}) but Bellman–Ford reaches it at {}",
                            bf[i]
                        );
                        assert!(e.to_string().contains("cannot be reached"), "{e}");
                    }
                }
            }
        }
    }
}
