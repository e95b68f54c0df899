//! Unit tests of the filter's resampling, normalisation and recovery.

use super::*;
use crate::map::Landmark;
use crate::model::{ClassId, SensorModelParams};

fn small_filter(n: usize) -> ParticleFilter {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = SemanticMap::new(
        model.classes().to_vec(),
        vec![
            Landmark { id: 0, class: ClassId(0), position: [0.0, 0.0], yaw_rad: 0.0 },
            Landmark { id: 1, class: ClassId(1), position: [10.0, 10.0], yaw_rad: 0.0 },
        ],
    )
    .unwrap();
    ParticleFilter::new(FilterParams::plain(n), model, map, Initialisation::Global).unwrap()
}

#[test]
fn systematic_resampling_keeps_the_weighted_distribution() {
    let n = 1000;
    let mut f = small_filter(n);
    // Four groups of particles with very different total weights.
    let group_weight = [0.55, 0.3, 0.149, 0.001];
    let sizes = [100, 400, 250, 250];
    let mut k = 0;
    for (g, (&w, &size)) in group_weight.iter().zip(&sizes).enumerate() {
        for _ in 0..size {
            f.poses[k] = Pose2::new(g as f64, 0.0, 0.0);
            f.log_weights[k] = (w / size as f64).ln();
            k += 1;
        }
    }
    let (resampled, injected) = f.resample_if_needed(&f.weights(), 0.0, 0.0, false, 1.0);
    assert!(resampled && injected == 0);
    for (g, &w) in group_weight.iter().enumerate() {
        let count = f.poses.iter().filter(|p| p.x == g as f64).count();
        let expected = w * n as f64;
        // Systematic resampling: within one copy of the expectation per group.
        assert!((count as f64 - expected).abs() <= 1.0 + 1e-9, "group {g}: {count} copies, expected {expected}");
    }
    let uniform = -(n as f64).ln();
    assert!(f.log_weights.iter().all(|&w| w == uniform));
}

#[test]
fn no_resampling_while_the_sample_size_is_high() {
    let mut f = small_filter(100);
    let before = f.poses.clone();
    assert_eq!(f.resample_if_needed(&f.weights(), 0.0, 0.0, false, 80.0), (false, 0));
    assert_eq!(f.poses, before);
}

#[test]
fn a_frame_nothing_can_explain_keeps_the_prior_weights() {
    // No clutter (lambda = 0) and a chair detection: wherever no chair is in
    // view the likelihood is exactly zero. Put every particle where none is.
    let mut params = SensorModelParams::default();
    params.clutter.rate = 0.0;
    let model = SensorModel::new(params).unwrap();
    let map = small_filter(1).map.clone();
    let far = Initialisation::Local { pose: Pose2::new(30.0, -30.0, 0.0), max_position_error_m: 1.0, max_heading_error_rad: 0.3 };
    let mut f = ParticleFilter::new(FilterParams::plain(200), model, map, far).unwrap();
    f.log_weights.iter_mut().enumerate().for_each(|(k, w)| *w = if k % 2 == 0 { (1.5f64 / 200.0).ln() } else { (0.5f64 / 200.0).ln() });
    let before = f.log_weights.clone();
    let chair = crate::model::Detection { class: ClassId(1), score: 0.7, bearing_rad: 0.0 };
    let frame = f.model.prepare(&[chair]).unwrap();
    let report = f.step(&RelativeMotion::default(), &frame).unwrap();
    assert!(report.degenerate && report.log_mean_likelihood == f64::NEG_INFINITY);
    assert!(report.estimate.mean.is_finite() && report.estimate.robust.is_finite() && report.estimate.ess.is_finite());
    assert!(f.poses().iter().all(|p| p.is_finite()));
    if !report.resampled {
        assert_eq!(f.log_weights, before, "the prior weights are kept");
    }
}

#[test]
fn non_finite_motion_is_rejected_and_leaves_the_filter_unchanged() {
    let mut f = small_filter(50);
    let (poses, weights) = (f.poses.clone(), f.log_weights.clone());
    let frame = f.model.prepare(&[]).unwrap();
    let bad = RelativeMotion { rot1: 0.0, trans: f64::NAN, rot2: 0.0 };
    assert!(matches!(f.step(&bad, &frame), Err(FilterError::InvalidMotion(_))));
    assert_eq!((f.poses.clone(), f.log_weights.clone(), f.frame), (poses, weights, 0));
}

#[test]
fn global_prior_of_collinear_landmarks_is_not_degenerate() {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let doors: Vec<Landmark> = (0..5).map(|k| Landmark { id: k, class: ClassId(0), position: [k as f64 * 4.0, 2.0], yaw_rad: 0.0 }).collect();
    let map = SemanticMap::new(model.classes().to_vec(), doors).unwrap();
    let f = ParticleFilter::new(FilterParams::plain(1000), model, map, Initialisation::Global).unwrap();
    let (ymin, ymax) = f.poses().iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.y), b.max(p.y)));
    assert!(ymin < -2.0 && ymax > 6.0, "y spread {ymin}..{ymax}");
    // Uniform heading: each quadrant gets about a quarter.
    let q = f.poses().iter().filter(|p| p.theta >= 0.0 && p.theta < std::f64::consts::FRAC_PI_2).count();
    assert!((q as f64 - 250.0).abs() < 60.0, "{q} of 1000 in the first quadrant");
}

#[test]
fn rejects_bad_parameters() {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = small_filter(1).map.clone();
    let err = |p: FilterParams, init: Initialisation| ParticleFilter::new(p, model.clone(), map.clone(), init).unwrap_err().to_string();
    assert!(err(FilterParams::plain(0), Initialisation::Global).contains("particles"));
    assert!(err(FilterParams { resample_threshold: 2.0, ..FilterParams::plain(10) }, Initialisation::Global).contains("resample_threshold"));
    let bad_local = Initialisation::Local { pose: Pose2::new(f64::NAN, 0.0, 0.0), max_position_error_m: 1.0, max_heading_error_rad: 0.5 };
    assert!(err(FilterParams::plain(10), bad_local).contains("local initialisation"));
    let empty = SemanticMap::new(model.classes().to_vec(), vec![]).unwrap();
    assert!(matches!(ParticleFilter::new(FilterParams::plain(10), model.clone(), empty, Initialisation::Global), Err(FilterError::EmptyMap)));
}

#[test]
fn local_initialisation_respects_the_paper_spread() {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = small_filter(1).map.clone();
    let center = Pose2::new(4.0, 5.0, 1.0);
    let f = ParticleFilter::new(FilterParams::plain(2000), model, map, Initialisation::local(center)).unwrap();
    for p in f.poses() {
        assert!((p.x - 4.0).hypot(p.y - 5.0) <= 1.0 + 1e-12);
        assert!(wrap_angle(p.theta - 1.0).abs() <= 30f64.to_radians() + 1e-12);
    }
}
