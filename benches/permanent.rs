//! Criterion benchmarks of `semloc::permanent::permanent` for n = 8..24
//! (random positive matrices). Reference points on this machine kind are in
//! docs/performance.md.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::hint::black_box;
use std::time::Duration;

fn bench_permanent(c: &mut Criterion) {
    let mut group = c.benchmark_group("permanent");
    let mut rng = StdRng::seed_from_u64(7);
    for n in [8usize, 12, 16, 20, 22, 24] {
        let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(0.0..1.0));
        if n >= 20 {
            group.sample_size(10).measurement_time(Duration::from_secs(4));
        }
        group.bench_with_input(BenchmarkId::from_parameter(n), &a, |b, a| b.iter(|| semloc::permanent::permanent(black_box(a))));
    }
    group.finish();
}

criterion_group!(benches, bench_permanent);
criterion_main!(benches);
