//! The factors of eq. (8) that `crate::likelihood` sums: a detection set
//! checked and its pose-independent factors of eq. (3) precomputed
//! ([`PreparedDetections`]), the detectable objects of a pose with their
//! `p_d` of eq. (2) ([`InView`]), and per pose the miss probabilities,
//! clutter intensities `lambda kappa(z_j)` of eq. (4) and match weights
//! `p_d p_z` ([`AssociationTerms`]), with the [`SensorModel`] methods that
//! build them.

use super::{BearingSpread, ClassId, Detection, Landmark, ModelError, SensorModel, camera_bearing};
use crate::geometry::{NEAR_BLOCKS, Near, Pose2, outside_cone, wrap_angle};
use crate::math;
use crate::math::LANES;

impl SensorModel {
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
        self.for_each_in_view(pose, landmarks, |v| self.push_object(&v, frame, out))?;
        self.finish_terms(out);
        Ok(())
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
        let axis = self.camera_axis(pose);
        let [cx, cy] = self.camera_position(pose);
        const NONE: Landmark = Landmark {
            id: 0,
            class: ClassId(0),
            position: [0.0; 2],
            yaw_rad: 0.0,
            uncertainty: super::LandmarkUncertainty::EXACT,
        };
        let mut near = Near::new((0, &NONE));
        for (index, l) in landmarks {
            if l.class.0 >= classes {
                return Err(ModelError::ClassIndex { index: l.class.0, classes });
            }
            // Objects out of range or clearly outside the view are skipped
            // without the bearing's atan2 (most of a grid block is).
            // Written without a branch on the outcome (it is as good as random).
            let (dx, dy) = (l.position[0] - cx, l.position[1] - cy);
            let r2 = dx * dx + dy * dy;
            let near_view = !(r2 > self.max_range_sq) & !outside_cone(axis, self.outside_cos, dx, dy, r2);
            if near.push_if(near_view, (index, l), dx, dy, r2) {
                self.emit_in_view(axis, &mut near, &mut f)?;
            }
        }
        self.emit_in_view(axis, &mut near, &mut f)
    }

    /// The bearings and `p_d` of the `near` objects, eight at a time
    /// (vectorised: `math::vectorised`), and those in the field of view
    /// passed to `f`, in order; empties `near`. The same numbers as
    /// `observe` and `detection_probability`.
    fn emit_in_view(
        &self,
        axis: (f64, f64),
        near: &mut Near<(usize, &Landmark)>,
        f: &mut impl FnMut(InView) -> Result<(), ModelError>,
    ) -> Result<(), ModelError> {
        let (n, blocks) = near.take();
        let (mut beta, mut pd) = ([[0.0; LANES]; NEAR_BLOCKS], [[0.0; LANES]; NEAR_BLOCKS]);
        math::vectorised(
            #[inline(always)]
            || {
                for b in 0..blocks {
                    self.bearing_and_pd(axis, [&near.dx[b], &near.dy[b], &near.r2[b]], &mut beta[b], &mut pd[b]);
                }
            },
        );
        for k in 0..n {
            let (b, i) = (k / LANES, k % LANES);
            if beta[b][i].abs() > self.half_fov {
                continue;
            }
            let (index, l) = near.item[k];
            let pd = pd[b][i] * l.uncertainty.existence;
            if pd > 0.0 {
                let spread = self.bearing_spread(l, near.dx[b][i], near.dy[b][i], near.r2[b][i]);
                f(InView { index, class: l.class, pd, beta: beta[b][i], spread })?;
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
        in_view.iter().try_for_each(|v| self.push_object(v, frame, out))?;
        self.finish_terms(out);
        Ok(())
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
        // The bearing Gaussians' exponents here, their exp in `finish_terms`.
        for (j, d) in frame.detections.iter().enumerate() {
            let e = wrap_angle(d.bearing_rad - v.beta);
            let cs = frame.class_score[j * frame.classes + v.class.0];
            out.weight.push(v.pd * cs * v.spread.norm);
            out.exponent.push(-e * e * v.spread.inv_two_var);
        }
        Ok(())
    }

    /// The match weights `p_d p_z` from the factors and exponents
    /// `push_object` left: one vectorised exp over all of them.
    fn finish_terms(&self, out: &mut AssociationTerms) {
        math::exp_in_place(&mut out.exponent);
        for (w, e) in out.weight.iter_mut().zip(&out.exponent) {
            *w *= e;
        }
    }

    /// `beta` of eq. (3) ([`camera_bearing`]) and `p_d` of eq. (2) without
    /// the existence factor (`observe`'s numbers) for one block of offsets
    /// `[dx, dy, r2]` from the camera.
    #[inline(always)]
    fn bearing_and_pd(
        &self,
        axis: (f64, f64),
        [dx, dy, r2]: [&[f64; LANES]; 3],
        beta: &mut [f64; LANES],
        pd: &mut [f64; LANES],
    ) {
        for i in 0..LANES {
            beta[i] = camera_bearing(axis, dx[i], dy[i]);
            pd[i] = self.detection_probability_at(r2[i].sqrt());
        }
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
    /// `p_d(y | x)`, eq. (2), positive (times the landmark's existence probability).
    pub pd: f64,
    /// Bearing in the sensor frame (rad).
    pub beta: f64,
    /// The bearing Gaussian of eq. (3), widened by the landmark's position covariance.
    pub spread: BearingSpread,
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
#[derive(Clone, Debug, Default)]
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
    /// Work space of [`SensorModel::association_terms`]: the bearing
    /// Gaussians' exponents, then their exp (not part of the terms; `==`
    /// ignores it).
    pub(crate) exponent: Vec<f64>,
}

impl PartialEq for AssociationTerms {
    fn eq(&self, other: &Self) -> bool {
        let Self { objects, detection_prob, miss, clutter, weight, lambda, exponent: _ } = self;
        (objects, detection_prob, miss, clutter, weight, lambda)
            == (&other.objects, &other.detection_prob, &other.miss, &other.clutter, &other.weight, &other.lambda)
    }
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
        self.exponent.clear();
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
            exponent: Vec::new(),
        }
    }
}
