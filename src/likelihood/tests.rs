//! Checks of every method against the explicit enumeration of eq. (8).

use rand::{Rng, SeedableRng, rngs::StdRng};

use super::reference::{brute_force_log_likelihood, brute_force_marginals};
use super::*;
use crate::model::{ClassId, Detection, SensorModelParams};

/// Random factors: `p_d` in (0.05, 0.95), clutter intensity in (0.05, 2),
/// `p_z` log-uniform over `10^[-decades, 1]` (bearing terms many sigma away
/// are around 1e-120 in the real model).
fn random_terms(rng: &mut StdRng, n: usize, m: usize, decades: f64) -> AssociationTerms {
    let pd: Vec<f64> = (0..n).map(|_| rng.random_range(0.05..0.95)).collect();
    let clutter: Vec<f64> = (0..m).map(|_| rng.random_range(0.05..2.0)).collect();
    let pz: Vec<f64> = (0..n * m).map(|_| 10f64.powf(rng.random_range(-decades..1.0))).collect();
    AssociationTerms::from_parts(&pd, &clutter, &pz, rng.random_range(0.1..4.0))
}

fn eval(terms: &AssociationTerms, method: LikelihoodMethod) -> Result<SetLikelihood, LikelihoodError> {
    log_likelihood(terms, &LikelihoodConfig::with_method(method), &mut Scratch::default())
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a == b) || (a - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn exact_and_theorem1_match_brute_force_for_n_m_up_to_6() {
    let mut rng = StdRng::seed_from_u64(10);
    for n in 0..=6 {
        for m in 0..=6 {
            for rep in 0..6 {
                let decades = [1.0, 5.0, 120.0][rep % 3];
                let t = random_terms(&mut rng, n, m, decades);
                let brute = brute_force_log_likelihood(&t);
                for method in [LikelihoodMethod::Exact, LikelihoodMethod::Theorem1Ryser, LikelihoodMethod::Auto] {
                    let got = eval(&t, method).unwrap().log_likelihood;
                    assert!(close(got, brute, 1e-9), "{method} n={n} m={m} rep={rep}: {got} vs brute {brute}");
                }
            }
        }
    }
}

#[test]
fn special_cases_are_eq5_and_eq7() {
    let mut rng = StdRng::seed_from_u64(11);
    let t = random_terms(&mut rng, 0, 4, 3.0);
    let eq5 = -t.lambda + t.clutter.iter().map(|c| c.ln()).sum::<f64>();
    let t7 = random_terms(&mut rng, 5, 0, 3.0);
    let eq7 = -t7.lambda + t7.miss.iter().map(|u| u.ln()).sum::<f64>();
    let empty = random_terms(&mut rng, 0, 0, 1.0);
    for method in LikelihoodMethod::ALL {
        assert!(close(eval(&t, method).unwrap().log_likelihood, eq5, 1e-12), "{method} eq. (5)");
        assert!(close(eval(&t7, method).unwrap().log_likelihood, eq7, 1e-12), "{method} eq. (7)");
        assert!(close(eval(&empty, method).unwrap().log_likelihood, -empty.lambda, 1e-15), "{method} empty");
    }
}

#[test]
fn exact_handles_lambda_zero_and_pd_one() {
    let mut rng = StdRng::seed_from_u64(12);
    for n in 0..=5 {
        for m in 0..=5 {
            // lambda = 0: every detection must come from an object; m > n gives exactly zero.
            let mut t = random_terms(&mut rng, n, m, 4.0);
            t.lambda = 0.0;
            t.clutter.iter_mut().for_each(|c| *c = 0.0);
            let brute = brute_force_log_likelihood(&t);
            let got = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
            if m > n {
                assert_eq!(got, f64::NEG_INFINITY, "n={n} m={m}");
                assert_eq!(brute, f64::NEG_INFINITY);
            } else {
                assert!(close(got, brute, 1e-9), "lambda=0 n={n} m={m}: {got} vs {brute}");
            }
            for method in [LikelihoodMethod::Auto, LikelihoodMethod::Gated, LikelihoodMethod::Approximate] {
                let other = eval(&t, method).unwrap().log_likelihood;
                assert!(close(other, brute, 1e-9), "{method} lambda=0 n={n} m={m}");
            }
            if m > 0 {
                assert!(matches!(
                    eval(&t, LikelihoodMethod::Theorem1Ryser),
                    Err(LikelihoodError::Theorem1Undefined(_))
                ));
            }
            // p_d = 1 for the first object: it must be matched.
            if n > 0 {
                let mut t = random_terms(&mut rng, n, m, 4.0);
                t.detection_prob[0] = 1.0;
                t.miss[0] = 0.0;
                let brute = brute_force_log_likelihood(&t);
                let got = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
                assert!(close(got, brute, 1e-9), "pd=1 n={n} m={m}: {got} vs {brute}");
                if m == 0 {
                    assert_eq!(got, f64::NEG_INFINITY);
                }
                assert!(eval(&t, LikelihoodMethod::Theorem1Ryser).is_err());
            }
        }
    }
}

#[test]
fn gated_stays_within_the_bound_it_reports() {
    let mut rng = StdRng::seed_from_u64(13);
    let mut dropped_somewhere = 0;
    for n in 1..=10 {
        for m in 1..=10 {
            let t = random_terms(&mut rng, n, m, 14.0);
            let exact = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
            for cap in [1e-9, 1e-3, 0.1] {
                let cfg = LikelihoodConfig { gate_cap: cap, ..LikelihoodConfig::with_method(LikelihoodMethod::Gated) };
                let g = log_likelihood(&t, &cfg, &mut Scratch::default()).unwrap();
                assert!(g.relative_error_bound <= cap, "bound {} over cap {cap}", g.relative_error_bound);
                // Dropping edges only removes non-negative terms.
                assert!(g.log_likelihood <= exact + 1e-12 * exact.abs().max(1.0));
                let err = exact - g.log_likelihood;
                assert!(
                    err <= g.log_error_bound() + 1e-11 * exact.abs().max(1.0),
                    "n={n} m={m} cap={cap}: error {err} > bound {}",
                    g.log_error_bound()
                );
                if g.relative_error_bound > 0.0 {
                    dropped_somewhere += 1;
                }
            }
        }
    }
    assert!(dropped_somewhere > 100, "the test must exercise gating ({dropped_somewhere})");
}

#[test]
fn components_factorise_exactly() {
    // Two far-apart groups: with no edges between them the gated sum is exact.
    let mut rng = StdRng::seed_from_u64(14);
    let (n, m) = (7, 6);
    let mut t = random_terms(&mut rng, n, m, 1.0);
    for i in 0..n {
        for j in 0..m {
            if (i < 3) != (j < 2) {
                t.weight[i * m + j] = 0.0;
            }
        }
    }
    let exact = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
    let g = eval(&t, LikelihoodMethod::Gated).unwrap();
    assert_eq!(g.components, 2);
    assert_eq!(g.relative_error_bound, 0.0);
    assert!(close(g.log_likelihood, exact, 1e-12));
    assert!(close(g.log_likelihood, brute_force_log_likelihood(&t), 1e-9));
}

/// Q log-uniform over [1e-3, 1e2], a third pruned: like gated filter components.
fn random_q_terms(rng: &mut StdRng, n: usize, m: usize) -> AssociationTerms {
    let pd: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..0.9)).collect();
    let clutter: Vec<f64> = (0..m).map(|_| rng.random_range(0.1..1.0)).collect();
    let mut pz = vec![0.0; n * m];
    for i in 0..n {
        for j in 0..m {
            if rng.random_range(0.0..1.0) < 1.0 / 3.0 {
                continue;
            }
            let q = 10f64.powf(rng.random_range(-3.0..2.0));
            pz[i * m + j] = q * (1.0 - pd[i]) * clutter[j] / pd[i];
        }
    }
    AssociationTerms::from_parts(&pd, &clutter, &pz, 1.0)
}

