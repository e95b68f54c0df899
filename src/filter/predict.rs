//! The prediction of Algorithm 1 and the prior of a frame: each particle
//! moved by one sample of the motion model, `x_k' ~ p_f(. | x_k, u)`, and
//! the resets that make the prior `(1 - eps) bel(x) + eps u(x)` (sensor
//! resetting / Mixture MCL, the `filter` module doc): a fraction `phi` of
//! the particles redrawn, from the detection-driven proposal `q(x | Z)`
//! (defensive mixture, Hesterberg 1995) or uniformly over the mapped area,
//! with the importance weights that keep the filter consistent, and the
//! next frame's `phi` and `eps` (augmented MCL, Probabilistic Robotics
//! Table 8.3).

use rand::Rng;
use rayon::prelude::*;

use crate::geometry::Pose2;
use crate::likelihood::reference::log_sum_exp;
use crate::model::PreparedDetections;
use crate::motion::{MotionNoise, OdometryNoise, RelativeMotion};
use crate::rng::{Purpose, STREAMS, stream, streams};

use super::{Localization, ParticleFilter, ProposalDensity};

impl ParticleFilter {
    /// The particles moved by one noisy sample of the motion model each,
    /// and which of them to redraw (`reset`): a coin of probability `phi`
    /// each, no coin when `phi` is 0. Both come from stream `(seed, frame,
    /// Motion, k)`, the coin after the motion sample (so the motion does not
    /// depend on `phi`, and one stream per particle serves both).
    pub(super) fn predicted(&self, motion: &RelativeMotion, frame: u64, phi: f64) -> (Vec<Pose2>, Vec<bool>) {
        let noise = match self.params.search_motion_noise {
            Some(wider) if self.global_start && !self.tracker.has_converged() => wider,
            _ => self.params.motion_noise,
        };
        self.moved(&self.poses, motion, noise, frame, Purpose::Motion, phi)
    }

    /// `poses` moved by one sample of `noise` each, and a coin of
    /// probability `phi` each (no coin when `phi` is 0), both from stream
    /// `(seed, frame, purpose, k)`.
    pub(super) fn moved(
        &self,
        poses: &[Pose2],
        motion: &RelativeMotion,
        noise: MotionNoise,
        frame: u64,
        purpose: Purpose,
        phi: f64,
    ) -> (Vec<Pose2>, Vec<bool>) {
        let seed = self.params.seed;
        let sigmas = noise.sigmas(motion);
        let (mut moved, mut coins) = (poses.to_vec(), vec![false; poses.len()]);
        // A block of streams at a time: their first blocks hold these draws.
        moved.par_chunks_mut(STREAMS).zip(coins.par_chunks_mut(STREAMS)).enumerate().for_each(|(b, (poses, coins))| {
            let mut rngs = streams(seed, frame, purpose, (b * STREAMS) as u64);
            for ((pose, coin), rng) in poses.iter_mut().zip(coins).zip(&mut rngs) {
                *pose = OdometryNoise::sample_with_sigmas(motion, sigmas, rng).apply(pose);
                *coin = phi > 0.0 && rng.random::<f64>() < phi;
            }
        });
        (moved, coins)
    }

