//! Recordings as semloc reads them: an MCAP file's channels given roles, and
//! its messages decoded into the replay's time-stamped inputs
//! (`replay::input`). Writing simulated runs is `sim::write`'s.
//!
//! semloc's JSON messages (`message_encoding` "json", schema encoding
//! "jsonschema"); times are nanoseconds (`stamp_ns` optional: the log time
//! stands in; a ROS header stamp of 0 likewise), angles radians, lengths metres:
//!
//! | schema name | fields |
//! |---|---|
//! | `semloc/Imu` | `stamp_ns`, `yaw_rate_rad_s` |
//! | `semloc/WheelEncoders` | `stamp_ns`, `left_rad`, `right_rad` (cumulative wheel angles) |
//! | `semloc/GroundTruthPose` | `stamp_ns`, `x_m`, `y_m`, `yaw_rad` |
//! | `semloc/Detections` | `stamp_ns`, `detections`: `[{ "class", "score", "bearing_rad" }]` |

use super::reorder::ByStamp;
use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::InputError;
use super::ros2;
use crate::geometry::Pose2;
use crate::replay::input::{Camera, Input, NamedDetection, Role};

/// How messages are encoded in a written recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageEncoding {
    /// ROS 2 CDR with `ros2msg` schemas (what `ros2 bag record -s mcap` writes).
    Ros2,
    /// semloc's JSON messages (see the module doc).
    Json,
}

/// Topic names of recordings semloc writes.
pub mod topics {
    pub const IMU: &str = "/imu/data";
    pub const ENCODERS: &str = "/joint_states";
    pub const GROUND_TRUTH: &str = "/amcl_pose";
    pub const DETECTIONS: &str = "/detections";
    pub const CAMERA_INFO: &str = "/camera/camera_info";
    /// Wheel joint names in `JointState` messages semloc writes.
    pub const LEFT_WHEEL: &str = "left_wheel_joint";
    pub const RIGHT_WHEEL: &str = "right_wheel_joint";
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
        "semloc/Imu" => r#"{"type":"object","required":["yaw_rate_rad_s"],"properties":{"stamp_ns":{"type":"integer"},"yaw_rate_rad_s":{"type":"number"}},"additionalProperties":false}"#,
        "semloc/WheelEncoders" => r#"{"type":"object","required":["left_rad","right_rad"],"properties":{"stamp_ns":{"type":"integer"},"left_rad":{"type":"number"},"right_rad":{"type":"number"}},"additionalProperties":false}"#,
        "semloc/GroundTruthPose" => r#"{"type":"object","required":["x_m","y_m","yaw_rad"],"properties":{"stamp_ns":{"type":"integer"},"x_m":{"type":"number"},"y_m":{"type":"number"},"yaw_rad":{"type":"number"}},"additionalProperties":false}"#,
        "semloc/Detections" => r#"{"type":"object","required":["detections"],"properties":{"stamp_ns":{"type":"integer"},"detections":{"type":"array","items":{"type":"object","required":["class","score","bearing_rad"],"properties":{"class":{"type":"string"},"score":{"type":"number"},"bearing_rad":{"type":"number"}},"additionalProperties":false}}},"additionalProperties":false}"#,
        _ => return None,
    })
}

/// Ground-truth pose from a ROS 2 `PoseWithCovarianceStamped`.
pub fn pose_of(p: &ros2::Pose) -> Pose2 {
    Pose2::new(p.position.x, p.position.y, p.orientation.yaw())
}

/// Per-role topic overrides and wheel joint names.
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    pub topics: BTreeMap<Role, String>,
    /// Joint names of the left and right wheels in `JointState` (default `left_wheel_joint`, `right_wheel_joint`).
    pub wheel_joints: Option<(String, String)>,
}