#[test]
fn bethe_error_on_random_instances() {
    let mut rng = StdRng::seed_from_u64(15);
    let mut worst: f64 = 0.0;
    let mut worst_marginal: f64 = 0.0;
    let cfg = LikelihoodConfig { gate_cap: 0.0, ..LikelihoodConfig::with_method(LikelihoodMethod::Approximate) };
    for size in 1usize..=12 {
        for _ in 0..200 {
            let (n, m) = (size, rng.random_range(size.saturating_sub(2).max(1)..=size + 2));
            let t = random_q_terms(&mut rng, n, m);
            let exact = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
            let mut s = Scratch::default();
            let approx = log_likelihood(&t, &cfg, &mut s).unwrap();
            let err = exact - approx.log_likelihood;
            assert!(err >= -1e-9, "Bethe above exact by {} at n={n} m={m}", -err);
            worst = worst.max(err);
            if size <= 8 {
                let em =
                    association_marginals(&t, &LikelihoodConfig::with_method(LikelihoodMethod::Exact), &mut s).unwrap();
                let am = association_marginals(&t, &cfg, &mut s).unwrap();
                for (a, b) in em.assoc.iter().zip(&am.assoc) {
                    worst_marginal = worst_marginal.max((a - b).abs());
                }
            }
        }
    }
    eprintln!("Bethe: worst ln Z - ln Z_B = {worst:.4}, worst marginal error {worst_marginal:.4}");
    assert!(worst <= BETHE_DOCUMENTED_MAX_LOG_ERROR, "worst Bethe error {worst} above the documented bound");
    assert!(worst_marginal <= 0.25, "worst Bethe marginal error {worst_marginal}");
}

