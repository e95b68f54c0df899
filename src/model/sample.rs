//! Drawing detection sets from the model, eq. (2)-(4) (for the simulator
//! and the filter's predictive check): each object in the field of view is
//! detected with probability `p_d` (eq. (2)), its class drawn from the
//! confusion matrix, its score from `p_s`, its bearing with the Gaussian
//! noise of eq. (3) truncated to the field of view (every detection of an
//! object in view is reported, so the detection probability is eq. (2)
//! alone); false alarms are Poisson(`lambda`) with class, score and bearing
//! uniform (eq. (4)). The set is shuffled: a set has no order.

use rand::Rng;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, Normal as NormalDist, Poisson, StandardNormal};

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
    let p = model.params();
    let classes = p.classes.len();
    let [s0, s1] = p.observation.score_range;
    let alpha = model.half_fov_rad();
    let sample_score = |rng: &mut R, detected: usize, truth: usize| -> Result<f64, ModelError> {
        match &p.observation.score {
            ScoreModel::Uniform => Ok(rng.random_range(s0..=s1)),
            ScoreModel::TruncatedNormal {
                matched,
                mismatched,
            } => {
                let n = if detected == truth {
                    matched
                } else {
                    mismatched
                };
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
            ScoreModel::Custom(_) => Err(ModelError::CannotSample("the simulator cannot sample a custom score model".into())),
        }
    };
    let mut dets = Vec::new();
    for l in landmarks {
        let Some((r, beta)) = model.observe(pose, l.position) else {
            continue;
        };
        if rng.random::<f64>() >= model.pd_at_range_sq(r * r) {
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
        let b = loop {
            let noise: f64 = rng.sample(StandardNormal);
            let b = wrap_angle(beta + p.observation.sigma_bearing_rad * noise);
            if b.abs() <= alpha {
                break b;
            }
        };
        dets.push(Detection {
            class: ClassId(c),
            score: sample_score(rng, c, l.class.0)?,
            bearing_rad: b,
        });
    }
    if model.clutter_rate() > 0.0 {
        let k = Poisson::new(model.clutter_rate())
            .map_err(|e| ModelError::CannotSample(e.to_string()))?
            .sample(rng) as usize;
        for _ in 0..k {
            dets.push(Detection {
                class: ClassId(rng.random_range(0..classes)),
                score: rng.random_range(s0..=s1),
                bearing_rad: rng.random_range(-alpha..=alpha),
            });
        }
    }
    dets.shuffle(rng);
    Ok(dets)
}
