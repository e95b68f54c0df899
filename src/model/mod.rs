//! The semantic observation model of the paper (Sec. III), restated in
//! `docs/model.md`:
//!
//! - field of view and signed bearing `beta(x, y)` (model page, footnotes 1-2 corrected);
//! - detection probability `p_d(y | x)`, eq. (2);
//! - single-detection likelihood `p_z(z | y, x)` = confusion x score x bearing Gaussian, eq. (3);
//! - clutter: Poisson rate `lambda` with uniform density `kappa = 1 / (|C| |S| |B|)`, eq. (4).
//!
//! Parameters are plain structs whose `Default`s are the paper's learned
//! values; [`SensorModel::new`] validates them once and precomputes constants.
//! [`SensorModel::association_terms`] turns a pose, candidate landmarks and a
//! detection set into the factors of eq. (8), which `crate::likelihood` sums.

mod error;
mod sample;
mod score;

use std::f64::consts::PI;

use nalgebra::DMatrix;

pub use error::ModelError;
pub use sample::{
    DetectorMismatch, ScoreMismatch, sample_detections, sample_detections_mismatched, sample_detections_sourced,
};
use score::ScoreEval;
pub use score::{Normal, ScoreDensity, ScoreModel, ScoreTable, tabulated_integral};

use crate::geometry::{Pose2, cone_cos, outside_cone, wrap_angle};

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

    /// Checks a detection set at the boundary (known class, finite score in
    /// `S`, finite bearing in `[-alpha, alpha]`) and precomputes its
    /// pose-independent terms.
    pub fn prepare(&self, detections: &[Detection]) -> Result<PreparedDetections, ModelError> {
        let k = self.params.classes.len();
        let [s0, s1] = self.params.observation.score_range;
        let mut class_score = Vec::with_capacity(detections.len() * k);
        for (index, d) in detections.iter().enumerate() {
            if d.class.0 >= k {
                return Err(ModelError::ClassIndex { index: d.class.0, classes: k });
            }
            if !(d.score.is_finite() && (s0..=s1).contains(&d.score)) {
                return Err(ModelError::InvalidDetection {
                    index,
                    field: "score",
                    value: d.score,
                    reason: format!("is outside the score range [{s0}, {s1}]"),
                });
            }
            if !(d.bearing_rad.is_finite() && d.bearing_rad.abs() <= self.half_fov) {
                return Err(ModelError::InvalidDetection {
                    index,
                    field: "bearing_rad",
                    value: d.bearing_rad,
                    reason: format!(
                        "is outside the field of view [-{a}, {a}] rad (bearings are radians)",
                        a = self.half_fov
                    ),
                });
            }
            class_score.extend((0..k).map(|t| self.class_score_term(d, ClassId(t)) * self.bearing_norm));
        }
        Ok(PreparedDetections {
            detections: detections.to_vec(),
            class_score,
            classes: k,
            clutter_intensity: self.params.clutter.rate * self.kappa,
        })
    }

    /// The factors of eq. (8) for one pose: the detectable objects among
    /// `landmarks` (those with `p_d > 0`), their miss probabilities, the clutter
    /// intensities `lambda kappa(z_j)` and the match weights `p_d(y_i|x) p_z(z_j|y_i,x)`.
    /// Reuses `out`'s buffers. Rejects a non-finite pose and landmarks whose
    /// class is not one of the model's.
    pub fn association_terms(
        &self,
        pose: &Pose2,
        landmarks: &[Landmark],
        frame: &PreparedDetections,
        out: &mut AssociationTerms,
    ) -> Result<(), ModelError> {
        self.terms_from(pose, landmarks.iter().enumerate(), frame, out)
    }

    /// As [`Self::association_terms`], considering only `landmarks[k]` for
    /// `k` in `candidates` (e.g. from a spatial index).
    pub fn association_terms_among(
        &self,
        pose: &Pose2,
        landmarks: &[Landmark],
        candidates: &[u32],
        frame: &PreparedDetections,
        out: &mut AssociationTerms,
    ) -> Result<(), ModelError> {
        self.terms_from(pose, candidates.iter().map(|&k| (k as usize, &landmarks[k as usize])), frame, out)
    }

    #[inline]
    fn terms_from<'a>(
        &self,
        pose: &Pose2,
        landmarks: impl Iterator<Item = (usize, &'a Landmark)>,
        frame: &PreparedDetections,
        out: &mut AssociationTerms,
    ) -> Result<(), ModelError> {
        self.start_terms(frame, out);
        self.for_each_in_view(pose, landmarks, |v| self.push_object(&v, frame, out))
    }

    /// The detectable objects (`p_d > 0`, in the field of view) among
    /// `landmarks[k]` for `k` in `candidates`, with their `p_d` and bearing:
    /// the part of eq. (8)'s factors that does not depend on the detections
    /// (for scoring several detection sets at one pose). Rejects a
    /// non-finite pose and landmarks whose class is not one of the model's.
    pub fn in_view_among(
        &self,
        pose: &Pose2,
        landmarks: &[Landmark],
        candidates: &[u32],
        out: &mut Vec<InView>,
    ) -> Result<(), ModelError> {
        out.clear();
        self.for_each_in_view(pose, candidates.iter().map(|&k| (k as usize, &landmarks[k as usize])), |v| {
            out.push(v);
            Ok(())
        })
    }

    #[inline]
    fn for_each_in_view<'a>(
        &self,
        pose: &Pose2,
        landmarks: impl Iterator<Item = (usize, &'a Landmark)>,
        mut f: impl FnMut(InView) -> Result<(), ModelError>,
    ) -> Result<(), ModelError> {
        if !pose.is_finite() {
            return Err(ModelError::InvalidPose { x: pose.x, y: pose.y, theta: pose.theta });
        }
        let classes = self.params.classes.len();
        let (sin, cos) = wrap_angle(pose.theta + self.params.detection.camera_yaw_rad).sin_cos();
        let [cx, cy] = self.camera_position(pose);
        for (index, l) in landmarks {
            if l.class.0 >= classes {
                return Err(ModelError::ClassIndex { index: l.class.0, classes });
            }
            // Objects out of range or clearly outside the view are skipped
            // without `observe`'s atan2 (most of a grid block is).
            let (dx, dy) = (l.position[0] - cx, l.position[1] - cy);
            let r2 = dx * dx + dy * dy;
            if r2 > self.max_range_sq || outside_cone((cos, sin), self.outside_cos, dx, dy, r2) {
                continue;
            }
            let Some((r, beta)) = self.observe(pose, l.position) else { continue };
            let pd = self.pd_at_range_sq(r * r);
            if pd > 0.0 {
                f(InView { index, class: l.class, pd, beta })?;
            }
        }
        Ok(())
    }

    /// The factors of eq. (8) for the objects `in_view` of a pose (from
    /// [`Self::in_view_among`]) and one detection set.
    pub fn terms_in_view(
        &self,
        in_view: &[InView],
        frame: &PreparedDetections,
        out: &mut AssociationTerms,
    ) -> Result<(), ModelError> {
        self.start_terms(frame, out);
        in_view.iter().try_for_each(|v| self.push_object(v, frame, out))
    }

    fn start_terms(&self, frame: &PreparedDetections, out: &mut AssociationTerms) {
        out.clear();
        out.lambda = self.params.clutter.rate;
        out.clutter.resize(frame.len(), frame.clutter_intensity);
    }

    /// One object's row of eq. (8)'s factors.
    #[inline]
    fn push_object(
        &self,
        v: &InView,
        frame: &PreparedDetections,
        out: &mut AssociationTerms,
    ) -> Result<(), ModelError> {
        if v.class.0 >= frame.classes {
            return Err(ModelError::ClassIndex { index: v.class.0, classes: frame.classes });
        }
        out.objects.push(v.index);
        out.detection_prob.push(v.pd);
        out.miss.push(1.0 - v.pd);
        for (j, d) in frame.detections.iter().enumerate() {
            let e = wrap_angle(d.bearing_rad - v.beta);
            let cs = frame.class_score[j * frame.classes + v.class.0];
            out.weight.push(v.pd * cs * (-e * e * self.inv_two_sigma_b_sq).exp());
        }
        Ok(())
    }
}

