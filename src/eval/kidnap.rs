//! The kidnapping study's teleport and a clairvoyant reference detector
//! (beyond the paper): how much the frames after a kidnapping tell it.
//!
//! The robot is carried to [`kidnap_pose`], the half-turn of its pose about
//! the centre of the map's bounds: a rigid motion `K` with `K(K(x)) = x`, so
//! a filter that keeps tracking its old belief with the odometry believes
//! the robot is at `K(x_t)` while it is at `x_t`.
//!
//! The reference knows both poses, which no filter does. Before the
//! kidnapping it believes the truth, `b_t = x_t`, from it on the stale track,
//! `b_t = K(x_t)` ([`believed_pose`]); each frame it weighs its belief
//! against the one alternative `K(b_t)` by the log-likelihood ratio of eq.
//! (8), computed exactly,
//!
//! `l_t = ln p(Z_t | K(b_t)) - ln p(Z_t | b_t)`,
//!
//! and raises an alarm when Page's CUSUM `S_t = max(0, S_(t-1) + l_t)`
//! reaches `h` (then starts again from 0). For independent, identically
//! distributed frames this is the detector with the smallest worst-case
//! mean delay at a given mean run to a false alarm (Lorden 1971,
//! asymptotically; Moustakides 1986, exactly). It is a reference, not a
//! bound: one run of another detector may alarm sooner by chance, and here
//! the frames are independent but each has its own pair of poses, so
//! another detector (weighing frames differently, say) may be sooner even
//! on average.
//! What holds whatever the frames: the mean run to a false alarm is at
//! least `e^h` frames (the CUSUM alarms no sooner than the Shiryaev-Roberts
//! procedure at `e^h`, whose statistic minus `t` is a martingale while the
//! belief is right), as far as the detections follow the model's densities
//! (the simulator also truncates the bearing noise at the field of view's
//! edge, which eq. (3) does not).

use crate::geometry::Pose2;
use crate::likelihood::{LikelihoodConfig, LikelihoodError, LikelihoodMethod, Scratch, set_log_likelihood};
use crate::map::SemanticMap;
use crate::model::{PreparedDetections, SensorModel};

/// The reference detector's threshold `h` in the kidnapping study (nats):
/// a mean run of at least `e^4`, 55 frames, to a false alarm. The study
/// also shows the delays and false alarms at [`THRESHOLDS_NATS`].
pub const CLAIRVOYANT_THRESHOLD_NATS: f64 = 4.0;

/// Thresholds of the study's trade-off table (nats).
pub const THRESHOLDS_NATS: [f64; 7] = [1.0, 2.0, 2.5, 3.0, 4.0, 6.0, 8.0];

pub use crate::sim::scenarios::kidnap_pose;

/// Where a robot kidnapped just before `kidnap_frame` is believed to be at
/// `frame` (1-based) by a tracker that missed it: the truth before, the
/// stale track `K(truth)` from the kidnapping on.
pub fn believed_pose(map: &SemanticMap, truth: Pose2, frame: usize, kidnap_frame: usize) -> Pose2 {
    if frame < kidnap_frame { truth } else { kidnap_pose(map, truth) }
}

/// Per frame, `l_t` of the module doc: the log-likelihood ratio (nats) of
/// the other pose against the believed one, for a robot at `truths[t]`
/// observing `frames[t]` and carried by [`kidnap_pose`] just before frame
/// `kidnap_frame`. Eq. (8) exactly (`LikelihoodMethod::Exact`).
pub fn log_ratios(
    model: &SensorModel,
    map: &SemanticMap,
    truths: &[Pose2],
    frames: &[PreparedDetections],
    kidnap_frame: usize,
) -> Result<Vec<f64>, LikelihoodError> {
    debug_assert_eq!(truths.len(), frames.len(), "one true pose per frame");
    let config = LikelihoodConfig::with_method(LikelihoodMethod::Exact);
    let mut scratch = Scratch::default();
    truths
        .iter()
        .zip(frames)
        .enumerate()
        .map(|(t, (x, z))| {
            let believed = believed_pose(map, *x, t + 1, kidnap_frame);
            let mut ll = |p: &Pose2| {
                set_log_likelihood(model, p, map.landmarks(), z, &config, &mut scratch).map(|s| s.log_likelihood)
            };
            Ok(ll(&kidnap_pose(map, believed))? - ll(&believed)?)
        })
        .collect()
}

