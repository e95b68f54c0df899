//! The fit against simulations with known parameters (the simulator draws
//! from eq. (2)-(4) itself), and the degenerate inputs.

use super::*;
use crate::model::{ClassId, Normal};
use crate::replay::FrameClock;
use crate::sim::{SensorEvent, scenarios, simulate};

/// A detector unlike the paper's (the fit starts from the paper's values):
/// lower peak detection, longer reach, sharper bearings, a confusion matrix
/// that is not symmetric.
fn truth(clutter: f64) -> SensorModelParams {
    let mut p = SensorModelParams::default();
    p.detection.p_d0 = 0.8;
    p.detection.sigma_d_m = 6.0;
    p.observation.sigma_bearing_rad = 3f64.to_radians();
    p.observation.confusion = ConfusionMatrix(nalgebra::DMatrix::from_row_slice(2, 2, &[0.9, 0.2, 0.1, 0.8]));
    p.clutter.rate = clutter;
    p
}

/// `frames` camera frames of the fig4 world of `seed` driven around many
/// times, detections drawn from `truth`, at the exact poses.
fn simulated(truth: &SensorModelParams, seed: u64, frames: usize) -> (SemanticMap, Vec<CalibrationFrame>) {
    relabelled(truth, seed, frames, |_, l| l.class)
}

/// As [`simulated`], with each landmark `k` of the world given the class
/// `class_of(k, landmark)` of `truth`'s class list.
fn relabelled(
    truth: &SensorModelParams,
    seed: u64,
    frames: usize,
    class_of: impl Fn(usize, &crate::map::Landmark) -> ClassId,
) -> (SemanticMap, Vec<CalibrationFrame>) {
    let sc = scenarios::scenario("fig4", seed).unwrap();
    let landmarks = sc
        .map
        .landmarks()
        .iter()
        .enumerate()
        .map(|(k, l)| crate::map::Landmark { class: class_of(k, l), ..*l })
        .collect();
    let map = SemanticMap::new(truth.classes.clone(), landmarks).unwrap();
    let model = SensorModel::new(truth.clone()).unwrap();
    let run = simulate(&model, &map, sc.start, &sc.waypoints, 40, frames, &sc.sim, seed).unwrap();
    (map, frames_of(&run))
}

/// Each camera frame of a run at its exact pose.
fn frames_of(run: &crate::sim::SimRun) -> Vec<CalibrationFrame> {
    let sets = run.events.iter().filter_map(|e| match e {
        SensorEvent::Detections { detections, .. } => Some(detections.clone()),
        _ => None,
    });
    run.truth_at_frames
        .iter()
        .zip(sets)
        .map(|(&(t_ns, pose), detections)| CalibrationFrame { t_ns, pose, detections })
        .collect()
}

fn value(c: &Calibration, name: &str) -> f64 {
    c.report.estimates.iter().find(|e| e.name == name).unwrap_or_else(|| panic!("no estimate {name}")).value
}

/// L1 distance over S between the learned density of a pair and the truncated normal that drew it.
fn score_l1(c: &Calibration, detected: usize, truth: usize, n: Normal) -> f64 {
    let range = c.params.observation.score_range;
    let ScoreModel::Tabulated(t) = &c.params.observation.score else { panic!("tabulated score expected") };
    let cdf = |s: f64| 0.5 * libm::erfc(-(s - n.mean) / (n.sd * std::f64::consts::SQRT_2));
    let mass = cdf(range[1]) - cdf(range[0]);
    let steps = 400;
    let h = (range[1] - range[0]) / steps as f64;
    (0..steps)
        .map(|k| {
            let s = range[0] + (k as f64 + 0.5) * h;
            let p = (-0.5 * ((s - n.mean) / n.sd).powi(2)).exp() / (n.sd * (2.0 * std::f64::consts::PI).sqrt() * mass);
            (t.value_at(range, s, ClassId(detected), ClassId(truth)) - p).abs() * h
        })
        .sum()
}