/// A detectable object seen from a pose: what eq. (8)'s factors need of it
/// whatever the detections.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InView {
    /// Index into the landmark slice.
    pub index: usize,
    /// The object's class (the map's).
    pub class: ClassId,
    /// `p_d(y | x)`, eq. (2), positive.
    pub pd: f64,
    /// Bearing in the sensor frame (rad).
    pub beta: f64,
}

/// A detection set checked by [`SensorModel::prepare`], with its
/// pose-independent factors of eq. (3) precomputed.
#[derive(Clone, Debug)]
pub struct PreparedDetections {
    detections: Vec<Detection>,
    /// `p_c * p_s / (sqrt(2 pi) sigma_b)` for detection j and true class t at `j * classes + t`.
    class_score: Vec<f64>,
    classes: usize,
    clutter_intensity: f64,
}

impl PreparedDetections {
    pub fn detections(&self) -> &[Detection] {
        &self.detections
    }

    pub fn len(&self) -> usize {
        self.detections.len()
    }

    pub fn is_empty(&self) -> bool {
        self.detections.is_empty()
    }

    /// `p_c(c_j | t) p_s(s_j | c_j, t) / (sqrt(2 pi) sigma_b)`: eq. (3) for
    /// detection `j` and an object of class `t` at exactly its bearing.
    #[inline]
    pub fn class_score(&self, j: usize, t: ClassId) -> f64 {
        self.class_score[j * self.classes + t.0]
    }

