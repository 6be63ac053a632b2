//! Makes the small campus in `examples/campus/`: a map_server map of buildings and
//! walkways (80 m × 60 m at 0.2 m) and a robot's crowd/free answers every 3 m along a loop
//! of the walkways, with a crowd beside one walkway. The answers follow the paper's
//! Table I: `free` while the crowd is far, `crowd` when it is close and ahead, `free` once
//! it has been passed.
//!
//! Run: `cargo run --release --example make_campus` (rewrites `examples/campus/`).

use amg_engine::GridSpec;
use amg_engine::formats::OccupancyGrid;
use amg_engine::formats::map_server::{self, MapYaml};
use amg_engine::formats::observations;
use amg_engine::observation::{Label, Observation};
use std::path::Path;

const RES: f64 = 0.2;
const W_M: f64 = 80.0;
const H_M: f64 = 60.0;
/// Buildings: (x0, y0, x1, y1) in metres.
const BUILDINGS: [[f64; 4]; 5] = [
    [6.0, 6.0, 30.0, 24.0],
    [38.0, 6.0, 74.0, 20.0],
    [6.0, 34.0, 22.0, 54.0],
    [30.0, 30.0, 52.0, 54.0],
    [60.0, 28.0, 74.0, 54.0],
];
/// Where the crowd stands (on the walkway between the two lower buildings).
const CROWD: [f64; 2] = [34.0, 14.0];
/// The robot's route along the walkways, corner by corner; it walks through the crowd.
const ROUTE: [[f64; 2]; 8] = [
    [3.0, 3.0],
    [34.0, 3.0],
    [34.0, 27.0],
    [77.0, 27.0],
    [77.0, 57.0],
    [26.0, 57.0],
    [26.0, 28.0],
    [3.0, 28.0],
];
/// Answers every 3 m, as in the paper.
const SPACING: f64 = 3.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/campus");
    std::fs::create_dir_all(&dir)?;
    let (w, h) = ((W_M / RES) as usize, (H_M / RES) as usize);
    let spec = GridSpec::new(w, h, RES, [0.0, 0.0])?;
    let grid = OccupancyGrid::from_blocks(spec, 1.0, &BUILDINGS);
    map_server::write(
        &dir.join("map.yaml"),
        &MapYaml::new(dir.join("map.pgm"), RES, [0.0, 0.0]),
        &grid,
        "",
    )?;

    let mut obs = Vec::new();
    let mut travelled = 0.0;
    let mut next = 0.0;
    let mut t = 0.0;
    for leg in ROUTE.windows(2) {
        let (a, b) = (leg[0], leg[1]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let dir_v = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        while next <= travelled + len {
            let s = next - travelled;
            let p = [a[0] + dir_v[0] * s, a[1] + dir_v[1] * s];
            let to_crowd = [CROWD[0] - p[0], CROWD[1] - p[1]];
            let dist = (to_crowd[0].powi(2) + to_crowd[1].powi(2)).sqrt();
            let ahead = (to_crowd[0] * dir_v[0] + to_crowd[1] * dir_v[1]) / dist.max(1e-9);
            // Table I: far → free; close and ahead → crowd; passed → free.
            let label = if dist < 10.0 && ahead > 0.3 {
                Label::Crowd
            } else {
                Label::Free
            };
            obs.push(Observation {
                x: p[0],
                y: p[1],
                label,
                t: Some(t),
                yaw: Some(dir_v[1].atan2(dir_v[0])),
                layer: Some("trial1".into()),
                weight: 1.0,
                image: Some(format!("frames/{:04}.jpg", obs.len())),
                raw: Some(label.as_str().into()),
                line: 0,
            });
            next += SPACING;
            t += SPACING / 1.2;
        }
        travelled += len;
    }
    observations::write(&dir.join("observations.csv"), &obs)?;
    println!(
        "wrote {} ({}×{} cells) and {} observations",
        dir.display(),
        w,
        h,
        obs.len()
    );
    Ok(())
}
