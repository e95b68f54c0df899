//! Calibration: learning the observation model of eq. (2)-(4) from
//! detections recorded at known poses (the paper's Sec. III-A and Fig. 7:
//! `p_d0`, `sigma_d`, the bearing noise, the confusion matrix and the score
//! densities were learned from training data). No I/O here:
//! `cli::calibrate` reads the recording and writes the configuration.
//!
//! Which map object caused which detection is not known, so the parameters
//! are fitted by maximum likelihood with expectation-maximisation, the
//! association being the latent variable:
//!
//! - **E-step.** At each frame's ground-truth pose `x_f`, the marginals of the
//!   matching distribution of eq. (8) under the current parameters
//!   ([`crate::likelihood::association_marginals`]): `P(z_j from y_i)`,
//!   `P(y_i missed)`, `P(z_j clutter)`.
//! - **M-step.** With those as weights, each factor of the complete-data
//!   likelihood separates:
//!   - clutter rate, eq. (4): `lambda = sum P(clutter) / frames` (Poisson);
//!   - confusion `p_c(c | t)`: expected (detected, true) counts plus
//!     [`CalibrationParams::confusion_prior`] pseudo-counts per entry (with
//!     the default 1, the posterior mean under a uniform Dirichlet prior:
//!     Laplace's rule of succession), so pairs never seen are not zero;
//!   - bearing noise, eq. (3): `sigma_b^2` = weighted mean of the squared
//!     wrapped residuals `b_j - beta(x_f, y_i)` (also per true class, reported);
//!   - detection, eq. (2): each object in view is a Bernoulli trial detected
//!     with probability `1 - P(missed)`; `p_d0`, `sigma_d` maximise that
//!     weighted likelihood (profile over `ln sigma_d` by golden section, the
//!     concave problem in `p_d0` by bisection);
//!   - score `p_s(s | c, t)`: the weighted kernel density of [`kde`] for each
//!     (detected, true) pair, mixed with [`CalibrationParams::score_floor`] of
//!     the uniform density (a score never seen in training must not make a
//!     pose impossible); a pair with fewer than
//!     [`CalibrationParams::min_score_samples`] effective samples gets the
//!     uniform density (documented fallback, flagged in the report).
//!
//!   A hard assignment instead (even an optimal gated one) is biased: it
//!   never counts a detection as both possible sources, so misses and
//!   clutter are confused.
//! - **Field of view.** Given, or estimated as twice the largest `|bearing|`
//!   seen, rounded up to a tenth of a degree (clutter is uniform over `B`,
//!   eq. (4), so the largest bearing approaches `alpha`; with thousands of
//!   detections it is within thousandths of a degree of it).
//! - **Range.** Given, or the `r_max` of largest profile likelihood in an
//!   interval (EM converged at each candidate from the fit at the given
//!   range; 1 m, then 0.25 m steps). Where `p_d` is
//!   small at the range it is weakly identified (the paper's `p_d` at 10 m
//!   is 0.007).
//! - **No match.** A fit explaining fewer than 20 (or 1 %) of the
//!   detections, or with both an implausible detector (`p_d0 < 0.2` or a
//!   bearing noise above a quarter of the half angle of view) and a gain of
//!   less than 0.4 nats per explained detection over all-clutter, is an
//!   error ([`CalibrationError::NeverMatched`]): that is what a wrong map,
//!   ground-truth frame, camera yaw or bearing sign looks like (EM then
//!   explains a few detections by chance alignments). One sign alone is a
//!   warning.
//! - **Uncertainty.** 95 % percentile intervals from a bootstrap over frames
//!   with the associations of the final E-step held fixed (they leave out the
//!   association uncertainty itself).

mod em;
pub mod kde;
mod pairing;
mod range;

use rand::Rng;
use rayon::prelude::*;
use serde::Serialize;

pub use pairing::{PairedFrames, TruthFrom, pair_with_ground_truth};

use crate::geometry::Pose2;
use crate::likelihood::LikelihoodError;
use crate::map::SemanticMap;
#[cfg(test)]
use crate::model::ConfusionMatrix;
use crate::model::{Detection, ModelError, ScoreModel, SensorModel, SensorModelParams};