    /// `lambda kappa(z)`, eq. (4): the clutter intensity of every detection.
    pub fn clutter_intensity(&self) -> f64 {
        self.clutter_intensity
    }
}

/// The factors of eq. (8) for one pose and one detection set:
/// `n` detectable objects, `m` detections.
///
/// `L = e^{-lambda} sum over partial matchings pi of
///      prod_{(i,j) in pi} weight(i,j) * prod_{i unmatched} miss(i) * prod_{j unmatched} clutter(j)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AssociationTerms {
    /// Indices (into the landmark slice) of the detectable objects `Y_d(x)`.
    pub objects: Vec<usize>,
    /// `p_d(y_i | x)` per detectable object.
    pub detection_prob: Vec<f64>,
    /// `1 - p_d(y_i | x)` per detectable object.
    pub miss: Vec<f64>,
    /// `lambda kappa(z_j)` per detection.
    pub clutter: Vec<f64>,
    /// `p_d(y_i | x) p_z(z_j | y_i, x)`, row-major `n x m`.
    pub weight: Vec<f64>,
    /// Clutter rate `lambda` (the `e^{-lambda}` factor).
    pub lambda: f64,
}

impl AssociationTerms {
    /// Number of detectable objects `n`.
    pub fn n(&self) -> usize {
        self.miss.len()
    }

    /// Number of detections `m`.
    pub fn m(&self) -> usize {
        self.clutter.len()
    }

    /// Match weight of object `i` and detection `j`.
    #[inline]
    pub fn w(&self, i: usize, j: usize) -> f64 {
        self.weight[i * self.m() + j]
    }

    fn clear(&mut self) {
        self.objects.clear();
        self.detection_prob.clear();
        self.miss.clear();
        self.clutter.clear();
        self.weight.clear();
    }

