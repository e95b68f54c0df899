//! The channels of a recording and the roles they play (IMU, wheel
//! encoders, ground truth, detections, camera info, transforms): a
//! channel's role and how its messages decode, from its message encoding,
//! schema encoding and schema name (semloc's JSON schemas, `io::json`, or a
//! ROS 2 message type, `io::ros2`); and the topic names semloc writes.

use super::mcap_file::ChannelInfo;
use super::ros2::{self, MsgType};
use crate::replay::input::Role;

/// Topic names of recordings semloc writes.
pub mod topics {
    pub const IMU: &str = "/imu/data";
    pub const ENCODERS: &str = "/joint_states";
    pub const GROUND_TRUTH: &str = "/amcl_pose";
    pub const DETECTIONS: &str = "/detections";
    pub const CAMERA_INFO: &str = "/camera/camera_info";
    pub const TF: &str = "/tf";
    pub const TF_STATIC: &str = "/tf_static";
    /// Wheel joint names in `JointState` messages semloc writes.
    pub const LEFT_WHEEL: &str = "left_wheel_joint";
    pub const RIGHT_WHEEL: &str = "right_wheel_joint";
}

/// How a channel's messages are decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Codec {
    /// semloc's JSON message of the role.
    Json,
    Cdr(MsgType),
}

/// The role a channel gets from its encodings and schema name, or why none.
pub fn role_of(channel: &ChannelInfo) -> Result<Role, ros2::NoRole> {
    codec_of(channel).map(|(role, _)| role)
}

pub(super) fn codec_of(channel: &ChannelInfo) -> Result<(Role, Codec), ros2::NoRole> {
    if channel.message_encoding == "json" {
        if channel.schema_encoding != "jsonschema" {
            return Err(ros2::NoRole::SchemaEncoding {
                found: channel.schema_encoding.clone(),
                expected: "jsonschema",
            });
        }
        let role = match channel.schema_name.as_str() {
            "semloc/Imu" => Role::Imu,
            "semloc/WheelEncoders" => Role::Encoders,
            "semloc/GroundTruthPose" => Role::GroundTruth,
            "semloc/Detections" => Role::Detections,
            other => return Err(ros2::NoRole::JsonSchema(other.into())),
        };
        return Ok((role, Codec::Json));
    }
    let ty = ros2::type_for(&channel.message_encoding, &channel.schema_encoding, &channel.schema_name)?;
    Ok((ty.role(), Codec::Cdr(ty)))
}

/// One channel the reader decodes.
#[derive(Clone, Debug)]
pub(super) struct Assigned {
    pub(super) role: Role,
    pub(super) topic: String,
    pub(super) codec: Codec,
}
