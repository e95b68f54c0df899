//! The robot and sensor configuration file (`--config`, JSON), also stored
//! by the simulator in a recording's `semloc` metadata record (key
//! `config`) so that its recordings replay with no flags. Every key is
//! optional and defaults to the core's values (the paper's); unknown keys are
//! rejected. Units are in the key names.
//!
//! ```json
//! { "classes": ["door", "chair"],
//!   "robot": { "wheel_radius_m": 0.1, "track_width_m": 0.5,
//!              "left_wheel_joint": "left_wheel_joint", "right_wheel_joint": "right_wheel_joint" },
//!   "camera": { "fov_deg": 94, "max_range_m": 10, "yaw_deg": 0 },
//!   "detection": { "p_d0": 0.92, "sigma_d_m": 4.53 },
//!   "observation": { "sigma_bearing_deg": 4, "confusion": [[0.94, 0.08], [0.06, 0.92]],
//!                    "score": { "kind": "truncated_normal", "matched": { "mean": 0.6, "sd": 0.3 },
//!                               "mismatched": { "mean": 0.2, "sd": 0.3 } },
//!                    "score_range": [-0.5, 1.5] },
//!   "clutter": { "rate": 2 },
//!   (a learned score model instead: "score": { "kind": "tabulated", "densities": [
//!        { "detected": "door", "true": "door", "values": [..] }, .. one per class pair ] },
//!    values on evenly spaced nodes spanning score_range, linear between them,
//!    integrating to 1; `semloc calibrate` writes these with their provenance)
//!   "motion_noise": { "alpha1": 0.03, "alpha2": 0.015, "alpha3": 0.03, "alpha4": 0.015,
//!                     "translation_floor_m": 0.02, "rotation_floor_rad": 0.01 },
//!   "topics": { "imu": "/imu/data", "encoders": "/joint_states", "odometry": "/odom",
//!               "ground_truth": "/amcl_pose", "detections": "/detections", "camera_info": "/camera/camera_info" },
//!   "reorder_window_s": 0.5,
//!   "frames": { "map": "map", "odom": "odom", "base": "base_link" },
//!   "max_stamp_offset_s": 10, "frame_clock": "auto" }
//! ```
//!
//! `motion_noise` given (any of its keys) is Table 5.6 noise with those
//! values (the rest at `motion::OdometryNoise`'s defaults) in place of the
//! filter preset's (the default filter's is noise on distance and heading).
//!
//! `camera` also takes `x_m`, `y_m` (its position in the robot frame);
//! without them, and without `yaw_deg`, a camera mount on `/tf_static`
//! (`frames.base` to the detections' frame) is used. Without `fov_deg`, a
//! `CameraInfo`'s angle of view is used.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::InputError;
use crate::model::{ConfusionMatrix, ModelError, Normal, ScoreModel, ScoreTable, SensorModel, SensorModelParams};
use crate::motion::{DiffDriveParams, OdometryNoise};
use crate::replay::input::Role;

#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub classes: Option<Vec<String>>,
    #[serde(default)]
    pub robot: RobotSection,
    #[serde(default)]
    pub camera: CameraSection,
    #[serde(default)]
    pub detection: DetectionSection,
    #[serde(default)]
    pub observation: ObservationSection,
    #[serde(default)]
    pub clutter: ClutterSection,
    #[serde(default)]
    pub motion_noise: NoiseSection,
    #[serde(default)]
    pub topics: TopicsSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reorder_window_s: Option<f64>,
    #[serde(default)]
    pub frames: FramesSection,
    /// Largest distance of a stamp from its log time beyond the topic's usual offset (s; default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_stamp_offset_s: Option<f64>,
    /// What numbers the frames: auto (default), detections, camera_info or image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_clock: Option<ClockChoice>,
}

/// The frame clock a configuration asks for (see `replay::FrameClock`).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ClockChoice {
    /// The camera's clock when its stamps outnumber the detection messages
    /// and carry (nearly) all of them, else the detections'.
    #[default]
    Auto,
    Detections,
    CameraInfo,
    Image,
}

