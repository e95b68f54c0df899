//! Unit tests of the observation model: the paper's defaults, eq. (2) and
//! (3) against their closed forms, parameter and detection checks at the
//! boundary, and the factors of eq. (8) against the single-object functions.

use nalgebra::DMatrix;

use super::*;

fn model() -> SensorModel {
    SensorModel::new(SensorModelParams::default()).unwrap()
}

fn landmark(class: usize, x: f64, y: f64) -> Landmark {
    Landmark { id: 0, class: ClassId(class), position: [x, y], yaw_rad: 0.0, ..Default::default() }
}

#[test]
fn defaults_are_the_papers_values() {
    let p = SensorModelParams::default();
    assert_eq!(p.detection.p_d0, 0.92);
    assert_eq!(p.detection.sigma_d_m, 4.53);
    assert!((p.detection.fov_rad.to_degrees() - 94.0).abs() < 1e-12);
    assert_eq!(p.detection.max_range_m, 10.0);
    assert!((p.observation.sigma_bearing_rad.to_degrees() - 4.0).abs() < 1e-12);
    assert_eq!(p.observation.confusion.0[(0, 1)], 0.08);
    assert_eq!(p.observation.confusion.0[(1, 0)], 0.06);
    let m = model();
    // kappa = 1 / (|C| |S| |B|) with |B| = 94 deg in radians.
    assert!((m.clutter_density() - 1.0 / (2.0 * 2.0 * 94f64.to_radians())).abs() < 1e-15);
}

#[test]
fn detection_probability_follows_eq2_inside_the_fov_only() {
    let m = model();
    let pose = Pose2::new(0.0, 0.0, 0.0);
    let pd = m.detection_probability(&pose, &landmark(0, 3.0, 0.0));
    assert!((pd - 0.92 * (-9.0f64 / (4.53 * 4.53)).exp()).abs() < 1e-15);
    // Just inside / outside the half angle of 47 deg.
    let at = |deg: f64, r: f64| landmark(0, r * deg.to_radians().cos(), r * deg.to_radians().sin());
    assert!(m.detection_probability(&pose, &at(46.9, 5.0)) > 0.0);
    assert_eq!(m.detection_probability(&pose, &at(47.1, 5.0)), 0.0);
    assert_eq!(m.detection_probability(&pose, &at(-47.1, 5.0)), 0.0);
    assert!(m.detection_probability(&pose, &at(0.0, 9.99)) > 0.0);
    assert_eq!(m.detection_probability(&pose, &at(0.0, 10.01)), 0.0);
    assert_eq!(m.detection_probability(&pose, &at(180.0, 2.0)), 0.0);
}

#[test]
fn observation_likelihood_is_the_product_of_eq3() {
    let m = model();
    let pose = Pose2::new(1.0, 2.0, 3.0);
    let l = landmark(1, 1.0 + 4.0 * 3.1f64.cos(), 2.0 + 4.0 * 3.1f64.sin());
    let beta = wrap_angle(3.1 - 3.0);
    let det = Detection { class: ClassId(0), score: 0.4, bearing_rad: 0.05 };
    let sb = 4f64.to_radians();
    let gauss = (-(0.05 - beta).powi(2) / (2.0 * sb * sb)).exp() / ((2.0 * PI).sqrt() * sb);
    let trunc = {
        let cdf = |s: f64| 0.5 * libm::erfc(-(s - 0.2) / (0.3 * std::f64::consts::SQRT_2));
        (-(0.4f64 - 0.2).powi(2) / (2.0 * 0.09)).exp() / (0.3 * (2.0 * PI).sqrt() * (cdf(1.5) - cdf(-0.5)))
    };
    let expected = 0.08 * trunc * gauss;
    let got = m.observation_likelihood(&pose, &l, &det);
    assert!((got - expected).abs() < 1e-12 * expected, "{got} vs {expected}");
}

