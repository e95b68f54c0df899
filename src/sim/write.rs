//! Simulated runs written as MCAP recordings (ROS 2 CDR or semloc's JSON
//! messages, zstd chunks, a `semloc` metadata record): what `semloc simulate`
//! writes and the replay reads back (`io::recording`).
//!
//! [`WriteOptions`] write them the ways real ROS 2 bags differ: ground truth
//! on `/tf` (`map -> odom -> base_link`, as AMCL publishes it) or as
//! `nav_msgs/Odometry`, motion only as `odom -> base_link`, the camera's
//! mount on `/tf_static` (`base_link -> camera_link -> camera_optical_frame`),
//! a detector that publishes nothing on empty frames with `CameraInfo` at
//! every frame as the camera's clock, 3D boxes, and broken messages of each
//! kind the reader's fault policy skips ([`Fault`]).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::{SensorEvent, SimRun};
use crate::geometry::Pose2;
use crate::io::InputError;
use crate::io::recording::{
    JsonDetection, JsonDetections, JsonGroundTruthPose, JsonImu, JsonWheelEncoders, MessageEncoding, json_schema,
    topics,
};
use crate::io::ros2::{self, MsgType, schemas};
use crate::motion::{DiffDriveParams, OdometryIntegrator};
use crate::replay::input::{Camera, Role};

fn header(t_ns: i64, frame: &str) -> ros2::Header {
    ros2::Header {
        stamp: ros2::Time {
            sec: t_ns.div_euclid(1_000_000_000) as i32,
            nanosec: t_ns.rem_euclid(1_000_000_000) as u32,
        },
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

/// Where a written run's ground truth goes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GroundTruthOut {
    /// `geometry_msgs/PoseWithCovarianceStamped` on `/amcl_pose`.
    #[default]
    Pose,
    /// `map -> odom` on `/tf` (with `odom -> base_link` from the dead-reckoned odometry).
    Tf,
    /// `nav_msgs/Odometry` on `/ground_truth/odom` (a simulator's ground truth).
    Odometry,
}

/// A broken message of one kind, written three times near a quarter, half and
/// three quarters of its topic (see [`WriteOptions::faults`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// An IMU message with a NaN yaw rate (replaces one).
    NanImu,
    /// An IMU message cut short (replaces one).
    TruncatedImu,
    /// A `JointState` of an arm on `/joint_states` (added).
    ForeignJointState,
    /// A ground-truth pose with a NaN (replaces one).
    NanGroundTruth,
    /// A detection whose box centre lies left of the image (added to a message).
    BoxOutsideImage,
    /// A detection inside the image but beyond the model's angle of view
    /// (added; the camera is written 6 deg wider than the model).
    BearingOutsideFov,
    /// A detection of a class not in the map (added).
    UnknownClass,
    /// A detection with no hypothesis (added).
    NoHypothesis,
    /// A detection message stamped an hour after its log time (replaces one's stamp).
    FutureStamp,
}

impl Fault {
    /// The skip reason the reader gives it (`io::faults::SkipReason::kind`).
    pub fn expected_reason(self) -> &'static str {
        match self {
            Fault::NanImu | Fault::NanGroundTruth => "not finite",
            Fault::TruncatedImu => "undecodable",
            Fault::ForeignJointState => "no wheel joints",
            Fault::BoxOutsideImage => "box centre outside the image",
            Fault::BearingOutsideFov => "bearing outside the field of view",
            Fault::UnknownClass => "unknown class",
            Fault::NoHypothesis => "no hypothesis",
            Fault::FutureStamp => "stamp far from log time",
        }
    }

    /// The topic it is on.
    pub fn topic(self) -> &'static str {
        match self {
            Fault::NanImu | Fault::TruncatedImu => topics::IMU,
            Fault::ForeignJointState => topics::ENCODERS,
            Fault::NanGroundTruth => topics::GROUND_TRUTH,
            _ => topics::DETECTIONS,
        }
    }

    fn role(self) -> Role {
        match self {
            Fault::NanImu | Fault::TruncatedImu => Role::Imu,
            Fault::ForeignJointState => Role::Encoders,
            Fault::NanGroundTruth => Role::GroundTruth,
            _ => Role::Detections,
        }
    }
}

