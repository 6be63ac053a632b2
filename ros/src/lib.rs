//! amg-ros: what `amg ros` publishes, built from what the engine's session computed: the
//! fused cost map as a nav2 costmap-filter mask, the crowd mean for RViz, the dirty window
//! as an update, and routes as paths. Plain data ([`msg`]) with no DDS stack: the node that
//! moves these messages lives in the `amg` binary behind its `ros` feature (it shares
//! `amg live`'s journal and setup), and any CDR serializer writes them.
//!
//! # The mask encoding
//!
//! nav2's costmap filters read a `nav_msgs/OccupancyGrid` mask back as a cost
//! `round(v·254/100)` (`nav2_costmap_2d::Costmap2D` from an occupancy grid), skip −1 and
//! keep the larger of the mask's cost and the costmap's. So amg sends a cost `c ≤ 254` as
//! `v = round(c·100/254)` and unknown (255) as −1: nav2 reads back every cost within 1 of
//! amg's, the lethal 254 exactly, the inscribed 253 as 254.
//!
//! ```
//! use amg_ros::{keepout_cost, mask_value};
//! assert_eq!(mask_value(254), 100);
//! assert_eq!(keepout_cost(mask_value(126)), Some(127));
//! assert_eq!(mask_value(255), -1);
//! ```

pub mod msg;

use amg_engine::GridSpec;
use amg_engine::costmap::{CostMap, LETHAL, NO_INFORMATION};
use amg_engine::plan::Cell;
use msg::{
    CostmapFilterInfo, Header, MapMetaData, OccupancyGrid, OccupancyGridUpdate, Path, Point,
    PointStamped, Pose, PoseStamped, Quaternion, Time,
};

/// The mask value of a cost: `round(c·100/254)` for `c ≤ 254`, −1 for unknown (255).
pub fn mask_value(cost: u8) -> i8 {
    if cost == NO_INFORMATION {
        -1
    } else {
        (cost as f64 * 100.0 / LETHAL as f64).round() as i8
    }
}

/// The cost nav2's costmap filters read a mask value back as: `round(v·254/100)`, `None`
/// for −1 (skipped). Values outside −1 … 100 are `None` too.
pub fn keepout_cost(v: i8) -> Option<u8> {
    (0..=100)
        .contains(&v)
        .then(|| (v as f64 * LETHAL as f64 / 100.0).round() as u8)
}

/// A grid's `info`: resolution, size, and the origin (cell (0, 0)'s outer corner, the
/// bottom-left of the map) with no rotation.
pub fn map_info(spec: &GridSpec, load_time: Time) -> MapMetaData {
    let [x0, y0] = spec.origin();
    MapMetaData {
        map_load_time: load_time,
        resolution: spec.resolution() as f32,
        width: spec.width() as u32,
        height: spec.height() as u32,
        origin: Pose {
            position: Point {
                x: x0,
                y: y0,
                z: 0.0,
            },
            orientation: Quaternion::default(),
        },
    }
}

/// `values` (row-major, amg's row 0 at the top) with the rows of the window
/// `[row0, row1, col0, col1]` in the occupancy grid's order: its bottom row first.
fn bottom_up<T: Copy>(
    spec: &GridSpec,
    window: [usize; 4],
    mut value: impl FnMut(usize) -> T,
) -> Vec<T> {
    let [r0, r1, c0, c1] = window;
    let mut out = Vec::with_capacity((r1 - r0) * (c1 - c0));
    for r in (r0..r1).rev() {
        for c in c0..c1 {
            out.push(value(spec.index(r, c)));
        }
    }
    out
}

/// The fused cost map as a nav2 costmap-filter mask ([`mask_value`] of every cell), row 0
/// at the bottom.
pub fn cost_mask(costs: &CostMap, header: Header, load_time: Time) -> OccupancyGrid {
    let spec = costs.spec();
    let whole = [0, spec.height(), 0, spec.width()];
    OccupancyGrid {
        header,
        info: map_info(spec, load_time),
        data: bottom_up(spec, whole, |i| mask_value(costs.data()[i])),
    }
}

/// The crowd mean as an occupancy grid for RViz: `round(100·clamp(μ, 0, 1))`, row 0 at
/// the bottom.
pub fn mean_grid(spec: &GridSpec, mean: &[f64], header: Header, load_time: Time) -> OccupancyGrid {
    let whole = [0, spec.height(), 0, spec.width()];
    OccupancyGrid {
        header,
        info: map_info(spec, load_time),
        data: bottom_up(spec, whole, |i| {
            let m = mean[i];
            if m.is_finite() {
                (100.0 * m.clamp(0.0, 1.0)).round() as i8
            } else {
                -1
            }
        }),
    }
}

/// The window `[row0, row1, col0, col1]` (amg's rows, end exclusive) of the cost mask as a
/// `map_msgs/OccupancyGridUpdate`: `x` its first column, `y` its bottom row counted from
/// the grid's bottom, its rows bottom first.
pub fn cost_update(costs: &CostMap, window: [usize; 4], header: Header) -> OccupancyGridUpdate {
    let spec = costs.spec();
    let [r0, r1, c0, c1] = window;
    let (r1, c1) = (r1.min(spec.height()), c1.min(spec.width()));
    let window = [r0.min(r1), r1, c0.min(c1), c1];
    OccupancyGridUpdate {
        header,
        x: window[2] as i32,
        y: (spec.height() - window[1]) as i32,
        width: (window[3] - window[2]) as u32,
        height: (window[1] - window[0]) as u32,
        data: bottom_up(spec, window, |i| mask_value(costs.data()[i])),
    }
}

