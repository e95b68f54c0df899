//! Unit tests of the filter's resampling, normalisation and recovery.

use super::*;
use crate::map::Landmark;
use crate::model::{ClassId, SensorModelParams};

fn small_filter(n: usize) -> ParticleFilter {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = SemanticMap::new(
        model.classes().to_vec(),
        vec![
            Landmark { id: 0, class: ClassId(0), position: [0.0, 0.0], yaw_rad: 0.0, ..Default::default() },
            Landmark { id: 1, class: ClassId(1), position: [10.0, 10.0], yaw_rad: 0.0, ..Default::default() },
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
    assert!(f.resample_if_needed(&f.weights(), 1.0));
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
    assert!(!f.resample_if_needed(&f.weights(), 80.0));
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
    let far = Initialisation::Local {
        pose: Pose2::new(30.0, -30.0, 0.0),
        max_position_error_m: 1.0,
        max_heading_error_rad: 0.3,
    };
    let mut f = ParticleFilter::new(FilterParams::plain(200), model, map, far).unwrap();
    f.log_weights
        .iter_mut()
        .enumerate()
        .for_each(|(k, w)| *w = if k % 2 == 0 { (1.5f64 / 200.0).ln() } else { (0.5f64 / 200.0).ln() });
    let before = f.log_weights.clone();
    let chair = crate::model::Detection { class: ClassId(1), score: 0.7, bearing_rad: 0.0 };
    let frame = f.model.prepare(&[chair]).unwrap();
    let report = f.step(&RelativeMotion::default(), &frame).unwrap();
    assert!(report.degenerate && report.log_mean_likelihood == f64::NEG_INFINITY);
    assert!(report.estimate.mean.is_finite() && report.estimate.robust.is_finite() && report.estimate.ess.is_finite());
    assert!(f.poses().iter().all(|p| p.is_finite()));
    // The prior's effective sample size (160 of 200) is above the
    // resampling threshold (half), and a frame nothing explains must not
    // change it: no resampling, and the weights stay as they were
    // (renormalised; their sum was 1 already).
    let ess = 1.0 / before.iter().map(|w| (2.0 * w).exp()).sum::<f64>();
    assert!(ess / 200.0 > f.params.resample_threshold, "the test's premise: ESS {ess}");
    assert!(!report.resampled, "a frame nothing explains keeps the prior, which needs no resampling");
    assert_eq!(f.log_weights.len(), before.len());
    assert!(f.log_weights.iter().zip(&before).all(|(a, b)| (a - b).abs() < 1e-12), "the prior weights are kept");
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
    let doors: Vec<Landmark> = (0..5)
        .map(|k| Landmark {
            id: k,
            class: ClassId(0),
            position: [k as f64 * 4.0, 2.0],
            yaw_rad: 0.0,
            ..Default::default()
        })
        .collect();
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
    let err = |p: FilterParams, init: Initialisation| {
        ParticleFilter::new(p, model.clone(), map.clone(), init).unwrap_err().to_string()
    };
    assert!(err(FilterParams::plain(0), Initialisation::Global).contains("particles"));
    assert!(
        err(FilterParams { resample_threshold: 2.0, ..FilterParams::plain(10) }, Initialisation::Global)
            .contains("resample_threshold")
    );
    let bad_local = Initialisation::Local {
        pose: Pose2::new(f64::NAN, 0.0, 0.0),
        max_position_error_m: 1.0,
        max_heading_error_rad: 0.5,
    };
    assert!(err(FilterParams::plain(10), bad_local).contains("local initialisation"));
    let empty = SemanticMap::new(model.classes().to_vec(), vec![]).unwrap();
    assert!(matches!(
        ParticleFilter::new(FilterParams::plain(10), model.clone(), empty, Initialisation::Global),
        Err(FilterError::EmptyMap)
    ));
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

/// A 20 m x 20 m world with 12 objects and one frame of detections seen from `truth`.
fn one_frame_world() -> (SensorModel, SemanticMap, crate::model::PreparedDetections) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let landmarks = (0..12)
        .map(|k| Landmark {
            id: k,
            class: ClassId((k % 2) as usize),
            position: [((k * 7) % 19) as f64 + 0.5, ((k * 11) % 17) as f64 + 1.5],
            yaw_rad: 0.0,
            ..Default::default()
        })
        .collect();
    let map =
        SemanticMap::new(model.classes().to_vec(), landmarks).unwrap().with_bounds([0.0, 0.0], [20.0, 20.0]).unwrap();
    let truth = Pose2::new(6.0, 5.0, 0.6);
    let mut rng = crate::rng::stream(3, 0, Purpose::Simulation, 0);
    let dets = crate::model::sample_detections(&model, map.landmarks(), &truth, &mut rng).unwrap();
    assert!(!dets.is_empty());
    let prepared = model.prepare(&dets).unwrap();
    (model, map, prepared)
}

#[test]
fn detection_driven_resets_keep_the_filter_consistent() {
    // At the first frame of a global start the prior is uniform, so the
    // weighted mean likelihood estimates the evidence `integral u(x) p(Z | x)`
    // whatever part of the cloud is redrawn from the proposal, if (and only
    // if) the redrawn particles carry their importance weights.
    let (model, map, frame) = one_frame_world();
    let n = 200_000;
    let evidence = |params: FilterParams| {
        let mut f =
            ParticleFilter::new(FilterParams { seed: 5, ..params }, model.clone(), map.clone(), Initialisation::Global)
                .unwrap();
        let r = f.step(&RelativeMotion::default(), &frame).unwrap();
        (r.log_mean_likelihood, r.injected, r.from_proposal)
    };
    let (plain, none, _) = evidence(FilterParams::plain(n));
    let mut params = FilterParams::adaptive(n);
    params.proposal.as_mut().unwrap().startup_fraction = 0.5;
    let (mixed, injected, from_proposal) = evidence(params);
    assert!(
        none == 0 && from_proposal && (injected as f64 - 0.5 * n as f64).abs() < 0.01 * n as f64,
        "{injected} redrawn"
    );
    assert!((plain - mixed).abs() < 0.05, "evidence: uniform cloud {plain}, half from the proposal {mixed}");
    // The same draws with the weights of a naive sensor reset (uniform
    // weights) overstate the evidence: the test can tell them apart.
    let mut f =
        ParticleFilter::new(FilterParams { seed: 5, ..params }, model.clone(), map.clone(), Initialisation::Global)
            .unwrap();
    let (mut poses, chosen) = f.predicted(&RelativeMotion::default(), 1, 0.5);
    let mut lw = f.log_weights.clone();
    let (mask, _) = f.reset(1, Purpose::Reset, chosen, 0.5, &mut poses, &mut lw, &frame);
    let naive: Vec<f64> = lw.iter().zip(mask.unwrap()).map(|(w, c)| if c { -(n as f64).ln() } else { *w }).collect();
    (f.poses, f.log_weights) = (poses, naive);
    let (naive_evidence, _) = f.update(&frame).unwrap();
    assert!(naive_evidence - plain > 0.25, "naive resets {naive_evidence} vs {plain}");
}

#[test]
fn the_mapped_area_prior_draws_inside_and_zeroes_outside() {
    let (model, map, frame) = one_frame_world();
    // Two corridors of the 20 m square.
    let map = map
        .with_free_space(vec![
            vec![[0.0, 0.0], [20.0, 0.0], [20.0, 3.0], [0.0, 3.0]],
            vec![[0.0, 0.0], [3.0, 0.0], [3.0, 20.0], [0.0, 20.0]],
        ])
        .unwrap();
    let mut f = ParticleFilter::new(
        FilterParams { seed: 2, ..FilterParams::adaptive(4000) },
        model.clone(),
        map.clone(),
        Initialisation::Global,
    )
    .unwrap();
    assert!(f.poses().iter().all(|p| map.in_mapped_area([p.x, p.y])), "the initial cloud is drawn inside");
    assert!((f.area().area_m2() - 111.0).abs() < 1.0, "{}", f.area().area_m2());
    for k in (0..4000).step_by(2) {
        f.poses[k] = Pose2::new(10.0, 10.0, 0.0); // outside both corridors
    }
    let mut outside_weight = f64::NAN;
    f.step_observed(&RelativeMotion::default(), &frame, |poses, lw| {
        outside_weight =
            poses.iter().zip(lw).filter(|(p, _)| !map.in_mapped_area([p.x, p.y])).map(|(_, w)| w.exp()).sum();
    })
    .unwrap();
    assert_eq!(outside_weight, 0.0);
    // Without the prior the same particles keep their weight.
    let mut g = ParticleFilter::new(
        FilterParams { seed: 2, ..FilterParams::plain(4000) },
        model,
        map.clone(),
        Initialisation::Global,
    )
    .unwrap();
    g.poses.iter_mut().for_each(|p| *p = Pose2::new(10.0, 10.0, p.theta));
    let (_, degenerate) = g.update(&frame).unwrap();
    assert!(!degenerate);
}

#[test]
fn a_tempered_search_weights_by_a_power_of_the_likelihood_until_the_first_convergence() {
    let (model, map, frame) = one_frame_world();
    let beta = 0.5;
    // Never resample, so the weights after the step are the update's.
    let params =
        FilterParams { seed: 4, resample_threshold: 0.0, search_tempering: Some(beta), ..FilterParams::plain(500) };
    let run = |init: Initialisation, converged_before: bool| {
        let mut f = ParticleFilter::new(params, model.clone(), map.clone(), init).unwrap();
        if converged_before {
            // Three frames of a concentrated cloud that fits: the tracker reports convergence.
            let tight = Estimate {
                mean: Pose2::default(),
                covariance: nalgebra::Matrix3::zeros(),
                robust: Pose2::default(),
                pose: Pose2::default(),
                cluster_weight: 1.0,
                ess: 1.0,
            };
            for _ in 0..3 {
                f.tracker.observe(&f.params.status, Some(0.0), None, &tight);
            }
            assert!(f.tracker.has_converged());
        }
        // A non-uniform prior: tempering must not touch it.
        let raw: Vec<f64> = (0..500).map(|k| 1.0 + (k % 5) as f64).collect();
        let total: f64 = raw.iter().sum();
        f.log_weights = raw.iter().map(|w| (w / total).ln()).collect();
        let prior = f.log_weights.clone();
        let r = f.step(&RelativeMotion::default(), &frame).unwrap();
        assert!(!r.resampled && !r.degenerate);
        // The likelihoods of the moved particles, recomputed.
        let lls = f.likelihoods(&f.poses, &frame).unwrap();
        let evidence = log_sum_exp(&prior.iter().zip(&lls).map(|(w, l)| w + l).collect::<Vec<_>>());
        assert!(
            (r.log_mean_likelihood - evidence).abs() < 1e-9,
            "the reported evidence is untempered: {} vs {evidence}",
            r.log_mean_likelihood
        );
        let spread =
            lls.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - lls.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(spread > 1.0, "the frame must tell the particles apart ({spread} nats)");
        let weights_with = |b: f64| {
            let raw: Vec<f64> = prior.iter().zip(&lls).map(|(w, l)| w + b * l).collect();
            let norm = log_sum_exp(&raw);
            raw.into_iter().map(|x| x - norm).collect::<Vec<f64>>()
        };
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        (r.tempering, close(&f.log_weights, &weights_with(beta)), close(&f.log_weights, &weights_with(1.0)))
    };
    assert_eq!(run(Initialisation::Global, false), (beta, true, false), "a global start searching: p(Z | x)^beta");
    assert_eq!(
        run(Initialisation::Global, true),
        (1.0, false, true),
        "after the first convergence: the full likelihood"
    );
    assert_eq!(
        run(Initialisation::local(Pose2::new(6.0, 5.0, 0.6)), false),
        (1.0, false, true),
        "a local start is not a search"
    );
    // The measurement update alone is never tempered.
    let mut g = ParticleFilter::new(params, model.clone(), map.clone(), Initialisation::Global).unwrap();
    let lls = g.likelihoods(&g.poses, &frame).unwrap();
    g.update(&frame).unwrap();
    let norm = log_sum_exp(&lls);
    assert!(g.log_weights.iter().zip(&lls).all(|(w, l)| (w - (l - norm)).abs() < 1e-9));
    assert!(
        ParticleFilter::new(
            FilterParams { search_tempering: Some(0.0), ..params },
            model.clone(),
            map.clone(),
            Initialisation::Global
        )
        .is_err()
    );
    assert!(
        ParticleFilter::new(FilterParams { search_tempering: Some(1.5), ..params }, model, map, Initialisation::Global)
            .is_err()
    );
}

#[test]
fn the_reference_is_the_plain_filter_but_for_its_noise_estimate_and_exact_likelihood() {
    let (plain, reference) = (FilterParams::plain(5000), FilterParams::reference(5000));
    assert_eq!(
        FilterParams {
            motion_noise: plain.motion_noise,
            estimate: plain.estimate,
            likelihood: plain.likelihood,
            map_exact: plain.map_exact,
            ..reference
        },
        plain
    );
    assert!(reference.map_exact && !plain.map_exact);
    assert_eq!(reference.estimate, crate::filter::PointEstimate::Mean);
    assert_eq!(
        reference.motion_noise,
        crate::motion::MotionNoise::DistanceHeading(crate::motion::DistanceHeadingNoise::REFERENCE)
    );
    // The default tracks with the same noise and searches with Table 5.6's.
    let adaptive = FilterParams::adaptive(20_000);
    assert_eq!(adaptive.motion_noise, reference.motion_noise);
    assert_eq!(
        adaptive.search_motion_noise,
        Some(crate::motion::MotionNoise::RotTransRot(crate::motion::OdometryNoise::default()))
    );
}

/// Every estimate, mean likelihood and final weight of two short runs of the
/// Fig. 4 world, as one CRC-32: the default filter (the set likelihood's
/// dynamic programme) and the plain one through the permanent
/// (`theorem1-ryser`). One digest on every kernel, thread count and
/// architecture: the filter's `exp`, `sin_cos` and `atan2` are
/// `crate::math`'s (IEEE arithmetic only), and it calls no `hypot` (glibc's
/// rounds differently on x86-64 and aarch64); what it still takes from libm
/// (`ln`, `ln_1p`, `exp_m1`, and `exp` / `ln` in `rand_distr`'s normal
/// tails) gives the same bits on both (docs/performance.md, "The same
/// result on every kernel"). `scripts/test` runs this on x86-64 and, under
/// qemu, on aarch64 with the NEON and the portable kernel. Another glibc may
/// still round one of those libm calls differently, and then this test says
/// so. A change that moves any bit of a result changes the digest; record
/// the new value then (and say so: results change).
#[test]
fn short_runs_give_the_committed_bits_on_every_cpu() {
    use crate::likelihood::LikelihoodMethod;
    use crate::motion::DiffDriveParams;
    use crate::sim::{SimParams, random_map, simulate, square_tour};
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = random_map(model.classes(), 45, 25.0, 3).unwrap();
    let run =
        simulate(&model, &map, Pose2::new(3.0, 3.0, 0.0), &square_tour(25.0), 3, 40, &SimParams::default(), 3).unwrap();
    let frames = run.frames(DiffDriveParams::default()).unwrap();
    let mut theorem1 = FilterParams { seed: 5, ..FilterParams::plain(300) };
    theorem1.likelihood.method = LikelihoodMethod::Theorem1Ryser;
    let mut digest = crc32fast::Hasher::new();
    // SEMLOC_DIGEST_DUMP=FILE: every value hashed, one per line, to compare two CPUs.
    let mut dump = String::new();
    for (params, frames) in
        [(FilterParams { seed: 5, ..FilterParams::adaptive(1500) }, &frames[..]), (theorem1, &frames[..15])]
    {
        let mut filter = ParticleFilter::new(params, model.clone(), run.map.clone(), Initialisation::Global).unwrap();
        for f in frames {
            let report = filter.step(&f.motion, &model.prepare(&f.detections).unwrap()).unwrap();
            let e = report.estimate.pose;
            for x in [e.x, e.y, e.theta, report.log_mean_likelihood] {
                digest.update(&x.to_bits().to_le_bytes());
                dump.push_str(&format!("{x:e}\n"));
            }
        }
        for w in filter.log_weights() {
            digest.update(&w.to_bits().to_le_bytes());
        }
    }
    if let Some(path) = std::env::var_os("SEMLOC_DIGEST_DUMP") {
        std::fs::write(path, dump).unwrap();
    }
    let digest = digest.finalize();
    let committed: u32 = 0x8ca9_3e17;
    assert_eq!(
        digest,
        committed,
        "a result moved in its last bits (or libm rounds differently here: see above): digest {digest:#010x} on {} ({})",
        std::env::consts::ARCH,
        crate::permanent::Kernel::best()
    );
}
