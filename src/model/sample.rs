//! Drawing detection sets from the model, eq. (2)-(4) (for the simulator
//! and the filter's predictive check): each object in the field of view is
//! detected with probability `p_d` (eq. (2)), its class drawn from the
//! confusion matrix, its score from `p_s`, its bearing with the Gaussian
//! noise of eq. (3) truncated to the field of view (every detection of an
//! object in view is reported, so the detection probability is eq. (2)
//! alone); false alarms are Poisson(`lambda`) with class, score and bearing
//! uniform (eq. (4)). The set is shuffled: a set has no order. An uncertain
//! landmark (`LandmarkUncertainty`) is detected with its existence
//! probability times `p_d` and with its widened bearing noise, as the
//! filter's likelihood has it.
//!
//! [`sample_detections_mismatched`] draws what a real detector reports
//! instead (beyond the paper, for `sim::realism`): objects have a width, so
//! one whose centre is just outside the view is still seen at the image
//! edge, and the box centre is the centre of the visible part, clipped to
//! the image; scores follow other densities than the model's; an object is
//! now and then reported twice.

use rand::Rng;
use rand::seq::SliceRandom;
use rand_distr::{Beta, Distribution, Normal as NormalDist, Poisson, StandardNormal};

use super::{ClassId, Detection, Landmark, ModelError, ScoreModel, SensorModel};
use crate::geometry::{Pose2, wrap_angle};

/// Draws one detection set at `pose` among `landmarks` from the model.
/// Landmarks out of range draw nothing, so any superset of those in range,
/// in the same order (e.g. `map::LandmarkGrid::candidates`), gives the same
/// set as the whole map.
pub fn sample_detections<'a, R: Rng>(
    model: &SensorModel,
    landmarks: impl IntoIterator<Item = &'a Landmark>,
    pose: &Pose2,
    rng: &mut R,
) -> Result<Vec<Detection>, ModelError> {
    sample_detections_mismatched(model, landmarks, pose, None, rng)
}

/// Scores drawn from Beta densities `(a, b)` stretched over the score range,
/// in place of the model's `p_s`: objects detected as their own class,
/// objects detected as another class, false alarms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoreMismatch {
    pub matched: (f64, f64),
    pub mismatched: (f64, f64),
    pub clutter: (f64, f64),
}

/// How a real detector departs from eq. (2)-(4) (`None` in
/// [`sample_detections_mismatched`]: not at all).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorMismatch {
    /// Width of every object (m), seen face-on from the camera. An object
    /// spans `+-atan(w / 2r)` around its bearing; the part inside the view
    /// is what the detector sees: it is detected with eq. (2)'s `p_d` while
    /// at least half of it is in view, proportionally less below, and its
    /// bearing is the centre of that part plus eq. (3)'s noise, clipped to
    /// the image (not redrawn). 0: points, as the model has them.
    pub object_width_m: f64,
    /// Score densities (`None`: the model's).
    pub scores: Option<ScoreMismatch>,
    /// Probability that a detected object is reported a second time, with
    /// a bearing this far apart (standard deviation, rad).
    pub duplicate_probability: f64,
    pub duplicate_bearing_sd_rad: f64,
}

/// As [`sample_detections`], with a real detector's departures from the
/// model when `mismatch` is given (module doc).
pub fn sample_detections_mismatched<'a, R: Rng>(
    model: &SensorModel,
    landmarks: impl IntoIterator<Item = &'a Landmark>,
    pose: &Pose2,
    mismatch: Option<&DetectorMismatch>,
    rng: &mut R,
) -> Result<Vec<Detection>, ModelError> {
    Ok(sample_detections_sourced(model, landmarks, pose, mismatch, rng)?.into_iter().map(|(d, _)| d).collect())
}

