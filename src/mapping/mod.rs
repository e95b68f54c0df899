//! Building the semantic map `Y` from detections at known poses (beyond the
//! paper; the method of Bowman, Atanasov et al., "Probabilistic Data
//! Association for Semantic SLAM", ICRA 2017, with the poses given by
//! lidar AMCL). The landmarks' positions and classes are the unknowns, the
//! observation model of eq. (2)-(4) is known (`calibrate` learns it), and
//! which object caused which detection is the latent variable, weighed
//! through the marginals of eq. (8) as `calibrate` does for the sensor. No
//! I/O here: `cli::map` reads the recording and writes the map.
//!
//! - **Births.** A landmark of class `t` at `p` alone changes a frame's
//!   likelihood by the ratio `p(Z | {y}) / p(Z | {}) = 1 - p_d + p_d sum_j
//!   p_z(z_j | y) / (lambda kappa)` (eq. (8) with one object: it explains
//!   at most one detection, or is missed). With a current map, each
//!   detection counts with its probability of being clutter under it (the
//!   E-step's `P(z_j clutter)`), so the score is what the clutter-explained
//!   detections gain from one more object. Its sum over the frames is
//!   evaluated on a grid ([`MappingParams::cell_m`]) over the area the
//!   camera saw, per class; local maxima above the penalty, at least
//!   [`MappingParams::birth_separation_m`] apart, at most
//!   [`MappingParams::max_births_per_round`] a round, are born (a birth that
//!   is removed again is not tried twice). Rays of clutter
//!   rarely meet, and every frame that sees a point without a detection
//!   there pays `ln(1 - p_d)`: clutter at the configured rate does not
//!   build landmarks.
//! - **EM.** E-step: eq. (8)'s marginals at each frame's ground-truth pose
//!   ([`crate::likelihood::association_marginals`]). M-step, per landmark:
//!   the position maximising its part of the expected complete-data
//!   log-likelihood, `sum_j P(z_j from y_i) (ln p_d + ln N(b_j - beta))`
//!   plus `P(missed) ln(1 - p_d)` over the frames that see it (eq. (2)-(3)),
//!   by Newton steps with the Gauss-Newton curvature of the bearings and
//!   the curvature of `ln p_d`, capped at [`MappingParams::max_step_m`]; the
//!   class maximising `sum_j P(z_j from y_i) ln p_c(c_j | t) p_s(s_j | c_j, t)`.
//!   The position covariance is the inverse of that curvature. Then one
//!   landmark at a time may jump within a window to where the birth score
//!   of it alone (the others fixed) is highest, when the likelihood rises.
//! - **Merge and removal (BIC).** A landmark must pay for itself: the
//!   penalty is `(d / 2) ln n` nats for its `d = 2` coordinates and `n`
//!   detections. Two landmarks of a class closer than
//!   [`MappingParams::merge_radius_m`] become one when the log-likelihood
//!   lost by merging them is below the penalty; a landmark whose removal
//!   costs less than the penalty is removed.
//! - **Change detection.** With a prior map its landmarks start EM, keep
//!   their ids and pay no penalty: one is *missing* when the frames should
//!   have seen it ([`MappingParams::missing_min_expected`] expected
//!   detections) and explain themselves better without it by
//!   [`MappingParams::change_nats`]; *moved* when EM carried it more than
//!   [`MappingParams::moved_threshold_m`] to where the frames prefer it by
//!   the penalty and it explains that evidence, or when a missing one
//!   and a newly born one of its class are within
//!   [`MappingParams::moved_max_m`] (the new one takes its id); *added*
//!   when born otherwise.

pub mod area;
pub mod score;

use rayon::prelude::*;

use crate::calibrate::CalibrationFrame;
use crate::geometry::wrap_angle;
use crate::likelihood::{
    LikelihoodConfig, LikelihoodError, Scratch, association_marginals, log_likelihood, set_log_likelihood_among,
};
use crate::map::{Landmark, SemanticMap};
use crate::model::{AssociationTerms, ClassId, ModelError, PreparedDetections, SensorModel};

/// Settings of the map builder.
#[derive(Clone, Debug, PartialEq)]
pub struct MappingParams {
    /// Side of the birth-score grid's cells (m). Default 0.2 (EM refines within the cell).
    pub cell_m: f64,
    /// Nats a landmark must explain to exist; `None`: BIC, `ln n` for `n` detections.
    pub penalty_nats: Option<f64>,
    /// Built landmarks explaining fewer expected detections are left out of the map. Default 3.
    pub min_detections: f64,
    /// Built landmarks whose position standard deviation along their
    /// covariance's major axis exceeds this are left out (m): one placed
    /// along a ray it was only seen down (an object straight ahead). Default
    /// 1.0 (0.3 left out a third of the office's landmarks, and replays with
    /// the thinner maps tracked worse: docs/mapping.md).
    pub max_position_sd_m: f64,
    /// Rounds of births, each followed by EM, merges and removals. Default 40.
    pub max_rounds: usize,
    /// EM iterations per round at most. Default 30.
    pub em_iterations: usize,
    /// EM stops when no landmark moves more than this (m). Default 0.001.
    pub tolerance_m: f64,
    /// Landmarks born in one round are at least this far apart (m). Default 1.0.
    pub birth_separation_m: f64,
    /// Births per round at most, best first (fewer at once: fewer ghosts where
    /// rays of two objects cross, which the first births explain away). Default 8.
    pub max_births_per_round: usize,
    /// Landmarks of a class closer than this are tested for a merge (m). Default 1.0.
    pub merge_radius_m: f64,
    /// Largest position change of one Gauss-Newton step (m). Default 0.5.
    pub max_step_m: f64,
    /// A prior landmark carried farther than this has moved (m). Default 0.5 (the threshold).
    pub moved_threshold_m: f64,
    /// A missing prior landmark and a new one of its class within this are one moved object (m). Default 3.
    pub moved_max_m: f64,
    /// A prior landmark can be missing only where the frames expected this many detections of it. Default 3.
    pub missing_min_expected: f64,
    /// The evidence a change of a prior landmark needs (nats): removing a
    /// missing one gains this much, and a moved one explains this much at its
    /// new place (which the frames must prefer by the penalty). Default 3
    /// (odds of 20 to 1; absence is weak evidence: an object expected 5 times
    /// and never seen gives about 5 nats, less than a birth's penalty).
    pub change_nats: f64,
}

impl Default for MappingParams {
    fn default() -> Self {
        Self {
            cell_m: 0.2,
            penalty_nats: None,
            min_detections: 3.0,
            max_position_sd_m: 1.0,
            max_rounds: 40,
            em_iterations: 30,
            tolerance_m: 1e-3,
            birth_separation_m: 1.0,
            max_births_per_round: 8,
            merge_radius_m: 1.0,
            max_step_m: 0.5,
            moved_threshold_m: 0.5,
            moved_max_m: 3.0,
            missing_min_expected: 3.0,
            change_nats: 3.0,
        }
    }
}

