//! Decoding one message of a recording into the replay's time-stamped
//! inputs (`replay::input`): semloc's JSON messages (`io::json`) and the
//! ROS 2 CDR messages (`io::ros2`) of each role, each field checked
//! finite; a detection that cannot be used (outside the image or the field
//! of view, unknown class, no hypothesis) is passed over with its reason,
//! and a message that cannot be is the error (`io::faults`).

use super::channels::{Assigned, Codec, codec_of, topics};
use super::faults::{DetectionLimits, SkipReason};
use super::json::{JsonDetections, JsonGroundTruthPose, JsonImu, JsonWheelEncoders};
use super::ros2::{self, MsgType};
use crate::geometry::Pose2;
use crate::replay::input::{Camera, Input, NamedDetection, Picture, Role};

/// Ground-truth pose from a ROS 2 `PoseWithCovarianceStamped`.
pub fn pose_of(p: &ros2::Pose) -> Pose2 {
    Pose2::new(p.position.x, p.position.y, p.orientation.yaw())
}

/// The 3D rigid transform of a ROS `Transform` (rotation normalised).
pub fn isometry_of(t: &ros2::Transform) -> nalgebra::Isometry3<f64> {
    let q = nalgebra::Quaternion::new(t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z);
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        nalgebra::UnitQuaternion::from_quaternion(q),
    )
}

/// Decodes one message of `topic` the way the reader does (what the fault
/// policy skips is the error), `schema_name` being a ROS 2 type or one of
/// semloc's JSON schemas; `camera` carries the calibration from one
/// `CameraInfo` to the detections after it. For tests and fuzzing.
pub fn decode_message(
    topic: &str,
    schema_name: &str,
    data: &[u8],
    log_time_ns: i64,
    camera: &mut Option<Camera>,
    limits: Option<&DetectionLimits>,
) -> Result<Vec<Input>, SkipReason> {
    let channel = super::mcap_file::ChannelInfo {
        id: 0,
        topic: topic.into(),
        message_encoding: if schema_name.starts_with("semloc/") { "json" } else { "cdr" }.into(),
        schema_name: schema_name.into(),
        schema_encoding: if schema_name.starts_with("semloc/") { "jsonschema" } else { "ros2msg" }.into(),
        message_count: None,
    };
    let (role, codec) = codec_of(&channel).map_err(|e| SkipReason::Undecodable(e.to_string()))?;
    let wheels = (topics::LEFT_WHEEL.to_string(), topics::RIGHT_WHEEL.to_string());
    let ctx = Context { topic, log_time_ns, wheels: &wheels, limits, pictures: true };
    decode(&Assigned { role, topic: topic.into(), codec }, data, &ctx, camera).map(|d| d.inputs)
}

/// What the decoder needs besides the bytes (`log_time_ns`: what an unset stamp falls back to).
pub(super) struct Context<'a> {
    pub(super) topic: &'a str,
    pub(super) log_time_ns: i64,
    pub(super) wheels: &'a (String, String),
    pub(super) limits: Option<&'a DetectionLimits>,
    /// Decode the images' pixels, not only their stamps.
    pub(super) pictures: bool,
}

/// One message decoded: its inputs (a `TFMessage` holds several), its
/// header stamp when it has one, and the detections passed over in it.
pub(super) struct Decoded {
    pub(super) inputs: Vec<Input>,
    pub(super) stamp_ns: Option<i64>,
    pub(super) detections_read: u64,
    pub(super) detection_skips: Vec<(usize, SkipReason)>,
}

impl Decoded {
    fn one(input: Input, stamp_ns: Option<i64>) -> Self {
        Self { inputs: vec![input], stamp_ns, detections_read: 0, detection_skips: Vec::new() }
    }
}

/// Bytes per pixel of a ROS image encoding semloc shows (`None`: one it does not).
pub fn bytes_per_pixel(encoding: &str) -> Option<u32> {
    Some(match encoding {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" | "32FC1" => 4,
        _ => return None,
    })
}

/// A `sensor_msgs/Image` checked: an encoding semloc shows, a step that holds a row, and `step * height`
/// bytes; else [`Picture::Unshown`] with the reason (the image still ticks the camera clock).
fn raw_picture(m: ros2::Image) -> Picture {
    let ros2::Image { width, height, encoding, is_bigendian, step, data, .. } = m;
    let big_endian = is_bigendian != 0;
    let Some(bpp) = bytes_per_pixel(&encoding) else {
        return Picture::Unshown(format!("image encoding {encoding:?} is not one semloc shows"));
    };
    let row = u64::from(width) * u64::from(bpp);
    if width == 0 || height == 0 || u64::from(step) < row || (data.len() as u64) < u64::from(step) * u64::from(height) {
        return Picture::Unshown(format!(
            "image {width} x {height} {encoding}: step {step} and {} bytes do not hold it",
            data.len()
        ));
    }
    Picture::Raw { width, height, encoding, big_endian, step, data }
}

