//! The set-based particle filter, paper Algorithm 1: for each particle draw
//! `x_k' ~ p_f(. | x_k, u)` (motion model), set `w_k' = w_k p(Z | Y_d(x_k'), x_k')`
//! (the set likelihood, eq. (8)), normalise, and resample when the effective
//! sample size falls below a fraction of the particle count (systematic
//! resampling). The MLD baseline (Sec. V-E) swaps the measurement model.
//!
//! Beyond the paper, switchable and off in [`FilterParams::plain`]:
//! augmented MCL (Probabilistic Robotics Table 8.3): short- and long-term
//! averages of the measurement likelihood, and random particles from the
//! prior in proportion to `max(0, 1 - w_fast / w_slow)` when the short-term
//! average drops, for recovery from a wrong convergence (kidnapping). Three
//! changes for a 1 Hz camera with a handful of detections: the likelihood is
//! taken relative to the all-clutter likelihood of the same detections (eq.
//! (5)), the averages are of its logarithm (geometric), and a dead band and a
//! per-frame cap keep normal frame-to-frame noise from injecting.
//!
//! No I/O here: the filter takes motion and prepared detections and returns
//! a [`StepReport`]. Randomness comes from `crate::rng` streams keyed by
//! (seed, frame, particle index); reductions run in particle order, so a
//! fixed seed gives bit-identical results with any number of threads.

pub mod estimate;

use std::time::Instant;

use rand::Rng;
use rayon::prelude::*;

pub use estimate::Estimate;

use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::reference::log_sum_exp;
use crate::likelihood::{LikelihoodConfig, LikelihoodError, Scratch, mld_log_likelihood, set_log_likelihood_among};
use crate::map::{LandmarkGrid, SemanticMap};
use crate::model::{PreparedDetections, SensorModel};
use crate::motion::{OdometryNoise, RelativeMotion};
use crate::rng::{Purpose, stream};

/// How detections are associated with map objects.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Association {
    /// Random finite sets: the permanent likelihood of eq. (8) (the paper's method).
    #[default]
    Rfs,
    /// Maximum-likelihood data association, detection by detection (the paper's baseline).
    Mld,
}

/// Where the particles start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Initialisation {
    /// Uniform over the map's bounds with uniform heading (Table I, "G").
    Global,
    /// Uniform in a disc around `pose` and a heading interval around its heading
    /// (Table I, "L": errors up to 1 m and 30 deg).
    Local { pose: Pose2, max_position_error_m: f64, max_heading_error_rad: f64 },
}

impl Initialisation {
    /// Local initialisation with the paper's spread (1 m, 30 deg).
    pub fn local(pose: Pose2) -> Self {
        Self::Local { pose, max_position_error_m: 1.0, max_heading_error_rad: 30f64.to_radians() }
    }
}

/// Augmented MCL (Probabilistic Robotics Table 8.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AugmentedMcl {
    /// Decay of the long-term likelihood average (book: `0 <= alpha_slow << alpha_fast`). Default 0.02 per camera frame.
    pub alpha_slow: f64,
    /// Decay of the short-term average. Default 0.2 per camera frame.
    pub alpha_fast: f64,
    /// Largest fraction of the particles replaced in one frame (beyond the
    /// book, default 0.1): one bad frame must not wipe a converged cloud.
    pub max_injection: f64,
    /// Drop of the short-term below the long-term average (nats) tolerated
    /// before injecting (beyond the book, default 2): a camera frame has few
    /// detections, so its likelihood fluctuates by a few nats while tracking.
    pub dead_band_nats: f64,
    /// Fraction of particles replaced every frame regardless (the "random
    /// particles" of Probabilistic Robotics Sec. 8.3.3; default 0.02): with
    /// a few detections per frame a wrong mode can explain them about as well
    /// as the truth, so the averages alone may never see the drop.
    pub min_injection: f64,
}

impl Default for AugmentedMcl {
    fn default() -> Self {
        Self { alpha_slow: 0.02, alpha_fast: 0.2, max_injection: 0.1, dead_band_nats: 2.0, min_injection: 0.02 }
    }
}