    /// Builds terms directly from numbers (tests, benchmarks, other models):
    /// `detection_prob` per object, `clutter` per detection, `p_z` row-major `n x m`.
    pub fn from_parts(detection_prob: &[f64], clutter: &[f64], pz: &[f64], lambda: f64) -> Self {
        let (n, m) = (detection_prob.len(), clutter.len());
        assert_eq!(pz.len(), n * m, "pz must be n x m");
        Self {
            objects: (0..n).collect(),
            detection_prob: detection_prob.to_vec(),
            miss: detection_prob.iter().map(|p| 1.0 - p).collect(),
            clutter: clutter.to_vec(),
            weight: (0..n * m).map(|k| detection_prob[k / m.max(1)] * pz[k]).collect(),
            lambda,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> SensorModel {
        SensorModel::new(SensorModelParams::default()).unwrap()
    }

    fn landmark(class: usize, x: f64, y: f64) -> Landmark {
        Landmark { id: 0, class: ClassId(class), position: [x, y], yaw_rad: 0.0 }
    }

    #[test]
    fn defaults_are_the_papers_values() {
        let p = SensorModelParams::default();
        assert_eq!(p.detection.p_d0, 0.92);
        assert_eq!(p.detection.sigma_d_m, 4.53);
        assert!((p.detection.fov_rad.to_degrees() - 94.0).abs() < 1e-12);
        assert_eq!(p.detection.max_range_m, 10.0);
        assert!((p.observation.sigma_bearing_rad.to_degrees() - 4.0).abs() < 1e-12);
        assert_eq!(p.observation.confusion.0[(0, 1)], 0.08);
        assert_eq!(p.observation.confusion.0[(1, 0)], 0.06);
        let m = model();
        // kappa = 1 / (|C| |S| |B|) with |B| = 94 deg in radians.
        assert!((m.clutter_density() - 1.0 / (2.0 * 2.0 * 94f64.to_radians())).abs() < 1e-15);
    }

    #[test]
    fn detection_probability_follows_eq2_inside_the_fov_only() {
        let m = model();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let pd = m.detection_probability(&pose, &landmark(0, 3.0, 0.0));
        assert!((pd - 0.92 * (-9.0f64 / (4.53 * 4.53)).exp()).abs() < 1e-15);
        // Just inside / outside the half angle of 47 deg.
        let at = |deg: f64, r: f64| landmark(0, r * deg.to_radians().cos(), r * deg.to_radians().sin());
        assert!(m.detection_probability(&pose, &at(46.9, 5.0)) > 0.0);
        assert_eq!(m.detection_probability(&pose, &at(47.1, 5.0)), 0.0);
        assert_eq!(m.detection_probability(&pose, &at(-47.1, 5.0)), 0.0);
        assert!(m.detection_probability(&pose, &at(0.0, 9.99)) > 0.0);
        assert_eq!(m.detection_probability(&pose, &at(0.0, 10.01)), 0.0);
        assert_eq!(m.detection_probability(&pose, &at(180.0, 2.0)), 0.0);
    }

    #[test]
    fn observation_likelihood_is_the_product_of_eq3() {
        let m = model();
        let pose = Pose2::new(1.0, 2.0, 3.0);
        let l = landmark(1, 1.0 + 4.0 * 3.1f64.cos(), 2.0 + 4.0 * 3.1f64.sin());
        let beta = wrap_angle(3.1 - 3.0);
        let det = Detection { class: ClassId(0), score: 0.4, bearing_rad: 0.05 };
        let sb = 4f64.to_radians();
        let gauss = (-(0.05 - beta).powi(2) / (2.0 * sb * sb)).exp() / ((2.0 * PI).sqrt() * sb);
        let trunc = {
            let cdf = |s: f64| 0.5 * libm::erfc(-(s - 0.2) / (0.3 * std::f64::consts::SQRT_2));
            (-(0.4f64 - 0.2).powi(2) / (2.0 * 0.09)).exp() / (0.3 * (2.0 * PI).sqrt() * (cdf(1.5) - cdf(-0.5)))
        };
        let expected = 0.08 * trunc * gauss;
        let got = m.observation_likelihood(&pose, &l, &det);
        assert!((got - expected).abs() < 1e-12 * expected, "{got} vs {expected}");
    }

    #[test]
    fn bearing_difference_wraps() {
        // An object almost behind-left and a detection near -alpha never
        // compare across the 2 pi seam: with a 360 deg camera both are valid.
        let mut p = SensorModelParams::default();
        p.detection.fov_rad = 2.0 * PI;
        let m = SensorModel::new(p).unwrap();
        let pose = Pose2::default();
        let l = landmark(0, -3.0, 0.01); // beta just below +pi
        let det = Detection { class: ClassId(0), score: 0.6, bearing_rad: -PI + 0.01 };
        let near = m.observation_likelihood(&pose, &l, &det);
        let det2 = Detection { bearing_rad: PI - 0.01, ..det };
        let same = m.observation_likelihood(&pose, &l, &det2);
        assert!(near > 0.5 * same, "wrapped difference must be small: {near} vs {same}");
    }

    #[test]
    fn rejects_nonsense_parameters() {
        let bad = |f: &dyn Fn(&mut SensorModelParams)| {
            let mut p = SensorModelParams::default();
            f(&mut p);
            SensorModel::new(p).unwrap_err().to_string()
        };
        assert!(bad(&|p| p.detection.p_d0 = 1.2).contains("p_d0"));
        assert!(bad(&|p| p.detection.p_d0 = f64::NAN).contains("p_d0"));
        assert!(bad(&|p| p.detection.sigma_d_m = -1.0).contains("sigma_d_m"));
        assert!(bad(&|p| p.observation.sigma_bearing_rad = -0.1).contains("sigma_bearing"));
        assert!(bad(&|p| p.observation.sigma_bearing_rad = 4.0).contains("sigma_bearing"));
        assert!(bad(&|p| p.detection.fov_rad = 94.0).contains("fov_rad"));
        assert!(bad(&|p| p.clutter.rate = -1.0).contains("clutter.rate"));
        assert!(bad(&|p| p.clutter.rate = f64::INFINITY).contains("clutter.rate"));
        assert!(bad(&|p| p.observation.score_range = [1.0, 0.0]).contains("score_range"));
        let col =
            bad(&|p| p.observation.confusion = ConfusionMatrix(DMatrix::from_row_slice(2, 2, &[0.9, 0.1, 0.2, 0.9])));
        assert!(col.contains("\"door\" sums to 1.1"), "{col}");
        assert!(bad(&|p| p.observation.confusion = ConfusionMatrix::identity(3)).contains("3x3"));
        assert!(bad(&|p| p.classes = vec![]).contains("empty"));
        assert!(bad(&|p| p.classes = vec!["a".into(), "a".into()]).contains("twice"));
        let m = model();
        assert!(m.class_id("sofa").unwrap_err().to_string().contains("unknown class \"sofa\""));
        assert_eq!(m.class_id("chair").unwrap(), ClassId(1));
    }

    #[test]
    fn rejects_bad_detections_at_the_boundary() {
        let m = model();
        let ok = Detection { class: ClassId(0), score: 0.5, bearing_rad: 0.1 };
        assert!(m.prepare(&[ok]).is_ok());
        let err = |d: Detection| m.prepare(&[ok, d]).unwrap_err().to_string();
        assert!(err(Detection { score: f64::NAN, ..ok }).contains("detection #1: `score`"));
        assert!(err(Detection { score: 2.0, ..ok }).contains("score range"));
        assert!(err(Detection { bearing_rad: 30.0, ..ok }).contains("radians"));
        assert!(err(Detection { bearing_rad: f64::INFINITY, ..ok }).contains("bearing_rad"));
        assert!(err(Detection { class: ClassId(5), ..ok }).contains("class index 5"));
    }

    #[test]
    fn association_terms_match_the_single_object_functions() {
        let m = model();
        let pose = Pose2::new(0.5, -0.5, 0.3);
        let landmarks =
            vec![landmark(0, 4.0, 1.0), landmark(1, 3.0, 3.0), landmark(0, -4.0, 0.0), landmark(1, 6.0, 0.0)];
        let dets = [
            Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.1 },
            Detection { class: ClassId(1), score: 0.3, bearing_rad: -0.4 },
        ];
        let frame = m.prepare(&dets).unwrap();
        let mut t = AssociationTerms::default();
        m.association_terms(&pose, &landmarks, &frame, &mut t).unwrap();
        assert_eq!(t.objects, vec![0, 1, 3]); // landmark 2 is behind
        for (i, &o) in t.objects.iter().enumerate() {
            let pd = m.detection_probability(&pose, &landmarks[o]);
            assert!((t.miss[i] - (1.0 - pd)).abs() < 1e-15);
            for (j, d) in dets.iter().enumerate() {
                let expected = pd * m.observation_likelihood(&pose, &landmarks[o], d);
                assert!((t.w(i, j) - expected).abs() <= 1e-14 * expected);
            }
        }
        assert!(t.clutter.iter().all(|&c| (c - 2.0 * m.clutter_density()).abs() < 1e-15));
    }

    #[test]
    fn the_quick_view_rejection_keeps_exactly_the_objects_observe_sees() {
        // Narrow, wide, about 180 deg and full views, with a camera yaw; points
        // on a ring, many of them within rounding of the field-of-view edge.
        for (fov, yaw) in [
            (0.05, 0.0),
            (1.2, 0.4),
            (PI - 1e-7, -1.0),
            (PI, 0.0),
            (2.0 * PI - 3e-6, 5.0),
            (2.0 * PI - 1e-7, 0.3),
            (2.0 * PI, 0.0),
        ] {
            let mut params = SensorModelParams::default();
            params.detection.fov_rad = fov;
            params.detection.camera_yaw_rad = yaw;
            let m = SensorModel::new(params).unwrap();
            let pose = Pose2::new(1.0, -2.0, 2.5);
            let mut landmarks = Vec::new();
            for k in 0..720 {
                let a = pose.theta + yaw + (k as f64 / 360.0 - 1.0) * PI;
                landmarks.push(landmark(k % 2, pose.x + 3.0 * a.cos(), pose.y + 3.0 * a.sin()));
                for edge in [-0.5 * fov, 0.5 * fov] {
                    let e = pose.theta + yaw + edge + (k as f64 - 360.0) * 1e-9;
                    landmarks.push(landmark(0, pose.x + 4.0 * e.cos(), pose.y + 4.0 * e.sin()));
                }
            }
            let frame = m.prepare(&[Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.0 }]).unwrap();
            let mut t = AssociationTerms::default();
            m.association_terms(&pose, &landmarks, &frame, &mut t).unwrap();
            let seen: Vec<usize> =
                (0..landmarks.len()).filter(|&k| m.observe(&pose, landmarks[k].position).is_some()).collect();
            assert_eq!(t.objects, seen, "fov {fov}");
            assert!(!seen.is_empty());
        }
    }

