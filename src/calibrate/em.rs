//! Expectation-maximisation of the observation model of eq. (2)-(4), the
//! association being the latent variable (the `calibrate` module doc): the
//! E-step takes the marginals of eq. (8)'s matching distribution at each
//! frame's ground-truth pose; the M-step fits from them the clutter rate
//! (eq. (4)), the confusion matrix, the bearing noise (eq. (3)), the
//! detection curve (eq. (2)) and the score densities (`kde`), in closed
//! form or by one-dimensional searches.

use rayon::prelude::*;

use crate::geometry::wrap_angle;
use crate::likelihood::{LikelihoodConfig, Scratch, association_marginals, log_likelihood};
use crate::model::{AssociationTerms, ConfusionMatrix, ScoreModel, ScoreTable, SensorModel, SensorModelParams};

use super::{CalibrationError, CalibrationFrame, CalibrationParams, ScorePair, kde};

/// One association's contribution to the M-step.
#[derive(Clone, Copy, Debug)]
struct Pair {
    detected: usize,
    truth: usize,
    score: f64,
    bearing_error: f64,
    weight: f64,
}

/// The E-step's result for one frame.
#[derive(Clone, Debug, Default)]
pub(super) struct FrameStats {
    log_likelihood: f64,
    /// Some component's marginals were Bethe beliefs (a large component).
    pub(super) approximate: bool,
    pub(super) detections: usize,
    pub(super) clutter: f64,
    /// `(range m, P(detected))` of each object in view.
    pub(super) in_view: Vec<(f64, f64)>,
    pairs: Vec<Pair>,
}

/// The scalar parameters of one M-step.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Scalars {
    pub(super) clutter_rate: f64,
    pub(super) p_d0: f64,
    pub(super) sigma_d_m: f64,
    pub(super) sigma_bearing_rad: f64,
    pub(super) sigma_bearing_per_class: Vec<Option<f64>>,
    /// Expected counts `[detected * k + truth]`.
    pub(super) counts: Vec<f64>,
    pub(super) confusion: Vec<f64>,
}

/// Probabilities are kept this far from 0 and 1 so that every frame keeps a
/// positive likelihood (eq. (8) is 0 when `p_d = 1` and no detection fits).
const PROBABILITY_MARGIN: f64 = 1e-9;
/// Association weights below this are not carried into the M-step.
const NEGLIGIBLE: f64 = 1e-9;

/// The state of EM after its last E-step.
pub(super) struct Fit {
    pub(super) theta: SensorModelParams,
    pub(super) stats: Vec<Option<FrameStats>>,
    pub(super) iterations: usize,
    pub(super) converged: bool,
    pub(super) scores: Vec<ScorePair>,
}

/// EM from `theta` for at most `max_iterations` M-steps (each followed by its E-step).
pub(super) fn em(
    mut theta: SensorModelParams,
    landmarks: &[crate::map::Landmark],
    frames: &[CalibrationFrame],
    params: &CalibrationParams,
    max_iterations: usize,
) -> Result<Fit, CalibrationError> {
    let k = theta.classes.len();
    let likelihood = LikelihoodConfig::default();
    let model = |theta: &SensorModelParams, iteration: usize| {
        SensorModel::new(theta.clone()).map_err(|source| CalibrationError::Model { iteration, source })
    };
    let mut stats = e_step(&model(&theta, 0)?, landmarks, frames, &likelihood)?;
    if stats.iter().flatten().all(|s| s.in_view.is_empty()) {
        return Err(CalibrationError::NoObjectsInView {
            frames: frames.len(),
            range_m: theta.detection.max_range_m,
            fov_deg: theta.detection.fov_rad.to_degrees(),
        });
    }
    let mut previous = total_log_likelihood(&stats);
    let (mut iterations, mut converged, mut scores) = (0, false, Vec::new());
    while iterations < max_iterations {
        iterations += 1;
        let fitted = scalars(&stats, None, k, params.confusion_prior, theta.detection.max_range_m);
        apply(&mut theta, &fitted);
        let (table, pairs) = score_densities(&stats, &theta, params);
        theta.observation.score = ScoreModel::Tabulated(table);
        scores = pairs;
        stats = e_step(&model(&theta, iterations)?, landmarks, frames, &likelihood)?;
        let now = total_log_likelihood(&stats);
        let used = stats.iter().flatten().count().max(1);
        if (now - previous).abs() < params.tolerance_nats_per_frame * used as f64 {
            converged = true;
            break;
        }
        previous = now;
    }
    Ok(Fit { theta, stats, iterations, converged, scores })
}

pub(super) fn total_log_likelihood(stats: &[Option<FrameStats>]) -> f64 {
    stats.iter().flatten().map(|s| s.log_likelihood).sum()
}

