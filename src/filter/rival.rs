//! The rival hypothesis (beyond the paper): "the robot is elsewhere than
//! the belief says", kept as its own small particle set beside the belief,
//! a two-component mixture particle filter (Vermaak, Doucet and Pérez 2003,
//! "Maintaining multi-modality through mixture tracking"), and the odds
//! between the two as a Bayesian change-point posterior.
//!
//! Why: explorers inside the belief (`proposal`'s redraws at prior mass
//! `eps`) must win in one or two frames, because resampling drops a
//! particle whose weight is `eps` small; so `eps` must be large (1e-3, 7
//! nats), and a map whose errors favour an alias by a few nats in a frame
//! or two (a missing object's detections explained by a wrong landmark
//! there) moves the estimate (docs/inexact-maps.md). Kept apart, the rival's
//! particles survive whatever its probability, so its evidence accumulates
//! over many frames and the prior per frame can be small.
//!
//! The model: with hazard `h` per frame the robot is carried elsewhere (a
//! kidnapping). Component B (the belief, `ParticleFilter`'s particles) is
//! "not carried since it converged"; component R (the rival) is "carried
//! at some frame since". With `o` the posterior odds of R to B,
//!
//! `o_t = (o_(t-1) + h) * p(Z_t | R, Z_(1:t-1)) / p(Z_t | B, Z_(1:t-1))`
//!
//! (the Shiryaev-Roberts recursion of change-point detection: the odds
//! gain `h` of fresh "carried now" mass each frame, then each side's
//! predictive likelihood of the frame). The rival's particles are a
//! searching filter: each frame a fraction `search_fraction` of them is
//! redrawn from the detection-driven proposal (defensively mixed with the
//! uniform prior, `proposal`), carrying that share of its mass, and the
//! rest move by the (wider) search motion noise; its predictive likelihood
//! is that mixture's, which is a little below the exact "carried now or
//! before" prior's (the uniform part is in it at every frame), so the odds
//! lean towards the belief. When `ln o` exceeds `switch_nats` (3: odds of
//! 20 to 1, so that two hypotheses of about equal probability do not swap
//! back and forth) the two swap: the belief takes the full particle budget
//! from the rival's particles, the rival as many of the belief's as it
//! had, `o -> 1 / o`, and the predictive check starts afresh; when that
//! moves the estimate by [`RELOCATION_M`] or more the filter reports itself
//! lost for that frame. The frame's reported evidence, fit and check
//! residual are the swapped-out belief's, which the frame's update used.
//!
//! It runs once the belief has converged (before that the belief searches
//! itself, `proposal`), and only with a map that states errors: an exact
//! map (the simulator's worlds, `--map-exact`, the paper's assumption)
//! keeps the explorers inside the belief, whose figures the evaluation
//! pages hold. While it runs the belief makes no redraws of its own.

use rand::Rng;

use crate::geometry::Pose2;
use crate::likelihood::reference::log_sum_exp;
use crate::model::PreparedDetections;
use crate::motion::RelativeMotion;
use crate::rng::{Purpose, stream};

use super::resample::systematic;
use super::{FilterError, ParticleFilter, estimate, update};

/// Settings of the rival hypothesis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RivalParams {
    /// The rival's particles as a fraction of the filter's budget (default
    /// 0.1; fig4 kidnapped at frame 150 with a map stating the unstated
    /// defaults, seeds 1-20, re-converged within 60 s: 14 at 0.1, 11 at 0.05).
    pub fraction: f64,
    /// Prior probability per frame that the robot is carried elsewhere
    /// (default 1e-6, 14 nats to overcome: a perturbed map's alias gained
    /// 8-17 nats over 20 frames in the divergences of docs/inexact-maps.md;
    /// at 1e-9 the kidnapping above re-converged in 3 of 10 seeds).
    pub hazard: f64,
    /// Fraction of the rival's particles redrawn from the proposal each
    /// frame, and their share of its mass (default 0.3, the lost search's).
    pub search_fraction: f64,
    /// The rival takes the belief's place once its log-odds exceed this
    /// (default 3 nats, odds of 20 to 1): the swapped-out belief then needs
    /// twice that to come back, so two near-equal hypotheses do not
    /// alternate frame by frame.
    pub switch_nats: f64,
}

impl Default for RivalParams {
    fn default() -> Self {
        Self { fraction: 0.1, hazard: 1e-6, search_fraction: 0.3, switch_nats: 3.0 }
    }
}