use em::{Fit, FrameStats, Scalars, em, scalars, total_log_likelihood};
use range::profile_range;

/// One camera frame: when, where the robot was (ground truth) and what it detected.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationFrame {
    /// Frame time (ns, the recording's clock), for messages.
    pub t_ns: i64,
    pub pose: Pose2,
    pub detections: Vec<Detection>,
}

/// Settings of the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationParams {
    /// EM stops after this many iterations (reported as not converged). Default 500.
    pub max_iterations: usize,
    /// EM stops when the log-likelihood changes by less than this per frame. Default 1e-7 nats.
    pub tolerance_nats_per_frame: f64,
    /// Dirichlet pseudo-count added to every confusion entry. Default 1 (Laplace's rule).
    pub confusion_prior: f64,
    /// Nodes of the tabulated score densities over `S`. Default 201.
    pub score_nodes: usize,
    /// Weight of the uniform density mixed into each learned score density. Default 0.001
    /// (0.01 made low-score clutter near objects look like detections: the
    /// clutter rate came out 4 % low on a simulation with exactly the model).
    pub score_floor: f64,
    /// Fewer effective samples than this: the pair's score density is uniform. Default 20.
    pub min_score_samples: f64,
    /// Bootstrap resamples for the intervals (0: none). Default 200.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub seed: u64,
    /// Estimate the angle of view from the bearings instead of using the given one.
    pub estimate_fov: bool,
    /// Estimate the range `r_max` in this interval (metres) by profile
    /// likelihood instead of using the given one.
    pub estimate_range_m: Option<[f64; 2]>,
}

impl Default for CalibrationParams {
    fn default() -> Self {
        Self {
            max_iterations: 500,
            tolerance_nats_per_frame: 1e-7,
            confusion_prior: 1.0,
            score_nodes: 201,
            score_floor: 0.001,
            min_score_samples: 20.0,
            bootstrap: 200,
            seed: 1,
            estimate_fov: false,
            estimate_range_m: None,
        }
    }
}

/// Why a calibration cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("no frames with a ground-truth pose: nothing to calibrate against")]
    NoFrames,
    #[error("{frames} frames with a ground-truth pose but not one detection: nothing to calibrate")]
    NoDetections { frames: usize },
    #[error(
        "no map object is ever in the field of view (range {range_m} m, angle of view {fov_deg:.1} deg) at the {frames} ground-truth poses: check the map, the ground-truth frame and the camera settings"
    )]
    NoObjectsInView { frames: usize, range_m: f64, fov_deg: f64 },
    #[error(
        "the detections do not match the map objects in view: after EM {matched:.1} of {detections} detections are explained by an object, gaining {gain_nats:.2} nats each over all clutter, with a peak detection probability of {p_d0:.2} and a bearing noise of {sigma_bearing_deg:.1} deg; check the map, the ground-truth frame, the camera yaw and the bearing sign"
    )]
    NeverMatched { matched: f64, detections: usize, gain_nats: f64, p_d0: f64, sigma_bearing_deg: f64 },
    #[error("frame #{frame} (t = {t_ns} ns): {source}")]
    Detection { frame: usize, t_ns: i64, source: ModelError },
    #[error("the parameters after EM iteration {iteration} are invalid: {source}")]
    Model { iteration: usize, source: ModelError },
    #[error(transparent)]
    Likelihood(#[from] LikelihoodError),
}

/// A fitted value with its 95 % bootstrap interval.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Estimate {
    pub name: String,
    pub value: f64,
    /// `[2.5 %, 97.5 %]` percentiles over the bootstrap (absent without one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ci95: Option<[f64; 2]>,
    pub unit: &'static str,
}

/// How one (detected, true) score density was made.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScorePair {
    pub detected: String,
    #[serde(rename = "true")]
    pub truth: String,
    pub effective_samples: f64,
    /// Kernel bandwidth (score units); absent for the uniform fallback.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bandwidth: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fallback: Option<String>,
}

/// Detections per object in view, in one distance bin (for the plot of eq. (2)).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DistanceBin {
    pub from_m: f64,
    pub to_m: f64,
    /// Object-frame pairs in view at this distance.
    pub objects: usize,
    /// Expected detections among them (sum of `1 - P(missed)`).
    pub detected: f64,
}

