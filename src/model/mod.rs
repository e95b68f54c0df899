//! The semantic observation model of the paper (Sec. III), restated in
//! `docs/model.md`:
//!
//! - field of view and signed bearing `beta(x, y)` (model page, footnotes 1-2 corrected);
//! - detection probability `p_d(y | x)`, eq. (2);
//! - single-detection likelihood `p_z(z | y, x)` = confusion x score x bearing Gaussian, eq. (3);
//! - clutter: Poisson rate `lambda` with uniform density `kappa = 1 / (|C| |S| |B|)`, eq. (4).
//!
//! Parameters are plain structs whose `Default`s are the paper's learned
//! values (`params`); [`SensorModel::new`] validates them once and precomputes constants.
//! [`SensorModel::association_terms`] turns a pose, candidate landmarks and a
//! detection set into the factors of eq. (8) (`terms`), which `crate::likelihood` sums.

mod error;
mod params;
mod sample;
mod score;
mod terms;

use std::f64::consts::PI;

pub use error::ModelError;
pub use params::{ClutterParams, ConfusionMatrix, DetectionParams, ObservationParams, SensorModelParams};
pub use sample::{
    DetectorMismatch, ScoreMismatch, sample_detections, sample_detections_mismatched, sample_detections_sourced,
};
use score::ScoreEval;
pub use score::{Normal, ScoreDensity, ScoreModel, ScoreTable, tabulated_integral};
pub use terms::{AssociationTerms, InView, PreparedDetections};

use crate::geometry::{Pose2, cone_cos, wrap_angle};

/// Index of a class in the model's (and the map's) class list.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ClassId(pub usize);

/// One map object `y_i` (the semantic map, `crate::map`, holds them).
#[derive(Clone, Debug, PartialEq)]
pub struct Landmark {
    /// Identifier from the map file (unique within a map).
    pub id: u32,
    /// Index into the map's class list.
    pub class: ClassId,
    /// Position in the map frame, metres.
    pub position: [f64; 2],
    /// Orientation in the map frame, radians (unused by the paper's model).
    pub yaw_rad: f64,
}

/// One detection `z = (c, s, b)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Detected class `c`.
    pub class: ClassId,
    /// Detector score `s`, inside the score range `S`.
    pub score: f64,
    /// Bearing `b` in the sensor frame, radians, counter-clockwise positive,
    /// 0 straight ahead, inside `[-alpha, alpha]`.
    pub bearing_rad: f64,
}

pub(crate) fn validate_class_names(classes: &[String]) -> Result<(), ModelError> {
    if classes.is_empty() {
        return Err(ModelError::NoClasses);
    }
    for (i, c) in classes.iter().enumerate() {
        if classes[..i].contains(c) {
            return Err(ModelError::DuplicateClass(c.clone()));
        }
    }
    Ok(())
}

fn check(name: &'static str, value: f64, ok: bool, expected: &'static str) -> Result<(), ModelError> {
    if ok && value.is_finite() { Ok(()) } else { Err(ModelError::InvalidParameter { name, value, expected }) }
}

/// A validated observation model with its constants precomputed.
#[derive(Clone, Debug)]
pub struct SensorModel {
    params: SensorModelParams,
    score: ScoreEval,
    half_fov: f64,
    /// `cone_cos(half_fov + 1e-6)`: an object farther than that from the
    /// optical axis is outside the field of view beyond any rounding (a
    /// cheap rejection before `observe`'s exact test).
    outside_cos: f64,
    max_range_sq: f64,
    inv_sigma_d_sq: f64,
    inv_two_sigma_b_sq: f64,
    bearing_norm: f64,
    kappa: f64,
}

