//! The resampling of Algorithm 1: systematic resampling whenever the
//! effective sample size falls below a fraction (`resample_threshold`) of
//! the particle count, to the KLD sample size (`kld`, Fox 2003) once the
//! filter reports itself converged and to the full budget before. The same
//! systematic draw picks the predictive check's particles (`update`).

use rand::Rng;

use crate::rng::{Purpose, stream};

use super::{Localization, ParticleFilter};

impl ParticleFilter {
    /// Systematic resampling when ESS is low, to the KLD sample size when
    /// KLD sampling is on (else to `particles`).
    pub(super) fn resample_if_needed(&mut self, weights: &[f64], ess: f64) -> bool {
        let n = self.poses.len();
        if ess >= self.params.resample_threshold * n as f64 {
            return false;
        }
        let mut rng = stream(self.params.seed, self.frame, Purpose::Resample, 0);
        // KLD sampling shrinks the cloud only once the filter reports itself
        // converged: while searching, a cloud that has collapsed on a few
        // wrong modes occupies few bins, and shrinking it would lose the
        // true mode before the evidence arrives.
        let n_out = match self.params.kld {
            Some(kld) if self.tracker.status() == Localization::Converged => kld.sample_size(
                &self.poses,
                weights,
                self.params.particles,
                &mut stream(self.params.seed, self.frame, Purpose::Resample, 1),
            ),
            _ => self.params.particles,
        };
        self.poses = systematic(weights, 1.0, n_out, rng.random()).into_iter().map(|i| self.poses[i]).collect();
        self.log_weights = vec![-(n_out as f64).ln(); n_out];
        true
    }
}

/// Systematic resampling: `n` indices into `weights` (which sum to
/// `total`), with offset `u0` in [0, 1) of the first of `n` even steps.
pub(super) fn systematic(weights: &[f64], total: f64, n: usize, u0: f64) -> Vec<usize> {
    let step = total / n as f64;
    let mut u = u0 * step;
    let (mut i, mut cumulative) = (0, weights[0]);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        while u > cumulative && i + 1 < weights.len() {
            i += 1;
            cumulative += weights[i];
        }
        out.push(i);
        u += step;
    }
    out
}
