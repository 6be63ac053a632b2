//! The bytes of every ROS 2 message `amg ros` speaks equal rosbags' serialization of the
//! same values (golden files in `tests/fixtures/ros/` for Jazzy and `humble/` beside them for
//! Humble, written by `gen_golden.py` there):
//! serialized with the CDR serializer RustDDS uses, and read back from the golden bytes.

use amg_ros::msg::*;
use byteorder::LittleEndian;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fmt::Debug;

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

fn pose(x: f64, y: f64, z: f64, w: f64) -> Pose {
    Pose {
        position: Point { x, y, z: -0.5 },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z,
            w,
        },
    }
}

fn cov() -> [f64; 36] {
    std::array::from_fn(|i| i as f64 * 0.25 - 1.0)
}

/// Serializes `value` as RustDDS does and compares with the golden files of Jazzy and of
/// Humble; reads each golden payload back and compares with `value`.
fn check<M: Serialize + DeserializeOwned + PartialEq + Debug>(file: &str, value: M) {
    let ours = cdr_encoding::to_vec::<M, LittleEndian>(&value).expect("serializes");
    for distro in ["", "humble/"] {
        let path = format!(
            "{}/tests/fixtures/ros/{distro}{file}.cdr",
            env!("CARGO_MANIFEST_DIR")
        );
        let golden = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        // rosbags writes the encapsulation header: CDR little-endian, options 0.
        assert_eq!(&golden[..4], &[0, 1, 0, 0], "{path}: encapsulation");
        assert_eq!(ours, &golden[4..], "{path}: bytes differ");
        let (back, used): (M, usize) =
            cdr_encoding::from_bytes::<M, LittleEndian>(&golden[4..]).expect("deserializes");
        assert_eq!(used, golden.len() - 4, "{path}: bytes left over");
        assert_eq!(back, value, "{path}: read back");
    }
}

#[test]
fn every_message_equals_rosbags_bytes() {
    check(
        "builtin_interfaces__Time",
        Time {
            sec: -7,
            nanosec: 999_999_999,
        },
    );
    check("std_msgs__Header", header(1_700_000_000, 5, "map"));
    check(
        "geometry_msgs__Point",
        Point {
            x: 1.5,
            y: -2.25,
            z: 1e-9,
        },
    );
    check(
        "geometry_msgs__PointStamped",
        PointStamped {
            header: header(12, 250_000_000, "odom_x"),
            point: Point {
                x: 3.0,
                y: 4.0,
                z: 0.0,
            },
        },
    );
    check(
        "geometry_msgs__PoseStamped",
        PoseStamped {
            header: header(13, 1, "a"),
            pose: pose(10.0, 20.0, 0.6, 0.8),
        },
    );
    check(
        "geometry_msgs__PoseWithCovarianceStamped",
        PoseWithCovarianceStamped {
            header: header(14, 2, "map"),
            pose: PoseWithCovariance {
                pose: pose(-1.0, 2.0, 0.0, 1.0),
                covariance: cov(),
            },
        },
    );
    let mut reversed = cov();
    reversed.reverse();
    check(
        "nav_msgs__Odometry",
        Odometry {
            header: header(15, 3, "odom"),
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: pose(0.5, 0.25, 0.0, 1.0),
                covariance: cov(),
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3 {
                        x: 1.0,
                        y: 0.0,
                        z: 0.0,
                    },
                    angular: Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: -0.5,
                    },
                },
                covariance: reversed,
            },
        },
    );
    let info = |resolution: f32| MapMetaData {
        map_load_time: Time { sec: 1, nanosec: 2 },
        resolution,
        width: 3,
        height: 2,
        origin: pose(-5.0, 2.5, 0.0, 1.0),
    };
    check("nav_msgs__MapMetaData", info(0.1));
    check(
        "nav_msgs__OccupancyGrid",
        OccupancyGrid {
            header: header(16, 4, "map"),
            info: info(0.05),
            data: vec![-1, 0, 1, 50, 99, 100],
        },
    );
    let h = header(17, 5, "map");
    check(
        "nav_msgs__Path",
        Path {
            header: h.clone(),
            poses: vec![
                PoseStamped {
                    header: h.clone(),
                    pose: pose(0.05, 0.15, 0.0, 1.0),
                },
                PoseStamped {
                    header: h,
                    pose: pose(0.15, 0.25, 0.38268343236508984, 0.9238795325112867),
                },
            ],
        },
    );
    check(
        "map_msgs__OccupancyGridUpdate",
        OccupancyGridUpdate {
            header: header(18, 6, "map"),
            x: 2,
            y: -1,
            width: 2,
            height: 1,
            data: vec![7, -1],
        },
    );
    check(
        "nav2_msgs__CostmapFilterInfo",
        CostmapFilterInfo {
            header: header(19, 7, "map"),
            filter_type: 0,
            filter_mask_topic: "/amg/costmap".into(),
            base: 0.0,
            multiplier: 1.0,
        },
    );
    check(
        "sensor_msgs__CompressedImage",
        CompressedImage {
            header: header(20, 8, "camera"),
            format: "jpeg".into(),
            data: vec![0xFF, 0xD8, 0xFF, 0xD9, 0x00],
        },
    );
    assert_eq!(TYPE_NAMES.len(), 13);
}