/// The role a channel gets from its encodings and schema name, or why none.
pub fn role_of(channel: &super::mcap_file::ChannelInfo) -> Result<Role, ros2::NoRole> {
    if channel.message_encoding == "json" {
        if channel.schema_encoding != "jsonschema" {
            return Err(ros2::NoRole::SchemaEncoding { found: channel.schema_encoding.clone(), expected: "jsonschema" });
        }
        return match channel.schema_name.as_str() {
            "semloc/Imu" => Ok(Role::Imu),
            "semloc/WheelEncoders" => Ok(Role::Encoders),
            "semloc/GroundTruthPose" => Ok(Role::GroundTruth),
            "semloc/Detections" => Ok(Role::Detections),
            other => Err(ros2::NoRole::JsonSchema(other.into())),
        };
    }
    ros2::role_for(&channel.message_encoding, &channel.schema_encoding, &channel.schema_name)
}

/// A recording opened for replay: its channels with their roles.
pub struct Recording {
    file: super::mcap_file::McapFile,
    roles: BTreeMap<u16, (Role, String, bool)>,
    wheel_joints: (String, String),
    camera: Option<Camera>,
    /// Messages passed over, per topic: count and the first reason.
    skipped: BTreeMap<String, (u64, String)>,
}

impl Recording {
    /// Opens `path` and assigns roles: a topic given for a role must exist
    /// and carry an accepted type; otherwise each role takes the channels
    /// whose type it accepts, and two candidates for one role is an error.
    pub fn open(path: &Path, options: &ReadOptions) -> Result<Self, InputError> {
        let file = super::mcap_file::McapFile::open(path)?;
        let channels = file.channels();
        let mut roles = BTreeMap::new();
        for role in Role::ALL {
            let chosen: Vec<_> = match options.topics.get(&role) {
                Some(topic) => {
                    let c = channels.iter().find(|c| &c.topic == topic).ok_or_else(|| InputError::Mcap {
                        path: path.into(),
                        message: format!("--{}-topic {topic}: no such topic", role.name()),
                    })?;
                    match role_of(c) {
                        Ok(r) if r == role => vec![c],
                        Ok(r) => {
                            return Err(InputError::Mcap {
                                path: path.into(),
                                message: format!("topic {topic} has type {} ({}), not what the {} role accepts ({})", c.schema_name, r.name(), role.name(), role.ros2_type()),
                            });
                        }
                        Err(why) => {
                            return Err(InputError::Mcap {
                                path: path.into(),
                                message: format!("topic {topic} cannot be the {} role: {why}", role.name()),
                            });
                        }
                    }
                }
                None => channels.iter().filter(|c| role_of(c) == Ok(role)).collect(),
            };
            if chosen.len() > 1 {
                let names: Vec<&str> = chosen.iter().map(|c| c.topic.as_str()).collect();
                return Err(InputError::Mcap {
                    path: path.into(),
                    message: format!("several topics could be the {} role ({}): choose one with --{}-topic", role.name(), names.join(", "), role.name()),
                });
            }
            if let Some(c) = chosen.first() {
                roles.insert(c.id, (role, c.topic.clone(), c.message_encoding == "json"));
            }
        }
        let wheel_joints = options.wheel_joints.clone().unwrap_or((topics::LEFT_WHEEL.into(), topics::RIGHT_WHEEL.into()));
        Ok(Self { file, roles, wheel_joints, camera: None, skipped: BTreeMap::new() })
    }

    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// The `semloc` metadata record (written by `semloc simulate`), if any.
    pub fn semloc_metadata(&mut self) -> Result<Option<BTreeMap<String, String>>, InputError> {
        self.file.metadata("semloc")
    }

    /// Messages passed over so far, per topic: how many and why (e.g. a
    /// `JointState` from another publisher without the wheel joints, or a
    /// detection before the first `CameraInfo`).
    pub fn skipped(&self) -> &BTreeMap<String, (u64, String)> {
        &self.skipped
    }

    /// `(role, topic)` for every assigned role.
    pub fn roles(&self) -> Vec<(Role, String)> {
        let mut v: Vec<_> = self.roles.values().map(|(r, t, _)| (*r, t.clone())).collect();
        v.sort_by_key(|(r, _)| Role::ALL.iter().position(|x| x == r));
        v
    }

