//! Tests of the explanation: leave-one-out against a brute-force sum of eq. (8), the verdict's rules.

use super::*;
use crate::model::SensorModelParams;

fn model() -> SensorModel {
    SensorModel::new(SensorModelParams::default()).unwrap()
}

/// The leave-one-out share against a brute-force sum over associations of the same frame.
#[test]
fn a_detections_share_is_its_leave_one_out_difference_of_eq8() {
    let t = AssociationTerms::from_parts(&[0.8, 0.6], &[0.1, 0.2, 0.05], &[1.0, 0.5, 0.2, 0.3, 2.0, 0.1], 0.4);
    let mut scratch = Scratch::default();
    // Brute force: L = e^-lambda * sum over partial matchings.
    let brute = |t: &AssociationTerms| {
        let (n, m) = (t.n(), t.m());
        let mut total = 0.0;
        // Each detection j picks an object or clutter (n + 1 choices), no object twice.
        let mut pick = vec![0usize; m];
        loop {
            let mut used = vec![false; n];
            let mut ok = true;
            let mut w = 1.0;
            for (j, &p) in pick.iter().enumerate() {
                if p == n {
                    w *= t.clutter[j];
                } else if used[p] {
                    ok = false;
                } else {
                    used[p] = true;
                    w *= t.w(p, j);
                }
            }
            if ok {
                for (i, u) in used.iter().enumerate() {
                    if !u {
                        w *= t.miss[i];
                    }
                }
                total += w;
            }
            let mut k = 0;
            while k < m {
                pick[k] += 1;
                if pick[k] <= n {
                    break;
                }
                pick[k] = 0;
                k += 1;
            }
            if k == m {
                break;
            }
        }
        (total * (-t.lambda).exp()).ln()
    };
    assert!((ll(&t, &mut scratch) - brute(&t)).abs() < 1e-12);
    for j in 0..3 {
        let w = without(&t, None, Some(j));
        assert_eq!((w.n(), w.m()), (2, 2));
        assert!((ll(&w, &mut scratch) - brute(&w)).abs() < 1e-12, "detection {j}");
    }
    for i in 0..2 {
        let w = without(&t, Some(i), None);
        assert_eq!((w.n(), w.m()), (1, 3));
        assert!((ll(&w, &mut scratch) - brute(&w)).abs() < 1e-12, "object {i}");
    }
}

fn row(frame: u64, truth: Pose2, odometry: Pose2, detections: Vec<Detection>, mass: f64) -> WindowFrame {
    WindowFrame {
        frame,
        t_ns: frame as i64 * 1_000_000_000,
        detections,
        truth: Some(truth),
        estimate: odometry,
        odometry,
        evidence: Some(FrameEvidence {
            log_likelihood_truth: -1.0,
            log_likelihood_estimate: -1.0,
            support_mass: mass,
            nearest_particle_m: 0.0,
        }),
    }
}

#[test]
fn the_verdict_names_a_jump_a_slip_and_an_empty_window() {
    let (model, params) = (model(), ExplainParams::default());
    let straight = |k: u64, step: f64| Pose2::new(k as f64 * step, 0.0, 0.0);
    // Carried: the truth jumps 5 m at frame 5, the odometry does not.
    let w: Vec<WindowFrame> = (1..=10)
        .map(|k| {
            let truth = Pose2::new(k as f64 * 0.5 + if k >= 5 { 5.0 } else { 0.0 }, 0.0, 0.0);
            row(k, truth, straight(k, 0.5), vec![], if k >= 5 { 0.0 } else { 0.9 })
        })
        .collect();
    let e = explain(&model, &[], &w, &params).unwrap();
    assert_eq!(e.cause, Cause::LostSupport, "{}", e.verdict);
    assert!(e.verdict.contains("at frame 5 the ground truth moved 5.50 m"), "{}", e.verdict);
    assert_eq!(e.support_lost_frame, Some(5));
    // Slip: the wheels report 1.5 m per frame for three frames, the robot moves 0.5 m.
    let w: Vec<WindowFrame> = (1..=10).map(|k| row(k, straight(k, 0.5), straight(k, 0.5), vec![], 1.0)).collect();
    let slipped: Vec<WindowFrame> = w
        .iter()
        .map(|f| {
            let extra = (f.frame.clamp(4, 7) - 4) as f64;
            WindowFrame { odometry: Pose2::new(f.odometry.x + extra, 0.0, 0.0), ..f.clone() }
        })
        .collect();
    let e = explain(&model, &[], &slipped, &params).unwrap();
    assert_eq!(e.cause, Cause::OdometrySlip, "{}", e.verdict);
    assert_eq!(e.motion.slip_frames, [5, 6, 7]);
    assert!((e.motion.slip_m - 3.0).abs() < 1e-9);
    // Nothing seen, the odometry right: no detections.
    let e = explain(&model, &[], &w, &params).unwrap();
    assert_eq!(e.cause, Cause::NoDetections, "{}", e.verdict);
    assert!(e.verdict.starts_with("no detections: 10 of the 10 frames 1-10 saw no mapped object"), "{}", e.verdict);
}

#[test]
fn a_turn_in_place_is_a_carried_robot_and_missing_figures_read_as_a_dash() {
    let (model, params) = (model(), ExplainParams::default());
    // The truth turns round at frame 4 where the odometry does not; no evidence before it.
    let w: Vec<WindowFrame> = (1..=6)
        .map(|k| {
            let truth = Pose2::new(k as f64 * 0.5, 0.0, if k >= 4 { 3.0 } else { 0.0 });
            let mut f = row(k, truth, Pose2::new(k as f64 * 0.5, 0.0, 0.0), vec![], 0.0);
            if k < 4 {
                f.evidence = None;
            }
            f
        })
        .collect();
    let e = explain(&model, &[], &w, &params).unwrap();
    assert_eq!(e.cause, Cause::LostSupport, "{}", e.verdict);
    assert!(e.verdict.contains("at frame 4") && e.verdict.contains("went from - to 0.000"), "{}", e.verdict);
    assert!(!e.verdict.contains("NaN") && !e.verdict.contains("inf"), "{}", e.verdict);
}