/// How a run is written beyond its messages (ROS 2 only; JSON ignores them).
#[derive(Clone, Debug, Default)]
pub struct WriteOptions {
    pub ground_truth: GroundTruthOut,
    /// No IMU or encoders: the motion is only `odom -> base_link` on `/tf`.
    pub motion_on_tf_only: bool,
    /// The camera's mount `(x_m, y_m, yaw_rad)` in `base_link`, on `/tf_static`
    /// (the detections and `CameraInfo` then carry `camera_optical_frame`).
    pub camera_mount: Option<(f64, f64, f64)>,
    /// The detector publishes nothing on frames where it saw nothing.
    pub silent_detector: bool,
    /// `CameraInfo` at every camera frame (the camera's clock), not once.
    pub camera_info_every_frame: bool,
    /// Detections as `vision_msgs/Detection3DArray` boxes in the optical frame (4 m away).
    pub detections_3d: bool,
    /// Broken messages to write.
    pub faults: Vec<Fault>,
    /// The robot whose odometry goes on `/tf` (its wheel geometry).
    pub robot: DiffDriveParams,
    /// Synthetic camera images at every camera frame (`sim::image`), and boxes to match.
    pub images: Option<super::image::SyntheticImages>,
}

/// The topic of the synthetic images (image_transport's compressed twin of `/camera/image_raw`).
pub const IMAGE_TOPIC: &str = "/camera/image_raw/compressed";

/// Frame names written.
const OPTICAL_FRAME: &str = "camera_optical_frame";

