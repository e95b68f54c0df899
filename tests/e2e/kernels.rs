//! Process-level: a replay's summary is the same on every kernel this CPU
//! runs (`SEMLOC_KERNEL`) and on one thread and two (`RAYON_NUM_THREADS`),
//! timings aside. Two recordings: the hallway's realistic variant with the
//! default filter (the set likelihood's dynamic programme, compiled per
//! instruction set) and Fig. 4's realistic variant with `theorem1-ryser`
//! (every update through the permanent's kernels). The NEON kernel runs the
//! library's unit tests under qemu (`scripts/test`).

use super::common::{artifact, failed, s, semloc_with_env, text};
use semloc::permanent::{KERNEL_ENV, Kernel};

/// The summary JSON of one replay with the kernel and the thread count set,
/// without its timings.
fn summary(args: &[&str], kernel: Kernel, threads: usize, tag: &str) -> serde_json::Value {
    let out = artifact(&format!("kernels-{tag}-{}-{threads}.json", kernel.name().replace('+', "-")));
    let args: Vec<&str> = args.iter().copied().chain(["--no-rrd", "--quiet", "--summary", s(&out)]).collect();
    let threads_value = threads.to_string();
    let o = semloc_with_env(&args, &[(KERNEL_ENV, kernel.name()), ("RAYON_NUM_THREADS", &threads_value)]);
    assert!(o.status.success(), "{kernel} on {threads} threads: {}", text(&o).1);
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let object = v.as_object_mut().expect("a JSON object");
    for timing in ["update_time", "wall_time_s"] {
        assert!(object.remove(timing).is_some(), "the summary has {timing}");
    }
    v
}

#[test]
fn a_replay_is_the_same_on_every_kernel_and_thread_count() {
    let kernels: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| k.supported()).collect();
    let runs: [(&str, &[&str]); 2] = [
        (
            "hallway-realistic",
            &["replay", "recordings/hallway-realistic.mcap", "--map", "maps/hallway.json", "--particles", "3000"],
        ),
        (
            "fig4-realistic-theorem1",
            &[
                "replay",
                "recordings/fig4-realistic.mcap",
                "--map",
                "maps/fig4.json",
                "--particles",
                "300",
                "--likelihood",
                "theorem1-ryser",
            ],
        ),
    ];
    for (tag, args) in runs {
        // Every kernel on two threads, and the first (the widest) on one.
        let reference = summary(args, kernels[0], 1, tag);
        for &kernel in &kernels {
            let other = summary(args, kernel, 2, tag);
            assert!(other == reference, "{tag}: {kernel} on 2 threads differs from {} on 1", kernels[0]);
        }
        eprintln!("{tag}: the same summary on {kernels:?} (2 threads) and {} (1 thread)", kernels[0]);
    }
}

#[test]
fn an_unknown_or_unsupported_kernel_is_refused_by_name() {
    let run = |value: &str| semloc_with_env(&["inspect", "recordings/hallway.mcap"], &[(KERNEL_ENV, value)]);
    let err = failed(&run("sse9"), 1);
    assert!(err.contains("SEMLOC_KERNEL=\"sse9\" names no kernel"), "{err}");
    if let Some(missing) = Kernel::ALL.into_iter().find(|k| !k.supported()) {
        let err = failed(&run(missing.name()), 1);
        assert!(err.contains(&format!("names {missing}, which this CPU cannot run")), "{err}");
    }
    assert!(run("portable").status.success());
}
