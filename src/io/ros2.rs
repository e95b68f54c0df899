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

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id`'s pose in `header.frame_id`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `vision_msgs/msg/BoundingBox3D`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
pub struct BoundingBox3D {
    pub center: Pose,
    pub size: Vector3,
}

/// `vision_msgs/msg/Detection3D`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Detection3D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox3D,
    pub id: String,
}

/// `vision_msgs/msg/Detection3DArray`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Detection3DArray {
    pub header: Header,
    pub detections: Vec<Detection3D>,
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/CompressedImage` (`format`: `jpeg`, `png`, or e.g. `rgb8; jpeg compressed bgr8`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

/// The first fields of `sensor_msgs/msg/Image` (the pixels are not read).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct ImageStart {
    pub header: Header,
    pub height: u32,
    pub width: u32,
}

/// The ROS 2 message types semloc reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MsgType {
    Imu,
    JointState,
    Odometry,
    PoseWithCovarianceStamped,
    Detection2DArray,
    Detection3DArray,
    CameraInfo,
    TfMessage,
    Image,
    CompressedImage,
}

impl MsgType {
    pub const ALL: [MsgType; 10] = [
        MsgType::Imu,
        MsgType::JointState,
        MsgType::Odometry,
        MsgType::PoseWithCovarianceStamped,
        MsgType::Detection2DArray,
        MsgType::Detection3DArray,
        MsgType::CameraInfo,
        MsgType::TfMessage,
        MsgType::Image,
        MsgType::CompressedImage,
    ];

    /// `pkg/msg/Type`.
    pub fn name(self) -> &'static str {
        match self {
            MsgType::Imu => "sensor_msgs/msg/Imu",
            MsgType::JointState => "sensor_msgs/msg/JointState",
            MsgType::Odometry => "nav_msgs/msg/Odometry",
            MsgType::PoseWithCovarianceStamped => "geometry_msgs/msg/PoseWithCovarianceStamped",
            MsgType::Detection2DArray => "vision_msgs/msg/Detection2DArray",
            MsgType::Detection3DArray => "vision_msgs/msg/Detection3DArray",
            MsgType::CameraInfo => "sensor_msgs/msg/CameraInfo",
            MsgType::TfMessage => "tf2_msgs/msg/TFMessage",
            MsgType::Image => "sensor_msgs/msg/Image",
            MsgType::CompressedImage => "sensor_msgs/msg/CompressedImage",
        }
    }

    /// The type of a schema name (`pkg/Type` or `pkg/msg/Type`).
    pub fn of(schema_name: &str) -> Option<MsgType> {
        let ty = normalise_type(schema_name);
        Self::ALL.into_iter().find(|t| t.name() == ty)
    }

    /// The role a channel of this type gets unless a topic option says otherwise.
    pub fn role(self) -> Role {
        match self {
            MsgType::Imu => Role::Imu,
            MsgType::JointState => Role::Encoders,
            MsgType::Odometry => Role::Odometry,
            MsgType::PoseWithCovarianceStamped => Role::GroundTruth,
            MsgType::Detection2DArray | MsgType::Detection3DArray => Role::Detections,
            MsgType::CameraInfo => Role::CameraInfo,
            MsgType::TfMessage => Role::Tf,
            MsgType::Image | MsgType::CompressedImage => Role::Image,
        }
    }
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

/// Decodes the first fields of a CDR message (`T` a prefix of its type, e.g. [`ImageStart`]).
pub fn decode_prefix<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, DecodeError> {
    super::cdr_reader::prefix_from_bytes::<T>(data).map_err(|e| DecodeError(e.to_string()))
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
    /// The ROS 2 types accepted for the role (the first is the one semloc
    /// writes; a ground-truth `Odometry` topic must be named with
    /// `--ground-truth-topic`).
    pub fn ros2_types(self) -> &'static [MsgType] {
        match self {
            Role::Imu => &[MsgType::Imu],
            Role::Encoders => &[MsgType::JointState],
            Role::Odometry => &[MsgType::Odometry],
            Role::GroundTruth => &[MsgType::PoseWithCovarianceStamped, MsgType::Odometry],
            Role::Detections => &[MsgType::Detection2DArray, MsgType::Detection3DArray],
            Role::CameraInfo => &[MsgType::CameraInfo],
            Role::Tf => &[MsgType::TfMessage],
            Role::Image => &[MsgType::Image, MsgType::CompressedImage],
        }
    }

    /// The ROS 2 type semloc writes for the role.
    pub fn ros2_type(self) -> &'static str {
        self.ros2_types()[0].name()
    }

    /// The accepted types for messages (`a or b`).
    pub fn ros2_type_list(self) -> String {
        self.ros2_types().iter().map(|t| t.name()).collect::<Vec<_>>().join(" or ")
    }
}

