//! Criterion benchmarks of `semloc::permanent` (random positive matrices),
//! preceded by a report of the machine and of each kernel against the
//! arithmetic limit. Reference figures are in docs/performance.md.
//!
//! The report (printed first, on stdout):
//! - the CPU, its SIMD features and its clock, measured with a chain of
//!   dependent integer adds (one cycle each);
//! - the kernel `Kernel::best()` picked, and how (timed, with each time);
//! - for every kernel this CPU supports, at n = 16, 20 and 24, on one thread
//!   and on all: the time (best of ten), GFLOP/s counting Glynn's
//!   `2^(n-1) * 2n` flops (one add and one multiply per term and row), and
//!   the fraction of the machine's peak, `cores * clock * lanes a cycle * 2
//!   FMA pipes * 2 flops` (AVX-512 on Zen 4 completes four lanes a cycle,
//!   not eight). The "limit" column is that count at peak;
//! - `permanent()` against the fastest kernel at n = 16, 20 and 24.
//!
//! Criterion groups: `permanent/{n}` (the default: best kernel, all
//! threads), `permanent_one_thread/{n}` and `permanent_kernel/{kernel}`
//! (n = 24, all threads).

use criterion::{BenchmarkId, Criterion, criterion_group};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng, rngs::StdRng};
use semloc::permanent::{Kernel, Threads, permanent, permanent_with};
use std::hint::black_box;

mod common;
use std::time::{Duration, Instant};

fn matrix(n: usize) -> DMatrix<f64> {
    let mut rng = StdRng::seed_from_u64(7 + n as u64);
    DMatrix::from_fn(n, n, |_, _| rng.random_range(0.0..1.0))
}

/// Cycles per second, from a chain of dependent one-cycle integer adds.
fn measured_clock_hz() -> Option<f64> {
    fn chain(iters: u64) -> Duration {
        let mut x: u64 = 0;
        let mut i = iters;
        let t = Instant::now();
        // SAFETY: register arithmetic only; 16 dependent adds per iteration.
        #[cfg(target_arch = "x86_64")]
        unsafe {
            std::arch::asm!(
                "2:",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                "dec {i}", "jnz 2b",
                x = inout(reg) x, i = inout(reg) i, options(nomem, nostack)
            );
        }
        #[cfg(target_arch = "aarch64")]
        unsafe {
            std::arch::asm!(
                "2:",
                "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1",
                "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1",
                "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1",
                "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1", "add {x}, {x}, #1",
                "subs {i}, {i}, #1", "b.ne 2b",
                x = inout(reg) x, i = inout(reg) i, options(nomem, nostack)
            );
        }
        black_box((x, i));
        t.elapsed()
    }
    if !cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) {
        return None;
    }
    let iters = 20_000_000u64;
    chain(iters / 10); // warm up (clock ramp)
    let best = (0..5).map(|_| chain(iters)).min()?;
    Some((iters * 16) as f64 / best.as_secs_f64())
}

fn simd_features() -> Vec<&'static str> {
    let mut out = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! probe {
            ($($f:tt)*) => { $(if std::arch::is_x86_feature_detected!($f) { out.push($f); })* };
        }
        probe!("sse4.2" "avx" "avx2" "fma" "avx512f" "avx512dq" "avx512vl");
    }
    #[cfg(target_arch = "aarch64")]
    {
        if std::arch::is_aarch64_feature_detected!("neon") {
            out.push("neon");
        }
        if std::arch::is_aarch64_feature_detected!("sve") {
            out.push("sve");
        }
    }
    out
}

/// Best of ten after a 0.3 s warm-up.
fn best_time(mut f: impl FnMut()) -> Duration {
    common::warm_up(Duration::from_millis(300), &mut f);
    common::best_of(10, f)
}

/// f64 lanes one FMA pipe completes per cycle for `kernel`: its register's
/// lanes, except AVX-512 on AMD Zen 4 (family 0x19), whose 512-bit
/// operations are split into two 256-bit halves (four lanes a cycle, as
/// AVX2). Zen 5 (family 0x1A) desktop and server parts and Intel's AVX-512
/// cores run eight.
fn lanes_per_cycle(kernel: Kernel) -> (usize, Option<&'static str>) {
    static ZEN4: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let zen4 = *ZEN4.get_or_init(|| {
        common::cpuinfo_field("vendor_id").as_deref() == Some("AuthenticAMD")
            && common::cpuinfo_field("cpu family").and_then(|f| f.parse::<u32>().ok()) == Some(0x19)
    });
    match kernel {
        Kernel::Avx512 if zen4 => (4, Some("512-bit operations split in two 256-bit halves (AMD Zen 4)")),
        _ => (kernel.lanes(), None),
    }
}