impl MappingParams {
    /// Rejects lengths <= 0, negative or non-finite thresholds and zero counts.
    pub fn validate(&self) -> Result<(), MappingError> {
        let positive = [
            ("cell_m", self.cell_m),
            ("tolerance_m", self.tolerance_m),
            ("birth_separation_m", self.birth_separation_m),
            ("max_step_m", self.max_step_m),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(MappingError::Param { name, value, expected: "a length > 0 (metres)" });
            }
        }
        let nonneg = [
            ("merge_radius_m", self.merge_radius_m),
            ("moved_threshold_m", self.moved_threshold_m),
            ("moved_max_m", self.moved_max_m),
            ("min_detections", self.min_detections),
            ("max_position_sd_m", self.max_position_sd_m),
            ("missing_min_expected", self.missing_min_expected),
            ("change_nats", self.change_nats),
            ("penalty_nats", self.penalty_nats.unwrap_or(0.0)),
        ];
        for (name, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(MappingError::Param { name, value, expected: "a finite value >= 0" });
            }
        }
        for (name, value) in [
            ("em_iterations", self.em_iterations),
            ("max_rounds", self.max_rounds),
            ("max_births_per_round", self.max_births_per_round),
        ] {
            if value == 0 {
                return Err(MappingError::Param { name, value: 0.0, expected: "a count >= 1" });
            }
        }
        Ok(())
    }
}

/// Why no map can be built.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    #[error("no frames with a ground-truth pose: nothing to map from")]
    NoFrames,
    #[error("{frames} frames with a ground-truth pose but not one detection: nothing to map")]
    NoDetections { frames: usize },
    #[error(
        "no landmark explains the detections: {detections} detections in {frames} frames are clutter at the configured rate ({rate} per frame), or explain too little ({dropped} built landmarks left out for too few detections or too imprecise positions), and no prior landmark remains; check the ground-truth frame, the camera yaw and the bearing sign, or calibrate the sensor"
    )]
    NoLandmarks { detections: usize, frames: usize, rate: f64, dropped: usize },
    #[error("the prior map's classes {prior:?} differ from the sensor model's {model:?}")]
    PriorClasses { prior: Vec<String>, model: Vec<String> },
    #[error("frame #{frame} (t = {t_ns} ns): {source}")]
    Detection { frame: usize, t_ns: i64, source: ModelError },
    #[error("mapping parameter {name} = {value}: expected {expected}")]
    Param { name: &'static str, value: f64, expected: &'static str },
    #[error(transparent)]
    Likelihood(#[from] LikelihoodError),
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// One landmark of the built map.
#[derive(Clone, Debug, PartialEq)]
pub struct MappedLandmark {
    pub landmark: Landmark,
    /// Position covariance (m^2): the inverse of the M-step's curvature (bearings and `ln p_d`).
    pub covariance_m2: [[f64; 2]; 2],
    /// Expected detections it explains (sum of `P(z_j from y_i)`).
    pub detections: f64,
    /// Frames that had it in view.
    pub frames_in_view: usize,
    /// The first frame (index into the frames) with a detection most likely from it.
    pub first_frame: Option<usize>,
    /// Whether it comes from the prior map.
    pub prior: bool,
}

/// A local maximum of the birth score.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub class: ClassId,
    pub position: [f64; 2],
    /// Birth score (nats gained by a landmark here).
    pub score_nats: f64,
    /// Whether it was born (above the penalty and not suppressed).
    pub born: bool,
}

/// What one round did.
#[derive(Clone, Debug, PartialEq)]
pub struct Round {
    pub round: usize,
    pub em_iterations: usize,
    pub merged: usize,
    pub removed: usize,
    /// Local maxima of the birth score above half the penalty.
    pub candidates: Vec<Candidate>,
    pub born: usize,
    /// Landmarks after the round (class, position).
    pub landmarks: Vec<(ClassId, [f64; 2])>,
    /// `sum_f ln p(Z_f | Y, x_f)` before the births.
    pub log_likelihood: f64,
}

/// A difference from the prior map.
#[derive(Clone, Debug, PartialEq)]
pub enum Change {
    Added { id: u32, class: ClassId, position: [f64; 2] },
    Moved { id: u32, class: ClassId, from: [f64; 2], to: [f64; 2] },
    Missing { id: u32, class: ClassId, position: [f64; 2] },
}

/// The built map and how it was built.
#[derive(Clone, Debug, PartialEq)]
pub struct MappingResult {
    pub landmarks: Vec<MappedLandmark>,
    pub rounds: Vec<Round>,
    /// Births stopped before [`MappingParams::max_rounds`].
    pub converged: bool,
    /// Against the prior map (empty without one).
    pub changes: Vec<Change>,
    /// Prior landmarks the frames could not judge (too few expected detections): kept as they were.
    pub unobserved_prior: usize,
    /// Built landmarks left out for explaining fewer than [`MappingParams::min_detections`]
    /// or being placed less precisely than [`MappingParams::max_position_sd_m`].
    pub dropped: usize,
    pub frames: usize,
    /// Frames no association explains (zero likelihood), left out.
    pub frames_skipped: usize,
    pub detections: usize,
    /// Expected detections explained by landmarks, and by clutter.
    pub expected_matched: f64,
    pub expected_clutter: f64,
    pub log_likelihood: f64,
    pub penalty_nats: f64,
    /// Per frame and detection, the landmark (index into `landmarks`) it most likely came from (`None`: clutter).
    pub associations: Vec<Vec<Option<usize>>>,
}

/// A landmark while the map is built.
#[derive(Clone, Debug)]
struct Current {
    class: ClassId,
    position: [f64; 2],
    /// Its id and position in the prior map.
    prior: Option<(u32, [f64; 2])>,
    covariance: [[f64; 2]; 2],
    /// Where it was born (a birth there is not tried again once removed).
    born_at: Option<[f64; 2]>,
}

/// The E-step's result for one frame.
#[derive(Clone, Debug)]
struct FrameE {
    log_likelihood: f64,
    objects: Vec<usize>,
    /// `P(z_j from object row i)`, row-major.
    assoc: Vec<f64>,
    clutter: Vec<f64>,
    missed: Vec<f64>,
}

/// One detection given (in part) to a landmark.
#[derive(Clone, Copy, Debug)]
struct Obs {
    frame: usize,
    detection: usize,
    weight: f64,
}

/// Association weights below this are not carried into the M-step.
const NEGLIGIBLE: f64 = 1e-6;
/// The birth grid's cells (times classes) at most (8 bytes each, twice).
const MAX_GRID_CELLS: f64 = 5e7;
/// Damping (1/m^2) added to the Newton curvature, so that a landmark seen
/// along one ray only takes bounded steps along it.
const POSITION_PRIOR: f64 = 1e-2;

/// The frames, prepared once.
struct Problem<'a> {
    model: &'a SensorModel,
    frames: &'a [CalibrationFrame],
    prepared: Vec<PreparedDetections>,
    config: LikelihoodConfig,
    /// Camera position and optical-axis heading per frame.
    cameras: Vec<[f64; 2]>,
    headings: Vec<f64>,
    inv_sigma_b_sq: f64,
}