#[test]
fn em_recovers_known_parameters_at_clutter_2_and_4() {
    for (seed, clutter) in [(1, 2.0), (2, 2.0), (3, 4.0), (4, 4.0)] {
        let truth = truth(clutter);
        let (map, frames) = simulated(&truth, seed, 4000);
        let c = calibrate(
            &SensorModelParams::default(),
            &map,
            &frames,
            &CalibrationParams { bootstrap: 50, ..CalibrationParams::default() },
        )
        .unwrap();
        let r = &c.report;
        let at = format!(
            "seed {seed}, clutter {clutter}: {:?}",
            r.estimates.iter().map(|e| (&e.name, e.value)).collect::<Vec<_>>()
        );
        eprintln!("{at}: {} iterations", r.iterations);
        assert!(r.converged, "{at}: {} iterations", r.iterations);
        assert!((value(&c, "p_d0") - 0.8).abs() < 0.05, "{at}");
        assert!((value(&c, "sigma_d") / 6.0 - 1.0).abs() < 0.15, "{at}");
        assert!((value(&c, "sigma_bearing") / 3.0 - 1.0).abs() < 0.15, "{at}");
        assert!((value(&c, "clutter_rate") / clutter - 1.0).abs() < 0.2, "{at}");
        for (name, v) in [
            ("confusion[door | door]", 0.9),
            ("confusion[chair | door]", 0.1),
            ("confusion[door | chair]", 0.2),
            ("confusion[chair | chair]", 0.8),
        ] {
            assert!((value(&c, name) - v).abs() < 0.05, "{at}: {name}");
        }
        // The score densities: the correct-class ones are well sampled and close to the truth.
        let d = ScoreModel::default();
        let ScoreModel::TruncatedNormal { matched, mismatched } = d else { unreachable!() };
        for class in 0..2 {
            let l1 = score_l1(&c, class, class, matched);
            assert!(l1 < 0.15, "{at}: score density ({class}, {class}) L1 {l1}");
        }
        let l1 = score_l1(&c, 0, 1, mismatched);
        assert!(l1 < 0.25, "{at}: score density (door | chair) L1 {l1}");
        // Intervals bracket the fitted values and are not degenerate.
        for e in &r.estimates {
            let [lo, hi] = e.ci95.unwrap();
            assert!(lo <= e.value + 1e-9 && e.value <= hi + 1e-9 && hi > lo, "{at}: {} {:?}", e.name, e.ci95);
        }
        assert!(r.warnings.is_empty(), "{at}: {:?}", r.warnings);
        SensorModel::new(c.params.clone()).unwrap();
    }
}

#[test]
fn em_climbs_from_the_papers_values_to_the_truth() {
    // One M-step from the paper's values (the associations weighted as the
    // paper's detector would see them) is still off at clutter 4; iterating
    // raises the likelihood and moves towards the truth.
    let truth = truth(4.0);
    let (map, frames) = simulated(&truth, 5, 1500);
    let params = CalibrationParams { bootstrap: 0, ..CalibrationParams::default() };
    let one = calibrate(
        &SensorModelParams::default(),
        &map,
        &frames,
        &CalibrationParams { max_iterations: 1, ..params.clone() },
    )
    .unwrap();
    let full = calibrate(&SensorModelParams::default(), &map, &frames, &params).unwrap();
    assert!(!one.report.converged && full.report.converged);
    assert!(full.report.log_likelihood > one.report.log_likelihood);
    assert!((value(&full, "p_d0") - 0.8).abs() < (value(&one, "p_d0") - 0.8).abs() + 1e-9);
}

#[test]
fn the_field_of_view_is_estimated_from_the_bearings() {
    let mut truth = truth(2.0);
    truth.detection.fov_rad = 70f64.to_radians();
    let (map, frames) = simulated(&truth, 6, 1500);
    let initial = SensorModelParams::default(); // 94 deg: wider than the camera
    let c = calibrate(
        &initial,
        &map,
        &frames,
        &CalibrationParams { bootstrap: 0, estimate_fov: true, ..CalibrationParams::default() },
    )
    .unwrap();
    let fov = value(&c, "fov");
    assert!(fov <= 70.0 && fov > 69.5, "{fov}");
    assert!((value(&c, "p_d0") - 0.8).abs() < 0.05);
}

#[test]
fn a_single_class_works() {
    let mut truth = truth(2.0);
    truth.classes = vec!["door".into()];
    truth.observation.confusion = ConfusionMatrix::identity(1);
    let (map, frames) = relabelled(&truth, 7, 1500, |_, _| ClassId(0));
    let initial = SensorModelParams::for_classes(&truth.classes);
    let c = calibrate(&initial, &map, &frames, &CalibrationParams { bootstrap: 20, ..CalibrationParams::default() })
        .unwrap();
    assert_eq!(c.params.observation.confusion.0[(0, 0)], 1.0);
    assert!((value(&c, "p_d0") - 0.8).abs() < 0.05);
    for e in c.report.estimates.iter().chain(&c.report.bearing_per_class) {
        let [lo, hi] = e.ci95.unwrap_or_else(|| panic!("{} has no interval", e.name));
        assert!(e.value.is_finite() && lo.is_finite() && hi.is_finite(), "{e:?}");
    }
}