/// As [`sample_detections_mismatched`], with each detection's source: the
/// position of its landmark in `landmarks`, `None` for a false alarm (the
/// same draws: the shuffle permutes the pairs as it did the detections).
pub fn sample_detections_sourced<'a, R: Rng>(
    model: &SensorModel,
    landmarks: impl IntoIterator<Item = &'a Landmark>,
    pose: &Pose2,
    mismatch: Option<&DetectorMismatch>,
    rng: &mut R,
) -> Result<Vec<(Detection, Option<usize>)>, ModelError> {
    let p = model.params();
    let classes = p.classes.len();
    let [s0, s1] = p.observation.score_range;
    let alpha = model.half_fov_rad();
    let sample_score = |rng: &mut R, detected: usize, truth: usize| -> Result<f64, ModelError> {
        match &p.observation.score {
            ScoreModel::Uniform => Ok(rng.random_range(s0..=s1)),
            ScoreModel::TruncatedNormal { matched, mismatched } => {
                let n = if detected == truth { matched } else { mismatched };
                let dist = NormalDist::new(n.mean, n.sd).map_err(|e| ModelError::CannotSample(e.to_string()))?;
                for _ in 0..10_000 {
                    let s = dist.sample(rng);
                    if (s0..=s1).contains(&s) {
                        return Ok(s);
                    }
                }
                Err(ModelError::CannotSample("truncated normal score model: rejection sampling failed".into()))
            }
            ScoreModel::Tabulated(table) => {
                let (c, t) = (ClassId(detected), ClassId(truth));
                let envelope = table.max_value(c, t);
                for _ in 0..100_000 {
                    let s = rng.random_range(s0..=s1);
                    if rng.random::<f64>() * envelope <= table.value_at([s0, s1], s, c, t) {
                        return Ok(s);
                    }
                }
                Err(ModelError::CannotSample("tabulated score model: rejection sampling failed".into()))
            }
            ScoreModel::Custom(_) => {
                Err(ModelError::CannotSample("the simulator cannot sample a custom score model".into()))
            }
        }
    };
    let beta_score = |rng: &mut R, (a, b): (f64, f64)| -> Result<f64, ModelError> {
        let u = Beta::new(a, b).map_err(|e| ModelError::CannotSample(e.to_string()))?.sample(rng);
        Ok(s0 + (s1 - s0) * u)
    };
    // The edge of the image, a hair inside so the box centre stays in it.
    let edge = alpha * (1.0 - 1e-6);
    let mut dets: Vec<(Detection, Option<usize>)> = Vec::new();
    for (source, l) in landmarks.into_iter().enumerate() {
        // Bearing of the object (the centre of its visible part when it has
        // a width) and the factor on p_d for the part out of view.
        let (r, beta, seen) = match mismatch.filter(|m| m.object_width_m > 0.0) {
            None => {
                let Some((r, beta)) = model.observe(pose, l.position) else {
                    continue;
                };
                (r, beta, 1.0)
            }
            Some(m) => {
                let Some((r, beta)) = model.range_bearing(pose, l.position) else {
                    continue;
                };
                let half = (0.5 * m.object_width_m / r.max(1e-9)).atan();
                let (lo, hi) = ((beta - half).max(-alpha), (beta + half).min(alpha));
                if hi <= lo {
                    continue;
                }
                (r, 0.5 * (lo + hi), ((hi - lo) / half).min(1.0))
            }
        };
        if rng.random::<f64>() >= model.pd_at_range_sq(r * r) * seen * l.uncertainty.existence {
            continue;
        }
        let column = p.observation.confusion.0.column(l.class.0);
        let mut u = rng.random::<f64>();
        let mut c = classes - 1;
        for k in 0..classes {
            if u < column[k] {
                c = k;
                break;
            }
            u -= column[k];
        }
        // Bearing noise of eq. (3), truncated to the field of view B: every
        // detection of an object in view is reported (the detection
        // probability is eq. (2) alone, as the model assumes).
        let sd = model.bearing_sd_rad(pose, l);
        let Some(m) = mismatch else {
            let b = loop {
                let noise: f64 = rng.sample(StandardNormal);
                let b = wrap_angle(beta + sd * noise);
                if b.abs() <= alpha {
                    break b;
                }
            };
            dets.push((
                Detection { class: ClassId(c), score: sample_score(rng, c, l.class.0)?, bearing_rad: b },
                Some(source),
            ));
            continue;
        };
        // A real detector: the box centre is clipped to the image, not redrawn.
        let noisy = |rng: &mut R, sd: f64, at: f64| -> f64 {
            let noise: f64 = rng.sample(StandardNormal);
            wrap_angle(at + sd * noise).clamp(-edge, edge)
        };
        let score = |rng: &mut R| match m.scores {
            None => sample_score(rng, c, l.class.0),
            Some(s) => beta_score(rng, if c == l.class.0 { s.matched } else { s.mismatched }),
        };
        let b = noisy(rng, sd, beta);
        dets.push((Detection { class: ClassId(c), score: score(rng)?, bearing_rad: b }, Some(source)));
        if m.duplicate_probability > 0.0 && rng.random::<f64>() < m.duplicate_probability {
            let bearing_rad = noisy(rng, m.duplicate_bearing_sd_rad, b);
            dets.push((Detection { class: ClassId(c), score: score(rng)?, bearing_rad }, Some(source)));
        }
    }
    if model.clutter_rate() > 0.0 {
        let k = Poisson::new(model.clutter_rate()).map_err(|e| ModelError::CannotSample(e.to_string()))?.sample(rng)
            as usize;
        for _ in 0..k {
            let class = ClassId(rng.random_range(0..classes));
            let score = match mismatch.and_then(|m| m.scores) {
                None => rng.random_range(s0..=s1),
                Some(s) => beta_score(rng, s.clutter)?,
            };
            dets.push((Detection { class, score, bearing_rad: rng.random_range(-alpha..=alpha) }, None));
        }
    }
    dets.shuffle(rng);
    Ok(dets)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::SensorModelParams;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn one_object(at: [f64; 2]) -> (SensorModel, Vec<Landmark>) {
        let model = SensorModel::new(SensorModelParams {
            clutter: crate::model::ClutterParams { rate: 0.0 },
            ..SensorModelParams::default()
        })
        .unwrap();
        (model, vec![Landmark { id: 0, class: ClassId(0), position: at, yaw_rad: 0.0, ..Default::default() }])
    }

    fn draws(
        model: &SensorModel,
        landmarks: &[Landmark],
        m: Option<&DetectorMismatch>,
        n: usize,
    ) -> Vec<Vec<Detection>> {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        (0..n)
            .map(|_| sample_detections_mismatched(model, landmarks, &Pose2::default(), m, &mut rng).unwrap())
            .collect()
    }

    const WIDE: DetectorMismatch = DetectorMismatch {
        object_width_m: 0.8,
        scores: None,
        duplicate_probability: 0.0,
        duplicate_bearing_sd_rad: 0.0,
    };

    #[test]
    fn without_a_mismatch_it_is_the_model_draw_for_draw() {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let map = crate::sim::random_map(model.classes(), 30, 12.0, 2).unwrap();
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(1));
        for k in 0..50 {
            let pose = Pose2::new(6.0, 6.0, 0.1 * k as f64);
            assert_eq!(
                sample_detections(&model, map.landmarks(), &pose, &mut a).unwrap(),
                sample_detections_mismatched(&model, map.landmarks(), &pose, None, &mut b).unwrap()
            );
        }
    }

    #[test]
    fn an_object_just_outside_the_view_is_seen_at_the_edge_of_the_image() {
        // 2 m away, 3 deg outside the 47 deg half angle: 11.3 deg half width.
        let beta = 50f64.to_radians();
        let (model, landmarks) = one_object([2.0 * beta.cos(), 2.0 * beta.sin()]);
        let alpha = model.half_fov_rad();
        assert!(draws(&model, &landmarks, None, 2000).iter().all(|d| d.is_empty()), "the model sees points only");
        let sets = draws(&model, &landmarks, Some(&WIDE), 4000);
        let seen: Vec<f64> = sets.iter().flatten().map(|d| d.bearing_rad).collect();
        let half = (0.4f64 / 2.0).atan();
        let visible = (beta - half, alpha);
        // Detected with p_d times twice the visible fraction of its width.
        let expected = model.pd_at_range_sq(4.0) * ((visible.1 - visible.0) / half).min(1.0);
        let rate = seen.len() as f64 / sets.len() as f64;
        assert!((rate - expected).abs() < 0.03, "rate {rate} vs {expected}");
        // Bearings about the visible part's centre, never past the edge, many clipped to it.
        assert!(seen.iter().all(|b| b.abs() <= alpha));
        let at_edge = seen.iter().filter(|b| (alpha - **b) < 1e-4).count() as f64 / seen.len() as f64;
        // The visible part's centre is 4.15 deg inside the edge: P(noise > 4.15 deg) of 4 deg is 0.15.
        assert!((at_edge - 0.15).abs() < 0.03, "{at_edge} of the boxes at the edge");
        // An object in the middle of the view: p_d exactly, bearings unbiased.
        let (model, centred) = one_object([3.0, 0.0]);
        let sets = draws(&model, &centred, Some(&WIDE), 4000);
        let rate = sets.iter().filter(|d| !d.is_empty()).count() as f64 / sets.len() as f64;
        assert!((rate - model.pd_at_range_sq(9.0)).abs() < 0.03, "{rate}");
        let mean = sets.iter().flatten().map(|d| d.bearing_rad).sum::<f64>() / sets.iter().flatten().count() as f64;
        assert!(mean.abs() < 0.01, "{mean}");
    }

    /// An uncertain landmark is detected at its existence times `p_d`, with
    /// its widened bearing noise: what the likelihood assumes of it.
    #[test]
    fn an_uncertain_landmark_draws_as_the_likelihood_has_it() {
        let (model, mut landmarks) = one_object([3.0, 0.0]);
        landmarks[0].uncertainty = crate::model::LandmarkUncertainty::isotropic(0.3, 0.6);
        let sets = draws(&model, &landmarks, None, 20_000);
        let rate = sets.iter().filter(|d| !d.is_empty()).count() as f64 / sets.len() as f64;
        assert!((rate - 0.6 * model.pd_at_range_sq(9.0)).abs() < 0.01, "{rate}");
        let b: Vec<f64> = sets.iter().flatten().map(|d| d.bearing_rad).collect();
        let sd = (b.iter().map(|x| x * x).sum::<f64>() / b.len() as f64).sqrt();
        let expected = model.bearing_sd_rad(&Pose2::default(), &landmarks[0]);
        assert!(expected > 1.2 * model.params().observation.sigma_bearing_rad);
        assert!((sd / expected - 1.0).abs() < 0.03, "{sd} {expected}");
    }

    #[test]
    fn duplicates_and_scores_follow_the_mismatch() {
        let (model, landmarks) = one_object([2.0, 0.0]);
        let m = DetectorMismatch {
            object_width_m: 0.0,
            scores: Some(ScoreMismatch { matched: (5.0, 2.0), mismatched: (2.0, 3.0), clutter: (2.0, 5.0) }),
            duplicate_probability: 0.2,
            duplicate_bearing_sd_rad: 0.02,
        };
        let sets = draws(&model, &landmarks, Some(&m), 5000);
        let seen: Vec<&Vec<Detection>> = sets.iter().filter(|d| !d.is_empty()).collect();
        let twice = seen.iter().filter(|d| d.len() == 2).count() as f64 / seen.len() as f64;
        assert!((twice - 0.2).abs() < 0.02, "{twice}");
        // Beta(5, 2) on [-0.5, 1.5] has mean -0.5 + 2 * 5 / 7 for the object's own class.
        let own: Vec<f64> =
            seen.iter().flat_map(|d| d.iter()).filter(|d| d.class == ClassId(0)).map(|d| d.score).collect();
        let mean = own.iter().sum::<f64>() / own.len() as f64;
        assert!((mean - (-0.5 + 2.0 * 5.0 / 7.0)).abs() < 0.02, "{mean}");
    }
}