/// Topic choices per role; `None` entries are left out.
pub fn role_topics(choices: &[(Role, &Option<String>)]) -> std::collections::BTreeMap<Role, String> {
    choices.iter().filter_map(|(r, t)| t.as_ref().map(|t| (*r, t.clone()))).collect()
}

/// `pkg/msg/Type` for `pkg/Type` or `pkg/msg/Type` (rosbag2 writes both forms).
pub fn normalise_type(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

/// The type of a ROS 2 channel from its schema, or why semloc does not read it.
pub fn type_for(message_encoding: &str, schema_encoding: &str, schema_name: &str) -> Result<MsgType, NoRole> {
    if message_encoding != "cdr" {
        return Err(NoRole::MessageEncoding(message_encoding.into()));
    }
    if schema_encoding != "ros2msg" {
        return Err(NoRole::SchemaEncoding { found: schema_encoding.into(), expected: "ros2msg" });
    }
    MsgType::of(schema_name).ok_or_else(|| NoRole::Type(schema_name.into()))
}

/// The role a ROS 2 channel gets from its schema, or why it gets none.
pub fn role_for(message_encoding: &str, schema_encoding: &str, schema_name: &str) -> Result<Role, NoRole> {
    type_for(message_encoding, schema_encoding, schema_name).map(MsgType::role)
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
    const QUATERNION: (&str, &str) =
        ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n");
    const POSE: (&str, &str) = ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n");
    const POSE_COV: (&str, &str) = ("geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance\n");
    const HYPOTHESIS_WITH_POSE: (&str, &str) = (
        "vision_msgs/ObjectHypothesisWithPose",
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    );
    const HYPOTHESIS: (&str, &str) = ("vision_msgs/ObjectHypothesis", "string class_id\nfloat64 score\n");

    pub fn imu() -> String {
        join(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
             geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
             geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &[HEADER, TIME, QUATERNION, VECTOR3],
        )
    }

    pub fn joint_state() -> String {
        join(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
            &[HEADER, TIME],
        )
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
                (
                    "sensor_msgs/RegionOfInterest",
                    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
                ),
            ],
        )
    }

    pub fn tf_message() -> String {
        join(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                (
                    "geometry_msgs/TransformStamped",
                    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
                ),
                HEADER,
                TIME,
                ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
                VECTOR3,
                QUATERNION,
            ],
        )
    }

    pub fn detection_3d_array() -> String {
        join(
            "std_msgs/Header header\nDetection3D[] detections\n",
            &[
                HEADER,
                TIME,
                (
                    "vision_msgs/Detection3D",
                    "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox3D bbox\nstring id\n",
                ),
                HYPOTHESIS_WITH_POSE,
                HYPOTHESIS,
                POSE_COV,
                POSE,
                POINT,
                QUATERNION,
                ("vision_msgs/BoundingBox3D", "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n"),
                VECTOR3,
            ],
        )
    }

    pub fn image() -> String {
        join(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[HEADER, TIME],
        )
    }

    pub fn compressed_image() -> String {
        join("std_msgs/Header header\nstring format\nuint8[] data\n", &[HEADER, TIME])
    }

    /// The schema text of a type semloc writes.
    pub fn of(ty: super::MsgType) -> String {
        use super::MsgType as T;
        match ty {
            T::Imu => imu(),
            T::JointState => joint_state(),
            T::Odometry => odometry(),
            T::PoseWithCovarianceStamped => pose_with_covariance_stamped(),
            T::Detection2DArray => detection_2d_array(),
            T::Detection3DArray => detection_3d_array(),
            T::CameraInfo => camera_info(),
            T::TfMessage => tf_message(),
            T::Image => image(),
            T::CompressedImage => compressed_image(),
        }
    }

    pub fn odometry() -> String {
        join(
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            &[
                HEADER,
                TIME,
                POSE_COV,
                POSE,
                POINT,
                QUATERNION,
                ("geometry_msgs/TwistWithCovariance", "Twist twist\nfloat64[36] covariance\n"),
                ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"),
                VECTOR3,
            ],
        )
    }

    pub fn detection_2d_array() -> String {
        join(
            "std_msgs/Header header\nDetection2D[] detections\n",
            &[
                HEADER,
                TIME,
                (
                    "vision_msgs/Detection2D",
                    "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id\n",
                ),
                HYPOTHESIS_WITH_POSE,
                HYPOTHESIS,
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