impl RivalParams {
    pub fn validate(&self) -> Result<(), FilterError> {
        let bad = |field: &str, want: &str, got: f64| {
            Err(FilterError::InvalidParams(format!("rival.{field} = {got} must be {want}")))
        };
        if !(self.fraction > 0.0 && self.fraction <= 1.0) {
            return bad("fraction", "in (0, 1]", self.fraction);
        }
        if !(self.hazard > 0.0 && self.hazard < 1.0) {
            return bad("hazard", "in (0, 1)", self.hazard);
        }
        if !(self.search_fraction > 0.0 && self.search_fraction <= 1.0) {
            return bad("search_fraction", "in (0, 1]", self.search_fraction);
        }
        if !(self.switch_nats >= 0.0 && self.switch_nats.is_finite()) {
            return bad("switch_nats", "finite and >= 0", self.switch_nats);
        }
        Ok(())
    }
}

/// The rival's particles (log-weights normalised) and its log-odds to the belief.
#[derive(Clone, Debug)]
pub(super) struct Rival {
    poses: Vec<Pose2>,
    log_weights: Vec<f64>,
    log_odds: f64,
}

/// What a frame did to the rival.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RivalReport {
    /// `ln o` after the frame (after a swap: of the old belief, now the rival).
    pub log_odds: f64,
    /// The rival was the more probable and took the belief's place.
    pub took_over: bool,
    /// How far the point estimate moved when it did (m; 0 otherwise): a
    /// rival on the belief's own place is a refinement, not a relocation.
    pub moved_m: f64,
}

/// A take-over that moves the estimate at least this far (m, the
/// estimate's cluster cell) reports the filter lost.
pub const RELOCATION_M: f64 = 1.0;

/// The module doc's recursion in logs: `ln o_t` from `ln o_(t-1)`, the
/// hazard and the two components' log predictive likelihoods of the frame
/// (`-inf` where a component explains nothing: the other wins outright;
/// both: the odds keep their prior).
pub fn next_log_odds(log_odds: f64, hazard: f64, rival_log_evidence: f64, belief_log_evidence: f64) -> f64 {
    let prior = log_sum_exp(&[log_odds, hazard.ln()]);
    match (rival_log_evidence.is_finite(), belief_log_evidence.is_finite()) {
        (true, true) => prior + rival_log_evidence - belief_log_evidence,
        (true, false) => f64::INFINITY,
        (false, true) => f64::NEG_INFINITY,
        (false, false) => prior,
    }
}

/// The rival's frame before it is committed: its particles moved and
/// partly redrawn, their prior log-weights, their likelihoods of the frame,
/// and the odds they came with.
pub(super) struct RivalDraft {
    poses: Vec<Pose2>,
    log_weights: Vec<f64>,
    lls: Vec<f64>,
    log_odds: f64,
}

impl ParticleFilter {
    /// Whether the rival runs this frame: a map that states errors, and a
    /// belief that has converged (module doc).
    pub(super) fn rival_runs(&self) -> bool {
        self.rival_on && self.tracker.has_converged()
    }

    /// The rival's prediction and likelihoods for this frame (module doc),
    /// `None` while it does not run. Changes nothing, so a failed step
    /// leaves the filter as it was.
    pub(super) fn rival_draft(
        &self,
        motion: &RelativeMotion,
        frame: u64,
        detections: &PreparedDetections,
    ) -> Result<Option<RivalDraft>, FilterError> {
        let Some(p) = self.params.rival.filter(|_| self.rival_runs()) else {
            return Ok(None);
        };
        let seed = self.params.seed;
        let n = ((self.params.particles as f64 * p.fraction).ceil() as usize).max(1);
        let first;
        let (poses, mut log_weights, log_odds) = match &self.rival {
            Some(r) => (&r.poses[..], r.log_weights.clone(), r.log_odds),
            None => {
                first = (0..n)
                    .map(|k| self.area.draw(&mut stream(seed, frame, Purpose::RivalInit, k as u64)))
                    .collect::<Vec<_>>();
                (&first[..], vec![-(n as f64).ln(); n], f64::NEG_INFINITY)
            }
        };
        let noise = self.params.search_motion_noise.unwrap_or(self.params.motion_noise);
        let (mut poses, chosen) = self.moved(poses, motion, noise, frame, Purpose::RivalMotion, p.search_fraction);
        self.reset(frame, Purpose::RivalReset, chosen, p.search_fraction, &mut poses, &mut log_weights, detections);
        let lls = self.likelihoods(&poses, detections)?;
        Ok(Some(RivalDraft { poses, log_weights, lls, log_odds }))
    }

