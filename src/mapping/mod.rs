//! Building the semantic map `Y` from detections at known poses (beyond the
//! paper; the method of Bowman, Atanasov et al., "Probabilistic Data
//! Association for Semantic SLAM", ICRA 2017, with the poses given by
//! lidar AMCL). The landmarks' positions and classes are the unknowns, the
//! observation model of eq. (2)-(4) is known (`calibrate` learns it), and
//! which object caused which detection is the latent variable, weighed
//! through the marginals of eq. (8) as `calibrate` does for the sensor. No
//! I/O here: `cli::map` reads the recording and writes the map.
//!
//! [`build_map`] (here, with the parameters and the result types) runs
//! rounds of births, EM, merges and removals until no landmark is born.
//! The parts below are the modules `births` (the birth score and its
//! local maxima), `em` (the E- and M-steps and the jumps), `bic` (merges
//! and removals) and `change` (change detection and the result).
//!
//! - **Births.** A landmark of class `t` at `p` alone changes a frame's
//!   likelihood by the ratio `p(Z | {y}) / p(Z | {}) = 1 - p_d + p_d sum_j
//!   p_z(z_j | y) / (lambda kappa)` (eq. (8) with one object: it explains
//!   at most one detection, or is missed). With a current map, each
//!   detection counts with its probability of being clutter under it (the
//!   E-step's `P(z_j clutter)`), so the score is what the clutter-explained
//!   detections gain from one more object. Its sum over the frames is
//!   evaluated on a grid ([`MappingParams::cell_m`]) over the area the
//!   camera saw, per class; local maxima above the penalty, at least
//!   [`MappingParams::birth_separation_m`] apart, at most
//!   [`MappingParams::max_births_per_round`] a round, are born (a birth that
//!   is removed again is not tried twice). Rays of clutter
//!   rarely meet, and every frame that sees a point without a detection
//!   there pays `ln(1 - p_d)`: clutter at the configured rate does not
//!   build landmarks.
//! - **EM.** E-step: eq. (8)'s marginals at each frame's ground-truth pose
//!   ([`crate::likelihood::association_marginals`]). M-step, per landmark:
//!   the position maximising its part of the expected complete-data
//!   log-likelihood, `sum_j P(z_j from y_i) (ln p_d + ln N(b_j - beta))`
//!   plus `P(missed) ln(1 - p_d)` over the frames that see it (eq. (2)-(3)),
//!   by Newton steps with the Gauss-Newton curvature of the bearings and
//!   the curvature of `ln p_d`, capped at [`MappingParams::max_step_m`]; the
//!   class maximising `sum_j P(z_j from y_i) ln p_c(c_j | t) p_s(s_j | c_j, t)`.
//!   The position covariance is the inverse of that curvature. Then one
//!   landmark at a time may jump within a window to where the birth score
//!   of it alone (the others fixed) is highest, when the likelihood rises.
//! - **Merge and removal (BIC).** A landmark must pay for itself: the
//!   penalty is `(d / 2) ln n` nats for its `d = 2` coordinates and `n`
//!   detections. Two landmarks of a class closer than
//!   [`MappingParams::merge_radius_m`] become one when the log-likelihood
//!   lost by merging them is below the penalty; a landmark whose removal
//!   costs less than the penalty is removed.
//! - **Change detection.** With a prior map its landmarks start EM and pay
//!   no penalty. One is removed when the frames should have seen it
//!   ([`MappingParams::missing_min_expected`] expected detections) and
//!   explain themselves better without it by [`MappingParams::change_nats`];
//!   EM carries one away only to where the frames prefer it by the penalty
//!   and it explains that evidence. At the end the kept landmarks are
//!   paired with the prior's by place, of one class and within
//!   [`MappingParams::moved_max_m`], with the fewest changes and then the
//!   least squared displacement (Kuhn-Munkres): a pair farther apart than
//!   [`MappingParams::moved_threshold_m`] is *moved*, a prior landmark left
//!   unpaired *missing* (where the frames expected
//!   [`MappingParams::missing_min_expected`] detections of it; else it is
//!   kept as it was), a kept one *added* (one EM carried from a prior place
//!   must then pay for itself as a birth). Which landmark EM carried where
//!   does not matter, only where the kept ones are.

pub mod area;
mod bic;
mod births;
mod change;
mod em;
pub mod score;

use bic::{merge, remove};
use births::relocate;
use births::{MAX_GRID_CELLS, birth_grid, local_maxima};
use change::{finish, keep_prior_unless_moved};
use em::{Problem, em};
pub use em::{explained_detections, locate_known};