/// A route's cells as a path of poses at the cells' centres, each facing the next (the
/// last facing as the one before it).
pub fn path(spec: &GridSpec, cells: &[Cell], header: Header) -> Path {
    let centres: Vec<[f64; 2]> = cells
        .iter()
        .map(|(r, c)| spec.cell_center(*r, *c))
        .collect();
    let mut yaw = 0.0;
    let poses = centres
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if let Some(q) = centres.get(k + 1) {
                yaw = (q[1] - p[1]).atan2(q[0] - p[0]);
            }
            PoseStamped {
                header: header.clone(),
                pose: Pose {
                    position: Point {
                        x: p[0],
                        y: p[1],
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(yaw),
                },
            }
        })
        .collect();
    Path { header, poses }
}

/// A point answer as amg's camera loop placed it, stamped with its image's time.
pub fn point(at: [f64; 2], header: Header) -> PointStamped {
    PointStamped {
        header,
        point: Point {
            x: at[0],
            y: at[1],
            z: 0.0,
        },
    }
}

/// What nav2's costmap filters are told of amg's mask: a keepout filter (type 0) on
/// `mask_topic`, base 0, multiplier 1.
pub fn filter_info(mask_topic: &str, header: Header) -> CostmapFilterInfo {
    CostmapFilterInfo {
        header,
        filter_type: 0,
        filter_mask_topic: mask_topic.to_string(),
        base: 0.0,
        multiplier: 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nav2_reads_every_cost_back_within_one() {
        for c in 0..=254u8 {
            let v = mask_value(c);
            assert!((0..=100).contains(&v), "{c} → {v}");
            let back = keepout_cost(v).expect("a cost");
            assert!((back as i32 - c as i32).abs() <= 1, "{c} → {v} → {back}");
        }
        assert_eq!(keepout_cost(mask_value(0)), Some(0));
        assert_eq!(keepout_cost(mask_value(254)), Some(254));
        assert_eq!(keepout_cost(mask_value(253)), Some(254));
        assert_eq!(mask_value(255), -1);
        assert_eq!(keepout_cost(-1), None);
        assert_eq!(keepout_cost(101), None);
    }

    #[test]
    fn grids_are_sent_bottom_row_first() {
        let spec = GridSpec::new(3, 2, 0.5, [1.0, 2.0]).expect("grid");
        // amg's row 0 (top): 0, 127, 254; row 1 (bottom): 255, 1, 2.
        let costs = CostMap::new(spec, vec![0, 127, 254, 255, 1, 2]).expect("costs");
        let g = cost_mask(&costs, Header::default(), Time::default());
        assert_eq!(g.data, vec![-1, 0, 1, 0, 50, 100]);
        assert_eq!(
            (g.info.width, g.info.height, g.info.resolution),
            (3, 2, 0.5)
        );
        assert_eq!(
            (g.info.origin.position.x, g.info.origin.position.y),
            (1.0, 2.0)
        );
        // The window of amg's row 0, columns 1..3: the grid's row 1 (y = 1), x = 1.
        let u = cost_update(&costs, [0, 1, 1, 3], Header::default());
        assert_eq!((u.x, u.y, u.width, u.height), (1, 1, 2, 1));
        assert_eq!(u.data, vec![50, 100]);
        // The grid's cell (x, y) in the update is the full grid's data[(y)·w + x].
        for (k, v) in u.data.iter().enumerate() {
            let (gx, gy) = (u.x as usize + k % 2, u.y as usize + k / 2);
            assert_eq!(*v, g.data[gy * 3 + gx]);
        }
        let m = mean_grid(
            &spec,
            &[0.0, 0.5, 1.2, f64::NAN, -0.1, 0.254],
            Header::default(),
            Time::default(),
        );
        assert_eq!(m.data, vec![-1, 0, 25, 0, 50, 100]);
    }

    #[test]
    fn paths_face_their_next_pose() {
        let spec = GridSpec::new(4, 4, 1.0, [0.0, 0.0]).expect("grid");
        let p = path(&spec, &[(3, 0), (3, 1), (2, 2)], Header::default());
        assert_eq!(p.poses.len(), 3);
        assert_eq!(
            (p.poses[0].pose.position.x, p.poses[0].pose.position.y),
            (0.5, 0.5)
        );
        assert!(p.poses[0].pose.orientation.yaw().abs() < 1e-12);
        let diag = std::f64::consts::FRAC_PI_4;
        assert!((p.poses[1].pose.orientation.yaw() - diag).abs() < 1e-12);
        assert!((p.poses[2].pose.orientation.yaw() - diag).abs() < 1e-12);
    }

    #[test]
    fn times_split_into_seconds_and_nanoseconds() {
        let t = Time::from_secs(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert_eq!(Time::from_secs(-3.0), Time::default());
        let t = Time::from_secs(1.999_999_999_9);
        assert_eq!((t.sec, t.nanosec), (2, 0));
        assert!((Time::from_secs(7.5).secs() - 7.5).abs() < 1e-12);
    }
}
