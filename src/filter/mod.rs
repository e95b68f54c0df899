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
pub mod proposal;
pub mod status;

use std::time::Instant;

use rand::Rng;
use rayon::prelude::*;

pub use area::MappedArea;
pub use check::PredictiveCheck;
pub use estimate::{Estimate, PointEstimate};
pub use kld::KldSampling;
pub use proposal::{DetectionProposal, ProposalDensity};
pub use status::{Localization, StatusParams, StatusTracker};

use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::reference::log_sum_exp;
use crate::likelihood::{LikelihoodConfig, LikelihoodError, Scratch, mld_log_likelihood};
use crate::map::{LandmarkGrid, SemanticMap};
use crate::model::{InView, PreparedDetections, SensorModel, sample_detections};
use crate::motion::{DistanceHeadingNoise, MotionNoise, OdometryNoise, RelativeMotion};
use crate::rng::{Purpose, stream};

/// How detections are associated with map objects (named `rfs` / `mld`:
/// `crate::choice`). Ordered as Table I lists them, MLD first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Association {
    /// Maximum-likelihood data association, detection by detection (the paper's baseline).
    Mld,
    /// Random finite sets: the permanent likelihood of eq. (8) (the paper's method).
    #[default]
    Rfs,
}

/// Where the particles start, as a choice (named `global` / `local`:
/// `crate::choice`); [`Initialisation`] carries the local start's pose.
/// Ordered as Table I lists them, local first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Init {
    /// Around a known pose (Table I, "L").
    Local,
    /// Anywhere in the map (Table I, "G").
    #[default]
    Global,
}

/// The filter presets (named `adaptive` / `plain` / `recovery`:
/// `crate::choice`); [`Preset::params`] is the one mapping to settings.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Preset {
    /// semloc's default: Algorithm 1 plus the mapped-area prior, detection-driven resets, augmented MCL, KLD sampling and the predictive check.
    #[default]
    Adaptive,
    /// The paper's Algorithm 1.
    Plain,
    /// Algorithm 1 plus augmented-MCL recovery with uniform resets (Probabilistic Robotics Table 8.3).
    Recovery,
    /// A plain reference implementation of the paper ([`FilterParams::reference`]).
    Reference,
}

impl Preset {
    /// The preset's settings with at most `particles` particles.
    pub fn params(self, particles: usize) -> FilterParams {
        match self {
            Preset::Adaptive => FilterParams::adaptive(particles),
            Preset::Plain => FilterParams::plain(particles),
            Preset::Recovery => FilterParams::with_recovery(particles),
            Preset::Reference => FilterParams::reference(particles),
        }
    }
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

/// Augmented MCL (Probabilistic Robotics Table 8.3): reset mass from the
/// likelihood trend of [`StatusParams`] (its `alpha_slow`, `alpha_fast`, dead band).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AugmentedMcl {
    /// Largest reset mass in one frame (beyond the book, default 0.1): one
    /// bad frame must not wipe a converged cloud.
    pub max_injection: f64,
    /// Reset mass every frame regardless (the "random particles" of
    /// Probabilistic Robotics Sec. 8.3.3; default 0: it is a kidnapping rate,
    /// and 0.02 per frame measurably hurt tracking; with proposals their
    /// `kidnap_prior` plays this part).
    pub min_injection: f64,
}

impl Default for AugmentedMcl {
    fn default() -> Self {
        Self { max_injection: 0.1, min_injection: 0.0 }
    }
}

/// Particles of the plain reference ([`FilterParams::reference`]), as the
/// issue that measured it ran it.
pub const REFERENCE_PARTICLES: usize = 5000;

/// Particle budget of the default filter ([`FilterParams::default`]).
pub const DEFAULT_PARTICLES: usize = 20_000;