#[test]
fn a_rare_class_gets_no_nan_and_the_prior_where_it_was_never_seen() {
    // Three classes; "plant" is two objects of the 45 and "lamp" none at all.
    let classes: Vec<String> = ["door", "chair", "plant", "lamp"].iter().map(|c| c.to_string()).collect();
    let mut truth = truth(2.0);
    truth.classes = classes.clone();
    truth.observation.confusion =
        ConfusionMatrix(nalgebra::DMatrix::from_fn(4, 4, |c, t| if c == t { 0.85 } else { 0.05 }));
    let (map, frames) = relabelled(&truth, 12, 1500, |k, l| if k < 2 { ClassId(2) } else { l.class });
    let c = calibrate(
        &SensorModelParams::for_classes(&classes),
        &map,
        &frames,
        &CalibrationParams { bootstrap: 50, ..CalibrationParams::default() },
    )
    .unwrap();
    let r = &c.report;
    for e in r.estimates.iter().chain(&r.bearing_per_class) {
        assert!(e.value.is_finite(), "{e:?}");
        if let Some([lo, hi]) = e.ci95 {
            assert!(lo.is_finite() && hi.is_finite(), "{e:?}");
        }
    }
    // Never a true lamp: its column is the prior's, and the report says so.
    for d in 0..4 {
        assert!((c.params.observation.confusion.0[(d, 3)] - 0.25).abs() < 1e-12);
    }
    assert!(r.warnings.iter().any(|w| w.contains("\"lamp\" was (almost) never detected")), "{:?}", r.warnings);
    assert!(r.scores.iter().filter(|p| p.truth == "lamp").all(|p| p.fallback.is_some()));
    assert!(r.bearing_per_class.iter().all(|e| e.name != "sigma_bearing[lamp]"));
    SensorModel::new(c.params.clone()).unwrap();
}

#[test]
fn degenerate_inputs_are_errors_that_say_why() {
    let truth = truth(2.0);
    let (map, frames) = simulated(&truth, 8, 300);
    let params = CalibrationParams { bootstrap: 0, ..CalibrationParams::default() };
    let initial = SensorModelParams::default();
    let err = |frames: &[CalibrationFrame]| calibrate(&initial, &map, frames, &params).unwrap_err().to_string();
    assert!(err(&[]).contains("no frames with a ground-truth pose"));
    let silent: Vec<_> = frames.iter().map(|f| CalibrationFrame { detections: vec![], ..f.clone() }).collect();
    assert!(err(&silent).contains("not one detection"), "{}", err(&silent));
    // Poses far outside the map: nothing is ever in view.
    let away: Vec<_> = frames
        .iter()
        .map(|f| CalibrationFrame { pose: Pose2::new(f.pose.x + 500.0, f.pose.y, f.pose.theta), ..f.clone() })
        .collect();
    assert!(err(&away).contains("no map object is ever in the field of view"), "{}", err(&away));
    // The ground truth turned by 90 degrees: the detections never match what is in view.
    let turned: Vec<_> = frames
        .iter()
        .map(|f| CalibrationFrame { pose: Pose2::new(f.pose.x, f.pose.y, f.pose.theta + 1.6), ..f.clone() })
        .collect();
    let e = err(&turned);
    assert!(e.contains("do not match the map objects in view"), "{e}");
    // A bearing outside the field of view names the frame and the field.
    let mut wide = frames.clone();
    let at = wide.iter().position(|f| !f.detections.is_empty()).unwrap();
    wide[at].detections[0].bearing_rad = 2.0;
    let e = err(&wide);
    assert!(e.contains(&format!("frame #{at} (t = {} ns)", wide[at].t_ns)) && e.contains("bearing_rad"), "{e}");
}

#[test]
fn the_fit_does_not_depend_on_the_thread_count() {
    let truth = truth(2.0);
    let (map, frames) = simulated(&truth, 9, 400);
    let params = CalibrationParams { bootstrap: 10, ..CalibrationParams::default() };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| calibrate(&SensorModelParams::default(), &map, &frames, &params).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.report, b.report);
}

