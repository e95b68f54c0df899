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

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::geometry::Pose2;
use crate::likelihood::Scratch;
use crate::likelihood::reference::log_sum_exp;
use crate::model::{Detection, PreparedDetections, SensorModel};
use crate::rng::{Purpose, stream};

/// Fit of a frame nothing explains (and the floor of every fit), nats.
pub const WORST_FIT_NATS: f64 = -50.0;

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
    /// (default 8). It reports itself converged again only once it has
    /// fallen below half of that. The frames' shortfalls are about N(0, 1)
    /// while tracking, so with the allowance of 0.25 a threshold of 5 (the
    /// first default) raised a false report every 100-200 frames; 8, with
    /// the baseline, fewer than 1 per 1,000 (the sim-to-real study).
    pub threshold: f64,
    /// Rate of the running baseline of the shortfall (default 0.02 per
    /// frame, `StatusParams::alpha_slow`'s; 0: no baseline, the shortfall
    /// is taken at face value). A real detector departs from the model
    /// (objects seen at the image edge, duplicates, other score densities),
    /// so even a right belief leaves a steady shortfall, and a CUSUM of it
    /// reports a correctly tracking filter lost every hundred frames or so
    /// (issue "sim-to-real": 2.2-11 false reports per 1,000 frames on the
    /// realistic scenarios). The CUSUM accumulates the shortfall above its
    /// own level while the filter tracked (the mean of the first frames,
    /// then an exponential average, updated only while converged with
    /// little evidence): a change, as Page's test is meant to detect.
    pub baseline_rate: f64,
    /// Accumulated shortfall from which the filter already searches as if
    /// lost, in proportion (`suspicion`: 0 here, 1 at the threshold;
    /// default 5, the first default's threshold): the search starts as soon
    /// as it used to while the report waits for more evidence. fig4
    /// kidnapped at frame 150, seeds 1-20, re-converged within 60 s: 15
    /// with it, 12 without (the threshold at 5: 16, with 7 false `lost`
    /// reports in the 2,980 frames before the kidnapping, 0 at 8).
    pub search_from: f64,
    /// Largest baseline (in standard deviations; default 1): a belief
    /// whose frames fall short by more than that still raises evidence.
    pub max_baseline: f64,
}

impl Default for PredictiveCheck {
    fn default() -> Self {
        Self {
            samples: 32,
            min_sd_nats: 0.5,
            allowance: 0.25,
            threshold: 8.0,
            baseline_rate: 0.02,
            search_from: 5.0,
            max_baseline: 1.0,
        }
    }
}