/// The ROS 2 message of one simulated sensor event, as (topic, role, CDR bytes).
pub fn ros2_message(
    event: &SensorEvent,
    classes: &[String],
    camera: &Camera,
    gt_sigma_m: f64,
    gt_sigma_rad: f64,
) -> (&'static str, Role, Vec<u8>) {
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
                    pose: ros2::Pose {
                        position: ros2::Vector3 { x: pose.x, y: pose.y, z: 0.0 },
                        orientation: yaw_quaternion(pose.theta),
                    },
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
                            center: ros2::Pose2D {
                                position: ros2::Point2D { x: camera.column_of_bearing(d.bearing_rad), y: 240.0 },
                                theta: 0.0,
                            },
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

/// The camera's `CameraInfo` message in `frame`.
pub fn camera_info_message(t_ns: i64, camera: &Camera, frame: &str) -> Vec<u8> {
    let cy = f64::from(camera.height) / 2.0;
    let m = ros2::CameraInfo {
        header: header(t_ns, frame),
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
                    .map(|d| JsonDetection {
                        class: classes[d.class.0].clone(),
                        score: d.score,
                        bearing_rad: d.bearing_rad,
                    })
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
/// record holding `metadata` (e.g. the configuration that replays it), the
/// way `options` say.
pub fn write_sim_run(
    path: &Path,
    run: &SimRun,
    encoding: MessageEncoding,
    camera: &Camera,
    ground_truth_sigma: (f64, f64),
    metadata: &BTreeMap<String, String>,
    options: &WriteOptions,
) -> Result<(), InputError> {
    let err = |e: mcap::McapError| InputError::Mcap { path: path.into(), message: format!("writing: {e}") };
    let file = File::create(path).map_err(|source| InputError::Write { path: path.into(), source })?;
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile(if encoding == MessageEncoding::Ros2 { "ros2" } else { "" })
        .library(concat!("semloc ", env!("CARGO_PKG_VERSION")));
    let mut w = Writer {
        w: opts.create(BufWriter::new(file)).map_err(err)?,
        encoding,
        channels: BTreeMap::new(),
        sequence: 0,
        path,
    };
    let classes = run.map.classes();
    if encoding == MessageEncoding::Json {
        for event in &run.events {
            let (topic, schema, data) = json_message(event, classes);
            w.put(topic, schema, event.t_ns(), &data)?;
        }
        w.w.write_metadata(&mcap::records::Metadata { name: "semloc".into(), metadata: metadata.clone() })
            .map_err(err)?;
        w.w.finish().map_err(err)?;
        return Ok(());
    }
    // The camera the messages are written with: 6 deg wider than the model's when a detection beyond its view is injected.
    let camera = if options.faults.contains(&Fault::BearingOutsideFov) {
        Camera::with_fov(camera.fov_rad() + 6f64.to_radians())
    } else {
        *camera
    };
    let frame = if options.camera_mount.is_some() { OPTICAL_FRAME } else { "camera" };
    if let Some((x, y, yaw)) = options.camera_mount {
        // REP 103: the optical frame is the camera link turned so that z looks forward and x right.
        let link = transform(
            "base_link",
            "camera_link",
            0,
            [x, y, 0.4],
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        let optical = transform(
            "camera_link",
            OPTICAL_FRAME,
            0,
            [0.0; 3],
            nalgebra::UnitQuaternion::from_euler_angles(
                -std::f64::consts::FRAC_PI_2,
                0.0,
                -std::f64::consts::FRAC_PI_2,
            ),
        );
        w.put(
            topics::TF_STATIC,
            MsgType::TfMessage.name(),
            0,
            &ros2::encode(&ros2::TfMessage { transforms: vec![link, optical] }),
        )?;
    }
    if !options.camera_info_every_frame {
        w.put(topics::CAMERA_INFO, MsgType::CameraInfo.name(), 0, &camera_info_message(0, &camera, frame))?;
    }
    // Where each fault goes: the 1/4, 1/2 and 3/4 marks of its topic's events,
    // shifted by the fault's place in the enum (its discriminant) so that no two share a message.
    let mut per_role: BTreeMap<Role, usize> = BTreeMap::new();
    for e in &run.events {
        *per_role.entry(event_role(e)).or_default() += 1;
    }
    let marks = |fault: Fault| {
        let n = per_role.get(&fault.role()).copied().unwrap_or(0);
        let shift = fault as usize;
        [n / 4 + shift, n / 2 + shift, 3 * n / 4 + shift]
    };
    let mut seen: BTreeMap<Role, usize> = BTreeMap::new();
    let mut odometry = OdometryIntegrator::new(options.robot);
    let tf_out = options.ground_truth == GroundTruthOut::Tf || options.motion_on_tf_only;
    for event in &run.events {
        let t = event.t_ns();
        let role = event_role(event);
        let k = *seen.entry(role).and_modify(|k| *k += 1).or_insert(0);
        let faults: Vec<Fault> =
            options.faults.iter().copied().filter(|f| f.role() == role && marks(*f).contains(&k)).collect();
        match event {
            SensorEvent::Imu { yaw_rate_rad_s, .. } => {
                odometry.push_imu(t, *yaw_rate_rad_s).expect("simulated rates are finite");
            }
            SensorEvent::Encoders { left_rad, right_rad, .. } => {
                odometry.push_encoders(t, *left_rad, *right_rad).expect("simulated angles are finite");
            }
            _ => {}
        }
        if options.motion_on_tf_only && matches!(event, SensorEvent::Imu { .. } | SensorEvent::Encoders { .. }) {
            continue;
        }
        if let SensorEvent::GroundTruth { pose, .. } = event {
            if tf_out {
                let odom = odometry.pose();
                let mut transforms = Vec::new();
                if options.ground_truth == GroundTruthOut::Tf {
                    let map_from_odom = pose.compose(&odom.between(&Pose2::default()));
                    transforms.push(planar_transform("map", "odom", t, &map_from_odom));
                }
                transforms.push(planar_transform("odom", "base_link", t, &odom));
                w.put(topics::TF, MsgType::TfMessage.name(), t, &ros2::encode(&ros2::TfMessage { transforms }))?;
            }
            match options.ground_truth {
                GroundTruthOut::Tf => continue,
                GroundTruthOut::Odometry => {
                    let m = ros2::Odometry {
                        header: header(t, "map"),
                        child_frame_id: "base_link".into(),
                        pose: pose_with_covariance(pose, ground_truth_sigma),
                        twist: ros2::TwistWithCovariance { linear: zero3(), angular: zero3(), covariance: [0.0; 36] },
                    };
                    let bad = faults.contains(&Fault::NanGroundTruth);
                    let mut m = m;
                    if bad {
                        m.pose.pose.position.x = f64::NAN;
                    }
                    w.put("/ground_truth/odom", MsgType::Odometry.name(), t, &ros2::encode(&m))?;
                    continue;
                }
                GroundTruthOut::Pose => {}
            }
        }
        if let SensorEvent::Detections { detections, .. } = event {
            // (`k`: this detection event's index, the camera frame's.) The picture at the frame, and each detection's box from the object behind it.
            let mut boxes = None;
            if let Some((png, b)) = options.images.and_then(|img| crate::sim::image::frame(run, k, &camera, img)) {
                let m = ros2::CompressedImage { header: header(t, frame), format: "png".into(), data: png };
                w.put(IMAGE_TOPIC, MsgType::CompressedImage.name(), t, &ros2::encode(&m))?;
                boxes = Some(b);
            }
            if options.camera_info_every_frame {
                w.put(topics::CAMERA_INFO, MsgType::CameraInfo.name(), t, &camera_info_message(t, &camera, frame))?;
            }
            if options.silent_detector && detections.is_empty() && faults.is_empty() {
                continue;
            }
            let stamp = if faults.contains(&Fault::FutureStamp) { t + 3_600_000_000_000 } else { t };
            let data = if options.detections_3d {
                ros2::encode(&detection_3d_array(stamp, frame, detections, classes, &faults))
            } else {
                ros2::encode(&detection_2d_array(stamp, frame, detections, classes, &camera, &faults, boxes.as_deref()))
            };
            let ty = if options.detections_3d { MsgType::Detection3DArray } else { MsgType::Detection2DArray };
            w.put(topics::DETECTIONS, ty.name(), t, &data)?;
            continue;
        }
        let (topic, role, mut data) = ros2_message(event, classes, &camera, ground_truth_sigma.0, ground_truth_sigma.1);
        for f in &faults {
            match f {
                Fault::NanImu | Fault::NanGroundTruth => {
                    // Both messages end in a float64 array; put the NaN in their first float of interest.
                    data = match event {
                        SensorEvent::Imu { .. } => {
                            ros2_message(
                                &SensorEvent::Imu { t_ns: t, yaw_rate_rad_s: f64::NAN },
                                classes,
                                &camera,
                                0.0,
                                0.0,
                            )
                            .2
                        }
                        SensorEvent::GroundTruth { pose, .. } => {
                            let nan = Pose2 { x: f64::NAN, ..*pose };
                            ros2_message(
                                &SensorEvent::GroundTruth { t_ns: t, pose: nan },
                                classes,
                                &camera,
                                ground_truth_sigma.0,
                                ground_truth_sigma.1,
                            )
                            .2
                        }
                        _ => data,
                    }
                }
                Fault::TruncatedImu => data.truncate(data.len() / 2),
                Fault::ForeignJointState => {
                    let arm = ros2::JointState {
                        header: header(t, "arm_base"),
                        name: vec!["shoulder_joint".into(), "elbow_joint".into()],
                        position: vec![0.1, 0.2],
                        velocity: vec![],
                        effort: vec![],
                    };
                    w.put(topic, role.ros2_type(), t, &ros2::encode(&arm))?;
                }
                _ => {}
            }
        }
        w.put(topic, role.ros2_type(), t, &data)?;
    }
    w.w.write_metadata(&mcap::records::Metadata { name: "semloc".into(), metadata: metadata.clone() }).map_err(err)?;
    w.w.finish().map_err(err)?;
    Ok(())
}

/// The role of a simulated event's topic.
fn event_role(e: &SensorEvent) -> Role {
    match e {
        SensorEvent::Imu { .. } => Role::Imu,
        SensorEvent::Encoders { .. } => Role::Encoders,
        SensorEvent::GroundTruth { .. } => Role::GroundTruth,
        SensorEvent::Detections { .. } => Role::Detections,
    }
}

/// An MCAP writer that adds each topic's channel (and schema) when first used.
struct Writer<'a> {
    w: mcap::Writer<BufWriter<File>>,
    encoding: MessageEncoding,
    channels: BTreeMap<String, u16>,
    sequence: u32,
    path: &'a Path,
}

impl Writer<'_> {
    fn put(&mut self, topic: &str, schema: &str, log_time_ns: i64, data: &[u8]) -> Result<(), InputError> {
        let path = self.path;
        let err = |e: mcap::McapError| InputError::Mcap { path: path.into(), message: format!("writing: {e}") };
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let (enc, schema_enc, text) = match self.encoding {
                    MessageEncoding::Ros2 => {
                        ("cdr", "ros2msg", schemas::of(MsgType::of(schema).expect("semloc writes only types it reads")))
                    }
                    MessageEncoding::Json => ("json", "jsonschema", json_schema(schema).unwrap_or("{}").to_string()),
                };
                let sid = self.w.add_schema(schema, schema_enc, text.as_bytes()).map_err(err)?;
                let id = self.w.add_channel(sid, topic, enc, &BTreeMap::new()).map_err(err)?;
                self.channels.insert(topic.to_string(), id);
                id
            }
        };
        self.sequence += 1;
        let t = log_time_ns.max(0) as u64;
        let h = mcap::records::MessageHeader { channel_id: id, sequence: self.sequence, log_time: t, publish_time: t };
        self.w.write_to_known_channel(&h, data).map_err(err)
    }
}