#[test]
fn auto_approximates_only_over_budget_and_stays_within_documented_error() {
    let mut rng = StdRng::seed_from_u64(16);
    let cfg = LikelihoodConfig { exact_max_min_side: 5, ..LikelihoodConfig::default() };
    let mut approximated = 0;
    for _ in 0..40 {
        let t = random_q_terms(&mut rng, 12, 12);
        let exact = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
        let auto = log_likelihood(&t, &cfg, &mut Scratch::default()).unwrap();
        approximated += auto.approximate_components;
        let err = (exact - auto.log_likelihood).abs();
        assert!(err <= BETHE_DOCUMENTED_MAX_LOG_ERROR + auto.log_error_bound());
        let full = eval(&t, LikelihoodMethod::Auto).unwrap();
        assert_eq!(full.approximate_components, 0, "12 is within the default budget");
        assert!(close(full.log_likelihood, exact, 1e-9));
    }
    assert!(approximated > 0);
}

fn check_marginals_sum(mg: &AssociationMarginals) {
    let (n, m) = (mg.objects.len(), mg.detections);
    for i in 0..n {
        let s: f64 = (0..m).map(|j| mg.p(i, j)).sum::<f64>() + mg.missed[i];
        assert!((s - 1.0).abs() < 1e-9, "row {i} sums to {s}");
    }
    for j in 0..m {
        let s: f64 = (0..n).map(|i| mg.p(i, j)).sum::<f64>() + mg.clutter[j];
        assert!((s - 1.0).abs() < 1e-9, "column {j} sums to {s}");
    }
}

#[test]
fn marginals_sum_to_one_and_match_brute_force() {
    let mut rng = StdRng::seed_from_u64(17);
    for n in 0..=6 {
        for m in 0..=6 {
            for rep in 0..3 {
                let t = random_terms(&mut rng, n, m, [1.0, 6.0, 30.0][rep]);
                let brute = brute_force_marginals(&t);
                for method in [LikelihoodMethod::Exact, LikelihoodMethod::Gated, LikelihoodMethod::Auto] {
                    let mg = association_marginals(&t, &LikelihoodConfig::with_method(method), &mut Scratch::default())
                        .unwrap();
                    check_marginals_sum(&mg);
                    for k in 0..n * m {
                        assert!((mg.assoc[k] - brute.assoc[k]).abs() < 1e-9, "{method} n={n} m={m} assoc[{k}]");
                    }
                    for j in 0..m {
                        assert!((mg.clutter[j] - brute.clutter[j]).abs() < 1e-9, "{method} clutter[{j}]");
                    }
                    for i in 0..n {
                        assert!((mg.missed[i] - brute.missed[i]).abs() < 1e-9, "{method} missed[{i}]");
                    }
                }
            }
        }
    }
}

#[test]
fn marginals_with_pd_one_and_lambda_zero() {
    let mut rng = StdRng::seed_from_u64(18);
    let mut t = random_terms(&mut rng, 4, 3, 3.0);
    t.detection_prob[1] = 1.0;
    t.miss[1] = 0.0;
    let brute = brute_force_marginals(&t);
    let mg = association_marginals(&t, &LikelihoodConfig::default(), &mut Scratch::default()).unwrap();
    check_marginals_sum(&mg);
    assert_eq!(mg.missed[1], 0.0);
    for k in 0..12 {
        assert!((mg.assoc[k] - brute.assoc[k]).abs() < 1e-9);
    }
    t.lambda = 0.0;
    t.clutter.iter_mut().for_each(|c| *c = 0.0);
    let brute = brute_force_marginals(&t);
    let mg = association_marginals(&t, &LikelihoodConfig::default(), &mut Scratch::default()).unwrap();
    check_marginals_sum(&mg);
    assert!(mg.clutter.iter().all(|&c| c.abs() < 1e-12));
    for k in 0..12 {
        assert!((mg.assoc[k] - brute.assoc[k]).abs() < 1e-9);
    }
    for i in 0..4 {
        assert!((mg.missed[i] - brute.missed[i]).abs() < 1e-9);
    }
    // Both at once: p_d = 1 and lambda = 0, the likelihood against brute force.
    let exact = eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood;
    assert!(close(exact, brute_force_log_likelihood(&t), 1e-9));
}