    #[test]
    fn terms_from_the_objects_in_view_are_the_association_terms() {
        let m = model();
        let landmarks: Vec<Landmark> =
            (0..60).map(|k| landmark(k % 2, ((k * 7) % 23) as f64 - 8.0, ((k * 11) % 19) as f64 - 6.0)).collect();
        let all: Vec<u32> = (0..60).collect();
        let dets = [
            Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.1 },
            Detection { class: ClassId(1), score: 0.3, bearing_rad: -0.4 },
            Detection { class: ClassId(0), score: 0.9, bearing_rad: 0.5 },
        ];
        let frame = m.prepare(&dets).unwrap();
        let (mut a, mut b, mut in_view) = (AssociationTerms::default(), AssociationTerms::default(), Vec::new());
        for k in 0..50 {
            let pose = Pose2::new((k as f64 * 0.61).sin() * 6.0, (k as f64 * 0.37).cos() * 5.0, k as f64 * 0.7 - 10.0);
            m.association_terms_among(&pose, &landmarks, &all, &frame, &mut a).unwrap();
            m.in_view_among(&pose, &landmarks, &all, &mut in_view).unwrap();
            m.terms_in_view(&in_view, &frame, &mut b).unwrap();
            assert_eq!(a, b, "pose {pose:?}");
        }
        // The same errors: a non-finite pose, a class the model does not have.
        let nan = Pose2::new(f64::NAN, 0.0, 0.0);
        let bad = vec![landmark(5, 1.0, 0.0)];
        let classes = m.classes().len();
        assert!(
            matches!(m.in_view_among(&Pose2::default(), &bad, &[0], &mut in_view), Err(ModelError::ClassIndex { index: 5, classes: c }) if c == classes)
        );
        assert!(matches!(
            m.association_terms_among(&Pose2::default(), &bad, &[0], &frame, &mut a),
            Err(ModelError::ClassIndex { index: 5, .. })
        ));
        for r in [
            m.association_terms_among(&nan, &landmarks, &all, &frame, &mut a),
            m.in_view_among(&nan, &landmarks, &all, &mut in_view),
        ] {
            assert!(matches!(r, Err(ModelError::InvalidPose { .. })), "{r:?}");
        }
    }
}
