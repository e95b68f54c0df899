//! Posterior predictive check of a frame's detections (beyond the paper):
//! do this frame's detections `Z` fit as well as the belief predicts? It
//! feeds the lost indicator (`status`), where a kidnapping or a wrong mode
//! shows as frames that keep fitting worse than predicted, even when each of
//! them fits about as well as clutter (a fit trend alone misses that: in a
//! sparse map a wrong pose explains a frame nearly as well as clutter does,
//! and a frame with nothing in view fits the right pose no better).
//!
//! `K` poses `x_1..x_K` are drawn from the predicted belief by weight
//! (systematic). The frame's fit, as in `status`, is the log mean set
//! likelihood (eq. (8)) relative to the all-clutter likelihood (eq. (5)):
//!
//! `f(Z) = ln (1/K) sum_k p(Z | x_k) - ln p(Z | clutter only)`.
//!
//! If the belief is right, the robot is one more draw from it, so replicated
//! sets `Z^m ~ p(Z | x_m)` (`model::sample_detections`), each scored without
//! its own pose, `f_-m(Z^m) = ln 1/(K-1) sum_(k != m) p(Z^m | x_k) - ln p(Z^m
//! | clutter only)`, are exchangeable with the observed set (a posterior
//! predictive check, Gelman, Meng and Stern 1996). Their mean and standard
//! deviation say what fit to expect at this frame: more when objects are
//! in view, 0 with spread 0 (up to rounding) when nothing is. The check's statistic
//! is the shortfall `(mean - f(Z)) / max(sd, min_sd)`, capped at 3, and
//! `status` accumulates `shortfall - allowance` over frames (Page's CUSUM;
//! with `min_sd` a frame with nothing in view adds `-allowance`).

use rayon::prelude::*;

use crate::geometry::Pose2;
use crate::likelihood::Scratch;
use crate::likelihood::reference::log_sum_exp;
use crate::model::{PreparedDetections, SensorModel, sample_detections};
use crate::rng::{Purpose, stream};

/// Settings of the predictive check. The defaults were chosen on the
/// kidnapping study's fig4 runs (seeds 1-10, 2920 tracking frames before
/// the kidnapping; `semloc eval --kidnap-seeds 10`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PredictiveCheck {
    /// Poses drawn from the belief, and replicated detection sets (default
    /// 32: about K^2 = 1000 set likelihoods per frame, about 0.7 ms on 2
    /// cores in a fig4 5K replay: a quarter of its step; 16 or 24
    /// re-converged after a kidnapping less often).
    pub samples: usize,
    /// Smallest standard deviation (nats) a frame's expected fit is given
    /// (default 0.5), so that frames with little in view do not weigh more.
    pub min_sd_nats: f64,
    /// Shortfall (in standard deviations) tolerated per frame: the CUSUM's
    /// reference value (default 0.25: half the shift of about 0.5 sd seen
    /// after a kidnapping in fig4). A frame that fits better than expected
    /// takes off more than the allowance: the sum has no floor per frame.
    pub allowance: f64,
    /// Accumulated shortfall at which the filter reports itself lost
    /// (default 5). It reports itself converged again only once it has
    /// fallen below half of that.
    pub threshold: f64,
}

impl Default for PredictiveCheck {
    fn default() -> Self {
        Self {
            samples: 32,
            min_sd_nats: 0.5,
            allowance: 0.25,
            threshold: 5.0,
        }
    }
}

impl PredictiveCheck {
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.samples >= 2
            && self.min_sd_nats.is_finite()
            && self.min_sd_nats > 0.0
            && self.allowance.is_finite()
            && self.allowance >= 0.0
            && self.threshold.is_finite()
            && self.threshold > 0.0;
        if ok {
            Ok(())
        } else {
            Err(format!(
                "the predictive check needs samples >= 2, min_sd_nats > 0, allowance >= 0 and threshold > 0, got {self:?}"
            ))
        }
    }

    /// One frame's contribution to the CUSUM: its shortfall minus the allowance.
    pub fn increment(&self, r: &Residual) -> f64 {
        // An observed set no pick explains at all (`-inf`) is the worst shortfall.
        let shortfall = if r.fit == f64::NEG_INFINITY { 3.0 } else { ((r.expected - r.fit) / r.sd.max(self.min_sd_nats)).min(3.0) };
        shortfall - self.allowance
    }
}