    /// An error naming the first of `roles` that no topic provides.
    pub fn require(&self, roles: &[Role]) -> Result<(), InputError> {
        for role in roles {
            if !self.roles.values().any(|(r, _, _)| r == role) {
                return Err(InputError::Mcap {
                    path: self.path().into(),
                    message: format!(
                        "no topic for the {} role (type {}); name one with --{}-topic",
                        role.name(),
                        role.ros2_type(),
                        role.name()
                    ),
                });
            }
        }
        Ok(())
    }

    /// Every input in stamp order through a reorder window of `window_ns`
    /// (see `io::reorder`), read as the caller iterates; `late()` on the
    /// iterator counts the inputs dropped as late.
    #[allow(clippy::type_complexity)]
    pub fn inputs_by_stamp(
        &mut self,
        window_ns: i64,
    ) -> Result<ByStamp<impl Iterator<Item = Result<Input, InputError>> + '_, Input, fn(&Input) -> i64>, InputError> {
        let inputs = self.inputs()?.map(|item| item.map(|(_, input)| input));
        Ok(ByStamp::new(inputs, window_ns, Input::t_ns as fn(&Input) -> i64))
    }

    /// Channel counts and types, as in the file's summary.
    pub fn channels(&self) -> Vec<super::mcap_file::ChannelInfo> {
        self.file.channels()
    }

    /// Every input with its log time, in `log_time` order (stamps as recorded).
    pub fn inputs(&mut self) -> Result<impl Iterator<Item = Result<(u64, Input), InputError>> + '_, InputError> {
        let Recording { file, roles, wheel_joints, camera, skipped } = self;
        let path = file.path().to_path_buf();
        let messages = file.messages()?;
        Ok(messages.filter_map(move |m| {
            let m = match m {
                Ok(m) => m,
                Err(e) => return Some(Err(e)),
            };
            let (role, topic, json) = roles.get(&m.channel_id)?;
            let fail = |message: String| InputError::Decode { path: path.clone(), topic: topic.clone(), log_time_ns: m.log_time_ns, message };
            match decode_input(*role, *json, &m.data, wheel_joints, camera, m.log_time_ns as i64) {
                Ok(Decoded::Input(i)) => Some(Ok((m.log_time_ns, i))),
                Ok(Decoded::Skip(reason)) => {
                    let e = skipped.entry(topic.clone()).or_insert((0, reason));
                    e.0 += 1;
                    None
                }
                Err(message) => Some(Err(fail(message))),
            }
        }))
    }
}

/// A decoded message, or a reason to pass over it.
enum Decoded {
    Input(Input),
    Skip(String),
}

/// The stamp of a ROS header, or the log time when the stamp is unset (0).
fn stamp_or(h: &ros2::Header, log_time_ns: i64) -> i64 {
    match h.stamp.nanos() {
        0 => log_time_ns,
        t => t,
    }
}

