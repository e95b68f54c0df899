//! Merges and removals by BIC ("Merge and removal" in the module doc of
//! `mapping`; Schwarz's criterion): a landmark must pay for itself,
//! `(d / 2) ln n` nats of the frames' log-likelihood (eq. (8)) for its
//! `d = 2` coordinates and `n` detections. Prior landmarks pay no penalty:
//! one goes only when it is missing ("Change detection", module `change`).

use rayon::prelude::*;

use super::em::{Problem, observations, view_frames};
use super::{Current, MappingError, MappingParams, as_landmarks, distance, retain_where};
use crate::likelihood::Scratch;
use crate::model::ClassId;

/// The frames that have any of `which` in view (sorted).
fn frames_seeing(in_view: &[Vec<usize>], which: &[usize]) -> Vec<usize> {
    let mut frames: Vec<usize> = which.iter().flat_map(|&i| in_view[i].iter().copied()).collect();
    frames.sort_unstable();
    frames.dedup();
    frames
}

/// Merges pairs of a class closer than the merge radius into one (at their
/// weighted mean; the prior one survives, else the one explaining more) when
/// the pair explains less than one landmark's penalty more than the merged
/// one; returns the merges made.
pub(super) fn merge(
    problem: &Problem,
    current: &mut Vec<Current>,
    params: &MappingParams,
    penalty: f64,
    rejected: &mut Vec<(ClassId, [f64; 2])>,
) -> Result<usize, MappingError> {
    if current.len() < 2 || params.merge_radius_m <= 0.0 {
        return Ok(0);
    }
    let landmarks = as_landmarks(current);
    let e = problem.e_step(&landmarks)?;
    let (obs, views) = observations(&e, current.len(), &problem.prepared);
    let in_view = view_frames(&views);
    let weight = |i: usize| obs[i].iter().map(|o| o.weight).sum::<f64>();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for a in 0..current.len() {
        for b in a + 1..current.len() {
            let d = distance(current[a].position, current[b].position);
            // Two prior landmarks are two objects by the prior; removal judges each.
            if current[a].class == current[b].class
                && d < params.merge_radius_m
                && !(current[a].prior.is_some() && current[b].prior.is_some())
            {
                pairs.push((d, a, b));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let all: Vec<u32> = (0..current.len() as u32).collect();
    let mut gone = vec![false; current.len()];
    let mut touched = vec![false; current.len()];
    let mut scratch = Scratch::default();
    let mut merges = 0;
    for (_, a, b) in pairs {
        if touched[a] || touched[b] {
            continue;
        }
        let frames = frames_seeing(&in_view, &[a, b]);
        let now = problem.log_likelihood_of(&landmarks, &all, &frames, &mut scratch)?;
        let (wa, wb) = (weight(a).max(1e-9), weight(b).max(1e-9));
        let (pa, pb) = (current[a].position, current[b].position);
        let joined = [(wa * pa[0] + wb * pb[0]) / (wa + wb), (wa * pa[1] + wb * pb[1]) / (wa + wb)];
        // The survivor: the prior one, else the one explaining more.
        let (keep, drop) =
            if current[b].prior.is_some() || (current[a].prior.is_none() && wb > wa) { (b, a) } else { (a, b) };
        let mut trial = landmarks.clone();
        trial[keep].position = joined;
        let without: Vec<u32> = all.iter().copied().filter(|&i| i as usize != drop).collect();
        let merged = problem.log_likelihood_of(&trial, &without, &frames, &mut scratch)?;
        if merged + penalty >= now {
            if let Some(at) = current[drop].born_at {
                rejected.push((current[drop].class, at));
            }
            current[keep].position = joined;
            gone[drop] = true;
            touched[a] = true;
            touched[b] = true;
            merges += 1;
        }
    }
    retain_where(current, |k| !gone[k]);
    Ok(merges)
}

/// Removes landmarks that do not pay for themselves (born ones: less than
/// the penalty; prior ones: missing by module `mapping`'s rule), a few
/// independent ones at a time, worst first; returns the removals.
pub(super) fn remove(
    problem: &Problem,
    current: &mut Vec<Current>,
    params: &MappingParams,
    penalty: f64,
    rejected: &mut Vec<(ClassId, [f64; 2])>,
) -> Result<usize, MappingError> {
    let mut removals = 0;
    loop {
        if current.is_empty() {
            return Ok(removals);
        }
        let landmarks = as_landmarks(current);
        let e = problem.e_step(&landmarks)?;
        let in_view = view_frames(&observations(&e, current.len(), &problem.prepared).1);
        let all: Vec<u32> = (0..current.len() as u32).collect();
        // (gain of keeping it, index) of each landmark that may go.
        let verdicts: Vec<Option<(f64, usize)>> = (0..current.len())
            .into_par_iter()
            .map_init(Scratch::default, |scratch, i| -> Result<Option<(f64, usize)>, MappingError> {
                let frames = &in_view[i];
                if current[i].prior.is_some() {
                    let expected = problem.expected_detections(&landmarks[i], frames);
                    if expected < params.missing_min_expected {
                        return Ok(None);
                    }
                }
                let with = problem.log_likelihood_of(&landmarks, &all, frames, scratch)?;
                let others: Vec<u32> = all.iter().copied().filter(|&k| k as usize != i).collect();
                let without = problem.log_likelihood_of(&landmarks, &others, frames, scratch)?;
                let gain = with - without;
                let threshold = if current[i].prior.is_some() { -params.change_nats } else { penalty };
                Ok((gain < threshold).then_some((gain, i)))
            })
            .collect::<Result<_, _>>()?;
        let mut worst: Vec<(f64, usize)> = verdicts.into_iter().flatten().collect();
        if worst.is_empty() {
            return Ok(removals);
        }
        worst.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Remove landmarks that share no frame with one removed in this pass.
        let mut chosen: Vec<usize> = Vec::new();
        for (_, i) in worst {
            let shares = chosen.iter().any(|&c| in_view[c].iter().any(|f| in_view[i].binary_search(f).is_ok()));
            if !shares {
                chosen.push(i);
            }
        }
        for &i in &chosen {
            if let Some(at) = current[i].born_at {
                rejected.push((current[i].class, at));
            }
        }
        removals += chosen.len();
        retain_where(current, |k| !chosen.contains(&k));
    }
}
