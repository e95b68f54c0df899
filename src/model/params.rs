//! The observation model's parameters with the paper's learned values as
//! their `Default`s (Sec. V-A): detection probability and field of view,
//! eq. (2); confusion matrix, score model and bearing noise of the
//! single-detection likelihood, eq. (3); clutter rate, eq. (4).
//! [`SensorModel::new`](super::SensorModel::new) validates them.

use nalgebra::DMatrix;

use super::ScoreModel;

/// Detection probability and field of view, eq. (2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionParams {
    /// Peak detection probability `p_d0` (paper Sec. V-A, learned: 0.92).
    pub p_d0: f64,
    /// Length scale `sigma_d` of eq. (2), metres (paper, learned: 4.53 m).
    pub sigma_d_m: f64,
    /// Full horizontal angle of view, radians (paper: 94 deg); `alpha` is half of it.
    pub fov_rad: f64,
    /// Detection range `r_max`, metres (paper: 10 m).
    pub max_range_m: f64,
    /// Yaw of the camera in the robot frame, radians (0: camera looks forward).
    pub camera_yaw_rad: f64,
    /// Position of the camera in the robot frame (`x` forward, `y` left),
    /// metres; bearings and ranges are measured from it (beyond the paper,
    /// whose camera sits at the robot's centre). Default 0, 0.
    pub camera_x_m: f64,
    pub camera_y_m: f64,
}

impl DetectionParams {
    /// `[camera_x_m, camera_y_m]`.
    pub fn camera_offset(&self) -> [f64; 2] {
        [self.camera_x_m, self.camera_y_m]
    }
}

impl Default for DetectionParams {
    fn default() -> Self {
        Self {
            p_d0: 0.92,
            sigma_d_m: 4.53,
            fov_rad: 94f64.to_radians(),
            max_range_m: 10.0,
            camera_yaw_rad: 0.0,
            camera_x_m: 0.0,
            camera_y_m: 0.0,
        }
    }
}

/// The detector's confusion matrix `p_c(c | y.class)`: rows are the detected
/// class, columns the true class; every column sums to 1.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfusionMatrix(pub DMatrix<f64>);

impl ConfusionMatrix {
    /// The paper's learned door/chair matrix (Sec. V-A).
    pub fn paper() -> Self {
        Self(DMatrix::from_row_slice(2, 2, &[0.94, 0.08, 0.06, 0.92]))
    }

    /// A detector that never confuses classes.
    pub fn identity(classes: usize) -> Self {
        Self(DMatrix::identity(classes, classes))
    }
}

/// Parameters of the single-detection likelihood, eq. (3).
#[derive(Clone, Debug)]
pub struct ObservationParams {
    /// Bearing noise `sigma_b`, radians (paper, learned: 4 deg).
    pub sigma_bearing_rad: f64,
    /// `p_c(c | y.class)` (paper's learned 2x2 matrix by default).
    pub confusion: ConfusionMatrix,
    /// `p_s(s | c, y.class)`.
    pub score: ScoreModel,
    /// Score range `S = [s_min, s_max]` (default `[-0.5, 1.5]`, the span of the paper's Fig. 7).
    pub score_range: [f64; 2],
}

impl Default for ObservationParams {
    fn default() -> Self {
        Self {
            sigma_bearing_rad: 4f64.to_radians(),
            confusion: ConfusionMatrix::paper(),
            score: ScoreModel::default(),
            score_range: [-0.5, 1.5],
        }
    }
}

/// False alarms, eq. (4): Poisson with mean `rate` per frame, uniform density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClutterParams {
    /// Mean number `lambda` of false alarms per frame (paper's Fig. 4 simulation: 2).
    pub rate: f64,
}

impl Default for ClutterParams {
    fn default() -> Self {
        Self { rate: 2.0 }
    }
}

/// Everything the observation model needs. `Default` is the paper's
/// experiment: classes door and chair with the learned constants.
#[derive(Clone, Debug)]
pub struct SensorModelParams {
    /// Class names; a `ClassId` indexes this list.
    pub classes: Vec<String>,
    pub detection: DetectionParams,
    pub observation: ObservationParams,
    pub clutter: ClutterParams,
}

impl Default for SensorModelParams {
    fn default() -> Self {
        Self {
            classes: vec!["door".into(), "chair".into()],
            detection: DetectionParams::default(),
            observation: ObservationParams::default(),
            clutter: ClutterParams::default(),
        }
    }
}

impl SensorModelParams {
    /// The defaults for another class list: the paper's confusion matrix is
    /// for (door, chair) in that order; any other list gets a detector that
    /// never confuses classes (set `observation.confusion` to do better).
    pub fn for_classes(classes: &[String]) -> Self {
        let mut p = Self { classes: classes.to_vec(), ..Self::default() };
        if classes != ["door", "chair"] {
            p.observation.confusion = ConfusionMatrix::identity(classes.len());
        }
        p
    }
}
