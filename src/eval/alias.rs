//! The exact alias posterior, an oracle for the global study (beyond the
//! paper). On a map that repeats itself (fig9: one tile 2 x 2), a filter can
//! tell the true pose from its copies only by what differs between them: the
//! objects near the map's edges, a few symmetry-breaking ones, and the
//! mapped area a copy of the path leaves.
//!
//! Restrict the hypotheses to the true path `x_1..t` and its copies
//! `x_1..t + a` for the scenario's alias translations `a`. Every copy has the
//! same odometry likelihood (it is translation-invariant) and the same
//! uniform start prior over the mapped area, so the posterior of copy `a` is
//! proportional to `prod_t p(Z_t | x_t + a)` (eq. (8) at the shifted poses)
//! while the copy stays inside the mapped area, and zero once it has left.
//! The copy this posterior favours (its MAP) is about where an exact filter's
//! heaviest cluster would sit: it ranks exact paths, not the mass of the
//! smeared modes a filter holds, which differ a little near the map's
//! edges. The frames where the truth is favoured outright show when a
//! filter that follows its posterior can settle on the right copy. It is
//! not a strict bound: where the copies tie (counted as the copy here) or
//! the truth trails narrowly, a filter may still land on the truth by chance.
//! This holds for a filter with the mapped-area prior (semloc's default):
//! without it, a copy that leaves the area is not ruled out.

use crate::geometry::Pose2;
use crate::likelihood::{LikelihoodConfig, LikelihoodError, Scratch, set_log_likelihood};
use crate::map::SemanticMap;
use crate::model::{PreparedDetections, SensorModel};

/// Log-likelihood margin (nats) by which the truth must lead every copy to
/// count as favoured: copies of one tile give the same likelihood up to
/// rounding (about 1e-13 nats), which is a tie, not evidence.
pub const TIE_NATS: f64 = 1e-9;