/// A frame's fit against what the belief predicts (nats).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Residual {
    /// `f(Z)` of the observed detections.
    pub fit: f64,
    /// Mean and standard deviation of the replicated fits `f_-m(Z^m)`.
    pub expected: f64,
    pub sd: f64,
}

/// `ln p(Z | clutter only)` for `n` detections: eq. (5), the reference of every fit.
pub fn log_clutter_only(model: &SensorModel, n: usize) -> f64 {
    let lambda = model.clutter_rate();
    -lambda + n as f64 * (lambda * model.clutter_density()).ln()
}

/// `ln (1/n) sum exp(v)` over `values` (NaN when one is +inf).
fn log_mean_exp(values: &[f64]) -> f64 {
    log_sum_exp(values) - (values.len() as f64).ln()
}

/// The frame's [`Residual`] (module doc). `picks` are the drawn particles,
/// `prepared` what `log_likelihood` needs of each (the pose itself, or what
/// can be computed once for all sets: its objects in view), and `ids`
/// which particle each is (systematic draws repeat heavy particles: a
/// replicated set is scored without every copy of its own), `observed`
/// their log-likelihoods of the frame's `n_observed` detections,
/// `log_likelihood` the filter's `ln p(Z | x)` (with its work buffers).
/// `None` when a replicated set cannot be drawn or scored (a score model the
/// sampler does not know), when all picks are one particle, without clutter
/// (no reference), or when `prepared` or `ids` is not one per pick.
#[allow(clippy::too_many_arguments)]
pub fn residual<P: Sync, F>(
    model: &SensorModel,
    landmarks: &[crate::map::Landmark],
    picks: &[Pose2],
    prepared: &[P],
    ids: &[usize],
    observed: &[f64],
    n_observed: usize,
    seed: u64,
    frame: u64,
    log_likelihood: F,
) -> Option<Residual>
where
    F: Fn(&P, &PreparedDetections, &mut Scratch) -> Option<f64> + Sync,
{
    if model.clutter_rate() <= 0.0 || picks.len() < 2 || ids.len() != picks.len() || prepared.len() != picks.len() || ids.iter().all(|i| *i == ids[0]) {
        return None;
    }
    let fit = log_mean_exp(observed) - log_clutter_only(model, n_observed);
    if fit.is_nan() || fit == f64::INFINITY {
        return None;
    }
    let replicated: Option<Vec<f64>> = (0..picks.len())
        .into_par_iter()
        .with_min_len(8)
        .map_init(
            Scratch::default,
            |scratch, m| {
                let mut rng = stream(seed, frame, Purpose::Check, m as u64);
                let z = model
                    .prepare(&sample_detections(model, landmarks, &picks[m], &mut rng).ok()?)
                    .ok()?;
                let lls: Option<Vec<f64>> = prepared
                    .iter()
                    .zip(ids)
                    .filter(|(_, id)| **id != ids[m])
                    .map(|(x, _)| log_likelihood(x, &z, scratch))
                    .collect();
                let r = log_mean_exp(&lls?) - log_clutter_only(model, z.len());
                (!r.is_nan() && r != f64::INFINITY).then_some(r)
            },
        )
        .collect();
    // A replicated set no other pose explains at all is the worst fit of `status`.
    let replicated: Vec<f64> = replicated?
        .into_iter()
        .map(|r| r.max(super::status::WORST_FIT_NATS))
        .collect();
    let n = replicated.len() as f64;
    let expected = replicated.iter().sum::<f64>() / n;
    let sd = (replicated
        .iter()
        .map(|r| (r - expected).powi(2))
        .sum::<f64>()
        / (n - 1.0))
        .sqrt();
    Some(Residual { fit, expected, sd })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::likelihood::{LikelihoodConfig, set_log_likelihood_among};
    use crate::map::{Landmark, SemanticMap};
    use crate::model::{ClassId, SensorModelParams};
    use rand::Rng;

    fn world() -> (SensorModel, SemanticMap) {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let landmarks = (0..30)
            .map(|k| Landmark {
                id: k,
                class: ClassId((k % 2) as usize),
                position: [((k * 7) % 23) as f64 + 0.5, ((k * 11) % 19) as f64 + 0.5],
                yaw_rad: 0.0,
            })
            .collect();
        (
            model.clone(),
            SemanticMap::new(model.classes().to_vec(), landmarks).unwrap(),
        )
    }

    fn ll(
        model: &SensorModel,
        map: &SemanticMap,
    ) -> impl Fn(&Pose2, &PreparedDetections, &mut Scratch) -> Option<f64> + Sync
    {
        let (model, landmarks) = (model.clone(), map.landmarks().to_vec());
        move |x, z, scratch| {
            let all: Vec<u32> = (0..landmarks.len() as u32).collect();
            set_log_likelihood_among(
                &model,
                x,
                &landmarks,
                &all,
                z,
                &LikelihoodConfig::default(),
                scratch,
            )
            .ok()
            .map(|s| s.log_likelihood)
        }
    }

    /// Mean CUSUM increment over frames with detections drawn at `truth`
    /// while the belief is a cloud around `belief`: poses on a 0.2 m line
    /// through it, at random, and the truth one more draw from it when the
    /// belief is right (exchangeable, as the check assumes).
    fn mean_increment(truth: Pose2, belief: Pose2, frames: u64) -> f64 {
        let (model, map) = world();
        let check = PredictiveCheck::default();
        let f = ll(&model, &map);
        let mut total = 0.0;
        for frame in 1..=frames {
            let mut rng = stream(7, frame, Purpose::Simulation, 0);
            let mut around = |p: Pose2| {
                let d = (rng.random::<f64>() - 0.5) * 0.2;
                Pose2::new(p.x + d, p.y - d, p.theta + 0.3 * d)
            };
            let picks: Vec<Pose2> = (0..check.samples).map(|_| around(belief)).collect();
            let at = if truth == belief {
                around(truth)
            } else {
                truth
            };
            let z = model
                .prepare(&sample_detections(&model, map.landmarks(), &at, &mut rng).unwrap())
                .unwrap();
            let observed: Vec<f64> = picks
                .iter()
                .map(|x| f(x, &z, &mut Scratch::default()).unwrap())
                .collect();
            total += check.increment(
                &residual(
                    &model,
                    map.landmarks(),
                    &picks,
                    &picks,
                    &(0..picks.len()).collect::<Vec<_>>(),
                    &observed,
                    z.len(),
                    1,
                    frame,
                    &f,
                )
                .unwrap(),
            );
        }
        total / frames as f64
    }

    #[test]
    fn the_shortfall_drifts_down_when_the_belief_is_right_and_up_when_kidnapped() {
        let truth = Pose2::new(8.0, 6.0, 0.4);
        let right = mean_increment(truth, truth, 400);
        let wrong = mean_increment(truth, Pose2::new(15.0, 12.0, 2.5), 100);
        assert!(right < -0.1, "right belief: mean increment {right}");
        assert!(wrong > 0.5, "wrong belief: mean increment {wrong}");
    }

    #[test]
    fn a_replicated_set_is_scored_without_every_copy_of_its_own_particle() {
        let (model, map) = world();
        let f = ll(&model, &map);
        // Four particles 1.5 m apart, each picked 8 times (a converged,
        // resampled cloud repeats its heavy particles).
        let ids: Vec<usize> = (0..32).map(|k| k / 8).collect();
        let picks: Vec<Pose2> = ids.iter().map(|&i| Pose2::new(6.0 + 1.5 * i as f64, 6.0, 0.4)).collect();
        let z = model.prepare(&sample_detections(&model, map.landmarks(), &Pose2::new(7.0, 6.0, 0.4), &mut stream(3, 1, Purpose::Simulation, 0)).unwrap()).unwrap();
        let observed: Vec<f64> = picks.iter().map(|x| f(x, &z, &mut Scratch::default()).unwrap()).collect();
        let by_particle = residual(&model, map.landmarks(), &picks, &picks, &ids, &observed, z.len(), 1, 1, &f).unwrap();
        let by_slot = residual(&model, map.landmarks(), &picks, &picks, &(0..32).collect::<Vec<_>>(), &observed, z.len(), 1, 1, &f).unwrap();
        // By slot, each replicated set would still meet 7 copies of the pose that made it.
        assert!(by_particle.expected < by_slot.expected - 0.5, "{by_particle:?} vs {by_slot:?}");
        assert_eq!(by_particle.fit, by_slot.fit);
        // All picks one particle: nothing to score a replicated set with.
        assert_eq!(residual(&model, map.landmarks(), &picks, &picks, &[0; 32], &observed, z.len(), 1, 1, &f), None);
    }

    #[test]
    fn nothing_in_view_gives_a_zero_residual_and_no_evidence() {
        let (model, map) = world();
        let f = ll(&model, &map);
        // Far outside the map, looking away: no object within range.
        let picks: Vec<Pose2> = (0..32).map(|k| Pose2::new(200.0 + 0.01 * k as f64, 200.0, 0.0)).collect();
        let z = model.prepare(&sample_detections(&model, map.landmarks(), &picks[0], &mut stream(3, 1, Purpose::Simulation, 0)).unwrap()).unwrap();
        let observed: Vec<f64> = picks.iter().map(|x| f(x, &z, &mut Scratch::default()).unwrap()).collect();
        let r = residual(&model, map.landmarks(), &picks, &picks, &(0..32).collect::<Vec<_>>(), &observed, z.len(), 1, 1, &f).unwrap();
        assert!(r.fit.abs() < 1e-9 && r.expected.abs() < 1e-9 && r.sd < 1e-9, "{r:?}");
        let c = PredictiveCheck::default();
        assert!((c.increment(&r) + c.allowance).abs() < 1e-6);
    }

    #[test]
    fn the_residual_is_the_same_with_one_and_two_threads() {
        let (model, map) = world();
        let f = ll(&model, &map);
        let picks: Vec<Pose2> = (0..32).map(|k| Pose2::new(8.0 + 0.02 * k as f64, 6.0, 0.4)).collect();
        let z = model.prepare(&sample_detections(&model, map.landmarks(), &picks[5], &mut stream(4, 1, Purpose::Simulation, 0)).unwrap()).unwrap();
        let observed: Vec<f64> = picks.iter().map(|x| f(x, &z, &mut Scratch::default()).unwrap()).collect();
        let ids: Vec<usize> = (0..32).collect();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| residual(&model, map.landmarks(), &picks, &picks, &ids, &observed, z.len(), 9, 3, &f))
        };
        let (one, two) = (run(1).unwrap(), run(2).unwrap());
        assert_eq!((one.fit.to_bits(), one.expected.to_bits(), one.sd.to_bits()), (two.fit.to_bits(), two.expected.to_bits(), two.sd.to_bits()));
    }

    #[test]
    fn an_unexplained_frame_is_the_most_evidence() {
        let c = PredictiveCheck::default();
        assert_eq!(
            c.increment(&Residual {
                fit: 0.0,
                expected: 0.0,
                sd: 0.0
            }),
            -c.allowance
        );
        assert_eq!(
            c.increment(&Residual {
                fit: f64::NEG_INFINITY,
                expected: 2.0,
                sd: 1.0
            }),
            3.0 - c.allowance
        );
        assert_eq!(
            c.increment(&Residual {
                fit: -40.0,
                expected: 2.0,
                sd: 1.0
            }),
            3.0 - c.allowance
        );
        assert!(
            (c.increment(&Residual {
                fit: 1.0,
                expected: 2.0,
                sd: 2.0
            }) - (0.5 - c.allowance))
                .abs()
                < 1e-12
        );
    }
}