use crate::calibrate::CalibrationFrame;
use crate::likelihood::LikelihoodError;
use crate::map::{Landmark, LandmarkUncertainty, SemanticMap};
use crate::model::{ClassId, ModelError, SensorModel};

// What the tests (`use super::*`) name and this file does not.
#[cfg(test)]
use crate::likelihood::{LikelihoodConfig, Scratch};
#[cfg(test)]
use births::Grid;
#[cfg(test)]
use em::Obs;

/// Settings of the map builder.
#[derive(Clone, Debug, PartialEq)]
pub struct MappingParams {
    /// Side of the birth-score grid's cells (m). Default 0.2 (EM refines within the cell).
    pub cell_m: f64,
    /// Nats a landmark must explain to exist; `None`: BIC, `ln n` for `n` detections.
    pub penalty_nats: Option<f64>,
    /// Built landmarks explaining fewer expected detections are left out of the map. Default 3.
    pub min_detections: f64,
    /// Built landmarks whose position standard deviation along their
    /// covariance's major axis exceeds this are left out (m): one placed
    /// along a ray it was only seen down (an object straight ahead). Default
    /// 1.0 (0.3 left out a third of the office's landmarks, and replays with
    /// the thinner maps tracked worse: docs/mapping.md).
    pub max_position_sd_m: f64,
    /// Rounds of births, each followed by EM, merges and removals. Default 40.
    pub max_rounds: usize,
    /// EM iterations per round at most. Default 30.
    pub em_iterations: usize,
    /// EM stops when no landmark moves more than this (m). Default 0.001.
    pub tolerance_m: f64,
    /// Landmarks born in one round are at least this far apart (m). Default 1.0.
    pub birth_separation_m: f64,
    /// Births per round at most, best first (fewer at once: fewer ghosts where
    /// rays of two objects cross, which the first births explain away). Default 8.
    pub max_births_per_round: usize,
    /// Landmarks of a class closer than this are tested for a merge (m). Default 1.0.
    pub merge_radius_m: f64,
    /// Largest position change of one Gauss-Newton step (m). Default 0.5.
    pub max_step_m: f64,
    /// A prior landmark and the kept one paired with it farther apart than this: moved (m). Default 0.5 (the threshold).
    pub moved_threshold_m: f64,
    /// A prior landmark and a kept one of its class farther apart than this are not one object (m). Default 3.
    pub moved_max_m: f64,
    /// A prior landmark can be missing only where the frames expected this many detections of it. Default 3.
    pub missing_min_expected: f64,
    /// The evidence a change of a prior landmark needs (nats): removing a
    /// missing one gains this much, and a moved one explains this much at its
    /// new place (which the frames must prefer by the penalty). Default 3
    /// (odds of 20 to 1; absence is weak evidence: an object expected 5 times
    /// and never seen gives about 5 nats, less than a birth's penalty).
    pub change_nats: f64,
}

impl Default for MappingParams {
    fn default() -> Self {
        Self {
            cell_m: 0.2,
            penalty_nats: None,
            min_detections: 3.0,
            max_position_sd_m: 1.0,
            max_rounds: 40,
            em_iterations: 30,
            tolerance_m: 1e-3,
            birth_separation_m: 1.0,
            max_births_per_round: 8,
            merge_radius_m: 1.0,
            max_step_m: 0.5,
            moved_threshold_m: 0.5,
            moved_max_m: 3.0,
            missing_min_expected: 3.0,
            change_nats: 3.0,
        }
    }
}

impl MappingParams {
    /// Rejects lengths <= 0, negative or non-finite thresholds and zero counts.
    pub fn validate(&self) -> Result<(), MappingError> {
        let positive = [
            ("cell_m", self.cell_m),
            ("tolerance_m", self.tolerance_m),
            ("birth_separation_m", self.birth_separation_m),
            ("max_step_m", self.max_step_m),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(MappingError::Param { name, value, expected: "a length > 0 (metres)" });
            }
        }
        let nonneg = [
            ("merge_radius_m", self.merge_radius_m),
            ("moved_threshold_m", self.moved_threshold_m),
            ("moved_max_m", self.moved_max_m),
            ("min_detections", self.min_detections),
            ("max_position_sd_m", self.max_position_sd_m),
            ("missing_min_expected", self.missing_min_expected),
            ("change_nats", self.change_nats),
            ("penalty_nats", self.penalty_nats.unwrap_or(0.0)),
        ];
        for (name, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(MappingError::Param { name, value, expected: "a finite value >= 0" });
            }
        }
        for (name, value) in [
            ("em_iterations", self.em_iterations),
            ("max_rounds", self.max_rounds),
            ("max_births_per_round", self.max_births_per_round),
        ] {
            if value == 0 {
                return Err(MappingError::Param { name, value: 0.0, expected: "a count >= 1" });
            }
        }
        Ok(())
    }
}

