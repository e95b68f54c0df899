//! The set-based particle filter, paper Algorithm 1: for each particle draw
//! `x_k' ~ p_f(. | x_k, u)` (motion model), set `w_k' = w_k p(Z | Y_d(x_k'), x_k')`
//! (the set likelihood, eq. (8)), normalise, and resample when the effective
//! sample size falls below a fraction of the particle count (systematic
//! resampling). The MLD baseline (Sec. V-E) swaps the measurement model.
//!
//! Beyond the paper, each switchable and all off in [`FilterParams::plain`]
//! (the preset [`FilterParams::adaptive`] turns them all on):
//!
//! - the mapped-area prior (`area`): global draws only where the map says
//!   the robot can be, zero weight outside;
//! - resets (sensor resetting / Mixture MCL, `proposal`): the prior of a
//!   frame is `(1 - eps) bel(x) + eps u(x)` ("the robot could be anywhere",
//!   `u` uniform over the mapped area). A fraction `phi` of the particles is
//!   redrawn before the update, from the detection-driven proposal
//!   `q(x | Z)` (mixed with `u` itself, defensively, so it covers every
//!   pose) with importance weight `eps / n_q * u(x) / mix(x)` (or from `u`
//!   alone, weight `eps / n_q`, without proposals or detections); the rest
//!   keep `(1 - eps)` of the mass, so the filter estimates that posterior
//!   consistently whatever `phi` is: many draws (`phi`) can explore while
//!   the prior mass (`eps`) stays small. `eps` is the proposal's
//!   `kidnap_prior` (0.001), its `lost_prior` (0.05) while the filter
//!   reports itself lost, or augmented MCL's value when larger
//!   (Probabilistic Robotics Table 8.3: `1 - exp(min(0, w_fast - w_slow +
//!   dead band))` from the likelihood trend of `status`, geometric averages
//!   relative to the all-clutter likelihood, capped per frame); `phi` is
//!   larger while searching (a global start, or uncertain again after
//!   converging) and while lost (`reset_mass`). At the first frame of
//!   a global start the prior is the uniform cloud itself, so `eps = phi` is
//!   exact there;
//! - the rival hypothesis (`rival`): with a map that states errors, once
//!   converged, "the robot is elsewhere" is a particle set of its own
//!   beside the belief (a two-component mixture particle filter), whose
//!   odds to the belief follow a change-point recursion with a small
//!   kidnapping hazard; it takes the belief's place when the odds pass
//!   20 to 1, and the belief itself redraws nothing meanwhile;
//! - KLD-adaptive particle counts at resampling (`kld`, Fox 2003), once
//!   the filter reports itself converged (the full budget while searching);
//! - the predictive check (`check`): once the filter has converged, each
//!   frame's detections are compared with what the belief predicts; the
//!   accumulated shortfall reports the filter lost (and so raises `eps` and
//!   `phi` to their lost values);
//! - the lost / converged indicator (`status`), always computed (without
//!   the check from the fit trend and the cloud's concentration alone).
//!
//! Also beyond the paper, and off in every preset: a tempered search
//! (`search_tempering`). From a global start and until the filter first
//! reports itself converged, the weights are multiplied by `p(Z | x)^beta`
//! instead of `p(Z | x)`: the power posterior of annealed importance
//! sampling (Neal 2001), held at one temperature. A few thousand particles
//! spread over the whole map otherwise give all the weight to the
//! best-fitting few wrong modes before the evidence separates them from the
//! truth, and resampling loses the truth's neighbourhood. It is the wider
//! belief of weaker evidence, an approximation the filter leaves at its
//! first convergence (from then on every frame counts in full; never, for
//! a global start that never converges). The reported
//! `log_mean_likelihood` and the status fit take this frame's likelihood
//! untempered, under weights that the earlier tempered frames shaped.
//!
//! No I/O here: the filter takes motion and prepared detections and returns
//! a [`StepReport`]. Randomness comes from `crate::rng` streams keyed by
//! (seed, frame, particle index); sums run in particle order and maxima break
//! ties by a fixed key, so a fixed seed gives bit-identical results with any
//! number of threads.