fn zero3() -> ros2::Vector3 {
    ros2::Vector3 { x: 0.0, y: 0.0, z: 0.0 }
}

fn pose_with_covariance(pose: &Pose2, (sigma_m, sigma_rad): (f64, f64)) -> ros2::PoseWithCovariance {
    let mut covariance = [0.0; 36];
    covariance[0] = sigma_m * sigma_m;
    covariance[7] = sigma_m * sigma_m;
    covariance[35] = sigma_rad * sigma_rad;
    ros2::PoseWithCovariance {
        pose: ros2::Pose {
            position: ros2::Vector3 { x: pose.x, y: pose.y, z: 0.0 },
            orientation: yaw_quaternion(pose.theta),
        },
        covariance,
    }
}

fn transform(
    parent: &str,
    child: &str,
    t_ns: i64,
    p: [f64; 3],
    q: nalgebra::UnitQuaternion<f64>,
) -> ros2::TransformStamped {
    ros2::TransformStamped {
        header: header(t_ns, parent),
        child_frame_id: child.into(),
        transform: ros2::Transform {
            translation: ros2::Vector3 { x: p[0], y: p[1], z: p[2] },
            rotation: ros2::Quaternion { x: q.i, y: q.j, z: q.k, w: q.w },
        },
    }
}

