//! ROS 2 messages as CDR (`message_encoding` "cdr", schema encoding
//! "ros2msg"), decoded with the `cdr` crate into the standard layouts
//! (common_interfaces; vision_msgs 4.x for detections), and the roles semloc
//! gives them. Field order and types follow the `.msg` definitions exactly:
//! CDR carries no field names.

use serde::Deserialize;
use serde_big_array::BigArray;

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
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
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// Rotation about z (yaw), radians.
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y)).atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
}

/// `geometry_msgs/msg/Pose` (position is a `Point`, same layout as `Vector3`).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `sensor_msgs/msg/Imu`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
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
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct TwistWithCovariance {
    pub linear: Vector3,
    pub angular: Vector3,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped` (e.g. `/amcl_pose`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct PoseWithCovarianceStamped {
    pub header: Header,
    pub pose: PoseWithCovariance,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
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
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

/// `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct ObjectHypothesisWithPose {
    pub hypothesis: ObjectHypothesis,
    pub pose: PoseWithCovariance,
}

/// `vision_msgs/msg/Point2D`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Point2D {
    pub x: f64,
    pub y: f64,
}

/// `vision_msgs/msg/Pose2D` (not the deprecated `geometry_msgs/Pose2D`).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Pose2D {
    pub position: Point2D,
    pub theta: f64,
}

/// `vision_msgs/msg/BoundingBox2D`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct BoundingBox2D {
    pub center: Pose2D,
    pub size_x: f64,
    pub size_y: f64,
}

/// `vision_msgs/msg/Detection2D`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Detection2D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox2D,
    pub id: String,
}

/// `vision_msgs/msg/Detection2DArray`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct Detection2DArray {
    pub header: Header,
    pub detections: Vec<Detection2D>,
}

/// Decodes one CDR message (encapsulation header included).
pub fn decode<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, String> {
    cdr::deserialize::<T>(data).map_err(|e| format!("CDR decoding failed: {e}"))
}

/// What semloc does with a channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    Imu,
    Encoders,
    Odometry,
    GroundTruth,
    Detections,
    CameraInfo,
}

impl Role {
    pub const ALL: [Role; 6] = [Role::Imu, Role::Encoders, Role::Odometry, Role::GroundTruth, Role::Detections, Role::CameraInfo];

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

    /// Lower-case name used on the command line (`--imu-topic`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Role::Imu => "imu",
            Role::Encoders => "encoders",
            Role::Odometry => "odometry",
            Role::GroundTruth => "ground-truth",
            Role::Detections => "detections",
            Role::CameraInfo => "camera-info",
        }
    }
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
pub fn role_for(message_encoding: &str, schema_encoding: &str, schema_name: &str) -> Result<Role, String> {
    if message_encoding != "cdr" {
        return Err(format!("message encoding {message_encoding:?} is not cdr"));
    }
    if schema_encoding != "ros2msg" {
        return Err(format!("schema encoding {schema_encoding:?} is not ros2msg"));
    }
    let ty = normalise_type(schema_name);
    Role::ALL.into_iter().find(|r| r.ros2_type() == ty).ok_or_else(|| format!("type {schema_name} has no role"))
}
