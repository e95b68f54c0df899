//! Criterion benchmark of `semloc map`'s method (`mapping::build_map`):
//! 300 camera frames mapped from their detections at the recorded
//! ground-truth poses, in the office (34 doors and 9 chairs along 2.4 m
//! corridors, clutter 1.5) and in the Fig. 4 world (45 random objects,
//! clutter 2), each as the model draws it and realistic
//! (`sim::Realism::REALISTIC`). The target: at most 5 s on 2 cores.
//! Also change detection: the office mapped with its true map as the prior;
//! and three runs of 300 frames through one world mapped together (`semloc
//! map A B C`; issue 33's target: at most 5 s on 2 cores).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use semloc::eval::mapping::recorded_frames;
use semloc::mapping::{MappingParams, build_map};
use semloc::sim::scenarios::{simulated, simulated_in_world};
use std::time::Duration;

fn mapping(c: &mut Criterion) {
    let mut group = c.benchmark_group("build_map_300_frames");
    group.sample_size(10).measurement_time(Duration::from_secs(20));
    for name in ["office", "office-realistic", "fig4", "fig4-realistic"] {
        let (sc, model, run) = simulated(name, 1, Some(300)).unwrap();
        let frames = recorded_frames(&run);
        group.bench_with_input(BenchmarkId::new("from_nothing", name), &frames, |b, frames| {
            b.iter(|| build_map(&model, frames, None, &MappingParams::default(), &mut |_| {}).unwrap())
        });
        if name == "office" {
            group.bench_with_input(BenchmarkId::new("with_prior", name), &frames, |b, frames| {
                b.iter(|| build_map(&model, frames, Some(&sc.map), &MappingParams::default(), &mut |_| {}).unwrap())
            });
        }
    }
    group.finish();
    let mut group = c.benchmark_group("build_map_3x300_frames");
    group.sample_size(10).measurement_time(Duration::from_secs(40));
    for name in ["office", "office-realistic", "fig4-realistic"] {
        let mut frames = Vec::new();
        let mut model = None;
        for run_seed in [1, 3201, 3301] {
            let (_, m, run) = simulated_in_world(name, (1, run_seed), Some(300), |_| {}).unwrap();
            frames.extend(recorded_frames(&run));
            model = Some(m);
        }
        let model = model.expect("three runs");
        group.bench_with_input(BenchmarkId::new("three_runs", name), &frames, |b, frames| {
            b.iter(|| build_map(&model, frames, None, &MappingParams::default(), &mut |_| {}).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, mapping);
criterion_main!(benches);
