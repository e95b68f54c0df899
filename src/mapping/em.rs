//! EM over the landmarks ("EM" in the module doc of `mapping`; the method
//! of Bowman, Atanasov et al., ICRA 2017): `Problem`, the frames prepared
//! once, with the E-step (eq. (8)'s association marginals at each frame's
//! pose) and the M-step (a landmark's position by Newton steps on its part
//! of the expected complete-data log-likelihood, eq. (2)-(3), and its class
//! by the class and score terms of eq. (3)); the EM loop (its jumps out of
//! local optima, by the birth score, are `births::relocate`); and, public, the M-step with the associations known and the E-step's
//! expected detections per landmark.

use rayon::prelude::*;

use super::births::Wedge;
use super::{Current, MappingError, MappingParams, as_landmarks, distance};
use crate::calibrate::CalibrationFrame;
use crate::geometry::{cone_cos, outside_cone, wrap_angle};
use crate::likelihood::{LikelihoodConfig, Scratch, association_marginals, log_likelihood, set_log_likelihood_among};
use crate::map::Landmark;
use crate::math;
use crate::model::{AssociationTerms, ClassId, PreparedDetections, SensorModel};

/// The E-step's result for one frame.
#[derive(Clone, Debug)]
pub(super) struct FrameE {
    pub(super) log_likelihood: f64,
    pub(super) objects: Vec<usize>,
    /// `P(z_j from object row i)`, row-major.
    pub(super) assoc: Vec<f64>,
    pub(super) clutter: Vec<f64>,
    missed: Vec<f64>,
}

/// One detection given (in part) to a landmark.
#[derive(Clone, Copy, Debug)]
pub(super) struct Obs {
    pub(super) frame: usize,
    pub(super) detection: usize,
    pub(super) weight: f64,
}

/// Association weights below this are not carried into the M-step.
const NEGLIGIBLE: f64 = 1e-6;

/// Damping (1/m^2) added to the Newton curvature, so that a landmark seen
/// along one ray only takes bounded steps along it.
const POSITION_PRIOR: f64 = 1e-2;

/// The frames, prepared once.
pub(super) struct Problem<'a> {
    pub(super) model: &'a SensorModel,
    pub(super) frames: &'a [CalibrationFrame],
    pub(super) prepared: Vec<PreparedDetections>,
    config: LikelihoodConfig,
    /// Camera position, optical-axis heading and axis (`SensorModel::camera_axis`) per frame.
    pub(super) cameras: Vec<[f64; 2]>,
    pub(super) headings: Vec<f64>,
    pub(super) axes: Vec<(f64, f64)>,
    /// Each frame's field of view as the birth grid clips its rows to it (`births::Wedge`).
    pub(super) wedges: Vec<Option<Wedge>>,
    inv_sigma_b_sq: f64,
}

