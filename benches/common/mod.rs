//! What the benchmarks that print their own figures share (the permanent's
//! report, the peers' side): the CPU's name and best-of timing.

use std::time::{Duration, Instant};

/// The CPU's model name from Linux's `/proc/cpuinfo` (`model name`, or
/// `Model` on some aarch64 kernels); the architecture elsewhere.
pub fn cpu_name() -> String {
    cpuinfo_field("model name").or_else(|| cpuinfo_field("Model")).unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// The first value of `key` in Linux's `/proc/cpuinfo` (`None` elsewhere).
pub fn cpuinfo_field(key: &str) -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    info.lines().find(|l| l.starts_with(key)).and_then(|l| l.split(':').nth(1)).map(|v| v.trim().to_string())
}

/// Calls `f` for `duration` (clock ramp, caches, rayon's threads awake);
/// returns how many calls that took.
pub fn warm_up(duration: Duration, mut f: impl FnMut()) -> u32 {
    let start = Instant::now();
    let mut calls = 0;
    while start.elapsed() < duration {
        f();
        calls += 1;
    }
    calls
}

/// The shortest of `runs` timed calls of `f`.
pub fn best_of(runs: usize, mut f: impl FnMut()) -> Duration {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .min()
        .expect("at least one run")
}