/// What the fit saw and found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationReport {
    pub frames: usize,
    /// Frames left out because no association explains them (zero likelihood).
    pub frames_skipped: usize,
    pub detections: usize,
    /// Object-frame pairs in the field of view.
    pub objects_in_view: usize,
    /// Expected detections explained by an object, and by clutter.
    pub expected_matched: f64,
    pub expected_clutter: f64,
    pub iterations: usize,
    pub converged: bool,
    /// `sum_f ln p(Z_f | x_f)` at the fitted parameters.
    pub log_likelihood: f64,
    /// `(ln L - ln L_clutter) / expected_matched`: nats gained per detection
    /// explained by an object, over explaining every detection as clutter.
    pub gain_per_explained_detection: f64,
    /// Frames whose E-step used Bethe beliefs for some component.
    pub frames_approximate: usize,
    pub fov_estimated: bool,
    pub estimates: Vec<Estimate>,
    /// Bearing noise per true class (the model uses the pooled value).
    pub bearing_per_class: Vec<Estimate>,
    /// Expected counts, `[detected][true]`, before the prior.
    pub confusion_counts: Vec<Vec<f64>>,
    pub scores: Vec<ScorePair>,
    pub detection_curve: Vec<DistanceBin>,
    pub bootstrap: usize,
    pub warnings: Vec<String>,
}

/// The fitted model parameters and the report.
#[derive(Clone, Debug)]
pub struct Calibration {
    pub params: SensorModelParams,
    pub report: CalibrationReport,
}

/// Detections that do not match the map at the ground-truth poses (a wrong
/// map, frame, camera yaw or bearing sign) still let EM explain a few by
/// chance alignments. Such a fit explains fewer than 20 (or 1 %) of the
/// detections, or shows two signs at once: an implausible detector (peak
/// detection probability below this, or a bearing noise above a quarter of
/// the half angle of view) and a small gain over explaining everything as
/// clutter (below [`MIN_GAIN_NATS`] per explained detection). One sign alone
/// is a warning. (Measured on fig4 simulations: true fits gain 0.6-1.0
/// nats per explained detection at clutter 4-2; the ground truth turned by
/// 90 deg gains 0.2, with p_d0 0.12 and a bearing noise of 9.8 deg.)
const MIN_P_D0: f64 = 0.2;
const MIN_GAIN_NATS: f64 = 0.4;

