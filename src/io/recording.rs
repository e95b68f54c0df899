//! Recordings as semloc uses them: writing simulated runs to MCAP (ROS 2 CDR
//! or semloc's JSON messages, zstd chunks, a `semloc` metadata record) and
//! reading a recording back as time-stamped inputs for the filter.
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

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::InputError;
use super::ros2::{self, schemas};
use crate::geometry::Pose2;
use crate::sim::{SensorEvent, SimRun};

/// How messages are encoded in a written recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageEncoding {
    /// ROS 2 CDR with `ros2msg` schemas (what `ros2 bag record -s mcap` writes).
    Ros2,
    /// semloc's JSON messages (see the module doc).
    Json,
}

/// A pinhole camera for turning bearings into pixel columns and back:
/// `bearing = atan2(cx - u, fx)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub cx: f64,
}

impl Camera {
    /// A 640 x 480 camera whose horizontal angle of view is `fov_rad`.
    pub fn with_fov(fov_rad: f64) -> Self {
        let cx = 320.0;
        Self { width: 640, height: 480, fx: cx / (0.5 * fov_rad).tan(), cx }
    }

    pub fn bearing_of_column(&self, u: f64) -> f64 {
        (self.cx - u).atan2(self.fx)
    }

    pub fn column_of_bearing(&self, bearing_rad: f64) -> f64 {
        self.cx - self.fx * bearing_rad.tan()
    }

