//! The filter's settings (Table I's choices and what lies beyond the
//! paper) and its presets: the association, RFS with the set likelihood of
//! eq. (8) or the MLD baseline (Sec. V-E); the start, global or local
//! (Table I, "G" / "L"); augmented MCL (Probabilistic Robotics Table 8.3);
//! and [`FilterParams`], whose [`FilterParams::plain`] is the paper's
//! Algorithm 1, [`FilterParams::reference`] a plain implementation of it
//! and [`FilterParams::adaptive`] semloc's default, with every technique of
//! the `filter` module doc on ([`Technique`] switches one off).

use crate::geometry::Pose2;
use crate::likelihood::LikelihoodConfig;
use crate::motion::{DistanceHeadingNoise, MotionNoise, OdometryNoise};

use super::{DetectionProposal, KldSampling, PointEstimate, PredictiveCheck, RivalParams, StatusParams};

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
    /// The rival hypothesis, once converged, with a map that states errors (`filter::rival`).
    pub rival: Option<RivalParams>,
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
    /// Take the map as exact, as the paper does: every landmark's
    /// uncertainty (`map::LandmarkUncertainty`, beyond the paper) is
    /// ignored. Off but for [`Self::reference`].
    pub map_exact: bool,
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
            rival: None,
            status: StatusParams { check: None, ..StatusParams::default() },
            search_tempering: None,
            estimate: PointEstimate::Cluster,
            map_exact: false,
            seed: 0,
        }
    }

    /// A plain reference implementation of the paper, as anyone would write
    /// it from the text: Algorithm 1 with eq. (8) computed exactly,
    /// systematic resampling at ESS < N/2, generous constant motion noise
    /// on distance and heading ([`DistanceHeadingNoise::REFERENCE`]: 5 % +
    /// 2 cm, 5 % + 1 deg per frame) and the weighted mean of all particles
    /// as the estimate, with the map taken as exact as the paper does;
    /// [`REFERENCE_PARTICLES`] is its usual count.
    pub fn reference(particles: usize) -> Self {
        Self {
            map_exact: true,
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
    /// `particles`), the predictive check in its status and, with a map
    /// that states errors, the rival hypothesis (`filter::rival`), and the motion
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
            rival: Some(RivalParams::default()),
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
/// `area`, `proposal`, `augmented`, `kld`, `check`, `rival`: `crate::choice`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Technique {
    AreaPrior,
    Proposal,
    Augmented,
    Kld,
    Check,
    Rival,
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
            Technique::Rival => Self { rival: None, ..self },
        }
    }
}