/// Filter settings. `Default` is [`FilterParams::adaptive`] with [`DEFAULT_PARTICLES`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterParams {
    /// Number of particles (paper, Table I: 0.5K to 100K); with KLD sampling
    /// the initial count and the upper bound.
    pub particles: usize,
    /// Resample when ESS < this fraction of the particle count (default 0.5).
    pub resample_threshold: f64,
    pub association: Association,
    pub likelihood: LikelihoodConfig,
    pub motion_noise: MotionNoise,
    /// Motion noise of a global start until the filter first reports
    /// itself converged (`None`: `motion_noise` throughout). Roughening
    /// (Gordon, Salmond and Smith 1993's jittering): a cloud spread over
    /// the whole map holds too few particles near the truth to follow it
    /// with the odometry's own, tight noise. Not while lost: from a local
    /// start on fig4-realistic (seeds 1-10) that tracked worse (RMSE after
    /// convergence 0.459 m with 2 divergences, against 0.327 m and 1).
    pub search_motion_noise: Option<MotionNoise>,
    /// Apply the map's declared area (bounds, free space) as a prior.
    pub area_prior: bool,
    /// Detection-driven reset proposals (and start-up / lost reset mass).
    pub proposal: Option<DetectionProposal>,
    /// Augmented MCL reset mass from the likelihood trend.
    pub augmented: Option<AugmentedMcl>,
    /// KLD-adaptive particle count at resampling.
    pub kld: Option<KldSampling>,
    /// The lost / converged indicator (and the averages augmented MCL reads).
    pub status: StatusParams,
    /// Exponent `beta` in (0, 1] of the likelihood while a global start has
    /// not yet converged (module doc); `None` (every preset) for the exact
    /// update. For small particle budgets: with the adaptive filter at 5K
    /// particles on fig4, [`Self::SEARCH_TEMPERING`] brought the mean PE of
    /// seeds 1-50 from 1.11 m to 0.83 m (`docs/results.md`, Fig. 6), but at
    /// 20K it slowed the searches on the hallway and fig9 (see docs/filter.md, "The filter").
    pub search_tempering: Option<f64>,
    /// The point estimate reported (`StepReport::estimate.pose`).
    pub estimate: PointEstimate,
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
            motion_noise: MotionNoise::default(),
            search_motion_noise: None,
            area_prior: false,
            proposal: None,
            augmented: None,
            kld: None,
            status: StatusParams { check: None, ..StatusParams::default() },
            search_tempering: None,
            estimate: PointEstimate::Cluster,
            seed: 0,
        }
    }

    /// A plain reference implementation of the paper, as anyone would write
    /// it from the text: Algorithm 1 with eq. (8) computed exactly,
    /// systematic resampling at ESS < N/2, generous constant motion noise
    /// on distance and heading ([`DistanceHeadingNoise::REFERENCE`]: 5 % +
    /// 2 cm, 5 % + 1 deg per frame) and the weighted mean of all particles
    /// as the estimate; [`REFERENCE_PARTICLES`] is its usual count.
    pub fn reference(particles: usize) -> Self {
        Self {
            motion_noise: MotionNoise::DistanceHeading(DistanceHeadingNoise::REFERENCE),
            likelihood: LikelihoodConfig::with_method(crate::likelihood::LikelihoodMethod::Exact),
            estimate: PointEstimate::Mean,
            ..Self::plain(particles)
        }
    }

    /// The plain filter plus augmented-MCL recovery with uniform resets and
    /// the book's "random particles" (a floor of 0.02 per frame).
    pub fn with_recovery(particles: usize) -> Self {
        Self {
            augmented: Some(AugmentedMcl { min_injection: 0.02, ..AugmentedMcl::default() }),
            ..Self::plain(particles)
        }
    }

    /// The `search_tempering` exponent semloc suggests for small particle
    /// budgets. Chosen on fig4 at 5K with a first version that also gave
    /// the status the tempered evidence (scratch runs): mean PE over seeds
    /// 1-200 0.85 m at 0.5, 0.95 m at 0.7, 1.16 m untempered; seeds 1-50
    /// 0.82 m at 0.6, 1.17 m at 0.3. An exponent chosen per frame to keep
    /// the update's effective sample size (0.5-0.85 of the prior's) did
    /// worse: 1.06-1.31 m on seeds 1-50.
    pub const SEARCH_TEMPERING: f64 = 0.5;

    /// semloc's default mix: the plain filter with the mapped-area prior,
    /// detection-driven resets, augmented MCL, KLD sampling (at most
    /// `particles`) and the predictive check in its status, and the motion
    /// noise on distance and heading of [`DistanceHeadingNoise::REFERENCE`]
    /// (5 % + 2 cm, 5 % + 1 deg per frame) rather than Table 5.6's: a
    /// gyro-aided heading drifts by a fraction of a degree per second, and
    /// Table 5.6's rotation-from-translation term (wheel-only odometry) put
    /// about 4 deg of heading noise into every 0.5 m frame. That was why
    /// the default tracked worse than a plain implementation of the paper
    /// (issue "sim-to-real", docs/evaluation.md, "Sim to real": RMSE after
    /// convergence from a local start, seeds 1-5, Table 5.6 / this:
    /// hallway 0.152 / 0.110 m, fig4 0.336 / 0.176 m, office 0.241 /
    /// 0.162 m; the plain reference 0.111, 0.176, 0.151 m). A global
    /// start searches with Table 5.6's wider noise (`search_motion_noise`):
    /// seeds 1-10, converged within 60 s with / without it: fig4 9 / 7,
    /// office 9 / 8, fig4-realistic 9 / 8, office-realistic 10 / 8.
    pub fn adaptive(particles: usize) -> Self {
        let plain = Self::plain(particles);
        Self {
            motion_noise: MotionNoise::DistanceHeading(DistanceHeadingNoise::REFERENCE),
            search_motion_noise: Some(MotionNoise::RotTransRot(OdometryNoise::default())),
            status: StatusParams { check: Some(PredictiveCheck::default()), ..plain.status },
            area_prior: true,
            proposal: Some(DetectionProposal::default()),
            augmented: Some(AugmentedMcl::default()),
            kld: Some(KldSampling::default()),
            ..plain
        }
    }
}