/// Fits the observation model to `frames` taken in `map`, starting from
/// `initial` (its classes, range, camera yaw and score range are kept; its
/// other values are EM's starting point).
pub fn calibrate(
    initial: &SensorModelParams,
    map: &SemanticMap,
    frames: &[CalibrationFrame],
    params: &CalibrationParams,
) -> Result<Calibration, CalibrationError> {
    if frames.is_empty() {
        return Err(CalibrationError::NoFrames);
    }
    let detections: usize = frames.iter().map(|f| f.detections.len()).sum();
    if detections == 0 {
        return Err(CalibrationError::NoDetections { frames: frames.len() });
    }
    let k = initial.classes.len();
    let mut theta = initial.clone();
    if matches!(theta.observation.score, ScoreModel::Custom(_)) {
        theta.observation.score = ScoreModel::Uniform;
    }
    let mut warnings = Vec::new();
    if params.estimate_fov {
        let widest = frames
            .iter()
            .flat_map(|f| &f.detections)
            .map(|d| d.bearing_rad.abs())
            .filter(|b| b.is_finite())
            .fold(0.0, f64::max);
        if widest > 0.0 {
            // Rounded up to a tenth of a degree: never narrower than a bearing seen,
            // so later recordings of the same camera fit in it too.
            let tenths = (20.0 * widest.to_degrees()).ceil() / 10.0;
            theta.detection.fov_rad = tenths.to_radians().min(2.0 * std::f64::consts::PI);
        }
    }
    // Detections are checked once, against the field of view used.
    let first = SensorModel::new(theta.clone()).map_err(|source| CalibrationError::Model { iteration: 0, source })?;
    for (frame, f) in frames.iter().enumerate() {
        first.prepare(&f.detections).map_err(|source| CalibrationError::Detection { frame, t_ns: f.t_ns, source })?;
    }
    let landmarks = map.landmarks();
    if let Some([lo, hi]) = params.estimate_range_m {
        theta.detection.max_range_m = profile_range(&theta, landmarks, frames, params, [lo, hi])?;
    }
    let Fit { theta, stats, iterations, converged, scores } =
        em(theta, landmarks, frames, params, params.max_iterations)?;
    if !converged {
        warnings.push(format!(
            "EM stopped after {iterations} iterations without converging to {} nats per frame",
            params.tolerance_nats_per_frame
        ));
    }
    // The final parameters are those the last E-step used; the report's counts are from it.
    let fitted = scalars(&stats, None, k, params.confusion_prior, theta.detection.max_range_m);
    let matched: f64 = fitted.counts.iter().sum();
    let used: Vec<&FrameStats> = stats.iter().flatten().collect();
    // The gain over explaining every detection as clutter (lambda = mean count, eq. (5)).
    let counted: usize = used.iter().map(|s| s.detections).sum();
    let rate = counted as f64 / used.len().max(1) as f64;
    let kappa = 1.0
        / (k as f64 * (theta.observation.score_range[1] - theta.observation.score_range[0]) * theta.detection.fov_rad);
    let all_clutter: f64 = used.iter().map(|s| -rate + s.detections as f64 * (rate * kappa).ln()).sum();
    let gain = (total_log_likelihood(&stats) - all_clutter) / matched.max(1.0);
    let alpha = 0.5 * theta.detection.fov_rad;
    let implausible = theta.detection.p_d0 < MIN_P_D0 || theta.observation.sigma_bearing_rad > alpha / 4.0;
    if matched < 20.0f64.max(0.01 * detections as f64) || (implausible && gain < MIN_GAIN_NATS) {
        return Err(CalibrationError::NeverMatched {
            matched,
            detections,
            gain_nats: gain,
            p_d0: theta.detection.p_d0,
            sigma_bearing_deg: theta.observation.sigma_bearing_rad.to_degrees(),
        });
    }
    if implausible {
        warnings.push(format!(
            "p_d0 {:.2} or a bearing noise of {:.1} deg (more than a quarter of the half angle of view) looks like chance alignments; the fit still gains {gain:.2} nats per explained detection over all clutter",
            theta.detection.p_d0,
            theta.observation.sigma_bearing_rad.to_degrees()
        ));
    }
    let frames_skipped = frames.len() - used.len();
    let frames_approximate = used.iter().filter(|s| s.approximate).count();
    if frames_approximate > 0 {
        warnings.push(format!(
            "{frames_approximate} frames had a component too large for exact marginals: their E-step used Bethe beliefs"
        ));
    }
    if frames_skipped > 0 {
        warnings.push(format!(
            "{frames_skipped} frames left out: no association explains them under the fitted parameters"
        ));
    }
    for (t, name) in theta.classes.iter().enumerate() {
        let seen: f64 = (0..k).map(|c| fitted.counts[c * k + t]).sum();
        if seen < 1.0 {
            warnings.push(format!(
                "class {name:?} was (almost) never detected: its confusion column is the prior's (uniform)"
            ));
        }
    }
    for s in scores.iter().filter_map(|s| s.fallback.as_ref().map(|f| (s, f))) {
        warnings.push(format!("score density (detected {:?}, true {:?}): {}", s.0.detected, s.0.truth, s.1));
    }
    let intervals = bootstrap(&stats, k, params, theta.detection.max_range_m);
    // An interval only when at least 90 % of the resamples have the value
    // (a rare class may have none in a resample); never NaN.
    let ci = |pick: &dyn Fn(&Scalars) -> Option<f64>| -> Option<[f64; 2]> {
        let mut v: Vec<f64> = intervals.iter().filter_map(pick).filter(|x| x.is_finite()).collect();
        if v.is_empty() || (v.len() as f64) < 0.9 * intervals.len() as f64 {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        Some([at(0.025), at(0.975)])
    };
    let mut estimates = vec![
        Estimate { name: "p_d0".into(), value: theta.detection.p_d0, ci95: ci(&|s| Some(s.p_d0)), unit: "" },
        Estimate {
            name: "sigma_d".into(),
            value: theta.detection.sigma_d_m,
            ci95: ci(&|s| Some(s.sigma_d_m)),
            unit: "m",
        },
        Estimate {
            name: "sigma_bearing".into(),
            value: theta.observation.sigma_bearing_rad.to_degrees(),
            ci95: ci(&|s| Some(s.sigma_bearing_rad.to_degrees())),
            unit: "deg",
        },
        Estimate {
            name: "clutter_rate".into(),
            value: theta.clutter.rate,
            ci95: ci(&|s| Some(s.clutter_rate)),
            unit: "per frame",
        },
    ];
    if params.estimate_fov {
        estimates.push(Estimate {
            name: "fov".into(),
            value: theta.detection.fov_rad.to_degrees(),
            ci95: None,
            unit: "deg",
        });
    }
    if params.estimate_range_m.is_some() {
        estimates.push(Estimate {
            name: "max_range".into(),
            value: theta.detection.max_range_m,
            ci95: None,
            unit: "m",
        });
    }
    for t in 0..k {
        for c in 0..k {
            estimates.push(Estimate {
                name: format!("confusion[{} | {}]", theta.classes[c], theta.classes[t]),
                value: theta.observation.confusion.0[(c, t)],
                ci95: ci(&|s| Some(s.confusion[c * k + t])),
                unit: "",
            });
        }
    }
    let bearing_per_class = (0..k)
        .filter_map(|t| {
            fitted.sigma_bearing_per_class[t].map(|v| Estimate {
                name: format!("sigma_bearing[{}]", theta.classes[t]),
                value: v.to_degrees(),
                ci95: ci(&|s| s.sigma_bearing_per_class[t].map(f64::to_degrees)),
                unit: "deg",
            })
        })
        .collect();
    let report = CalibrationReport {
        frames: frames.len(),
        frames_skipped,
        detections,
        objects_in_view: used.iter().map(|s| s.in_view.len()).sum(),
        expected_matched: matched,
        expected_clutter: used.iter().map(|s| s.clutter).sum(),
        iterations,
        converged,
        log_likelihood: total_log_likelihood(&stats),
        gain_per_explained_detection: gain,
        frames_approximate,
        fov_estimated: params.estimate_fov,
        estimates,
        bearing_per_class,
        confusion_counts: (0..k).map(|c| (0..k).map(|t| fitted.counts[c * k + t]).collect()).collect(),
        scores,
        detection_curve: detection_curve(&used, theta.detection.max_range_m),
        bootstrap: intervals.len(),
        warnings,
    };
    Ok(Calibration { params: theta, report })
}

/// The scalar M-step on `params.bootstrap` resamples of the frames, each
/// from its own stream of `params.seed`.
fn bootstrap(stats: &[Option<FrameStats>], k: usize, params: &CalibrationParams, max_range_m: f64) -> Vec<Scalars> {
    let n = stats.len();
    (0..params.bootstrap)
        .into_par_iter()
        .map(|b| {
            let mut rng = crate::rng::stream(params.seed, b as u64, crate::rng::Purpose::Bootstrap, 0);
            let mut multiplicity = vec![0u32; n];
            for _ in 0..n {
                multiplicity[rng.random_range(0..n)] += 1;
            }
            scalars(stats, Some(&multiplicity), k, params.confusion_prior, max_range_m)
        })
        .collect()
}

/// Objects in view and expected detections in half-metre bins.
fn detection_curve(stats: &[&FrameStats], max_range_m: f64) -> Vec<DistanceBin> {
    let width = 0.5;
    let count = (max_range_m / width).ceil().max(1.0) as usize;
    let mut bins: Vec<DistanceBin> = (0..count)
        .map(|b| DistanceBin {
            from_m: b as f64 * width,
            to_m: ((b + 1) as f64 * width).min(max_range_m),
            objects: 0,
            detected: 0.0,
        })
        .collect();
    for &(r, d) in stats.iter().flat_map(|s| &s.in_view) {
        let b = &mut bins[((r / width) as usize).min(count - 1)];
        b.objects += 1;
        b.detected += d;
    }
    bins
}

#[cfg(test)]
mod tests;
