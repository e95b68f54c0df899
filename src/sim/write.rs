//! Simulated runs written as MCAP recordings (ROS 2 CDR or semloc's JSON
//! messages, zstd chunks, a `semloc` metadata record): what `semloc simulate`
//! writes and the replay reads back (`io::recording`).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::{SensorEvent, SimRun};
use crate::io::InputError;
use crate::io::recording::{JsonDetection, JsonDetections, JsonGroundTruthPose, JsonImu, JsonWheelEncoders, MessageEncoding, json_schema, topics};
use crate::io::ros2::{self, schemas};
use crate::replay::input::{Camera, Role};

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
pub fn ros2_message(event: &SensorEvent, classes: &[String], camera: &Camera, gt_sigma_m: f64, gt_sigma_rad: f64) -> (&'static str, Role, Vec<u8>) {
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
            (topics::IMU, Role::Imu, ros2::encode(&m))
        }
        SensorEvent::Encoders { t_ns, left_rad, right_rad } => {
            let m = ros2::JointState {
                header: header(*t_ns, "base_link"),
                name: vec![topics::LEFT_WHEEL.into(), topics::RIGHT_WHEEL.into()],
                position: vec![*left_rad, *right_rad],
                velocity: vec![],
                effort: vec![],
            };
            (topics::ENCODERS, Role::Encoders, ros2::encode(&m))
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
            (topics::GROUND_TRUTH, Role::GroundTruth, ros2::encode(&m))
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
            (topics::DETECTIONS, Role::Detections, ros2::encode(&m))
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
    let file = File::create(path).map_err(|source| InputError::Write { path: path.into(), source })?;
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

