//! Change detection against a prior map ("Change detection" in the module
//! doc of `mapping`): a prior landmark EM carried away goes back unless the
//! frames' log-likelihood (eq. (8)) prefers its new place by the penalty and
//! it explains enough there (`keep_prior_unless_moved`); at the end
//! (`finish`), born landmarks explaining too little are left out, EM's long
//! moves and missing-and-born pairs of a class are *moved*, the other missing
//! ones *missing*, the other born ones *added* with ids after the prior's,
//! and a last E-step gives the result.

use super::em::{Problem, observations, view_frames};
use super::{
    Change, ChangeEvidence, Current, MappedLandmark, MappingError, MappingParams, MappingResult, Round, as_landmarks,
    distance, major_sd, retain_where,
};
use crate::likelihood::Scratch;
use crate::map::{Landmark, SemanticMap};
use crate::model::ClassId;

/// A prior landmark stays where the prior has it unless the frames prefer
/// where EM carried it by the penalty (as a birth there would need) and it
/// explains [`MappingParams::change_nats`] there (a move is a change the data must show:
/// a landmark seen a few times far away drifts by chance, and one whose
/// object is gone drifts out of the frames that missed it; back where the
/// prior has it, the removal test finds it missing).
pub(super) fn keep_prior_unless_moved(
    problem: &Problem,
    current: &mut [Current],
    penalty: f64,
    change_nats: f64,
) -> Result<(), MappingError> {
    let mut scratch = Scratch::default();
    let all: Vec<u32> = (0..current.len() as u32).collect();
    for i in 0..current.len() {
        let Some((_, from)) = current[i].prior else { continue };
        if distance(from, current[i].position) < 1e-9 {
            continue;
        }
        let moved = as_landmarks(current);
        let mut back = moved.clone();
        back[i].position = from;
        // The frames that see it at either place.
        let mut frames: Vec<usize> = (0..problem.frames.len())
            .filter(|&f| {
                [from, current[i].position].iter().any(|&p| problem.model.observe(&problem.frames[f].pose, p).is_some())
            })
            .collect();
        frames.dedup();
        let with = problem.log_likelihood_of(&moved, &all, &frames, &mut scratch)?;
        let gain = with - problem.log_likelihood_of(&back, &all, &frames, &mut scratch)?;
        // Where it went, it must also pay for itself as a new landmark would.
        let others: Vec<u32> = all.iter().copied().filter(|&k| k as usize != i).collect();
        let pays = with - problem.log_likelihood_of(&moved, &others, &frames, &mut scratch)?;
        if gain < penalty || pays < change_nats {
            current[i].position = from;
        }
    }
    Ok(())
}

