//! The filter's own view of how it is doing (beyond the paper), from its
//! state alone, never from ground truth:
//!
//! - the likelihood trend of augmented MCL (Probabilistic Robotics Table
//!   8.3): short- and long-term exponential averages `w_fast`, `w_slow` of
//!   the frame's fit, here `ln` of the weighted mean likelihood relative to
//!   the all-clutter likelihood of the same detections (eq. (5)), so the fit
//!   does not track the detection count;
//! - the concentration of the cloud: the weight of its heaviest cluster
//!   (`filter::estimate`, cells of 1 m x 1 m x 45 deg with their neighbours);
//! - with the predictive check (`filter::check`, in the adaptive filter),
//!   Page's CUSUM of each frame's shortfall against the fit the belief
//!   predicts.
//!
//! [`Localization::Converged`]: for a few frames the carried cloud has been
//! concentrated, the short-term fit has been above a floor (`min_fit_nats`,
//! default -3: near 0 is common while tracking with nothing in view) and it
//! has not dropped below the long-term average by more than a dead band. A
//! converged filter becomes [`Localization::Lost`] after a few frames of a
//! dropped or poor fit (the detections contradict the belief: a wrong mode,
//! a kidnapping) and stays lost until it converges again; it becomes
//! [`Localization::Uncertain`] again after a few frames of a spread cloud
//! with nothing contradicting it (odometry alone through a stretch without
//! informative detections: reporting that as lost made the recovery resets
//! pull a merely uncertain cloud onto wrong modes). With the check, a
//! converged or uncertain-again filter is also lost once the CUSUM reaches
//! its threshold, and converges again only once it is below half of it: a
//! wrong pose whose frames fit about as well as clutter, but worse than the
//! belief predicts, does not look bad to the fit trend. Before the first
//! convergence (start-up, global search) it is uncertain. A weakness without
//! the check: after a long spell lost on a wrong mode, the long-term average
//! sinks to the wrong mode's fit, and if that fit is above the floor the
//! filter reports itself converged again (the check's CUSUM does not sink).

pub use super::check::WORST_FIT_NATS;
use super::check::{PredictiveCheck, Residual};
use super::estimate::Estimate;

/// The filter's self-assessment after a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Localization {
    /// Not (yet) concentrated on one pose.
    #[default]
    Uncertain,
    /// Concentrated, and the detections fit as well as they have been.
    Converged,
    /// Was converged, and the detections stopped fitting or the cloud spread out.
    Lost,
}

impl Localization {
    pub fn name(self) -> &'static str {
        match self {
            Localization::Uncertain => "uncertain",
            Localization::Converged => "converged",
            Localization::Lost => "lost",
        }
    }

    /// 0 uncertain, 1 converged, 2 lost (for a metrics series).
    pub fn code(self) -> u8 {
        match self {
            Localization::Uncertain => 0,
            Localization::Converged => 1,
            Localization::Lost => 2,
        }
    }
}

/// Settings of the indicator (and of augmented MCL's averages).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StatusParams {
    /// Decay of the long-term fit average (book: `0 <= alpha_slow << alpha_fast`). Default 0.02 per camera frame.
    pub alpha_slow: f64,
    /// Decay of the short-term average. Default 0.3 per camera frame.
    pub alpha_fast: f64,
    /// Drop of the short-term below the long-term average (nats) tolerated
    /// (default 2): a camera frame has few detections, so its fit
    /// fluctuates by a few nats while tracking.
    pub dead_band_nats: f64,
    /// Cluster weight at and above which the cloud counts as concentrated (default 0.8).
    pub min_cluster_weight: f64,
    /// Short-term fit (nats) at and above which the detections count as
    /// explained (default -3: a fit persistently below that is a bad sign;
    /// near 0 is common while tracking, when nothing is in view).
    pub min_fit_nats: f64,
    /// Consecutive concentrated, fitting frames before reporting `Converged` (default 3).
    pub frames_to_converge: u32,
    /// Consecutive frames of a dropped fit (or a spread cloud) before reporting `Lost` (default 2).
    pub frames_to_lose: u32,
    /// The predictive check (`filter::check`) whose accumulated evidence
    /// also reports a converged filter lost (`Default`: on; off in
    /// `FilterParams::plain`, on in `FilterParams::adaptive`).
    pub check: Option<PredictiveCheck>,
}