fn planar_transform(parent: &str, child: &str, t_ns: i64, pose: &Pose2) -> ros2::TransformStamped {
    transform(
        parent,
        child,
        t_ns,
        [pose.x, pose.y, 0.0],
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, pose.theta),
    )
}

fn hypothesis(class: &str, score: f64) -> ros2::ObjectHypothesisWithPose {
    ros2::ObjectHypothesisWithPose {
        hypothesis: ros2::ObjectHypothesis { class_id: class.into(), score },
        pose: zero_pose_cov(),
    }
}

/// The detections of a frame as 2D boxes, with the detection-level `faults` added.
fn detection_2d_array(
    t_ns: i64,
    frame: &str,
    detections: &[crate::model::Detection],
    classes: &[String],
    camera: &Camera,
    faults: &[Fault],
    boxes: Option<&[Option<crate::sim::image::PixelBox>]>,
) -> ros2::Detection2DArray {
    // A box of the object's size where one is known (synthetic images), else 40 x 80 on the horizon;
    // its centre column is the detection's bearing (what a reader takes from it).
    let boxed = |k: usize, results: Vec<ros2::ObjectHypothesisWithPose>, u: f64| {
        let [_, v, size_x, size_y] = boxes.and_then(|b| b.get(k).copied().flatten()).unwrap_or([u, 240.0, 40.0, 80.0]);
        ros2::Detection2D {
            header: header(t_ns, frame),
            results,
            bbox: ros2::BoundingBox2D {
                center: ros2::Pose2D { position: ros2::Point2D { x: u, y: v }, theta: 0.0 },
                size_x,
                size_y,
            },
            id: k.to_string(),
        }
    };
    let mut out: Vec<ros2::Detection2D> = detections
        .iter()
        .enumerate()
        .map(|(k, d)| boxed(k, vec![hypothesis(&classes[d.class.0], d.score)], camera.column_of_bearing(d.bearing_rad)))
        .collect();
    let n = out.len();
    for f in faults {
        match f {
            Fault::BoxOutsideImage => out.push(boxed(n, vec![hypothesis(&classes[0], 0.7)], -50.0)),
            // Inside the (wider) image, 1 deg beyond the model's half angle (3 deg inside the camera's).
            Fault::BearingOutsideFov => out.push(boxed(
                n,
                vec![hypothesis(&classes[0], 0.7)],
                camera.column_of_bearing(0.5 * camera.fov_rad() - 2f64.to_radians()),
            )),
            Fault::UnknownClass => out.push(boxed(n, vec![hypothesis("person", 0.9)], camera.cx)),
            Fault::NoHypothesis => out.push(boxed(n, vec![], camera.cx)),
            _ => {}
        }
    }
    ros2::Detection2DArray { header: header(t_ns, frame), detections: out }
}