macro_rules! section {
    ($name:ident { $($field:ident : $ty:ty),* $(,)? }) => {
        #[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            $(#[serde(default, skip_serializing_if = "Option::is_none")] pub $field: Option<$ty>,)*
        }
    };
}

section!(RobotSection { wheel_radius_m: f64, track_width_m: f64, left_wheel_joint: String, right_wheel_joint: String });
section!(CameraSection { fov_deg: f64, max_range_m: f64, yaw_deg: f64, x_m: f64, y_m: f64 });
section!(DetectionSection { p_d0: f64, sigma_d_m: f64 });
section!(ObservationSection { sigma_bearing_deg: f64, confusion: Vec<Vec<f64>>, score: ScoreSection, score_range: [f64; 2] });
section!(ClutterSection { rate: f64 });
section!(NoiseSection {
    alpha1: f64,
    alpha2: f64,
    alpha3: f64,
    alpha4: f64,
    translation_floor_m: f64,
    rotation_floor_rad: f64
});
section!(TopicsSection {
    imu: String,
    encoders: String,
    odometry: String,
    ground_truth: String,
    detections: String,
    camera_info: String,
    image: String
});
section!(FramesSection { map: String, odom: String, base: String });

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NormalSection {
    pub mean: f64,
    pub sd: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ScoreSection {
    Uniform,
    TruncatedNormal {
        matched: NormalSection,
        mismatched: NormalSection,
    },
    /// One density per (detected, true) class pair on a grid over the score range.
    Tabulated {
        densities: Vec<TabulatedSection>,
    },
}

/// One tabulated score density `p_s(s | detected, true)`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TabulatedSection {
    pub detected: String,
    #[serde(rename = "true")]
    pub truth: String,
    /// Density at evenly spaced nodes from `score_range[0]` to `score_range[1]`.
    pub values: Vec<f64>,
    /// Provenance written by `semloc calibrate` (not read): the effective
    /// number of weighted samples, the kernel bandwidth, a fallback used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effective_samples: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandwidth: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback: Option<String>,
}

/// Everything a configuration decides, with defaults filled in.
#[derive(Clone, Debug)]
pub struct Config {
    pub sensor: SensorModel,
    pub robot: DiffDriveParams,
    pub wheel_joints: (String, String),
    /// The motion noise the file sets (`None`: no `motion_noise` key, the filter preset's).
    pub motion_noise: Option<OdometryNoise>,
    pub topics: BTreeMap<Role, String>,
    pub reorder_window_ns: i64,
    pub frames: crate::replay::Frames,
    pub max_stamp_offset_ns: i64,
    pub frame_clock: ClockChoice,
    /// Whether the file set the angle of view (else a CameraInfo's wins) and
    /// the camera's position or yaw (else `/tf_static`'s wins).
    pub fov_given: bool,
    pub camera_mount_given: bool,
}

