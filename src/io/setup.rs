//! What the configuration and the start of a recording decide together
//! before the first frame (beyond the paper): the camera's angle of view
//! (the configuration's, else its `CameraInfo`'s; a disagreement of more
//! than a degree is a warning naming both), its mount (the configuration's
//! `camera.x_m`, `y_m`, `yaw_deg`, else `/tf_static` from the base frame to
//! the detections' frame, optical or not), the ground-truth source (a pose
//! topic, `nav_msgs/Odometry` named as one, or the `map -> base` chain of
//! the transform tree), the motion source (encoders, odometry messages, or
//! `odom -> base` from the tree) and the frame clock.

use super::InputError;
use super::config::{ClockChoice, Config};
use super::recording::{Probe, Recording};
use crate::model::SensorModel;
use crate::replay::FrameClock;
use crate::replay::input::Role;
use crate::replay::tf::{TfTree, camera_mount, is_optical};

/// Where the ground truth comes from (`--ground-truth`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GroundTruthChoice {
    /// The pose topic when there is one, else the transform tree when it links `map` to the base.
    #[default]
    Auto,
    /// A pose topic (`PoseWithCovarianceStamped`, or an `Odometry` named with `--ground-truth-topic`).
    Pose,
    /// The transform tree, `frames.map -> frames.base`.
    Tf,
}

/// The ground truth used.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum GroundTruthSource {
    Topic(String),
    Tf { map: String, base: String },
    None,
}

/// The motion source used.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MotionSource {
    Encoders,
    Odometry,
    Tf {
        odom: String,
        base: String,
    },
    /// None found, for a command that needs none (`semloc map`, `calibrate`, `inspect`).
    None,
}

/// Everything decided, with what the user should read about it.
#[derive(Clone, Debug)]
pub struct Setup {
    pub sensor: SensorModel,
    pub ground_truth: GroundTruthSource,
    pub motion: MotionSource,
    pub clock: FrameClock,
    /// Where the angle of view and the camera mount came from.
    pub notes: Vec<String>,
    pub warnings: Vec<String>,
}

/// Whether the transforms seen link `from` down to `to` (`to` is `from` or below it).
fn linked(probe: &Probe, from: &str, to: &str) -> bool {
    // Walk child -> parent over every edge seen (static or not).
    let mut frame = to.to_string();
    for _ in 0..64 {
        if frame == from {
            return true;
        }
        match probe.tf_edges.iter().find(|(_, child)| *child == frame) {
            Some((parent, _)) => frame = parent.clone(),
            None => return false,
        }
    }
    false
}

