//! The replay loop on simulated inputs: one record per frame, ground truth,
//! odometry, particles, starts, bad input.

use super::*;
use crate::filter::FilterParams;
use crate::replay::input::Role;
use crate::sim::{SensorEvent, scenarios::simulated};

/// A scenario's run as the inputs a recording yields (detections by class name).
fn inputs(
    name: &str,
    seed: u64,
    frames: usize,
) -> (SensorModel, SemanticMap, DiffDriveParams, Vec<Input>, Vec<(i64, Pose2)>) {
    let (sc, model, run) = simulated(name, seed, Some(frames)).unwrap();
    let classes = model.classes().to_vec();
    let inputs = run
        .events
        .iter()
        .map(|e| match e {
            SensorEvent::Imu { t_ns, yaw_rate_rad_s } => Input::Imu { t_ns: *t_ns, yaw_rate_rad_s: *yaw_rate_rad_s },
            SensorEvent::Encoders { t_ns, left_rad, right_rad } => {
                Input::Encoders { t_ns: *t_ns, left_rad: *left_rad, right_rad: *right_rad }
            }
            SensorEvent::GroundTruth { t_ns, pose } => Input::GroundTruth { t_ns: *t_ns, pose: *pose },
            SensorEvent::Detections { t_ns, detections } => Input::Detections {
                t_ns: *t_ns,
                detections: detections
                    .iter()
                    .map(|d| NamedDetection {
                        class: classes[d.class.0].clone(),
                        score: d.score,
                        bearing_rad: d.bearing_rad,
                        range_m: None,
                        bbox: None,
                    })
                    .collect(),
            },
        })
        .collect();
    (model, sc.map, sc.sim.robot, inputs, run.truth_at_frames)
}

fn replay(
    params: ReplayParams,
    name: &str,
    frames: usize,
) -> (Vec<FrameRecord>, ReplayCounts, DivergenceDetector, Vec<(i64, Pose2)>) {
    let (model, map, robot, inputs, truth) = inputs(name, 1, frames);
    let mut r = Replay::new(params, model, map, robot);
    let mut out = Vec::new();
    for i in inputs {
        r.push(i, &mut out).unwrap();
    }
    let (counts, detector, _) = r.finish(&mut out).unwrap();
    (out, counts, detector, truth)
}

#[test]
fn one_record_per_camera_frame_in_order_with_interpolated_ground_truth() {
    let params = ReplayParams { filter: FilterParams::plain(300), ..ReplayParams::default() };
    let (records, counts, _, truth) = replay(params, "hallway", 20);
    assert_eq!(records.len(), 20);
    assert_eq!(counts.inputs[&Role::Detections], 20);
    assert_eq!(counts.frames_without_ground_truth, 0);
    for (k, (r, (t, pose))) in records.iter().zip(&truth).enumerate() {
        assert_eq!(r.frame, k as u64 + 1);
        assert_eq!(r.t_ns, *t);
        // The simulated AMCL pose carries a few centimetres of noise around the true pose.
        let gt = r.ground_truth.expect("10 Hz ground truth is within 0.5 s of every frame");
        assert!((gt.x - pose.x).hypot(gt.y - pose.y) < 0.2, "frame {k}: {gt:?} vs {pose:?}");
        let (e, _) = r.error.unwrap();
        assert!((e - pose_error(&r.report.estimate.pose, &gt).0).abs() < 1e-12);
        assert_eq!(r.particles.len(), 300);
        let w: f64 = r.particles.iter().map(|p| p.1).sum();
        assert!((w - 1.0).abs() < 1e-9, "weights of all particles sum to one: {w}");
        assert_eq!(r.marginals.clutter.len(), r.detections.len());
    }
    // The weights are those before resampling: not uniform on a frame that resampled.
    let resampled = records.iter().find(|r| r.report.resampled).expect("a global start resamples");
    let (lo, hi) = resampled.particles.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    assert!(hi > 2.0 * lo, "frame {}: weights {lo}..{hi}", resampled.frame);
}

#[test]
fn dead_reckoning_starts_at_the_first_ground_truth_and_follows_the_truth_early_on() {
    let (records, ..) =
        replay(ReplayParams { filter: FilterParams::plain(100), ..ReplayParams::default() }, "hallway", 15);
    assert_eq!(records[0].odometry, records[0].ground_truth.unwrap());
    for r in &records {
        let gt = r.ground_truth.unwrap();
        // Odometry drifts slowly (wheel slip, gyro noise) in the simulator.
        assert!(
            (r.odometry.x - gt.x).hypot(r.odometry.y - gt.y) < 1.0,
            "frame {}: {:?} vs {:?}",
            r.frame,
            r.odometry,
            gt
        );
    }
}