impl Default for FilterParams {
    fn default() -> Self {
        Self::adaptive(DEFAULT_PARTICLES)
    }
}

/// The techniques beyond the paper, for switching one off (ablation; named
/// `area`, `proposal`, `augmented`, `kld`, `check`: `crate::choice`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Technique {
    AreaPrior,
    Proposal,
    Augmented,
    Kld,
    Check,
}

impl FilterParams {
    /// These settings with `technique` switched off.
    pub fn without(self, technique: Technique) -> Self {
        match technique {
            Technique::AreaPrior => Self { area_prior: false, ..self },
            Technique::Proposal => Self { proposal: None, ..self },
            Technique::Augmented => Self { augmented: None, ..self },
            Technique::Kld => Self { kld: None, ..self },
            Technique::Check => Self { status: StatusParams { check: None, ..self.status }, ..self },
        }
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
                        Pose2::new(pose.x + rad * ang.cos(), pose.y + rad * ang.sin(), wrap_angle(pose.theta + dh))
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
        self.log_weights.iter().map(|l| l.exp()).collect()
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
        let (reset_fraction, reset_mass) = self.next_reset;
        let redraw = if reset_mass > 0.0 { reset_fraction } else { 0.0 };
        let (mut poses, chosen) = self.predicted(motion, frame, redraw);
        let mut log_weights = self.log_weights.clone();
        let (reset_mask, from_proposal) =
            self.reset(frame, chosen, reset_mass, &mut poses, &mut log_weights, detections);
        let injected = reset_mask.as_ref().map_or(0, |m| m.iter().filter(|c| **c).count());
        let t1 = Instant::now();
        let lls = self.likelihoods(&poses, detections)?;
        let residual =
            self.predictive_residual(frame, &poses, &log_weights, reset_mask.as_deref(), &lls, detections.len());
        self.frame = frame;
        self.poses = poses;
        self.log_weights = log_weights;
        let tempering = self.tempering();
        let (log_mean_likelihood, degenerate) = self.apply_likelihoods(&lls, tempering.unwrap_or(1.0));
        let weights = self.weights();
        let cloud = estimate::Cloud::new(&self.poses);
        let estimate = cloud.estimate(&weights).reporting(self.params.estimate);
        let t2 = Instant::now();
        // Not timed: the observer's work is not the filter's.
        observe(&self.poses, &self.log_weights);
        let t2_resample = Instant::now();
        let fit_nats = self.fit(log_mean_likelihood, degenerate, detections);
        // Concentration of the belief carried over, without this frame's
        // resets: their mass is the prior's "anywhere" part, not the filter's belief.
        let carried = reset_mask.map(|mask| {
            let w: Vec<f64> = weights.iter().zip(&mask).map(|(w, c)| if *c { 0.0 } else { *w }).collect();
            let total: f64 = w.iter().sum();
            cloud.estimate(&w.iter().map(|x| x / total).collect::<Vec<_>>())
        });
        let before = self.tracker.status();
        let status = self.tracker.observe(
            &self.params.status,
            fit_nats,
            residual.as_ref(),
            carried.as_ref().filter(|e| e.cluster_weight.is_finite()).unwrap_or(&estimate),
        );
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
            predict_ms: ms(t0, t1),
            update_ms: ms(t1, t2),
            resample_ms: ms(t2_resample, t3),
        })
    }

    /// `ln` of the frame's mean likelihood relative to the likelihood of the
    /// same detections as pure clutter (eq. (5)): raw set likelihoods shrink
    /// with every detection, so their averages would track the detection
    /// count, not the fit. A degenerate frame counts as the worst fit; without
    /// clutter (lambda = 0) the reference is undefined (`None`).
    fn fit(&self, log_mean_likelihood: f64, degenerate: bool, detections: &PreparedDetections) -> Option<f64> {
        if degenerate {
            return Some(status::WORST_FIT_NATS);
        }
        let fit = log_mean_likelihood - check::log_clutter_only(&self.model, detections.len());
        fit.is_finite().then_some(fit)
    }

    /// The next frame's redraw fraction `phi` and prior mass `eps`.
    ///
    /// `eps` (how likely the robot is elsewhere than the belief says) is
    /// augmented MCL's `1 - w_fast / w_slow` (within its floor and cap), at
    /// least the proposal's `kidnap_prior`, and its `lost_prior` while lost.
    /// `phi` is the proposal's start-up, lost or tracking fraction, never
    /// below `eps`; without proposals resets are uniform and `phi = eps`
    /// (augmented MCL as in the book).
    fn reset_mass(&self, status: Localization) -> (f64, f64) {
        let mut eps: f64 = 0.0;
        if let Some(a) = self.params.augmented {
            let drop = self.tracker.trend() + self.params.status.dead_band_nats;
            eps = (1.0 - drop.min(0.0).exp()).clamp(a.min_injection, a.max_injection.max(a.min_injection));
        }
        let Some(p) = self.params.proposal else { return (eps, eps) };
        eps = eps.max(p.kidnap_prior);
        let phi = match status {
            // Searching: a global start, or a cloud that spread out after converging.
            Localization::Uncertain if self.global_start || self.tracker.has_converged() => p.startup_fraction,
            Localization::Lost => {
                eps = eps.max(p.lost_prior);
                p.lost_fraction
            }
            _ => p.tracking_fraction,
        };
        // Evidence building up against the belief, short of a report: the
        // lost search's mass and draws in proportion to it.
        let suspicion = self.params.status.check.map_or(0.0, |c| c.suspicion(self.tracker.evidence()));
        if status != Localization::Lost && suspicion > 0.0 {
            eps = eps.max(suspicion * p.lost_prior);
            return (phi.max(suspicion * p.lost_fraction).max(eps), eps);
        }
        (phi.max(eps), eps)
    }

    /// Redraws the `chosen` predicted particles (a fraction `phi` of them:
    /// `predicted`'s coin flips, none unless `eps > 0`) for the "could be
    /// anywhere" part of the prior, of mass `eps` (module doc): from the
    /// detection-driven proposal when there is one, else uniformly over the
    /// mapped area. Returns which were redrawn (`None` when none) and
    /// whether from the proposal.
    fn reset(
        &self,
        frame: u64,
        chosen: Vec<bool>,
        eps: f64,
        poses: &mut [Pose2],
        log_weights: &mut [f64],
        detections: &PreparedDetections,
    ) -> (Option<Vec<bool>>, bool) {
        let seed = self.params.seed;
        let n_q = chosen.iter().filter(|c| **c).count();
        if n_q == 0 {
            return (None, false);
        }
        let kept: Vec<f64> = log_weights.iter().zip(&chosen).filter(|(_, c)| !**c).map(|(w, _)| *w).collect();
        let log_kept = log_sum_exp(&kept);
        // No particle left for bel (or none with weight): the reset carries all the mass.
        let eps = if log_kept.is_finite() { eps.min(1.0) } else { 1.0 };
        let log_keep_share = if log_kept.is_finite() { (1.0 - eps).ln() - log_kept } else { f64::NEG_INFINITY };
        let proposal = self.params.proposal.and_then(|p| {
            ProposalDensity::new(&p, &self.model, &self.map, detections).map(|q| (q, p.defensive_fraction))
        });
        let log_share = eps.ln() - (n_q as f64).ln();
        let (area, map, grid) = (&self.area, &self.map, &self.grid);
        poses.par_iter_mut().zip(log_weights.par_iter_mut()).zip(chosen.par_iter()).enumerate().for_each(
            |(k, ((pose, lw), &c))| {
                if !c {
                    *lw += log_keep_share;
                    return;
                }
                let mut rng = stream(seed, frame, Purpose::Reset, k as u64);
                match &proposal {
                    Some((q, beta)) => {
                        // Defensive mixture (Hesterberg 1995): `beta u + (1 - beta) q`
                        // covers every pose `u` does, so no part of the prior is missed
                        // and the weights stay below `1 / beta`.
                        *pose = if rng.random::<f64>() < *beta { area.draw(&mut rng) } else { q.sample(map, &mut rng) };
                        let log_u = area.log_uniform_at([pose.x, pose.y]);
                        let log_mix =
                            log_sum_exp(&[beta.ln() + log_u, (1.0 - beta).ln() + q.log_density(pose, map, grid)]);
                        *lw = log_share + log_u - log_mix;
                    }
                    None => {
                        *pose = area.draw(&mut rng);
                        *lw = log_share;
                    }
                }
            },
        );
        (Some(chosen), proposal.is_some())
    }

    /// The particles moved by one noisy sample of the motion model each,
    /// and which of them to redraw (`reset`): a coin of probability `phi`
    /// each, no coin when `phi` is 0. Both come from stream `(seed, frame,
    /// Motion, k)`, the coin after the motion sample (so the motion does not
    /// depend on `phi`, and one stream per particle serves both).
    fn predicted(&self, motion: &RelativeMotion, frame: u64, phi: f64) -> (Vec<Pose2>, Vec<bool>) {
        let seed = self.params.seed;
        let noise = match self.params.search_motion_noise {
            Some(wider) if self.global_start && !self.tracker.has_converged() => wider,
            _ => self.params.motion_noise,
        };
        let sigmas = noise.sigmas(motion);
        self.poses
            .par_iter()
            .enumerate()
            .map(|(k, pose)| {
                let mut rng = stream(seed, frame, Purpose::Motion, k as u64);
                let moved = OdometryNoise::sample_with_sigmas(motion, sigmas, &mut rng).apply(pose);
                (moved, phi > 0.0 && rng.random::<f64>() < phi)
            })
            .unzip()
    }

    /// `ln p(Z | x)` of one pose (RFS or MLD); `-inf` outside the mapped
    /// area when its prior is on.
    fn log_likelihood(
        &self,
        pose: &Pose2,
        detections: &PreparedDetections,
        scratch: &mut Scratch,
    ) -> Result<f64, LikelihoodError> {
        if self.outside(pose) {
            return Ok(f64::NEG_INFINITY);
        }
        self.model.association_terms_among(
            pose,
            self.map.landmarks(),
            self.grid.candidates(self.model.camera_position(pose)),
            detections,
            &mut scratch.terms,
        )?;
        self.evaluate(scratch)
    }

    /// What `ln p(Z | x)` needs of a pose whatever `Z`: the objects in
    /// view, `None` outside the mapped area when its prior is on.
    fn view(&self, pose: &Pose2) -> Result<Option<Vec<InView>>, LikelihoodError> {
        if self.outside(pose) {
            return Ok(None);
        }
        let mut in_view = Vec::new();
        self.model.in_view_among(
            pose,
            self.map.landmarks(),
            self.grid.candidates(self.model.camera_position(pose)),
            &mut in_view,
        )?;
        Ok(Some(in_view))
    }

    /// [`Self::log_likelihood`] of a pose's [`Self::view`].
    fn log_likelihood_in_view(
        &self,
        view: Option<&[InView]>,
        detections: &PreparedDetections,
        scratch: &mut Scratch,
    ) -> Result<f64, LikelihoodError> {
        let Some(in_view) = view else { return Ok(f64::NEG_INFINITY) };
        self.model.terms_in_view(in_view, detections, &mut scratch.terms)?;
        self.evaluate(scratch)
    }

    /// The likelihood's exponent this frame when it is not 1: a global
    /// start that has not converged yet, with `search_tempering` on.
    fn tempering(&self) -> Option<f64> {
        self.params.search_tempering.filter(|b| *b != 1.0 && self.global_start && !self.tracker.has_converged())
    }

    /// Whether the mapped-area prior (when on) gives `pose` zero weight.
    fn outside(&self, pose: &Pose2) -> bool {
        self.params.area_prior && !self.area.contains([pose.x, pose.y])
    }

    /// Eq. (8) (RFS) or the best association (MLD) for the factors in `scratch.terms`.
    fn evaluate(&self, scratch: &mut Scratch) -> Result<f64, LikelihoodError> {
        Ok(match self.params.association {
            Association::Rfs => scratch.log_likelihood(&self.params.likelihood)?.log_likelihood,
            Association::Mld => mld_log_likelihood(&scratch.terms),
        })
    }

    /// `ln p(Z | x_k)` for every pose, in parallel, in particle order.
    fn likelihoods(&self, poses: &[Pose2], detections: &PreparedDetections) -> Result<Vec<f64>, FilterError> {
        let lls = poses
            .par_iter()
            .map_init(Scratch::default, |scratch, pose| self.log_likelihood(pose, detections, scratch))
            .collect::<Result<_, _>>()?;
        Ok(lls)
    }

    /// The predictive check's residual of this frame (`filter::check`), run
    /// once the filter has reported itself converged: `K` particles drawn
    /// by their prior weights (systematic, stream `(seed, frame, Check,
    /// u64::MAX)`), leaving out this frame's resets (drawn from `q(x | Z)`,
    /// they have seen `Z`; their mass is the prior's "anywhere" part, not
    /// the belief's), `lls` their likelihoods of the frame.
    fn predictive_residual(
        &self,
        frame: u64,
        poses: &[Pose2],
        log_weights: &[f64],
        reset: Option<&[bool]>,
        lls: &[f64],
        n_detections: usize,
    ) -> Option<check::Residual> {
        let check = self.params.status.check?;
        if !self.tracker.has_converged() {
            return None;
        }
        let weights: Vec<f64> = log_weights
            .iter()
            .enumerate()
            .map(|(k, l)| if reset.is_some_and(|r| r[k]) { 0.0 } else { l.exp() })
            .collect();
        let total: f64 = weights.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let picks = systematic(
            &weights,
            total,
            check.samples,
            stream(self.params.seed, frame, Purpose::Check, u64::MAX).random(),
        );
        let observed: Vec<f64> = picks.iter().map(|&i| lls[i]).collect();
        let pick_poses: Vec<Pose2> = picks.iter().map(|&i| poses[i]).collect();
        check::residual(
            &self.model,
            &pick_poses,
            &picks,
            &observed,
            n_detections,
            self.params.seed,
            frame,
            &CheckScoring(self),
        )
    }

    /// Multiplies each weight by its likelihood raised to `beta` (1 but
    /// while the search is tempered) and normalises in log space. Returns
    /// `ln sum_k w_k p(Z | x_k)` (untempered) and whether no particle had a
    /// positive likelihood, in which case the weights stay as they were.
    fn apply_likelihoods(&mut self, lls: &[f64], beta: f64) -> (f64, bool) {
        let updated_with = |beta: f64| -> Vec<f64> {
            self.log_weights
                .iter()
                .zip(lls)
                .map(|(lw, ll)| if ll.is_nan() || lw.is_nan() { f64::NEG_INFINITY } else { lw + beta * ll })
                .collect()
        };
        let updated = updated_with(beta);
        let log_norm = log_sum_exp(&updated);
        // The same support: finite exactly when `log_norm` is.
        let log_evidence = if beta == 1.0 { log_norm } else { log_sum_exp(&updated_with(1.0)) };
        if !log_norm.is_finite() {
            // Keep the prior weights, normalised (resets may have changed their sum).
            let prior_norm = log_sum_exp(&self.log_weights);
            if prior_norm.is_finite() {
                self.log_weights
                    .iter_mut()
                    .for_each(|w| *w = if w.is_nan() { f64::NEG_INFINITY } else { *w - prior_norm });
            } else {
                let uniform = -(self.log_weights.len() as f64).ln();
                self.log_weights.iter_mut().for_each(|w| *w = uniform);
            }
            return (f64::NEG_INFINITY, true);
        }
        self.log_weights = updated.into_iter().map(|w| w - log_norm).collect();
        (log_evidence, false)
    }

    /// Measurement update alone (no motion, no resampling): multiplies each
    /// weight by the likelihood of `detections` (never tempered) and normalises. Returns
    /// `ln sum_k w_k p(Z | x_k)` and whether the weights had to be kept
    /// because every likelihood was zero.
    pub fn update(&mut self, detections: &PreparedDetections) -> Result<(f64, bool), FilterError> {
        let lls = self.likelihoods(&self.poses, detections)?;
        Ok(self.apply_likelihoods(&lls, 1.0))
    }

    /// Systematic resampling when ESS is low, to the KLD sample size when
    /// KLD sampling is on (else to `particles`).
    fn resample_if_needed(&mut self, weights: &[f64], ess: f64) -> bool {
        let n = self.poses.len();
        if ess >= self.params.resample_threshold * n as f64 {
            return false;
        }
        let mut rng = stream(self.params.seed, self.frame, Purpose::Resample, 0);
        // KLD sampling shrinks the cloud only once the filter reports itself
        // converged: while searching, a cloud that has collapsed on a few
        // wrong modes occupies few bins, and shrinking it would lose the
        // true mode before the evidence arrives.
        let n_out = match self.params.kld {
            Some(kld) if self.tracker.status() == Localization::Converged => kld.sample_size(
                &self.poses,
                weights,
                self.params.particles,
                &mut stream(self.params.seed, self.frame, Purpose::Resample, 1),
            ),
            _ => self.params.particles,
        };
        self.poses = systematic(weights, 1.0, n_out, rng.random()).into_iter().map(|i| self.poses[i]).collect();
        self.log_weights = vec![-(n_out as f64).ln(); n_out];
        true
    }
}

