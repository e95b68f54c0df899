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
//!
//! Beyond the paper, a landmark may be uncertain ([`LandmarkUncertainty`],
//! `docs/inexact-maps.md`): its position covariance widens the
//! bearing Gaussian of eq. (3) and its existence probability multiplies
//! `p_d` of eq. (2). The sum over associations stays eq. (8); a map whose
//! landmarks are all exact gives the paper's factors bit for bit.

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
use crate::math;

/// Index of a class in the model's (and the map's) class list.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ClassId(pub usize);

/// One map object `y_i` (the semantic map, `crate::map`, holds them).
/// `Default` is an exact landmark of class 0 at the origin (for `..Default::default()`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Landmark {
    /// Identifier from the map file (unique within a map).
    pub id: u32,
    /// Index into the map's class list.
    pub class: ClassId,
    /// Position in the map frame, metres.
    pub position: [f64; 2],
    /// Orientation in the map frame, radians (unused by the paper's model).
    pub yaw_rad: f64,
    /// How far the map is sure of this landmark (beyond the paper; default: exact).
    pub uncertainty: LandmarkUncertainty,
}

/// How far a map is sure of one landmark (beyond the paper). Exact, the
/// default, is the paper's model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkUncertainty {
    /// Covariance of the position, m^2, `[[xx, xy], [xy, yy]]` (symmetric,
    /// positive semi-definite); zero: the position is exact. The bearing
    /// variance of eq. (3) becomes `sigma_b^2 + s^2 / (r^2 + s^2)`, with
    /// `s^2 = u^T C u` the variance across the line of sight (`u` its unit
    /// normal) and `r` the range: `sigma_b^2 + s^2 / r^2` to first order,
    /// bounded by `sigma_b^2 + 1` (`sin^2` of the angle `s` subtends) when
    /// the landmark is near the camera.
    pub covariance_m2: [[f64; 2]; 2],
    /// Probability that the object is there at all, in (0, 1]; it
    /// multiplies `p_d` of eq. (2) (and so its miss probability is `1 -
    /// existence p_d`).
    pub existence: f64,
}

impl LandmarkUncertainty {
    /// The paper's landmark: an exact position that certainly exists.
    pub const EXACT: Self = Self { covariance_m2: [[0.0; 2]; 2], existence: 1.0 };

    /// A position known to `sd_m` (m, per axis, uncorrelated) with an
    /// existence probability.
    pub fn isotropic(sd_m: f64, existence: f64) -> Self {
        let v = sd_m * sd_m;
        Self { covariance_m2: [[v, 0.0], [0.0, v]], existence }
    }

    /// Whether the position is exact (a zero covariance).
    pub fn exact_position(&self) -> bool {
        self.covariance_m2 == [[0.0; 2]; 2]
    }

    /// Why these values are not a valid uncertainty, if they are not.
    pub fn invalid(&self) -> Option<&'static str> {
        let [[xx, xy], [yx, yy]] = self.covariance_m2;
        if ![xx, xy, yx, yy, self.existence].iter().all(|v| v.is_finite()) {
            Some("non-finite covariance_m2 or existence")
        } else if xy != yx || xx < 0.0 || yy < 0.0 || xx * yy - xy * xy < -1e-9 * xx * yy {
            Some("covariance_m2 is not symmetric positive semi-definite")
        } else if !(self.existence > 0.0 && self.existence <= 1.0) {
            Some("existence is not a probability in (0, 1]")
        } else {
            None
        }
    }

    /// The variance of the position across the line of sight `(dx, dy)`
    /// (`r2 = dx^2 + dy^2 > 0`), m^2.
    #[inline]
    pub fn across_sight_m2(&self, dx: f64, dy: f64, r2: f64) -> f64 {
        let [[xx, xy], [_, yy]] = self.covariance_m2;
        (xx * dy * dy - 2.0 * xy * dx * dy + yy * dx * dx) / r2
    }
}

impl Default for LandmarkUncertainty {
    fn default() -> Self {
        Self::EXACT
    }
}