/// The stamp of a ROS header, or the log time when the stamp is unset (0).
fn stamp_or(h: &ros2::Header, log_time_ns: i64) -> i64 {
    match h.stamp.nanos() {
        0 => log_time_ns,
        t => t,
    }
}

/// The header stamp, when set (0 is "unset": the log time stands in and is not checked).
fn stamp_of(h: &ros2::Header) -> Option<i64> {
    Some(h.stamp.nanos()).filter(|&t| t != 0)
}

/// The `frame_id` of a CDR message that starts with a `Header`.
pub(super) fn frame_id_of(data: &[u8]) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Start {
        header: ros2::Header,
    }
    ros2::decode_prefix::<Start>(data).ok().map(|s| s.header.frame_id)
}

fn finite(field: &str, vals: &[f64]) -> Result<(), SkipReason> {
    if vals.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SkipReason::NotFinite { field: field.into(), values: vals.to_vec() })
    }
}

/// A detection's class and score from its most likely hypothesis, checked.
fn hypothesis(results: &[ros2::ObjectHypothesisWithPose]) -> Result<(String, f64), SkipReason> {
    let best = results
        .iter()
        .filter(|h| h.hypothesis.score.is_finite())
        .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score));
    match best {
        Some(h) => Ok((h.hypothesis.class_id.clone(), h.hypothesis.score)),
        None if results.is_empty() => Err(SkipReason::NoHypothesis),
        None => Err(SkipReason::NotFinite {
            field: "results[].hypothesis.score".into(),
            values: results.iter().map(|h| h.hypothesis.score).collect(),
        }),
    }
}