pub mod area;
pub mod check;
pub mod estimate;
pub mod kld;
mod params;
mod predict;
pub mod proposal;
mod resample;
pub mod rival;
pub mod status;
mod update;

use std::time::Instant;

use rand::Rng;

pub use area::MappedArea;
pub use check::PredictiveCheck;
pub use estimate::{Estimate, PointEstimate};
pub use kld::KldSampling;
pub use params::{
    Association, AugmentedMcl, DEFAULT_PARTICLES, FilterParams, Init, Initialisation, Preset, REFERENCE_PARTICLES,
    Technique,
};
pub use proposal::{DetectionProposal, ProposalDensity};
pub use rival::{RELOCATION_M, RivalParams, RivalReport};
pub use status::{Localization, StatusParams, StatusTracker};

use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::LikelihoodError;
#[cfg(test)]
use crate::likelihood::reference::log_sum_exp;
use crate::map::{LandmarkGrid, SemanticMap};
use crate::model::{PreparedDetections, SensorModel};
use crate::motion::RelativeMotion;
use crate::rng::{Purpose, stream};

/// Errors of the filter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("invalid filter parameter: {0}")]
    InvalidParams(String),
    #[error("the map has no landmarks")]
    EmptyMap,
    #[error("motion {0:?} is not finite")]
    InvalidMotion(RelativeMotion),
    #[error(transparent)]
    Likelihood(#[from] LikelihoodError),
}

/// What one filter step did.
#[derive(Clone, Debug, PartialEq)]
pub struct StepReport {
    /// Camera frame index (1 for the first step).
    pub frame: u64,
    /// Estimate after the measurement update (before resampling).
    pub estimate: Estimate,
    /// `ln` of the weighted mean likelihood `sum_k w_k p(Z | x_k)` of this frame.
    pub log_mean_likelihood: f64,
    /// Every particle had zero (or NaN) likelihood: the weights were kept as
    /// they were before this update (the frame carried no usable information).
    pub degenerate: bool,
    pub resampled: bool,
    /// Fraction `phi` of the particles redrawn this frame, and the prior mass
    /// `eps` they stand for (the "could be anywhere" part of the prior).
    pub reset_fraction: f64,
    pub reset_mass: f64,
    /// Exponent of this frame's likelihood in the weights (`search_tempering`
    /// while a global start searches, else 1).
    pub tempering: f64,
    pub injected: usize,
    /// Whether the redrawn particles came from the detection-driven proposal (else uniform).
    pub from_proposal: bool,
    /// Particles after this step (KLD sampling changes the count when resampling).
    pub particles: usize,
    /// `ln` of the frame's mean likelihood relative to the all-clutter
    /// likelihood (the fit `status` averages; `None` without clutter).
    pub fit_nats: Option<f64>,
    /// Short- minus long-term average of the fit (nats).
    pub trend_nats: f64,
    /// The predictive check's residual of this frame (`None` when it did
    /// not run: no check, or the filter had never converged before it).
    pub residual: Option<check::Residual>,
    /// The check's accumulated shortfall (CUSUM), evidence that the
    /// detections contradict the belief.
    pub lost_evidence: f64,
    /// The filter's self-assessment after this frame.
    pub status: Localization,
    /// The assessment before this frame, when this frame changed it.
    pub status_changed_from: Option<Localization>,
    /// The rival hypothesis's odds and whether it took over (`rival`; `None` while it does not run).
    pub rival: Option<RivalReport>,
    pub predict_ms: f64,
    pub update_ms: f64,
    pub resample_ms: f64,
}

fn check_motion(m: &RelativeMotion) -> Result<(), FilterError> {
    if m.rot1.is_finite() && m.trans.is_finite() && m.rot2.is_finite() {
        Ok(())
    } else {
        Err(FilterError::InvalidMotion(*m))
    }
}

/// The particle filter. Particles are poses with log-weights (normalised
/// after every update, so `sum exp(log_weight) = 1`).
#[derive(Clone, Debug)]
pub struct ParticleFilter {
    params: FilterParams,
    model: SensorModel,
    map: SemanticMap,
    grid: LandmarkGrid,
    area: MappedArea,
    poses: Vec<Pose2>,
    log_weights: Vec<f64>,
    frame: u64,
    global_start: bool,
    tracker: StatusTracker,
    /// Redraw fraction and prior mass for the next frame.
    next_reset: (f64, f64),
    /// Whether the rival hypothesis runs (`params.rival`, with a map that states errors).
    rival_on: bool,
    rival: Option<rival::Rival>,
}