/// Filter settings. `Default` is [`FilterParams::plain`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterParams {
    /// Number of particles (paper, Table I: 0.5K to 100K).
    pub particles: usize,
    /// Resample when ESS < this fraction of the particle count (default 0.5).
    pub resample_threshold: f64,
    pub association: Association,
    pub likelihood: LikelihoodConfig,
    pub motion_noise: OdometryNoise,
    /// Augmented MCL random injection; `None` in the plain preset.
    pub augmented: Option<AugmentedMcl>,
    /// The one seed of the run.
    pub seed: u64,
}

impl FilterParams {
    /// The paper's Algorithm 1: RFS likelihood, systematic resampling at ESS < N/2, nothing else.
    pub fn plain(particles: usize) -> Self {
        Self {
            particles,
            resample_threshold: 0.5,
            association: Association::Rfs,
            likelihood: LikelihoodConfig::default(),
            motion_noise: OdometryNoise::default(),
            augmented: None,
            seed: 0,
        }
    }

    /// The plain filter plus augmented-MCL recovery.
    pub fn with_recovery(particles: usize) -> Self {
        Self { augmented: Some(AugmentedMcl::default()), ..Self::plain(particles) }
    }
}

impl Default for FilterParams {
    fn default() -> Self {
        Self::plain(5000)
    }
}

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
    /// Particles replaced by draws from the prior (augmented MCL).
    pub injected: usize,
    pub predict_ms: f64,
    pub update_ms: f64,
    pub resample_ms: f64,
}

fn check_motion(m: &RelativeMotion) -> Result<(), FilterError> {
    if m.rot1.is_finite() && m.trans.is_finite() && m.rot2.is_finite() { Ok(()) } else { Err(FilterError::InvalidMotion(*m)) }
}

/// The particle filter. Particles are poses with log-weights (normalised
/// after every update, so `sum exp(log_weight) = 1`).
#[derive(Clone, Debug)]
pub struct ParticleFilter {
    params: FilterParams,
    model: SensorModel,
    map: SemanticMap,
    grid: LandmarkGrid,
    bounds: ([f64; 2], [f64; 2]),
    poses: Vec<Pose2>,
    log_weights: Vec<f64>,
    frame: u64,
    /// Augmented MCL's long- and short-term averages of ln(likelihood / clutter-only likelihood).
    w_slow: f64,
    w_fast: f64,
}