pub(super) fn decode(
    a: &Assigned,
    data: &[u8],
    ctx: &Context<'_>,
    camera: &mut Option<Camera>,
) -> Result<Decoded, SkipReason> {
    let log_time_ns = ctx.log_time_ns;
    let undecodable = |e: String| SkipReason::Undecodable(e);
    let json = |e: serde_json::Error| SkipReason::Undecodable(format!("invalid JSON message: {e}"));
    let cdr = |e: ros2::DecodeError| undecodable(e.to_string());
    let decoded = match (a.role, a.codec) {
        (Role::Imu, Codec::Json) => {
            let m: JsonImu = serde_json::from_slice(data).map_err(json)?;
            finite("yaw_rate_rad_s", &[m.yaw_rate_rad_s])?;
            Decoded::one(
                Input::Imu { t_ns: m.stamp_ns.unwrap_or(log_time_ns), yaw_rate_rad_s: m.yaw_rate_rad_s },
                m.stamp_ns,
            )
        }
        (Role::Encoders, Codec::Json) => {
            let m: JsonWheelEncoders = serde_json::from_slice(data).map_err(json)?;
            finite("left_rad, right_rad", &[m.left_rad, m.right_rad])?;
            Decoded::one(
                Input::Encoders {
                    t_ns: m.stamp_ns.unwrap_or(log_time_ns),
                    left_rad: m.left_rad,
                    right_rad: m.right_rad,
                },
                m.stamp_ns,
            )
        }
        (Role::GroundTruth, Codec::Json) => {
            let m: JsonGroundTruthPose = serde_json::from_slice(data).map_err(json)?;
            finite("x_m, y_m, yaw_rad", &[m.x_m, m.y_m, m.yaw_rad])?;
            Decoded::one(
                Input::GroundTruth {
                    t_ns: m.stamp_ns.unwrap_or(log_time_ns),
                    pose: Pose2::new(m.x_m, m.y_m, m.yaw_rad),
                },
                m.stamp_ns,
            )
        }
        (Role::Detections, Codec::Json) => {
            let m: JsonDetections = serde_json::from_slice(data).map_err(json)?;
            let raw = m.detections.into_iter().map(|d| Ok((d.class, d.score, d.bearing_rad, None, None))).collect();
            detections(m.stamp_ns.unwrap_or(log_time_ns), m.stamp_ns, raw, ctx)
        }
        (_, Codec::Json) => return Err(undecodable(format!("no JSON message for the {} role", a.role.name()))),
        (_, Codec::Cdr(MsgType::Imu)) => {
            let m: ros2::Imu = ros2::decode(data).map_err(cdr)?;
            finite("angular_velocity.z", &[m.angular_velocity.z])?;
            Decoded::one(
                Input::Imu { t_ns: stamp_or(&m.header, log_time_ns), yaw_rate_rad_s: m.angular_velocity.z },
                stamp_of(&m.header),
            )
        }
        (_, Codec::Cdr(MsgType::JointState)) => {
            let m: ros2::JointState = ros2::decode(data).map_err(cdr)?;
            let find = |name: &str| m.name.iter().position(|n| n == name).and_then(|k| m.position.get(k).copied());
            let (Some(left_rad), Some(right_rad)) = (find(&ctx.wheels.0), find(&ctx.wheels.1)) else {
                // Several publishers often share /joint_states: pass over the others.
                return Err(SkipReason::NoWheelJoints { wanted: ctx.wheels.clone(), names: m.name.clone() });
            };
            finite("position (wheel joints)", &[left_rad, right_rad])?;
            Decoded::one(
                Input::Encoders { t_ns: stamp_or(&m.header, log_time_ns), left_rad, right_rad },
                stamp_of(&m.header),
            )
        }
        (role, Codec::Cdr(MsgType::Odometry)) => {
            let m: ros2::Odometry = ros2::decode(data).map_err(cdr)?;
            let pose = pose_of(&m.pose.pose);
            finite("pose.pose", &[pose.x, pose.y, pose.theta])?;
            let t_ns = stamp_or(&m.header, log_time_ns);
            let input = if role == Role::GroundTruth {
                Input::GroundTruth { t_ns, pose }
            } else {
                Input::Odometry { t_ns, pose }
            };
            Decoded::one(input, stamp_of(&m.header))
        }
        (_, Codec::Cdr(MsgType::PoseWithCovarianceStamped)) => {
            let m: ros2::PoseWithCovarianceStamped = ros2::decode(data).map_err(cdr)?;
            let pose = pose_of(&m.pose.pose);
            finite("pose.pose", &[pose.x, pose.y, pose.theta])?;
            Decoded::one(Input::GroundTruth { t_ns: stamp_or(&m.header, log_time_ns), pose }, stamp_of(&m.header))
        }
        (_, Codec::Cdr(MsgType::CameraInfo)) => {
            let m: ros2::CameraInfo = ros2::decode(data).map_err(cdr)?;
            let (fx, cx) = m.fx_cx();
            if !(fx > 0.0 && fx.is_finite() && cx.is_finite() && m.width > 0) {
                return Err(SkipReason::InvalidCamera { fx, cx, width: m.width });
            }
            let (fy, cy) = (m.k[4], m.k[5]);
            let (fy, cy) =
                if fy > 0.0 && fy.is_finite() && cy.is_finite() { (fy, cy) } else { (fx, f64::from(m.height) / 2.0) };
            let c = Camera { width: m.width, height: m.height, fx, cx, fy, cy };
            *camera = Some(c);
            Decoded::one(Input::CameraInfo { t_ns: stamp_or(&m.header, log_time_ns), camera: c }, stamp_of(&m.header))
        }
        (_, Codec::Cdr(MsgType::Image)) if !ctx.pictures => {
            let m: ros2::ImageStart = ros2::decode_prefix(data).map_err(cdr)?;
            Decoded::one(
                Input::CameraImage { t_ns: stamp_or(&m.header, log_time_ns), picture: None },
                stamp_of(&m.header),
            )
        }
        (_, Codec::Cdr(MsgType::Image)) => {
            // An image whose pixels do not decode still ticks the camera clock, as without pictures.
            let (header, picture) = match ros2::decode::<ros2::Image>(data) {
                Ok(m) => (m.header.clone(), raw_picture(m)),
                Err(e) => {
                    let m: ros2::ImageStart = ros2::decode_prefix(data).map_err(cdr)?;
                    (m.header, Picture::Unshown(format!("the image's pixels do not decode: {e}")))
                }
            };
            let t_ns = stamp_or(&header, log_time_ns);
            Decoded::one(Input::CameraImage { t_ns, picture: Some(Box::new(picture)) }, stamp_of(&header))
        }
        (_, Codec::Cdr(MsgType::CompressedImage)) => {
            let m: ros2::CompressedImage = ros2::decode(data).map_err(cdr)?;
            let t_ns = stamp_or(&m.header, log_time_ns);
            let picture = ctx.pictures.then(|| Box::new(Picture::Encoded { format: m.format, data: m.data }));
            Decoded::one(Input::CameraImage { t_ns, picture }, stamp_of(&m.header))
        }
        (_, Codec::Cdr(MsgType::Detection2DArray)) => {
            let m: ros2::Detection2DArray = ros2::decode(data).map_err(cdr)?;
            let Some(cam) = *camera else {
                return Err(SkipReason::BeforeCameraInfo);
            };
            let raw = m
                .detections
                .iter()
                .map(|d| {
                    let (class, score) = hypothesis(&d.results)?;
                    let u = d.bbox.center.position.x;
                    finite("bbox.center.position.x", &[u])?;
                    if !(0.0..=f64::from(cam.width)).contains(&u) {
                        return Err(SkipReason::OutsideImage { column: u, width: cam.width });
                    }
                    let b = &d.bbox;
                    let bbox = [u, b.center.position.y, b.size_x, b.size_y];
                    let bbox = bbox.iter().all(|v| v.is_finite()).then_some(bbox);
                    Ok((class, score, cam.bearing_of_column(u), None, bbox))
                })
                .collect();
            detections(stamp_or(&m.header, log_time_ns), stamp_of(&m.header), raw, ctx)
        }
        (_, Codec::Cdr(MsgType::Detection3DArray)) => {
            let m: ros2::Detection3DArray = ros2::decode(data).map_err(cdr)?;
            let raw = m
                .detections
                .iter()
                .map(|d| {
                    let (class, score) = hypothesis(&d.results)?;
                    let c = d.bbox.center.position;
                    finite("bbox.center.position", &[c.x, c.y, c.z])?;
                    // The box's own header names its frame when the array's does not.
                    let frame = if d.header.frame_id.is_empty() { &m.header.frame_id } else { &d.header.frame_id };
                    let forward = if crate::replay::tf::is_optical(frame) { c.z } else { c.x };
                    if forward <= 0.0 {
                        return Err(SkipReason::BehindCamera { forward_m: forward });
                    }
                    let range = (c.x * c.x + c.y * c.y + c.z * c.z).sqrt();
                    Ok((class, score, crate::replay::tf::bearing_in_frame(frame, [c.x, c.y, c.z]), Some(range), None))
                })
                .collect();
            detections(stamp_or(&m.header, log_time_ns), stamp_of(&m.header), raw, ctx)
        }
        (_, Codec::Cdr(MsgType::TfMessage)) => {
            let m: ros2::TfMessage = ros2::decode(data).map_err(cdr)?;
            let is_static = ctx.topic.ends_with("tf_static");
            let mut inputs = Vec::with_capacity(m.transforms.len());
            for t in &m.transforms {
                let (p, q) = (t.transform.translation, t.transform.rotation);
                finite("transforms[].transform", &[p.x, p.y, p.z, q.x, q.y, q.z, q.w])?;
                if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12 {
                    return Err(SkipReason::NotFinite {
                        field: "transforms[].transform.rotation (zero quaternion)".into(),
                        values: vec![q.x, q.y, q.z, q.w],
                    });
                }
                // Static transforms hold at all times (their stamp is often that of the publisher's start).
                let t_ns = if is_static { log_time_ns } else { stamp_or(&t.header, log_time_ns) };
                inputs.push(Input::Transform {
                    t_ns,
                    parent: t.header.frame_id.clone(),
                    child: t.child_frame_id.clone(),
                    transform: isometry_of(&t.transform),
                    is_static,
                });
            }
            // Each transform's stamp is checked by itself (`Recording::inputs`).
            Decoded { inputs, stamp_ns: None, detections_read: 0, detection_skips: Vec::new() }
        }
    };
    Ok(decoded)
}

