//! `semloc map` as a user runs it: the shipped hallway recording mapped
//! (scored against its true map, written in the maps/ format and replayed
//! with), the `.rrd` checked by the pinned Rerun CLI, change detection
//! against an edited prior map, a realistic recording, and bad input.

use std::path::{Path, PathBuf};

use crate::common::{s, semloc, text, third_party};

fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("semloc-map-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn run_ok(args: &[&str]) -> String {
    let o = semloc(args);
    let (out, err) = text(&o);
    assert!(o.status.success(), "semloc {args:?}: {err}");
    out
}

fn run_err(args: &[&str]) -> String {
    super::common::failed(&semloc(args), 1)
}

/// `(recalled / eligible, spurious / built, median error m)` of a summary's score.
fn score(summary: &serde_json::Value) -> (f64, f64, f64) {
    let s = &summary["against_true_map"];
    let f = |k: &str| s[k].as_f64().unwrap();
    let mut errors: Vec<f64> = s["position_errors_m"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    errors.sort_by(f64::total_cmp);
    (f("recalled") / f("eligible"), f("spurious") / f("built"), errors[errors.len() / 2])
}

fn rmse_after_convergence(summary: &serde_json::Value) -> f64 {
    summary["position_error_m"]["after_convergence"]["rmse"]
        .as_f64()
        .unwrap_or_else(|| panic!("no RMSE after convergence in {summary}"))
}

#[test]
fn maps_the_hallway_and_localizes_with_the_map() {
    let d = dir("hallway");
    let (map, plot, rrd, summary) =
        (d.join("built.json"), d.join("built.png"), d.join("built.rrd"), d.join("summary.json"));
    let out = run_ok(&[
        "map",
        "recordings/hallway.mcap",
        "--true-map",
        "maps/hallway.json",
        "--output",
        s(&map),
        "--plot",
        s(&plot),
        "--rrd",
        s(&rrd),
        "--summary",
        s(&summary),
        "--free-space-radius-m",
        "1.5",
        "--quiet",
    ]);
    assert!(out.contains("wrote") && out.contains("landmarks"), "{out}");
    let sm = read_json(&summary);
    let (recall, spurious, median) = score(&sm);
    assert!(
        recall >= 0.9 && spurious <= 0.1 && median <= 0.2,
        "recall {recall}, spurious {spurious}, median {median} m: {out}"
    );
    // The maps/ format, with each landmark's covariance and detection count, bounds and free space.
    let m = read_json(&map);
    let landmarks = m["landmarks"].as_array().unwrap();
    assert!(landmarks.len() >= 25, "{} landmarks", landmarks.len());
    assert!(
        landmarks
            .iter()
            .all(|l| l["covariance_m2"][0][0].as_f64().unwrap() > 0.0 && l["detections"].as_f64().unwrap() >= 3.0)
    );
    assert!(m["bounds"]["min"][0].as_f64().unwrap() < -5.0 && !m["free_space"].as_array().unwrap().is_empty());
    // Replayed with the built map it localizes about as well as with the true
    // one, by the default without its detection-driven proposals (with them,
    // a frame that fits an alias of the built map better draws the estimate
    // away: docs/mapping.md, "Replaying with a built map").
    let (with_built, with_true) = (d.join("replay-built.json"), d.join("replay-true.json"));
    for (m, out) in [(&map, &with_built), (&PathBuf::from("maps/hallway.json"), &with_true)] {
        run_ok(&[
            "replay",
            "recordings/hallway.mcap",
            "--map",
            s(m),
            "--without",
            "proposal",
            "--no-rrd",
            "--quiet",
            "--summary",
            s(out),
        ]);
    }
    let (built, truth) =
        (rmse_after_convergence(&read_json(&with_built)), rmse_after_convergence(&read_json(&with_true)));
    assert!(
        built <= 1.5 * truth + 0.05,
        "RMSE after convergence {built} m with the built map, {truth} m with the true one"
    );
    // The pinned Rerun CLI reads the .rrd; the rays, landmarks and rounds are in it.
    let (ok, _, err) = super::replay::rerun_cli(&["rrd", "verify", s(&rrd)]);
    assert!(ok, "rerun rrd verify: {err}");
    let (ok, listing, err) = super::replay::rerun_cli(&["rrd", "print", "-vv", s(&rrd)]);
    assert!(ok, "rerun rrd print: {err}");
    for path in ["/world/rays", "/world/landmarks", "/world/em/candidates", "/world/true_map", "em_round"] {
        assert!(listing.contains(path), "{path} missing from the .rrd");
    }
    assert!(std::fs::metadata(&plot).unwrap().len() > 20_000);
}

#[test]
fn reports_what_changed_against_a_prior_map() {
    let d = dir("changes");
    // The prior is the hallway as it was: door #7 1.5 m along its wall,
    // door #5 not yet there, and a door at (27.5, 6.5) that is gone.
    let mut prior = read_json(Path::new("maps/hallway.json"));
    let landmarks = prior["landmarks"].as_array_mut().unwrap();
    landmarks.retain(|l| l["id"] != 5);
    for l in landmarks.iter_mut().filter(|l| l["id"] == 7) {
        l["x"] = serde_json::json!(21.5);
    }
    landmarks.push(serde_json::json!({ "id": 100, "class": "door", "x": 27.5, "y": 6.5 }));
    let (prior_path, map, summary) = (d.join("prior.json"), d.join("updated.json"), d.join("summary.json"));
    std::fs::write(&prior_path, serde_json::to_string(&prior).unwrap()).unwrap();
    let out = run_ok(&[
        "map",
        "recordings/hallway.mcap",
        "--prior-map",
        s(&prior_path),
        "--output",
        s(&map),
        "--summary",
        s(&summary),
        "--quiet",
    ]);
    let changes: Vec<(String, u64)> = read_json(&summary)["changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["change"].as_str().unwrap().to_string(), c["id"].as_u64().unwrap()))
        .collect();
    let kinds: Vec<&str> = changes.iter().map(|c| c.0.as_str()).collect();
    assert!(changes.contains(&("moved".into(), 7)) && changes.contains(&("missing".into(), 100)), "{out}");
    assert_eq!(kinds.iter().filter(|k| **k == "added").count(), 1, "{out}");
    assert_eq!(changes.len(), 3, "nothing else changed: {out}");
    // The updated map keeps the prior's ids, drops the missing door and has the new one near (15, 6.5).
    let updated = read_json(&map);
    let ls = updated["landmarks"].as_array().unwrap();
    assert!(ls.iter().all(|l| l["id"] != 100));
    let door7 = ls.iter().find(|l| l["id"] == 7).unwrap();
    assert!((door7["x"].as_f64().unwrap() - 20.0).abs() < 0.5, "{door7}");
    let added = changes.iter().find(|c| c.0 == "added").unwrap().1;
    let new = ls.iter().find(|l| l["id"] == added).unwrap();
    assert!((new["x"].as_f64().unwrap() - 15.0).hypot(new["y"].as_f64().unwrap() - 6.5) < 0.6, "{new}");
}

#[test]
fn maps_a_realistic_recording() {
    // Wheels, gyro, stamps, a drifting late ground truth and a detector unlike the model.
    let d = dir("realistic");
    let summary = d.join("summary.json");
    run_ok(&[
        "map",
        "recordings/hallway-realistic.mcap",
        "--true-map",
        "maps/hallway.json",
        "--output",
        s(&d.join("m.json")),
        "--summary",
        s(&summary),
        "--quiet",
    ]);
    let (recall, spurious, median) = score(&read_json(&summary));
    assert!(
        recall >= 0.8 && spurious <= 0.15 && median <= 0.3,
        "recall {recall}, spurious {spurious}, median {median} m"
    );
}

#[test]
fn bad_input_gets_a_clear_error() {
    let d = dir("bad");
    let out = d.join("never.json");
    let base = ["map", "recordings/hallway.mcap", "--output", s(&out), "--quiet"];
    let with = |extra: &[&str]| -> String { run_err(&[&base[..], extra].concat()) };
    let e = with(&["--ground-truth-topic", "/no_pose"]);
    assert!(e.contains("/no_pose"), "{e}");
    let e = with(&["--detections-topic", "/no_detections"]);
    assert!(e.contains("/no_detections"), "{e}");
    let sofa = d.join("sofa.json");
    std::fs::write(&sofa, r#"{ "classes": ["sofa"] }"#).unwrap();
    let e = with(&["--config", s(&sofa)]);
    assert!(e.contains("every detection is of a class not in the configuration") && e.contains("\"door\""), "{e}");
    let e = with(&["--prior-map", "maps/fig5.json"]);
    assert!(e.contains("--prior-map") && e.contains("classes"), "{e}");
    let e = with(&["--free-space-radius-m=-1"]);
    assert!(e.contains("--free-space-radius-m"), "{e}");
    // A recording with no sensor configuration and no map to take classes from.
    let e = run_err(&["map", s(&third_party("rosbag2_talker.mcap")), "--output", s(&out), "--quiet"]);
    assert!(e.contains("no sensor configuration") && e.contains("--config"), "{e}");
    assert!(!out.exists(), "no map is written on an error");
}

#[test]
fn calibrates_an_unknown_sensor_while_mapping() {
    // A detector unlike the paper's defaults; the map starts from the defaults
    // and --calibrate alternates: map, calibrate against it, map again.
    let d = dir("calibrate");
    let truth = d.join("truth.json");
    std::fs::write(&truth, r#"{ "detection": { "p_d0": 0.8, "sigma_d_m": 6.0 }, "observation": { "sigma_bearing_deg": 3, "confusion": [[0.9, 0.2], [0.1, 0.8]] }, "clutter": { "rate": 2 } }"#).unwrap();
    let classes = d.join("classes.json");
    std::fs::write(&classes, r#"{ "classes": ["door", "chair"] }"#).unwrap();
    let (rec, true_map) = (d.join("h.mcap"), d.join("h-map.json"));
    run_ok(&[
        "simulate",
        "--scenario",
        "hallway",
        "--seed",
        "4",
        "--config",
        s(&truth),
        "--output",
        s(&rec),
        "--map-output",
        s(&true_map),
    ]);
    let (sensor, summary, known) = (d.join("sensor.json"), d.join("summary.json"), d.join("known.json"));
    let built = d.join("m.json");
    let common = ["map", s(&rec), "--true-map", s(&true_map), "--output", s(&built), "--quiet"];
    run_ok(&[&common[..], &["--config", s(&classes), "--calibrate", s(&sensor), "--summary", s(&summary)]].concat());
    run_ok(&[&common[..], &["--config", s(&truth), "--summary", s(&known)]].concat());
    let fitted = read_json(&sensor);
    let sigma = fitted["observation"]["sigma_bearing_deg"].as_f64().unwrap();
    let rate = fitted["clutter"]["rate"].as_f64().unwrap();
    assert!((sigma - 3.0).abs() < 0.6 && (rate - 2.0).abs() < 0.5, "{fitted}");
    let (calibrated, with_truth) = (score(&read_json(&summary)), score(&read_json(&known)));
    assert!(
        calibrated.0 >= with_truth.0 - 0.07 && calibrated.2 <= with_truth.2 + 0.05,
        "calibrated {calibrated:?}, known sensor {with_truth:?}"
    );
}
