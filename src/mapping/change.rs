//! Change detection against a prior map ("Change detection" in the module
//! doc of `mapping`): a prior landmark EM carried away goes back unless the
//! frames' log-likelihood (eq. (8)) prefers its new place by the penalty and
//! it explains enough there (`keep_prior_unless_moved`); at the end
//! (`finish`), born landmarks explaining too little are left out, and the
//! kept landmarks are paired with the prior's by place (`match_prior`: the
//! fewest changes, then the least squared displacement): a pair farther
//! apart than the threshold is *moved*, a prior landmark left unpaired
//! *missing* where the frames expected to see it (else kept as it was), a
//! kept one *added* with an id after the prior's (one EM carried from a
//! prior place must then pay for itself as a birth would); a last E-step
//! gives the result and each change's evidence.

use super::em::{Problem, observations, view_frames};
use super::{
    Change, ChangeEvidence, Current, MappedLandmark, MappingError, MappingParams, MappingResult, Round, as_landmarks,
    distance, major_sd, retain_where,
};
use crate::likelihood::Scratch;
use crate::map::{Landmark, SemanticMap};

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
        let frames = problem.frames_viewing(&[from, current[i].position]);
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
    let mut pays: Vec<bool> = current
        .iter()
        .zip(&explained)
        .map(|(c, &d)| d >= params.min_detections && major_sd(c.covariance) <= params.max_position_sd_m)
        .collect();
    let keep: Vec<bool> = current.iter().zip(&pays).map(|(c, &p)| c.prior.is_some() || p).collect();
    let mut dropped = keep.iter().filter(|k| !**k).count();
    retain_where(&mut current, |k| keep[k]);
    retain_where(&mut pays, |k| keep[k]);
    // Changes against the prior: which kept landmark is which prior one.
    let mut changes = Vec::new();
    let mut ids: Vec<Option<u32>> = vec![None; current.len()];
    if let Some(prior) = prior {
        let mut paired: Vec<Option<usize>> = vec![None; current.len()];
        for (p, i) in match_prior(prior.landmarks(), &current, params.moved_threshold_m, params.moved_max_m) {
            paired[i] = Some(p);
        }
        // One EM carried from a prior place that no prior landmark is now
        // is a birth under another name: it must pay for itself as one.
        let keep: Vec<bool> = (0..current.len()).map(|i| paired[i].is_some() || pays[i]).collect();
        dropped += keep.iter().filter(|k| !**k).count();
        retain_where(&mut current, |k| keep[k]);
        retain_where(&mut paired, |k| keep[k]);
        ids = vec![None; current.len()];
        let mut matched = vec![false; prior.landmarks().len()];
        for (i, p) in paired.iter().enumerate() {
            let Some(p) = *p else {
                current[i].prior = None;
                continue;
            };
            let l = &prior.landmarks()[p];
            matched[p] = true;
            ids[i] = Some(l.id);
            current[i].prior = Some((l.id, l.position));
            if distance(l.position, current[i].position) > params.moved_threshold_m {
                changes.push(Change::Moved { id: l.id, class: l.class, from: l.position, to: current[i].position });
            }
        }
        let unpaired: Vec<usize> = (0..matched.len()).filter(|&p| !matched[p]).collect();
        for p in unpaired {
            let l = &prior.landmarks()[p];
            if problem.expected_detections(l, &problem.frames_viewing(&[l.position])) >= params.missing_min_expected {
                changes.push(Change::Missing { id: l.id, class: l.class, position: l.position });
            } else {
                // Too rarely in view to judge (EM carried its landmark away): kept as it was.
                current.push(Current {
                    class: l.class,
                    position: l.position,
                    prior: Some((l.id, l.position)),
                    covariance: [[0.0; 2]; 2],
                    born_at: None,
                });
                ids.push(Some(l.id));
            }
        }
        changes.sort_by_key(|c| match c {
            Change::Moved { id, .. } => (0, *id),
            Change::Missing { id, .. } => (1, *id),
            Change::Added { id, .. } => (2, *id),
        });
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

/// Which kept landmark (index into `current`) is which prior one (index
/// into `prior`), in order of the prior's: the assignment (Kuhn-Munkres)
/// with the fewest changes, and among those the least total squared
/// displacement. A pair is of one class and within `max_m`; it is a
/// change (moved) beyond `moved_m`; a prior landmark left unpaired is one
/// (missing), and so is a kept one (added). The likelihood knows where the
/// kept landmarks are, not which of them EM carried where from which prior
/// place: ids follow from places, with the fewest changes the map needs, as
/// objects mostly stay put. So a prior landmark EM drew onto a moved
/// neighbour's new place gives it back its id, and a newly born one where a
/// prior one was is that one, unchanged. Landmarks that cannot pair across
/// groups are solved group by group (the groups of landmarks linked by
/// possible pairs), so a large map costs little more than its groups.
fn match_prior(prior: &[Landmark], current: &[Current], moved_m: f64, max_m: f64) -> Vec<(usize, usize)> {
    use pathfinding::prelude::{Matrix, kuhn_munkres_min, separate_components};
    let np = prior.len();
    // NaN-safe: a pair only where the distance is known to be within `max_m`.
    let can_pair = |p: usize, c: usize| {
        prior[p].class == current[c].class && distance(prior[p].position, current[c].position) <= max_m
    };
    // Nodes: prior landmark `p` is `p`, kept landmark `c` is `np + c`.
    let groups: Vec<Vec<usize>> = (0..np)
        .map(|p| std::iter::once(p).chain((0..current.len()).filter(|&c| can_pair(p, c)).map(|c| np + c)).collect())
        .collect();
    let (component_of, group_component) = separate_components(&groups);
    // Each group's prior and kept landmarks, in order.
    let mut members: std::collections::BTreeMap<usize, (Vec<usize>, Vec<usize>)> = Default::default();
    for (p, &g) in group_component.iter().enumerate() {
        members.entry(g).or_default().0.push(p);
    }
    for c in 0..current.len() {
        if let Some(g) = component_of.get(&(np + c)) {
            members.entry(*g).or_default().1.push(c);
        }
    }
    // Integer costs (Kuhn-Munkres needs an exact order): a change costs
    // more than any sum of squared displacements (at most 10^6 a pair, in
    // units of `max_m` squared, and fewer than 10^6 pairs).
    const CHANGE: i64 = 1_000_000_000_000;
    const NO: i64 = 4 * CHANGE;
    let scale = if max_m > 0.0 { 1e6 / (max_m * max_m) } else { 0.0 };
    let mut pairs = Vec::new();
    for (ps, cs) in members.values().filter(|m| !m.1.is_empty()) {
        let n = ps.len() + cs.len();
        let costs = Matrix::from_fn(n, n, |(r, k)| match (ps.get(r), cs.get(k)) {
            (Some(&p), Some(&c)) if can_pair(p, c) => {
                let d = distance(prior[p].position, current[c].position);
                (d * d * scale).round() as i64 + if d > moved_m { CHANGE } else { 0 }
            }
            (Some(_), Some(_)) => NO,
            (None, None) => 0,
            _ => CHANGE,
        });
        let (_, assignment) = kuhn_munkres_min(&costs);
        for (r, &k) in assignment.iter().enumerate() {
            if let (Some(&p), Some(&c)) = (ps.get(r), cs.get(k))
                && costs[(r, k)] < NO
            {
                pairs.push((p, c));
            }
        }
    }
    pairs.sort_unstable();
    pairs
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
    let all: Vec<u32> = (0..landmarks.len() as u32).collect();
    let index = |id: u32| ids.iter().position(|&i| i == id);
    let explained = |i: usize| obs[i].iter().map(|o| o.weight).sum::<f64>();
    changes
        .iter()
        .map(|c| {
            let ev = match *c {
                Change::Added { id, position, .. } => {
                    let i = index(id).expect("an added landmark is kept");
                    let frames = problem.frames_viewing(&[position]);
                    let others: Vec<u32> = all.iter().copied().filter(|&k| k as usize != i).collect();
                    let with = problem.log_likelihood_of(landmarks, &all, &frames, &mut scratch)?;
                    let without = problem.log_likelihood_of(landmarks, &others, &frames, &mut scratch)?;
                    ChangeEvidence { nats: with - without, detections: explained(i), frames }
                }
                Change::Moved { id, from, to, .. } => {
                    let i = index(id).expect("a moved landmark is kept");
                    let frames = problem.frames_viewing(&[from, to]);
                    let mut back = landmarks.to_vec();
                    back[i].position = from;
                    let with = problem.log_likelihood_of(landmarks, &all, &frames, &mut scratch)?;
                    let before = problem.log_likelihood_of(&back, &all, &frames, &mut scratch)?;
                    ChangeEvidence { nats: with - before, detections: explained(i), frames }
                }
                Change::Missing { id, class, position } => {
                    let frames = problem.frames_viewing(&[position]);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ClassId;

    fn prior(id: u32, class: usize, position: [f64; 2]) -> Landmark {
        Landmark { id, class: ClassId(class), position, ..Default::default() }
    }

    fn kept(class: usize, position: [f64; 2], from: Option<&Landmark>) -> Current {
        Current {
            class: ClassId(class),
            position,
            prior: from.map(|l| (l.id, l.position)),
            covariance: [[0.0; 2]; 2],
            born_at: from.is_none().then_some(position),
        }
    }

    #[test]
    fn kept_landmarks_take_the_ids_of_the_fewest_changes() {
        // Object 10 moved 1.1 m; EM drew landmark 9 onto its new place and
        // let 10 go, and a birth took 9's place (as in a study's seed).
        let p =
            [prior(9, 0, [25.0, 6.5]), prior(10, 0, [27.5, 3.5]), prior(11, 1, [40.0, 5.0]), prior(12, 0, [50.0, 5.0])];
        let current = [
            kept(0, [27.02, 4.5], Some(&p[0])),
            kept(0, [25.13, 6.3], None),
            // Where 11 was, but of another class: not 11.
            kept(0, [40.1, 5.0], None),
            // 12 is gone; a birth 3.2 m away is not it.
            kept(0, [53.2, 5.0], None),
        ];
        let mut pairs = match_prior(&p, &current, 0.5, 3.0);
        pairs.sort();
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
        // Prior objects at 0 and 1 m, kept landmarks at 1 and 2 m: one
        // change (the first moved 2 m, the second in place) rather than two
        // (each moved 1 m), though the displacements add up to the same.
        let p = [prior(1, 0, [0.0, 0.0]), prior(2, 0, [1.0, 0.0])];
        let current = [kept(0, [1.0, 0.0], Some(&p[0])), kept(0, [2.0, 0.0], Some(&p[1]))];
        assert_eq!(match_prior(&p, &current, 0.5, 3.0), vec![(0, 1), (1, 0)]);
        // With as many changes either way (none: `moved_m` is 5 m), the
        // least squared displacement: kept at 3 and 2 m take 2 + 2 m (8 m^2),
        // not 3 + 1 m (10 m^2), which the plain distance could not tell apart.
        let current = [kept(0, [3.0, 0.0], None), kept(0, [2.0, 0.0], None)];
        assert_eq!(match_prior(&p, &current, 5.0, 5.0), vec![(0, 1), (1, 0)]);
        // NaN pairs with nothing.
        assert!(match_prior(&p, &[kept(0, [f64::NAN, 0.0], None)], 0.5, 3.0).is_empty());
        assert!(match_prior(&p, &[], 0.5, 3.0).is_empty());
        assert!(match_prior(&[], &current, 0.5, 3.0).is_empty());
    }
}