impl<'a> Problem<'a> {
    fn new(model: &'a SensorModel, frames: &'a [CalibrationFrame]) -> Result<Self, MappingError> {
        let prepared = frames
            .iter()
            .enumerate()
            .map(|(frame, f)| {
                model.prepare(&f.detections).map_err(|source| MappingError::Detection { frame, t_ns: f.t_ns, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let yaw = model.params().detection.camera_yaw_rad;
        let sigma = model.params().observation.sigma_bearing_rad;
        Ok(Self {
            model,
            frames,
            prepared,
            config: LikelihoodConfig::default(),
            cameras: frames.iter().map(|f| model.camera_position(&f.pose)).collect(),
            headings: frames.iter().map(|f| f.pose.theta + yaw).collect(),
            inv_sigma_b_sq: 1.0 / (sigma * sigma),
        })
    }

    /// `sum p_d` of eq. (2) for `landmark` over `frames`: how often they should have detected it.
    fn expected_detections(&self, landmark: &Landmark, frames: &[usize]) -> f64 {
        frames.iter().map(|&f| self.model.detection_probability(&self.frames[f].pose, landmark)).sum()
    }

    /// The E-step over all frames, in frame order (`None`: zero likelihood).
    fn e_step(&self, landmarks: &[Landmark]) -> Result<Vec<Option<FrameE>>, MappingError> {
        self.e_step_on(landmarks, None)
    }

    /// The E-step over `only` frames (all when `None`); the others are `None`.
    fn e_step_on(&self, landmarks: &[Landmark], only: Option<&[bool]>) -> Result<Vec<Option<FrameE>>, MappingError> {
        (0..self.frames.len())
            .into_par_iter()
            .map_init(
                || (AssociationTerms::default(), Scratch::default()),
                |(terms, scratch), f| {
                    if only.is_some_and(|o| !o[f]) {
                        return Ok(None);
                    }
                    self.model.association_terms(&self.frames[f].pose, landmarks, &self.prepared[f], terms)?;
                    let ll = log_likelihood(terms, &self.config, scratch)?.log_likelihood;
                    if !ll.is_finite() {
                        return Ok(None);
                    }
                    let m = association_marginals(terms, &self.config, scratch)?;
                    Ok(Some(FrameE {
                        log_likelihood: ll,
                        objects: m.objects,
                        assoc: m.assoc,
                        clutter: m.clutter,
                        missed: m.missed,
                    }))
                },
            )
            .collect()
    }

    /// `sum ln p(Z_f | landmarks[candidates])` over `frames` (a frame no
    /// association explains counts as -1e6 nats: a change that makes one
    /// impossible is never taken).
    fn log_likelihood_of(
        &self,
        landmarks: &[Landmark],
        candidates: &[u32],
        frames: &[usize],
        scratch: &mut Scratch,
    ) -> Result<f64, MappingError> {
        let mut total = 0.0;
        for &f in frames {
            let ll = set_log_likelihood_among(
                self.model,
                &self.frames[f].pose,
                landmarks,
                candidates,
                &self.prepared[f],
                &self.config,
                scratch,
            )?
            .log_likelihood;
            total += if ll.is_finite() { ll } else { -1e6 };
        }
        Ok(total)
    }

    /// The M-step for one landmark's position from `start`: maximises its
    /// part of the expected complete-data log-likelihood,
    /// `sum_obs w (ln p_d(r) + ln N(b - beta; sigma_b)) + sum_views P(missed) ln(1 - p_d(r))`
    /// (eq. (2)-(3)). The views are the frames that have the landmark in
    /// view at the position tried: those of the E-step with their
    /// `P(missed)` (`views`), any other with 1 (it was not detected there),
    /// so that a landmark is not carried out of the frames that missed it.
    /// By Newton steps with the Gauss-Newton curvature of the bearings plus
    /// the (exact) curvature of `ln p_d`, each capped at `max_step` and
    /// halved until the objective does not fall. Returns the position and the
    /// inverse of that curvature (its covariance).
    fn refine(&self, start: [f64; 2], obs: &[Obs], views: &[(usize, f64)], max_step: f64) -> ([f64; 2], [[f64; 2]; 2]) {
        let d = &self.model.params().detection;
        let inv_sd2 = 1.0 / (d.sigma_d_m * d.sigma_d_m);
        let mut missed = vec![1.0; self.frames.len()];
        for &(f, m) in views {
            missed[f] = m;
        }
        let range2 = d.max_range_m * d.max_range_m;
        let alpha = self.model.half_fov_rad();
        // The frames that have `p` in view, with `P(missed)` and the offset from the camera.
        let seen_from = |p: [f64; 2], f: usize| -> Option<(f64, f64)> {
            let c = self.cameras[f];
            let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
            (dx * dx + dy * dy <= range2 && wrap_angle(dy.atan2(dx) - self.headings[f]).abs() <= alpha)
                .then_some((dx, dy))
        };
        let objective = |p: [f64; 2]| -> f64 {
            let mut q = 0.0;
            for o in obs {
                let c = self.cameras[o.frame];
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let e = wrap_angle(
                    self.frames[o.frame].detections[o.detection].bearing_rad
                        - wrap_angle(dy.atan2(dx) - self.headings[o.frame]),
                );
                q += o.weight * (-0.5 * e * e * self.inv_sigma_b_sq - (dx * dx + dy * dy) * inv_sd2);
            }
            for f in 0..self.frames.len() {
                if let Some((dx, dy)) = seen_from(p, f) {
                    q += missed[f] * (-d.p_d0 * (-(dx * dx + dy * dy) * inv_sd2).exp()).ln_1p();
                }
            }
            q
        };
        let weight: f64 = obs.iter().map(|o| o.weight).sum();
        let newton = |p: [f64; 2]| {
            let (mut h, mut g) =
                ([POSITION_PRIOR + 2.0 * weight * inv_sd2, 0.0, POSITION_PRIOR + 2.0 * weight * inv_sd2], [0.0, 0.0]);
            for o in obs {
                let c = self.cameras[o.frame];
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let r2 = (dx * dx + dy * dy).max(1e-6);
                let beta = wrap_angle(dy.atan2(dx) - self.headings[o.frame]);
                let e = wrap_angle(self.frames[o.frame].detections[o.detection].bearing_rad - beta);
                let (jx, jy) = (-dy / r2, dx / r2);
                let w = o.weight * self.inv_sigma_b_sq;
                h[0] += w * jx * jx;
                h[1] += w * jx * jy;
                h[2] += w * jy * jy;
                g[0] += w * jx * e - 2.0 * o.weight * dx * inv_sd2;
                g[1] += w * jy * e - 2.0 * o.weight * dy * inv_sd2;
            }
            for f in 0..self.frames.len() {
                if let Some((dx, dy)) = seen_from(p, f) {
                    let pd = d.p_d0 * (-(dx * dx + dy * dy) * inv_sd2).exp();
                    let k = missed[f] * 2.0 * inv_sd2 * pd / (1.0 - pd).max(1e-12);
                    g[0] += k * dx;
                    g[1] += k * dy;
                }
            }
            (h, g)
        };
        let mut p = start;
        let mut value = objective(p);
        for _ in 0..10 {
            let (h, g) = newton(p);
            let det = h[0] * h[2] - h[1] * h[1];
            let mut step = [(h[2] * g[0] - h[1] * g[1]) / det, (h[0] * g[1] - h[1] * g[0]) / det];
            let norm = step[0].hypot(step[1]);
            if !norm.is_finite() || norm < 1e-5 {
                break;
            }
            if norm > max_step {
                step = [step[0] * max_step / norm, step[1] * max_step / norm];
            }
            let mut moved = false;
            for _ in 0..12 {
                let next = [p[0] + step[0], p[1] + step[1]];
                let v = objective(next);
                if v >= value {
                    (p, value, moved) = (next, v, true);
                    break;
                }
                step = [0.5 * step[0], 0.5 * step[1]];
            }
            if !moved {
                break;
            }
        }
        let (h, _) = newton(p);
        let det = h[0] * h[2] - h[1] * h[1];
        (p, [[h[2] / det, -h[1] / det], [-h[1] / det, h[0] / det]])
    }

    /// The class maximising the weighted class-and-score terms of eq. (3).
    fn best_class(&self, obs: &[Obs], current: ClassId) -> ClassId {
        let k = self.model.classes().len();
        let mut best = (f64::NEG_INFINITY, current);
        for t in (0..k).map(ClassId) {
            let q: f64 = obs
                .iter()
                .map(|o| o.weight * self.prepared[o.frame].class_score(o.detection, t).max(1e-300).ln())
                .sum();
            // Ties keep the current class.
            if q > best.0 + 1e-12 || (t == current && q >= best.0 - 1e-12) {
                best = (q, t);
            }
        }
        best.1
    }

    /// The birth score of a landmark of each class at each cell of `grid`
    /// (index `(t * rows + r) * cols + c`), detections counted with their
    /// clutter probabilities in `e`. Rows in parallel; each cell sums its
    /// frames in order, so the result does not depend on the thread count.
    fn birth_scores(&self, e: &[Option<FrameE>], grid: &Grid) -> Vec<f64> {
        let k = self.model.classes().len();
        let range = self.model.params().detection.max_range_m;
        let alpha = self.model.half_fov_rad();
        // Per frame: (bearing, weight per class) of each detection that clutter may explain.
        let weighted: Vec<Vec<(f64, Vec<f64>)>> = e
            .iter()
            .enumerate()
            .map(|(f, fe)| {
                let Some(fe) = fe else { return Vec::new() };
                let p = &self.prepared[f];
                let scale = 1.0 / p.clutter_intensity().max(1e-300);
                (0..p.len())
                    .filter(|&j| fe.clutter[j] > 1e-4)
                    .map(|j| {
                        (
                            p.detections()[j].bearing_rad,
                            (0..k).map(|t| fe.clutter[j] * p.class_score(j, ClassId(t)) * scale).collect(),
                        )
                    })
                    .collect()
            })
            .collect();
        let rows: Vec<Vec<f64>> = (0..grid.rows)
            .into_par_iter()
            .map(|r| {
                let mut row = vec![0.0; k * grid.cols];
                let y = grid.origin[1] + (r as f64 + 0.5) * grid.cell;
                let mut sums = vec![0.0; k];
                for (f, fe) in e.iter().enumerate() {
                    if fe.is_none() {
                        continue;
                    }
                    let c = self.cameras[f];
                    let dy = y - c[1];
                    if dy.abs() > range {
                        continue;
                    }
                    let half = (range * range - dy * dy).sqrt();
                    let lo = (((c[0] - half - grid.origin[0]) / grid.cell).floor().max(0.0)) as usize;
                    let hi = (((c[0] + half - grid.origin[0]) / grid.cell).ceil().max(0.0) as usize).min(grid.cols);
                    for col in lo..hi {
                        let dx = grid.origin[0] + (col as f64 + 0.5) * grid.cell - c[0];
                        let r2 = dx * dx + dy * dy;
                        if r2 > range * range {
                            continue;
                        }
                        let beta = wrap_angle(dy.atan2(dx) - self.headings[f]);
                        if beta.abs() > alpha {
                            continue;
                        }
                        let pd = self.model.detection_probability_at(r2.sqrt());
                        sums.iter_mut().for_each(|s| *s = 0.0);
                        for (b, w) in &weighted[f] {
                            let g = self.model.bearing_factor(wrap_angle(b - beta));
                            if g > 1e-12 {
                                sums.iter_mut().zip(w).for_each(|(s, w)| *s += w * g);
                            }
                        }
                        for t in 0..k {
                            row[t * grid.cols + col] += (pd * (sums[t] - 1.0)).ln_1p();
                        }
                    }
                }
                row
            })
            .collect();
        let mut out = vec![0.0; k * grid.rows * grid.cols];
        for (r, row) in rows.iter().enumerate() {
            for t in 0..k {
                let at = (t * grid.rows + r) * grid.cols;
                out[at..at + grid.cols].copy_from_slice(&row[t * grid.cols..(t + 1) * grid.cols]);
            }
        }
        out
    }
}

/// The birth grid: cells of side `cell` from `origin`.
#[derive(Clone, Copy, Debug)]
struct Grid {
    origin: [f64; 2],
    cell: f64,
    cols: usize,
    rows: usize,
}

impl Grid {
    fn centre(&self, r: usize, c: usize) -> [f64; 2] {
        [self.origin[0] + (c as f64 + 0.5) * self.cell, self.origin[1] + (r as f64 + 0.5) * self.cell]
    }
}

/// Local maxima of the birth score (strictly above their 8 neighbours,
/// ties to the lower index) above `floor`, best first.
fn local_maxima(scores: &[f64], grid: &Grid, classes: usize, floor: f64) -> Vec<Candidate> {
    let mut out = Vec::new();
    for t in 0..classes {
        let at = |r: usize, c: usize| scores[(t * grid.rows + r) * grid.cols + c];
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let v = at(r, c);
                if !(v > floor) {
                    continue;
                }
                let mut peak = true;
                'n: for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (nr, nc) = (r as i64 + dr, c as i64 + dc);
                        if (dr, dc) == (0, 0) || nr < 0 || nc < 0 || nr >= grid.rows as i64 || nc >= grid.cols as i64 {
                            continue;
                        }
                        let u = at(nr as usize, nc as usize);
                        let earlier = (nr, nc) < (r as i64, c as i64);
                        if u > v || (u == v && earlier) {
                            peak = false;
                            break 'n;
                        }
                    }
                }
                if peak {
                    out.push(Candidate { class: ClassId(t), position: grid.centre(r, c), score_nats: v, born: false });
                }
            }
        }
    }
    out.sort_by(|a, b| {
        b.score_nats
            .total_cmp(&a.score_nats)
            .then(a.position[0].total_cmp(&b.position[0]))
            .then(a.position[1].total_cmp(&b.position[1]))
    });
    out
}

