//! The incremental planner (`Planner::replan`, D* Lite from the goal) against the planner
//! from scratch, plan after plan: random sequences of cost changes in windows (raised and
//! lowered, to lethal and back), start moves and goal changes, on random grids and on
//! Moving AI maps. The contract (the module docs of `plan::replan`): every plan's cost, an
//! integer of units, equals Dijkstra's from the goal and from the start on the same cost
//! map exactly (a new planner each time); every route is valid (8-connected, no corner
//! cut, every cell passable) and its own steps sum to the cost it reports; a search from
//! scratch, and every query after it that only moves the start, returns the canonical
//! route, `Planner::route_from_goal`'s, cell for cell, while a repair may return any route
//! of that cost.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use amg_engine::costmap::{CostMap, LETHAL, NO_INFORMATION};
use amg_engine::formats::movingai;
use amg_engine::plan::{Cell, PlanParams, Planner};
use amg_engine::{Error, GridSpec};
use common::xorshift as rng;

/// How a sequence feeds changes to the planner.
#[derive(Clone, Copy, Debug)]
enum Feed {
    /// The cells whose cost changed (what the session's fusion passes).
    Cells,
    /// The window the change was made in (`Planner::update_window`).
    Window,
}

/// What a run of one sequence saw, for the summary line.
#[derive(Default, Debug)]
struct Tally {
    plans: usize,
    repairs: usize,
    unreachable: usize,
    repair_expanded: usize,
    scratch_expanded: usize,
    /// Repairs whose route is not the canonical one (of the same cost).
    other_routes: usize,
}