impl SensorModel {
    /// Validates the parameters: probabilities in [0, 1], positive sigmas and
    /// ranges, a field of view in (0, 2 pi], a square confusion matrix over
    /// the classes with columns summing to 1 (within 1e-6), a valid score model.
    pub fn new(params: SensorModelParams) -> Result<Self, ModelError> {
        validate_class_names(&params.classes)?;
        let k = params.classes.len();
        let d = &params.detection;
        check("detection.p_d0", d.p_d0, (0.0..=1.0).contains(&d.p_d0), "a probability in [0, 1]")?;
        check("detection.sigma_d_m", d.sigma_d_m, d.sigma_d_m > 0.0, "a length > 0 (metres)")?;
        check(
            "detection.fov_rad",
            d.fov_rad,
            d.fov_rad > 0.0 && d.fov_rad <= 2.0 * PI,
            "an angle in (0, 2 pi] (radians)",
        )?;
        check("detection.max_range_m", d.max_range_m, d.max_range_m > 0.0, "a range > 0 (metres)")?;
        check("detection.camera_yaw_rad", d.camera_yaw_rad, true, "a finite angle (radians)")?;
        check("detection.camera_x_m", d.camera_x_m, true, "a finite offset (metres)")?;
        check("detection.camera_y_m", d.camera_y_m, true, "a finite offset (metres)")?;
        let o = &params.observation;
        check(
            "observation.sigma_bearing_rad",
            o.sigma_bearing_rad,
            o.sigma_bearing_rad > 0.0 && o.sigma_bearing_rad < PI,
            "an angle in (0, pi) (radians; 4 deg = 0.0698)",
        )?;
        let [s0, s1] = o.score_range;
        check("observation.score_range[0]", s0, true, "a finite number")?;
        check("observation.score_range[1]", s1, s1 > s0, "a number greater than score_range[0]")?;
        let c = &o.confusion.0;
        if c.nrows() != k || c.ncols() != k {
            return Err(ModelError::ConfusionShape { rows: c.nrows(), cols: c.ncols(), classes: k });
        }
        for t in 0..k {
            for det in 0..k {
                let v = c[(det, t)];
                if !(0.0..=1.0).contains(&v) {
                    return Err(ModelError::ConfusionEntry {
                        detected: params.classes[det].clone(),
                        truth: params.classes[t].clone(),
                        value: v,
                    });
                }
            }
            let sum = c.column(t).sum();
            if (sum - 1.0).abs() > 1e-6 {
                return Err(ModelError::ConfusionColumn { truth: params.classes[t].clone(), sum });
            }
        }
        let score = ScoreEval::new(&o.score, k, o.score_range).map_err(ModelError::ScoreModel)?;
        let rate = params.clutter.rate;
        check("clutter.rate", rate, rate >= 0.0, "a mean count >= 0 per frame")?;
        let half_fov = 0.5 * d.fov_rad;
        let kappa = 1.0 / (k as f64 * (s1 - s0) * d.fov_rad);
        let model = Self {
            half_fov,
            outside_cos: cone_cos(half_fov + 1e-6),
            max_range_sq: d.max_range_m * d.max_range_m,
            inv_sigma_d_sq: 1.0 / (d.sigma_d_m * d.sigma_d_m),
            inv_two_sigma_b_sq: 0.5 / (o.sigma_bearing_rad * o.sigma_bearing_rad),
            bearing_norm: 1.0 / ((2.0 * PI).sqrt() * o.sigma_bearing_rad),
            kappa,
            score,
            params,
        };
        // Tiny sigmas or huge ranges pass the checks above but overflow here.
        let derived = [
            ("detection.sigma_d_m", model.params.detection.sigma_d_m, model.inv_sigma_d_sq),
            ("observation.sigma_bearing_rad", model.params.observation.sigma_bearing_rad, model.inv_two_sigma_b_sq),
            ("detection.max_range_m", model.params.detection.max_range_m, model.max_range_sq),
            ("observation.score_range[1]", s1, model.kappa),
        ];
        for (name, value, constant) in derived {
            check(
                name,
                value,
                constant.is_finite() && constant > 0.0,
                "a value whose derived constants are finite (too small or too large)",
            )?;
        }
        Ok(model)
    }

    pub fn params(&self) -> &SensorModelParams {
        &self.params
    }

    pub fn classes(&self) -> &[String] {
        &self.params.classes
    }

    /// The `ClassId` of a class name, or an error listing the known classes.
    pub fn class_id(&self, name: &str) -> Result<ClassId, ModelError> {
        self.params
            .classes
            .iter()
            .position(|c| c == name)
            .map(ClassId)
            .ok_or_else(|| ModelError::UnknownClass { name: name.to_string(), known: self.params.classes.clone() })
    }