/// The largest value Page's CUSUM of `ratios` takes over `frames` frames
/// from frame `from` (1-based), started afresh there: a fresh CUSUM with
/// threshold `h` alarms within them exactly when this is at least `h`.
pub fn peak_cusum(ratios: &[f64], from: usize, frames: usize) -> f64 {
    let mut sum = 0.0f64;
    ratios.iter().skip(from.saturating_sub(1)).take(frames).fold(0.0, |peak, l| {
        sum = (sum + l).max(0.0);
        peak.max(sum)
    })
}

/// The frames (1-based) at which Page's CUSUM of `ratios` reaches `h`,
/// starting again from 0 after each.
pub fn cusum_alarms(ratios: &[f64], h: f64) -> Vec<u64> {
    let (mut sum, mut alarms) = (0.0f64, Vec::new());
    for (t, l) in ratios.iter().enumerate() {
        sum = (sum + l).max(0.0);
        if sum >= h {
            alarms.push(t as u64 + 1);
            sum = 0.0;
        }
    }
    alarms
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Landmark;
    use crate::model::{ClassId, SensorModelParams, sample_detections};
    use rand::SeedableRng;

    /// A 20 m x 10 m area with a door at (16, 5): a robot at (12, 5) facing
    /// east sees it 4 m ahead; its kidnap image (8, 5) facing west sees nothing.
    fn world() -> (SensorModel, SemanticMap) {
        let door = Landmark { id: 0, class: ClassId(0), position: [16.0, 5.0], yaw_rad: 0.0, ..Default::default() };
        let map = SemanticMap::new(vec!["door".into(), "chair".into()], vec![door])
            .unwrap()
            .with_bounds([0.0, 0.0], [20.0, 10.0])
            .unwrap();
        (SensorModel::new(SensorModelParams::default()).unwrap(), map)
    }

    fn draws(model: &SensorModel, map: &SemanticMap, truths: &[Pose2], seed: u64) -> Vec<PreparedDetections> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        truths
            .iter()
            .map(|x| model.prepare(&sample_detections(model, map.landmarks(), x, &mut rng).unwrap()).unwrap())
            .collect()
    }

    #[test]
    fn the_kidnap_pose_is_a_half_turn_about_the_centre() {
        let (_, map) = world();
        let x = Pose2::new(12.0, 3.0, 0.5);
        let k = kidnap_pose(&map, x);
        assert!(
            (k.x - 8.0).abs() < 1e-12
                && (k.y - 7.0).abs() < 1e-12
                && (k.theta - (0.5 - std::f64::consts::PI)).abs() < 1e-12,
            "{k:?}"
        );
        let back = kidnap_pose(&map, k);
        assert!((back.x - x.x).abs() < 1e-12 && (back.y - x.y).abs() < 1e-12 && (back.theta - x.theta).abs() < 1e-12);
    }

    #[test]
    fn the_belief_switches_to_the_stale_track_at_the_kidnapping() {
        let (_, map) = world();
        let x = Pose2::new(12.0, 3.0, 0.5);
        assert_eq!(believed_pose(&map, x, 9, 10), x);
        assert_eq!(believed_pose(&map, x, 10, 10), kidnap_pose(&map, x));
    }

    #[test]
    fn the_cusum_restarts_after_each_alarm() {
        assert_eq!(cusum_alarms(&[1.0, 1.0, -5.0, 3.0, 0.5, 4.0], 2.0), vec![2, 4, 6]);
        assert_eq!(cusum_alarms(&[1.5, -2.0, 1.5], 2.0), Vec::<u64>::new());
    }

    #[test]
    fn the_peak_is_where_a_fresh_cusum_would_alarm() {
        let ratios = [9.0, -3.0, 1.0, 2.5, -0.5, 1.0, 7.0];
        // From frame 2: 0, 1, 3.5, 3, 4 over five frames (frame 7 is the sixth).
        assert_eq!(peak_cusum(&ratios, 2, 5), 4.0);
        assert_eq!(peak_cusum(&ratios, 2, 6), 11.0);
        for h in [3.0, 4.0, 4.5] {
            let fresh = cusum_alarms(&ratios[1..6], h);
            assert_eq!(!fresh.is_empty(), peak_cusum(&ratios, 2, 5) >= h, "h {h}");
        }
        assert_eq!(peak_cusum(&ratios, 8, 5), 0.0);
    }

    #[test]
    fn the_ratios_weigh_the_kidnap_image_against_the_belief() {
        // The robot faces the door from 2 m for 30 frames, then is carried to
        // its kidnap image (6, 5) facing west, where nothing is in view, while
        // the belief stays facing the door: its misses count against the belief.
        let (model, map) = world();
        let east = Pose2::new(14.0, 5.0, 0.0);
        let truths: Vec<Pose2> = (0..60).map(|t| if t < 30 { east } else { kidnap_pose(&map, east) }).collect();
        let frames = draws(&model, &map, &truths, 3);
        let ratios = log_ratios(&model, &map, &truths, &frames, 31).unwrap();
        // Brute force: the belief faces the door throughout (the truth, then
        // the stale track), the alternative is the kidnap image. A switch one
        // frame early or late flips the sign of that frame's ratio.
        let config = LikelihoodConfig::with_method(LikelihoodMethod::Exact);
        let mut s = Scratch::default();
        let mut ll = |p: &Pose2, z: &PreparedDetections| {
            set_log_likelihood(&model, p, map.landmarks(), z, &config, &mut s).unwrap().log_likelihood
        };
        let expected: Vec<f64> = frames.iter().map(|z| ll(&truths[30], z) - ll(&east, z)).collect();
        assert_eq!(ratios, expected);
        assert!(ratios.iter().all(|l| *l != 0.0), "the door is in view of the belief every frame");
        // No false alarm while the door confirms the truth; after the
        // kidnapping, a few misses reach the threshold.
        let alarms = cusum_alarms(&ratios, 4.0);
        assert!(!alarms.is_empty() && (31..=36).contains(&alarms[0]), "{alarms:?}");
    }

    #[test]
    fn false_alarms_are_rare_when_the_belief_is_right() {
        // The mean run to a false alarm is at least e^h frames. Detections
        // drawn at a truth that sees the door from 2-6 m, whose kidnap image
        // (facing west, 6-10 m from the door) sees nothing; never kidnapped.
        let (model, map) = world();
        let truths: Vec<Pose2> =
            (0..2000).map(|t| Pose2::new(10.0 + 4.0 * ((t % 7) as f64 / 6.0), 4.0 + (t % 3) as f64, 0.0)).collect();
        let frames = draws(&model, &map, &truths, 11);
        let h = 2.0;
        let alarms = cusum_alarms(&log_ratios(&model, &map, &truths, &frames, usize::MAX).unwrap(), h);
        assert!((alarms.len() as f64) < 2000.0 / h.exp(), "{} false alarms in 2000 frames", alarms.len());
        // Believing the kidnap image instead (a wrong belief) alarms often:
        // the count can exceed the bound.
        let flipped: Vec<Pose2> = truths.iter().map(|x| kidnap_pose(&map, *x)).collect();
        let wrong = cusum_alarms(&log_ratios(&model, &map, &flipped, &frames, usize::MAX).unwrap(), h);
        assert!(wrong.len() as f64 > 2000.0 / h.exp(), "{} alarms with the wrong belief", wrong.len());
    }
}