#[test]
fn without_a_field_of_view_edge_the_fit_is_unbiased() {
    // The simulator draws bearings truncated to the field of view, eq. (3)'s
    // Gaussian is not truncated: near the edges the data are not quite the
    // model, and the fit above leans low (p_d0 by about 0.015, sigma_b by
    // 2-4 %). With a 360 deg camera there is no edge, the data are exactly
    // the model, and EM lands on the truth within sampling noise.
    for seed in [1, 2] {
        let mut truth = truth(2.0);
        truth.detection.fov_rad = 2.0 * std::f64::consts::PI;
        let mut initial = SensorModelParams::default();
        initial.detection.fov_rad = truth.detection.fov_rad;
        let (map, frames) = simulated(&truth, seed, 4000);
        let c = calibrate(&initial, &map, &frames, &CalibrationParams { bootstrap: 0, ..CalibrationParams::default() })
            .unwrap();
        let at =
            format!("seed {seed}: {:?}", c.report.estimates.iter().map(|e| (&e.name, e.value)).collect::<Vec<_>>());
        assert!((value(&c, "p_d0") - 0.8).abs() < 0.02, "{at}");
        assert!((value(&c, "sigma_bearing") / 3.0 - 1.0).abs() < 0.03, "{at}");
        assert!((value(&c, "sigma_d") / 6.0 - 1.0).abs() < 0.03, "{at}");
        assert!((value(&c, "clutter_rate") / 2.0 - 1.0).abs() < 0.03, "{at}");
        assert!((value(&c, "confusion[door | chair]") - 0.2).abs() < 0.015, "{at}");
        assert!((value(&c, "confusion[chair | door]") - 0.1).abs() < 0.015, "{at}");
    }
}

#[test]
fn the_range_is_estimated_by_profile_likelihood() {
    // sigma_d 6 m: p_d is still 0.05 at the true range of 10 m, so the edge shows.
    let truth = truth(2.0);
    let (map, frames) = simulated(&truth, 10, 1500);
    let mut initial = SensorModelParams::default();
    initial.detection.max_range_m = 15.0; // wrong on purpose: the search ignores it
    let params =
        CalibrationParams { bootstrap: 0, estimate_range_m: Some([6.0, 16.0]), ..CalibrationParams::default() };
    let c = calibrate(&initial, &map, &frames, &params).unwrap();
    let range = value(&c, "max_range");
    assert!((range - 10.0).abs() <= 0.3, "{range}");
    assert!((value(&c, "p_d0") - 0.8).abs() < 0.05);
}

#[test]
fn frames_pair_with_ground_truth_interpolated_within_the_tolerance() {
    use crate::replay::input::{Input, NamedDetection};
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let det =
        |class: &str| NamedDetection { class: class.into(), score: 0.7, bearing_rad: 0.1, range_m: None, bbox: None };
    let inputs: Vec<Result<Input, &str>> = vec![
        Ok(Input::GroundTruth { t_ns: 0, pose: Pose2::new(0.0, 0.0, 0.0) }),
        Ok(Input::Detections { t_ns: 500_000_000, detections: vec![det("door"), det("lamp")] }),
        Ok(Input::GroundTruth { t_ns: 1_000_000_000, pose: Pose2::new(1.0, 0.0, 0.0) }),
        // Two seconds from any ground truth: no pose.
        Ok(Input::Detections { t_ns: 3_000_000_000, detections: vec![det("chair")] }),
    ];
    let paired =
        pair_with_ground_truth(inputs, &model, 600_000_000, (TruthFrom::Poses, FrameClock::Detections)).unwrap();
    assert_eq!(paired.frames.len(), 1);
    assert!((paired.frames[0].pose.x - 0.5).abs() < 1e-12, "interpolated: {:?}", paired.frames[0].pose);
    assert_eq!(paired.frames[0].detections.len(), 1, "the lamp is not a class of the model");
    assert_eq!(paired.without_ground_truth, 1);
    assert_eq!(paired.unknown_class_detections.get("lamp"), Some(&1));
    let broken: Vec<Result<Input, &str>> = vec![Err("decoding failed")];
    assert_eq!(
        pair_with_ground_truth(broken, &model, 0, (TruthFrom::Poses, FrameClock::Detections)).unwrap_err(),
        "decoding failed"
    );
}

