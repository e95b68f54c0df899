//! Shared helpers of the end-to-end tests: the binary, the third-party data, the
//! pinned Python tools, and a filter driven by a simulated run in memory.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use semloc::filter::{FilterParams, Initialisation, ParticleFilter, StepReport};
use semloc::geometry::{Pose2, wrap_angle};
use semloc::model::{SensorModel, SensorModelParams};
use semloc::motion::DiffDriveParams;
use semloc::sim::{SimParams, SimRun, random_map, simulate, square_tour};

/// The paper's Fig. 4 world: 25 m x 25 m, 45 objects of 2 classes, clutter 2,
/// the paper's sensor constants; `frames` camera frames of a tour at 0.5 m/s.
pub fn fig4_run(seed: u64, frames: usize) -> (SensorModel, SimRun) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = random_map(model.classes(), 45, 25.0, seed).unwrap();
    let run =
        simulate(&model, &map, Pose2::new(3.0, 3.0, 0.0), &square_tour(25.0), 3, frames, &SimParams::default(), seed)
            .unwrap();
    (model, run)
}

/// Errors of one step against the true pose: (position m, heading deg), of the robust estimate.
pub fn errors(report: &StepReport, truth: &Pose2) -> (f64, f64) {
    let e = report.estimate.pose;
    ((e.x - truth.x).hypot(e.y - truth.y), wrap_angle(e.theta - truth.theta).abs().to_degrees())
}

/// Runs the filter over every camera frame; returns each step's report and the true pose.
pub fn run_filter(
    model: &SensorModel,
    run: &SimRun,
    params: FilterParams,
    init: Initialisation,
) -> Vec<(StepReport, Pose2)> {
    run_filter_to_end(model, run, params, init).0
}

/// As [`run_filter`], also returning the filter after the last frame.
pub fn run_filter_to_end(
    model: &SensorModel,
    run: &SimRun,
    params: FilterParams,
    init: Initialisation,
) -> (Vec<(StepReport, Pose2)>, ParticleFilter) {
    let mut filter = ParticleFilter::new(params, model.clone(), run.map.clone(), init).unwrap();
    let out = run
        .frames(DiffDriveParams::default())
        .unwrap()
        .iter()
        .map(|f| (filter.step(&f.motion, &model.prepare(&f.detections).unwrap()).unwrap(), f.truth))
        .collect();
    (out, filter)
}

/// Mean position (m) and heading (deg) errors over the last half of a run,
/// then the largest of each there.
pub fn last_half_errors(steps: &[(StepReport, Pose2)]) -> (f64, f64, f64, f64) {
    let half = &steps[steps.len() / 2..];
    let errs: Vec<(f64, f64)> = half.iter().map(|(r, t)| errors(r, t)).collect();
    let n = errs.len() as f64;
    let mean_p = errs.iter().map(|e| e.0).sum::<f64>() / n;
    let mean_o = errs.iter().map(|e| e.1).sum::<f64>() / n;
    let max_p = errs.iter().map(|e| e.0).fold(0.0, f64::max);
    let max_o = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    (mean_p, mean_o, max_p, max_o)
}

/// Runs the `semloc` binary in the crate root.
pub fn semloc(args: &[&str]) -> Output {
    semloc_with_env(args, &[])
}

/// As [`semloc`], with these environment variables set.
pub fn semloc_with_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_semloc"))
        .args(args)
        .envs(env.iter().copied())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run semloc")
}

/// The stderr of a run that must fail with exit `code` (1: an error semloc
/// reports; 2: one clap reports), never by a panic (exit 101, "panicked").
pub fn failed(o: &Output, code: i32) -> String {
    let (out, err) = text(o);
    assert_eq!(o.status.code(), Some(code), "expected exit {code}\nstdout: {out}\nstderr: {err}");
    assert!(!err.contains("panicked") && !out.contains("panicked"), "a panic: {err}");
    err
}

/// `(stdout, stderr)` as text.
pub fn text(o: &Output) -> (String, String) {
    (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

/// A third-party file of `tests/data/third_party/` (see its PROVENANCE.md).
pub fn third_party(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/third_party").join(name);
    assert!(p.exists(), "{} is missing from the repository", p.display());
    p
}

/// The pinned Python of the test virtualenv (set by `scripts/test`).
pub fn python() -> String {
    std::env::var("SEMLOC_PYTHON")
        .expect("SEMLOC_PYTHON is not set: run the tests with scripts/test, which creates the pinned virtualenv")
}

/// A script of `tests/e2e/oracle/`.
pub fn oracle_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/e2e/oracle").join(name)
}

/// A file in the known artefact folder `target/ci-artifacts/` (kept after the tests; CI uploads it).
pub fn artifact(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/ci-artifacts");
    std::fs::create_dir_all(&dir).expect("create target/ci-artifacts");
    dir.join(name)
}

/// A path as the `&str` a command line takes.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}