impl ParticleFilter {
    /// A filter over `map`, initialised by `init`.
    pub fn new(
        params: FilterParams,
        model: SensorModel,
        map: SemanticMap,
        init: Initialisation,
    ) -> Result<Self, FilterError> {
        if params.particles == 0 {
            return Err(FilterError::InvalidParams("particles must be at least 1".into()));
        }
        if !(params.resample_threshold >= 0.0 && params.resample_threshold <= 1.0) {
            return Err(FilterError::InvalidParams(format!(
                "resample_threshold = {} must be in [0, 1]",
                params.resample_threshold
            )));
        }
        for noise in std::iter::once(&params.motion_noise).chain(&params.search_motion_noise) {
            noise.validate().map_err(|e| FilterError::InvalidParams(e.to_string()))?;
        }
        params.likelihood.validate()?;
        if let Some(a) = params.augmented
            && !((0.0..=1.0).contains(&a.max_injection) && (0.0..=1.0).contains(&a.min_injection))
        {
            return Err(FilterError::InvalidParams(format!(
                "augmented MCL needs max_injection and min_injection in [0, 1], got {a:?}"
            )));
        }
        params.status.validate()?;
        params.proposal.map_or(Ok(()), |p| p.validate())?;
        params.kld.map_or(Ok(()), |k| k.validate())?;
        params.rival.map_or(Ok(()), |r| r.validate())?;
        if let Some(beta) = params.search_tempering
            && !(beta > 0.0 && beta <= 1.0)
        {
            return Err(FilterError::InvalidParams(format!("search_tempering = {beta} must be in (0, 1]")));
        }
        if map.classes() != model.classes() {
            return Err(FilterError::InvalidParams(format!(
                "the map's classes {:?} differ from the sensor model's {:?}",
                map.classes(),
                model.classes()
            )));
        }
        if map.landmarks().is_empty() {
            return Err(FilterError::EmptyMap);
        }
        let map = if params.map_exact { map.with_uncertainty(crate::map::LandmarkUncertainty::EXACT) } else { map };
        let (mut lo, mut hi) = map.robot_bounds().ok_or(FilterError::EmptyMap)?;
        // Without declared bounds, landmarks on a line (doors along one wall)
        // give a degenerate box: widen any side shorter than the detection
        // range to that range. Declared bounds are where the robot can be.
        if map.declared_bounds().is_none() {
            let range = model.params().detection.max_range_m;
            for k in 0..2 {
                let short = range - (hi[k] - lo[k]);
                if short > 0.0 {
                    lo[k] -= 0.5 * short;
                    hi[k] += 0.5 * short;
                }
            }
        }
        let area = MappedArea::new(&map, lo, hi, params.area_prior)?;
        let grid = LandmarkGrid::new(&map, model.params().detection.max_range_m);
        let n = params.particles;
        let rival_on = params.rival.is_some() && !map.is_exact();
        let mut filter = Self {
            params,
            model,
            map,
            grid,
            area,
            poses: Vec::new(),
            log_weights: vec![-(n as f64).ln(); n],
            frame: 0,
            global_start: matches!(init, Initialisation::Global),
            tracker: StatusTracker::default(),
            next_reset: (0.0, 0.0),
            rival_on,
            rival: None,
        };
        filter.poses = match init {
            Initialisation::Global => {
                (0..n).map(|k| filter.area.draw(&mut stream(params.seed, 0, Purpose::Init, k as u64))).collect()
            }
            Initialisation::Local { pose, max_position_error_m: r, max_heading_error_rad: h } => {
                if !(pose.is_finite() && r.is_finite() && r >= 0.0 && h.is_finite() && h >= 0.0) {
                    return Err(FilterError::InvalidParams(format!(
                        "local initialisation around {pose:?} with spread {r} m, {h} rad"
                    )));
                }
                if filter.outside(&pose) {
                    return Err(FilterError::InvalidParams(format!(
                        "local initialisation around ({:.2}, {:.2}), outside the map's declared bounds / free space (the mapped-area prior gives it zero weight)",
                        pose.x, pose.y
                    )));
                }
                (0..n)
                    .map(|k| {
                        let mut rng = stream(params.seed, 0, Purpose::Init, k as u64);
                        let (rad, ang): (f64, f64) =
                            (r * rng.random::<f64>().sqrt(), rng.random_range(0.0..std::f64::consts::TAU));
                        let dh = if h > 0.0 { rng.random_range(-h..=h) } else { 0.0 };
                        let (sin, cos) = crate::math::sin_cos(ang);
                        Pose2::new(pose.x + rad * cos, pose.y + rad * sin, wrap_angle(pose.theta + dh))
                    })
                    .collect()
            }
        };
        if filter.global_start {
            // The first frame's prior is the uniform cloud itself: any part of
            // it may be redrawn from the proposal with its mass (exact).
            let phi = filter.params.proposal.map_or(0.0, |p| p.startup_fraction);
            filter.next_reset = (phi, phi);
        }
        Ok(filter)
    }