/// Resolves the setup of `recording` under `config`; an error when a
/// source asked for is not there, or when `needs_motion` and there is no
/// motion source.
pub fn resolve(
    config: &Config,
    probe: &Probe,
    recording: &Recording,
    ground_truth: GroundTruthChoice,
    needs_motion: bool,
) -> Result<Setup, InputError> {
    let path = recording.path();
    let fail = |message: String| InputError::Mcap { path: path.into(), message };
    let mut params = config.sensor.params().clone();
    let (mut notes, mut warnings) = (Vec::new(), Vec::new());
    if let Some((camera, frame)) = &probe.camera {
        let from_camera = camera.fov_rad();
        let frame = if frame.is_empty() { String::new() } else { format!(" (frame {frame})") };
        if !config.fov_given {
            params.detection.fov_rad = from_camera;
            notes.push(format!("angle of view {:.2} deg from CameraInfo{frame}", from_camera.to_degrees()));
        } else if (from_camera - params.detection.fov_rad).abs() > 1f64.to_radians() {
            warnings.push(format!(
                "the configuration's camera.fov_deg {:.2} differs from CameraInfo's angle of view {:.2} deg{frame} by more than 1 deg; the configuration's is used",
                params.detection.fov_rad.to_degrees(),
                from_camera.to_degrees()
            ));
        }
    }
    // The camera mount: base -> the detections' frame (else CameraInfo's) on /tf_static.
    let camera_frame = probe
        .detections_frame
        .clone()
        .filter(|f| !f.is_empty())
        .or_else(|| probe.camera.as_ref().map(|(_, f)| f.clone()).filter(|f| !f.is_empty()));
    let mut tree = TfTree::new(0);
    tree.insert_static(&probe.static_transforms);
    let base = &config.frames.base;
    let from_tf = camera_frame
        .as_ref()
        .and_then(|f| tree.lookup(base, f, 0).map(|t| (f.clone(), camera_mount(&t, is_optical(f)))));
    let d = &mut params.detection;
    match (from_tf, config.camera_mount_given) {
        (Some((frame, (x, y, yaw))), false) => {
            (d.camera_x_m, d.camera_y_m, d.camera_yaw_rad) = (x, y, yaw);
            notes.push(format!(
                "camera mount from /tf_static ({base} -> {frame}): x {x:.3} m, y {y:.3} m, yaw {:.2} deg",
                yaw.to_degrees()
            ));
        }
        (Some((frame, (x, y, yaw))), true) => {
            if (x - d.camera_x_m).hypot(y - d.camera_y_m) > 0.01
                || crate::geometry::wrap_angle(yaw - d.camera_yaw_rad).abs() > 1f64.to_radians()
            {
                warnings.push(format!(
                    "the configuration's camera mount (x {:.3} m, y {:.3} m, yaw {:.2} deg) differs from /tf_static's {base} -> {frame} (x {x:.3} m, y {y:.3} m, yaw {:.2} deg); the configuration's is used",
                    d.camera_x_m,
                    d.camera_y_m,
                    d.camera_yaw_rad.to_degrees(),
                    yaw.to_degrees()
                ));
            }
        }
        (None, _) => {}
    }
    let sensor = SensorModel::new(params).map_err(|source| InputError::Invalid {
        path: path.into(),
        field: "camera (from CameraInfo / tf_static)".into(),
        source,
    })?;
    let f = &config.frames;
    let tf_gt = linked(probe, &f.map, &f.base);
    let ground_truth = match ground_truth {
        GroundTruthChoice::Pose | GroundTruthChoice::Auto if recording.has(Role::GroundTruth) => {
            GroundTruthSource::Topic(
                recording
                    .roles()
                    .into_iter()
                    .find(|(r, _)| *r == Role::GroundTruth)
                    .map(|(_, t)| t)
                    .unwrap_or_default(),
            )
        }
        GroundTruthChoice::Pose => {
            return Err(fail(format!(
                "--ground-truth pose: no topic for the ground-truth role (type {}); name one with --ground-truth-topic",
                Role::GroundTruth.ros2_type_list()
            )));
        }
        GroundTruthChoice::Tf | GroundTruthChoice::Auto if tf_gt => {
            GroundTruthSource::Tf { map: f.map.clone(), base: f.base.clone() }
        }
        GroundTruthChoice::Tf => {
            return Err(fail(format!(
                "--ground-truth tf: the transforms at the start of the recording do not link {} to {} (seen: {}); set frames.map / frames.base",
                f.map,
                f.base,
                edges(probe)
            )));
        }
        GroundTruthChoice::Auto => GroundTruthSource::None,
    };
    let motion = if recording.has(Role::Encoders) {
        MotionSource::Encoders
    } else if recording.has(Role::Odometry) {
        MotionSource::Odometry
    } else if linked(probe, &f.odom, &f.base) {
        MotionSource::Tf { odom: f.odom.clone(), base: f.base.clone() }
    } else if !needs_motion {
        MotionSource::None
    } else {
        return Err(fail(format!(
            "no motion source: no topic for the encoders role ({}) or the odometry role ({}), and no {} -> {} transforms (seen: {})",
            Role::Encoders.ros2_type_list(),
            Role::Odometry.ros2_type_list(),
            f.odom,
            f.base,
            edges(probe)
        )));
    };
    let clock = match config.frame_clock {
        ClockChoice::Detections => FrameClock::Detections,
        ClockChoice::CameraInfo | ClockChoice::Image => {
            let role = if config.frame_clock == ClockChoice::CameraInfo { Role::CameraInfo } else { Role::Image };
            recording.require(&[role])?;
            FrameClock::Camera(role)
        }
        ClockChoice::Auto => match probe.camera_clock_role {
            Some(role) if probe.camera_clock_usable() => FrameClock::Camera(role),
            _ => FrameClock::Detections,
        },
    };
    Ok(Setup { sensor, ground_truth, motion, clock, notes, warnings })
}

impl Setup {
    /// An error naming what was looked for when there is no ground truth
    /// (for the commands that need one: `semloc map`, `calibrate`).
    pub fn require_ground_truth(
        &self,
        probe: &Probe,
        config: &Config,
        path: &std::path::Path,
    ) -> Result<(), InputError> {
        if self.ground_truth != GroundTruthSource::None {
            return Ok(());
        }
        Err(InputError::Mcap {
            path: path.into(),
            message: format!(
                "no ground truth: no topic for the ground-truth role (type {}; name one with --ground-truth-topic), and the transforms at the start of the recording do not link {} to {} (seen: {}; set frames.map / frames.base)",
                Role::GroundTruth.ros2_type_list(),
                config.frames.map,
                config.frames.base,
                edges(probe)
            ),
        })
    }
}

/// The transforms seen, `parent -> child`, for messages.
fn edges(probe: &Probe) -> String {
    if probe.tf_edges.is_empty() {
        return "none".into();
    }
    probe.tf_edges.iter().map(|(p, c)| format!("{p} -> {c}")).collect::<Vec<_>>().join(", ")
}

impl FrameClock {
    /// How a user reads it.
    pub fn describe(&self) -> String {
        match self {
            FrameClock::Detections => "detection messages".into(),
            FrameClock::Camera(role) => {
                format!("the camera's {} stamps", if *role == Role::Image { "image" } else { "CameraInfo" })
            }
        }
    }
}
