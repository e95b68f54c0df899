//! The measurement update of Algorithm 1: `w_k' = w_k p(Z | Y_d(x_k'), x_k')`
//! with the set likelihood of eq. (8) (RFS) or the best association
//! detection by detection (the MLD baseline, Sec. V-E), zero outside the
//! mapped area when its prior is on, raised to `beta` while a tempered
//! search lasts (the `filter` module doc), normalised in log space. Also
//! what the status reads of a frame with the same likelihood: the fit
//! relative to the all-clutter likelihood of eq. (5) and the predictive
//! check's residual (`check`).

use rand::Rng;
use rayon::prelude::*;

use crate::geometry::Pose2;
use crate::likelihood::reference::log_sum_exp;
use crate::likelihood::{LikelihoodError, Scratch, mld_log_likelihood};
use crate::model::{InView, PreparedDetections, sample_detections};
use crate::rng::{Purpose, stream};

use super::resample::systematic;
use super::{Association, FilterError, ParticleFilter, check, status};

impl ParticleFilter {
    /// `ln p(Z | x)` of one pose (RFS or MLD); `-inf` outside the mapped
    /// area when its prior is on.
    fn log_likelihood(
        &self,
        pose: &Pose2,
        detections: &PreparedDetections,
        scratch: &mut Scratch,
    ) -> Result<f64, LikelihoodError> {
        if self.outside(pose) {
            return Ok(f64::NEG_INFINITY);
        }
        self.model.association_terms_among(
            pose,
            self.map.landmarks(),
            self.grid.candidates(self.model.camera_position(pose)),
            detections,
            &mut scratch.terms,
        )?;
        self.evaluate(scratch)
    }

    /// What `ln p(Z | x)` needs of a pose whatever `Z`: the objects in
    /// view, `None` outside the mapped area when its prior is on.
    fn view(&self, pose: &Pose2) -> Result<Option<Vec<InView>>, LikelihoodError> {
        if self.outside(pose) {
            return Ok(None);
        }
        let mut in_view = Vec::new();
        self.model.in_view_among(
            pose,
            self.map.landmarks(),
            self.grid.candidates(self.model.camera_position(pose)),
            &mut in_view,
        )?;
        Ok(Some(in_view))
    }

    /// [`Self::log_likelihood`] of a pose's [`Self::view`].
    fn log_likelihood_in_view(
        &self,
        view: Option<&[InView]>,
        detections: &PreparedDetections,
        scratch: &mut Scratch,
    ) -> Result<f64, LikelihoodError> {
        let Some(in_view) = view else { return Ok(f64::NEG_INFINITY) };
        self.model.terms_in_view(in_view, detections, &mut scratch.terms)?;
        self.evaluate(scratch)
    }

    /// The likelihood's exponent this frame when it is not 1: a global
    /// start that has not converged yet, with `search_tempering` on.
    pub(super) fn tempering(&self) -> Option<f64> {
        self.params.search_tempering.filter(|b| *b != 1.0 && self.global_start && !self.tracker.has_converged())
    }

    /// Eq. (8) (RFS) or the best association (MLD) for the factors in `scratch.terms`.
    fn evaluate(&self, scratch: &mut Scratch) -> Result<f64, LikelihoodError> {
        Ok(match self.params.association {
            Association::Rfs => scratch.log_likelihood(&self.params.likelihood)?.log_likelihood,
            Association::Mld => mld_log_likelihood(&scratch.terms),
        })
    }

    /// `ln p(Z | x_k)` for every pose, in parallel, in particle order.
    pub(super) fn likelihoods(
        &self,
        poses: &[Pose2],
        detections: &PreparedDetections,
    ) -> Result<Vec<f64>, FilterError> {
        let lls = poses
            .par_iter()
            .map_init(Scratch::default, |scratch, pose| self.log_likelihood(pose, detections, scratch))
            .collect::<Result<_, _>>()?;
        Ok(lls)
    }

    /// The predictive check's residual of this frame (`filter::check`), run
    /// once the filter has reported itself converged: `K` particles drawn
    /// by their prior weights (systematic, stream `(seed, frame, Check,
    /// u64::MAX)`), leaving out this frame's resets (drawn from `q(x | Z)`,
    /// they have seen `Z`; their mass is the prior's "anywhere" part, not
    /// the belief's), `lls` their likelihoods of the frame.
    pub(super) fn predictive_residual(
        &self,
        frame: u64,
        poses: &[Pose2],
        log_weights: &[f64],
        reset: Option<&[bool]>,
        lls: &[f64],
        n_detections: usize,
    ) -> Option<check::Residual> {
        let check = self.params.status.check?;
        if !self.tracker.has_converged() {
            return None;
        }
        let mut weights = super::weights_of(log_weights);
        if let Some(reset) = reset {
            weights.iter_mut().zip(reset).filter(|(_, r)| **r).for_each(|(w, _)| *w = 0.0);
        }
        let total: f64 = weights.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let picks = systematic(
            &weights,
            total,
            check.samples,
            stream(self.params.seed, frame, Purpose::Check, u64::MAX).random(),
        );
        let observed: Vec<f64> = picks.iter().map(|&i| lls[i]).collect();
        let pick_poses: Vec<Pose2> = picks.iter().map(|&i| poses[i]).collect();
        check::residual(
            &self.model,
            &pick_poses,
            &picks,
            &observed,
            n_detections,
            self.params.seed,
            frame,
            &CheckScoring(self),
        )
    }