#[test]
fn bearing_difference_wraps() {
    // An object almost behind-left and a detection near -alpha never
    // compare across the 2 pi seam: with a 360 deg camera both are valid.
    let mut p = SensorModelParams::default();
    p.detection.fov_rad = 2.0 * PI;
    let m = SensorModel::new(p).unwrap();
    let pose = Pose2::default();
    let l = landmark(0, -3.0, 0.01); // beta just below +pi
    let det = Detection { class: ClassId(0), score: 0.6, bearing_rad: -PI + 0.01 };
    let near = m.observation_likelihood(&pose, &l, &det);
    let det2 = Detection { bearing_rad: PI - 0.01, ..det };
    let same = m.observation_likelihood(&pose, &l, &det2);
    assert!(near > 0.5 * same, "wrapped difference must be small: {near} vs {same}");
}

#[test]
fn rejects_nonsense_parameters() {
    let bad = |f: &dyn Fn(&mut SensorModelParams)| {
        let mut p = SensorModelParams::default();
        f(&mut p);
        SensorModel::new(p).unwrap_err().to_string()
    };
    assert!(bad(&|p| p.detection.p_d0 = 1.2).contains("p_d0"));
    assert!(bad(&|p| p.detection.p_d0 = f64::NAN).contains("p_d0"));
    assert!(bad(&|p| p.detection.sigma_d_m = -1.0).contains("sigma_d_m"));
    assert!(bad(&|p| p.observation.sigma_bearing_rad = -0.1).contains("sigma_bearing"));
    assert!(bad(&|p| p.observation.sigma_bearing_rad = 4.0).contains("sigma_bearing"));
    assert!(bad(&|p| p.detection.fov_rad = 94.0).contains("fov_rad"));
    assert!(bad(&|p| p.clutter.rate = -1.0).contains("clutter.rate"));
    assert!(bad(&|p| p.clutter.rate = f64::INFINITY).contains("clutter.rate"));
    assert!(bad(&|p| p.observation.score_range = [1.0, 0.0]).contains("score_range"));
    let col = bad(&|p| p.observation.confusion = ConfusionMatrix(DMatrix::from_row_slice(2, 2, &[0.9, 0.1, 0.2, 0.9])));
    assert!(col.contains("\"door\" sums to 1.1"), "{col}");
    assert!(bad(&|p| p.observation.confusion = ConfusionMatrix::identity(3)).contains("3x3"));
    assert!(bad(&|p| p.classes = vec![]).contains("empty"));
    assert!(bad(&|p| p.classes = vec!["a".into(), "a".into()]).contains("twice"));
    let m = model();
    assert!(m.class_id("sofa").unwrap_err().to_string().contains("unknown class \"sofa\""));
    assert_eq!(m.class_id("chair").unwrap(), ClassId(1));
}

#[test]
fn rejects_bad_detections_at_the_boundary() {
    let m = model();
    let ok = Detection { class: ClassId(0), score: 0.5, bearing_rad: 0.1 };
    assert!(m.prepare(&[ok]).is_ok());
    let err = |d: Detection| m.prepare(&[ok, d]).unwrap_err().to_string();
    assert!(err(Detection { score: f64::NAN, ..ok }).contains("detection #1: `score`"));
    assert!(err(Detection { score: 2.0, ..ok }).contains("score range"));
    assert!(err(Detection { bearing_rad: 30.0, ..ok }).contains("radians"));
    assert!(err(Detection { bearing_rad: f64::INFINITY, ..ok }).contains("bearing_rad"));
    assert!(err(Detection { class: ClassId(5), ..ok }).contains("class index 5"));
}

