//! The range `r_max` by profile likelihood: EM (`em`) converged at each
//! candidate range of an interval, 1 m then 0.25 m steps, and the one of
//! largest likelihood kept. Where `p_d` of eq. (2) is small at the range it
//! is weakly identified (the paper's `p_d` at 10 m is 0.007).

use crate::model::{ModelError, SensorModelParams};

use super::em::{em, total_log_likelihood};
use super::{CalibrationError, CalibrationFrame, CalibrationParams};

/// The range `r_max` of largest profile likelihood in `[lo, hi]`: EM
/// converged at the given range, then from there at each candidate (1 m
/// steps, then 0.25 m steps within 1 m of the best), so every candidate's
/// likelihood is a converged one from the same start.
pub(super) fn profile_range(
    theta: &SensorModelParams,
    landmarks: &[crate::map::Landmark],
    frames: &[CalibrationFrame],
    params: &CalibrationParams,
    [lo, hi]: [f64; 2],
) -> Result<f64, CalibrationError> {
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
        return Err(CalibrationError::Model {
            iteration: 0,
            source: ModelError::InvalidParameter {
                name: "estimate_range_m",
                value: lo,
                expected: "an interval 0 < lo <= hi (metres)",
            },
        });
    }
    let start = em(theta.clone(), landmarks, frames, params, params.max_iterations)?.theta;
    let mut best = (f64::NEG_INFINITY, theta.detection.max_range_m);
    let scan = |candidates: Vec<f64>, best: &mut (f64, f64)| -> Result<(), CalibrationError> {
        for r in candidates {
            let mut from = start.clone();
            from.detection.max_range_m = r;
            let fit = match em(from, landmarks, frames, params, params.max_iterations) {
                Ok(fit) => fit,
                Err(CalibrationError::NoObjectsInView { .. }) => continue,
                Err(e) => return Err(e),
            };
            let ll = total_log_likelihood(&fit.stats);
            if ll > best.0 {
                *best = (ll, r);
            }
        }
        Ok(())
    };
    let coarse = (0..=((hi - lo).floor() as usize)).map(|k| lo + k as f64).collect();
    scan(coarse, &mut best)?;
    let centre = best.1;
    let fine =
        (-4..=4).filter(|k| *k != 0).map(|k| centre + 0.25 * k as f64).filter(|r| (lo..=hi).contains(r)).collect();
    scan(fine, &mut best)?;
    Ok(best.1)
}