    /// The area global draws come from.
    pub fn area(&self) -> &MappedArea {
        &self.area
    }

    /// The filter's current self-assessment.
    pub fn status(&self) -> Localization {
        self.tracker.status()
    }

    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    pub fn model(&self) -> &SensorModel {
        &self.model
    }

    pub fn map(&self) -> &SemanticMap {
        &self.map
    }

    pub fn poses(&self) -> &[Pose2] {
        &self.poses
    }

    /// Normalised log-weights, one per particle.
    pub fn log_weights(&self) -> &[f64] {
        &self.log_weights
    }

    /// Normalised weights, one per particle.
    pub fn weights(&self) -> Vec<f64> {
        weights_of(&self.log_weights)
    }

    /// The current estimate (weighted mean, covariance, robust mode, ESS).
    pub fn estimate(&self) -> Estimate {
        estimate::estimate(&self.poses, &self.weights()).reporting(self.params.estimate)
    }

    /// One camera frame of Algorithm 1: predict with `motion` (odometry since
    /// the last frame), update with `detections`, resample when needed. On
    /// error the filter is left exactly as it was.
    pub fn step(
        &mut self,
        motion: &RelativeMotion,
        detections: &PreparedDetections,
    ) -> Result<StepReport, FilterError> {
        self.step_observed(motion, detections, |_, _| {})
    }