    /// Half angle of view `alpha`, radians.
    pub fn half_fov_rad(&self) -> f64 {
        self.half_fov
    }

    /// The camera's position in the world for the robot at `pose` (the
    /// robot's own position when the camera sits at its centre, exactly).
    #[inline]
    pub fn camera_position(&self, pose: &Pose2) -> [f64; 2] {
        pose.point_at(self.params.detection.camera_offset())
    }

    /// Range and bearing (sensor frame) from the camera of the robot at
    /// `pose` to `point`; `None` when the point is outside the field of view
    /// (beyond `r_max` or `|beta| > alpha`).
    #[inline]
    pub fn observe(&self, pose: &Pose2, point: [f64; 2]) -> Option<(f64, f64)> {
        self.range_bearing(pose, point).filter(|(_, beta)| beta.abs() <= self.half_fov)
    }

    /// As [`Self::observe`] with any bearing: `None` only beyond `r_max`.
    #[inline]
    pub fn range_bearing(&self, pose: &Pose2, point: [f64; 2]) -> Option<(f64, f64)> {
        let [cx, cy] = self.camera_position(pose);
        let dx = point[0] - cx;
        let dy = point[1] - cy;
        let r2 = dx * dx + dy * dy;
        if r2 > self.max_range_sq {
            return None;
        }
        Some((r2.sqrt(), wrap_angle(dy.atan2(dx) - pose.theta - self.params.detection.camera_yaw_rad)))
    }

    /// `p_d(y | x)`, eq. (2): `p_d0 exp(-r^2 / sigma_d^2)` inside the field of view, 0 outside.
    pub fn detection_probability(&self, pose: &Pose2, landmark: &Landmark) -> f64 {
        self.observe(pose, landmark.position).map_or(0.0, |(r, _)| self.pd_at_range_sq(r * r))
    }

    /// `p_d` of eq. (2) at range `r` (m) inside the field of view.
    #[inline]
    pub fn detection_probability_at(&self, r: f64) -> f64 {
        self.pd_at_range_sq(r * r)
    }

    /// The bearing factor of eq. (3) without its normalisation:
    /// `exp(-e^2 / (2 sigma_b^2))` for the wrapped error `e` (rad).
    #[inline]
    pub fn bearing_factor(&self, e: f64) -> f64 {
        (-e * e * self.inv_two_sigma_b_sq).exp()
    }

    #[inline]
    fn pd_at_range_sq(&self, r2: f64) -> f64 {
        self.params.detection.p_d0 * (-r2 * self.inv_sigma_d_sq).exp()
    }

    /// `p_c(c | y.class) * p_s(s | c, y.class)`: the pose-independent part of eq. (3).
    #[inline]
    pub fn class_score_term(&self, det: &Detection, truth: ClassId) -> f64 {
        self.params.observation.confusion.0[(det.class.0, truth.0)] * self.score.density(det.score, det.class, truth)
    }

    /// `p_z(z | y, x)`, eq. (3), for an object in the field of view (0 outside).
    /// The bearing term is a Gaussian in the wrapped difference `b - beta(x, y)`.
    /// Class indices out of range give 0 (use [`Self::prepare`] to reject them).
    pub fn observation_likelihood(&self, pose: &Pose2, landmark: &Landmark, det: &Detection) -> f64 {
        let k = self.params.classes.len();
        if det.class.0 >= k || landmark.class.0 >= k {
            return 0.0;
        }
        match self.observe(pose, landmark.position) {
            None => 0.0,
            Some((_, beta)) => self.class_score_term(det, landmark.class) * self.bearing_term(det.bearing_rad, beta),
        }
    }

    #[inline]
    fn bearing_term(&self, b: f64, beta: f64) -> f64 {
        let e = wrap_angle(b - beta);
        self.bearing_norm * (-e * e * self.inv_two_sigma_b_sq).exp()
    }

    /// Clutter spatial density `kappa(z) = 1 / (|C| |S| |B|)`, eq. (4).
    pub fn clutter_density(&self) -> f64 {
        self.kappa
    }

    /// Clutter rate `lambda` (mean false alarms per frame), eq. (4).
    pub fn clutter_rate(&self) -> f64 {
        self.params.clutter.rate
    }
}

#[cfg(test)]
mod tests;
