//! Criterion benchmark of one filter step (predict + update + resample) in
//! the paper's Fig. 4 world (25 m x 25 m, 45 objects, 2 classes, clutter 2),
//! for 1K, 5K, 20K and 100K particles started around the true pose (local
//! initialisation, the paper's 1 m / 30 deg), RFS
//! association with the default `Auto` likelihood. Each iteration is one
//! camera frame of a simulated run (cycling over 50 frames).
//!
//! Steps run on a worker of a rayon pool, as in `semloc`.
//!
//! `filter_step_presets` compares the paper's plain filter with semloc's
//! default (`adaptive`, KLD off so the particle count is equal) at 5K and
//! 20K particles in three regimes:
//! - `tracking`: a local start in the world of map seed 3, where the filter
//!   stays converged (the predictive check runs every frame);
//! - `diverging`: a local start in the world of map seed 1 (the world of
//!   `filter_step`), where every filter drifts off at the tour's second
//!   corner (1-6 m) and the default reports itself lost for about 35 of
//!   the 50 frames, redrawing 30% of its cloud from the proposal each frame;
//! - `searching`: a global start in the seed-1 world, the proposal
//!   redrawing a tenth of the cloud every frame.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use semloc::filter::{FilterParams, Initialisation, ParticleFilter, Technique};
use semloc::geometry::Pose2;
use semloc::model::{PreparedDetections, SensorModel, SensorModelParams};
use semloc::motion::{DiffDriveParams, RelativeMotion};
use semloc::sim::{SimParams, random_map, simulate, square_tour};
use std::time::Duration;

/// The map of `seed` and a 50-frame run through it.
fn frames(
    model: &SensorModel,
    seed: u64,
) -> (semloc::map::SemanticMap, Vec<(RelativeMotion, PreparedDetections)>, Pose2) {
    let map = random_map(model.classes(), 45, 25.0, seed).unwrap().with_bounds([0.0, 0.0], [25.0, 25.0]).unwrap();
    let start = Pose2::new(3.0, 3.0, 0.0);
    let run = simulate(model, &map, start, &square_tour(25.0), 1, 50, &SimParams::default(), seed).unwrap();
    let out = run
        .frames(DiffDriveParams::default())
        .unwrap()
        .into_iter()
        .map(|f| (f.motion, model.prepare(&f.detections).unwrap()))
        .collect();
    (map, out, start)
}

/// Times `iters` steps; a fresh filter (`params`, `init`) starts every 50
/// frames. On a worker of a rayon pool, as `semloc` runs (`main`'s
/// `ThreadPool::install`): from outside a pool every parallel pass would be
/// handed over to the pool while the calling thread sleeps.
fn time_steps(
    iters: u64,
    model: &SensorModel,
    map: &semloc::map::SemanticMap,
    frames: &[(RelativeMotion, PreparedDetections)],
    params: FilterParams,
    init: Initialisation,
) -> Duration {
    static POOL: std::sync::OnceLock<rayon::ThreadPool> = std::sync::OnceLock::new();
    let pool = POOL.get_or_init(|| rayon::ThreadPoolBuilder::new().build().expect("thread pool"));
    pool.install(|| {
        let mut total = Duration::ZERO;
        let mut done = 0;
        while done < iters {
            let mut filter = ParticleFilter::new(params, model.clone(), map.clone(), init).unwrap();
            for (motion, dets) in frames.iter().take((iters - done) as usize) {
                let t = std::time::Instant::now();
                std::hint::black_box(filter.step(motion, dets).unwrap().estimate.mean);
                total += t.elapsed();
                done += 1;
            }
        }
        total
    })
}

fn bench_step(c: &mut Criterion) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let (map, frames, start) = frames(&model, 1);
    let mut group = c.benchmark_group("filter_step");
    for n in [1_000usize, 5_000, 20_000, 100_000] {
        group.sample_size(if n >= 20_000 { 10 } else { 30 }).measurement_time(Duration::from_secs(if n >= 20_000 {
            6
        } else {
            3
        }));
        group.bench_function(BenchmarkId::from_parameter(n), |b| {
            b.iter_custom(|iters| {
                time_steps(iters, &model, &map, &frames, FilterParams::plain(n), Initialisation::local(start))
            })
        });
    }
    group.finish();
}

fn bench_presets(c: &mut Criterion) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let (tracked, tracked_frames, start) = frames(&model, 3);
    let (diverging, diverging_frames, _) = frames(&model, 1);
    let mut group = c.benchmark_group("filter_step_presets");
    for n in [5_000usize, 20_000] {
        group.sample_size(10).measurement_time(Duration::from_secs(if n >= 20_000 { 6 } else { 3 }));
        let presets =
            [("plain", FilterParams::plain(n)), ("adaptive", FilterParams::adaptive(n).without(Technique::Kld))];
        let regimes = [
            ("tracking", &tracked, &tracked_frames, Initialisation::local(start)),
            ("diverging", &diverging, &diverging_frames, Initialisation::local(start)),
            ("searching", &diverging, &diverging_frames, Initialisation::Global),
        ];
        for (regime, map, frames, init) in regimes {
            for (name, params) in presets {
                group.bench_function(BenchmarkId::new(format!("{name}/{regime}"), n), |b| {
                    b.iter_custom(|iters| time_steps(iters, &model, map, frames, params, init))
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench_step, bench_presets);
criterion_main!(benches);