#[test]
fn marginals_of_an_impossible_set_are_an_error() {
    // Two objects with p_d = 1, one detection, no clutter: some object must go unexplained.
    let t = AssociationTerms::from_parts(&[1.0, 1.0], &[0.0], &[0.5, 0.5], 0.0);
    assert_eq!(eval(&t, LikelihoodMethod::Exact).unwrap().log_likelihood, f64::NEG_INFINITY);
    assert_eq!(brute_force_log_likelihood(&t), f64::NEG_INFINITY);
    let e = association_marginals(&t, &LikelihoodConfig::default(), &mut Scratch::default()).unwrap_err();
    assert!(e.to_string().contains("exactly zero"), "{e}");
}

#[test]
fn extreme_magnitudes_neither_overflow_nor_underflow() {
    // Column maxima far apart (1e149 and 1e200): the scale product must not overflow.
    let t = AssociationTerms::from_parts(&[0.5], &[1e149, 1e200], &[1e140, 1e190], 1.0);
    for method in
        [LikelihoodMethod::Exact, LikelihoodMethod::Auto, LikelihoodMethod::Gated, LikelihoodMethod::Theorem1Ryser]
    {
        let got = eval(&t, method).unwrap().log_likelihood;
        assert!(close(got, brute_force_log_likelihood(&t), 1e-9), "{method}: {got}");
    }
    // p_d = 1 everywhere, one strong column, the rest 1e-110: the DP states shrink
    // by ~1e-110 per object and must be rescaled every step.
    let (n, m) = (5, 5);
    let pz: Vec<f64> = (0..n * m).map(|k| if k % m == 0 { 1.0 } else { 1e-110 }).collect();
    let mut t = AssociationTerms::from_parts(&vec![1.0; n], &vec![0.3; m], &pz, 2.0);
    t.miss.iter_mut().for_each(|u| *u = 0.0);
    let brute = brute_force_log_likelihood(&t);
    assert!(brute.is_finite() && brute < -900.0, "{brute}");
    for method in [LikelihoodMethod::Exact, LikelihoodMethod::Auto, LikelihoodMethod::Gated] {
        let got = eval(&t, method).unwrap().log_likelihood;
        assert!(close(got, brute, 1e-9), "{method}: {got} vs {brute}");
    }
    // Miss 1e-16 with a tiny clutter weight: Q overflows its product form but not its quotient.
    let t = AssociationTerms::from_parts(&[1.0 - 1e-16, 0.5], &[1e-290, 0.5], &[1e-3, 1e-3, 0.2, 0.1], 1.0);
    let brute = brute_force_log_likelihood(&t);
    for method in LikelihoodMethod::ALL {
        match eval(&t, method) {
            Ok(r) => assert!(!r.log_likelihood.is_nan(), "{method} gave NaN"),
            Err(e) => assert_eq!(method, LikelihoodMethod::Theorem1Ryser, "{method}: {e}"),
        }
    }
    assert!(close(eval(&t, LikelihoodMethod::Auto).unwrap().log_likelihood, brute, 1e-9));
}

#[test]
fn rejects_nan_and_negative_terms() {
    let mut rng = StdRng::seed_from_u64(19);
    let mut t = random_terms(&mut rng, 3, 3, 2.0);
    t.weight[4] = f64::NAN;
    let e = eval(&t, LikelihoodMethod::Auto).unwrap_err().to_string();
    assert!(e.contains("weight[4] = NaN"), "{e}");
    let mut t = random_terms(&mut rng, 3, 3, 2.0);
    t.clutter[1] = -1.0;
    assert!(eval(&t, LikelihoodMethod::Exact).unwrap_err().to_string().contains("clutter[1]"));
    let mut t = random_terms(&mut rng, 3, 3, 2.0);
    t.miss[0] = f64::INFINITY;
    assert!(eval(&t, LikelihoodMethod::Gated).is_err());
    let mut t = random_terms(&mut rng, 3, 3, 2.0);
    t.lambda = f64::NAN;
    assert!(eval(&t, LikelihoodMethod::Gated).is_err());
    let bad = LikelihoodConfig { gate_cap: 2.0, ..LikelihoodConfig::default() };
    assert!(log_likelihood(&t, &bad, &mut Scratch::default()).is_err());
    assert!("ryser".parse::<LikelihoodMethod>().is_err());
    assert_eq!("theorem1-ryser".parse::<LikelihoodMethod>().unwrap(), LikelihoodMethod::Theorem1Ryser);
}

