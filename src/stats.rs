//! Statistics of a series: the error statistics evo reports (`rmse`,
//! `mean`, `median`, `std`, `min`, `max`, `count`; `std` is the population
//! deviation, as evo's `numpy.std`), numpy's default quantile, and the mean /
//! deviation across seeds the evaluation tables print. One module for the
//! replay summary (`report`) and the evaluation (`eval`) alike.

use serde::{Deserialize, Serialize};

use crate::geometry::{Pose2, wrap_angle};

/// Statistics of a series, named as evo names them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub count: usize,
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
}

impl ErrorStats {
    /// `None` for an empty series.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sse = values.iter().map(|v| v * v).sum::<f64>();
        let rmse = (sse / n).sqrt();
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        Some(Self {
            count: values.len(),
            rmse,
            mean,
            median: quantile(values, 0.5),
            std,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            sse,
        })
    }
}

/// The `q` quantile with linear interpolation between order statistics
/// (numpy's default), of a non-empty series.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let h = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

/// Mean and (population) standard deviation across seeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub std: f64,
}

impl Spread {
    /// NaN for an empty series.
    pub fn of(v: &[f64]) -> Self {
        ErrorStats::of(v).map_or(Self { mean: f64::NAN, std: f64::NAN }, |e| Self { mean: e.mean, std: e.std })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_mean_and_population_deviation() {
        assert_eq!(Spread::of(&[1.0, 3.0]), Spread { mean: 2.0, std: 1.0 });
        assert!(Spread::of(&[]).mean.is_nan());
    }

    #[test]
    fn stats_match_numpy_on_a_small_series() {
        // numpy: rmse 2.7386, mean 2.5, median 2.5, std 1.1180, min 1, max 4
        let s = ErrorStats::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.mean, s.median, s.min, s.max, s.count), (2.5, 2.5, 1.0, 4.0, 4));
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-12);
        assert!(ErrorStats::of(&[]).is_none());
        // numpy.percentile([1, 2, 3, 4], 95) = 3.85
        assert!((quantile(&[4.0, 1.0, 3.0, 2.0], 0.95) - 3.85).abs() < 1e-12);
    }
}

/// The step of evo's relative pose error: frames, or metres travelled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RpeDelta {
    Frames(usize),
    Metres(f64),
}

/// evo's RPE (`evo_rpe`, default pairs: consecutive, chosen on the
/// estimate's path, `--delta D --delta_unit f|m`) of `estimate` against
/// `truth` (paired index by index): per pair `(i, j)` the relative error
/// `E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`, as `(|t(E)| m, |angle(E)| deg)`.
/// With metres, the estimate's step lengths are added in order and the sum
/// restarts from 0 at each index where it reaches `delta` (evo's
/// `filter_pairs_by_path`, no carry-over).
pub fn relative_pose_errors(estimate: &[Pose2], truth: &[Pose2], delta: RpeDelta) -> Vec<(f64, f64)> {
    let n = estimate.len().min(truth.len());
    let ids: Vec<usize> = match delta {
        RpeDelta::Frames(d) => (0..n).step_by(d.max(1)).collect(),
        RpeDelta::Metres(d) => {
            let mut ids = vec![0];
            let mut acc = 0.0;
            for i in 1..n {
                let (dx, dy) = (estimate[i].x - estimate[i - 1].x, estimate[i].y - estimate[i - 1].y);
                // (numpy's norm of (dx, dy, 0), to the bit)
                acc += (dx * dx + dy * dy + 0.0 * 0.0).sqrt();
                if acc >= d {
                    ids.push(i);
                    acc = 0.0;
                }
            }
            ids
        }
    };
    if n == 0 {
        return Vec::new();
    }
    ids.windows(2)
        .map(|w| {
            let (i, j) = (w[0], w[1]);
            let e = truth[i].between(&truth[j]).between(&estimate[i].between(&estimate[j]));
            (e.x.hypot(e.y), wrap_angle(e.theta).abs().to_degrees())
        })
        .collect()
}

/// RPE statistics of one step: translation (m) and rotation (deg), under evo's names.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RpeStats {
    pub translation_m: ErrorStats,
    pub rotation_deg: ErrorStats,
}

impl RpeStats {
    /// `None` when no pair fits.
    pub fn of(estimate: &[Pose2], truth: &[Pose2], delta: RpeDelta) -> Option<Self> {
        let e = relative_pose_errors(estimate, truth, delta);
        let (t, r): (Vec<f64>, Vec<f64>) = e.into_iter().unzip();
        Some(Self { translation_m: ErrorStats::of(&t)?, rotation_deg: ErrorStats::of(&r)? })
    }
}

#[cfg(test)]
mod rpe_tests {
    use super::*;

    #[test]
    fn rpe_pairs_follow_the_estimates_path_and_restart_at_each_metre() {
        // 0.4 m steps: the sum reaches 1 m at the third step (1.2 m) and restarts from 0.
        let est: Vec<Pose2> = (0..10).map(|k| Pose2::new(0.4 * k as f64, 0.0, 0.0)).collect();
        let truth: Vec<Pose2> = (0..10).map(|k| Pose2::new(0.4 * k as f64, 0.01 * k as f64, 0.0)).collect();
        let e = relative_pose_errors(&est, &truth, RpeDelta::Metres(1.0));
        assert_eq!(e.len(), 3, "pairs (0,3), (3,6), (6,9)");
        for (t, r) in &e {
            assert!((t - 0.03).abs() < 1e-12 && *r < 1e-9, "{t} {r}");
        }
        assert_eq!(relative_pose_errors(&est, &truth, RpeDelta::Frames(1)).len(), 9);
        assert_eq!(relative_pose_errors(&est, &truth, RpeDelta::Frames(4)).len(), 2, "(0,4), (4,8)");
        // A heading error of the relative motion is its rotation part.
        let turned: Vec<Pose2> = (0..3).map(|k| Pose2::new(k as f64, 0.0, 0.1 * k as f64)).collect();
        let straight: Vec<Pose2> = (0..3).map(|k| Pose2::new(k as f64, 0.0, 0.0)).collect();
        let e = relative_pose_errors(&turned, &straight, RpeDelta::Frames(1));
        assert!((e[1].1 - 0.1f64.to_degrees()).abs() < 1e-9, "{e:?}");
    }
}