impl PredictiveCheck {
    pub fn validate(&self) -> Result<(), super::FilterError> {
        let ok = self.samples >= 2
            && self.min_sd_nats.is_finite()
            && self.min_sd_nats > 0.0
            && self.allowance.is_finite()
            && self.allowance >= 0.0
            && self.threshold.is_finite()
            && self.threshold > 0.0
            && (0.0..=1.0).contains(&self.baseline_rate)
            && self.max_baseline.is_finite()
            && self.max_baseline >= 0.0
            && self.search_from.is_finite()
            && self.search_from >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(super::FilterError::InvalidParams(format!(
                "the predictive check needs samples >= 2, min_sd_nats > 0, allowance >= 0, threshold > 0, baseline_rate in [0, 1] and max_baseline >= 0, got {self:?}"
            )))
        }
    }

    /// How far `evidence` is from `search_from` to the threshold, in [0, 1].
    pub fn suspicion(&self, evidence: f64) -> f64 {
        if self.threshold <= self.search_from {
            0.0
        } else {
            ((evidence - self.search_from) / (self.threshold - self.search_from)).clamp(0.0, 1.0)
        }
    }

    /// A frame's shortfall in standard deviations, capped at 3.
    pub fn shortfall(&self, r: &Residual) -> f64 {
        // An observed set no pick explains at all (`-inf`) is the worst shortfall.
        if r.fit == f64::NEG_INFINITY { 3.0 } else { ((r.expected - r.fit) / r.sd.max(self.min_sd_nats)).min(3.0) }
    }

    /// One frame's contribution to the CUSUM: its shortfall above the
    /// `baseline`, minus the allowance.
    pub fn increment(&self, r: &Residual, baseline: f64) -> f64 {
        self.shortfall(r) - baseline - self.allowance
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

/// What the check asks of the filter at its drawn poses.
pub trait PoseScoring: Sync {
    /// What scoring several detection sets at one pose can share (the
    /// filter: its objects in view, or that the mapped area excludes it).
    type View: Send + Sync;
    /// The view of `pose`; `None` when it cannot be had.
    fn view(&self, pose: &Pose2) -> Option<Self::View>;
    /// A detection set drawn at `pose` from the model
    /// (`model::sample_detections`); `None` when it cannot be drawn (a score
    /// model the sampler does not know).
    fn sample(&self, pose: &Pose2, rng: &mut ChaCha8Rng) -> Option<Vec<Detection>>;
    /// The filter's `ln p(Z | x)` at a pose's view (with the caller's work buffers).
    fn log_likelihood(&self, view: &Self::View, z: &PreparedDetections, scratch: &mut Scratch) -> Option<f64>;
}

/// The frame's [`Residual`] (module doc). `picks` are the drawn particles
/// and `ids` which particle each is (systematic draws repeat heavy
/// particles: a replicated set is scored without every copy of its own),
/// `observed` their log-likelihoods of the frame's `n_observed`
/// detections. `None` when a view, a replicated set or its score cannot be
/// had, when all picks are one particle, without clutter (no reference),
/// or when `ids` is not one per pick.
pub fn residual(
    model: &SensorModel,
    picks: &[Pose2],
    ids: &[usize],
    observed: &[f64],
    n_observed: usize,
    seed: u64,
    frame: u64,
    scoring: &impl PoseScoring,
) -> Option<Residual> {
    if model.clutter_rate() <= 0.0 || picks.len() < 2 || ids.len() != picks.len() || ids.iter().all(|i| *i == ids[0]) {
        return None;
    }
    let fit = log_mean_exp(observed) - log_clutter_only(model, n_observed);
    if fit.is_nan() || fit == f64::INFINITY {
        return None;
    }
    // Each pick scores K - 1 replicated sets: its view is found once.
    let views: Vec<_> = picks.par_iter().map(|x| scoring.view(x)).collect::<Option<_>>()?;
    let replicated: Option<Vec<f64>> = (0..picks.len())
        .into_par_iter()
        .with_min_len(8)
        .map_init(Scratch::default, |scratch, m| {
            let mut rng = stream(seed, frame, Purpose::Check, m as u64);
            let z = model.prepare(&scoring.sample(&picks[m], &mut rng)?).ok()?;
            let lls: Option<Vec<f64>> = views
                .iter()
                .zip(ids)
                .filter(|(_, id)| **id != ids[m])
                .map(|(v, _)| scoring.log_likelihood(v, &z, scratch))
                .collect();
            let r = log_mean_exp(&lls?) - log_clutter_only(model, z.len());
            (!r.is_nan() && r != f64::INFINITY).then_some(r)
        })
        .collect();
    // A replicated set no other pose explains at all is the worst fit of `status`.
    let replicated: Vec<f64> = replicated?.into_iter().map(|r| r.max(WORST_FIT_NATS)).collect();
    let n = replicated.len() as f64;
    let expected = replicated.iter().sum::<f64>() / n;
    let sd = (replicated.iter().map(|r| (r - expected).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    Some(Residual { fit, expected, sd })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::likelihood::{LikelihoodConfig, set_log_likelihood_among};
    use crate::map::{Landmark, SemanticMap};
    use crate::model::{ClassId, SensorModelParams, sample_detections};
    use rand::Rng;

    fn world() -> (SensorModel, SemanticMap) {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let landmarks = (0..30)
            .map(|k| Landmark {
                id: k,
                class: ClassId((k % 2) as usize),
                position: [((k * 7) % 23) as f64 + 0.5, ((k * 11) % 19) as f64 + 0.5],
                yaw_rad: 0.0,
                ..Default::default()
            })
            .collect();
        (model.clone(), SemanticMap::new(model.classes().to_vec(), landmarks).unwrap())
    }

    /// The check's view of a test world: every landmark scored, the pose its own view.
    struct Scoring {
        model: SensorModel,
        landmarks: Vec<Landmark>,
    }

    impl PoseScoring for Scoring {
        type View = Pose2;
        fn view(&self, pose: &Pose2) -> Option<Pose2> {
            Some(*pose)
        }
        fn sample(&self, pose: &Pose2, rng: &mut ChaCha8Rng) -> Option<Vec<Detection>> {
            sample_detections(&self.model, &self.landmarks, pose, rng).ok()
        }
        fn log_likelihood(&self, x: &Pose2, z: &PreparedDetections, scratch: &mut Scratch) -> Option<f64> {
            let all: Vec<u32> = (0..self.landmarks.len() as u32).collect();
            set_log_likelihood_among(&self.model, x, &self.landmarks, &all, z, &LikelihoodConfig::default(), scratch)
                .ok()
                .map(|s| s.log_likelihood)
        }
    }

    impl Scoring {
        fn new() -> Self {
            let (model, map) = world();
            Self { model, landmarks: map.landmarks().to_vec() }
        }

        /// A detection set drawn at `at` (stream `rng`) and the picks' log-likelihoods of it.
        fn frame(&self, at: &Pose2, picks: &[Pose2], rng: &mut ChaCha8Rng) -> (PreparedDetections, Vec<f64>) {
            let z = self.model.prepare(&self.sample(at, rng).unwrap()).unwrap();
            let observed = picks.iter().map(|x| self.log_likelihood(x, &z, &mut Scratch::default()).unwrap()).collect();
            (z, observed)
        }

        /// [`residual`] of a frame at `at` for `picks` (particles `ids`).
        fn residual(
            &self,
            at: &Pose2,
            picks: &[Pose2],
            ids: &[usize],
            rng: &mut ChaCha8Rng,
            seed: u64,
            frame: u64,
        ) -> Option<Residual> {
            let (z, observed) = self.frame(at, picks, rng);
            residual(&self.model, picks, ids, &observed, z.len(), seed, frame, self)
        }
    }

    /// Mean CUSUM increment over frames with detections drawn at `truth`
    /// while the belief is a cloud around `belief`: poses on a 0.2 m line
    /// through it, at random, and the truth one more draw from it when the
    /// belief is right (exchangeable, as the check assumes).
    fn mean_increment(truth: Pose2, belief: Pose2, frames: u64) -> f64 {
        let scoring = Scoring::new();
        let check = PredictiveCheck::default();
        let ids: Vec<usize> = (0..check.samples).collect();
        let mut total = 0.0;
        for frame in 1..=frames {
            let mut rng = stream(7, frame, Purpose::Simulation, 0);
            let mut around = |p: Pose2| {
                let d = (rng.random::<f64>() - 0.5) * 0.2;
                Pose2::new(p.x + d, p.y - d, p.theta + 0.3 * d)
            };
            let picks: Vec<Pose2> = (0..check.samples).map(|_| around(belief)).collect();
            let at = if truth == belief { around(truth) } else { truth };
            total += check.increment(&scoring.residual(&at, &picks, &ids, &mut rng, 1, frame).unwrap(), 0.0);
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
        let s = Scoring::new();
        // Four particles 1.5 m apart, each picked 8 times (a converged,
        // resampled cloud repeats its heavy particles).
        let ids: Vec<usize> = (0..32).map(|k| k / 8).collect();
        let picks: Vec<Pose2> = ids.iter().map(|&i| Pose2::new(6.0 + 1.5 * i as f64, 6.0, 0.4)).collect();
        let (z, observed) = s.frame(&Pose2::new(7.0, 6.0, 0.4), &picks, &mut stream(3, 1, Purpose::Simulation, 0));
        let by_particle = residual(&s.model, &picks, &ids, &observed, z.len(), 1, 1, &s).unwrap();
        let by_slot = residual(&s.model, &picks, &(0..32).collect::<Vec<_>>(), &observed, z.len(), 1, 1, &s).unwrap();
        // By slot, each replicated set would still meet 7 copies of the pose that made it.
        assert!(by_particle.expected < by_slot.expected - 0.5, "{by_particle:?} vs {by_slot:?}");
        assert_eq!(by_particle.fit, by_slot.fit);
        // All picks one particle: nothing to score a replicated set with.
        assert_eq!(residual(&s.model, &picks, &[0; 32], &observed, z.len(), 1, 1, &s), None);
    }

    #[test]
    fn nothing_in_view_gives_a_zero_residual_and_no_evidence() {
        let s = Scoring::new();
        // Far outside the map, looking away: no object within range.
        let picks: Vec<Pose2> = (0..32).map(|k| Pose2::new(200.0 + 0.01 * k as f64, 200.0, 0.0)).collect();
        let r = s
            .residual(&picks[0], &picks, &(0..32).collect::<Vec<_>>(), &mut stream(3, 1, Purpose::Simulation, 0), 1, 1)
            .unwrap();
        assert!(r.fit.abs() < 1e-9 && r.expected.abs() < 1e-9 && r.sd < 1e-9, "{r:?}");
        let c = PredictiveCheck::default();
        assert!((c.increment(&r, 0.0) + c.allowance).abs() < 1e-6);
    }

    #[test]
    fn the_residual_is_the_same_with_one_and_two_threads() {
        let s = Scoring::new();
        let picks: Vec<Pose2> = (0..32).map(|k| Pose2::new(8.0 + 0.02 * k as f64, 6.0, 0.4)).collect();
        let (z, observed) = s.frame(&picks[5], &picks, &mut stream(4, 1, Purpose::Simulation, 0));
        let ids: Vec<usize> = (0..32).collect();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| residual(&s.model, &picks, &ids, &observed, z.len(), 9, 3, &s))
        };
        let (one, two) = (run(1).unwrap(), run(2).unwrap());
        assert_eq!(
            (one.fit.to_bits(), one.expected.to_bits(), one.sd.to_bits()),
            (two.fit.to_bits(), two.expected.to_bits(), two.sd.to_bits())
        );
    }

    #[test]
    fn an_unexplained_frame_is_the_most_evidence() {
        let c = PredictiveCheck::default();
        assert_eq!(c.increment(&Residual { fit: 0.0, expected: 0.0, sd: 0.0 }, 0.0), -c.allowance);
        assert_eq!(c.increment(&Residual { fit: f64::NEG_INFINITY, expected: 2.0, sd: 1.0 }, 0.0), 3.0 - c.allowance);
        assert_eq!(c.increment(&Residual { fit: -40.0, expected: 2.0, sd: 1.0 }, 0.0), 3.0 - c.allowance);
        assert!((c.increment(&Residual { fit: 1.0, expected: 2.0, sd: 2.0 }, 0.0) - (0.5 - c.allowance)).abs() < 1e-12);
    }

    #[test]
    fn the_baseline_is_taken_off_and_the_search_grows_before_the_report() {
        let c = PredictiveCheck::default();
        let r = Residual { fit: 0.0, expected: 1.0, sd: 1.0 };
        assert_eq!(c.increment(&r, 0.0), 1.0 - c.allowance);
        assert_eq!(c.increment(&r, 0.6), 1.0 - 0.6 - c.allowance);
        assert_eq!(
            (c.suspicion(c.search_from), c.suspicion(0.5 * (c.search_from + c.threshold)), c.suspicion(c.threshold)),
            (0.0, 0.5, 1.0)
        );
        assert_eq!(PredictiveCheck { search_from: c.threshold, ..c }.suspicion(c.threshold), 0.0);
        assert!(PredictiveCheck { baseline_rate: 1.5, ..c }.validate().is_err());
    }
}