    /// Redraws the `chosen` predicted particles (a fraction `phi` of them:
    /// `predicted`'s coin flips, none unless `eps > 0`) for the "could be
    /// anywhere" part of the prior, of mass `eps` (module doc): from the
    /// detection-driven proposal when there is one, else uniformly over the
    /// mapped area. Returns which were redrawn (`None` when none) and
    /// whether from the proposal. Draws come from stream `(seed, frame,
    /// purpose, k)`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn reset(
        &self,
        frame: u64,
        purpose: Purpose,
        chosen: Vec<bool>,
        eps: f64,
        poses: &mut [Pose2],
        log_weights: &mut [f64],
        detections: &PreparedDetections,
    ) -> (Option<Vec<bool>>, bool) {
        let seed = self.params.seed;
        let n_q = chosen.iter().filter(|c| **c).count();
        if n_q == 0 {
            return (None, false);
        }
        let kept: Vec<f64> = log_weights.iter().zip(&chosen).filter(|(_, c)| !**c).map(|(w, _)| *w).collect();
        let log_kept = log_sum_exp(&kept);
        // No particle left for bel (or none with weight): the reset carries all the mass.
        let eps = if log_kept.is_finite() { eps.min(1.0) } else { 1.0 };
        let log_keep_share = if log_kept.is_finite() { (1.0 - eps).ln() - log_kept } else { f64::NEG_INFINITY };
        let proposal = self.params.proposal.and_then(|p| {
            ProposalDensity::new(&p, &self.model, &self.map, detections).map(|q| (q, p.defensive_fraction))
        });
        let log_share = eps.ln() - (n_q as f64).ln();
        let (area, map, grid) = (&self.area, &self.map, &self.grid);
        poses.par_iter_mut().zip(log_weights.par_iter_mut()).zip(chosen.par_iter()).enumerate().for_each(
            |(k, ((pose, lw), &c))| {
                if !c {
                    *lw += log_keep_share;
                    return;
                }
                let mut rng = stream(seed, frame, purpose, k as u64);
                match &proposal {
                    Some((q, beta)) => {
                        // Defensive mixture (Hesterberg 1995): `beta u + (1 - beta) q`
                        // covers every pose `u` does, so no part of the prior is missed
                        // and the weights stay below `1 / beta`.
                        *pose = if rng.random::<f64>() < *beta { area.draw(&mut rng) } else { q.sample(map, &mut rng) };
                        let log_u = area.log_uniform_at([pose.x, pose.y]);
                        let log_mix =
                            log_sum_exp(&[beta.ln() + log_u, (1.0 - beta).ln() + q.log_density(pose, map, grid)]);
                        *lw = log_share + log_u - log_mix;
                    }
                    None => {
                        *pose = area.draw(&mut rng);
                        *lw = log_share;
                    }
                }
            },
        );
        (Some(chosen), proposal.is_some())
    }

    /// The next frame's redraw fraction `phi` and prior mass `eps`.
    ///
    /// `eps` (how likely the robot is elsewhere than the belief says) is
    /// augmented MCL's `1 - w_fast / w_slow` (within its floor and cap), at
    /// least the proposal's `kidnap_prior`, and its `lost_prior` while lost.
    /// `phi` is the proposal's start-up, lost or tracking fraction, never
    /// below `eps`; without proposals resets are uniform and `phi = eps`
    /// (augmented MCL as in the book).
    pub(super) fn reset_mass(&self, status: Localization) -> (f64, f64) {
        let mut eps: f64 = 0.0;
        if let Some(a) = self.params.augmented {
            let drop = self.tracker.trend() + self.params.status.dead_band_nats;
            eps = (1.0 - drop.min(0.0).exp()).clamp(a.min_injection, a.max_injection.max(a.min_injection));
        }
        let Some(p) = self.params.proposal else { return (eps, eps) };
        eps = eps.max(p.kidnap_prior);
        let phi = match status {
            // Searching: a global start, or a cloud that spread out after converging.
            Localization::Uncertain if self.global_start || self.tracker.has_converged() => p.startup_fraction,
            Localization::Lost => {
                eps = eps.max(p.lost_prior);
                p.lost_fraction
            }
            _ => p.tracking_fraction,
        };
        // Evidence building up against the belief, short of a report: the
        // lost search's mass and draws in proportion to it.
        let suspicion = self.params.status.check.map_or(0.0, |c| c.suspicion(self.tracker.evidence()));
        if status != Localization::Lost && suspicion > 0.0 {
            eps = eps.max(suspicion * p.lost_prior);
            return (phi.max(suspicion * p.lost_fraction).max(eps), eps);
        }
        (phi.max(eps), eps)
    }
}