impl<'a> Problem<'a> {
    pub(super) fn new(model: &'a SensorModel, frames: &'a [CalibrationFrame]) -> Result<Self, MappingError> {
        let prepared = frames
            .iter()
            .enumerate()
            .map(|(frame, f)| {
                model.prepare(&f.detections).map_err(|source| MappingError::Detection { frame, t_ns: f.t_ns, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let yaw = model.params().detection.camera_yaw_rad;
        let sigma = model.params().observation.sigma_bearing_rad;
        let headings: Vec<f64> = frames.iter().map(|f| f.pose.theta + yaw).collect();
        Ok(Self {
            model,
            frames,
            prepared,
            config: LikelihoodConfig::default(),
            cameras: frames.iter().map(|f| model.camera_position(&f.pose)).collect(),
            wedges: headings.iter().map(|h| Wedge::of(*h, model.half_fov_rad())).collect(),
            headings,
            axes: frames.iter().map(|f| model.camera_axis(&f.pose)).collect(),
            inv_sigma_b_sq: 1.0 / (sigma * sigma),
        })
    }

    /// The frames whose camera sees any of `places` (in range and view), in order.
    pub(super) fn frames_viewing(&self, places: &[[f64; 2]]) -> Vec<usize> {
        (0..self.frames.len())
            .filter(|&f| places.iter().any(|&p| self.model.observe(&self.frames[f].pose, p).is_some()))
            .collect()
    }

    /// `sum p_d` of eq. (2) for `landmark` over `frames`: how often they should have detected it.
    pub(super) fn expected_detections(&self, landmark: &Landmark, frames: &[usize]) -> f64 {
        frames.iter().map(|&f| self.model.detection_probability(&self.frames[f].pose, landmark)).sum()
    }

    /// The E-step over all frames, in frame order (`None`: zero likelihood).
    pub(super) fn e_step(&self, landmarks: &[Landmark]) -> Result<Vec<Option<FrameE>>, MappingError> {
        self.e_step_on(landmarks, None)
    }

    /// The E-step over `only` frames (all when `None`); the others are `None`.
    pub(super) fn e_step_on(
        &self,
        landmarks: &[Landmark],
        only: Option<&[bool]>,
    ) -> Result<Vec<Option<FrameE>>, MappingError> {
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
    pub(super) fn log_likelihood_of(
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
    pub(super) fn refine(
        &self,
        start: [f64; 2],
        obs: &[Obs],
        views: &[(usize, f64)],
        max_step: f64,
    ) -> ([f64; 2], [[f64; 2]; 2]) {
        let d = &self.model.params().detection;
        let inv_sd2 = 1.0 / (d.sigma_d_m * d.sigma_d_m);
        let mut missed = vec![1.0; self.frames.len()];
        for &(f, m) in views {
            missed[f] = m;
        }
        let range2 = d.max_range_m * d.max_range_m;
        let view_cos = cone_cos(self.model.half_fov_rad());
        // The frames that have `p` in view (within `alpha` of the axis: the
        // cone test, no atan2), with `P(missed)` and the offset from the camera.
        let seen_from = |p: [f64; 2], f: usize| -> Option<(f64, f64)> {
            let c = self.cameras[f];
            let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
            let r2 = dx * dx + dy * dy;
            (r2 <= range2 && !outside_cone(self.axes[f], view_cos, dx, dy, r2)).then_some((dx, dy))
        };
        let objective = |p: [f64; 2]| -> f64 {
            let mut q = 0.0;
            for o in obs {
                let c = self.cameras[o.frame];
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let e = wrap_angle(
                    self.frames[o.frame].detections[o.detection].bearing_rad
                        - wrap_angle(math::atan2(dy, dx) - self.headings[o.frame]),
                );
                q += o.weight * (-0.5 * e * e * self.inv_sigma_b_sq - (dx * dx + dy * dy) * inv_sd2);
            }
            for (f, m) in missed.iter().enumerate() {
                if let Some((dx, dy)) = seen_from(p, f) {
                    q += m * (-d.p_d0 * math::exp(-(dx * dx + dy * dy) * inv_sd2)).ln_1p();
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
                let beta = wrap_angle(math::atan2(dy, dx) - self.headings[o.frame]);
                let e = wrap_angle(self.frames[o.frame].detections[o.detection].bearing_rad - beta);
                let (jx, jy) = (-dy / r2, dx / r2);
                let w = o.weight * self.inv_sigma_b_sq;
                h[0] += w * jx * jx;
                h[1] += w * jx * jy;
                h[2] += w * jy * jy;
                g[0] += w * jx * e - 2.0 * o.weight * dx * inv_sd2;
                g[1] += w * jy * e - 2.0 * o.weight * dy * inv_sd2;
            }
            for (f, m) in missed.iter().enumerate() {
                if let Some((dx, dy)) = seen_from(p, f) {
                    let pd = d.p_d0 * math::exp(-(dx * dx + dy * dy) * inv_sd2);
                    let k = m * 2.0 * inv_sd2 * pd / (1.0 - pd).max(1e-12);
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
}

/// The frames that had a landmark in view, with its probability of being missed there.
pub(super) type Views = Vec<(usize, f64)>;

/// Per landmark, the detections the E-step gave it and the frames that
/// had it in view with its probability of being missed there.
pub(super) fn observations(
    e: &[Option<FrameE>],
    landmarks: usize,
    prepared: &[PreparedDetections],
) -> (Vec<Vec<Obs>>, Vec<Views>) {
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
pub(super) fn view_frames(in_view: &[Vec<(usize, f64)>]) -> Vec<Vec<usize>> {
    in_view.iter().map(|v| v.iter().map(|&(f, _)| f).collect()).collect()
}

/// EM over the landmarks' positions and classes until none moves more
/// than the tolerance; returns the iterations run.
pub(super) fn em(problem: &Problem, current: &mut [Current], params: &MappingParams) -> Result<usize, MappingError> {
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