impl Default for StatusParams {
    fn default() -> Self {
        Self {
            alpha_slow: 0.02,
            alpha_fast: 0.3,
            dead_band_nats: 2.0,
            min_fit_nats: -3.0,
            min_cluster_weight: 0.8,
            frames_to_converge: 3,
            frames_to_lose: 2,
            check: Some(PredictiveCheck::default()),
        }
    }
}

impl StatusParams {
    pub fn validate(&self) -> Result<(), super::FilterError> {
        let ok = (0.0..=1.0).contains(&self.alpha_slow)
            && (0.0..=1.0).contains(&self.alpha_fast)
            && self.alpha_slow <= self.alpha_fast
            && self.dead_band_nats.is_finite()
            && self.dead_band_nats >= 0.0
            && self.min_fit_nats.is_finite()
            && (0.0..=1.0).contains(&self.min_cluster_weight)
            && self.frames_to_converge >= 1
            && self.frames_to_lose >= 1;
        if let Some(c) = self.check {
            c.validate()?;
        }
        if ok {
            Ok(())
        } else {
            Err(super::FilterError::InvalidParams(format!(
                "status needs 0 <= alpha_slow <= alpha_fast <= 1, dead_band_nats >= 0, min_cluster_weight in [0, 1] and frame counts >= 1, got {self:?}"
            )))
        }
    }
}

/// The running indicator.
#[derive(Clone, Debug, Default)]
pub struct StatusTracker {
    pub w_slow: f64,
    pub w_fast: f64,
    started: bool,
    status: Localization,
    concentrated_run: u32,
    bad_run: u32,
    spread_run: u32,
    ever_converged: bool,
    evidence: f64,
    /// The check's running baseline of the shortfall, and the frames it holds.
    baseline: f64,
    baseline_frames: u32,
}

impl StatusTracker {
    /// `w_fast - w_slow`: negative when the recent frames fit worse than usual.
    pub fn trend(&self) -> f64 {
        self.w_fast - self.w_slow
    }

    pub fn status(&self) -> Localization {
        self.status
    }

    /// The predictive check's accumulated shortfall: evidence that the
    /// detections contradict the belief (0 without the check).
    pub fn evidence(&self) -> f64 {
        self.evidence
    }

    /// The check's baseline: the shortfall (standard deviations) of the
    /// frames it tracked well (0 without the check or its baseline).
    pub fn baseline(&self) -> f64 {
        self.baseline
    }

    /// Whether the filter has reported itself converged at some frame.
    pub fn has_converged(&self) -> bool {
        self.ever_converged
    }

    /// The rival hypothesis took the belief's place (`filter::rival`): the
    /// check starts afresh on the new belief, and when that moved the
    /// estimate (`relocated`) the filter is lost for this frame.
    pub fn rival_took_over(&mut self, relocated: bool) -> Localization {
        self.evidence = 0.0;
        if relocated {
            self.status = Localization::Lost;
            self.concentrated_run = 0;
        }
        self.status
    }

