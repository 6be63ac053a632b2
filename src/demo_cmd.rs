//! `amg demo`: the paper's experiment end to end on a campus that ships inside the binary.
//!
//! A 240 m × 160 m campus at 0.1 m (3.84 million cells): four buildings around a central
//! avenue that a row of planters splits into a south and a north lane, joined at both ends
//! and through one gap in the middle. In each of two trials a crowd stands in one lane (trial
//! 1: west of the gap, trial 2: east of it, both in the north lane, which the shortest route
//! from the west end to the east end of the north lane takes). The robot drives
//! east along the south lane and back west along the north lane, and every 3 m a simulated
//! front camera answers as the VLM did in the paper's Table I: `free` while the crowd is far,
//! `crowd` when it is close and ahead, `free` once it has been passed, with 5% of the answers
//! flipped (seeded). Each trial's answers become a crowd layer (GP); the layers and the
//! geometric map are fused at the paper's weightings; a route from the avenue's west end to
//! its east end is planned on each cost map and on the geometric map alone.

use amg_engine::GridSpec;
use amg_engine::costmap::Inflation;
use amg_engine::formats::OccupancyGrid;
use amg_engine::gp::GpHyper;
use amg_engine::observation::Observation;
use amg_engine::plan::{Cell, Route};
use amg_engine::render;
use amg_engine::session::{LayerSpec, Session, SessionParams};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// Run the paper's experiment on a built-in campus and print what the crowd layers change.
#[derive(Args, Debug)]
pub(crate) struct DemoArgs {
    /// Where the pictures go.
    #[arg(long, value_name = "DIR", default_value = "out/demo")]
    out: PathBuf,

    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,

    #[command(flatten)]
    backend: crate::backend::BackendArgs,
}

const RES: f64 = 0.1;
const W_M: f64 = 240.0;
const H_M: f64 = 160.0;
/// Buildings and the planters between the lanes: [x0, y0, x1, y1], metres.
const BLOCKS: [[f64; 4]; 6] = [
    [20.0, 20.0, 110.0, 70.0],
    [130.0, 20.0, 220.0, 70.0],
    [20.0, 90.0, 110.0, 140.0],
    [130.0, 90.0, 220.0, 140.0],
    // planters, with a gap at x 114..126
    [30.0, 78.5, 114.0, 81.5],
    [126.0, 78.5, 210.0, 81.5],
];
/// Crowd centres of the two trials and their spread (metres).
const CROWDS: [[f64; 2]; 2] = [[80.0, 86.0], [165.0, 86.0]];
const CROWD_SIGMA: f64 = 3.0;
const START: [f64; 2] = [8.0, 86.0];
const GOAL: [f64; 2] = [232.0, 86.0];
/// The robot's drive: east along the south lane, back west along the north lane.
const DRIVE: [[f64; 2]; 4] = [[10.0, 74.0], [230.0, 74.0], [230.0, 86.0], [10.0, 86.0]];
const SPACING: f64 = 3.0;
/// The camera sees a crowd from this close, within this half-angle of its heading.
const SEE_RANGE: f64 = 12.0;
const SEE_HALF_ANGLE: f64 = 0.6;
const FLIP: f64 = 0.05;

