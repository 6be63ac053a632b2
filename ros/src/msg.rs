//! The ROS 2 messages `amg ros` speaks, as serde structs whose fields follow the `.msg`
//! definitions in order (CDR serializes a struct's fields in declaration order, so the
//! order is the wire format). Names are the ROS ones; the wire type names are in
//! [`TYPE_NAMES`]. Checked byte for byte against `rosbags`' serialization
//! (`tests/fixtures/ros/`).

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time `t` seconds after the epoch (negative and non-finite times are 0).
    pub fn from_secs(t: f64) -> Time {
        if !(t.is_finite() && t > 0.0) {
            return Time::default();
        }
        let sec = t.floor();
        let mut nanosec = ((t - sec) * 1e9).round() as u32;
        let mut sec = sec.min(i32::MAX as f64) as i32;
        if nanosec >= 1_000_000_000 {
            nanosec -= 1_000_000_000;
            sec = sec.saturating_add(1);
        }
        Time { sec, nanosec }
    }

    /// Seconds since the epoch.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When.
    pub stamp: Time,
    /// In which frame.
    pub frame_id: String,
}

/// `geometry_msgs/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Metres.
    pub z: f64,
}

/// `geometry_msgs/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation.
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A rotation of `yaw` radians about z.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (0.5 * yaw).sin(),
            w: (0.5 * yaw).cos(),
        }
    }

    /// The rotation's yaw about z, radians (the heading of a ground robot).
    pub fn yaw(&self) -> f64 {
        let siny = 2.0 * (self.w * self.z + self.x * self.y);
        let cosy = 1.0 - 2.0 * (self.y * self.y + self.z * self.z);
        siny.atan2(cosy)
    }
}

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Where.
    pub position: Point,
    /// Facing.
    pub orientation: Quaternion,
}

/// `geometry_msgs/PointStamped`: an answer (`~/crowd`, `~/free`), or RViz's "Publish
/// Point".
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointStamped {
    /// Time and frame.
    pub header: Header,
    /// The point.
    pub point: Point,
}

/// `geometry_msgs/PoseStamped`: a goal (RViz's "2D Goal Pose"), or a pose of a path.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Time and frame.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance of (x, y, z, roll, pitch, yaw).
    #[serde(with = "covariance")]
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        PoseWithCovariance {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/PoseWithCovarianceStamped`, as amcl publishes on `/amcl_pose`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    /// Time and frame.
    pub header: Header,
    /// The pose.
    pub pose: PoseWithCovariance,
}

/// `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6×6 covariance.
    #[serde(with = "covariance")]
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        TwistWithCovariance {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Time and the pose's frame.
    pub header: Header,
    /// The twist's frame.
    pub child_frame_id: String,
    /// The pose.
    pub pose: PoseWithCovariance,
    /// The twist.
    pub twist: TwistWithCovariance,
}

/// `nav_msgs/MapMetaData`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was loaded.
    pub map_load_time: Time,
    /// Metres per cell.
    pub resolution: f32,
    /// Cells.
    pub width: u32,
    /// Cells.
    pub height: u32,
    /// Cell (0, 0)'s corner in the map frame.
    pub origin: Pose,
}

/// `nav_msgs/OccupancyGrid`: row-major, row 0 at the origin (the bottom).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Time and frame.
    pub header: Header,
    /// The grid.
    pub info: MapMetaData,
    /// −1 unknown, 0 … 100.
    pub data: Vec<i8>,
}

/// `nav_msgs/Path`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Path {
    /// Time and frame.
    pub header: Header,
    /// The poses, start first.
    pub poses: Vec<PoseStamped>,
}

/// `map_msgs/OccupancyGridUpdate`: a window of an `OccupancyGrid`, row 0 at its bottom.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct OccupancyGridUpdate {
    /// Time and frame.
    pub header: Header,
    /// The window's first column.
    pub x: i32,
    /// The window's first row (from the bottom).
    pub y: i32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Row-major values, as the grid's.
    pub data: Vec<i8>,
}

/// `nav2_msgs/CostmapFilterInfo`: tells nav2's costmap filters which mask to read, and how.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CostmapFilterInfo {
    /// Time and frame.
    pub header: Header,
    /// 0: keepout/lanes, 1: speed limit in %, 2: speed limit in m/s.
    #[serde(rename = "type")]
    pub filter_type: u8,
    /// The mask topic.
    pub filter_mask_topic: String,
    /// The mask's value offset.
    pub base: f32,
    /// The mask's value multiplier.
    pub multiplier: f32,
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Time and the camera's frame.
    pub header: Header,
    /// `jpeg`, `png`, or `rgb8; jpeg compressed bgr8` and the like.
    pub format: String,
    /// The compressed bytes.
    pub data: Vec<u8>,
}

/// The ROS 2 type of each message, `(package, name)`: DDS matches topics by it (as
/// `package::msg::dds_::Name_`).
pub const TYPE_NAMES: [(&str, &str); 13] = [
    ("builtin_interfaces", "Time"),
    ("std_msgs", "Header"),
    ("geometry_msgs", "Point"),
    ("geometry_msgs", "PointStamped"),
    ("geometry_msgs", "PoseStamped"),
    ("geometry_msgs", "PoseWithCovarianceStamped"),
    ("nav_msgs", "Odometry"),
    ("nav_msgs", "MapMetaData"),
    ("nav_msgs", "OccupancyGrid"),
    ("nav_msgs", "Path"),
    ("map_msgs", "OccupancyGridUpdate"),
    ("nav2_msgs", "CostmapFilterInfo"),
    ("sensor_msgs", "CompressedImage"),
];

/// `float64[36]`, a fixed-size array: CDR writes its 36 values with no length (serde
/// derives arrays only up to 32 elements).
mod covariance {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(v: &[f64; 36], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }

    struct Array;

    impl<'de> Visitor<'de> for Array {
        type Value = [f64; 36];

        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("36 float64 values")
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 36], A::Error> {
            let mut out = [0.0; 36];
            for (i, x) in out.iter_mut().enumerate() {
                *x = seq
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?;
            }
            Ok(out)
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 36], D::Error> {
        d.deserialize_tuple(36, Array)
    }
}
