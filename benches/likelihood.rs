//! Criterion benchmarks of the set likelihood, eq. (8).
//!
//! - `set_likelihood/{method}/{n}x{m}`: the combinatorial sum alone, for
//!   (n, m) in {(4,4), (8,8), (12,10), (20,10)} and every method
//!   (`theorem1-ryser` only where n + m <= 24), on instances drawn from the
//!   paper's model: n objects in the field of view, detections of about
//!   80 % of them plus clutter, evaluated at a pose near the true one.
//! - `filter_instance/{n}x{m}`: `Auto` as the particle filter calls it,
//!   model terms included (field-of-view test, eq. (2)-(3) for every pair),
//!   cycling over 64 poses scattered around the truth like particles.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng, rngs::StdRng};
use semloc::geometry::Pose2;
use semloc::likelihood::{LikelihoodConfig, LikelihoodMethod, Scratch, log_likelihood, set_log_likelihood};
use semloc::map::Landmark;
use semloc::model::{AssociationTerms, ClassId, Detection, PreparedDetections, SensorModel, SensorModelParams};
use std::hint::black_box;
use std::time::Duration;

/// `n` landmarks inside the field of view of the origin pose and `m` detections.
fn instance(model: &SensorModel, rng: &mut StdRng, n: usize, m: usize) -> (Vec<Landmark>, PreparedDetections) {
    let alpha = model.half_fov_rad() * 0.95;
    let landmarks: Vec<Landmark> = (0..n)
        .map(|id| {
            let (r, b): (f64, f64) = (rng.random_range(1.0..9.5), rng.random_range(-alpha..alpha));
            Landmark {
                id: id as u32,
                class: ClassId(rng.random_range(0..2)),
                position: [r * b.cos(), r * b.sin()],
                yaw_rad: 0.0,
                ..Default::default()
            }
        })
        .collect();
    let true_dets = ((n.min(m) as f64) * 0.8).round() as usize;
    let sigma = model.params().observation.sigma_bearing_rad;
    let dets: Vec<Detection> = (0..m)
        .map(|j| {
            if j < true_dets {
                let l = &landmarks[j];
                let b = l.position[1].atan2(l.position[0]) + rng.random_range(-sigma..sigma);
                Detection { class: l.class, score: rng.random_range(0.4..1.0), bearing_rad: b.clamp(-alpha, alpha) }
            } else {
                Detection {
                    class: ClassId(rng.random_range(0..2)),
                    score: rng.random_range(0.0..0.6),
                    bearing_rad: rng.random_range(-alpha..alpha),
                }
            }
        })
        .collect();
    (landmarks, model.prepare(&dets).unwrap())
}

fn particle_poses(rng: &mut StdRng) -> Vec<Pose2> {
    (0..64)
        .map(|_| Pose2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.05..0.05)))
        .collect()
}

fn bench_methods(c: &mut Criterion) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    let mut group = c.benchmark_group("set_likelihood");
    for (n, m) in [(4usize, 4usize), (8, 8), (12, 10), (20, 10)] {
        let (landmarks, frame) = instance(&model, &mut rng, n, m);
        let mut terms = AssociationTerms::default();
        model.association_terms(&Pose2::new(0.1, -0.1, 0.02), &landmarks, &frame, &mut terms).unwrap();
        assert_eq!(terms.n(), n);
        for method in LikelihoodMethod::ALL {
            if method == LikelihoodMethod::Theorem1Ryser && n + m > 24 {
                continue;
            }
            if n + m >= 20 {
                group.sample_size(10).measurement_time(Duration::from_secs(3));
            } else {
                group.sample_size(50).measurement_time(Duration::from_secs(2));
            }
            let cfg = LikelihoodConfig::with_method(method);
            let mut scratch = Scratch::default();
            group.bench_function(BenchmarkId::new(method.name(), format!("{n}x{m}")), |b| {
                b.iter(|| log_likelihood(black_box(&terms), &cfg, &mut scratch).unwrap().log_likelihood)
            });
        }
    }
    group.finish();
}

fn bench_filter_instances(c: &mut Criterion) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let mut rng = StdRng::seed_from_u64(4);
    let mut group = c.benchmark_group("filter_instance");
    group.sample_size(50).measurement_time(Duration::from_secs(2));
    for (n, m) in [(3usize, 3usize), (6, 6)] {
        let (landmarks, frame) = instance(&model, &mut rng, n, m);
        let poses = particle_poses(&mut rng);
        let cfg = LikelihoodConfig::default();
        let mut scratch = Scratch::default();
        let mut k = 0;
        group.bench_function(BenchmarkId::new("auto", format!("{n}x{m}")), |b| {
            b.iter(|| {
                k = (k + 1) % poses.len();
                set_log_likelihood(&model, black_box(&poses[k]), &landmarks, &frame, &cfg, &mut scratch)
                    .unwrap()
                    .log_likelihood
            })
        });
        let cfg = LikelihoodConfig::with_method(LikelihoodMethod::Theorem1Ryser);
        group.bench_function(BenchmarkId::new("theorem1-ryser", format!("{n}x{m}")), |b| {
            b.iter(|| {
                k = (k + 1) % poses.len();
                set_log_likelihood(&model, black_box(&poses[k]), &landmarks, &frame, &cfg, &mut scratch)
                    .unwrap()
                    .log_likelihood
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_methods, bench_filter_instances);
criterion_main!(benches);