impl ConfigFile {
    /// Reads and parses `path` (unknown keys are errors naming the key).
    pub fn read(path: &Path) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path).map_err(|source| InputError::Read { path: path.into(), source })?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self, InputError> {
        serde_json::from_str(text)
            .map_err(|e| InputError::Parse { path: path.into(), message: format!("invalid configuration: {e}") })
    }

    /// Fills in defaults and validates; `path` names the source in errors.
    pub fn resolve(&self, path: &Path) -> Result<Config, InputError> {
        let invalid =
            |field: &str, source: ModelError| InputError::Invalid { path: path.into(), field: field.into(), source };
        let mut p = match &self.classes {
            Some(c) => SensorModelParams::for_classes(c),
            None => SensorModelParams::default(),
        };
        let c = &self.camera;
        if let Some(v) = c.fov_deg {
            p.detection.fov_rad = v.to_radians();
        }
        if let Some(v) = c.max_range_m {
            p.detection.max_range_m = v;
        }
        if let Some(v) = c.yaw_deg {
            p.detection.camera_yaw_rad = v.to_radians();
        }
        if let Some(v) = c.x_m {
            p.detection.camera_x_m = v;
        }
        if let Some(v) = c.y_m {
            p.detection.camera_y_m = v;
        }
        if let Some(v) = self.detection.p_d0 {
            p.detection.p_d0 = v;
        }
        if let Some(v) = self.detection.sigma_d_m {
            p.detection.sigma_d_m = v;
        }
        let o = &self.observation;
        if let Some(v) = o.sigma_bearing_deg {
            p.observation.sigma_bearing_rad = v.to_radians();
        }
        if let Some(rows) = &o.confusion {
            let k = rows.len();
            if rows.iter().any(|r| r.len() != k) {
                return Err(invalid(
                    "observation.confusion",
                    ModelError::ConfusionShape {
                        rows: k,
                        cols: rows.first().map_or(0, Vec::len),
                        classes: p.classes.len(),
                    },
                ));
            }
            p.observation.confusion = ConfusionMatrix(nalgebra::DMatrix::from_fn(k, k, |i, j| rows[i][j]));
        }
        if let Some(s) = &o.score {
            p.observation.score = match s {
                ScoreSection::Uniform => ScoreModel::Uniform,
                ScoreSection::TruncatedNormal { matched, mismatched } => ScoreModel::TruncatedNormal {
                    matched: Normal { mean: matched.mean, sd: matched.sd },
                    mismatched: Normal { mean: mismatched.mean, sd: mismatched.sd },
                },
                ScoreSection::Tabulated { densities } => ScoreModel::Tabulated(
                    tabulated(densities, &p.classes, o.score_range.unwrap_or(p.observation.score_range)).map_err(
                        |(field, message)| InputError::Invalid {
                            path: path.into(),
                            field,
                            source: ModelError::ScoreModel(message),
                        },
                    )?,
                ),
            };
        }
        if let Some(r) = o.score_range {
            p.observation.score_range = r;
        }
        if let Some(v) = self.clutter.rate {
            p.clutter.rate = v;
        }
        let sensor = SensorModel::new(p).map_err(|e| invalid("sensor model", e))?;
        let mut robot = DiffDriveParams::default();
        if let Some(v) = self.robot.wheel_radius_m {
            robot.wheel_radius_m = v;
        }
        if let Some(v) = self.robot.track_width_m {
            robot.track_width_m = v;
        }
        robot.validate().map_err(|e| InputError::Parse { path: path.into(), message: e.to_string() })?;
        let n = &self.motion_noise;
        let d = OdometryNoise::default();
        let motion_noise = (*n != NoiseSection::default()).then_some(OdometryNoise {
            alpha1: n.alpha1.unwrap_or(d.alpha1),
            alpha2: n.alpha2.unwrap_or(d.alpha2),
            alpha3: n.alpha3.unwrap_or(d.alpha3),
            alpha4: n.alpha4.unwrap_or(d.alpha4),
            translation_floor_m: n.translation_floor_m.unwrap_or(d.translation_floor_m),
            rotation_floor_rad: n.rotation_floor_rad.unwrap_or(d.rotation_floor_rad),
        });
        motion_noise
            .as_ref()
            .map_or(Ok(()), |m| m.validate())
            .map_err(|e| InputError::Parse { path: path.into(), message: e.to_string() })?;
        let t = &self.topics;
        let topics = super::ros2::role_topics(&[
            (Role::Imu, &t.imu),
            (Role::Encoders, &t.encoders),
            (Role::Odometry, &t.odometry),
            (Role::GroundTruth, &t.ground_truth),
            (Role::Detections, &t.detections),
            (Role::CameraInfo, &t.camera_info),
            (Role::Image, &t.image),
        ]);
        let window = self.reorder_window_s.unwrap_or(super::reorder::DEFAULT_WINDOW_NS as f64 * 1e-9);
        if !(window.is_finite() && (0.0..=3600.0).contains(&window)) {
            return Err(InputError::Parse {
                path: path.into(),
                message: format!("reorder_window_s = {window}: expected seconds in [0, 3600]"),
            });
        }
        let stamp_bound =
            self.max_stamp_offset_s.unwrap_or(super::recording::DEFAULT_MAX_STAMP_OFFSET_NS as f64 * 1e-9);
        if !(stamp_bound.is_finite() && stamp_bound > 0.0 && stamp_bound <= 1e9) {
            return Err(InputError::Parse {
                path: path.into(),
                message: format!("max_stamp_offset_s = {stamp_bound}: expected seconds > 0"),
            });
        }
        let d = crate::replay::Frames::default();
        let fr = &self.frames;
        let frames = crate::replay::Frames {
            map: fr.map.clone().unwrap_or(d.map),
            odom: fr.odom.clone().unwrap_or(d.odom),
            base: fr.base.clone().unwrap_or(d.base),
        };
        for (field, name) in [("frames.map", &frames.map), ("frames.odom", &frames.odom), ("frames.base", &frames.base)]
        {
            if name.is_empty() || name.starts_with('/') {
                return Err(InputError::Parse {
                    path: path.into(),
                    message: format!(
                        "{field} = {name:?}: expected a frame name without a leading slash (tf2 frame ids have none)"
                    ),
                });
            }
        }
        Ok(Config {
            frames,
            max_stamp_offset_ns: (stamp_bound * 1e9).round() as i64,
            frame_clock: self.frame_clock.unwrap_or_default(),
            fov_given: self.camera.fov_deg.is_some(),
            camera_mount_given: self.camera.x_m.is_some() || self.camera.y_m.is_some() || self.camera.yaw_deg.is_some(),
            sensor,
            robot,
            wheel_joints: (
                self.robot.left_wheel_joint.clone().unwrap_or_else(|| super::recording::topics::LEFT_WHEEL.into()),
                self.robot.right_wheel_joint.clone().unwrap_or_else(|| super::recording::topics::RIGHT_WHEEL.into()),
            ),
            motion_noise,
            topics,
            reorder_window_ns: (window * 1e9).round() as i64,
        })
    }

    /// The file that reproduces a resolved configuration exactly.
    pub fn describe(config: &Config) -> Self {
        let p = config.sensor.params();
        let score = match &p.observation.score {
            ScoreModel::Uniform => Some(ScoreSection::Uniform),
            ScoreModel::TruncatedNormal { matched, mismatched } => Some(ScoreSection::TruncatedNormal {
                matched: NormalSection { mean: matched.mean, sd: matched.sd },
                mismatched: NormalSection { mean: mismatched.mean, sd: mismatched.sd },
            }),
            ScoreModel::Tabulated(t) => Some(ScoreSection::Tabulated {
                densities: t
                    .densities
                    .iter()
                    .enumerate()
                    .map(|(k, v)| TabulatedSection {
                        detected: p.classes[k / t.classes].clone(),
                        truth: p.classes[k % t.classes].clone(),
                        values: v.clone(),
                        effective_samples: None,
                        bandwidth: None,
                        fallback: None,
                    })
                    .collect(),
            }),
            ScoreModel::Custom(_) => None,
        };
        let c = &p.observation.confusion.0;
        let topic = |r: Role| config.topics.get(&r).cloned();
        Self {
            classes: Some(p.classes.clone()),
            robot: RobotSection {
                wheel_radius_m: Some(config.robot.wheel_radius_m),
                track_width_m: Some(config.robot.track_width_m),
                left_wheel_joint: Some(config.wheel_joints.0.clone()),
                right_wheel_joint: Some(config.wheel_joints.1.clone()),
            },
            camera: CameraSection {
                fov_deg: Some(p.detection.fov_rad.to_degrees()),
                max_range_m: Some(p.detection.max_range_m),
                yaw_deg: Some(p.detection.camera_yaw_rad.to_degrees()),
                x_m: Some(p.detection.camera_x_m),
                y_m: Some(p.detection.camera_y_m),
            },
            detection: DetectionSection { p_d0: Some(p.detection.p_d0), sigma_d_m: Some(p.detection.sigma_d_m) },
            observation: ObservationSection {
                sigma_bearing_deg: Some(p.observation.sigma_bearing_rad.to_degrees()),
                confusion: Some((0..c.nrows()).map(|i| c.row(i).iter().copied().collect()).collect()),
                score,
                score_range: Some(p.observation.score_range),
            },
            clutter: ClutterSection { rate: Some(p.clutter.rate) },
            motion_noise: config.motion_noise.map_or_else(NoiseSection::default, |n| NoiseSection {
                alpha1: Some(n.alpha1),
                alpha2: Some(n.alpha2),
                alpha3: Some(n.alpha3),
                alpha4: Some(n.alpha4),
                translation_floor_m: Some(n.translation_floor_m),
                rotation_floor_rad: Some(n.rotation_floor_rad),
            }),
            topics: TopicsSection {
                imu: topic(Role::Imu),
                encoders: topic(Role::Encoders),
                odometry: topic(Role::Odometry),
                ground_truth: topic(Role::GroundTruth),
                detections: topic(Role::Detections),
                camera_info: topic(Role::CameraInfo),
                image: topic(Role::Image),
            },
            frames: FramesSection {
                map: Some(config.frames.map.clone()),
                odom: Some(config.frames.odom.clone()),
                base: Some(config.frames.base.clone()),
            },
            max_stamp_offset_s: Some(config.max_stamp_offset_ns as f64 * 1e-9),
            frame_clock: Some(config.frame_clock),
            reorder_window_s: Some(config.reorder_window_ns as f64 * 1e-9),
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("plain data serialises")
    }
}

