//! Point estimates of a weighted particle cloud: the weighted mean with a
//! circular mean heading and the weighted covariance, the effective sample
//! size `1 / sum w^2`, and a robust estimate for multimodal clouds (the mean
//! of the heaviest cluster), so that a bimodal cloud does not report a pose
//! between its modes. All reductions run in particle order (deterministic).

use std::collections::HashMap;

use nalgebra::Matrix3;

use crate::geometry::{Pose2, wrap_angle};

/// Cluster cells: position cell side (m) and heading sectors.
const CLUSTER_CELL_M: f64 = 1.0;
const HEADING_SECTORS: f64 = 8.0;

/// What the filter believes after an update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Weighted mean position and circular mean heading.
    pub mean: Pose2,
    /// Weighted covariance of (x, y, theta), theta differences wrapped about the mean.
    pub covariance: Matrix3<f64>,
    /// Mean of the heaviest cluster (cells of 1 m x 1 m x 45 deg, with their neighbours).
    pub robust: Pose2,
    /// Total weight of that cluster, in [0, 1].
    pub cluster_weight: f64,
    /// Effective sample size `1 / sum w_k^2`.
    pub ess: f64,
}

/// Weighted mean pose and covariance of `poses` under normalised weights `w`.
pub fn weighted_mean(poses: &[Pose2], w: &[f64]) -> (Pose2, Matrix3<f64>) {
    let (mut sx, mut sy, mut sc, mut ss, mut total) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, &wk) in poses.iter().zip(w) {
        sx += wk * p.x;
        sy += wk * p.y;
        sc += wk * p.theta.cos();
        ss += wk * p.theta.sin();
        total += wk;
    }
    if !(total > 0.0) {
        return (Pose2::default(), Matrix3::zeros());
    }
    let mean = Pose2::new(sx / total, sy / total, ss.atan2(sc));
    let mut cov = Matrix3::zeros();
    for (p, &wk) in poses.iter().zip(w) {
        let d = nalgebra::Vector3::new(p.x - mean.x, p.y - mean.y, wrap_angle(p.theta - mean.theta));
        cov += wk * d * d.transpose();
    }
    (mean, cov / total)
}

fn cell_of(p: &Pose2) -> (i64, i64, i64) {
    let sector = ((wrap_angle(p.theta) + std::f64::consts::PI) / (2.0 * std::f64::consts::PI) * HEADING_SECTORS).floor() as i64;
    ((p.x / CLUSTER_CELL_M).floor() as i64, (p.y / CLUSTER_CELL_M).floor() as i64, sector.rem_euclid(HEADING_SECTORS as i64))
}

fn neighbours((cx, cy, cs): (i64, i64, i64)) -> impl Iterator<Item = (i64, i64, i64)> {
    let sectors = HEADING_SECTORS as i64;
    (-1..=1).flat_map(move |dx| (-1..=1).flat_map(move |dy| (-1..=1).map(move |ds| (cx + dx, cy + dy, (cs + ds).rem_euclid(sectors)))))
}

/// All estimates for a cloud with normalised weights `w`.
pub fn estimate(poses: &[Pose2], w: &[f64]) -> Estimate {
    let (mean, covariance) = weighted_mean(poses, w);
    let ess = 1.0 / w.iter().map(|x| x * x).sum::<f64>();
    let cell: Vec<(i64, i64, i64)> = poses.iter().map(cell_of).collect();
    let mut cells: HashMap<(i64, i64, i64), f64> = HashMap::new();
    for (c, &wk) in cell.iter().zip(w) {
        *cells.entry(*c).or_default() += wk;
    }
    // Heaviest 3 x 3 x 3 neighbourhood; ties broken by the cell key, so the
    // result does not depend on the map's iteration order.
    let mut best: Option<((i64, i64, i64), f64)> = None;
    for &key in cells.keys() {
        let score: f64 = neighbours(key).map(|n| cells.get(&n).copied().unwrap_or(0.0)).sum();
        if best.is_none_or(|(bk, bs)| score > bs || (score == bs && key < bk)) {
            best = Some((key, score));
        }
    }
    let (robust, cluster_weight) = match best {
        None => (mean, 0.0),
        Some((key, _)) => {
            let members: Vec<(i64, i64, i64)> = neighbours(key).collect();
            let cw: Vec<f64> = cell.iter().zip(w).map(|(c, &wk)| if members.contains(c) { wk } else { 0.0 }).collect();
            let (m, _) = weighted_mean(poses, &cw);
            (m, cw.iter().sum())
        }
    };
    Estimate { mean, covariance, robust, cluster_weight, ess }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_heading_is_circular_and_covariance_wraps() {
        let poses = [Pose2::new(0.0, 0.0, 3.1), Pose2::new(2.0, 0.0, -3.1)];
        let (m, c) = weighted_mean(&poses, &[0.5, 0.5]);
        assert!((m.x - 1.0).abs() < 1e-12);
        assert!((m.theta.abs() - std::f64::consts::PI).abs() < 1e-9, "{}", m.theta);
        assert!(c[(2, 2)] < 0.01, "heading variance must use wrapped differences: {}", c[(2, 2)]);
        assert!((c[(0, 0)] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bimodal_cloud_estimate_is_a_mode_not_the_midpoint() {
        // Two equal-looking modes 10 m apart; the left one slightly heavier.
        let mut poses = Vec::new();
        let mut w = Vec::new();
        for k in 0..200 {
            let jitter = (k as f64 * 0.37).sin() * 0.2;
            poses.push(Pose2::new(0.0 + jitter, 5.0 - jitter, 0.1));
            w.push(0.0026);
            poses.push(Pose2::new(10.0 - jitter, 5.0 + jitter, 0.1));
            w.push(0.0024);
        }
        let e = estimate(&poses, &w);
        assert!((e.mean.x - 5.0).abs() < 0.5, "the plain mean is between the modes");
        assert!(e.robust.x.abs() < 0.5 && (e.robust.y - 5.0).abs() < 0.5, "robust estimate {:?}", e.robust);
        assert!((e.cluster_weight - 0.52).abs() < 1e-9);
        assert!((e.ess - 1.0 / (200.0 * (0.0026f64.powi(2) + 0.0024f64.powi(2)))).abs() < 1e-6);
    }
}