/// The bearing Gaussian of eq. (3) for one landmark seen from one pose:
/// `exp(-e^2 inv_two_var)` times `norm` relative to the exact landmark's
/// normalisation `1 / (sqrt(2 pi) sigma_b)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BearingSpread {
    /// `1 / (2 var)`, var the bearing variance (rad^2).
    pub inv_two_var: f64,
    /// `sigma_b / sqrt(var)`: 1 for an exact position.
    pub norm: f64,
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

    /// The `outside_cos` of `geometry::outside_cone` for the field of view
    /// with a margin of 1e-6 rad: what it rejects, the exact test would too.
    pub fn outside_cos(&self) -> f64 {
        self.outside_cos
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
        Some((r2.sqrt(), camera_bearing(self.camera_axis(pose), dx, dy)))
    }

    /// The camera's optical axis in the world for the robot at `pose`, as
    /// the unit vector `(cos, sin)` of its heading.
    #[inline]
    pub fn camera_axis(&self, pose: &Pose2) -> (f64, f64) {
        let (sin, cos) = math::sin_cos(wrap_angle(pose.theta + self.params.detection.camera_yaw_rad));
        (cos, sin)
    }

    /// `p_d(y | x)`, eq. (2): `p_d0 exp(-r^2 / sigma_d^2)` inside the field
    /// of view, 0 outside, times the landmark's existence probability.
    pub fn detection_probability(&self, pose: &Pose2, landmark: &Landmark) -> f64 {
        self.observe(pose, landmark.position)
            .map_or(0.0, |(r, _)| self.pd_at_range_sq(r * r) * landmark.uncertainty.existence)
    }

    /// The bearing Gaussian of a landmark whose offset from the camera is
    /// `(dx, dy)` (`r2 = dx^2 + dy^2`): its position covariance widens
    /// eq. (3) ([`LandmarkUncertainty::covariance_m2`]); an exact position
    /// (or a landmark at the camera) gives eq. (3) itself.
    #[inline]
    pub fn bearing_spread(&self, landmark: &Landmark, dx: f64, dy: f64, r2: f64) -> BearingSpread {
        let u = &landmark.uncertainty;
        if u.exact_position() || r2 <= 0.0 {
            return BearingSpread { inv_two_var: self.inv_two_sigma_b_sq, norm: 1.0 };
        }
        let s2 = u.across_sight_m2(dx, dy, r2);
        let sb2 = self.params.observation.sigma_bearing_rad.powi(2);
        let var = sb2 + s2 / (r2 + s2);
        BearingSpread { inv_two_var: 0.5 / var, norm: (sb2 / var).sqrt() }
    }

    /// The bearing standard deviation (rad) of a detection of `landmark`
    /// seen from `pose` ([`Self::bearing_spread`]): `sigma_b` for an exact position.
    pub fn bearing_sd_rad(&self, pose: &Pose2, landmark: &Landmark) -> f64 {
        let sb = self.params.observation.sigma_bearing_rad;
        if landmark.uncertainty.exact_position() {
            return sb;
        }
        let [cx, cy] = self.camera_position(pose);
        let (dx, dy) = (landmark.position[0] - cx, landmark.position[1] - cy);
        sb / self.bearing_spread(landmark, dx, dy, dx * dx + dy * dy).norm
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
        math::exp(-e * e * self.inv_two_sigma_b_sq)
    }

    /// A bearing error beyond which [`Self::bearing_factor`] is surely
    /// below `floor` (`0 < floor <= 0.5`): `e^2 / (2 sigma_b^2)` then
    /// exceeds `-ln floor` by 0.1 % (at least 7e-4), far beyond
    /// `math::exp`'s 2 ulp. For skipping the factor where a caller drops
    /// values below `floor` anyway.
    pub fn bearing_error_beyond(&self, floor: f64) -> f64 {
        (-floor.ln() * 1.001 / self.inv_two_sigma_b_sq).sqrt()
    }

    #[inline]
    fn pd_at_range_sq(&self, r2: f64) -> f64 {
        self.params.detection.p_d0 * math::exp(-r2 * self.inv_sigma_d_sq)
    }

    /// `p_c(c | y.class) * p_s(s | c, y.class)`: the pose-independent part of eq. (3).
    #[inline]
    pub fn class_score_term(&self, det: &Detection, truth: ClassId) -> f64 {
        self.params.observation.confusion.0[(det.class.0, truth.0)] * self.score.density(det.score, det.class, truth)
    }

    /// `p_z(z | y, x)`, eq. (3), for an object in the field of view (0 outside).
    /// The bearing term is a Gaussian in the wrapped difference `b - beta(x, y)`,
    /// widened by the landmark's position covariance ([`Self::bearing_spread`]).
    /// Class indices out of range give 0 (use [`Self::prepare`] to reject them).
    pub fn observation_likelihood(&self, pose: &Pose2, landmark: &Landmark, det: &Detection) -> f64 {
        let k = self.params.classes.len();
        if det.class.0 >= k || landmark.class.0 >= k {
            return 0.0;
        }
        match self.observe(pose, landmark.position) {
            None => 0.0,
            Some((_, beta)) => {
                let [cx, cy] = self.camera_position(pose);
                let (dx, dy) = (landmark.position[0] - cx, landmark.position[1] - cy);
                let spread = self.bearing_spread(landmark, dx, dy, dx * dx + dy * dy);
                let e = wrap_angle(det.bearing_rad - beta);
                self.class_score_term(det, landmark.class)
                    * (self.bearing_norm * spread.norm * math::exp(-e * e * spread.inv_two_var))
            }
        }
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

/// The bearing (rad, in `[-pi, pi]`, counter-clockwise positive) of the
/// offset `(dx, dy)` from a camera whose optical axis is `axis = (cos, sin)`:
/// `beta(x, y)` of eq. (3), as the angle of the offset in the camera's
/// frame (no wrapping needed).
#[inline]
pub fn camera_bearing(axis: (f64, f64), dx: f64, dy: f64) -> f64 {
    let (cos, sin) = axis;
    math::atan2(cos * dy - sin * dx, cos * dx + sin * dy)
}

#[cfg(test)]
mod tests;
