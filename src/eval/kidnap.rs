//! The kidnapping study's teleport and its clairvoyant detector (beyond the
//! paper): how soon the frames after a kidnapping can tell it at all.
//!
//! The robot is carried to [`kidnap_pose`], the half-turn of its pose about
//! the centre of the map's bounds: a rigid motion `K` with `K(K(x)) = x`, so
//! a filter that keeps tracking its old belief with the odometry believes
//! the robot is at `K(x_t)` while it is at `x_t`.
//!
//! The detector knows both poses, which no filter does. Before the
//! kidnapping it believes the truth `b_t = x_t`, after it `b_t = K(x_t)`;
//! each frame it weighs its belief against the one alternative `K(b_t)` by
//! the exact log-likelihood ratio of eq. (8),
//!
//! `l_t = ln p(Z_t | K(b_t)) - ln p(Z_t | b_t)`,
//!
//! and raises an alarm when Page's CUSUM `S_t = max(0, S_(t-1) + l_t)`
//! reaches `h` (then starts again from 0). Between two simple hypotheses
//! this is the optimal change detector (Lorden 1971; Moustakides 1986): no
//! detector has a smaller worst-case delay at the same mean run to a false
//! alarm, which is at least `e^h` frames. So where it needs many frames
//! after a kidnapping, those frames carry almost nothing that tells the two
//! poses apart, and any detector that raised its alarm sooner would raise
//! false ones on frames like them before the kidnapping.

use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::{LikelihoodConfig, LikelihoodError, Scratch, set_log_likelihood};
use crate::map::SemanticMap;
use crate::model::{PreparedDetections, SensorModel};

/// The clairvoyant detector's threshold `h` (nats): its mean run to a false
/// alarm is at least `e^4`, 55 frames. In the kidnapping study that gives it
/// more false alarms before the kidnapping than the filter reports.
pub const CLAIRVOYANT_THRESHOLD_NATS: f64 = 4.0;

/// Where a kidnapped robot is carried: the mirror image of its true pose
/// through the centre of the map's bounds, turned round (far from where the
/// filter believes it is, inside the bounds; for open maps like fig4: it
/// is not checked against free-space polygons).
pub fn kidnap_pose(map: &SemanticMap, truth: Pose2) -> Pose2 {
    let ([x0, y0], [x1, y1]) = map.robot_bounds().unwrap_or(([0.0, 0.0], [0.0, 0.0]));
    Pose2::new(x0 + x1 - truth.x, y0 + y1 - truth.y, wrap_angle(truth.theta + std::f64::consts::PI))
}