/// The final E-step, ids, changes and the result.
pub(super) fn finish(
    problem: &Problem,
    mut current: Vec<Current>,
    removed_prior: Vec<(u32, ClassId, [f64; 2])>,
    prior: Option<&SemanticMap>,
    params: &MappingParams,
    penalty: f64,
    rounds: Vec<Round>,
    converged: bool,
) -> Result<MappingResult, MappingError> {
    // Born landmarks explaining too little are left out.
    let e = problem.e_step(&as_landmarks(&current))?;
    let (obs, _) = observations(&e, current.len(), &problem.prepared);
    let explained: Vec<f64> = obs.iter().map(|o| o.iter().map(|o| o.weight).sum()).collect();
    let keep: Vec<bool> = current
        .iter()
        .zip(&explained)
        .map(|(c, &d)| {
            c.prior.is_some() || (d >= params.min_detections && major_sd(c.covariance) <= params.max_position_sd_m)
        })
        .collect();
    let dropped = keep.iter().filter(|k| !**k).count();
    retain_where(&mut current, |k| keep[k]);
    // Changes against the prior: EM's moves, then missing-and-born pairs.
    let mut changes = Vec::new();
    let mut ids: Vec<Option<u32>> = current.iter().map(|c| c.prior.map(|p| p.0)).collect();
    let mut missing: Vec<(u32, ClassId, [f64; 2])> = removed_prior;
    if prior.is_some() {
        for c in &current {
            if let Some((id, from)) = c.prior
                && distance(from, c.position) > params.moved_threshold_m
            {
                changes.push(Change::Moved { id, class: c.class, from, to: c.position });
            }
        }
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (m, (_, class, from)) in missing.iter().enumerate() {
            for (i, c) in current.iter().enumerate() {
                let d = distance(*from, c.position);
                if c.prior.is_none() && c.class == *class && d <= params.moved_max_m {
                    pairs.push((d, m, i));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut matched = vec![false; missing.len()];
        for (d, m, i) in pairs {
            if matched[m] || ids[i].is_some() {
                continue;
            }
            matched[m] = true;
            let (id, _, from) = missing[m];
            ids[i] = Some(id);
            // Removed and born again where it was: the prior's landmark, unchanged.
            current[i].prior = Some((id, from));
            if d > params.moved_threshold_m {
                changes.push(Change::Moved { id, class: current[i].class, from, to: current[i].position });
            }
        }
        retain_where(&mut missing, |k| !matched[k]);
        for &(id, class, position) in &missing {
            changes.push(Change::Missing { id, class, position });
        }
    }
    // New ids after the prior's, in order of position.
    let mut next = match prior.and_then(|p| p.landmarks().iter().map(|l| l.id).max()) {
        None => 0,
        Some(m) => m.checked_add(1).ok_or(MappingError::Param {
            name: "prior map ids",
            value: m as f64,
            expected: "ids below 4294967295, so that new landmarks get ids",
        })?,
    };
    let mut order: Vec<usize> = (0..current.len()).collect();
    order.sort_by(|&a, &b| {
        current[a].position[0]
            .total_cmp(&current[b].position[0])
            .then(current[a].position[1].total_cmp(&current[b].position[1]))
    });
    for &i in &order {
        if ids[i].is_none() {
            ids[i] = Some(next);
            if prior.is_some() {
                changes.push(Change::Added { id: next, class: current[i].class, position: current[i].position });
            }
            next = next.saturating_add(1);
        }
    }
    // The final E-step with the kept landmarks, in id order.
    order.sort_by_key(|&i| ids[i]);
    let current: Vec<Current> = order.iter().map(|&i| current[i].clone()).collect();
    let ids: Vec<u32> = order.iter().map(|&i| ids[i].expect("every landmark has an id")).collect();
    let landmarks: Vec<Landmark> = current
        .iter()
        .zip(&ids)
        .map(|(c, &id)| {
            let yaw_rad = c
                .prior
                .and_then(|(pid, _)| prior.and_then(|p| p.landmarks().iter().find(|l| l.id == pid)).map(|l| l.yaw_rad))
                .unwrap_or(0.0);
            Landmark { id, class: c.class, position: c.position, yaw_rad, ..Default::default() }
        })
        .collect();
    let e = problem.e_step(&landmarks)?;
    let (obs, views) = observations(&e, current.len(), &problem.prepared);
    let in_view = view_frames(&views);
    let unobserved_prior = current
        .iter()
        .enumerate()
        .filter(|(i, c)| {
            c.prior.is_some() && problem.expected_detections(&landmarks[*i], &in_view[*i]) < params.missing_min_expected
        })
        .count();
    let mut associations = Vec::with_capacity(problem.frames.len());
    let mut first_frame: Vec<Option<usize>> = vec![None; current.len()];
    let (mut matched, mut clutter, mut skipped, mut total) = (0.0, 0.0, 0, 0.0);
    for (f, fe) in e.iter().enumerate() {
        let m = problem.prepared[f].len();
        let Some(fe) = fe else {
            skipped += 1;
            associations.push(vec![None; m]);
            continue;
        };
        total += fe.log_likelihood;
        clutter += fe.clutter.iter().sum::<f64>();
        matched += fe.assoc.iter().sum::<f64>();
        // The most likely source of each detection (clutter on ties).
        let best: Vec<Option<usize>> = (0..m)
            .map(|j| {
                (0..fe.objects.len())
                    .fold((None, fe.clutter[j]), |b, i| {
                        if fe.assoc[i * m + j] > b.1 { (Some(fe.objects[i]), fe.assoc[i * m + j]) } else { b }
                    })
                    .0
            })
            .collect();
        for &o in best.iter().flatten() {
            first_frame[o].get_or_insert(f);
        }
        associations.push(best);
    }
    if landmarks.is_empty() {
        return Err(MappingError::NoLandmarks {
            detections: problem.frames.iter().map(|f| f.detections.len()).sum(),
            frames: problem.frames.len(),
            rate: problem.model.clutter_rate(),
            dropped,
        });
    }
    let change_evidence = evidence(problem, &landmarks, &ids, &changes, &obs)?;
    Ok(MappingResult {
        landmarks: landmarks
            .into_iter()
            .enumerate()
            .map(|(i, landmark)| MappedLandmark {
                landmark,
                covariance_m2: current[i].covariance,
                detections: obs[i].iter().map(|o| o.weight).sum(),
                frames_in_view: in_view[i].len(),
                first_frame: first_frame[i],
                prior: current[i].prior.is_some(),
            })
            .collect(),
        rounds,
        converged,
        changes,
        change_evidence,
        unobserved_prior,
        dropped,
        frames: problem.frames.len(),
        frames_skipped: skipped,
        detections: problem.frames.iter().map(|f| f.detections.len()).sum(),
        expected_matched: matched,
        expected_clutter: clutter,
        log_likelihood: total,
        penalty_nats: penalty,
        associations,
    })
}

/// What each change rests on ([`ChangeEvidence`]), against the kept
/// `landmarks` (ids `ids`) after the final E-step (`obs`: their explained
/// detections): eq. (8)'s log-likelihood over the frames that see the place
/// (either place, for a move) with the map as built against the map as the
/// prior had it there.
fn evidence(
    problem: &Problem,
    landmarks: &[Landmark],
    ids: &[u32],
    changes: &[Change],
    obs: &[Vec<super::em::Obs>],
) -> Result<Vec<ChangeEvidence>, MappingError> {
    let mut scratch = Scratch::default();
    let seeing = |places: &[[f64; 2]]| -> Vec<usize> {
        (0..problem.frames.len())
            .filter(|&f| places.iter().any(|&p| problem.model.observe(&problem.frames[f].pose, p).is_some()))
            .collect()
    };
    let all: Vec<u32> = (0..landmarks.len() as u32).collect();
    let index = |id: u32| ids.iter().position(|&i| i == id);
    let explained = |i: usize| obs[i].iter().map(|o| o.weight).sum::<f64>();
    changes
        .iter()
        .map(|c| {
            let ev = match *c {
                Change::Added { id, position, .. } => {
                    let i = index(id).expect("an added landmark is kept");
                    let frames = seeing(&[position]);
                    let others: Vec<u32> = all.iter().copied().filter(|&k| k as usize != i).collect();
                    let with = problem.log_likelihood_of(landmarks, &all, &frames, &mut scratch)?;
                    let without = problem.log_likelihood_of(landmarks, &others, &frames, &mut scratch)?;
                    ChangeEvidence { nats: with - without, detections: explained(i), frames }
                }
                Change::Moved { id, from, to, .. } => {
                    let i = index(id).expect("a moved landmark is kept");
                    let frames = seeing(&[from, to]);
                    let mut back = landmarks.to_vec();
                    back[i].position = from;
                    let with = problem.log_likelihood_of(landmarks, &all, &frames, &mut scratch)?;
                    let before = problem.log_likelihood_of(&back, &all, &frames, &mut scratch)?;
                    ChangeEvidence { nats: with - before, detections: explained(i), frames }
                }
                Change::Missing { id, class, position } => {
                    let frames = seeing(&[position]);
                    let mut before = landmarks.to_vec();
                    before.push(Landmark { id, class, position, ..Default::default() });
                    let with_it: Vec<u32> = (0..before.len() as u32).collect();
                    let without = problem.log_likelihood_of(landmarks, &all, &frames, &mut scratch)?;
                    let with = problem.log_likelihood_of(&before, &with_it, &frames, &mut scratch)?;
                    let expected = problem.expected_detections(before.last().expect("pushed"), &frames);
                    ChangeEvidence { nats: without - with, detections: expected, frames }
                }
            };
            Ok(ev)
        })
        .collect()
}
