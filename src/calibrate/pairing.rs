//! The training data of the calibration (Sec. III-A: detections recorded
//! at known poses): each detection frame of a recording paired with the
//! ground-truth pose interpolated to its time, as the replay does, with
//! what was left out. No I/O here: the caller decodes the recording.

use crate::model::SensorModel;

use super::CalibrationFrame;

/// A recording's detection frames paired with its ground truth: the
/// frames EM learns from, and what was left out.
#[derive(Clone, Debug, Default)]
pub struct PairedFrames {
    /// Detection frames with a ground-truth pose within the tolerance (interpolated to the frame time).
    pub frames: Vec<CalibrationFrame>,
    /// Detection frames with none.
    pub without_ground_truth: usize,
    /// Detections of classes the model does not have, by class (left out).
    pub unknown_class_detections: std::collections::BTreeMap<String, u64>,
    /// Camera stamps no detection message came for (with the camera's clock): frames that saw nothing.
    pub empty_camera_frames: usize,
}

/// Where the ground truth of a recording comes from, as the replay takes it
/// (`io::setup::GroundTruthSource`).
#[derive(Clone, Copy, Debug)]
pub enum TruthFrom<'a> {
    /// The pose inputs (`Input::GroundTruth`: a pose topic, or an `Odometry` named as one).
    Poses,
    /// `map -> base` of the transform tree (the pose inputs left out), with
    /// the static transforms of the recording's start (`Probe::static_transforms`).
    Tf { map: &'a str, base: &'a str, statics: &'a [crate::replay::input::Input] },
}

/// Pairs each detection frame of `inputs` (in stamp order) with the ground
/// truth interpolated to its time from the samples either side within
/// `tolerance_ns` (`replay::GroundTruthTrack`, as the replay does), taken
/// from `truth`; the first error of `inputs` stops the pairing. With the
/// camera's clock (`FrameClock::Camera`, as the replay numbers frames), a
/// camera stamp no detection message came for (within
/// `replay::CLOCK_MATCH_NS`) is a frame that saw nothing: the evidence of
/// its misses.
pub fn pair_with_ground_truth<E>(
    inputs: impl IntoIterator<Item = Result<crate::replay::input::Input, E>>,
    model: &SensorModel,
    tolerance_ns: i64,
    (truth, clock): (TruthFrom<'_>, crate::replay::FrameClock),
) -> Result<PairedFrames, E> {
    use crate::replay::input::{Input, Role};
    use crate::replay::tf::TfTree;
    use crate::replay::{CLOCK_MATCH_NS, FrameClock, GroundTruthTrack, Resolved, known_detections};
    let mut track = GroundTruthTrack::new(tolerance_ns);
    let mut tree = TfTree::new(tolerance_ns);
    if let TruthFrom::Tf { statics, .. } = truth {
        tree.insert_static(statics);
    }
    let mut sets = Vec::new();
    let mut camera_stamps = Vec::new();
    let mut out = PairedFrames::default();
    for input in inputs {
        let input = input?;
        let stamp_role = match &input {
            Input::CameraInfo { t_ns, .. } => Some((*t_ns, Role::CameraInfo)),
            Input::CameraImage { t_ns, .. } => Some((*t_ns, Role::Image)),
            _ => None,
        };
        if let (Some((t_ns, role)), FrameClock::Camera(clock_role)) = (stamp_role, clock)
            && role == clock_role
        {
            camera_stamps.push(t_ns);
        }
        match (input, truth) {
            (Input::GroundTruth { t_ns, pose }, TruthFrom::Poses) if pose.is_finite() => track.push(t_ns, pose),
            (Input::Transform { t_ns, parent, child, transform, is_static }, TruthFrom::Tf { map, base, .. }) => {
                tree.insert(&parent, &child, t_ns, transform, is_static);
                // Inputs come in stamp order: older samples are never looked up again.
                tree.forget_before(t_ns);
                // A sample at each transform on the chain, as the replay takes it.
                if tree.is_ancestor_or_self(&child, base)
                    && let Some(pose) = tree.planar_pose(map, base, t_ns)
                {
                    track.push(t_ns, pose);
                }
            }
            (Input::Detections { t_ns, detections }, _) => {
                sets.push((t_ns, known_detections(model, &detections, &mut out.unknown_class_detections).0))
            }
            _ => {}
        }
    }
    // Camera stamps with no detection message: empty frames (each stamp once).
    camera_stamps.sort_unstable();
    camera_stamps.dedup_by(|a, b| a.abs_diff(*b) <= CLOCK_MATCH_NS as u64);
    let mut detected: Vec<i64> = sets.iter().map(|(t, _)| *t).collect();
    detected.sort_unstable();
    for t_ns in camera_stamps {
        let k = detected.partition_point(|&d| d < t_ns - CLOCK_MATCH_NS);
        if detected.get(k).is_none_or(|&d| d > t_ns + CLOCK_MATCH_NS) {
            sets.push((t_ns, Vec::new()));
            out.empty_camera_frames += 1;
        }
    }
    sets.sort_by_key(|(t, _)| *t);
    for (t_ns, detections) in sets {
        match track.resolve_final(t_ns) {
            Resolved::Pose(pose) => out.frames.push(CalibrationFrame { t_ns, pose, detections }),
            Resolved::Missing => out.without_ground_truth += 1,
        }
    }
    Ok(out)
}