#[test]
fn association_terms_match_the_single_object_functions() {
    let m = model();
    let pose = Pose2::new(0.5, -0.5, 0.3);
    let landmarks = vec![landmark(0, 4.0, 1.0), landmark(1, 3.0, 3.0), landmark(0, -4.0, 0.0), landmark(1, 6.0, 0.0)];
    let dets = [
        Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.1 },
        Detection { class: ClassId(1), score: 0.3, bearing_rad: -0.4 },
    ];
    let frame = m.prepare(&dets).unwrap();
    let mut t = AssociationTerms::default();
    m.association_terms(&pose, &landmarks, &frame, &mut t).unwrap();
    assert_eq!(t.objects, vec![0, 1, 3]); // landmark 2 is behind
    for (i, &o) in t.objects.iter().enumerate() {
        let pd = m.detection_probability(&pose, &landmarks[o]);
        assert!((t.miss[i] - (1.0 - pd)).abs() < 1e-15);
        for (j, d) in dets.iter().enumerate() {
            let expected = pd * m.observation_likelihood(&pose, &landmarks[o], d);
            assert!((t.w(i, j) - expected).abs() <= 1e-14 * expected);
        }
    }
    assert!(t.clutter.iter().all(|&c| (c - 2.0 * m.clutter_density()).abs() < 1e-15));
}

#[test]
fn the_quick_view_rejection_keeps_exactly_the_objects_observe_sees() {
    // Narrow, wide, about 180 deg and full views, with a camera yaw; points
    // on a ring, many of them within rounding of the field-of-view edge.
    for (fov, yaw) in [
        (0.05, 0.0),
        (1.2, 0.4),
        (PI - 1e-7, -1.0),
        (PI, 0.0),
        (2.0 * PI - 3e-6, 5.0),
        (2.0 * PI - 1e-7, 0.3),
        (2.0 * PI, 0.0),
    ] {
        let mut params = SensorModelParams::default();
        params.detection.fov_rad = fov;
        params.detection.camera_yaw_rad = yaw;
        let m = SensorModel::new(params).unwrap();
        let pose = Pose2::new(1.0, -2.0, 2.5);
        let mut landmarks = Vec::new();
        for k in 0..720 {
            let a = pose.theta + yaw + (k as f64 / 360.0 - 1.0) * PI;
            landmarks.push(landmark(k % 2, pose.x + 3.0 * a.cos(), pose.y + 3.0 * a.sin()));
            for edge in [-0.5 * fov, 0.5 * fov] {
                let e = pose.theta + yaw + edge + (k as f64 - 360.0) * 1e-9;
                landmarks.push(landmark(0, pose.x + 4.0 * e.cos(), pose.y + 4.0 * e.sin()));
            }
        }
        let frame = m.prepare(&[Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.0 }]).unwrap();
        let mut t = AssociationTerms::default();
        m.association_terms(&pose, &landmarks, &frame, &mut t).unwrap();
        let seen: Vec<usize> =
            (0..landmarks.len()).filter(|&k| m.observe(&pose, landmarks[k].position).is_some()).collect();
        assert_eq!(t.objects, seen, "fov {fov}");
        assert!(!seen.is_empty());
        // Hundreds in view: the vectorised blocks (`geometry::Near`) fill and
        // empty many times over, and every factor is still eq. (2)-(3)'s.
        for (i, &o) in t.objects.iter().enumerate() {
            let pd = m.detection_probability(&pose, &landmarks[o]);
            assert_eq!(t.detection_prob[i].to_bits(), pd.to_bits(), "fov {fov}, landmark {o}");
            let expected = pd * m.observation_likelihood(&pose, &landmarks[o], &frame.detections()[0]);
            assert!((t.w(i, 0) - expected).abs() <= 1e-14 * expected, "fov {fov}, landmark {o}");
        }
    }
}

