//! Ground truth at frame times: lidar (AMCL) poses interpolated to a camera
//! frame's stamp, position linearly and heading along the shorter arc, from
//! the samples either side of it within a tolerance (the nearest one when
//! only one side is close enough); no sample within the tolerance means no
//! ground truth for that frame, never a stale pose. Only samples that a
//! frame still to come can use are kept, so memory does not grow with the
//! recording.

use std::collections::VecDeque;

use crate::geometry::{Pose2, wrap_angle};

/// The ground truth of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Resolved {
    Pose(Pose2),
    /// No sample within the tolerance of the frame time.
    Missing,
}

/// Recent ground-truth samples in stamp order.
#[derive(Clone, Debug)]
pub struct GroundTruthTrack {
    tolerance_ns: i64,
    samples: VecDeque<(i64, Pose2)>,
}

impl GroundTruthTrack {
    pub fn new(tolerance_ns: i64) -> Self {
        Self { tolerance_ns: tolerance_ns.max(0), samples: VecDeque::new() }
    }

    pub fn tolerance_ns(&self) -> i64 {
        self.tolerance_ns
    }

    /// Adds a sample (kept sorted by stamp; a repeated stamp replaces the earlier pose).
    pub fn push(&mut self, t_ns: i64, pose: Pose2) {
        let k = self.samples.partition_point(|(t, _)| *t <= t_ns);
        if k > 0 && self.samples[k - 1].0 == t_ns {
            self.samples[k - 1].1 = pose;
        } else {
            self.samples.insert(k, (t_ns, pose));
        }
    }

    /// The last sample at or before `t_ns`, if within the tolerance.
    pub fn latest_before(&self, t_ns: i64) -> Option<Pose2> {
        let k = self.samples.partition_point(|(t, _)| *t <= t_ns);
        let (t, pose) = *self.samples.get(k.checked_sub(1)?)?;
        (t_ns - t <= self.tolerance_ns).then_some(pose)
    }

    /// The ground truth at `t_ns` once settled: a sample at or after it has
    /// arrived, or inputs have reached `now_ns` beyond the tolerance (inputs
    /// come in stamp order, so no closer sample can follow). `None` while open.
    pub fn resolve(&self, t_ns: i64, now_ns: i64) -> Option<Resolved> {
        let after_arrived = self.samples.back().is_some_and(|(t, _)| *t >= t_ns);
        (after_arrived || now_ns > t_ns.saturating_add(self.tolerance_ns)).then(|| self.resolve_final(t_ns))
    }

    /// The ground truth at `t_ns` from the samples held now.
    pub fn resolve_final(&self, t_ns: i64) -> Resolved {
        let k = self.samples.partition_point(|(t, _)| *t <= t_ns);
        let near = |s: Option<&(i64, Pose2)>| s.copied().filter(|(t, _)| (t - t_ns).abs() <= self.tolerance_ns);
        let before = near(k.checked_sub(1).and_then(|i| self.samples.get(i)));
        let after = near(self.samples.get(k));
        match (before, after) {
            (Some((tb, pb)), Some((ta, pa))) => Resolved::Pose(interpolate(tb, &pb, ta, &pa, t_ns)),
            (Some((_, p)), None) | (None, Some((_, p))) => Resolved::Pose(p),
            (None, None) => Resolved::Missing,
        }
    }

    /// Forgets samples no frame at or after `t_ns` can use.
    pub fn forget_before(&mut self, t_ns: i64) {
        let horizon = t_ns.saturating_sub(self.tolerance_ns);
        while self.samples.front().is_some_and(|(t, _)| *t < horizon) {
            self.samples.pop_front();
        }
    }

    /// Samples held (bounded by the sample rate times the tolerance plus the pending frames' span).
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// The pose at `t` between `(ta, a)` and `(tb, b)`, `ta <= t <= tb`: position
/// linearly, heading along the shorter arc.
pub fn interpolate(ta: i64, a: &Pose2, tb: i64, b: &Pose2, t: i64) -> Pose2 {
    if tb == ta {
        return *a;
    }
    let s = (t - ta) as f64 / (tb - ta) as f64;
    Pose2::new(a.x + s * (b.x - a.x), a.y + s * (b.y - a.y), wrap_angle(a.theta + s * wrap_angle(b.theta - a.theta)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const MS: i64 = 1_000_000;

    #[test]
    fn interpolates_position_linearly_and_heading_on_the_circle() {
        let mut g = GroundTruthTrack::new(100 * MS);
        g.push(0, Pose2::new(0.0, 0.0, PI - 0.1));
        g.push(100 * MS, Pose2::new(1.0, 2.0, -PI + 0.1));
        let Resolved::Pose(p) = g.resolve_final(25 * MS) else { panic!("expected a pose") };
        assert!((p.x - 0.25).abs() < 1e-12 && (p.y - 0.5).abs() < 1e-12);
        // Across +-pi: a quarter of the 0.2 rad arc, not of the long way round.
        assert!((wrap_angle(p.theta - (PI - 0.05))).abs() < 1e-12, "{}", p.theta);
    }

    #[test]
    fn uses_the_nearest_sample_when_one_side_is_too_far_and_none_when_both_are() {
        let mut g = GroundTruthTrack::new(50 * MS);
        g.push(0, Pose2::new(0.0, 0.0, 0.0));
        g.push(1000 * MS, Pose2::new(10.0, 0.0, 0.0));
        assert_eq!(g.resolve_final(40 * MS), Resolved::Pose(Pose2::new(0.0, 0.0, 0.0)));
        assert_eq!(g.resolve_final(960 * MS), Resolved::Pose(Pose2::new(10.0, 0.0, 0.0)));
        assert_eq!(g.resolve_final(500 * MS), Resolved::Missing);
        assert_eq!(g.latest_before(40 * MS), Some(Pose2::new(0.0, 0.0, 0.0)));
        assert_eq!(g.latest_before(60 * MS), None);
    }

    #[test]
    fn a_frame_stays_open_until_a_later_sample_or_the_tolerance_has_passed() {
        let mut g = GroundTruthTrack::new(50 * MS);
        g.push(0, Pose2::new(0.0, 0.0, 0.0));
        assert_eq!(g.resolve(30 * MS, 30 * MS), None);
        assert_eq!(g.resolve(30 * MS, 80 * MS), None, "80 ms is not beyond 30 + 50 ms");
        assert_eq!(g.resolve(30 * MS, 81 * MS), Some(Resolved::Pose(Pose2::new(0.0, 0.0, 0.0))));
        g.push(60 * MS, Pose2::new(6.0, 0.0, 0.0));
        let Some(Resolved::Pose(p)) = g.resolve(30 * MS, 60 * MS) else { panic!("settled by the later sample") };
        assert!((p.x - 3.0).abs() < 1e-12);
    }

    #[test]
    fn out_of_order_samples_are_sorted_and_old_ones_forgotten() {
        let mut g = GroundTruthTrack::new(10 * MS);
        for t in [0, 20, 10, 40, 30] {
            g.push(t * MS, Pose2::new(t as f64, 0.0, 0.0));
        }
        assert_eq!(g.resolve_final(15 * MS), Resolved::Pose(Pose2::new(15.0, 0.0, 0.0)));
        g.forget_before(35 * MS);
        assert_eq!(g.len(), 2, "samples before 25 ms are of no use to frames at or after 35 ms");
        assert_eq!(g.resolve_final(35 * MS), Resolved::Pose(Pose2::new(35.0, 0.0, 0.0)));
    }
}