/// The frames (1-based) at which the clairvoyant detector raises an alarm
/// (module doc), with threshold `h` nats, for a robot at `truths[t]`
/// observing `frames[t]` and carried by [`kidnap_pose`] just before frame
/// `kidnap_frame`. Alarms before `kidnap_frame` are false alarms.
pub fn clairvoyant_alarms(
    model: &SensorModel,
    map: &SemanticMap,
    truths: &[Pose2],
    frames: &[PreparedDetections],
    kidnap_frame: usize,
    h: f64,
    config: &LikelihoodConfig,
) -> Result<Vec<u64>, LikelihoodError> {
    debug_assert_eq!(truths.len(), frames.len(), "one true pose per frame");
    let mut scratch = Scratch::default();
    let (mut sum, mut alarms) = (0.0f64, Vec::new());
    for (t, (x, z)) in truths.iter().zip(frames).enumerate() {
        let frame = t + 1;
        let believed = if frame < kidnap_frame { *x } else { kidnap_pose(map, *x) };
        let mut ll = |p: &Pose2| set_log_likelihood(model, p, map.landmarks(), z, config, &mut scratch).map(|s| s.log_likelihood);
        sum = (sum + ll(&kidnap_pose(map, believed))? - ll(&believed)?).max(0.0);
        if sum >= h {
            alarms.push(frame as u64);
            sum = 0.0;
        }
    }
    Ok(alarms)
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
        let door = Landmark { id: 0, class: ClassId(0), position: [16.0, 5.0], yaw_rad: 0.0 };
        let map = SemanticMap::new(vec!["door".into(), "chair".into()], vec![door]).unwrap().with_bounds([0.0, 0.0], [20.0, 10.0]).unwrap();
        (SensorModel::new(SensorModelParams::default()).unwrap(), map)
    }

    fn draws(model: &SensorModel, map: &SemanticMap, truths: &[Pose2], seed: u64) -> Vec<PreparedDetections> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        truths.iter().map(|x| model.prepare(&sample_detections(model, map.landmarks(), x, &mut rng).unwrap()).unwrap()).collect()
    }

    #[test]
    fn the_kidnap_pose_is_a_half_turn_about_the_centre() {
        let (_, map) = world();
        let x = Pose2::new(12.0, 3.0, 0.5);
        let k = kidnap_pose(&map, x);
        assert!((k.x - 8.0).abs() < 1e-12 && (k.y - 7.0).abs() < 1e-12 && (k.theta - (0.5 - std::f64::consts::PI)).abs() < 1e-12, "{k:?}");
        let back = kidnap_pose(&map, k);
        assert!((back.x - x.x).abs() < 1e-12 && (back.y - x.y).abs() < 1e-12 && (back.theta - x.theta).abs() < 1e-12);
    }

    #[test]
    fn nothing_in_view_at_either_pose_tells_nothing() {
        // Both poses face a wall of the area away from the door: every frame
        // is as likely at one as at the other, so no alarm ever, kidnapping or not.
        let (model, map) = world();
        let truths = vec![Pose2::new(12.0, 5.0, std::f64::consts::PI / 2.0); 40];
        let frames = draws(&model, &map, &truths, 1);
        assert!(frames.iter().any(|z| !z.is_empty()), "clutter is drawn");
        assert_eq!(clairvoyant_alarms(&model, &map, &truths, &frames, 20, 0.5, &LikelihoodConfig::default()).unwrap(), Vec::<u64>::new());
    }

    #[test]
    fn the_alarm_is_the_cusum_of_the_exact_ratio() {
        // The robot faces the door from 2 m for 30 frames, then is carried to
        // its kidnap image (6, 5) facing west, where nothing is in view, while
        // the belief stays facing the door: its misses count against the belief.
        let (model, map) = world();
        let east = Pose2::new(14.0, 5.0, 0.0);
        let truths: Vec<Pose2> = (0..60).map(|t| if t < 30 { east } else { kidnap_pose(&map, east) }).collect();
        let frames = draws(&model, &map, &truths, 3);
        let config = LikelihoodConfig::default();
        let h = 4.0;
        let alarms = clairvoyant_alarms(&model, &map, &truths, &frames, 31, h, &config).unwrap();
        // Brute force: the belief faces the door throughout (the truth,
        // then the stale track), the alternative is the kidnap image.
        let mut s = Scratch::default();
        let mut ll = |p: &Pose2, z: &PreparedDetections| set_log_likelihood(&model, p, map.landmarks(), z, &config, &mut s).unwrap().log_likelihood;
        let (mut sum, mut expected) = (0.0f64, Vec::new());
        for (t, z) in frames.iter().enumerate() {
            sum = (sum + ll(&truths[30], z) - ll(&east, z)).max(0.0);
            if sum >= h {
                expected.push(t as u64 + 1);
                sum = 0.0;
            }
        }
        assert_eq!(alarms, expected);
        // No false alarm while the door confirms the truth; after the
        // kidnapping, a few misses reach the threshold.
        assert!(!alarms.is_empty() && (31..=36).contains(&alarms[0]), "{alarms:?}");
    }

    #[test]
    fn false_alarms_are_rare_when_the_belief_is_right() {
        // Lorden's bound: a mean run of at least e^h frames to a false
        // alarm. Detections drawn at a truth that sees the door from 2-6 m,
        // whose kidnap image (facing west, 6-10 m from the door) sees nothing.
        let (model, map) = world();
        let truths: Vec<Pose2> = (0..2000).map(|t| Pose2::new(10.0 + 4.0 * ((t % 7) as f64 / 6.0), 4.0 + (t % 3) as f64, 0.0)).collect();
        let frames = draws(&model, &map, &truths, 11);
        let h = 2.0;
        let alarms = clairvoyant_alarms(&model, &map, &truths, &frames, usize::MAX, h, &LikelihoodConfig::default()).unwrap();
        assert!((alarms.len() as f64) < 2000.0 / h.exp(), "{} false alarms in 2000 frames", alarms.len());
        // The wrong sign (the belief weighed against itself the other way
        // round) would alarm often: the test can fail.
        let flipped: Vec<Pose2> = truths.iter().map(|x| kidnap_pose(&map, *x)).collect();
        let wrong = clairvoyant_alarms(&model, &map, &flipped, &frames, usize::MAX, h, &LikelihoodConfig::default()).unwrap();
        assert!(wrong.len() as f64 > 2000.0 / h.exp(), "{} alarms with the wrong belief", wrong.len());
    }
}
