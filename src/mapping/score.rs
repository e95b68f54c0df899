//! Scoring a built map against the true one (the mapping study and
//! `semloc map --true-map`): built and true landmarks are paired one to one,
//! nearest pairs first, within a match radius; class is not used to pair,
//! so a wrong class counts as a class error, not as a miss.

use serde::Serialize;

use crate::map::Landmark;

/// Built landmarks farther than this from every true one are spurious (m).
pub const MATCH_RADIUS_M: f64 = 1.0;

/// How a built map compares with the truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MapScore {
    /// True landmarks that count (e.g. detected at least 5 times).
    pub eligible: usize,
    /// Of those, paired with a built landmark.
    pub recalled: usize,
    /// Position errors (m) of the recalled ones.
    pub position_errors_m: Vec<f64>,
    /// Recalled ones whose built class is the true one.
    pub class_correct: usize,
    pub built: usize,
    /// Built landmarks paired with no true landmark (eligible or not).
    pub spurious: usize,
}

impl MapScore {
    /// Adds another map's counts to these.
    pub fn add(&mut self, other: &MapScore) {
        self.eligible += other.eligible;
        self.recalled += other.recalled;
        self.position_errors_m.extend_from_slice(&other.position_errors_m);
        self.class_correct += other.class_correct;
        self.built += other.built;
        self.spurious += other.spurious;
    }
}

/// Pairs `built` with `truth` (nearest first, one to one, within `radius`)
/// and counts; `eligible(l)` says which true landmarks recall is over.
pub fn score_map(
    built: &[Landmark],
    truth: &[Landmark],
    eligible: impl Fn(&Landmark) -> bool,
    radius: f64,
) -> MapScore {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (b, lb) in built.iter().enumerate() {
        for (t, lt) in truth.iter().enumerate() {
            let d = (lb.position[0] - lt.position[0]).hypot(lb.position[1] - lt.position[1]);
            if d <= radius {
                pairs.push((d, b, t));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut built_paired, mut truth_paired) = (vec![false; built.len()], vec![None; truth.len()]);
    for (d, b, t) in pairs {
        if !built_paired[b] && truth_paired[t].is_none() {
            built_paired[b] = true;
            truth_paired[t] = Some((b, d));
        }
    }
    let mut score =
        MapScore { built: built.len(), spurious: built_paired.iter().filter(|p| !**p).count(), ..MapScore::default() };
    for (t, lt) in truth.iter().enumerate() {
        if !eligible(lt) {
            continue;
        }
        score.eligible += 1;
        if let Some((b, d)) = truth_paired[t] {
            score.recalled += 1;
            score.position_errors_m.push(d);
            score.class_correct += usize::from(built[b].class == lt.class);
        }
    }
    score
}

/// Frames in which each map object (by id) was detected, from a
/// simulation's sources (`sim::SimRun::sources_at_frames`).
pub fn detection_counts(sources: &[Vec<Option<u32>>]) -> std::collections::HashMap<u32, usize> {
    let mut counts = std::collections::HashMap::new();
    for frame in sources {
        let mut ids: Vec<u32> = frame.iter().flatten().copied().collect();
        ids.sort_unstable();
        ids.dedup();
        for id in ids {
            *counts.entry(id).or_default() += 1;
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ClassId;

    fn lm(id: u32, class: usize, x: f64, y: f64) -> Landmark {
        Landmark { id, class: ClassId(class), position: [x, y], yaw_rad: 0.0, ..Default::default() }
    }

    #[test]
    fn pairs_nearest_first_one_to_one() {
        let truth = [lm(0, 0, 0.0, 0.0), lm(1, 1, 2.0, 0.0), lm(2, 0, 10.0, 0.0), lm(3, 0, 20.0, 0.0)];
        // Two built near truth 0 (one is spurious), one near 1 with the wrong class, one far from all.
        let built = [lm(0, 0, 0.1, 0.0), lm(1, 0, 0.5, 0.0), lm(2, 0, 2.2, 0.0), lm(3, 0, 15.0, 0.0)];
        let s = score_map(&built, &truth, |l| l.id != 3, MATCH_RADIUS_M);
        assert_eq!((s.eligible, s.recalled, s.class_correct, s.built, s.spurious), (3, 2, 1, 4, 2));
        assert!((s.position_errors_m[0] - 0.1).abs() < 1e-12 && (s.position_errors_m[1] - 0.2).abs() < 1e-12);
        let counts = detection_counts(&[vec![Some(4), Some(4), None], vec![Some(4), Some(1)]]);
        assert_eq!((counts[&4], counts[&1], counts.len()), (2, 1, 2));
    }
}