/// One detection as a message gives it, `(class, score, bearing_rad,
/// range_m)`, or why it cannot be used.
type RawDetection = Result<(String, f64, f64, Option<f64>, Option<[f64; 4]>), SkipReason>;

/// A detection message from its raw detections (class, score, bearing,
/// range, or why one cannot be used), each checked against the limits.
fn detections(t_ns: i64, stamp_ns: Option<i64>, raw: Vec<RawDetection>, ctx: &Context<'_>) -> Decoded {
    let detections_read = raw.len() as u64;
    let mut out = Vec::with_capacity(raw.len());
    let mut detection_skips = Vec::new();
    for (k, d) in raw.into_iter().enumerate() {
        let checked = d.and_then(|(class, score, bearing_rad, range_m, bbox)| {
            finite("score, bearing", &[score, bearing_rad])?;
            if let Some(limits) = ctx.limits {
                limits.check(&class, score, bearing_rad)?;
            }
            Ok(NamedDetection { class, score, bearing_rad, range_m, bbox })
        });
        match checked {
            Ok(d) => out.push(d),
            Err(reason) => detection_skips.push((k, reason)),
        }
    }
    Decoded { inputs: vec![Input::Detections { t_ns, detections: out }], stamp_ns, detections_read, detection_skips }
}