impl ParticleFilter {
    /// A filter over `map`, initialised by `init`.
    pub fn new(params: FilterParams, model: SensorModel, map: SemanticMap, init: Initialisation) -> Result<Self, FilterError> {
        if params.particles == 0 {
            return Err(FilterError::InvalidParams("particles must be at least 1".into()));
        }
        if !(params.resample_threshold >= 0.0 && params.resample_threshold <= 1.0) {
            return Err(FilterError::InvalidParams(format!("resample_threshold = {} must be in [0, 1]", params.resample_threshold)));
        }
        params.motion_noise.validate().map_err(FilterError::InvalidParams)?;
        params.likelihood.validate()?;
        if let Some(a) = params.augmented {
            let ok = (0.0..=1.0).contains(&a.alpha_slow)
                && (0.0..=1.0).contains(&a.alpha_fast)
                && a.alpha_slow <= a.alpha_fast
                && (0.0..=1.0).contains(&a.max_injection)
                && (0.0..=1.0).contains(&a.min_injection)
                && a.dead_band_nats.is_finite()
                && a.dead_band_nats >= 0.0;
            if !ok {
                return Err(FilterError::InvalidParams(format!(
                    "augmented MCL needs 0 <= alpha_slow <= alpha_fast <= 1 and max_injection and min_injection in [0, 1] and dead_band_nats >= 0, got {a:?}"
                )));
            }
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
        let bounds = (lo, hi);
        let grid = LandmarkGrid::new(&map, model.params().detection.max_range_m);
        let n = params.particles;
        let mut filter = Self {
            params,
            model,
            map,
            grid,
            bounds,
            poses: Vec::new(),
            log_weights: vec![-(n as f64).ln(); n],
            frame: 0,
            w_slow: 0.0,
            w_fast: 0.0,
        };
        filter.poses = match init {
            Initialisation::Global => (0..n).map(|k| filter.draw_prior(Purpose::Init, 0, k)).collect(),
            Initialisation::Local { pose, max_position_error_m: r, max_heading_error_rad: h } => {
                if !(pose.is_finite() && r.is_finite() && r >= 0.0 && h.is_finite() && h >= 0.0) {
                    return Err(FilterError::InvalidParams(format!("local initialisation around {pose:?} with spread {r} m, {h} rad")));
                }
                (0..n)
                    .map(|k| {
                        let mut rng = stream(params.seed, 0, Purpose::Init, k as u64);
                        let (rad, ang): (f64, f64) = (r * rng.random::<f64>().sqrt(), rng.random_range(0.0..std::f64::consts::TAU));
                        let dh = if h > 0.0 { rng.random_range(-h..=h) } else { 0.0 };
                        Pose2::new(pose.x + rad * ang.cos(), pose.y + rad * ang.sin(), wrap_angle(pose.theta + dh))
                    })
                    .collect()
            }
        };
        Ok(filter)
    }

    /// A pose uniform over the map's bounds with uniform heading.
    fn draw_prior(&self, purpose: Purpose, frame: u64, k: usize) -> Pose2 {
        let mut rng = stream(self.params.seed, frame, purpose, k as u64);
        let ([x0, y0], [x1, y1]) = self.bounds;
        let x = if x1 > x0 { rng.random_range(x0..x1) } else { x0 };
        let y = if y1 > y0 { rng.random_range(y0..y1) } else { y0 };
        Pose2::new(x, y, rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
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
        self.log_weights.iter().map(|l| l.exp()).collect()
    }

    /// The current estimate (weighted mean, covariance, robust mode, ESS).
    pub fn estimate(&self) -> Estimate {
        estimate::estimate(&self.poses, &self.weights())
    }

    /// One camera frame of Algorithm 1: predict with `motion` (odometry since
    /// the last frame), update with `detections`, resample when needed. On
    /// error the filter is left exactly as it was.
    pub fn step(&mut self, motion: &RelativeMotion, detections: &PreparedDetections) -> Result<StepReport, FilterError> {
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
        let poses = self.predicted(motion, frame);
        let t1 = Instant::now();
        let lls = self.likelihoods(&poses, detections)?;
        self.frame = frame;
        self.poses = poses;
        let (log_mean_likelihood, degenerate) = self.apply_likelihoods(&lls);
        let weights = self.weights();
        let estimate = estimate::estimate(&self.poses, &weights);
        let t2 = Instant::now();
        // Not timed: the observer's work is not the filter's.
        observe(&self.poses, &self.log_weights);
        let t2_resample = Instant::now();
        let log_clutter_only = -self.model.clutter_rate()
            + detections.len() as f64 * (self.model.clutter_rate() * self.model.clutter_density()).ln();
        let (resampled, injected) = self.resample_if_needed(&weights, log_mean_likelihood, log_clutter_only, degenerate, estimate.ess);
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(StepReport {
            frame: self.frame,
            estimate,
            log_mean_likelihood,
            degenerate,
            resampled,
            injected,
            predict_ms: ms(t0, t1),
            update_ms: ms(t1, t2),
            resample_ms: ms(t2_resample, t3),
        })
    }

    /// The particles moved by one noisy sample of the motion model each
    /// (stream `(seed, frame, Motion, k)`).
    fn predicted(&self, motion: &RelativeMotion, frame: u64) -> Vec<Pose2> {
        let seed = self.params.seed;
        let sigmas = self.params.motion_noise.sigmas(motion);
        self.poses
            .par_iter()
            .enumerate()
            .map(|(k, pose)| {
                let mut rng = stream(seed, frame, Purpose::Motion, k as u64);
                OdometryNoise::sample_with_sigmas(motion, sigmas, &mut rng).apply(pose)
            })
            .collect()
    }

    /// `ln p(Z | x_k)` for every pose (RFS or MLD), in parallel, in particle order.
    fn likelihoods(&self, poses: &[Pose2], detections: &PreparedDetections) -> Result<Vec<f64>, FilterError> {
        let (model, map, grid, cfg, assoc) = (&self.model, &self.map, &self.grid, &self.params.likelihood, self.params.association);
        let lls = poses
            .par_iter()
            .map_init(
                || (Scratch::default(), Vec::new()),
                |(scratch, candidates), pose| -> Result<f64, LikelihoodError> {
                    grid.candidates([pose.x, pose.y], candidates);
                    Ok(match assoc {
                        Association::Rfs => set_log_likelihood_among(model, pose, map.landmarks(), candidates, detections, cfg, scratch)?.log_likelihood,
                        Association::Mld => {
                            model.association_terms_among(pose, map.landmarks(), candidates, detections, &mut scratch.terms)?;
                            mld_log_likelihood(&scratch.terms)
                        }
                    })
                },
            )
            .collect::<Result<_, _>>()?;
        Ok(lls)
    }

    /// Multiplies each weight by its likelihood and normalises in log space.
    /// Returns `ln sum_k w_k p(Z | x_k)` and whether no particle had a
    /// positive likelihood, in which case the weights stay as they were.
    fn apply_likelihoods(&mut self, lls: &[f64]) -> (f64, bool) {
        let updated: Vec<f64> =
            self.log_weights.iter().zip(lls).map(|(lw, ll)| if ll.is_nan() { f64::NEG_INFINITY } else { lw + ll }).collect();
        let log_norm = log_sum_exp(&updated);
        if !log_norm.is_finite() {
            return (f64::NEG_INFINITY, true);
        }
        self.log_weights = updated.into_iter().map(|w| w - log_norm).collect();
        (log_norm, false)
    }

    /// Measurement update alone (no motion, no resampling): multiplies each
    /// weight by the likelihood of `detections` and normalises. Returns
    /// `ln sum_k w_k p(Z | x_k)` and whether the weights had to be kept
    /// because every likelihood was zero.
    pub fn update(&mut self, detections: &PreparedDetections) -> Result<(f64, bool), FilterError> {
        let lls = self.likelihoods(&self.poses, detections)?;
        Ok(self.apply_likelihoods(&lls))
    }

    /// Systematic resampling when ESS is low, with augmented-MCL injection.
    ///
    /// The likelihood averages of augmented MCL are taken relative to
    /// `log_clutter_only`, the likelihood of the same detections as pure
    /// clutter (eq. (5)): raw set likelihoods shrink with every detection, so
    /// their averages would track the detection count, not the fit.
    fn resample_if_needed(&mut self, weights: &[f64], log_mean_likelihood: f64, log_clutter_only: f64, degenerate: bool, ess: f64) -> (bool, usize) {
        let n = self.poses.len();
        let mut inject_p = 0.0;
        if let Some(a) = self.params.augmented {
            // ln of the frame's mean likelihood relative to "all clutter"; a
            // degenerate frame (nothing explains the detections) counts as -50
            // nats. Without clutter (lambda = 0) the reference is undefined and
            // the averages are left alone.
            let fit = if degenerate { -50.0 } else { (log_mean_likelihood - log_clutter_only).max(-50.0) };
            if !fit.is_finite() {
            } else if self.frame == 1 {
                (self.w_slow, self.w_fast) = (fit, fit);
            } else {
                self.w_slow += a.alpha_slow * (fit - self.w_slow);
                self.w_fast += a.alpha_fast * (fit - self.w_fast);
            }
            let drop = self.w_fast - self.w_slow + a.dead_band_nats;
            inject_p = (1.0 - drop.min(0.0).exp()).clamp(a.min_injection, a.max_injection.max(a.min_injection));
        }
        if ess >= self.params.resample_threshold * n as f64 && inject_p == 0.0 {
            return (false, 0);
        }
        let mut rng = stream(self.params.seed, self.frame, Purpose::Resample, 0);
        let step = 1.0 / n as f64;
        let mut u = rng.random::<f64>() * step;
        let mut cumulative = weights[0];
        let mut i = 0;
        let mut next = Vec::with_capacity(n);
        let mut injected = 0;
        for k in 0..n {
            while u > cumulative && i + 1 < n {
                i += 1;
                cumulative += weights[i];
            }
            if inject_p > 0.0 && stream(self.params.seed, self.frame, Purpose::Inject, k as u64).random::<f64>() < inject_p {
                next.push(self.draw_prior(Purpose::Inject, self.frame, k + n));
                injected += 1;
            } else {
                next.push(self.poses[i]);
            }
            u += step;
        }
        self.poses = next;
        let uniform = -(n as f64).ln();
        self.log_weights.iter_mut().for_each(|w| *w = uniform);
        (true, injected)
    }
}

#[cfg(test)]
mod tests;