    /// The symmetric angle of view `2 alpha` that holds every column's
    /// bearing (the wider side when the principal point is off centre).
    pub fn fov_rad(&self) -> f64 {
        2.0 * self.bearing_of_column(0.0).abs().max(self.bearing_of_column(self.width as f64).abs())
    }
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

fn header(t_ns: i64, frame: &str) -> ros2::Header {
    ros2::Header {
        stamp: ros2::Time { sec: t_ns.div_euclid(1_000_000_000) as i32, nanosec: t_ns.rem_euclid(1_000_000_000) as u32 },
        frame_id: frame.into(),
    }
}

fn yaw_quaternion(yaw: f64) -> ros2::Quaternion {
    ros2::Quaternion { x: 0.0, y: 0.0, z: (0.5 * yaw).sin(), w: (0.5 * yaw).cos() }
}

fn zero_pose_cov() -> ros2::PoseWithCovariance {
    ros2::PoseWithCovariance {
        pose: ros2::Pose { position: ros2::Vector3 { x: 0.0, y: 0.0, z: 0.0 }, orientation: yaw_quaternion(0.0) },
        covariance: [0.0; 36],
    }
}

/// The ROS 2 message of one simulated sensor event, as (topic, role, CDR bytes).
pub fn ros2_message(event: &SensorEvent, classes: &[String], camera: &Camera, gt_sigma_m: f64, gt_sigma_rad: f64) -> (&'static str, ros2::Role, Vec<u8>) {
    match event {
        SensorEvent::Imu { t_ns, yaw_rate_rad_s } => {
            let mut orientation_covariance = [0.0; 9];
            orientation_covariance[0] = -1.0; // REP 145: orientation not provided
            let m = ros2::Imu {
                header: header(*t_ns, "base_link"),
                orientation: yaw_quaternion(0.0),
                orientation_covariance,
                angular_velocity: ros2::Vector3 { x: 0.0, y: 0.0, z: *yaw_rate_rad_s },
                angular_velocity_covariance: [0.0; 9],
                linear_acceleration: ros2::Vector3 { x: 0.0, y: 0.0, z: 0.0 },
                linear_acceleration_covariance: [0.0; 9],
            };
            (topics::IMU, ros2::Role::Imu, ros2::encode(&m))
        }
        SensorEvent::Encoders { t_ns, left_rad, right_rad } => {
            let m = ros2::JointState {
                header: header(*t_ns, "base_link"),
                name: vec![topics::LEFT_WHEEL.into(), topics::RIGHT_WHEEL.into()],
                position: vec![*left_rad, *right_rad],
                velocity: vec![],
                effort: vec![],
            };
            (topics::ENCODERS, ros2::Role::Encoders, ros2::encode(&m))
        }
        SensorEvent::GroundTruth { t_ns, pose } => {
            let mut covariance = [0.0; 36];
            covariance[0] = gt_sigma_m * gt_sigma_m;
            covariance[7] = gt_sigma_m * gt_sigma_m;
            covariance[35] = gt_sigma_rad * gt_sigma_rad;
            let m = ros2::PoseWithCovarianceStamped {
                header: header(*t_ns, "map"),
                pose: ros2::PoseWithCovariance {
                    pose: ros2::Pose { position: ros2::Vector3 { x: pose.x, y: pose.y, z: 0.0 }, orientation: yaw_quaternion(pose.theta) },
                    covariance,
                },
            };
            (topics::GROUND_TRUTH, ros2::Role::GroundTruth, ros2::encode(&m))
        }
        SensorEvent::Detections { t_ns, detections } => {
            let m = ros2::Detection2DArray {
                header: header(*t_ns, "camera"),
                detections: detections
                    .iter()
                    .enumerate()
                    .map(|(k, d)| ros2::Detection2D {
                        header: header(*t_ns, "camera"),
                        results: vec![ros2::ObjectHypothesisWithPose {
                            hypothesis: ros2::ObjectHypothesis { class_id: classes[d.class.0].clone(), score: d.score },
                            pose: zero_pose_cov(),
                        }],
                        bbox: ros2::BoundingBox2D {
                            center: ros2::Pose2D { position: ros2::Point2D { x: camera.column_of_bearing(d.bearing_rad), y: 240.0 }, theta: 0.0 },
                            size_x: 40.0,
                            size_y: 80.0,
                        },
                        id: k.to_string(),
                    })
                    .collect(),
            };
            (topics::DETECTIONS, ros2::Role::Detections, ros2::encode(&m))
        }
    }
}

/// The camera's `CameraInfo` message.
pub fn camera_info_message(t_ns: i64, camera: &Camera) -> Vec<u8> {
    let cy = f64::from(camera.height) / 2.0;
    let m = ros2::CameraInfo {
        header: header(t_ns, "camera"),
        height: camera.height,
        width: camera.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [camera.fx, 0.0, camera.cx, 0.0, camera.fx, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: ros2::RegionOfInterest { x_offset: 0, y_offset: 0, height: 0, width: 0, do_rectify: false },
    };
    ros2::encode(&m)
}

/// The JSON message of one simulated sensor event, as (topic, schema name, bytes).
pub fn json_message(event: &SensorEvent, classes: &[String]) -> (&'static str, &'static str, Vec<u8>) {
    let bytes = |v: &dyn erased::Json| v.to_bytes();
    match event {
        SensorEvent::Imu { t_ns, yaw_rate_rad_s } => {
            (topics::IMU, "semloc/Imu", bytes(&JsonImu { stamp_ns: Some(*t_ns), yaw_rate_rad_s: *yaw_rate_rad_s }))
        }
        SensorEvent::Encoders { t_ns, left_rad, right_rad } => (
            topics::ENCODERS,
            "semloc/WheelEncoders",
            bytes(&JsonWheelEncoders { stamp_ns: Some(*t_ns), left_rad: *left_rad, right_rad: *right_rad }),
        ),
        SensorEvent::GroundTruth { t_ns, pose } => (
            topics::GROUND_TRUTH,
            "semloc/GroundTruthPose",
            bytes(&JsonGroundTruthPose { stamp_ns: Some(*t_ns), x_m: pose.x, y_m: pose.y, yaw_rad: pose.theta }),
        ),
        SensorEvent::Detections { t_ns, detections } => (
            topics::DETECTIONS,
            "semloc/Detections",
            bytes(&JsonDetections {
                stamp_ns: Some(*t_ns),
                detections: detections
                    .iter()
                    .map(|d| JsonDetection { class: classes[d.class.0].clone(), score: d.score, bearing_rad: d.bearing_rad })
                    .collect(),
            }),
        ),
    }
}

mod erased {
    pub trait Json {
        fn to_bytes(&self) -> Vec<u8>;
    }
    impl<T: serde::Serialize> Json for T {
        fn to_bytes(&self) -> Vec<u8> {
            serde_json::to_vec(self).expect("plain structs serialise")
        }
    }
}

/// Writes a simulated run to `path` (zstd chunks) with a `semloc` metadata
/// record holding `metadata` (e.g. the configuration that replays it).
pub fn write_sim_run(
    path: &Path,
    run: &SimRun,
    encoding: MessageEncoding,
    camera: &Camera,
    ground_truth_sigma: (f64, f64),
    metadata: &BTreeMap<String, String>,
) -> Result<(), InputError> {
    let err = |e: mcap::McapError| InputError::Mcap { path: path.into(), message: format!("writing: {e}") };
    let file = File::create(path).map_err(|source| InputError::Read { path: path.into(), source })?;
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile(if encoding == MessageEncoding::Ros2 { "ros2" } else { "" })
        .library(concat!("semloc ", env!("CARGO_PKG_VERSION")));
    let mut w = opts.create(BufWriter::new(file)).map_err(err)?;
    let classes = run.map.classes();
    let mut channels: BTreeMap<&'static str, u16> = BTreeMap::new();
    let mut channel = |w: &mut mcap::Writer<BufWriter<File>>, topic: &'static str, schema: &str| -> Result<u16, InputError> {
        if let Some(&id) = channels.get(topic) {
            return Ok(id);
        }
        let (enc, schema_enc, text) = match encoding {
            MessageEncoding::Ros2 => {
                let text = match schema {
                    "sensor_msgs/msg/Imu" => schemas::imu(),
                    "sensor_msgs/msg/JointState" => schemas::joint_state(),
                    "geometry_msgs/msg/PoseWithCovarianceStamped" => schemas::pose_with_covariance_stamped(),
                    "vision_msgs/msg/Detection2DArray" => schemas::detection_2d_array(),
                    "sensor_msgs/msg/CameraInfo" => schemas::camera_info(),
                    other => unreachable!("semloc writes no {other}"),
                };
                ("cdr", "ros2msg", text)
            }
            MessageEncoding::Json => ("json", "jsonschema", json_schema(schema).unwrap_or("{}").to_string()),
        };
        let sid = w.add_schema(schema, schema_enc, text.as_bytes()).map_err(err)?;
        let id = w.add_channel(sid, topic, enc, &BTreeMap::new()).map_err(err)?;
        channels.insert(topic, id);
        Ok(id)
    };
    let mut sequence = 0u32;
    let mut put = |w: &mut mcap::Writer<BufWriter<File>>, id: u16, t_ns: i64, data: &[u8]| -> Result<(), InputError> {
        sequence += 1;
        let t = t_ns.max(0) as u64;
        let h = mcap::records::MessageHeader { channel_id: id, sequence, log_time: t, publish_time: t };
        w.write_to_known_channel(&h, data).map_err(err)
    };
    if encoding == MessageEncoding::Ros2 {
        let id = channel(&mut w, topics::CAMERA_INFO, "sensor_msgs/msg/CameraInfo")?;
        put(&mut w, id, 0, &camera_info_message(0, camera))?;
    }
    for event in &run.events {
        match encoding {
            MessageEncoding::Ros2 => {
                let (topic, role, data) = ros2_message(event, classes, camera, ground_truth_sigma.0, ground_truth_sigma.1);
                let id = channel(&mut w, topic, role.ros2_type())?;
                put(&mut w, id, event.t_ns(), &data)?;
            }
            MessageEncoding::Json => {
                let (topic, schema, data) = json_message(event, classes);
                let id = channel(&mut w, topic, schema)?;
                put(&mut w, id, event.t_ns(), &data)?;
            }
        }
    }
    w.write_metadata(&mcap::records::Metadata { name: "semloc".into(), metadata: metadata.clone() }).map_err(err)?;
    w.finish().map_err(err)?;
    Ok(())
}

/// Ground-truth pose from a ROS 2 `PoseWithCovarianceStamped`.
pub fn pose_of(p: &ros2::Pose) -> Pose2 {
    Pose2::new(p.position.x, p.position.y, p.orientation.yaw())
}

/// One input of a recording, stamped (header stamp when the message has one).
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Imu { t_ns: i64, yaw_rate_rad_s: f64 },
    Encoders { t_ns: i64, left_rad: f64, right_rad: f64 },
    /// Pre-integrated wheel odometry (pose in the odometry frame).
    Odometry { t_ns: i64, pose: Pose2 },
    GroundTruth { t_ns: i64, pose: Pose2 },
    Detections { t_ns: i64, detections: Vec<JsonDetection> },
    CameraInfo { t_ns: i64, camera: Camera },
}