fn decode_input(
    role: Role,
    json: bool,
    data: &[u8],
    wheels: &(String, String),
    camera: &mut Option<Camera>,
    log_time_ns: i64,
) -> Result<Decoded, String> {
    use Role;
    let j = |e: serde_json::Error| format!("invalid JSON message: {e}");
    let finite = |what: &str, vals: &[f64]| -> Result<(), String> {
        if vals.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(format!("{what} is not finite: {vals:?}")) }
    };
    let input = match (role, json) {
        (Role::Imu, true) => {
            let m: JsonImu = serde_json::from_slice(data).map_err(j)?;
            Input::Imu { t_ns: m.stamp_ns.unwrap_or(log_time_ns), yaw_rate_rad_s: m.yaw_rate_rad_s }
        }
        (Role::Encoders, true) => {
            let m: JsonWheelEncoders = serde_json::from_slice(data).map_err(j)?;
            Input::Encoders { t_ns: m.stamp_ns.unwrap_or(log_time_ns), left_rad: m.left_rad, right_rad: m.right_rad }
        }
        (Role::GroundTruth, true) => {
            let m: JsonGroundTruthPose = serde_json::from_slice(data).map_err(j)?;
            Input::GroundTruth { t_ns: m.stamp_ns.unwrap_or(log_time_ns), pose: Pose2::new(m.x_m, m.y_m, m.yaw_rad) }
        }
        (Role::Detections, true) => {
            let m: JsonDetections = serde_json::from_slice(data).map_err(j)?;
            Input::Detections {
                t_ns: m.stamp_ns.unwrap_or(log_time_ns),
                detections: m.detections.into_iter().map(|d| NamedDetection { class: d.class, score: d.score, bearing_rad: d.bearing_rad }).collect(),
            }
        }
        (Role::Imu, false) => {
            let m: ros2::Imu = ros2::decode(data)?;
            Input::Imu { t_ns: stamp_or(&m.header, log_time_ns), yaw_rate_rad_s: m.angular_velocity.z }
        }
        (Role::Encoders, false) => {
            let m: ros2::JointState = ros2::decode(data)?;
            let find = |name: &str| m.name.iter().position(|n| n == name).and_then(|k| m.position.get(k).copied());
            let (Some(left_rad), Some(right_rad)) = (find(&wheels.0), find(&wheels.1)) else {
                // Several publishers often share /joint_states: pass over the others.
                return Ok(Decoded::Skip(format!("no positions for wheel joints {:?}, {:?} in {:?} (set the wheel joint names)", wheels.0, wheels.1, m.name)));
            };
            Input::Encoders { t_ns: stamp_or(&m.header, log_time_ns), left_rad, right_rad }
        }
        (Role::Odometry, _) => {
            let m: ros2::Odometry = ros2::decode(data)?;
            Input::Odometry { t_ns: stamp_or(&m.header, log_time_ns), pose: pose_of(&m.pose.pose) }
        }
        (Role::GroundTruth, false) => {
            let m: ros2::PoseWithCovarianceStamped = ros2::decode(data)?;
            Input::GroundTruth { t_ns: stamp_or(&m.header, log_time_ns), pose: pose_of(&m.pose.pose) }
        }
        (Role::CameraInfo, _) => {
            let m: ros2::CameraInfo = ros2::decode(data)?;
            let (fx, cx) = m.fx_cx();
            if !(fx > 0.0 && fx.is_finite() && cx.is_finite()) {
                return Err(format!("camera matrix K has fx = {fx}, cx = {cx}"));
            }
            let c = Camera { width: m.width, height: m.height, fx, cx };
            *camera = Some(c);
            Input::CameraInfo { t_ns: stamp_or(&m.header, log_time_ns), camera: c }
        }
        (Role::Detections, false) => {
            let m: ros2::Detection2DArray = ros2::decode(data)?;
            let Some(cam) = *camera else {
                return Ok(Decoded::Skip("detections before any CameraInfo message (the bearing needs fx and cx)".into()));
            };
            let mut out = Vec::new();
            for d in &m.detections {
                // The most likely hypothesis is the detection's class and score.
                let Some(best) = d.results.iter().max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score)) else { continue };
                out.push(NamedDetection {
                    class: best.hypothesis.class_id.clone(),
                    score: best.hypothesis.score,
                    bearing_rad: cam.bearing_of_column(d.bbox.center.position.x),
                });
            }
            Input::Detections { t_ns: stamp_or(&m.header, log_time_ns), detections: out }
        }
    };
    match &input {
        Input::Imu { yaw_rate_rad_s, .. } => finite("yaw rate", &[*yaw_rate_rad_s])?,
        Input::Encoders { left_rad, right_rad, .. } => finite("wheel angles", &[*left_rad, *right_rad])?,
        Input::Odometry { pose, .. } | Input::GroundTruth { pose, .. } => finite("pose", &[pose.x, pose.y, pose.theta])?,
        Input::Detections { detections, .. } => {
            for d in detections {
                finite("detection", &[d.score, d.bearing_rad])?;
            }
        }
        Input::CameraInfo { .. } => {}
    }
    Ok(Decoded::Input(input))
}
