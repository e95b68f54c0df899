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
    let (resampled, injected) = f.resample_if_needed(0.0, 0.0, false, 1.0);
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
    assert_eq!(f.resample_if_needed(0.0, 0.0, false, 80.0), (false, 0));
    assert_eq!(f.poses, before);
}

#[test]
fn degenerate_weights_reset_to_uniform_without_nan() {
    let mut f = small_filter(200);
    f.log_weights.iter_mut().for_each(|w| *w = f64::NEG_INFINITY);
    // With lambda = 2 every likelihood is positive, so feed the reset path directly.
    let frame = f.model.prepare(&[]).unwrap();
    let (log_mean, degenerate) = f.update(&frame).unwrap();
    assert!(degenerate && log_mean == f64::NEG_INFINITY);
    let w = f.weights();
    assert!(w.iter().all(|x| (x - 1.0 / 200.0).abs() < 1e-15));
    let e = f.estimate();
    assert!(e.mean.is_finite() && e.robust.is_finite() && e.ess.is_finite());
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
