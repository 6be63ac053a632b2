//! The Moving AI benchmark (`../shared/data/movingai/`) as an external oracle: with
//! neutral 1, factor 0, no corner cutting and 1 m cells, the cost of a route is its length,
//! and both the engine's A* and the reference Dijkstra must return every scenario's
//! optimal length within [`LENGTH_TOL`].
//!
//! CI runs the full scenario files of the smaller maps; `AMG_MOVINGAI_ALL=1` runs every
//! scenario of every map (about 50,000).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::costmap::CostMap;
use amg_engine::formats::movingai;
use amg_engine::plan::{PlanParams, Planner};
use rayon::prelude::*;
use std::path::Path;

/// The scenario files print 8 decimals; float sums over thousands of steps add ~1e-9.
const LENGTH_TOL: f64 = 1e-4;

/// Maps whose full scenario files CI runs.
const SMALL: [&str; 3] = ["den312d", "Paris_1_256", "brc202d"];
const ALL: [&str; 10] = [
    "den312d",
    "Paris_1_256",
    "Boston_0_512",
    "Boston_0_1024",
    "brc202d",
    "orz900d",
    "64room_005",
    "maze512-1-9",
    "maze512-32-9",
    "random512-40-5",
];

struct Scenario {
    line: usize,
    start: (usize, usize),
    goal: (usize, usize),
    optimal: f64,
}

fn scenarios(path: &Path) -> Vec<Scenario> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with("version"))
        .map(|(i, l)| {
            let f: Vec<&str> = l.split('\t').collect();
            let n = |k: usize| f[k].trim().parse::<usize>().unwrap();
            Scenario {
                line: i + 1,
                start: (n(5), n(4)),
                goal: (n(7), n(6)),
                optimal: f[8].trim().parse().unwrap(),
            }
        })
        .collect()
}

/// A map's cost map (occupied = lethal) and the benchmark's unit weights: the cost of a
/// route is its length.
fn unit_costs(dir: &Path, name: &str) -> (CostMap, PlanParams) {
    let occ = movingai::read(&dir.join(format!("{name}.map")), 1.0).unwrap();
    let params = PlanParams {
        neutral: 1.0,
        factor: 0.0,
        ..PlanParams::default()
    };
    (CostMap::from_occupancy(&occ), params)
}

fn check_map(dir: &Path, name: &str) {
    let (costs, params) = unit_costs(dir, name);
    let w = costs.spec().width();
    let planner = Planner::new(&costs, params).unwrap();
    let reference = common::Reference::new(&costs, &params);
    let reference = reference.grid();
    let scen = scenarios(&dir.join(format!("{name}.map.scen")));
    let worst = scen
        .par_iter()
        .map(|s| {
            let route = planner.route(s.start, s.goal).unwrap();
            let refc = reference.cost_to(s.start.0 * w + s.start.1, s.goal.0 * w + s.goal.1);
            for (who, got) in [
                ("engine A* cost", route.cost),
                ("engine A* length", route.length),
                ("reference", refc),
            ] {
                assert!(
                    (got - s.optimal).abs() <= LENGTH_TOL,
                    "{name}.map.scen line {}: {who} {got}, optimal {} (start {:?}, goal {:?})",
                    s.line,
                    s.optimal,
                    s.start,
                    s.goal
                );
            }
            (route.cost - s.optimal).abs().max((refc - s.optimal).abs())
        })
        .reduce(|| 0.0, f64::max);
    println!(
        "{name}: {} scenarios, max |length − optimal| {worst:.2e}",
        scen.len()
    );
}

/// The incremental planner on the same scenarios, one kept planner answering them in
/// order (a new goal starts a new search from it, backwards from the goal).
fn check_map_replanned(dir: &Path, name: &str) {
    let (costs, params) = unit_costs(dir, name);
    let mut planner = Planner::new(&costs, params).unwrap();
    let scen = scenarios(&dir.join(format!("{name}.map.scen")));
    let mut worst = 0.0f64;
    for s in &scen {
        let route = planner.replan(s.start, s.goal).unwrap();
        for (who, got) in [("replan cost", route.cost), ("replan length", route.length)] {
            assert!(
                (got - s.optimal).abs() <= LENGTH_TOL,
                "{name}.map.scen line {}: {who} {got}, optimal {} (start {:?}, goal {:?})",
                s.line,
                s.optimal,
                s.start,
                s.goal
            );
        }
        worst = worst.max((route.cost - s.optimal).abs());
    }
    println!(
        "{name} replanned: {} scenarios, max |length − optimal| {worst:.2e}",
        scen.len()
    );
}

#[test]
fn the_incremental_planner_matches_every_scenario_of_the_smaller_maps() {
    let Some(dir) = common::shared_data("movingai") else {
        return;
    };
    for name in ["den312d", "Paris_1_256"] {
        check_map_replanned(&dir, name);
    }
}

#[test]
fn engine_and_reference_match_every_scenario() {
    let Some(dir) = common::shared_data("movingai") else {
        return;
    };
    let all = std::env::var("AMG_MOVINGAI_ALL").is_ok_and(|v| v == "1");
    for name in if all { &ALL[..] } else { &SMALL[..] } {
        check_map(&dir, name);
    }
}

/// Maps whose full scenario files run on the GPU backend (a field and a descent per
/// scenario on the device; the software adapter in CI).
const GPU_MAPS: [&str; 2] = ["den312d", "Paris_1_256"];

/// The GPU backend on the same scenarios: its route (summed in f64 on the host from the
/// cells the device's descent returns) must be optimal within f32's 1e-5 relative.
#[test]
fn gpu_backend_matches_every_scenario_of_the_smaller_maps() {
    let Some(dir) = common::shared_data("movingai") else {
        return;
    };
    let Some(gpu) = common::gpu() else { return };
    let params = PlanParams {
        neutral: 1.0,
        factor: 0.0,
        ..PlanParams::default()
    };
    for name in GPU_MAPS {
        let occ = movingai::read(&dir.join(format!("{name}.map")), 1.0).unwrap();
        let costs = CostMap::from_occupancy(&occ);
        let device = gpu.upload_costs(&costs).unwrap();
        let scen = scenarios(&dir.join(format!("{name}.map.scen")));
        let (mut worst, mut passes) = (0.0f64, 0u32);
        for s in &scen {
            let field = gpu.field_on_device(&device, params, s.goal).unwrap();
            passes = passes.max(field.passes);
            let route = gpu
                .route_on_device(&device, &field, params, s.start)
                .unwrap();
            let tol = LENGTH_TOL.max(common::GPU_FIELD_TOL * s.optimal);
            assert!(
                (route.cost - s.optimal).abs() <= tol,
                "{name}.map.scen line {}: GPU route {}, optimal {} (start {:?}, goal {:?})",
                s.line,
                route.cost,
                s.optimal,
                s.start,
                s.goal
            );
            worst = worst.max((route.cost - s.optimal).abs());
        }
        println!(
            "{name} on the GPU: {} scenarios, max |length − optimal| {worst:.2e}, at most {passes} passes",
            scen.len()
        );
    }
}
