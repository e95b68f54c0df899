//! semloc's JSON messages (`message_encoding` "json", schema encoding
//! "jsonschema"), what `semloc simulate` writes and the reader decodes
//! besides ROS 2 CDR; times are nanoseconds (`stamp_ns` optional: the log
//! time stands in; a ROS header stamp of 0 likewise), angles radians,
//! lengths metres:
//!
//! | schema name | fields |
//! |---|---|
//! | `semloc/Imu` | `stamp_ns`, `yaw_rate_rad_s` |
//! | `semloc/WheelEncoders` | `stamp_ns`, `left_rad`, `right_rad` (cumulative wheel angles) |
//! | `semloc/GroundTruthPose` | `stamp_ns`, `x_m`, `y_m`, `yaw_rad` |
//! | `semloc/Detections` | `stamp_ns`, `detections`: `[{ "class", "score", "bearing_rad" }]` |

use serde::{Deserialize, Serialize};

/// How messages are encoded in a written recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageEncoding {
    /// ROS 2 CDR with `ros2msg` schemas (what `ros2 bag record -s mcap` writes).
    Ros2,
    /// semloc's JSON messages (see the module doc).
    Json,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JsonImu {
    /// Optional: the log time stands in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ns: Option<i64>,
    pub yaw_rate_rad_s: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JsonWheelEncoders {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ns: Option<i64>,
    pub left_rad: f64,
    pub right_rad: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JsonGroundTruthPose {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ns: Option<i64>,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JsonDetection {
    pub class: String,
    pub score: f64,
    pub bearing_rad: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JsonDetections {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stamp_ns: Option<i64>,
    pub detections: Vec<JsonDetection>,
}

/// JSON schemas of semloc's messages, by schema name.
pub fn json_schema(name: &str) -> Option<&'static str> {
    Some(match name {
        "semloc/Imu" => {
            r#"{"type":"object","required":["yaw_rate_rad_s"],"properties":{"stamp_ns":{"type":"integer"},"yaw_rate_rad_s":{"type":"number"}},"additionalProperties":false}"#
        }
        "semloc/WheelEncoders" => {
            r#"{"type":"object","required":["left_rad","right_rad"],"properties":{"stamp_ns":{"type":"integer"},"left_rad":{"type":"number"},"right_rad":{"type":"number"}},"additionalProperties":false}"#
        }
        "semloc/GroundTruthPose" => {
            r#"{"type":"object","required":["x_m","y_m","yaw_rad"],"properties":{"stamp_ns":{"type":"integer"},"x_m":{"type":"number"},"y_m":{"type":"number"},"yaw_rad":{"type":"number"}},"additionalProperties":false}"#
        }
        "semloc/Detections" => {
            r#"{"type":"object","required":["detections"],"properties":{"stamp_ns":{"type":"integer"},"detections":{"type":"array","items":{"type":"object","required":["class","score","bearing_rad"],"properties":{"class":{"type":"string"},"score":{"type":"number"},"bearing_rad":{"type":"number"}},"additionalProperties":false}}},"additionalProperties":false}"#
        }
        _ => return None,
    })
}