/// Keeps the elements whose index `keep` accepts.
fn retain_where<T>(v: &mut Vec<T>, keep: impl Fn(usize) -> bool) {
    let mut k = 0;
    v.retain(|_| {
        k += 1;
        keep(k - 1)
    });
}

/// The standard deviation along a 2 x 2 covariance's major axis.
pub fn major_sd(c: [[f64; 2]; 2]) -> f64 {
    let (m, d) = (0.5 * (c[0][0] + c[1][1]), 0.5 * (c[0][0] - c[1][1]));
    (m + d.hypot(c[0][1])).max(0.0).sqrt()
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn as_landmarks(current: &[Current]) -> Vec<Landmark> {
    current
        .iter()
        .enumerate()
        .map(|(k, c)| Landmark { id: k as u32, class: c.class, position: c.position, yaw_rad: 0.0 })
        .collect()
}

/// Per landmark, the detections the E-step gave it and the frames that
/// had it in view with its probability of being missed there.
fn observations(
    e: &[Option<FrameE>],
    landmarks: usize,
    prepared: &[PreparedDetections],
) -> (Vec<Vec<Obs>>, Vec<Vec<(usize, f64)>>) {
    let mut obs = vec![Vec::new(); landmarks];
    let mut in_view = vec![Vec::new(); landmarks];
    for (f, fe) in e.iter().enumerate() {
        let Some(fe) = fe else { continue };
        let m = prepared[f].len();
        for (row, &o) in fe.objects.iter().enumerate() {
            in_view[o].push((f, fe.missed[row]));
            for j in 0..m {
                let weight = fe.assoc[row * m + j];
                if weight > NEGLIGIBLE {
                    obs[o].push(Obs { frame: f, detection: j, weight });
                }
            }
        }
    }
    (obs, in_view)
}

/// The frames of each landmark's views.
fn view_frames(in_view: &[Vec<(usize, f64)>]) -> Vec<Vec<usize>> {
    in_view.iter().map(|v| v.iter().map(|&(f, _)| f).collect()).collect()
}

/// Builds the map from `frames` (detections at ground-truth poses) with
/// `model`, starting from `prior` when given (module doc). `on_round` sees
/// each round as it ends (for a progress bar).
pub fn build_map(
    model: &SensorModel,
    frames: &[CalibrationFrame],
    prior: Option<&SemanticMap>,
    params: &MappingParams,
    on_round: &mut dyn FnMut(&Round),
) -> Result<MappingResult, MappingError> {
    params.validate()?;
    if frames.is_empty() {
        return Err(MappingError::NoFrames);
    }
    let detections: usize = frames.iter().map(|f| f.detections.len()).sum();
    if detections == 0 {
        return Err(MappingError::NoDetections { frames: frames.len() });
    }
    if let Some(p) = prior
        && p.classes() != model.classes()
    {
        return Err(MappingError::PriorClasses { prior: p.classes().to_vec(), model: model.classes().to_vec() });
    }
    if !(model.clutter_rate() > 0.0) {
        // Every frame with a detection no landmark explains would be impossible: nothing could be born.
        return Err(MappingError::Param {
            name: "clutter.rate",
            value: model.clutter_rate(),
            expected: "a clutter rate > 0 (false alarms per frame): the map is built from detections clutter explains first",
        });
    }
    let problem = Problem::new(model, frames)?;
    let penalty = params.penalty_nats.unwrap_or_else(|| (detections.max(2) as f64).ln());
    let mut current: Vec<Current> = prior
        .map(|p| {
            p.landmarks()
                .iter()
                .map(|l| Current {
                    class: l.class,
                    position: l.position,
                    prior: Some((l.id, l.position)),
                    covariance: [[0.0; 2]; 2],
                    born_at: None,
                })
                .collect()
        })
        .unwrap_or_default();
    let grid = birth_grid(&problem, params.cell_m);
    let cells = (grid.rows as f64) * (grid.cols as f64) * model.classes().len() as f64;
    if cells > MAX_GRID_CELLS {
        return Err(MappingError::Param {
            name: "cell_m",
            value: params.cell_m,
            expected: "cells large enough for the area seen (at most 50 million cells x classes; the area is the trajectory padded by the range)",
        });
    }
    let k = model.classes().len();
    let mut rounds = Vec::new();
    let mut converged = false;
    let mut removed_prior: Vec<(u32, ClassId, [f64; 2])> = Vec::new();
    // Births removed again (class, birth position): not tried twice.
    let mut rejected: Vec<(ClassId, [f64; 2])> = Vec::new();
    for round in 1..=params.max_rounds {
        // A prior landmark whose object moved is first looked for around where the prior has it.
        if round == 1 && prior.is_some() {
            relocate(&problem, &mut current)?;
        }
        let mut em_iterations = em(&problem, &mut current, params)?;
        if relocate(&problem, &mut current)? > 0 {
            em_iterations += em(&problem, &mut current, params)?;
        }
        keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
        let merged = merge(&problem, &mut current, params, penalty, &mut rejected)?;
        let removed = remove(&problem, &mut current, params, penalty, &mut removed_prior, &mut rejected)?;
        if merged + removed > 0 {
            em(&problem, &mut current, params)?;
            keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
        }
        let landmarks = as_landmarks(&current);
        let e = problem.e_step(&landmarks)?;
        let log_likelihood = e.iter().flatten().map(|f| f.log_likelihood).sum();
        let scores = problem.birth_scores(&e, &grid);
        let mut candidates = local_maxima(&scores, &grid, k, 0.5 * penalty);
        let mut born = 0;
        let mut accepted: Vec<[f64; 2]> = Vec::new();
        for c in candidates.iter_mut() {
            if born < params.max_births_per_round
                && c.score_nats > penalty
                && accepted.iter().all(|a| distance(*a, c.position) >= params.birth_separation_m)
                && !rejected
                    .iter()
                    .any(|(class, p)| *class == c.class && distance(*p, c.position) < 0.5 * params.birth_separation_m)
            {
                c.born = true;
                accepted.push(c.position);
                current.push(Current {
                    class: c.class,
                    position: c.position,
                    prior: None,
                    covariance: [[0.0; 2]; 2],
                    born_at: Some(c.position),
                });
                born += 1;
            }
        }
        let record = Round {
            round,
            em_iterations,
            merged,
            removed,
            candidates,
            born,
            landmarks: current.iter().map(|c| (c.class, c.position)).collect(),
            log_likelihood,
        };
        on_round(&record);
        rounds.push(record);
        if born == 0 {
            converged = true;
            break;
        }
    }
    if !converged {
        em(&problem, &mut current, params)?;
        keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
        merge(&problem, &mut current, params, penalty, &mut rejected)?;
        remove(&problem, &mut current, params, penalty, &mut removed_prior, &mut rejected)?;
        em(&problem, &mut current, params)?;
        keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
    }
    finish(&problem, current, removed_prior, prior, params, penalty, rounds, converged)
}

/// Cells over the area the camera saw: its positions padded by the range.
fn birth_grid(problem: &Problem, cell: f64) -> Grid {
    let range = problem.model.params().detection.max_range_m;
    let (lo, hi) = area::bounds_of(problem.cameras.iter().copied(), range);
    let cols = (((hi[0] - lo[0]) / cell).ceil() as usize).max(1);
    let rows = (((hi[1] - lo[1]) / cell).ceil() as usize).max(1);
    Grid { origin: lo, cell, cols, rows }
}

/// EM over the landmarks' positions and classes until none moves more
/// than the tolerance; returns the iterations run.
fn em(problem: &Problem, current: &mut [Current], params: &MappingParams) -> Result<usize, MappingError> {
    if current.is_empty() {
        return Ok(0);
    }
    for iteration in 1..=params.em_iterations {
        let e = problem.e_step(&as_landmarks(current))?;
        let (obs, views) = observations(&e, current.len(), &problem.prepared);
        let updated: Vec<(ClassId, [f64; 2], [[f64; 2]; 2])> = current
            .par_iter()
            .zip(obs.par_iter().zip(&views))
            .map(|(c, (o, v))| {
                if o.is_empty() {
                    return (c.class, c.position, [[1.0 / POSITION_PRIOR, 0.0], [0.0, 1.0 / POSITION_PRIOR]]);
                }
                let (p, cov) = problem.refine(c.position, o, v, params.max_step_m);
                (problem.best_class(o, c.class), p, cov)
            })
            .collect();
        let mut moved: f64 = 0.0;
        let mut reclassified = false;
        for (c, (class, p, cov)) in current.iter_mut().zip(updated) {
            moved = moved.max(distance(c.position, p));
            // A prior landmark keeps its class: a class change is not a change this reports.
            let class = if c.prior.is_some() { c.class } else { class };
            reclassified |= class != c.class;
            c.class = class;
            c.position = p;
            c.covariance = cov;
        }
        if moved < params.tolerance_m && !reclassified {
            return Ok(iteration);
        }
    }
    Ok(params.em_iterations)
}

/// The frames that have any of `which` in view (sorted).
fn frames_seeing(in_view: &[Vec<usize>], which: &[usize]) -> Vec<usize> {
    let mut frames: Vec<usize> = which.iter().flat_map(|&i| in_view[i].iter().copied()).collect();
    frames.sort_unstable();
    frames.dedup();
    frames
}

/// Merges pairs of a class closer than the merge radius into one (at their
/// weighted mean; the prior one survives, else the one explaining more) when
/// the pair explains less than one landmark's penalty more than the merged
/// one; returns the merges made.
fn merge(
    problem: &Problem,
    current: &mut Vec<Current>,
    params: &MappingParams,
    penalty: f64,
    rejected: &mut Vec<(ClassId, [f64; 2])>,
) -> Result<usize, MappingError> {
    if current.len() < 2 || params.merge_radius_m <= 0.0 {
        return Ok(0);
    }
    let landmarks = as_landmarks(current);
    let e = problem.e_step(&landmarks)?;
    let (obs, views) = observations(&e, current.len(), &problem.prepared);
    let in_view = view_frames(&views);
    let weight = |i: usize| obs[i].iter().map(|o| o.weight).sum::<f64>();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for a in 0..current.len() {
        for b in a + 1..current.len() {
            let d = distance(current[a].position, current[b].position);
            // Two prior landmarks are two objects by the prior; removal judges each.
            if current[a].class == current[b].class
                && d < params.merge_radius_m
                && !(current[a].prior.is_some() && current[b].prior.is_some())
            {
                pairs.push((d, a, b));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let all: Vec<u32> = (0..current.len() as u32).collect();
    let mut gone = vec![false; current.len()];
    let mut touched = vec![false; current.len()];
    let mut scratch = Scratch::default();
    let mut merges = 0;
    for (_, a, b) in pairs {
        if touched[a] || touched[b] {
            continue;
        }
        let frames = frames_seeing(&in_view, &[a, b]);
        let now = problem.log_likelihood_of(&landmarks, &all, &frames, &mut scratch)?;
        let (wa, wb) = (weight(a).max(1e-9), weight(b).max(1e-9));
        let (pa, pb) = (current[a].position, current[b].position);
        let joined = [(wa * pa[0] + wb * pb[0]) / (wa + wb), (wa * pa[1] + wb * pb[1]) / (wa + wb)];
        // The survivor: the prior one, else the one explaining more.
        let (keep, drop) =
            if current[b].prior.is_some() || (current[a].prior.is_none() && wb > wa) { (b, a) } else { (a, b) };
        let mut trial = landmarks.clone();
        trial[keep].position = joined;
        let without: Vec<u32> = all.iter().copied().filter(|&i| i as usize != drop).collect();
        let merged = problem.log_likelihood_of(&trial, &without, &frames, &mut scratch)?;
        if merged + penalty >= now {
            if let Some(at) = current[drop].born_at {
                rejected.push((current[drop].class, at));
            }
            current[keep].position = joined;
            gone[drop] = true;
            touched[a] = true;
            touched[b] = true;
            merges += 1;
        }
    }
    retain_where(current, |k| !gone[k]);
    Ok(merges)
}

/// Removes landmarks that do not pay for themselves (born ones: less than
/// the penalty; prior ones: missing by the module doc's rule), a few
/// independent ones at a time, worst first; returns the removals.
fn remove(
    problem: &Problem,
    current: &mut Vec<Current>,
    params: &MappingParams,
    penalty: f64,
    removed_prior: &mut Vec<(u32, ClassId, [f64; 2])>,
    rejected: &mut Vec<(ClassId, [f64; 2])>,
) -> Result<usize, MappingError> {
    let mut removals = 0;
    loop {
        if current.is_empty() {
            return Ok(removals);
        }
        let landmarks = as_landmarks(current);
        let e = problem.e_step(&landmarks)?;
        let in_view = view_frames(&observations(&e, current.len(), &problem.prepared).1);
        let all: Vec<u32> = (0..current.len() as u32).collect();
        // (gain of keeping it, index) of each landmark that may go.
        let verdicts: Vec<Option<(f64, usize)>> = (0..current.len())
            .into_par_iter()
            .map_init(Scratch::default, |scratch, i| -> Result<Option<(f64, usize)>, MappingError> {
                let frames = &in_view[i];
                if current[i].prior.is_some() {
                    let expected = problem.expected_detections(&landmarks[i], frames);
                    if expected < params.missing_min_expected {
                        return Ok(None);
                    }
                }
                let with = problem.log_likelihood_of(&landmarks, &all, frames, scratch)?;
                let others: Vec<u32> = all.iter().copied().filter(|&k| k as usize != i).collect();
                let without = problem.log_likelihood_of(&landmarks, &others, frames, scratch)?;
                let gain = with - without;
                let threshold = if current[i].prior.is_some() { -params.change_nats } else { penalty };
                Ok((gain < threshold).then_some((gain, i)))
            })
            .collect::<Result<_, _>>()?;
        let mut worst: Vec<(f64, usize)> = verdicts.into_iter().flatten().collect();
        if worst.is_empty() {
            return Ok(removals);
        }
        worst.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Remove landmarks that share no frame with one removed in this pass.
        let mut chosen: Vec<usize> = Vec::new();
        for (_, i) in worst {
            let shares = chosen.iter().any(|&c| in_view[c].iter().any(|f| in_view[i].binary_search(f).is_ok()));
            if !shares {
                chosen.push(i);
            }
        }
        for &i in &chosen {
            if let Some((id, at)) = current[i].prior {
                removed_prior.push((id, current[i].class, at));
            }
            if let Some(at) = current[i].born_at {
                rejected.push((current[i].class, at));
            }
        }
        removals += chosen.len();
        retain_where(current, |k| !chosen.contains(&k));
    }
}

/// Half the side of the window a landmark may jump within (m), and its cells (m).
const RELOCATE_RADIUS_M: f64 = 2.0;
const RELOCATE_CELL_M: f64 = 0.1;

/// Escapes EM's local optima one landmark at a time: with the others
/// fixed, the birth score of a landmark alone over a window around it
/// (their clutter probabilities without it) points to where it explains
/// most; it jumps there (and takes that class) when, after a Newton
/// refinement, the frames' log-likelihood is higher. A landmark between two
/// objects, explaining part of each, moves onto one of them; the other is
/// born next round. Returns the jumps made.
fn relocate(problem: &Problem, current: &mut [Current]) -> Result<usize, MappingError> {
    let range = problem.model.params().detection.max_range_m;
    let cells = (2.0 * RELOCATE_RADIUS_M / RELOCATE_CELL_M).round() as usize;
    let k = problem.model.classes().len();
    let mut scratch = Scratch::default();
    let mut jumps = 0;
    for i in 0..current.len() {
        let p = current[i].position;
        let near: Vec<bool> = problem.cameras.iter().map(|c| distance(*c, p) <= range + RELOCATE_RADIUS_M).collect();
        let frames: Vec<usize> = (0..near.len()).filter(|&f| near[f]).collect();
        if frames.is_empty() {
            continue;
        }
        let landmarks = as_landmarks(current);
        let all: Vec<u32> = (0..current.len() as u32).collect();
        let others: Vec<Landmark> =
            landmarks.iter().enumerate().filter(|(k, _)| *k != i).map(|(_, l)| l.clone()).collect();
        let e = problem.e_step_on(&others, Some(&near))?;
        let grid = Grid {
            origin: [p[0] - RELOCATE_RADIUS_M, p[1] - RELOCATE_RADIUS_M],
            cell: RELOCATE_CELL_M,
            cols: cells,
            rows: cells,
        };
        let scores = problem.birth_scores(&e, &grid);
        // A prior landmark keeps its class.
        let classes = if current[i].prior.is_some() { current[i].class.0..current[i].class.0 + 1 } else { 0..k };
        let best = (classes.start * cells * cells..classes.end * cells * cells)
            .max_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(b.cmp(&a)))
            .expect("a window has cells");
        let (t, cell) = (best / (cells * cells), best % (cells * cells));
        let q = grid.centre(cell / cells, cell % cells);
        if distance(p, q) < 0.3 {
            continue;
        }
        // Refine at the new place, then compare.
        let mut trial = landmarks.clone();
        trial[i].position = q;
        trial[i].class = ClassId(t);
        let et = problem.e_step_on(&trial, Some(&near))?;
        let (obs, views) = observations(&et, current.len(), &problem.prepared);
        if obs[i].is_empty() {
            continue;
        }
        let (refined, covariance) = problem.refine(q, &obs[i], &views[i], 0.5);
        trial[i].position = refined;
        let now = problem.log_likelihood_of(&landmarks, &all, &frames, &mut scratch)?;
        let then = problem.log_likelihood_of(&trial, &all, &frames, &mut scratch)?;
        if then > now + 1e-6 {
            current[i].position = refined;
            current[i].class = ClassId(t);
            current[i].covariance = covariance;
            jumps += 1;
        }
    }
    Ok(jumps)
}

/// A prior landmark stays where the prior has it unless the frames prefer
/// where EM carried it by the penalty (as a birth there would need) and it
/// explains [`MappingParams::change_nats`] there (a move is a change the data must show:
/// a landmark seen a few times far away drifts by chance, and one whose
/// object is gone drifts out of the frames that missed it; back where the
/// prior has it, the removal test finds it missing).
fn keep_prior_unless_moved(
    problem: &Problem,
    current: &mut [Current],
    penalty: f64,
    change_nats: f64,
) -> Result<(), MappingError> {
    let mut scratch = Scratch::default();
    let all: Vec<u32> = (0..current.len() as u32).collect();
    for i in 0..current.len() {
        let Some((_, from)) = current[i].prior else { continue };
        if distance(from, current[i].position) < 1e-9 {
            continue;
        }
        let moved = as_landmarks(current);
        let mut back = moved.clone();
        back[i].position = from;
        // The frames that see it at either place.
        let mut frames: Vec<usize> = (0..problem.frames.len())
            .filter(|&f| {
                [from, current[i].position].iter().any(|&p| problem.model.observe(&problem.frames[f].pose, p).is_some())
            })
            .collect();
        frames.dedup();
        let with = problem.log_likelihood_of(&moved, &all, &frames, &mut scratch)?;
        let gain = with - problem.log_likelihood_of(&back, &all, &frames, &mut scratch)?;
        // Where it went, it must also pay for itself as a new landmark would.
        let others: Vec<u32> = all.iter().copied().filter(|&k| k as usize != i).collect();
        let pays = with - problem.log_likelihood_of(&moved, &others, &frames, &mut scratch)?;
        if gain < penalty || pays < change_nats {
            current[i].position = from;
        }
    }
    Ok(())
}

/// The final E-step, ids, changes and the result.
#[allow(clippy::too_many_arguments)]
fn finish(
    problem: &Problem,
    mut current: Vec<Current>,
    removed_prior: Vec<(u32, ClassId, [f64; 2])>,
    prior: Option<&SemanticMap>,
    params: &MappingParams,
    penalty: f64,
    rounds: Vec<Round>,
    converged: bool,
) -> Result<MappingResult, MappingError> {
    // Born landmarks explaining too little are left out.
    let e = problem.e_step(&as_landmarks(&current))?;
    let (obs, _) = observations(&e, current.len(), &problem.prepared);
    let explained: Vec<f64> = obs.iter().map(|o| o.iter().map(|o| o.weight).sum()).collect();
    let keep: Vec<bool> = current
        .iter()
        .zip(&explained)
        .map(|(c, &d)| {
            c.prior.is_some() || (d >= params.min_detections && major_sd(c.covariance) <= params.max_position_sd_m)
        })
        .collect();
    let dropped = keep.iter().filter(|k| !**k).count();
    retain_where(&mut current, |k| keep[k]);
    // Changes against the prior: EM's moves, then missing-and-born pairs.
    let mut changes = Vec::new();
    let mut ids: Vec<Option<u32>> = current.iter().map(|c| c.prior.map(|p| p.0)).collect();
    let mut missing: Vec<(u32, ClassId, [f64; 2])> = removed_prior;
    if prior.is_some() {
        for c in &current {
            if let Some((id, from)) = c.prior
                && distance(from, c.position) > params.moved_threshold_m
            {
                changes.push(Change::Moved { id, class: c.class, from, to: c.position });
            }
        }
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (m, (_, class, from)) in missing.iter().enumerate() {
            for (i, c) in current.iter().enumerate() {
                let d = distance(*from, c.position);
                if c.prior.is_none() && c.class == *class && d <= params.moved_max_m {
                    pairs.push((d, m, i));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut matched = vec![false; missing.len()];
        for (d, m, i) in pairs {
            if matched[m] || ids[i].is_some() {
                continue;
            }
            matched[m] = true;
            let (id, _, from) = missing[m];
            ids[i] = Some(id);
            // Removed and born again where it was: the prior's landmark, unchanged.
            current[i].prior = Some((id, from));
            if d > params.moved_threshold_m {
                changes.push(Change::Moved { id, class: current[i].class, from, to: current[i].position });
            }
        }
        retain_where(&mut missing, |k| !matched[k]);
        for &(id, class, position) in &missing {
            changes.push(Change::Missing { id, class, position });
        }
    }
    // New ids after the prior's, in order of position.
    let mut next = match prior.and_then(|p| p.landmarks().iter().map(|l| l.id).max()) {
        None => 0,
        Some(m) => m.checked_add(1).ok_or(MappingError::Param {
            name: "prior map ids",
            value: m as f64,
            expected: "ids below 4294967295, so that new landmarks get ids",
        })?,
    };
    let mut order: Vec<usize> = (0..current.len()).collect();
    order.sort_by(|&a, &b| {
        current[a].position[0]
            .total_cmp(&current[b].position[0])
            .then(current[a].position[1].total_cmp(&current[b].position[1]))
    });
    for &i in &order {
        if ids[i].is_none() {
            ids[i] = Some(next);
            if prior.is_some() {
                changes.push(Change::Added { id: next, class: current[i].class, position: current[i].position });
            }
            next = next.saturating_add(1);
        }
    }
    // The final E-step with the kept landmarks, in id order.
    order.sort_by_key(|&i| ids[i]);
    let current: Vec<Current> = order.iter().map(|&i| current[i].clone()).collect();
    let ids: Vec<u32> = order.iter().map(|&i| ids[i].expect("every landmark has an id")).collect();
    let landmarks: Vec<Landmark> = current
        .iter()
        .zip(&ids)
        .map(|(c, &id)| {
            let yaw_rad = c
                .prior
                .and_then(|(pid, _)| prior.and_then(|p| p.landmarks().iter().find(|l| l.id == pid)).map(|l| l.yaw_rad))
                .unwrap_or(0.0);
            Landmark { id, class: c.class, position: c.position, yaw_rad }
        })
        .collect();
    let e = problem.e_step(&landmarks)?;
    let (obs, views) = observations(&e, current.len(), &problem.prepared);
    let in_view = view_frames(&views);
    let unobserved_prior = current
        .iter()
        .enumerate()
        .filter(|(i, c)| {
            c.prior.is_some() && problem.expected_detections(&landmarks[*i], &in_view[*i]) < params.missing_min_expected
        })
        .count();
    let mut associations = Vec::with_capacity(problem.frames.len());
    let mut first_frame: Vec<Option<usize>> = vec![None; current.len()];
    let (mut matched, mut clutter, mut skipped, mut total) = (0.0, 0.0, 0, 0.0);
    for (f, fe) in e.iter().enumerate() {
        let m = problem.prepared[f].len();
        let Some(fe) = fe else {
            skipped += 1;
            associations.push(vec![None; m]);
            continue;
        };
        total += fe.log_likelihood;
        clutter += fe.clutter.iter().sum::<f64>();
        matched += fe.assoc.iter().sum::<f64>();
        // The most likely source of each detection (clutter on ties).
        let best: Vec<Option<usize>> = (0..m)
            .map(|j| {
                (0..fe.objects.len())
                    .fold((None, fe.clutter[j]), |b, i| {
                        if fe.assoc[i * m + j] > b.1 { (Some(fe.objects[i]), fe.assoc[i * m + j]) } else { b }
                    })
                    .0
            })
            .collect();
        for &o in best.iter().flatten() {
            first_frame[o].get_or_insert(f);
        }
        associations.push(best);
    }
    if landmarks.is_empty() {
        return Err(MappingError::NoLandmarks {
            detections: problem.frames.iter().map(|f| f.detections.len()).sum(),
            frames: problem.frames.len(),
            rate: problem.model.clutter_rate(),
            dropped,
        });
    }
    Ok(MappingResult {
        landmarks: landmarks
            .into_iter()
            .enumerate()
            .map(|(i, landmark)| MappedLandmark {
                landmark,
                covariance_m2: current[i].covariance,
                detections: obs[i].iter().map(|o| o.weight).sum(),
                frames_in_view: in_view[i].len(),
                first_frame: first_frame[i],
                prior: current[i].prior.is_some(),
            })
            .collect(),
        rounds,
        converged,
        changes,
        unobserved_prior,
        dropped,
        frames: problem.frames.len(),
        frames_skipped: skipped,
        detections: problem.frames.iter().map(|f| f.detections.len()).sum(),
        expected_matched: matched,
        expected_clutter: clutter,
        log_likelihood: total,
        penalty_nats: penalty,
        associations,
    })
}

/// The M-step with the associations known: the position of an object
/// whose detections are `assigned` (frame index, detection index), from
/// `start`, the frames that had it in view there and did not detect it
/// counting as misses. What the map could be with no association
/// uncertainty (the mapping study's oracle).
pub fn locate_known(
    model: &SensorModel,
    frames: &[CalibrationFrame],
    assigned: &[(usize, usize)],
    start: [f64; 2],
    max_step: f64,
) -> Result<([f64; 2], [[f64; 2]; 2]), MappingError> {
    let problem = Problem::new(model, frames)?;
    let obs: Vec<Obs> = assigned.iter().map(|&(frame, detection)| Obs { frame, detection, weight: 1.0 }).collect();
    // The frames that see it at `start`: missed unless one of its detections is there.
    let views: Vec<(usize, f64)> = (0..frames.len())
        .filter(|&f| model.observe(&frames[f].pose, start).is_some() || assigned.iter().any(|a| a.0 == f))
        .map(|f| (f, if assigned.iter().any(|a| a.0 == f) { 0.0 } else { 1.0 }))
        .collect();
    Ok(problem.refine(start, &obs, &views, max_step))
}

/// The expected detections each of `landmarks` explains in `frames` (the
/// sum of its association marginals of eq. (8)): how often a map's objects
/// were seen, when the sources are not known.
pub fn explained_detections(
    model: &SensorModel,
    frames: &[CalibrationFrame],
    landmarks: &[Landmark],
) -> Result<Vec<f64>, MappingError> {
    let problem = Problem::new(model, frames)?;
    let e = problem.e_step(landmarks)?;
    let (obs, _) = observations(&e, landmarks.len(), &problem.prepared);
    Ok(obs.iter().map(|o| o.iter().map(|o| o.weight).sum()).collect())
}

impl MappingResult {
    /// Where detection `j` of frame `k` (`frame`) points, from the camera:
    /// to the landmark most likely behind it, or along its bearing to the
    /// range when clutter is; and whether a landmark explains it.
    pub fn ray(&self, model: &SensorModel, k: usize, frame: &CalibrationFrame, j: usize) -> ([f64; 2], [f64; 2], bool) {
        let camera = model.camera_position(&frame.pose);
        match self.associations.get(k).and_then(|a| a.get(j).copied().flatten()) {
            Some(i) => (camera, self.landmarks[i].landmark.position, true),
            None => {
                let d = &model.params().detection;
                let a = frame.pose.theta + d.camera_yaw_rad + frame.detections[j].bearing_rad;
                (camera, [camera[0] + d.max_range_m * a.cos(), camera[1] + d.max_range_m * a.sin()], false)
            }
        }
    }

    /// The built map with `classes`, the area `bounds` and `free_space` (see [`area`]).
    pub fn to_map(
        &self,
        classes: &[String],
        bounds: Option<([f64; 2], [f64; 2])>,
        free_space: Vec<Vec<[f64; 2]>>,
    ) -> Result<SemanticMap, ModelError> {
        let map = SemanticMap::new(classes.to_vec(), self.landmarks.iter().map(|l| l.landmark.clone()).collect())?;
        let map = match bounds {
            Some((lo, hi)) => map.with_bounds(lo, hi)?,
            None => map,
        };
        map.with_free_space(free_space)
    }
}

#[cfg(test)]
mod tests;