/// The detections of a frame as 3D boxes 4 m away in the optical frame (z forward, x right).
fn detection_3d_array(
    t_ns: i64,
    frame: &str,
    detections: &[crate::model::Detection],
    classes: &[String],
    faults: &[Fault],
) -> ros2::Detection3DArray {
    let boxed = |k: usize, results: Vec<ros2::ObjectHypothesisWithPose>, bearing: f64| {
        let (s, c) = bearing.sin_cos();
        let center = if frame.contains("optical") { [-4.0 * s, 0.0, 4.0 * c] } else { [4.0 * c, 4.0 * s, 0.0] };
        ros2::Detection3D {
            header: header(t_ns, frame),
            results,
            bbox: ros2::BoundingBox3D {
                center: ros2::Pose {
                    position: ros2::Vector3 { x: center[0], y: center[1], z: center[2] },
                    orientation: yaw_quaternion(0.0),
                },
                size: ros2::Vector3 { x: 0.5, y: 1.0, z: 0.5 },
            },
            id: k.to_string(),
        }
    };
    let mut out: Vec<ros2::Detection3D> = detections
        .iter()
        .enumerate()
        .map(|(k, d)| boxed(k, vec![hypothesis(&classes[d.class.0], d.score)], d.bearing_rad))
        .collect();
    let n = out.len();
    for f in faults {
        match f {
            Fault::UnknownClass => out.push(boxed(n, vec![hypothesis("person", 0.9)], 0.0)),
            Fault::NoHypothesis => out.push(boxed(n, vec![], 0.0)),
            _ => {}
        }
    }
    ros2::Detection3DArray { header: header(t_ns, frame), detections: out }
}