    /// Commits the rival's frame after the belief's update, whose log
    /// evidence (predictive likelihood) is `belief_log_evidence`: the odds,
    /// the rival's weights and resampling, and the swap when the rival is
    /// the more probable by `switch_nats` (the belief then takes the full
    /// particle budget from the rival's particles).
    pub(super) fn rival_commit(&mut self, draft: RivalDraft, frame: u64, belief_log_evidence: f64) -> RivalReport {
        let p = self.params.rival.expect("a draft comes from the rival's settings");
        let RivalDraft { poses, log_weights, lls, log_odds } = draft;
        let (seed, n) = (self.params.seed, poses.len());
        let updated = update::weighted_by(&log_weights, &lls, 1.0);
        let rival_log_evidence = log_sum_exp(&updated);
        let mut log_odds = next_log_odds(log_odds, p.hazard, rival_log_evidence, belief_log_evidence);
        let log_weights: Vec<f64> = if rival_log_evidence.is_finite() {
            updated.iter().map(|w| w - rival_log_evidence).collect()
        } else {
            vec![-(n as f64).ln(); n]
        };
        let weights: Vec<f64> = log_weights.iter().map(|w| w.exp()).collect();
        let took_over = log_odds > p.switch_nats;
        let mut moved_m = 0.0;
        let draw = |index: u64, w: &[f64], from: &[Pose2], count: usize| -> Vec<Pose2> {
            let u0 = stream(seed, frame, Purpose::RivalResample, index).random();
            systematic(w, w.iter().sum(), count, u0).into_iter().map(|i| from[i]).collect()
        };
        let uniform = |count: usize| vec![-(count as f64).ln(); count];
        let rival = if took_over {
            // The belief takes the rival's particles, the rival the belief's
            // (only here are `self.poses` replaced: the step's estimate index
            // of the belief's poses is kept unless `took_over`).
            let belief_weights = self.weights();
            let point = |poses: &[Pose2], w: &[f64]| {
                estimate::Cloud::new(poses).estimate(w).reporting(self.params.estimate).pose
            };
            let (from, to) = (point(&self.poses, &belief_weights), point(&poses, &weights));
            moved_m = (to.x - from.x).hypot(to.y - from.y);
            let budget = self.params.particles;
            let to_rival = draw(1, &belief_weights, &self.poses, n);
            self.poses = draw(0, &weights, &poses, budget);
            self.log_weights = uniform(budget);
            log_odds = -log_odds;
            Rival { poses: to_rival, log_weights: uniform(n), log_odds }
        } else {
            if estimate::effective_sample_size(&weights) < self.params.resample_threshold * n as f64 {
                Rival { poses: draw(2, &weights, &poses, n), log_weights: uniform(n), log_odds }
            } else {
                Rival { poses, log_weights, log_odds }
            }
        };
        self.rival = Some(rival);
        RivalReport { log_odds, took_over, moved_m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{FilterParams, Initialisation, Localization};
    use crate::map::SemanticMap;
    use crate::model::{LandmarkUncertainty, SensorModel, SensorModelParams};
    use crate::motion::DiffDriveParams;
    use crate::sim::{SimFrame, SimParams, random_map, simulate, square_tour};

    #[test]
    fn the_odds_follow_the_change_point_recursion() {
        let (o, h, r, b): (f64, f64, f64, f64) = (-4.0, 1e-3, -2.5, -3.75);
        let want = ((o.exp() + h) * (r - b).exp()).ln();
        assert!((next_log_odds(o, h, r, b) - want).abs() < 1e-12);
        // Before the first frame the rival has no mass: only the hazard's.
        assert!((next_log_odds(f64::NEG_INFINITY, h, r, b) - (h.ln() + r - b)).abs() < 1e-12);
        // A component that explains nothing loses outright; both: the prior stays.
        assert_eq!(next_log_odds(o, h, r, f64::NEG_INFINITY), f64::INFINITY);
        assert_eq!(next_log_odds(o, h, f64::NEG_INFINITY, b), f64::NEG_INFINITY);
        assert!((next_log_odds(o, h, f64::NEG_INFINITY, f64::NEG_INFINITY) - (o.exp() + h).ln()).abs() < 1e-12);
        let refused = |p: RivalParams| p.validate().unwrap_err().to_string();
        assert!(refused(RivalParams { hazard: 0.0, ..Default::default() }).contains("rival.hazard"));
        assert!(refused(RivalParams { switch_nats: f64::NAN, ..Default::default() }).contains("rival.switch_nats"));
        assert!(RivalParams::default().validate().is_ok());
    }

    fn world() -> (SensorModel, SemanticMap, Vec<SimFrame>) {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let map = random_map(model.classes(), 45, 25.0, 3).unwrap();
        let run =
            simulate(&model, &map, Pose2::new(3.0, 3.0, 0.0), &square_tour(25.0), 3, 60, &SimParams::default(), 3)
                .unwrap();
        let frames = run.frames(DiffDriveParams::default()).unwrap();
        (model, run.map, frames)
    }

    /// Steps a default filter (local start) through `frames`, moving its
    /// belief `carry` metres along x before frame `kidnap` (the belief is
    /// carried, not the robot: the same stale track). Every report.
    fn replay(
        model: &SensorModel,
        map: &SemanticMap,
        frames: &[SimFrame],
        kidnap: usize,
        carry: f64,
    ) -> Vec<crate::filter::StepReport> {
        let params = FilterParams { seed: 7, ..FilterParams::adaptive(20_000) };
        let init = Initialisation::local(frames[0].truth);
        let mut f = ParticleFilter::new(params, model.clone(), map.clone(), init).unwrap();
        let mut reports = Vec::new();
        for (k, frame) in frames.iter().enumerate() {
            if k == kidnap {
                f.poses.iter_mut().for_each(|p| p.x += carry);
            }
            reports.push(f.step(&frame.motion, &model.prepare(&frame.detections).unwrap()).unwrap());
        }
        reports
    }

    #[test]
    fn the_rival_runs_with_an_inexact_map_only_and_takes_a_carried_belief_back() {
        let (model, exact, frames) = world();
        let inexact = exact.clone().with_uncertainty(LandmarkUncertainty::isotropic(0.1, 0.98));
        let converged = |r: &[crate::filter::StepReport]| r.iter().position(|r| r.status == Localization::Converged);
        // An exact map (the paper's): the explorers inside the belief, no rival.
        let on_exact = replay(&model, &exact, &frames, usize::MAX, 0.0);
        assert!(on_exact.iter().all(|r| r.rival.is_none()));
        // An inexact one: the rival runs from the first convergence on, and
        // while the belief is right it stays improbable and the belief redraws nothing.
        let tracked = replay(&model, &inexact, &frames, usize::MAX, 0.0);
        let first = converged(&tracked).expect("converges");
        assert!(tracked[..=first].iter().all(|r| r.rival.is_none()));
        for r in &tracked[first + 1..] {
            let rival = r.rival.expect("the rival runs once converged");
            assert!(!rival.took_over && rival.log_odds < 0.0, "frame {}: {rival:?}", r.frame);
            assert_eq!(r.injected, 0);
        }
        // The belief carried 8 m away 5 frames after converging (the robot
        // is not): the rival takes its place (14 frames after, measured)
        // and the filter says it is lost then.
        let kidnap = first.max(25) + 5;
        let carried = replay(&model, &inexact, &frames, kidnap, 8.0);
        assert!(carried[..kidnap].iter().all(|r| r.rival.is_none_or(|v| !v.took_over)));
        let swap = carried[kidnap..].iter().position(|r| r.rival.is_some_and(|v| v.took_over)).expect("a swap");
        assert!(swap <= 20, "took over {swap} frames after the kidnapping");
        let after = &carried[kidnap + swap];
        assert_eq!(after.status, Localization::Lost);
        assert!(after.rival.unwrap().moved_m >= RELOCATION_M, "{:?}", after.rival);
        assert_eq!(after.particles, 20_000, "the new belief has the full budget");
        let error = |k: usize| {
            let (e, t) = (carried[k].estimate.pose, frames[k].truth);
            (e.x - t.x).hypot(e.y - t.y)
        };
        // From 7.8 m off to the truth's neighbourhood (measured: 0.96 m at
        // the swap, then 0.07-0.70 m for the next 8 frames).
        assert!(error(kidnap + swap - 1) > 5.0 && error(kidnap + swap) < 1.5, "{}", error(kidnap + swap));
        let near = (kidnap + swap + 1..kidnap + swap + 9).filter(|k| error(*k) < 1.0).count();
        assert!(near >= 6, "{near} of 8 frames under 1 m after the swap");
    }

    #[test]
    fn the_rival_gives_the_same_bits_on_one_thread_and_on_two() {
        let (model, exact, frames) = world();
        let inexact = exact.with_uncertainty(LandmarkUncertainty::isotropic(0.1, 0.98));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| replay(&model, &inexact, &frames, 30, 8.0))
        };
        let bits = |r: &[crate::filter::StepReport]| -> Vec<u64> {
            r.iter()
                .flat_map(|r| [r.estimate.pose.x, r.estimate.pose.y, r.rival.map_or(f64::NAN, |v| v.log_odds)])
                .map(f64::to_bits)
                .collect()
        };
        let one = run(1);
        assert!(one.iter().any(|r| r.rival.is_some_and(|v| v.took_over)), "the swap is covered");
        assert_eq!(bits(&one), bits(&run(2)));
    }
}