/// The E-step over all frames (in parallel; the result is in frame order, so
/// it does not depend on the thread count). `None` for a frame no
/// association explains.
fn e_step(
    model: &SensorModel,
    landmarks: &[crate::map::Landmark],
    frames: &[CalibrationFrame],
    config: &LikelihoodConfig,
) -> Result<Vec<Option<FrameStats>>, CalibrationError> {
    frames
        .par_iter()
        .enumerate()
        .map_init(
            || (AssociationTerms::default(), Scratch::default()),
            |(terms, scratch), (index, f)| {
                let error = |source| CalibrationError::Detection { frame: index, t_ns: f.t_ns, source };
                let prepared = model.prepare(&f.detections).map_err(error)?;
                model.association_terms(&f.pose, landmarks, &prepared, terms).map_err(error)?;
                let ll = log_likelihood(terms, config, scratch)?.log_likelihood;
                if !ll.is_finite() {
                    // Exactly zero: no association explains the frame (left out, counted).
                    return Ok(None);
                }
                let m = association_marginals(terms, config, scratch)?;
                let mut stats = FrameStats {
                    log_likelihood: ll,
                    detections: f.detections.len(),
                    clutter: m.clutter.iter().sum(),
                    approximate: m.approximate,
                    ..FrameStats::default()
                };
                for (i, &o) in terms.objects.iter().enumerate() {
                    let landmark = &landmarks[o];
                    let Some((range, beta)) = model.observe(&f.pose, landmark.position) else { continue };
                    stats.in_view.push((range, (1.0 - m.missed[i]).clamp(0.0, 1.0)));
                    for (j, d) in f.detections.iter().enumerate() {
                        let weight = m.p(i, j);
                        if weight > NEGLIGIBLE {
                            stats.pairs.push(Pair {
                                detected: d.class.0,
                                truth: landmark.class.0,
                                score: d.score,
                                bearing_error: wrap_angle(d.bearing_rad - beta),
                                weight,
                            });
                        }
                    }
                }
                Ok(Some(stats))
            },
        )
        .collect()
}

/// The M-step's closed forms and 1-D searches, with frame `f` counted
/// `multiplicity[f]` times (a bootstrap resample), or once each.
pub(super) fn scalars(
    stats: &[Option<FrameStats>],
    multiplicity: Option<&[u32]>,
    k: usize,
    prior: f64,
    max_range_m: f64,
) -> Scalars {
    let times = |f: usize| multiplicity.map_or(1.0, |m| m[f] as f64);
    let mut frames = 0.0;
    let mut clutter = 0.0;
    let mut counts = vec![0.0; k * k];
    let (mut sq, mut w) = (vec![0.0; k], vec![0.0; k]);
    const BINS: usize = 2000;
    let bin_width = max_range_m / BINS as f64;
    // Per range bin: detected mass, missed mass, sum of r^2 over its objects, objects.
    let mut bins = vec![(0.0, 0.0, 0.0, 0.0); BINS];
    for (f, s) in stats.iter().enumerate() {
        let Some(s) = s else { continue };
        let n = times(f);
        if n == 0.0 {
            continue;
        }
        frames += n;
        clutter += n * s.clutter;
        for p in &s.pairs {
            counts[p.detected * k + p.truth] += n * p.weight;
            sq[p.truth] += n * p.weight * p.bearing_error * p.bearing_error;
            w[p.truth] += n * p.weight;
        }
        for &(r, d) in &s.in_view {
            let b = &mut bins[((r / bin_width) as usize).min(BINS - 1)];
            b.0 += n * d;
            b.1 += n * (1.0 - d);
            b.2 += n * r * r;
            b.3 += n;
        }
    }
    let bins: Vec<(f64, f64, f64)> = bins.into_iter().filter(|b| b.3 > 0.0).map(|b| (b.0, b.1, b.2 / b.3)).collect();
    let (p_d0, sigma_d_m) = fit_detection(&bins, max_range_m);
    let mut confusion = vec![0.0; k * k];
    for t in 0..k {
        let column: f64 = (0..k).map(|c| counts[c * k + t]).sum::<f64>() + k as f64 * prior;
        for c in 0..k {
            confusion[c * k + t] = if column > 0.0 { (counts[c * k + t] + prior) / column } else { 1.0 / k as f64 };
        }
    }
    let pooled = w.iter().sum::<f64>();
    let sigma = |sq: f64, w: f64| (sq / w).sqrt().clamp(1e-4, 3.0);
    Scalars {
        clutter_rate: if frames > 0.0 { (clutter / frames).max(PROBABILITY_MARGIN) } else { PROBABILITY_MARGIN },
        p_d0,
        sigma_d_m,
        sigma_bearing_rad: if pooled > 0.0 { sigma(sq.iter().sum(), pooled) } else { 3.0 },
        sigma_bearing_per_class: (0..k).map(|t| (w[t] >= 1.0).then(|| sigma(sq[t], w[t]))).collect(),
        counts,
        confusion,
    }
}