/// A fusion to plan on: its name, the geometric weight, and the two trials' weights.
type Weighting = (&'static str, f64, [f64; 2]);

/// True crowd density (0..1) of a trial at a point.
fn density(trial: usize, p: [f64; 2]) -> f64 {
    let c = CROWDS[trial];
    let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
    (-d2 / (2.0 * CROWD_SIGMA * CROWD_SIGMA)).exp()
}

fn campus() -> Result<OccupancyGrid> {
    let (w, h) = ((W_M / RES) as usize, (H_M / RES) as usize);
    let spec = GridSpec::new(w, h, RES, [0.0, 0.0])?;
    Ok(OccupancyGrid::from_blocks(spec, 1.0, &BLOCKS))
}

/// The simulated camera's answers along the drive for one trial.
fn answers(trial: usize, seed: u64) -> Vec<Observation> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut uniform = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = Vec::new();
    let (mut travelled, mut next) = (0.0, 0.0);
    for leg in DRIVE.windows(2) {
        let (a, b) = (leg[0], leg[1]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        while next <= travelled + len {
            let t = next - travelled;
            let p = [a[0] + dir[0] * t, a[1] + dir[1] * t];
            let c = CROWDS[trial];
            let v = [c[0] - p[0], c[1] - p[1]];
            let dist = (v[0] * v[0] + v[1] * v[1]).sqrt();
            let cos = (v[0] * dir[0] + v[1] * dir[1]) / dist.max(1e-9);
            let seen = dist < SEE_RANGE && cos > SEE_HALF_ANGLE.cos();
            let flip = uniform() < FLIP;
            let mut o = Observation::new(p[0], p[1], if seen != flip { 1.0 } else { 0.0 });
            o.yaw = Some(dir[1].atan2(dir[0]));
            o.layer = Some(format!("trial{}", trial + 1));
            out.push(o);
            next += SPACING;
        }
        travelled += len;
    }
    out
}

/// Crowd exposure of a route: the integral of a trial's true density along it (density·m).
fn exposure(trial: usize, spec: &GridSpec, route: &Route) -> f64 {
    route
        .cells
        .windows(2)
        .map(|w| {
            let (a, b) = (
                spec.cell_center(w[0].0, w[0].1),
                spec.cell_center(w[1].0, w[1].1),
            );
            let len = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            density(trial, mid) * len
        })
        .sum()
}

pub(crate) fn run(args: &DemoArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let bar = crate::progress_bar(6, args.quiet, "{bar:30} {pos}/{len} {msg}");
    let backend = args.backend.open()?;
    bar.set_message("campus and geometric layer");
    let occ = campus()?;
    let spec = *occ.spec();
    let params = SessionParams {
        inflation: Some(Inflation::default()),
        ..Default::default()
    };
    let mut session = Session::new(&occ, params, backend)?;
    let cell = |p: [f64; 2]| -> Result<Cell> {
        spec.world_to_cell(p[0], p[1])
            .context("demo point outside the campus")
    };
    let (s, g) = (cell(START)?, cell(GOAL)?);
    bar.inc(1);

    bar.set_message("crowd layers (GP)");
    // The paper's kernel: static in time, as its trials were mapped one at a time.
    let hyper = GpHyper::default();
    for trial in 0..2 {
        let name = format!("trial{}", trial + 1);
        let layer = session.add_gp_layer(LayerSpec::new(&name, hyper));
        session.observe(layer, answers(trial, 7 + trial as u64))?;
        session.write_layer(layer, &args.out.join(format!("crowd_{name}")))?;
    }
    bar.inc(1);

    bar.set_message("fusion at the paper's weightings, and routes");
    let weightings: [Weighting; 6] = [
        ("trial1 1:1", 1.0, [1.0, 0.0]),
        ("trial2 1:1", 1.0, [0.0, 1.0]),
        ("trial1 9:1", 9.0, [1.0, 0.0]),
        ("both 1:1:1", 1.0, [1.0, 1.0]),
        ("both 2:2:1", 2.0, [2.0, 1.0]),
        ("both 4:4:1", 4.0, [4.0, 1.0]),
    ];
    // The geometric layer alone: every crowd layer at weight 0.
    session.set_weights(1.0, &[0.0, 0.0])?;
    let shortest = session.plan_cells(s, g)?;
    let mut rows = vec![("geometric only (shortest)".to_string(), shortest.clone())];
    let mut fused = Vec::new();
    for (name, gw, ls) in weightings {
        session.set_weights(gw, &ls)?;
        rows.push((name.to_string(), session.plan_cells(s, g)?));
        fused.push((name, session.cost_map()?));
    }
    let geo = session.geometric().clone();
    bar.inc(2);

    bar.set_message("pictures");
    let blue = image::Rgb([30, 90, 255]);
    let magenta = image::Rgb([230, 0, 200]);
    render::save_png(
        &render::costmap_image(&geo, &[(&shortest.cells, blue, "SHORTEST")]),
        &args.out.join("route_shortest.png"),
    )?;
    for ((name, cm), (_, route)) in fused.iter().zip(rows.iter().skip(1)) {
        let file = format!("route_{}.png", name.replace([' ', ':'], "_"));
        render::save_png(
            &render::costmap_image(
                cm,
                &[
                    (&shortest.cells, blue, "SHORTEST"),
                    (&route.cells, magenta, &format!("CROWD-AWARE ({name})")),
                ],
            ),
            &args.out.join(file),
        )?;
    }
    bar.inc(2);
    bar.finish_and_clear();

    println!(
        "amg demo: {}×{} cells of {RES} m; start ({}, {}) m, goal ({}, {}) m; pictures in {}",
        spec.width(),
        spec.height(),
        START[0],
        START[1],
        GOAL[0],
        GOAL[1],
        args.out.display()
    );
    println!(
        "{:<28} {:>10} {:>16} {:>16}",
        "route", "length m", "exposure trial1", "exposure trial2"
    );
    for (name, r) in &rows {
        println!(
            "{:<28} {:>10.1} {:>16.2} {:>16.2}",
            name,
            r.length,
            exposure(0, &spec, r),
            exposure(1, &spec, r)
        );
    }
    Ok(())
}