#[test]
fn terms_from_the_objects_in_view_are_the_association_terms() {
    let m = model();
    let landmarks: Vec<Landmark> =
        (0..60).map(|k| landmark(k % 2, ((k * 7) % 23) as f64 - 8.0, ((k * 11) % 19) as f64 - 6.0)).collect();
    let all: Vec<u32> = (0..60).collect();
    let dets = [
        Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.1 },
        Detection { class: ClassId(1), score: 0.3, bearing_rad: -0.4 },
        Detection { class: ClassId(0), score: 0.9, bearing_rad: 0.5 },
    ];
    let frame = m.prepare(&dets).unwrap();
    let (mut a, mut b, mut in_view) = (AssociationTerms::default(), AssociationTerms::default(), Vec::new());
    for k in 0..50 {
        let pose = Pose2::new((k as f64 * 0.61).sin() * 6.0, (k as f64 * 0.37).cos() * 5.0, k as f64 * 0.7 - 10.0);
        m.association_terms_among(&pose, &landmarks, &all, &frame, &mut a).unwrap();
        m.in_view_among(&pose, &landmarks, &all, &mut in_view).unwrap();
        m.terms_in_view(&in_view, &frame, &mut b).unwrap();
        assert_eq!(a, b, "pose {pose:?}");
    }
    // The same errors: a non-finite pose, a class the model does not have.
    let nan = Pose2::new(f64::NAN, 0.0, 0.0);
    let bad = vec![landmark(5, 1.0, 0.0)];
    let classes = m.classes().len();
    assert!(
        matches!(m.in_view_among(&Pose2::default(), &bad, &[0], &mut in_view), Err(ModelError::ClassIndex { index: 5, classes: c }) if c == classes)
    );
    assert!(matches!(
        m.association_terms_among(&Pose2::default(), &bad, &[0], &frame, &mut a),
        Err(ModelError::ClassIndex { index: 5, .. })
    ));
    for r in [
        m.association_terms_among(&nan, &landmarks, &all, &frame, &mut a),
        m.in_view_among(&nan, &landmarks, &all, &mut in_view),
    ] {
        assert!(matches!(r, Err(ModelError::InvalidPose { .. })), "{r:?}");
    }
}