/// Per frame, `None` where the alias posterior favours the true path over
/// every copy still inside the mapped area (by more than [`TIE_NATS`]), else
/// the translation of the copy it favours most (ties between copies go to the
/// first in `aliases`). `truths[t]` is the true pose at frame `t` and
/// `frames[t]` its detections (one per frame: the shorter of the two sets the length).
pub fn favoured_copies(
    model: &SensorModel,
    map: &SemanticMap,
    truths: &[Pose2],
    frames: &[PreparedDetections],
    aliases: &[[f64; 2]],
    config: &LikelihoodConfig,
) -> Result<Vec<Option<[f64; 2]>>, LikelihoodError> {
    let mut scratch = Scratch::default();
    let mut ll = |pose: &Pose2, z: &PreparedDetections| {
        set_log_likelihood(model, pose, map.landmarks(), z, config, &mut scratch).map(|s| s.log_likelihood)
    };
    // Cumulative log-likelihood of each copy; None once it has left the area.
    let mut copies: Vec<Option<f64>> = vec![Some(0.0); aliases.len()];
    let mut truth = 0.0;
    debug_assert_eq!(truths.len(), frames.len(), "one true pose per frame");
    let mut out = Vec::with_capacity(truths.len());
    for (x, z) in truths.iter().zip(frames) {
        truth += ll(x, z)?;
        let mut best: Option<([f64; 2], f64)> = None;
        for (a, cum) in aliases.iter().zip(copies.iter_mut()) {
            let shifted = Pose2::new(x.x + a[0], x.y + a[1], x.theta);
            let Some(c) = cum.as_mut().filter(|_| map.in_mapped_area([shifted.x, shifted.y])) else {
                *cum = None;
                continue;
            };
            *c += ll(&shifted, z)?;
            if best.is_none_or(|(_, b)| *c > b) {
                best = Some((*a, *c));
            }
        }
        out.push(best.filter(|(_, b)| *b >= truth - TIE_NATS).map(|(a, _)| a));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Landmark;
    use crate::model::{ClassId, Detection, SensorModelParams};

    /// Two copies of one object 10 m apart in a 20 m x 10 m area, and a
    /// second class seen only from the left copy's side.
    fn world(breaker: bool) -> (SensorModel, SemanticMap) {
        let mut landmarks = vec![
            Landmark { id: 0, class: ClassId(0), position: [4.0, 5.0], yaw_rad: 0.0, ..Default::default() },
            Landmark { id: 1, class: ClassId(0), position: [14.0, 5.0], yaw_rad: 0.0, ..Default::default() },
        ];
        if breaker {
            landmarks.push(Landmark {
                id: 2,
                class: ClassId(1),
                position: [3.0, 7.0],
                yaw_rad: 0.0,
                ..Default::default()
            });
        }
        let map = SemanticMap::new(vec!["door".into(), "chair".into()], landmarks)
            .unwrap()
            .with_bounds([0.0, 0.0], [20.0, 10.0])
            .unwrap();
        (SensorModel::new(SensorModelParams::default()).unwrap(), map)
    }

    fn frame(model: &SensorModel, d: &[(usize, f64)]) -> PreparedDetections {
        model
            .prepare(
                &d.iter()
                    .map(|&(c, b)| Detection { class: ClassId(c), score: 0.9, bearing_rad: b })
                    .collect::<Vec<_>>(),
            )
            .unwrap()
    }

    #[test]
    fn a_copy_leads_or_ties_until_something_tells_them_apart() {
        let (model, map) = world(true);
        let truth = Pose2::new(1.0, 5.0, 0.0);
        // The door straight ahead (both copies see it; the truth also misses
        // the chair it should see, so the copy leads), then the chair at
        // (3, 7) from (1, 5): bearing 45 deg, which only the true copy explains.
        let frames = [
            frame(&model, &[(0, 0.0)]),
            frame(&model, &[(0, 0.0)]),
            frame(&model, &[(0, 0.0), (1, std::f64::consts::FRAC_PI_4)]),
        ];
        let favoured =
            favoured_copies(&model, &map, &[truth; 3], &frames, &[[10.0, 0.0]], &LikelihoodConfig::default()).unwrap();
        assert_eq!(favoured, vec![Some([10.0, 0.0]), Some([10.0, 0.0]), None]);
        // Without the chair in the map the copies stay tied (the truth is never favoured).
        let (model, map) = world(false);
        let favoured =
            favoured_copies(&model, &map, &[truth; 3], &frames, &[[10.0, 0.0]], &LikelihoodConfig::default()).unwrap();
        assert_eq!(favoured, vec![Some([10.0, 0.0]); 3]);
    }

    #[test]
    fn a_copy_that_leaves_the_mapped_area_is_out_for_good() {
        let (model, map) = world(false);
        // Facing west, the truth at x = 9.5 sees the door at 4 and its copy
        // at 19.5 the door at 14, both 5.5 m ahead: a tie. Then the copy is
        // at 20.5 (outside), then back at 19.5: a copy let back in would lead
        // (it skipped the middle frame's term) and be favoured again.
        let west = std::f64::consts::PI;
        let frames = vec![frame(&model, &[(0, 0.0)]); 3];
        let truths = [Pose2::new(9.5, 5.0, west), Pose2::new(10.5, 5.0, west), Pose2::new(9.5, 5.0, west)];
        let favoured =
            favoured_copies(&model, &map, &truths, &frames, &[[10.0, 0.0]], &LikelihoodConfig::default()).unwrap();
        assert_eq!(favoured, [Some([10.0, 0.0]), None, None]);
    }

    #[test]
    fn the_favoured_copy_is_the_largest_cumulative_likelihood() {
        // Brute force: the same sums written out at each frame, on detections
        // drawn from the model along a path past the chair.
        use rand::SeedableRng;
        let (model, map) = world(true);
        let n = 12;
        let truths: Vec<Pose2> =
            (0..n).map(|k| Pose2::new(0.5 + 0.8 * k as f64, 5.0 + 0.05 * k as f64, 0.1 - 0.02 * k as f64)).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let frames: Vec<PreparedDetections> = truths
            .iter()
            .map(|x| {
                model.prepare(&crate::model::sample_detections(&model, map.landmarks(), x, &mut rng).unwrap()).unwrap()
            })
            .collect();
        // (12, 0) leaves the area at frame 10 (x = 8.5 + 12), (-1, 0) at once, (0.5, 0) stays.
        let aliases = [[12.0, 0.0], [-1.0, 0.0], [0.5, 0.0]];
        let config = LikelihoodConfig::default();
        let favoured = favoured_copies(&model, &map, &truths, &frames, &aliases, &config).unwrap();
        let mut scratch = Scratch::default();
        let ll = |p: Pose2, z: &PreparedDetections, s: &mut Scratch| {
            set_log_likelihood(&model, &p, map.landmarks(), z, &config, s).unwrap().log_likelihood
        };
        for t in 0..n {
            let cum = |a: [f64; 2], s: &mut Scratch| -> Option<f64> {
                let shifted: Vec<Pose2> =
                    truths[..=t].iter().map(|x| Pose2::new(x.x + a[0], x.y + a[1], x.theta)).collect();
                shifted
                    .iter()
                    .all(|p| map.in_mapped_area([p.x, p.y]))
                    .then(|| shifted.iter().zip(&frames).map(|(p, z)| ll(*p, z, s)).sum())
            };
            let truth = cum([0.0, 0.0], &mut scratch).unwrap();
            let best = aliases.iter().filter_map(|&a| cum(a, &mut scratch).map(|c| (a, c))).fold(
                None,
                |b: Option<([f64; 2], f64)>, (a, c)| if b.is_none_or(|(_, bc)| c > bc) { Some((a, c)) } else { b },
            );
            let expected = best.filter(|(_, c)| *c >= truth - TIE_NATS).map(|(a, _)| a);
            assert_eq!(favoured[t], expected, "frame {t}");
        }
        // Both outcomes occur, and the copy that left is not chosen after it left.
        assert!(favoured.contains(&None) && favoured.iter().any(|f| f.is_some()), "{favoured:?}");
        assert!(
            favoured[10..].iter().all(|f| *f != Some([12.0, 0.0])) && !favoured.contains(&Some([-1.0, 0.0])),
            "{favoured:?}"
        );
    }
}