impl Input {
    /// The role of the topic it came from.
    pub fn role(&self) -> ros2::Role {
        match self {
            Input::Imu { .. } => ros2::Role::Imu,
            Input::Encoders { .. } => ros2::Role::Encoders,
            Input::Odometry { .. } => ros2::Role::Odometry,
            Input::GroundTruth { .. } => ros2::Role::GroundTruth,
            Input::Detections { .. } => ros2::Role::Detections,
            Input::CameraInfo { .. } => ros2::Role::CameraInfo,
        }
    }

    pub fn t_ns(&self) -> i64 {
        match self {
            Input::Imu { t_ns, .. }
            | Input::Encoders { t_ns, .. }
            | Input::Odometry { t_ns, .. }
            | Input::GroundTruth { t_ns, .. }
            | Input::Detections { t_ns, .. }
            | Input::CameraInfo { t_ns, .. } => *t_ns,
        }
    }
}

/// Per-role topic overrides and wheel joint names.
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    pub topics: BTreeMap<ros2::Role, String>,
    /// Joint names of the left and right wheels in `JointState` (default `left_wheel_joint`, `right_wheel_joint`).
    pub wheel_joints: Option<(String, String)>,
}

/// The role a channel gets from its encodings and schema name, or why none.
pub fn role_of(channel: &super::mcap_file::ChannelInfo) -> Result<ros2::Role, String> {
    use ros2::Role;
    if channel.message_encoding == "json" {
        if channel.schema_encoding != "jsonschema" {
            return Err(format!("schema encoding {:?} is not jsonschema", channel.schema_encoding));
        }
        return match channel.schema_name.as_str() {
            "semloc/Imu" => Ok(Role::Imu),
            "semloc/WheelEncoders" => Ok(Role::Encoders),
            "semloc/GroundTruthPose" => Ok(Role::GroundTruth),
            "semloc/Detections" => Ok(Role::Detections),
            other => Err(format!("JSON schema {other:?} is not one of semloc's")),
        };
    }
    ros2::role_for(&channel.message_encoding, &channel.schema_encoding, &channel.schema_name)
}