/// An uncertain landmark (beyond the paper): its covariance across the line
/// of sight widens the bearing Gaussian to `sigma_b^2 + s^2 / (r^2 + s^2)`,
/// still normalised over the bearing; its existence multiplies `p_d`; a
/// zero covariance and existence 1 give the paper's factors bit for bit.
#[test]
fn an_uncertain_landmark_widens_eq3_and_scales_eq2() {
    let m = model();
    let pose = Pose2::new(0.5, -0.5, 0.3);
    let exact = landmark(0, 4.0, 1.0);
    // Along x: the line of sight from (0.5, -0.5) to (4, 1) is mostly along x,
    // so an x-only variance barely widens the bearing and a y-only one does.
    let with = |cov: [[f64; 2]; 2], existence: f64| Landmark {
        uncertainty: LandmarkUncertainty { covariance_m2: cov, existence },
        ..exact.clone()
    };
    let det = Detection { class: ClassId(0), score: 0.7, bearing_rad: 0.05 };
    let frame = m.prepare(&[det]).unwrap();
    let terms = |l: &Landmark| {
        let mut t = AssociationTerms::default();
        m.association_terms(&pose, std::slice::from_ref(l), &frame, &mut t).unwrap();
        t
    };
    // Exact: the paper's factors bit for bit, as the code computed them before
    // landmarks had an uncertainty: `pd * cs * exp(-e^2 / (2 sigma_b^2))` with
    // `cs` holding `1 / (sqrt(2 pi) sigma_b)`, and eq. (3) as `class_score_term
    // * (bearing_norm * exp(...))`.
    let t = terms(&exact);
    let (r_exact, beta_exact) = m.observe(&pose, exact.position).unwrap();
    let pd_paper = m.params().detection.p_d0 * (-(r_exact * r_exact) * m.inv_sigma_d_sq).exp();
    let e_paper = crate::geometry::wrap_angle(det.bearing_rad - beta_exact);
    let w_paper = pd_paper * frame.class_score(0, ClassId(0)) * (-e_paper * e_paper * m.inv_two_sigma_b_sq).exp();
    assert_eq!(t.detection_prob[0].to_bits(), pd_paper.to_bits());
    assert_eq!(t.w(0, 0).to_bits(), w_paper.to_bits());
    let pz_paper =
        m.class_score_term(&det, ClassId(0)) * (m.bearing_norm * (-e_paper * e_paper * m.inv_two_sigma_b_sq).exp());
    assert_eq!(m.observation_likelihood(&pose, &exact, &det).to_bits(), pz_paper.to_bits());
    assert_eq!(m.bearing_sd_rad(&pose, &exact).to_bits(), m.params().observation.sigma_bearing_rad.to_bits());
    // By hand.
    let cov = [[0.01, 0.004], [0.004, 0.09]];
    let l = with(cov, 0.8);
    let (dx, dy) = (4.0 - 0.5, 1.0 + 0.5);
    let r2: f64 = dx * dx + dy * dy;
    let s2 = (cov[0][0] * dy * dy - 2.0 * cov[0][1] * dx * dy + cov[1][1] * dx * dx) / r2;
    let sb = m.params().observation.sigma_bearing_rad;
    let var = sb * sb + s2 / (r2 + s2);
    let (_, beta) = m.observe(&pose, l.position).unwrap();
    let pd = 0.8 * m.params().detection.p_d0 * (-r2 / m.params().detection.sigma_d_m.powi(2)).exp();
    let e = det.bearing_rad - beta;
    let pz = m.class_score_term(&det, ClassId(0)) * (-e * e / (2.0 * var)).exp() / (2.0 * PI * var).sqrt();
    let t = terms(&l);
    assert!((t.detection_prob[0] - pd).abs() < 1e-15, "{} {pd}", t.detection_prob[0]);
    assert!((t.miss[0] - (1.0 - pd)).abs() < 1e-15);
    assert!((t.w(0, 0) - pd * pz).abs() <= 1e-12 * pd * pz, "{} {}", t.w(0, 0), pd * pz);
    assert!((m.detection_probability(&pose, &l) - pd).abs() < 1e-15);
    assert!((m.observation_likelihood(&pose, &l, &det) - pz).abs() <= 1e-12 * pz);
    assert!((m.bearing_sd_rad(&pose, &l) - var.sqrt()).abs() < 1e-15);
    // Still a density over the bearing (the view is wide enough that the tails do not matter).
    let n = 20_000;
    let (lo, hi) = (beta - 1.0, beta + 1.0);
    let integral: f64 = (0..n)
        .map(|k| {
            let b = lo + (k as f64 + 0.5) * (hi - lo) / n as f64;
            m.observation_likelihood(&pose, &l, &Detection { bearing_rad: b, ..det })
        })
        .sum::<f64>()
        * (hi - lo)
        / n as f64;
    assert!((integral / m.class_score_term(&det, ClassId(0)) - 1.0).abs() < 1e-6, "{integral}");
    // Near the camera the widening tends to 1 rad^2 (the first order would blow up).
    let close = Landmark { position: [0.55, -0.45], ..with([[4.0, 0.0], [0.0, 4.0]], 1.0) };
    let var_close = m.bearing_sd_rad(&pose, &close).powi(2) - sb * sb;
    assert!(var_close > 0.99 && var_close < 1.0, "{var_close}");
}

#[test]
fn the_bearing_cut_is_just_beyond_the_floor() {
    for sigma_deg in [0.5, 4.0, 20.0] {
        let mut params = SensorModelParams::default();
        params.observation.sigma_bearing_rad = f64::to_radians(sigma_deg);
        let m = SensorModel::new(params).unwrap();
        for floor in [1e-12, 1e-6, 0.5] {
            let cut = m.bearing_error_beyond(floor);
            for e in [cut, cut * (1.0 + 1e-12), 2.0 * cut] {
                assert!(m.bearing_factor(e) < floor && m.bearing_factor(-e) < floor, "sigma {sigma_deg} deg, {floor}");
            }
            // Within 0.1 % of the exact bound: a cut, not a change of the model.
            assert!(m.bearing_factor(cut * 0.999) > floor, "sigma {sigma_deg} deg, {floor}");
        }
    }
}