    /// [`applied`] to the filter's own weights.
    pub(super) fn apply_likelihoods(&mut self, lls: &[f64], beta: f64) -> (f64, bool) {
        let (log_weights, log_evidence, degenerate) = applied(&self.log_weights, lls, beta);
        self.log_weights = log_weights;
        (log_evidence, degenerate)
    }

    /// Measurement update alone (no motion, no resampling): multiplies each
    /// weight by the likelihood of `detections` (never tempered) and normalises. Returns
    /// `ln sum_k w_k p(Z | x_k)` and whether the weights had to be kept
    /// because every likelihood was zero.
    pub fn update(&mut self, detections: &PreparedDetections) -> Result<(f64, bool), FilterError> {
        let lls = self.likelihoods(&self.poses, detections)?;
        Ok(self.apply_likelihoods(&lls, 1.0))
    }

    /// `ln` of the frame's mean likelihood relative to the likelihood of the
    /// same detections as pure clutter (eq. (5)): raw set likelihoods shrink
    /// with every detection, so their averages would track the detection
    /// count, not the fit. A degenerate frame counts as the worst fit; without
    /// clutter (lambda = 0) the reference is undefined (`None`).
    pub(super) fn fit(
        &self,
        log_mean_likelihood: f64,
        degenerate: bool,
        detections: &PreparedDetections,
    ) -> Option<f64> {
        if degenerate {
            return Some(status::WORST_FIT_NATS);
        }
        let fit = log_mean_likelihood - check::log_clutter_only(&self.model, detections.len());
        fit.is_finite().then_some(fit)
    }
}

/// Multiplies each weight by its likelihood raised to `beta` (1 but while
/// the search is tempered) and normalises in log space. Returns the new
/// log-weights, `ln sum_k w_k p(Z | x_k)` (untempered) and whether the
/// update failed (no particle with a positive likelihood, or no finite
/// sum), in which case the weights are the prior's, normalised (resets may
/// have changed their sum) with NaN weights dropped, or uniform when the
/// prior has no finite mass.
pub(super) fn applied(log_weights: &[f64], lls: &[f64], beta: f64) -> (Vec<f64>, f64, bool) {
    let updated = weighted_by(log_weights, lls, beta);
    let log_norm = log_sum_exp(&updated);
    // The same support: finite exactly when `log_norm` is.
    let log_evidence = if beta == 1.0 { log_norm } else { log_sum_exp(&weighted_by(log_weights, lls, 1.0)) };
    if !log_norm.is_finite() {
        let prior_norm = log_sum_exp(log_weights);
        let prior = if prior_norm.is_finite() {
            log_weights.iter().map(|w| if w.is_nan() { f64::NEG_INFINITY } else { *w - prior_norm }).collect()
        } else {
            vec![-(log_weights.len() as f64).ln(); log_weights.len()]
        };
        return (prior, f64::NEG_INFINITY, true);
    }
    (updated.into_iter().map(|w| w - log_norm).collect(), log_evidence, false)
}

/// Log-weights times likelihoods to the power `beta`, unnormalised: `ln w_k
/// + beta ln p(Z | x_k)`, and `-inf` where either is NaN (no weight).
pub(super) fn weighted_by(log_weights: &[f64], lls: &[f64], beta: f64) -> Vec<f64> {
    log_weights
        .iter()
        .zip(lls)
        .map(|(lw, ll)| if ll.is_nan() || lw.is_nan() { f64::NEG_INFINITY } else { lw + beta * ll })
        .collect()
}

/// The predictive check's questions at a pose, answered with the filter's
/// own likelihood and the objects its grid has near the pose.
struct CheckScoring<'a>(&'a ParticleFilter);

impl check::PoseScoring for CheckScoring<'_> {
    type View = Option<Vec<InView>>;

    fn view(&self, pose: &Pose2) -> Option<Self::View> {
        self.0.view(pose).ok()
    }

    fn sample(&self, pose: &Pose2, rng: &mut rand_chacha::ChaCha8Rng) -> Option<Vec<crate::model::Detection>> {
        let landmarks = self.0.map.landmarks();
        sample_detections(
            &self.0.model,
            self.0.grid.candidates(self.0.model.camera_position(pose)).iter().map(|&k| &landmarks[k as usize]),
            pose,
            rng,
        )
        .ok()
    }

    fn log_likelihood(&self, view: &Self::View, z: &PreparedDetections, scratch: &mut Scratch) -> Option<f64> {
        self.0.log_likelihood_in_view(view.as_deref(), z, scratch).ok()
    }
}