/// Maximises `sum_b [D_b ln(p g_b) + M_b ln(1 - p g_b)]` with
/// `g_b = exp(-r_b^2 / sigma^2)`, eq. (2) as a weighted Bernoulli likelihood.
/// `bins` are `(detected mass, missed mass, mean r^2)`.
fn fit_detection(bins: &[(f64, f64, f64)], max_range_m: f64) -> (f64, f64) {
    let detected: f64 = bins.iter().map(|b| b.0).sum();
    if !(detected > 0.0) {
        return (PROBABILITY_MARGIN, max_range_m);
    }
    // For a given sigma the problem in p is concave: bisection on the derivative.
    let best_p = |inv_sq: f64| -> (f64, f64) {
        let g: Vec<f64> = bins.iter().map(|b| (-b.2 * inv_sq).exp()).collect();
        let slope = |p: f64| detected / p - bins.iter().zip(&g).map(|(b, g)| b.1 * g / (1.0 - p * g)).sum::<f64>();
        let (mut lo, mut hi) = (PROBABILITY_MARGIN, 1.0 - PROBABILITY_MARGIN);
        if slope(hi) > 0.0 {
            lo = hi;
        } else {
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if slope(mid) > 0.0 { lo = mid } else { hi = mid }
            }
        }
        let p = lo;
        let ll =
            bins.iter().zip(&g).map(|(b, g)| b.0 * (p * g).ln() + b.1 * (1.0 - p * g).max(1e-300).ln()).sum::<f64>();
        (p, ll)
    };
    let profile = |t: f64| best_p((-2.0 * t).exp());
    // Golden section over ln sigma_d from a hundredth of the range to a hundred ranges.
    let (mut a, mut b) = ((0.01 * max_range_m).ln(), (100.0 * max_range_m).ln());
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - ratio * (b - a), a + ratio * (b - a));
    let (mut fc, mut fd) = (profile(c).1, profile(d).1);
    for _ in 0..80 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - ratio * (b - a);
            fc = profile(c).1;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + ratio * (b - a);
            fd = profile(d).1;
        }
    }
    let t = 0.5 * (a + b);
    (profile(t).0, t.exp())
}

fn apply(theta: &mut SensorModelParams, s: &Scalars) {
    let k = theta.classes.len();
    theta.clutter.rate = s.clutter_rate;
    theta.detection.p_d0 = s.p_d0;
    theta.detection.sigma_d_m = s.sigma_d_m;
    theta.observation.sigma_bearing_rad = s.sigma_bearing_rad;
    theta.observation.confusion = ConfusionMatrix(nalgebra::DMatrix::from_fn(k, k, |c, t| s.confusion[c * k + t]));
}

/// The score densities of the M-step, one per (detected, true) pair.
fn score_densities(
    stats: &[Option<FrameStats>],
    theta: &SensorModelParams,
    params: &CalibrationParams,
) -> (ScoreTable, Vec<ScorePair>) {
    let k = theta.classes.len();
    let range = theta.observation.score_range;
    let mut samples: Vec<Vec<(f64, f64)>> = vec![Vec::new(); k * k];
    for p in stats.iter().flatten().flat_map(|s| &s.pairs) {
        samples[p.detected * k + p.truth].push((p.score, p.weight));
    }
    let nodes = params.score_nodes.max(2);
    let uniform = 1.0 / (range[1] - range[0]);
    let mut pairs = Vec::with_capacity(k * k);
    let densities = samples
        .iter()
        .enumerate()
        .map(|(slot, s)| {
            let n_eff = kde::effective_samples(s);
            let (detected, truth) = (theta.classes[slot / k].clone(), theta.classes[slot % k].clone());
            let fit = (n_eff >= params.min_score_samples).then(|| kde::fit(s, range, nodes)).flatten();
            match fit {
                Some(fit) => {
                    pairs.push(ScorePair {
                        detected,
                        truth,
                        effective_samples: n_eff,
                        bandwidth: Some(fit.bandwidth),
                        fallback: None,
                    });
                    fit.values.iter().map(|v| (1.0 - params.score_floor) * v + params.score_floor * uniform).collect()
                }
                None => {
                    pairs.push(ScorePair {
                        detected,
                        truth,
                        effective_samples: n_eff,
                        bandwidth: None,
                        fallback: Some(if n_eff < params.min_score_samples {
                            format!(
                                "{n_eff:.1} effective samples (fewer than {}): uniform over the score range",
                                params.min_score_samples
                            )
                        } else {
                            "no usable kernel density: uniform over the score range".to_string()
                        }),
                    });
                    vec![uniform; nodes]
                }
            }
        })
        .collect();
    (ScoreTable { classes: k, densities }, pairs)
}