/// With the ground truth on the transform tree, `map -> odom` static (from
/// the start's `/tf_static`) and `odom -> base_link` sampled, a frame gets
/// the chain interpolated to its time; pose inputs are left out, as the
/// replay leaves them out.
#[test]
fn frames_pair_with_ground_truth_from_the_transform_tree() {
    use crate::replay::input::{Input, NamedDetection};
    use nalgebra::{Isometry3, Vector3};
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let det = NamedDetection { class: "door".into(), score: 0.7, bearing_rad: 0.1, range_m: None, bbox: None };
    let planar = |x: f64, y: f64, yaw: f64| Isometry3::new(Vector3::new(x, y, 0.0), Vector3::new(0.0, 0.0, yaw));
    let tf = |t_ns: i64, parent: &str, child: &str, transform, is_static| Input::Transform {
        t_ns,
        parent: parent.into(),
        child: child.into(),
        transform,
        is_static,
    };
    let statics = [tf(0, "map", "odom", planar(10.0, 0.0, std::f64::consts::FRAC_PI_2), true)];
    let inputs: Vec<Result<Input, &str>> = vec![
        Ok(tf(0, "odom", "base_link", planar(0.0, 0.0, 0.0), false)),
        Ok(Input::GroundTruth { t_ns: 400_000_000, pose: Pose2::new(-50.0, -50.0, 0.0) }),
        Ok(Input::Detections { t_ns: 500_000_000, detections: vec![det.clone()] }),
        Ok(tf(1_000_000_000, "odom", "base_link", planar(2.0, 0.0, 0.2), false)),
        // Beyond the hold tolerance of the last sample: no pose.
        Ok(Input::Detections { t_ns: 3_000_000_000, detections: vec![det] }),
    ];
    let truth = TruthFrom::Tf { map: "map", base: "base_link", statics: &statics };
    let paired = pair_with_ground_truth(inputs, &model, 600_000_000, (truth, FrameClock::Detections)).unwrap();
    assert_eq!((paired.frames.len(), paired.without_ground_truth), (1, 1));
    let p = paired.frames[0].pose;
    // odom -> base_link halfway: (1, 0), yaw 0.1; map -> odom turns it a quarter and moves it 10 m along x.
    assert!((p.x - 10.0).abs() < 1e-9 && (p.y - 1.0).abs() < 1e-9, "{p:?}");
    assert!((p.theta - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-9, "{p:?}");
}

/// With the camera's clock, a camera stamp no detection message came for is
/// a frame that saw nothing (a detector that publishes nothing then); one a
/// detection message came for (within 1 ms) is that message's frame.
#[test]
fn camera_stamps_without_detections_are_empty_frames() {
    use crate::replay::input::{Camera, Input, NamedDetection, Role};
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let det = NamedDetection { class: "door".into(), score: 0.7, bearing_rad: 0.1, range_m: None, bbox: None };
    let camera = Camera::with_fov(1.0);
    let ms = 1_000_000;
    let inputs: Vec<Result<Input, &str>> = vec![
        Ok(Input::GroundTruth { t_ns: 0, pose: Pose2::new(0.0, 0.0, 0.0) }),
        Ok(Input::CameraInfo { t_ns: 1000 * ms, camera }),
        Ok(Input::Detections { t_ns: 1000 * ms + ms / 2, detections: vec![det] }),
        Ok(Input::CameraInfo { t_ns: 2000 * ms, camera }),
        Ok(Input::CameraInfo { t_ns: 3000 * ms, camera }),
        Ok(Input::GroundTruth { t_ns: 4000 * ms, pose: Pose2::new(4.0, 0.0, 0.0) }),
    ];
    let paired = pair_with_ground_truth(
        inputs.clone(),
        &model,
        2_500_000_000,
        (TruthFrom::Poses, FrameClock::Camera(Role::CameraInfo)),
    )
    .unwrap();
    assert_eq!(paired.empty_camera_frames, 2);
    let frames: Vec<(i64, usize)> = paired.frames.iter().map(|f| (f.t_ns / ms, f.detections.len())).collect();
    assert_eq!(frames, [(1000, 1), (2000, 0), (3000, 0)]);
    assert!((paired.frames[1].pose.x - 2.0).abs() < 1e-12);
    // With the detections' clock only the detection message is a frame.
    let paired =
        pair_with_ground_truth(inputs, &model, 2_500_000_000, (TruthFrom::Poses, FrameClock::Detections)).unwrap();
    assert_eq!((paired.frames.len(), paired.empty_camera_frames), (1, 0));
}