/// Why no map can be built.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    #[error("no frames with a ground-truth pose: nothing to map from")]
    NoFrames,
    #[error("{frames} frames with a ground-truth pose but not one detection: nothing to map")]
    NoDetections { frames: usize },
    #[error(
        "no landmark explains the detections: {detections} detections in {frames} frames are clutter at the configured rate ({rate} per frame), or explain too little ({dropped} built landmarks left out for too few detections or too imprecise positions), and no prior landmark remains; check the ground-truth frame, the camera yaw and the bearing sign, or calibrate the sensor"
    )]
    NoLandmarks { detections: usize, frames: usize, rate: f64, dropped: usize },
    #[error("the prior map's classes {prior:?} differ from the sensor model's {model:?}")]
    PriorClasses { prior: Vec<String>, model: Vec<String> },
    #[error("frame #{frame} (t = {t_ns} ns): {source}")]
    Detection { frame: usize, t_ns: i64, source: ModelError },
    #[error("mapping parameter {name} = {value}: expected {expected}")]
    Param { name: &'static str, value: f64, expected: &'static str },
    #[error(transparent)]
    Likelihood(#[from] LikelihoodError),
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// One landmark of the built map.
#[derive(Clone, Debug, PartialEq)]
pub struct MappedLandmark {
    pub landmark: Landmark,
    /// Position covariance (m^2): the inverse of the M-step's curvature (bearings and `ln p_d`).
    pub covariance_m2: [[f64; 2]; 2],
    /// Expected detections it explains (sum of `P(z_j from y_i)`).
    pub detections: f64,
    /// Frames that had it in view.
    pub frames_in_view: usize,
    /// The first frame (index into the frames) with a detection most likely from it.
    pub first_frame: Option<usize>,
    /// Whether it comes from the prior map.
    pub prior: bool,
}

/// A local maximum of the birth score.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub class: ClassId,
    pub position: [f64; 2],
    /// Birth score (nats gained by a landmark here).
    pub score_nats: f64,
    /// Whether it was born (above the penalty and not suppressed).
    pub born: bool,
}

/// What one round did.
#[derive(Clone, Debug, PartialEq)]
pub struct Round {
    pub round: usize,
    pub em_iterations: usize,
    pub merged: usize,
    pub removed: usize,
    /// Local maxima of the birth score above half the penalty.
    pub candidates: Vec<Candidate>,
    pub born: usize,
    /// Landmarks after the round (class, position).
    pub landmarks: Vec<(ClassId, [f64; 2])>,
    /// `sum_f ln p(Z_f | Y, x_f)` before the births.
    pub log_likelihood: f64,
}

/// A difference from the prior map.
#[derive(Clone, Debug, PartialEq)]
pub enum Change {
    Added { id: u32, class: ClassId, position: [f64; 2] },
    Moved { id: u32, class: ClassId, from: [f64; 2], to: [f64; 2] },
    Missing { id: u32, class: ClassId, position: [f64; 2] },
}

/// What a [`Change`] rests on.
#[derive(Clone, Debug, PartialEq)]
pub struct ChangeEvidence {
    /// How much better eq. (8) fits the frames that see the place with the
    /// change than without it (nats): the map as built against the same
    /// map with the landmark left out (added), back where the prior had it
    /// (moved), or put back (missing).
    pub nats: f64,
    /// Detections the landmark explains (added, moved); for a missing one,
    /// the detections its place was expected to give (`sum p_d`).
    pub detections: f64,
    /// The frames that see the place (either place, for a move), in frame order.
    pub frames: Vec<usize>,
}

/// The built map and how it was built.
#[derive(Clone, Debug, PartialEq)]
pub struct MappingResult {
    pub landmarks: Vec<MappedLandmark>,
    pub rounds: Vec<Round>,
    /// Births stopped before [`MappingParams::max_rounds`].
    pub converged: bool,
    /// Against the prior map (empty without one).
    pub changes: Vec<Change>,
    /// What each of `changes` rests on, in their order.
    pub change_evidence: Vec<ChangeEvidence>,
    /// Prior landmarks the frames could not judge (too few expected detections): kept as they were.
    pub unobserved_prior: usize,
    /// Built landmarks left out for explaining fewer than [`MappingParams::min_detections`]
    /// or being placed less precisely than [`MappingParams::max_position_sd_m`].
    pub dropped: usize,
    pub frames: usize,
    /// Frames no association explains (zero likelihood), left out.
    pub frames_skipped: usize,
    pub detections: usize,
    /// Expected detections explained by landmarks, and by clutter.
    pub expected_matched: f64,
    pub expected_clutter: f64,
    pub log_likelihood: f64,
    pub penalty_nats: f64,
    /// Per frame and detection, the landmark (index into `landmarks`) it most likely came from (`None`: clutter).
    pub associations: Vec<Vec<Option<usize>>>,
}

