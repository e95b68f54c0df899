//! ROS 2 messages as CDR (`message_encoding` "cdr", schema encoding
//! "ros2msg"), decoded by `io::cdr_reader` (bounds-checked) and encoded by
//! the `cdr` crate, in the standard layouts
//! (common_interfaces; vision_msgs 4.x for detections), and the roles semloc
//! gives them. Field order and types follow the `.msg` definitions exactly:
//! CDR carries no field names.

use crate::replay::input::Role;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the epoch.
    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// Rotation about z (yaw), radians; any non-zero scale of the quaternion gives the same yaw.
    pub fn yaw(&self) -> f64 {
        let (w, x, y, z) = (self.w, self.x, self.y, self.z);
        (2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z)
    }
}

/// `geometry_msgs/msg/Pose` (position is a `Point`, same layout as `Vector3`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `sensor_msgs/msg/Imu`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Imu {
    pub header: Header,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct TwistWithCovariance {
    pub linear: Vector3,
    pub angular: Vector3,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped` (e.g. `/amcl_pose`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct PoseWithCovarianceStamped {
    pub header: Header,
    pub pose: PoseWithCovariance,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// Focal length `fx` and principal point `cx` (pixels) from `K`.
    pub fn fx_cx(&self) -> (f64, f64) {
        (self.k[0], self.k[2])
    }
}

/// `vision_msgs/msg/ObjectHypothesis`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct ObjectHypothesisWithPose {
    pub hypothesis: ObjectHypothesis,
    pub pose: PoseWithCovariance,
}

/// `vision_msgs/msg/Point2D`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Point2D {
    pub x: f64,
    pub y: f64,
}

/// `vision_msgs/msg/Pose2D` (not the deprecated `geometry_msgs/Pose2D`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Pose2D {
    pub position: Point2D,
    pub theta: f64,
}

/// `vision_msgs/msg/BoundingBox2D`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct BoundingBox2D {
    pub center: Pose2D,
    pub size_x: f64,
    pub size_y: f64,
}

/// `vision_msgs/msg/Detection2D`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Detection2D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox2D,
    pub id: String,
}

/// `vision_msgs/msg/Detection2DArray`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Detection2DArray {
    pub header: Header,
    pub detections: Vec<Detection2D>,
}

/// Encodes one message as little-endian CDR with its encapsulation header.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).expect("CDR encoding of a plain message cannot fail")
}

/// Decodes one CDR message (encapsulation header included), with every
/// length checked against the message (`io::cdr_reader`).
pub fn decode<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, DecodeError> {
    super::cdr_reader::from_bytes::<T>(data).map_err(|e| DecodeError(e.to_string()))
}

/// A CDR message that does not decode (what the reader found wrong).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CDR decoding failed: {0}")]
pub struct DecodeError(pub String);

impl From<DecodeError> for String {
    fn from(e: DecodeError) -> String {
        e.to_string()
    }
}

/// Why a channel gets no role.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NoRole {
    #[error("message encoding {0:?} is not cdr")]
    MessageEncoding(String),
    #[error("schema encoding {found:?} is not {expected}")]
    SchemaEncoding { found: String, expected: &'static str },
    #[error("type {0} has no role")]
    Type(String),
    #[error("JSON schema {0:?} is not one of semloc's")]
    JsonSchema(String),
}

impl Role {
    /// The ROS 2 type accepted for the role.
    pub fn ros2_type(self) -> &'static str {
        match self {
            Role::Imu => "sensor_msgs/msg/Imu",
            Role::Encoders => "sensor_msgs/msg/JointState",
            Role::Odometry => "nav_msgs/msg/Odometry",
            Role::GroundTruth => "geometry_msgs/msg/PoseWithCovarianceStamped",
            Role::Detections => "vision_msgs/msg/Detection2DArray",
            Role::CameraInfo => "sensor_msgs/msg/CameraInfo",
        }
    }
}

/// Topic choices per role, in `Role::ALL` order (imu, encoders, odometry,
/// ground truth, detections, camera info); `None` entries are left out.
pub fn role_topics(choices: [&Option<String>; 6]) -> std::collections::BTreeMap<Role, String> {
    Role::ALL.into_iter().zip(choices).filter_map(|(r, t)| t.clone().map(|t| (r, t))).collect()
}

/// `pkg/msg/Type` for `pkg/Type` or `pkg/msg/Type` (rosbag2 writes both forms).
pub fn normalise_type(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

/// The role a ROS 2 channel gets from its schema, or why it gets none.
pub fn role_for(message_encoding: &str, schema_encoding: &str, schema_name: &str) -> Result<Role, NoRole> {
    if message_encoding != "cdr" {
        return Err(NoRole::MessageEncoding(message_encoding.into()));
    }
    if schema_encoding != "ros2msg" {
        return Err(NoRole::SchemaEncoding { found: schema_encoding.into(), expected: "ros2msg" });
    }
    let ty = normalise_type(schema_name);
    Role::ALL.into_iter().find(|r| r.ros2_type() == ty).ok_or_else(|| NoRole::Type(schema_name.into()))
}

/// `ros2msg` schema texts (the `.msg` definitions with their dependencies,
/// in rosbag2's layout) for the types semloc writes.
pub mod schemas {
    const SEP: &str = "================================================================================\n";

    fn join(main: &str, deps: &[(&str, &str)]) -> String {
        let mut s = main.to_string();
        for (name, body) in deps {
            s.push_str(SEP);
            s.push_str(&format!("MSG: {name}\n{body}"));
        }
        s
    }

    const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
    const HEADER: (&str, &str) = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n");
    const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
    const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
    const QUATERNION: (&str, &str) = ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n");
    const POSE: (&str, &str) = ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n");
    const POSE_COV: (&str, &str) = ("geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance\n");

    pub fn imu() -> String {
        join(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
             geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
             geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &[HEADER, TIME, QUATERNION, VECTOR3],
        )
    }

    pub fn joint_state() -> String {
        join("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n", &[HEADER, TIME])
    }

    pub fn pose_with_covariance_stamped() -> String {
        join("std_msgs/Header header\nPoseWithCovariance pose\n", &[HEADER, TIME, POSE_COV, POSE, POINT, QUATERNION])
    }

    pub fn camera_info() -> String {
        join(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n\
             float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
            &[
                HEADER,
                TIME,
                ("sensor_msgs/RegionOfInterest", "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"),
            ],
        )
    }

    pub fn detection_2d_array() -> String {
        join(
            "std_msgs/Header header\nDetection2D[] detections\n",
            &[
                HEADER,
                TIME,
                ("vision_msgs/Detection2D", "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id\n"),
                ("vision_msgs/ObjectHypothesisWithPose", "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"),
                ("vision_msgs/ObjectHypothesis", "string class_id\nfloat64 score\n"),
                POSE_COV,
                POSE,
                POINT,
                QUATERNION,
                ("vision_msgs/BoundingBox2D", "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n"),
                ("vision_msgs/Pose2D", "vision_msgs/Point2D position\nfloat64 theta\n"),
                ("vision_msgs/Point2D", "float64 x\nfloat64 y\n"),
            ],
        )
    }
}