/// Runs `ops` random operations on `costs` (row-major over `spec`), planning after each
/// with the kept planner and checking it against planners made from scratch.
#[allow(clippy::too_many_arguments)]
fn run_sequence(
    what: &str,
    spec: GridSpec,
    mut costs: Vec<u8>,
    params: PlanParams,
    seed: u64,
    ops: usize,
    feed: Feed,
    tally: &mut Tally,
) {
    let (w, h) = (spec.width(), spec.height());
    let mut r = rng(seed);
    let passable = |costs: &[u8], i: usize| params.weight(costs[i]).is_some();
    let pick = |r: &mut dyn FnMut() -> u64, costs: &[u8]| -> Option<Cell> {
        for _ in 0..200 {
            let i = (r() % (w * h) as u64) as usize;
            if passable(costs, i) {
                return Some((i / w, i % w));
            }
        }
        None
    };
    let Some(mut start) = pick(&mut r, &costs) else {
        return;
    };
    let Some(mut goal) = pick(&mut r, &costs) else {
        return;
    };
    let mut kept = Planner::new(&CostMap::new(spec, costs.clone()).unwrap(), params).unwrap();
    // Whether the kept planner's next route must be the canonical one: after a search
    // from scratch, as long as no cost changed (only the start moved).
    let mut canonical = false;
    for op in 0..ops {
        // Apply one operation.
        match r() % 10 {
            0..=5 => {
                // Costs changed in a window: raised, lowered, to lethal or back.
                let (ww, wh) = (
                    1 + (r() as usize % w.div_ceil(3)),
                    1 + (r() as usize % h.div_ceil(3)),
                );
                let (c0, r0) = (r() as usize % w, r() as usize % h);
                let (c1, r1) = ((c0 + ww).min(w), (r0 + wh).min(h));
                let kind = r() % 5;
                let mut changed = Vec::new();
                for rr in r0..r1 {
                    for cc in c0..c1 {
                        let i = rr * w + cc;
                        let old = costs[i];
                        let new = match kind {
                            0 => LETHAL,
                            1 if old == LETHAL => (r() % 200) as u8,
                            1 => old,
                            2 => old.saturating_add((r() % 60) as u8).min(252),
                            3 if old <= 252 => old.saturating_sub((r() % 60) as u8),
                            3 => old,
                            _ => (r() % 253) as u8,
                        };
                        // Now and then an unknown cell, blocked unless allowed.
                        let new = if r().is_multiple_of(50) {
                            NO_INFORMATION
                        } else {
                            new
                        };
                        if new != old {
                            costs[i] = new;
                            changed.push(i as u32);
                        }
                    }
                }
                let map = CostMap::new(spec, costs.clone()).unwrap();
                match feed {
                    Feed::Cells => kept.update_cells(&map, params, &changed),
                    Feed::Window => kept.update_window(&map, params, [r0, r1, c0, c1]),
                }
            }
            6..=7 => {
                // The robot moved.
                if let Some(s) = pick(&mut r, &costs) {
                    start = s;
                }
            }
            8 => {
                // A step of the robot to a neighbour, as it follows its route.
                let (sr, sc) = start;
                let (nr, nc) = (
                    (sr as i64 + (r() % 3) as i64 - 1).clamp(0, h as i64 - 1) as usize,
                    (sc as i64 + (r() % 3) as i64 - 1).clamp(0, w as i64 - 1) as usize,
                );
                if passable(&costs, nr * w + nc) {
                    start = (nr, nc);
                }
            }
            _ => {
                // A new goal.
                if let Some(g) = pick(&mut r, &costs) {
                    goal = g;
                }
            }
        }
        // Plan with the kept search and from scratch.
        let at = format!("{what} op {op}: start {start:?} goal {goal:?}");
        let fresh = Planner::new(&CostMap::new(spec, costs.clone()).unwrap(), params).unwrap();
        let ours = kept.replan(start, goal);
        let reference = fresh.route_from_goal(start, goal);
        tally.plans += 1;
        match (ours, reference) {
            (Ok(a), Ok(b)) => {
                assert_eq!(
                    a.units, b.units,
                    "{at}: repaired cost {} vs Dijkstra from the goal {} units",
                    a.units, b.units
                );
                assert_eq!(a.cost, b.cost, "{at}: the same units, the same cost");
                common::check_route(&a.cells, &costs, w, &params, &at);
                assert_eq!(a.cells.first(), Some(&start), "{at}");
                assert_eq!(a.cells.last(), Some(&goal), "{at}");
                let summed = common::route_units(&a.cells, &costs, w, &params, spec.resolution());
                assert_eq!(summed, a.units, "{at}: the route's steps vs its cost");
                let forward = fresh.field(start).unwrap().cost[goal.0 * w + goal.1];
                assert_eq!(a.cost, forward, "{at}: vs Dijkstra from the start");
                canonical = a.work.changed.is_none() || (canonical && a.work.changed == Some(0));
                if canonical {
                    assert_eq!(a.cells, b.cells, "{at}: not the canonical route");
                    assert_eq!(a.length, b.length, "{at}: the lengths differ");
                }
                if a.work.changed.is_some() {
                    tally.repairs += 1;
                    tally.repair_expanded += a.work.expanded.unwrap_or(0);
                    tally.other_routes += usize::from(a.cells != b.cells);
                } else {
                    tally.scratch_expanded += a.work.expanded.unwrap_or(0);
                }
            }
            (Err(Error::Plan(a)), Err(Error::Plan(b))) => {
                assert_eq!(a, b, "{at}: the failures differ");
                canonical = false;
                tally.unreachable += 1;
            }
            (a, b) => panic!("{at}: repaired {a:?} vs from scratch {b:?}"),
        }
    }
}

#[test]
fn repaired_plans_equal_plans_from_scratch_on_random_grids() {
    let mut tally = Tally::default();
    for seed in 0..60u64 {
        let mut r = rng(seed + 101);
        let (w, h) = (2 + (r() % 30) as usize, 2 + (r() % 25) as usize);
        let blocked_pct = r() % 30;
        let costs = common::random_costs(&mut r, w * h, blocked_pct);
        let res = 0.05 + (r() % 100) as f64 / 100.0;
        let spec = GridSpec::new(w, h, res, [0.0, 0.0]).unwrap();
        for (corner_cutting, allow_unknown, neutral, factor) in [
            (false, false, 50.0, 0.8),
            (true, true, 1.0, 0.0),
            (false, true, 3.0, 2.5),
        ] {
            let params = PlanParams {
                corner_cutting,
                allow_unknown,
                neutral,
                factor,
            };
            let feed = if seed % 2 == 0 {
                Feed::Cells
            } else {
                Feed::Window
            };
            let what = format!("seed {seed} ({w}×{h}, {params:?}, {feed:?})");
            run_sequence(
                &what,
                spec,
                costs.clone(),
                params,
                seed,
                40,
                feed,
                &mut tally,
            );
        }
    }
    println!("random grids: {tally:?}");
    assert!(
        tally.repairs > 1000,
        "too few repairs were checked: {tally:?}"
    );
}

