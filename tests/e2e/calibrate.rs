//! `semloc calibrate` as a user runs it: a recording of a known detector
//! (simulated through ROS 2 CDR, with AMCL-like noise on the ground truth),
//! the fitted configuration against the truth, and a held-out recording
//! replayed with the fitted configuration against the true one.

use std::path::{Path, PathBuf};

use crate::common::{artifact, s, semloc, text};

/// A detector unlike the paper's defaults, where calibration starts.
const TRUTH: &str = r#"{ "detection": { "p_d0": 0.8, "sigma_d_m": 6.0 },
  "observation": { "sigma_bearing_deg": 3, "confusion": [[0.9, 0.2], [0.1, 0.8]] },
  "clutter": { "rate": 2 } }"#;

/// A folder of its own for each test (they run in parallel).
fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("semloc-calibrate-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A test's folder with the true detector's configuration in it.
fn setup(test: &str) -> (PathBuf, PathBuf) {
    let dir = dir(test);
    let truth = dir.join("truth.json");
    std::fs::write(&truth, TRUTH).unwrap();
    (dir, truth)
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn run_ok(args: &[&str]) -> String {
    let o = semloc(args);
    let (out, err) = text(&o);
    assert!(o.status.success(), "semloc {args:?}: {err}");
    out
}

fn simulate(dir: &Path, truth: &Path, seed: u64, frames: Option<usize>) -> (PathBuf, PathBuf) {
    simulate_as(dir, truth, seed, frames, "ros2")
}

fn simulate_as(dir: &Path, truth: &Path, seed: u64, frames: Option<usize>, format: &str) -> (PathBuf, PathBuf) {
    let (rec, map) = (dir.join(format!("fig4-{seed}-{format}.mcap")), dir.join(format!("fig4-{seed}.json")));
    let seed = seed.to_string();
    let mut args = vec![
        "simulate",
        "--scenario",
        "fig4",
        "--seed",
        &seed,
        "--config",
        s(truth),
        "--format",
        format,
        "--output",
        s(&rec),
        "--map-output",
        s(&map),
    ];
    let frames = frames.map(|f| f.to_string());
    if let Some(f) = &frames {
        args.extend(["--frames", f, "--laps", "30"]);
    }
    run_ok(&args);
    (rec, map)
}

fn estimate(summary: &serde_json::Value, name: &str) -> f64 {
    summary["estimates"].as_array().unwrap().iter().find(|e| e["name"] == name).unwrap_or_else(|| panic!("no {name}"))["value"].as_f64().unwrap()
}

fn rmse_after_convergence(summary: &Path) -> f64 {
    let v = read_json(summary);
    v["position_error_m"]["after_convergence"]["rmse"].as_f64().expect("the replay converged")
}

#[test]
fn calibrate_recovers_a_known_detector_and_its_config_localizes_as_well_as_the_truth() {
    let (dir, truth) = setup("recovers");
    let (rec, map) = simulate(&dir, &truth, 31, Some(4000));
    let (fitted, summary, plot) = (dir.join("fitted.json"), dir.join("summary.json"), artifact("calibration.png"));
    let out = run_ok(&[
        "calibrate",
        s(&rec),
        "--map",
        s(&map),
        "--output",
        s(&fitted),
        "--summary",
        s(&summary),
        "--plot",
        s(&plot),
    ]);
    assert!(out.contains("converged") && out.contains("95 % interval") && out.contains("wrote"), "{out}");
    let v = read_json(&summary);
    assert_eq!(v["frames"], 4000);
    assert!((estimate(&v, "p_d0") - 0.8).abs() < 0.05, "{out}");
    assert!((estimate(&v, "sigma_d") / 6.0 - 1.0).abs() < 0.15, "{out}");
    assert!((estimate(&v, "sigma_bearing") / 3.0 - 1.0).abs() < 0.15, "{out}");
    assert!((estimate(&v, "clutter_rate") / 2.0 - 1.0).abs() < 0.2, "{out}");
    assert_eq!(v["fov_from"], "camera_info", "{out}");
    assert!((v["fov_deg"].as_f64().unwrap() - 94.0).abs() < 1e-9, "{out}");
    assert!((estimate(&v, "confusion[door | chair]") - 0.2).abs() < 0.05, "{out}");
    assert!((estimate(&v, "confusion[chair | door]") - 0.1).abs() < 0.05, "{out}");
    assert!(std::fs::metadata(&plot).unwrap().len() > 10_000);
    // The written file is a configuration replay reads, with the learned score densities.
    let config = read_json(&fitted);
    assert_eq!(config["observation"]["score"]["kind"], "tabulated");
    assert_eq!(config["observation"]["score"]["densities"].as_array().unwrap().len(), 4);

    // A held-out recording (another map, another seed) tracked with each configuration.
    let (held, held_map) = simulate(&dir, &truth, 32, None);
    let mut medians = Vec::new();
    for config in [&truth, &fitted] {
        let mut rmse: Vec<f64> = (1..=3)
            .map(|seed| {
                let summary = dir.join(format!("replay-{seed}.json"));
                let seed = seed.to_string();
                run_ok(&[
                    "replay",
                    s(&held),
                    "--map",
                    s(&held_map),
                    "--config",
                    s(config),
                    "--init",
                    "local",
                    "--seed",
                    &seed,
                    "--no-rrd",
                    "--quiet",
                    "--summary",
                    s(&summary),
                ]);
                rmse_after_convergence(&summary)
            })
            .collect();
        rmse.sort_by(f64::total_cmp);
        medians.push(rmse[1]);
    }
    let [with_truth, with_fitted] = [medians[0], medians[1]];
    eprintln!(
        "held-out fig4 seed 32, local start, median of 3 filter seeds: RMSE after convergence {with_fitted:.3} m fitted, {with_truth:.3} m true"
    );
    assert!(
        with_fitted <= 1.1 * with_truth,
        "median RMSE after convergence: fitted {with_fitted:.3} m, true {with_truth:.3} m"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn without_a_camera_calibration_the_angle_of_view_is_estimated() {
    // semloc's JSON recordings carry bearings but no CameraInfo.
    let (dir, truth) = setup("json");
    let (rec, map) = simulate_as(&dir, &truth, 34, Some(1500), "json");
    let summary = dir.join("summary.json");
    let out = run_ok(&[
        "calibrate",
        s(&rec),
        "--map",
        s(&map),
        "--output",
        s(&dir.join("fitted.json")),
        "--summary",
        s(&summary),
        "--bootstrap",
        "0",
    ]);
    let v = read_json(&summary);
    assert_eq!(v["fov_from"], "estimated from the bearings", "{out}");
    assert_eq!(estimate(&v, "fov"), 94.0, "{out}");
    // --bootstrap 0: values without intervals, nothing NaN.
    assert_eq!(v["bootstrap"], 0);
    for e in v["estimates"].as_array().unwrap() {
        assert!(e.get("ci95").is_none() && e["value"].as_f64().unwrap().is_finite(), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn calibrate_errors_name_what_is_missing() {
    let (dir, truth) = setup("errors");
    let (rec, map) = simulate(&dir, &truth, 33, Some(50));
    let fail = |args: &[&str]| super::common::failed(&semloc(args), 1);
    // No ground truth on the topic named.
    let e = fail(&[
        "calibrate",
        s(&rec),
        "--map",
        s(&map),
        "--ground-truth-topic",
        "/lidar_pose",
        "--output",
        s(&dir.join("x.json")),
    ]);
    assert!(e.contains("/lidar_pose"), "{e}");
    // A map of another detector.
    let other = dir.join("other.json");
    std::fs::write(&other, r#"{"classes":["sofa"],"landmarks":[{"id":0,"class":"sofa","x":1,"y":1}]}"#).unwrap();
    let e = fail(&["calibrate", s(&rec), "--map", s(&other), "--output", s(&dir.join("x.json"))]);
    assert!(e.contains("every detection is of a class not in the map") && e.contains("\"door\""), "{e}");
    let abc = dir.join("abc.json");
    std::fs::write(&abc, r#"{"classes":["a","b"]}"#).unwrap();
    let e = fail(&["calibrate", s(&rec), "--map", s(&map), "--config", s(&abc), "--output", s(&dir.join("x.json"))]);
    assert!(e.contains("differ from the configuration's"), "{e}");
    assert!(!dir.join("x.json").exists(), "nothing is written on failure");
    std::fs::remove_dir_all(&dir).ok();
}