/// A recording opened for replay: its channels with their roles.
pub struct Recording {
    file: super::mcap_file::McapFile,
    roles: BTreeMap<u16, (ros2::Role, String, bool)>,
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
        for role in ros2::Role::ALL {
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
    pub fn roles(&self) -> Vec<(ros2::Role, String)> {
        let mut v: Vec<_> = self.roles.values().map(|(r, t, _)| (*r, t.clone())).collect();
        v.sort_by_key(|(r, _)| ros2::Role::ALL.iter().position(|x| x == r));
        v
    }

    /// An error naming the first of `roles` that no topic provides.
    pub fn require(&self, roles: &[ros2::Role]) -> Result<(), InputError> {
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
    /// (see `io::reorder`), each passed to `visit` as it is read; returns the
    /// number of late inputs dropped. Decoding errors, or an error from
    /// `visit`, stop the read.
    pub fn inputs_by_stamp<E: From<InputError>>(&mut self, window_ns: i64, mut visit: impl FnMut(Input) -> Result<(), E>) -> Result<u64, E> {
        let mut window = super::reorder::ReorderWindow::new(window_ns);
        for item in self.inputs()? {
            let (_, input) = item?;
            window.push(input.t_ns(), input).into_iter().try_for_each(&mut visit)?;
        }
        window.finish().into_iter().try_for_each(&mut visit)?;
        Ok(window.late())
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
    role: ros2::Role,
    json: bool,
    data: &[u8],
    wheels: &(String, String),
    camera: &mut Option<Camera>,
    log_time_ns: i64,
) -> Result<Decoded, String> {
    use ros2::Role;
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
            Input::Detections { t_ns: m.stamp_ns.unwrap_or(log_time_ns), detections: m.detections }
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
                out.push(JsonDetection {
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
