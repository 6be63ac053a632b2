//! What the benches share: the device they time the GPU rows on, and the campus.

use amg_engine::GridSpec;
use amg_engine::formats::OccupancyGrid;
use amg_engine::gpu::Gpu;

/// A campus of `n`² cells of `res` metres: four buildings around two avenues that cross at
/// its centre, and a loop along the avenues with a point every 3 m, each marked where a
/// crowd stands (near the west avenue's middle).
#[allow(dead_code, reason = "each bench uses what it needs")]
pub(crate) fn campus(n: usize, res: f64) -> (OccupancyGrid, Vec<([f64; 2], bool)>) {
    let side = n as f64 * res;
    let spec = GridSpec::new(n, n, res, [0.0, 0.0]).expect("grid");
    let b = |x0: f64, y0: f64, x1: f64, y1: f64| [x0 * side, y0 * side, x1 * side, y1 * side];
    let blocks = [
        b(0.1, 0.1, 0.45, 0.4),
        b(0.55, 0.1, 0.9, 0.4),
        b(0.1, 0.6, 0.45, 0.9),
        b(0.55, 0.6, 0.9, 0.9),
    ];
    let occ = OccupancyGrid::from_blocks(spec, 0.5, &blocks);
    let mut points = Vec::new();
    let (a, z) = (0.05 * side, 0.95 * side);
    let mut d = 0.0;
    while d < 4.0 * (z - a) {
        let t = d % (z - a);
        let p = match (d / (z - a)) as usize {
            0 => [a + t, 0.5 * side],
            1 => [0.5 * side, a + t],
            2 => [z - t, 0.5 * side - 2.0],
            _ => [0.5 * side - 2.0, z - t],
        };
        points.push((p, in_crowd(p, side)));
        d += 3.0;
    }
    (occ, points)
}

/// Whether point `p` of the campus of side `side` metres lies in its crowd: a disc of radius
/// 0.08 of the side, 0.3 of the way along the east–west avenue.
#[allow(dead_code, reason = "each bench uses what it needs")]
pub(crate) fn in_crowd(p: [f64; 2], side: f64) -> bool {
    ((p[0] - 0.3 * side).powi(2) + (p[1] - 0.5 * side).powi(2)).sqrt() < 0.08 * side
}

/// Opens any adapter (software ones included) for a bench group's GPU rows, printing which,
/// or why the rows are skipped.
#[allow(dead_code, reason = "each bench uses what it needs")]
pub(crate) fn open_gpu(group: &str) -> Option<Gpu> {
    match Gpu::open(true) {
        Ok(Some(gpu)) => {
            println!(
                "{group}: GPU rows on {} ({}, {})",
                gpu.adapter().name,
                gpu.adapter().backend,
                gpu.adapter().device_type
            );
            Some(gpu)
        }
        Ok(None) => {
            println!("{group}: GPU rows skipped, wgpu finds no adapter");
            None
        }
        Err(e) => {
            println!("{group}: GPU rows skipped, {e}");
            None
        }
    }
}