    /// Updates the averages with this frame's `fit` (nats, `None` when the
    /// frame gives no reference: no clutter model), the check's CUSUM with
    /// its residual (`None` when it did not run) and the status from the
    /// estimate after the update.
    pub fn observe(
        &mut self,
        p: &StatusParams,
        fit: Option<f64>,
        residual: Option<&Residual>,
        estimate: &Estimate,
    ) -> Localization {
        if let Some(fit) = fit.map(|f| f.max(WORST_FIT_NATS)) {
            if !self.started {
                (self.w_slow, self.w_fast, self.started) = (fit, fit, true);
            } else {
                self.w_slow += p.alpha_slow * (fit - self.w_slow);
                self.w_fast += p.alpha_fast * (fit - self.w_fast);
            }
        }
        // Page's CUSUM, held at the threshold once there, so that a wrong
        // mode keeps the filter lost and a right one brings it back (below
        // half the threshold) in about 10 typical frames.
        if let (Some(c), Some(r)) = (p.check, residual) {
            self.evidence = (self.evidence + c.increment(r, self.baseline)).clamp(0.0, c.threshold);
            // The shortfall's level while tracking: frames of a converged
            // filter with little evidence against it (not those of a
            // wrong mode building up evidence).
            if c.baseline_rate > 0.0 && self.status == Localization::Converged && self.evidence < 0.5 * c.threshold {
                self.baseline_frames += 1;
                let rate = c.baseline_rate.max(1.0 / self.baseline_frames as f64);
                self.baseline = (self.baseline + rate * (c.shortfall(r) - self.baseline)).clamp(0.0, c.max_baseline);
            }
        }
        let contradicted = p.check.is_some_and(|c| self.evidence >= c.threshold);
        let settled = p.check.is_none_or(|c| self.evidence < 0.5 * c.threshold);
        let concentrated = estimate.cluster_weight >= p.min_cluster_weight;
        // A fit below the long-term average: the check asks the same
        // question calibrated to what is in view (a stretch with fewer
        // objects in view fits less and dropped the trend below the dead
        // band while tracking well: 9 false reports in 10 hallway runs from
        // a local start, 0 without), so with the check only it and the
        // floor report a converged filter lost.
        let dropped = p.check.is_none() && self.trend() < -p.dead_band_nats;
        let fits = self.w_fast >= p.min_fit_nats && !dropped;
        self.concentrated_run = if concentrated && fits { self.concentrated_run + 1 } else { 0 };
        self.bad_run = if fits { 0 } else { self.bad_run + 1 };
        self.spread_run = if concentrated { 0 } else { self.spread_run + 1 };
        self.status = match self.status {
            Localization::Uncertain | Localization::Lost
                if self.concentrated_run >= p.frames_to_converge && settled =>
            {
                self.ever_converged = true;
                Localization::Converged
            }
            Localization::Converged if self.bad_run >= p.frames_to_lose || contradicted => Localization::Lost,
            // Spread out after converging, and the detections keep contradicting it.
            Localization::Uncertain if self.ever_converged && contradicted => Localization::Lost,
            // Spread out with nothing contradicting it (a stretch without
            // informative detections): uncertain again, not lost.
            Localization::Converged if self.spread_run >= p.frames_to_lose => Localization::Uncertain,
            s => s,
        };
        self.status
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;
    use nalgebra::Matrix3;

    fn est(cluster_weight: f64) -> Estimate {
        Estimate {
            mean: Pose2::default(),
            covariance: Matrix3::zeros(),
            robust: Pose2::default(),
            pose: Pose2::default(),
            cluster_weight,
            ess: 1.0,
        }
    }

    #[test]
    fn converges_then_reports_lost_after_a_drop_and_recovers() {
        // The fit trend alone (without the check, as in the plain filter).
        let p = StatusParams { check: None, ..StatusParams::default() };
        let mut t = StatusTracker::default();
        // Start-up: spread cloud, poor fit.
        for _ in 0..5 {
            assert_eq!(t.observe(&p, Some(-1.0), None, &est(0.2)), Localization::Uncertain);
        }
        // Concentrates with a good fit: converged after `frames_to_converge` frames.
        let mut seen = Vec::new();
        for _ in 0..40 {
            seen.push(t.observe(&p, Some(4.0), None, &est(0.95)));
        }
        assert_eq!(seen[..2], [Localization::Uncertain; 2]);
        assert!(seen[2..].iter().all(|s| *s == Localization::Converged), "{seen:?}");
        // One bad frame is noise.
        assert_eq!(t.observe(&p, Some(-2.0), None, &est(0.95)), Localization::Converged);
        assert_eq!(t.observe(&p, Some(4.0), None, &est(0.95)), Localization::Converged);
        // Kidnapped: still concentrated, but nothing fits any more.
        let lost: Vec<Localization> = (0..4).map(|_| t.observe(&p, Some(-3.0), None, &est(0.95))).collect();
        assert!(lost.contains(&Localization::Lost), "{lost:?} (trend {})", t.trend());
        // Spread out while searching: still lost, not merely uncertain.
        assert_eq!(t.observe(&p, Some(0.0), None, &est(0.3)), Localization::Lost);
        // Re-converged on a pose that fits.
        let back: Vec<Localization> = (0..20).map(|_| t.observe(&p, Some(4.0), None, &est(0.95))).collect();
        assert_eq!(*back.last().unwrap(), Localization::Converged, "{back:?}");
        // A converged cloud that spreads with the fit still fine is uncertain, not lost.
        let spread: Vec<Localization> = (0..3).map(|_| t.observe(&p, Some(3.0), None, &est(0.4))).collect();
        assert_eq!(spread, [Localization::Converged, Localization::Uncertain, Localization::Uncertain]);
    }

    #[test]
    fn the_predictive_check_reports_a_quiet_kidnapping_and_holds_lost_until_the_fit_returns() {
        // Without a baseline (the shortfall at face value), as first designed.
        let check = PredictiveCheck { baseline_rate: 0.0, ..PredictiveCheck::default() };
        let p = StatusParams { check: Some(check), ..StatusParams::default() };
        let mut t = StatusTracker::default();
        let expected = |fit: f64| Residual { fit, expected: 1.0, sd: 1.0 };
        for _ in 0..10 {
            t.observe(&p, Some(1.0), Some(&expected(1.0)), &est(0.95));
        }
        assert_eq!(t.status(), Localization::Converged);
        assert_eq!(t.evidence(), 0.0);
        // Frames that fit about as well as clutter (0 nats, so no trend
        // alarm), one standard deviation below what the belief predicts:
        // 0.75 per frame over the allowance, lost once 8 have accumulated.
        let mut frames = 0;
        while t.observe(&p, Some(0.0), Some(&expected(0.0)), &est(0.95)) == Localization::Converged {
            frames += 1;
            assert!(frames < 15, "never lost (evidence {})", t.evidence());
        }
        assert_eq!(t.status(), Localization::Lost);
        assert_eq!(frames, 10, "lost at the 11th frame: 11 x 0.75 >= 8");
        // Without the check the same frames never report it.
        let q = StatusParams { check: None, ..p };
        let mut u = StatusTracker::default();
        for _ in 0..10 {
            u.observe(&q, Some(1.0), None, &est(0.95));
        }
        assert!((0..20).all(|_| u.observe(&q, Some(0.0), Some(&expected(0.0)), &est(0.95)) == Localization::Converged));
        // Concentrated and fitting again: lost until the evidence is below
        // half the threshold (each typical frame takes off the allowance).
        let back: Vec<Localization> =
            (0..20).map(|_| t.observe(&p, Some(1.0), Some(&expected(1.0)), &est(0.95))).collect();
        let first = back.iter().position(|s| *s == Localization::Converged).expect("converged again");
        assert_eq!(first, 16, "{back:?}: 8 - 17 x 0.25 < 4");
        // Spread out after converging while the detections keep contradicting the belief: lost.
        for _ in 0..3 {
            t.observe(&p, Some(3.0), Some(&expected(3.0)), &est(0.4));
        }
        assert_eq!(t.status(), Localization::Uncertain);
        let lost: Vec<Localization> =
            (0..15).map(|_| t.observe(&p, Some(0.0), Some(&expected(-2.0)), &est(0.4))).collect();
        assert_eq!(*lost.last().unwrap(), Localization::Lost, "{lost:?}");
    }

    #[test]
    fn a_steady_shortfall_becomes_the_baseline_and_a_change_is_still_reported() {
        // A detector that departs from the model: every frame falls short of
        // the prediction by 0.8 sd while the belief is right. At face value
        // that is 0.55 a frame over the allowance: lost within 15 frames.
        let p = StatusParams::default();
        let steady = Residual { fit: 0.2, expected: 1.0, sd: 1.0 };
        let run = |check: PredictiveCheck, frames: usize| {
            let p = StatusParams { check: Some(check), ..p };
            let mut t = StatusTracker::default();
            for _ in 0..5 {
                t.observe(&p, Some(1.0), None, &est(0.95));
            }
            let lost = (0..frames)
                .filter(|_| t.observe(&p, Some(1.0), Some(&steady), &est(0.95)) == Localization::Lost)
                .count();
            (t, lost)
        };
        let check = PredictiveCheck::default();
        assert!(run(PredictiveCheck { baseline_rate: 0.0, ..check }, 300).1 > 0);
        let (mut t, lost) = run(check, 300);
        assert_eq!(lost, 0, "the baseline absorbs it");
        assert!((t.baseline() - 0.8).abs() < 1e-9, "baseline {}", t.baseline());
        // Then a kidnapping: 2 sd short, 1.2 above the baseline.
        let p = StatusParams { check: Some(check), ..p };
        let worse = Residual { fit: -1.0, ..steady };
        let frames = (1..30)
            .find(|_| t.observe(&p, Some(1.0), Some(&worse), &est(0.95)) == Localization::Lost)
            .expect("reported");
        assert!((8..=10).contains(&frames), "about 8 / (1.2 - 0.25) frames: {frames}");
        assert!((t.baseline() - 0.8).abs() < 0.2, "evidence building up moves the baseline little: {}", t.baseline());
    }
}