/// Random realistic instances from the paper's model: poses in a 25 m square
/// with 45 landmarks, detections simulated from the visible ones plus clutter.
#[test]
fn model_instances_agree_across_methods() {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let mut rng = StdRng::seed_from_u64(20);
    let landmarks: Vec<Landmark> = (0..45)
        .map(|id| Landmark {
            id,
            class: ClassId(rng.random_range(0..2)),
            position: [rng.random_range(0.0..25.0), rng.random_range(0.0..25.0)],
            yaw_rad: 0.0,
            ..Default::default()
        })
        .collect();
    let mut scratch = Scratch::default();
    let mut checked = 0;
    for _ in 0..300 {
        let pose = Pose2::new(rng.random_range(0.0..25.0), rng.random_range(0.0..25.0), rng.random_range(-3.1..3.1));
        let dets: Vec<Detection> = (0..rng.random_range(0..6))
            .map(|_| Detection {
                class: ClassId(rng.random_range(0..2)),
                score: rng.random_range(0.0..1.0),
                bearing_rad: rng.random_range(-0.8..0.8),
            })
            .collect();
        let frame = model.prepare(&dets).unwrap();
        model.association_terms(&pose, &landmarks, &frame, &mut scratch.terms).unwrap();
        if scratch.terms.n() > 7 {
            continue;
        }
        checked += 1;
        let brute = brute_force_log_likelihood(&scratch.terms);
        for method in LikelihoodMethod::ALL {
            let cfg = LikelihoodConfig::with_method(method);
            let got = set_log_likelihood(&model, &pose, &landmarks, &frame, &cfg, &mut scratch).unwrap();
            // Exact methods: relative 1e-9; Bethe: its documented absolute bound in nats.
            let tol = if method == LikelihoodMethod::Approximate {
                BETHE_DOCUMENTED_MAX_LOG_ERROR
            } else {
                1e-9 * brute.abs().max(1.0)
            };
            let slack = got.log_error_bound();
            assert!((got.log_likelihood - brute).abs() <= tol + slack, "{method}: {} vs {brute}", got.log_likelihood);
        }
    }
    assert!(checked > 200);
    let nan_pose = Pose2::new(f64::NAN, 0.0, 0.0);
    let frame = model.prepare(&[]).unwrap();
    assert!(
        set_log_likelihood(&model, &nan_pose, &landmarks, &frame, &LikelihoodConfig::default(), &mut scratch).is_err()
    );
}

#[test]
fn mld_assigns_each_detection_its_best_object_and_agrees_with_its_likelihood() {
    // p_z rows are objects: detection 0 is best explained by object 1, detection 1 by object 0.
    let pz = [0.1, 0.5, 0.3, 0.2];
    let terms = AssociationTerms::from_parts(&[0.9, 0.2], &[0.4, 0.4], &pz, 1.0);
    let a = mld_assignment(&terms);
    assert_eq!((a.p(1, 0), a.p(0, 1), a.p(0, 0), a.p(1, 1)), (1.0, 1.0, 0.0, 0.0));
    assert_eq!(a.clutter, vec![0.0, 0.0]);
    assert_eq!(a.missed, vec![0.0, 0.0]);
    assert!((mld_log_likelihood(&terms) - (0.3f64 * 0.5).ln()).abs() < 1e-12);
    // Both detections on object 0: object 1 is missed; nothing detectable: clutter.
    let terms = AssociationTerms::from_parts(&[0.5, 0.5], &[1.0, 1.0], &[0.9, 0.8, 0.1, 0.1], 1.0);
    assert_eq!(mld_assignment(&terms).missed, vec![0.0, 1.0]);
    let none = AssociationTerms::from_parts(&[], &[0.7], &[], 1.0);
    assert_eq!(mld_assignment(&none).clutter, vec![1.0]);
    assert!((mld_log_likelihood(&none) - 0.7f64.ln()).abs() < 1e-12);
}