/// Prints the machine, the kernel `Kernel::best()` picked, every kernel's
/// GFLOP/s against the peak, and `permanent()` against the fastest kernel.
fn report() {
    let cores = rayon::current_num_threads();
    let clock = measured_clock_hz();
    println!("permanent report");
    println!("  cpu: {} ({}), {} threads", common::cpu_name(), std::env::consts::ARCH, cores);
    println!("  simd features: {}", simd_features().join(" "));
    match clock {
        Some(hz) => println!("  measured clock: {:.2} GHz", hz / 1e9),
        None => println!("  measured clock: unknown on this architecture (no peak fraction)"),
    }
    let pick = semloc::permanent::Pick::get();
    let how = if pick.from_env {
        format!("named by {}", semloc::permanent::KERNEL_ENV)
    } else if pick.timings.is_empty() {
        "the only one this CPU runs".to_string()
    } else {
        let times: Vec<String> =
            pick.timings.iter().map(|(k, t)| format!("{k} {:.3} ms", t.as_secs_f64() * 1e3)).collect();
        format!("timed at n = {} on one thread: {}", semloc::permanent::Pick::TIMED_N, times.join(", "))
    };
    println!("  default kernel: {} ({how})", pick.kernel);
    if let (_, Some(note)) = lanes_per_cycle(Kernel::Avx512)
        && Kernel::Avx512.supported()
    {
        println!("  peak of avx512f: {note}");
    }
    println!(
        "  {:<9} {:>3} {:>7} {:>10} {:>8} {:>10} {:>7}",
        "kernel", "n", "threads", "time", "GFLOP/s", "limit", "of peak"
    );
    let sizes = [16usize, 20, 24];
    // The all-thread time of every kernel at every size, for the check below.
    let mut all_threads: Vec<(Kernel, usize, Duration)> = Vec::new();
    for kernel in Kernel::ALL.into_iter().filter(|k| k.supported()) {
        for n in sizes {
            let a = matrix(n);
            let flops = (1u64 << (n - 1)) as f64 * 2.0 * n as f64;
            for (threads, used) in [(Threads::One, 1), (Threads::All, cores)] {
                let t = best_time(|| {
                    black_box(permanent_with(black_box(&a), kernel, threads));
                });
                if threads == Threads::All {
                    all_threads.push((kernel, n, t));
                }
                let gflops = flops / t.as_secs_f64() / 1e9;
                let (limit, fraction) = match clock {
                    Some(hz) => {
                        let peak = used as f64 * hz * lanes_per_cycle(kernel).0 as f64 * 4.0;
                        (
                            format!("{:.2} ms", flops / peak * 1e3),
                            format!("{:.0} %", 100.0 * flops / t.as_secs_f64() / peak),
                        )
                    }
                    None => ("-".into(), "-".into()),
                };
                println!(
                    "  {:<9} {:>3} {:>7} {:>7.2} ms {:>8.1} {:>10} {:>7}",
                    kernel.name(),
                    n,
                    used,
                    t.as_secs_f64() * 1e3,
                    gflops,
                    limit,
                    fraction
                );
            }
        }
    }
    // The fastest kernel of the table, timed again in turn with permanent()
    // (best of ten each, interleaved) so that the host's noise hits both.
    println!("  permanent() (the default kernel, all threads) against the fastest kernel above, in turn:");
    for n in sizes {
        let a = matrix(n);
        let fastest = all_threads
            .iter()
            .filter(|(_, m, _)| *m == n)
            .min_by_key(|(_, _, t)| *t)
            .map(|(k, _, _)| *k)
            .expect("a supported kernel");
        let (mut by_default, mut by_fastest) = (Duration::MAX, Duration::MAX);
        common::warm_up(Duration::from_millis(300), || {
            black_box(permanent(black_box(&a)));
        });
        for _ in 0..10 {
            by_default = by_default.min(common::best_of(1, || {
                black_box(permanent(black_box(&a)));
            }));
            by_fastest = by_fastest.min(common::best_of(1, || {
                black_box(permanent_with(black_box(&a), fastest, Threads::All));
            }));
        }
        println!(
            "  n = {n}: permanent() {:.3} ms, {fastest} {:.3} ms: {:.2}x",
            by_default.as_secs_f64() * 1e3,
            by_fastest.as_secs_f64() * 1e3,
            by_default.as_secs_f64() / by_fastest.as_secs_f64()
        );
    }
}

fn bench_permanent(c: &mut Criterion) {
    for (name, threads) in [("permanent", Threads::All), ("permanent_one_thread", Threads::One)] {
        let mut group = c.benchmark_group(name);
        for n in [6usize, 8, 10, 12, 14, 16, 18, 20, 22, 24] {
            let a = matrix(n);
            if n >= 20 {
                group.sample_size(10).measurement_time(Duration::from_secs(3));
            }
            group.bench_with_input(BenchmarkId::from_parameter(n), &a, |b, a| {
                b.iter(|| match threads {
                    Threads::All => permanent(black_box(a)),
                    Threads::One => permanent_with(black_box(a), Kernel::best(), Threads::One).expect("supported"),
                })
            });
        }
        group.finish();
    }
    let mut group = c.benchmark_group("permanent_kernel");
    group.sample_size(10).measurement_time(Duration::from_secs(3));
    let a = matrix(24);
    for kernel in Kernel::ALL.into_iter().filter(|k| k.supported()) {
        group.bench_with_input(BenchmarkId::new(kernel.name(), 24), &a, |b, a| {
            b.iter(|| permanent_with(black_box(a), kernel, Threads::All))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_permanent);

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` runs each
    // benchmark once in test mode, without it: no report then.
    if std::env::args().any(|a| a == "--bench") {
        report();
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