    /// As [`Self::step`], showing `observe` the particles and their
    /// normalised log-weights after the update and before resampling (what a
    /// viewer wants to draw: resampling makes the weights uniform).
    pub fn step_observed(
        &mut self,
        motion: &RelativeMotion,
        detections: &PreparedDetections,
        observe: impl FnOnce(&[Pose2], &[f64]),
    ) -> Result<StepReport, FilterError> {
        check_motion(motion)?;
        let frame = self.frame + 1;
        let t0 = Instant::now();
        // While the rival runs it is the search: the belief redraws nothing.
        let (reset_fraction, reset_mass) = if self.rival_runs() { (0.0, 0.0) } else { self.next_reset };
        let redraw = if reset_mass > 0.0 { reset_fraction } else { 0.0 };
        let (mut poses, chosen) = self.predicted(motion, frame, redraw);
        let mut log_weights = self.log_weights.clone();
        let (reset_mask, from_proposal) =
            self.reset(frame, Purpose::Reset, chosen, reset_mass, &mut poses, &mut log_weights, detections);
        let injected = reset_mask.as_ref().map_or(0, |m| m.iter().filter(|c| **c).count());
        let t1 = Instant::now();
        // The estimate's index needs only the poses: built beside the likelihoods.
        let (lls, index) = rayon::join(|| self.likelihoods(&poses, detections), || estimate::CloudIndex::new(&poses));
        let lls = lls?;
        let rival_draft = self.rival_draft(motion, frame, detections)?;
        let tempering = self.tempering();
        let (index, index_after_rival) = if rival_draft.is_none() { (Some(index), None) } else { (None, Some(index)) };
        // The predictive check and the weights' update with the estimates
        // share nothing but their inputs: side by side. (A rival that may
        // take over comes between the update and the estimates.)
        let (residual, (update, early)) = rayon::join(
            || self.predictive_residual(frame, &poses, &log_weights, reset_mask.as_deref(), &lls, detections.len()),
            || {
                let update = update::applied(&log_weights, &lls, tempering.unwrap_or(1.0));
                let early = index.map(|index| {
                    let weights = weights_of(&update.0);
                    let estimates = self.estimates(&index.of(&poses), &weights, reset_mask.as_deref());
                    (weights, estimates)
                });
                (update, early)
            },
        );
        let (log_weights, log_mean_likelihood, degenerate) = update;
        self.frame = frame;
        self.poses = poses;
        self.log_weights = log_weights;
        let rival = rival_draft.map(|d| self.rival_commit(d, frame, log_mean_likelihood));
        let (weights, (estimate, carried)) = early.unwrap_or_else(|| {
            let weights = self.weights();
            // A rival that took over brought its own poses.
            let cloud = match index_after_rival {
                Some(index) if !rival.as_ref().is_some_and(|r| r.took_over) => index.of(&self.poses),
                _ => estimate::Cloud::new(&self.poses),
            };
            let estimates = self.estimates(&cloud, &weights, reset_mask.as_deref());
            (weights, estimates)
        });
        let t2 = Instant::now();
        // Not timed: the observer's work is not the filter's.
        observe(&self.poses, &self.log_weights);
        let t2_resample = Instant::now();
        let fit_nats = self.fit(log_mean_likelihood, degenerate, detections);
        let before = self.tracker.status();
        let mut status = self.tracker.observe(
            &self.params.status,
            fit_nats,
            residual.as_ref(),
            carried.as_ref().filter(|e| e.cluster_weight.is_finite()).unwrap_or(&estimate),
        );
        if let Some(r) = rival.filter(|r| r.took_over) {
            status = self.tracker.rival_took_over(r.moved_m >= rival::RELOCATION_M);
        }
        self.next_reset = self.reset_mass(status);
        let resampled = self.resample_if_needed(&weights, estimate.ess);
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(StepReport {
            frame: self.frame,
            estimate,
            log_mean_likelihood,
            degenerate,
            resampled,
            reset_fraction,
            reset_mass,
            tempering: tempering.unwrap_or(1.0),
            injected,
            from_proposal,
            particles: self.poses.len(),
            fit_nats,
            trend_nats: self.tracker.trend(),
            residual,
            lost_evidence: self.tracker.evidence(),
            status,
            status_changed_from: (status != before).then_some(before),
            rival,
            predict_ms: ms(t0, t1),
            update_ms: ms(t1, t2),
            resample_ms: ms(t2_resample, t3),
        })
    }

    /// The estimate of the cloud with `weights` and, side by side (each on
    /// one thread below a few thousand cells), the concentration of the
    /// belief carried over, without this frame's resets (`reset_mask`):
    /// their mass is the prior's "anywhere" part, not the filter's belief.
    fn estimates(
        &self,
        cloud: &estimate::Cloud,
        weights: &[f64],
        reset_mask: Option<&[bool]>,
    ) -> (Estimate, Option<Estimate>) {
        rayon::join(
            || cloud.estimate(weights).reporting(self.params.estimate),
            || {
                reset_mask.map(|mask| {
                    let w: Vec<f64> = weights.iter().zip(mask).map(|(w, c)| if *c { 0.0 } else { *w }).collect();
                    let total: f64 = w.iter().sum();
                    cloud.estimate(&w.iter().map(|x| x / total).collect::<Vec<_>>())
                })
            },
        )
    }

    /// Whether the mapped-area prior (when on) gives `pose` zero weight.
    fn outside(&self, pose: &Pose2) -> bool {
        self.params.area_prior && !self.area.contains([pose.x, pose.y])
    }
}

/// The weights of `log_weights`: `exp` of each (`math::exp_in_place`).
fn weights_of(log_weights: &[f64]) -> Vec<f64> {
    let mut w = log_weights.to_vec();
    crate::math::exp_in_place(&mut w);
    w
}

#[cfg(test)]
mod tests;