/// The model's table from the file's entries: one per (detected, true) pair
/// of `classes`, each exactly once; errors name the entry.
fn tabulated(
    entries: &[TabulatedSection],
    classes: &[String],
    range: [f64; 2],
) -> Result<ScoreTable, (String, String)> {
    let k = classes.len();
    let mut densities: Vec<Option<Vec<f64>>> = vec![None; k * k];
    for (n, e) in entries.iter().enumerate() {
        let field = format!("observation.score.densities[{n}]");
        let index = |name: &str, what: &str| {
            classes
                .iter()
                .position(|c| c == name)
                .ok_or_else(|| (field.clone(), format!("{what} class {name:?} is not one of {classes:?}")))
        };
        let slot = index(&e.detected, "detected")? * k + index(&e.truth, "true")?;
        let pair = format!("(detected {:?}, true {:?})", e.detected, e.truth);
        let nodes = entries[0].values.len();
        if e.values.len() < 2 || e.values.len() != nodes {
            return Err((
                field,
                format!(
                    "{pair}: {} values; expected at least 2, and as many as densities[0] ({nodes})",
                    e.values.len()
                ),
            ));
        }
        if let Some(bad) = e.values.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err((field, format!("{pair}: the value {bad} is not a finite density >= 0")));
        }
        let integral = crate::model::tabulated_integral(&e.values, range);
        if range[1] > range[0] && !((integral - 1.0).abs() <= 0.01) {
            return Err((
                field,
                format!("{pair}: the values integrate to {integral:.4} over the score range {range:?}, expected 1"),
            ));
        }
        if densities[slot].replace(e.values.clone()).is_some() {
            return Err((field, format!("a second density for (detected {:?}, true {:?})", e.detected, e.truth)));
        }
    }
    let densities = densities
        .into_iter()
        .enumerate()
        .map(|(slot, v)| {
            v.ok_or_else(|| {
                (
                    "observation.score.densities".to_string(),
                    format!(
                        "no density for (detected {:?}, true {:?}): one per class pair is needed",
                        classes[slot / k],
                        classes[slot % k]
                    ),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(ScoreTable { classes: k, densities })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Config, String> {
        let p = Path::new("c.json");
        ConfigFile::parse(s, p).and_then(|f| f.resolve(p)).map_err(|e| e.to_string())
    }

    #[test]
    fn empty_config_is_the_papers_model_and_keys_override_it() {
        let c = parse("{}").unwrap();
        assert_eq!(c.sensor.params().detection.p_d0, 0.92);
        assert_eq!(c.reorder_window_ns, 500_000_000);
        let c = parse(r#"{"camera":{"fov_deg":60},"observation":{"sigma_bearing_deg":2},"clutter":{"rate":4},"topics":{"imu":"/imu"},"reorder_window_s":0.25}"#).unwrap();
        assert!((c.sensor.half_fov_rad() - 30f64.to_radians()).abs() < 1e-12);
        assert!((c.sensor.params().observation.sigma_bearing_rad - 2f64.to_radians()).abs() < 1e-12);
        assert_eq!(c.sensor.clutter_rate(), 4.0);
        assert_eq!(c.topics.get(&Role::Imu).map(String::as_str), Some("/imu"));
        assert_eq!(c.reorder_window_ns, 250_000_000);
    }

    #[test]
    fn describe_round_trips() {
        let c = parse(r#"{"classes":["a","b","c"],"robot":{"wheel_radius_m":0.2},"motion_noise":{"alpha1":0.1},"observation":{"score":{"kind":"uniform"}}}"#).unwrap();
        let text = ConfigFile::describe(&c).to_json();
        let again = parse(&text).unwrap();
        assert_eq!(ConfigFile::describe(&again), ConfigFile::describe(&c));
        assert_eq!(again.robot.wheel_radius_m, 0.2);
        assert_eq!(again.sensor.classes(), ["a", "b", "c"]);
    }

    #[test]
    fn errors_name_the_key() {
        assert!(parse(r#"{"camera":{"fov_rad":1.6}}"#).unwrap_err().contains("unknown field `fov_rad`"));
        assert!(parse(r#"{"colour":1}"#).unwrap_err().contains("unknown field `colour`"));
        assert!(parse(r#"{"detection":{"p_d0":1.5}}"#).unwrap_err().contains("p_d0"));
        assert!(parse(r#"{"observation":{"confusion":[[1,0],[0]]}}"#).unwrap_err().contains("observation.confusion"));
        assert!(parse(r#"{"robot":{"track_width_m":-1}}"#).unwrap_err().contains("track_width_m"));
        assert!(parse(r#"{"reorder_window_s":-1}"#).unwrap_err().contains("reorder_window_s"));
        assert!(parse(r#"{"observation":{"score":{"kind":"kde"}}}"#).unwrap_err().contains("kde"));
    }

    #[test]
    fn tabulated_scores_round_trip_and_errors_name_the_entry() {
        let entry = |d: &str, t: &str, v: &str| format!(r#"{{"detected":"{d}","true":"{t}","values":{v}}}"#);
        let config = |entries: &[String]| {
            format!(
                r#"{{"classes":["a","b"],"observation":{{"score_range":[0,1],"score":{{"kind":"tabulated","densities":[{}]}}}}}}"#,
                entries.join(",")
            )
        };
        let all =
            [entry("a", "a", "[0,2]"), entry("a", "b", "[1,1]"), entry("b", "a", "[1,1]"), entry("b", "b", "[2,0]")];
        let c = parse(&config(&all)).unwrap();
        let ScoreModel::Tabulated(t) = &c.sensor.params().observation.score else { panic!("tabulated expected") };
        assert_eq!(t.densities[0], vec![0.0, 2.0]);
        assert_eq!(t.densities[3], vec![2.0, 0.0]);
        let again = parse(&ConfigFile::describe(&c).to_json()).unwrap();
        assert_eq!(ConfigFile::describe(&again), ConfigFile::describe(&c));
        let e = parse(&config(&all[..3])).unwrap_err();
        assert!(e.contains("no density for (detected \"b\", true \"b\")"), "{e}");
        let e = parse(&config(&[all[0].clone(), all[0].clone()])).unwrap_err();
        assert!(e.contains("densities[1]") && e.contains("a second density"), "{e}");
        let e = parse(&config(&[entry("a", "sofa", "[1,1]")])).unwrap_err();
        assert!(e.contains("densities[0]") && e.contains("\"sofa\""), "{e}");
        let mut bad = all.clone();
        bad[1] = entry("a", "b", "[3,3]");
        let e = parse(&config(&bad)).unwrap_err();
        assert!(
            e.contains("densities[1]") && e.contains("(detected \"a\", true \"b\")") && e.contains("integrate to 3"),
            "{e}"
        );
        bad[1] = entry("a", "b", "[1,1,1]");
        let e = parse(&config(&bad)).unwrap_err();
        assert!(e.contains("densities[1]") && e.contains("as many as densities[0] (2)"), "{e}");
    }
}