/// The predictive check's questions at a pose, answered with the filter's
/// own likelihood and the objects its grid has near the pose.
struct CheckScoring<'a>(&'a ParticleFilter);

impl check::PoseScoring for CheckScoring<'_> {
    type View = Option<Vec<InView>>;

    fn view(&self, pose: &Pose2) -> Option<Self::View> {
        self.0.view(pose).ok()
    }

    fn sample(&self, pose: &Pose2, rng: &mut rand_chacha::ChaCha8Rng) -> Option<Vec<crate::model::Detection>> {
        let landmarks = self.0.map.landmarks();
        sample_detections(
            &self.0.model,
            self.0.grid.candidates(self.0.model.camera_position(pose)).iter().map(|&k| &landmarks[k as usize]),
            pose,
            rng,
        )
        .ok()
    }

    fn log_likelihood(&self, view: &Self::View, z: &PreparedDetections, scratch: &mut Scratch) -> Option<f64> {
        self.0.log_likelihood_in_view(view.as_deref(), z, scratch).ok()
    }
}

/// Systematic resampling: `n` indices into `weights` (which sum to
/// `total`), with offset `u0` in [0, 1) of the first of `n` even steps.
fn systematic(weights: &[f64], total: f64, n: usize, u0: f64) -> Vec<usize> {
    let step = total / n as f64;
    let mut u = u0 * step;
    let (mut i, mut cumulative) = (0, weights[0]);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        while u > cumulative && i + 1 < weights.len() {
            i += 1;
            cumulative += weights[i];
        }
        out.push(i);
        u += step;
    }
    out
}

#[cfg(test)]
mod tests;