/// A landmark while the map is built.
#[derive(Clone, Debug)]
struct Current {
    class: ClassId,
    position: [f64; 2],
    /// Its id and position in the prior map.
    prior: Option<(u32, [f64; 2])>,
    covariance: [[f64; 2]; 2],
    /// Where it was born (a birth there is not tried again once removed).
    born_at: Option<[f64; 2]>,
}

/// Keeps the elements whose index `keep` accepts.
fn retain_where<T>(v: &mut Vec<T>, keep: impl Fn(usize) -> bool) {
    let mut k = 0;
    v.retain(|_| {
        k += 1;
        keep(k - 1)
    });
}

/// The standard deviation along a 2 x 2 covariance's major axis.
pub fn major_sd(c: [[f64; 2]; 2]) -> f64 {
    let (m, d) = (0.5 * (c[0][0] + c[1][1]), 0.5 * (c[0][0] - c[1][1]));
    (m + d.hypot(c[0][1])).max(0.0).sqrt()
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn as_landmarks(current: &[Current]) -> Vec<Landmark> {
    current
        .iter()
        .enumerate()
        .map(|(k, c)| Landmark {
            id: k as u32,
            class: c.class,
            position: c.position,
            yaw_rad: 0.0,
            ..Default::default()
        })
        .collect()
}

/// Builds the map from `frames` (detections at ground-truth poses) with
/// `model`, starting from `prior` when given (module doc). `on_round` sees
/// each round as it ends (for a progress bar).
pub fn build_map(
    model: &SensorModel,
    frames: &[CalibrationFrame],
    prior: Option<&SemanticMap>,
    params: &MappingParams,
    on_round: &mut dyn FnMut(&Round),
) -> Result<MappingResult, MappingError> {
    params.validate()?;
    if frames.is_empty() {
        return Err(MappingError::NoFrames);
    }
    let detections: usize = frames.iter().map(|f| f.detections.len()).sum();
    if detections == 0 {
        return Err(MappingError::NoDetections { frames: frames.len() });
    }
    if let Some(p) = prior
        && p.classes() != model.classes()
    {
        return Err(MappingError::PriorClasses { prior: p.classes().to_vec(), model: model.classes().to_vec() });
    }
    if !(model.clutter_rate() > 0.0) {
        // Every frame with a detection no landmark explains would be impossible: nothing could be born.
        return Err(MappingError::Param {
            name: "clutter.rate",
            value: model.clutter_rate(),
            expected: "a clutter rate > 0 (false alarms per frame): the map is built from detections clutter explains first",
        });
    }
    let problem = Problem::new(model, frames)?;
    let penalty = params.penalty_nats.unwrap_or_else(|| (detections.max(2) as f64).ln());
    let mut current: Vec<Current> = prior
        .map(|p| {
            p.landmarks()
                .iter()
                .map(|l| Current {
                    class: l.class,
                    position: l.position,
                    prior: Some((l.id, l.position)),
                    covariance: [[0.0; 2]; 2],
                    born_at: None,
                })
                .collect()
        })
        .unwrap_or_default();
    let grid = birth_grid(&problem, params.cell_m);
    let cells = (grid.rows as f64) * (grid.cols as f64) * model.classes().len() as f64;
    if cells > MAX_GRID_CELLS {
        return Err(MappingError::Param {
            name: "cell_m",
            value: params.cell_m,
            expected: "cells large enough for the area seen (at most 50 million cells x classes; the area is the trajectory padded by the range)",
        });
    }
    let k = model.classes().len();
    let mut rounds = Vec::new();
    let mut converged = false;
    // Births removed again (class, birth position): not tried twice.
    let mut rejected: Vec<(ClassId, [f64; 2])> = Vec::new();
    for round in 1..=params.max_rounds {
        // A prior landmark whose object moved is first looked for around where the prior has it.
        if round == 1 && prior.is_some() {
            relocate(&problem, &mut current)?;
        }
        let mut em_iterations = em(&problem, &mut current, params)?;
        if relocate(&problem, &mut current)? > 0 {
            em_iterations += em(&problem, &mut current, params)?;
        }
        keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
        let merged = merge(&problem, &mut current, params, penalty, &mut rejected)?;
        let removed = remove(&problem, &mut current, params, penalty, &mut rejected)?;
        if merged + removed > 0 {
            em(&problem, &mut current, params)?;
            keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
        }
        let landmarks = as_landmarks(&current);
        let e = problem.e_step(&landmarks)?;
        let log_likelihood = e.iter().flatten().map(|f| f.log_likelihood).sum();
        let scores = problem.birth_scores(&e, &grid);
        let mut candidates = local_maxima(&scores, &grid, k, 0.5 * penalty);
        let mut born = 0;
        let mut accepted: Vec<[f64; 2]> = Vec::new();
        for c in candidates.iter_mut() {
            if born < params.max_births_per_round
                && c.score_nats > penalty
                && accepted.iter().all(|a| distance(*a, c.position) >= params.birth_separation_m)
                && !rejected
                    .iter()
                    .any(|(class, p)| *class == c.class && distance(*p, c.position) < 0.5 * params.birth_separation_m)
            {
                c.born = true;
                accepted.push(c.position);
                current.push(Current {
                    class: c.class,
                    position: c.position,
                    prior: None,
                    covariance: [[0.0; 2]; 2],
                    born_at: Some(c.position),
                });
                born += 1;
            }
        }
        let record = Round {
            round,
            em_iterations,
            merged,
            removed,
            candidates,
            born,
            landmarks: current.iter().map(|c| (c.class, c.position)).collect(),
            log_likelihood,
        };
        on_round(&record);
        rounds.push(record);
        if born == 0 {
            converged = true;
            break;
        }
    }
    if !converged {
        em(&problem, &mut current, params)?;
        keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
        merge(&problem, &mut current, params, penalty, &mut rejected)?;
        remove(&problem, &mut current, params, penalty, &mut rejected)?;
        em(&problem, &mut current, params)?;
        keep_prior_unless_moved(&problem, &mut current, penalty, params.change_nats)?;
    }
    finish(&problem, current, prior, params, penalty, rounds, converged)
}

impl MappingResult {
    /// Per landmark, the detections each run gave it (their most likely
    /// source, [`Self::associations`]), for frames built from several runs:
    /// frame `k` is of run `run_of_frame[k]`, `runs` runs in all.
    pub fn detections_per_run(&self, run_of_frame: &[usize], runs: usize) -> Vec<Vec<usize>> {
        let mut counts = vec![vec![0; runs]; self.landmarks.len()];
        for (k, frame) in self.associations.iter().enumerate() {
            let Some(&run) = run_of_frame.get(k).filter(|&&r| r < runs) else { continue };
            for &i in frame.iter().flatten() {
                counts[i][run] += 1;
            }
        }
        counts
    }

    /// Where detection `j` of frame `k` (`frame`) points, from the camera:
    /// to the landmark most likely behind it, or along its bearing to the
    /// range when clutter is; and whether a landmark explains it.
    pub fn ray(&self, model: &SensorModel, k: usize, frame: &CalibrationFrame, j: usize) -> ([f64; 2], [f64; 2], bool) {
        let camera = model.camera_position(&frame.pose);
        match self.associations.get(k).and_then(|a| a.get(j).copied().flatten()) {
            Some(i) => (camera, self.landmarks[i].landmark.position, true),
            None => {
                let d = &model.params().detection;
                let a = frame.pose.theta + d.camera_yaw_rad + frame.detections[j].bearing_rad;
                (camera, [camera[0] + d.max_range_m * a.cos(), camera[1] + d.max_range_m * a.sin()], false)
            }
        }
    }

    /// The built map with `classes`, the area `bounds` and `free_space` (see
    /// [`area`]); each landmark with its covariance and the unstated
    /// existence probability (`map::UNSTATED_EXISTENCE`: a built map has
    /// spurious landmarks too).
    pub fn to_map(
        &self,
        classes: &[String],
        bounds: Option<([f64; 2], [f64; 2])>,
        free_space: Vec<Vec<[f64; 2]>>,
    ) -> Result<SemanticMap, ModelError> {
        let landmarks = self.landmarks.iter().map(|l| Landmark {
            uncertainty: LandmarkUncertainty {
                covariance_m2: l.covariance_m2,
                existence: crate::map::UNSTATED_EXISTENCE,
            },
            ..l.landmark.clone()
        });
        let map = SemanticMap::new(classes.to_vec(), landmarks.collect())?;
        let map = match bounds {
            Some((lo, hi)) => map.with_bounds(lo, hi)?,
            None => map,
        };
        map.with_free_space(free_space)
    }
}

#[cfg(test)]
mod tests;