/// On the Moving AI maps (their walls kept, costs changed in windows over them): the
/// repaired route against the planner from scratch, with the benchmark's unit weights and
/// with NavFn's.
#[test]
fn repaired_plans_equal_plans_from_scratch_on_moving_ai_maps() {
    let Some(dir) = common::shared_data("movingai") else {
        return;
    };
    for (name, ops) in [("den312d", 60), ("Paris_1_256", 30)] {
        let occ = movingai::read(&dir.join(format!("{name}.map")), 1.0).unwrap();
        let base = CostMap::from_occupancy(&occ);
        let spec = *base.spec();
        let mut tally = Tally::default();
        for (k, params) in [
            PlanParams {
                neutral: 1.0,
                factor: 0.0,
                ..PlanParams::default()
            },
            PlanParams::default(),
        ]
        .into_iter()
        .enumerate()
        {
            for seed in 0..3u64 {
                let feed = if seed == 1 { Feed::Window } else { Feed::Cells };
                let what = format!("{name} params {k} seed {seed}");
                run_sequence(
                    &what,
                    spec,
                    base.data().to_vec(),
                    params,
                    seed * 7 + 3,
                    ops,
                    feed,
                    &mut tally,
                );
            }
        }
        println!("{name}: {tally:?}");
        assert!(tally.repairs > ops, "{name}: too few repairs: {tally:?}");
    }
}

/// A cost below every cost the search has seen (the robot's crowd layer at κ ≠ 0 lowers
/// the least cost of the map with each answer it makes near itself) lowers the heuristic
/// and is repaired, not searched anew: on a grid of costs 100–180, windows set to costs
/// 0–40 one after another; the first plan after the first such window, and most of the
/// rest, a repair (`work.changed` given; the pause rule may make one a new search where a
/// repair cost more than the first search did), every plan's cost Dijkstra's from the goal
/// on the same map, to the unit, and every route valid with that cost.
#[test]
fn a_cost_below_the_least_is_repaired() {
    let (w, h) = (60, 40);
    let spec = GridSpec::new(w, h, 0.1, [0.0, 0.0]).unwrap();
    let mut r = rng(5);
    let mut costs: Vec<u8> = (0..w * h).map(|_| 100 + (r() % 81) as u8).collect();
    let params = PlanParams::default();
    let (start, goal) = ((20, 2), (20, 57));
    let mut kept = Planner::new(&CostMap::new(spec, costs.clone()).unwrap(), params).unwrap();
    assert_eq!(kept.replan(start, goal).unwrap().work.changed, None);
    let mut repairs = 0;
    for step in 0..8u64 {
        let (r0, c0) = (5 + (step as usize * 3) % 25, 6 + (step as usize * 7) % 40);
        let mut changed = Vec::new();
        for rr in r0..r0 + 6 {
            for cc in c0..c0 + 6 {
                costs[rr * w + cc] = (40 - 5 * step) as u8;
                changed.push((rr * w + cc) as u32);
            }
        }
        let map = CostMap::new(spec, costs.clone()).unwrap();
        kept.update_cells(&map, params, &changed);
        let repaired = kept.replan(start, goal).unwrap();
        assert!(
            step > 0 || repaired.work.changed.is_some(),
            "step {step}: a new search, not a repair"
        );
        repairs += usize::from(repaired.work.changed.is_some());
        let fresh = Planner::new(&map, params)
            .unwrap()
            .route_from_goal(start, goal)
            .unwrap();
        assert_eq!(repaired.units, fresh.units, "step {step}");
        common::check_route(
            &repaired.cells,
            &costs,
            w,
            &params,
            "a cost below the least",
        );
        assert_eq!(
            common::route_units(&repaired.cells, &costs, w, &params, 0.1),
            repaired.units,
            "step {step}"
        );
    }
    assert!(repairs >= 5, "{repairs} repairs of 8");
}