#[test]
fn the_recorded_particles_are_the_most_probable_ones() {
    let poses: Vec<Pose2> = (0..10).map(|k| Pose2::new(k as f64, 0.0, 0.0)).collect();
    let lw: Vec<f64> =
        [1.0, 5.0, 3.0, 5.0, 0.0, 9.0, 2.0, 8.0, 7.0, 4.0].iter().map(|w: &f64| (w / 44.0).ln()).collect();
    let w: Vec<f64> = lw.iter().map(|l| l.exp()).collect();
    let kept: Vec<(f64, f64)> = most_probable(&poses, &lw, &w, 4).iter().map(|(p, w)| (p.x, *w)).collect();
    // Weights 9, 8, 7 and the first of the two 5s (ties go to the lower index), in particle order.
    assert_eq!(kept, [1.0, 5.0, 7.0, 8.0].map(|k| (k, w[k as usize])));
    assert_eq!(most_probable(&poses, &lw, &w, 20).len(), 10);
}

#[test]
fn local_start_takes_the_ground_truth_or_fails_naming_the_flag() {
    let (model, map, robot, inputs, _) = inputs("hallway", 1, 3);
    let params =
        ReplayParams { filter: FilterParams::plain(200), start: Start::Local(None), ..ReplayParams::default() };
    let mut out = Vec::new();
    let mut r = Replay::new(params.clone(), model.clone(), map.clone(), robot);
    for i in inputs.iter().cloned() {
        r.push(i, &mut out).unwrap();
    }
    let first = &out[0];
    assert!(first.error.unwrap().0 < 1.5, "local start within the paper's 1 m spread: {:?}", first.error);
    // Ground truth that starts late: the frames before it wait, uncounted in the output.
    let late_start = inputs[inputs.len() / 2].t_ns();
    let mut r = Replay::new(params.clone(), model.clone(), map.clone(), robot);
    let mut late = Vec::new();
    for i in inputs.iter().filter(|i| !matches!(i, Input::GroundTruth { t_ns, .. } if *t_ns < late_start)).cloned() {
        r.push(i, &mut late).unwrap();
    }
    let (counts, ..) = r.finish(&mut late).unwrap();
    assert!(counts.frames_before_start >= 1, "{counts:?}");
    assert_eq!(late.len() as u64 + counts.frames_before_start, 3);
    assert!(late[0].error.unwrap().0 < 1.5);
    // Without any ground truth there is nothing to start from.
    let mut r = Replay::new(params, model, map, robot);
    for i in inputs.into_iter().filter(|i| !matches!(i, Input::GroundTruth { .. })) {
        r.push(i, &mut out).unwrap();
    }
    let err = r.finish(&mut out).unwrap_err();
    assert!(matches!(err, ReplayError::NoStartPose { frames: 3, .. }), "{err}");
    assert!(err.to_string().contains("--initial-pose"));
}

#[test]
fn unknown_classes_are_counted_and_reported_once_and_bad_scores_name_the_time() {
    let (model, map, robot, _, _) = inputs("hallway", 1, 1);
    let mut r =
        Replay::new(ReplayParams { filter: FilterParams::plain(50), ..ReplayParams::default() }, model, map, robot);
    let mut out = Vec::new();
    let det =
        |class: &str, score| NamedDetection { class: class.into(), score, bearing_rad: 0.1, range_m: None, bbox: None };
    r.push(Input::Detections { t_ns: 1, detections: vec![det("person", 0.5), det("door", 0.5)] }, &mut out).unwrap();
    r.push(Input::Detections { t_ns: 2, detections: vec![det("person", 0.5)] }, &mut out).unwrap();
    assert_eq!(r.counts().unknown_class_detections["person"], 2);
    let events = r.take_events();
    assert_eq!(events.iter().filter(|e| matches!(e.kind, EventKind::UnknownClass { .. })).count(), 1);
    let err = r.push(Input::Detections { t_ns: 3, detections: vec![det("door", 2.0)] }, &mut out).unwrap_err();
    assert!(err.to_string().contains("t = 3 ns"), "{err}");
    let (counts, ..) = r.finish(&mut out).unwrap();
    assert_eq!(out.len(), 2);
    assert!(out.iter().all(|f| f.ground_truth.is_none() && f.error.is_none()));
    assert_eq!(counts.frames_without_ground_truth, 2, "frames with no ground truth are counted");
}
