//! Recordings the way real ROS 2 bags come (issue: real recordings): broken
//! messages of every kind (skipped, counted, `--strict`, the skipped-fraction
//! gate), one small recording per kind (the broken-input corpus), ground
//! truth on `/tf` or as `nav_msgs/Odometry`, motion only on `/tf`, a camera
//! mounted off the axle on `/tf_static`, a detector silent on empty frames,
//! 3D boxes and the angle of view from `CameraInfo`. Every recording is
//! written by `semloc simulate` into a temporary directory.

use std::path::{Path, PathBuf};

use serde_json::Value;

use super::common::{oracle_script, python, s, semloc, text};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("semloc-real-bags-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Simulates hallway (seed 1, `frames` frames) with `extra` flags; returns the recording and the map.
fn simulate(d: &Path, name: &str, frames: usize, extra: &[&str]) -> (PathBuf, PathBuf) {
    let (rec, map) = (d.join(format!("{name}.mcap")), d.join("hallway.json"));
    let frames = frames.to_string();
    let mut args = vec![
        "simulate",
        "--scenario",
        "hallway",
        "--seed",
        "1",
        "--frames",
        &frames,
        "--output",
        s(&rec),
        "--map-output",
        s(&map),
    ];
    args.extend(extra);
    let o = semloc(&args);
    assert!(o.status.success(), "{:?}", text(&o));
    (rec, map)
}

/// Replays to a summary JSON; returns it with the process output.
fn replay(rec: &Path, map: &Path, extra: &[&str]) -> (Value, std::process::Output) {
    let summary = rec.with_extension(format!("{}.json", extra.len()));
    let mut args =
        vec!["replay", s(rec), "--map", s(map), "--no-rrd", "--quiet", "--summary", s(&summary), "--init", "local"];
    args.extend(extra);
    let o = semloc(&args);
    let v = std::fs::read_to_string(&summary).map(|t| serde_json::from_str(&t).unwrap()).unwrap_or(Value::Null);
    (v, o)
}

fn rmse(v: &Value) -> f64 {
    v["position_error_m"]["after_convergence"]["rmse"].as_f64().expect("converged")
}

/// Asserts that two summaries have the same frames and error statistics, to
/// 1e-9 relative (transforms go through quaternions and back: the last bits differ).
fn same_stats(a: &Value, b: &Value, what: &str) {
    fn close(a: &Value, b: &Value, path: &str, what: &str) {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>(), "{what}: {path}");
                for (k, v) in x {
                    close(v, &y[k], &format!("{path}.{k}"), what);
                }
            }
            (Value::Number(x), Value::Number(y)) => {
                let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
                assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{what}: {path}: {x} vs {y}");
            }
            _ => assert_eq!(a, b, "{what}: {path}"),
        }
    }
    for key in [
        "frames",
        "frames_with_ground_truth",
        "position_error_m",
        "orientation_error_deg",
        "convergence_frame",
        "divergence_frames",
    ] {
        close(&a[key], &b[key], key, what);
    }
}

#[test]
fn broken_messages_of_every_kind_are_skipped_and_counted_and_strict_names_the_first() {
    let d = dir("broken");
    let (clean, map) = simulate(&d, "clean", 240, &[]);
    let (broken, _) = simulate(&d, "broken", 240, &["--inject-faults", "all"]);
    let (c, o) = replay(&clean, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (b, o) = replay(&broken, &map, &[]);
    let (_, err) = text(&o);
    assert!(o.status.success(), "{err}");
    for (topic, reasons) in [
        ("/imu/data", vec!["not finite", "undecodable"]),
        ("/joint_states", vec!["no wheel joints"]),
        ("/amcl_pose", vec!["not finite"]),
        (
            "/detections",
            vec![
                "box centre outside the image",
                "bearing outside the field of view",
                "unknown class",
                "no hypothesis",
                "stamp far from log time",
            ],
        ),
    ] {
        let t = &b["messages"][topic];
        for r in reasons {
            // Another publisher's JointState and a class the map lacks are not broken data: unused, not skipped.
            let key = if ["no wheel joints", "unknown class"].contains(&r) { "unused_reasons" } else { "skip_reasons" };
            assert_eq!(t[key][r]["count"].as_u64(), Some(3), "{topic} {r}: {t}");
        }
    }
    assert_eq!(b["messages"]["/joint_states"]["skipped"].as_u64(), Some(0), "{b}");
    assert_eq!(b["messages"]["/joint_states"]["unused"].as_u64(), Some(3), "{b}");
    // The camera is 6 deg wider than the configuration: a warning names both.
    assert!(err.contains("camera.fov_deg 94.00 differs from CameraInfo's angle of view 100.00 deg"), "{err}");
    // Three detection frames lost to their stamps; the accuracy is the clean run's within noise.
    assert_eq!(b["frames"].as_u64().unwrap() + 3, c["frames"].as_u64().unwrap());
    assert!((rmse(&b) - rmse(&c)).abs() < 0.03, "{} vs {}", rmse(&b), rmse(&c));
    // Each skip is a WARN line in the .rrd's log (read back by the Rerun CLI).
    let rrd = d.join("broken.rrd");
    let o = semloc(&[
        "replay",
        s(&broken),
        "--map",
        s(&map),
        "--output",
        s(&rrd),
        "--quiet",
        "--init",
        "local",
        "--particles",
        "2000",
    ]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (ok, out, err) = super::replay::rerun_cli(&["rrd", "print", "-vvv", s(&rrd)]);
    assert!(ok, "{err}");
    for line in [
        "skipped: topic /imu/data: message at log time",
        "skipped: topic /detections: message at log time",
        ", detection #",
    ] {
        assert!(out.contains(line), "{line:?} not in the .rrd's log");
    }
    // --strict: the first broken message, by file, topic, log time and field.
    let (_, o) = replay(&broken, &map, &["--strict"]);
    let err = super::common::failed(&o, 1);
    assert!(
        err.contains("broken.mcap: topic /")
            && err.contains("log time")
            && err.contains("field `")
            && err.contains("--strict"),
        "{err}"
    );
    // A bag that skipped more than the allowed fraction fails (after writing its summary).
    let (v, o) = replay(&broken, &map, &["--max-skipped-fraction", "0.0001"]);
    let err = super::common::failed(&o, 1);
    assert!(
        err.contains("/imu/data skipped 0.0 % of its messages") && err.contains("--max-skipped-fraction 0.0001"),
        "{err}"
    );
    assert!(v["messages"]["/imu/data"]["skipped"].as_u64() == Some(6));
}

#[test]
fn the_broken_input_corpus_one_recording_per_kind_gives_its_reason() {
    let d = dir("corpus");
    for (fault, topic, reason) in [
        ("nan-imu", "/imu/data", "not finite"),
        ("truncated-imu", "/imu/data", "undecodable"),
        ("foreign-joint-state", "/joint_states", "no wheel joints"),
        ("nan-ground-truth", "/amcl_pose", "not finite"),
        ("box-outside-image", "/detections", "box centre outside the image"),
        ("bearing-outside-fov", "/detections", "bearing outside the field of view"),
        ("unknown-class", "/detections", "unknown class"),
        ("no-hypothesis", "/detections", "no hypothesis"),
        ("future-stamp", "/detections", "stamp far from log time"),
    ] {
        let (rec, map) = simulate(&d, fault, 40, &["--inject-faults", fault]);
        // 3 broken of 40 frames is more than the default 5 % gate allows.
        let (v, o) = replay(&rec, &map, &["--max-skipped-fraction", "0.1"]);
        assert!(o.status.success(), "{fault}: {:?}", text(&o));
        let t = &v["messages"][topic];
        let benign = ["no wheel joints", "unknown class"].contains(&reason);
        let (key, other) = if benign { ("unused_reasons", "skip_reasons") } else { ("skip_reasons", "unused_reasons") };
        assert_eq!(t[key][reason]["count"].as_u64(), Some(3), "{fault}: {t}");
        assert_eq!(t[key].as_object().unwrap().len(), 1, "{fault}: only its own reason: {t}");
        assert!(t[other].is_null(), "{fault}: nothing under {other}: {t}");
        let (_, o) = replay(&rec, &map, &["--strict"]);
        let err = super::common::failed(&o, 1);
        assert!(err.contains(topic) && err.contains("--strict"), "{fault}: {err}");
    }
}

#[test]
fn ground_truth_on_tf_or_as_odometry_gives_the_statistics_of_amcl_pose() {
    let d = dir("tf");
    let (pose, map) = simulate(&d, "pose", 60, &[]);
    let (tf, _) = simulate(&d, "tf", 60, &["--ground-truth-as", "tf"]);
    let (odom, _) = simulate(&d, "odom", 60, &["--ground-truth-as", "odometry"]);
    let (a, _) = replay(&pose, &map, &[]);
    let (b, o) = replay(&tf, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    same_stats(&a, &b, "ground truth on /tf");
    assert_eq!(b["frames_without_ground_truth"].as_u64(), Some(0));
    let (c, o) = replay(&odom, &map, &["--ground-truth-topic", "/ground_truth/odom"]);
    assert!(o.status.success(), "{:?}", text(&o));
    same_stats(&a, &c, "ground truth as Odometry");
    let (out, _) = text(&semloc(&["inspect", s(&tf)]));
    assert!(
        out.contains("ground truth: tf (map -> base_link)")
            && out.contains("transforms: map -> odom, odom -> base_link"),
        "{out}"
    );
    // --ground-truth tf on a recording without the chain names what it saw.
    let (_, o) = replay(&pose, &map, &["--ground-truth", "tf"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("do not link map to base_link (seen: none)"), "{err}");
}

#[test]
fn motion_from_tf_3d_boxes_and_a_silent_detector_replay_like_the_plain_recording() {
    let d = dir("variants");
    let (plain, map) = simulate(&d, "plain", 60, &[]);
    let (a, _) = replay(&plain, &map, &[]);
    for (name, flags, clock) in [
        ("tf-motion", vec!["--motion-on-tf-only"], None),
        ("boxes-3d", vec!["--detections-3d"], None),
        ("silent", vec!["--silent-detector"], Some("frames from the camera's CameraInfo stamps")),
    ] {
        let (rec, _) = simulate(&d, name, 60, &flags);
        let mut args = vec!["replay", s(&rec), "--map", s(&map), "--no-rrd", "--init", "local"];
        let summary = rec.with_extension("json");
        args.extend(["--summary", s(&summary)]);
        let o = semloc(&args);
        let (_, err) = text(&o);
        assert!(o.status.success(), "{name}: {err}");
        if let Some(c) = clock {
            assert!(err.contains(c), "{name}: {err}");
        }
        let b: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        same_stats(&a, &b, name);
        if name == "silent" {
            assert!(b["empty_camera_frames"].as_u64().unwrap() > 0);
            assert!(b["messages"]["/detections"]["read"].as_u64().unwrap() < a["frames"].as_u64().unwrap());
        }
    }
}

#[test]
fn a_camera_off_the_axle_on_tf_static_localizes_as_well_and_ignoring_it_hurts() {
    let d = dir("mount");
    let (centred, map) = simulate(&d, "centred", 120, &[]);
    let (mounted, _) = simulate(&d, "mounted", 120, &["--camera-mount", "0.3,0,0"]);
    let (c, o) = replay(&centred, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (m, o) = replay(&mounted, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    // The configuration that ignores the mount: the centred recording's, with the camera at the centre.
    let o = semloc(&["replay", s(&centred), "--map", s(&map), "--no-rrd", "--print-config"]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (_, err) = text(&o);
    let described = &err[err.find('{').unwrap()..=err.rfind('}').unwrap()];
    let ignore = d.join("centred-camera.json");
    std::fs::write(&ignore, described).unwrap();
    assert!(described.contains("\"x_m\": 0.0"), "{described}");
    let (i, o) = replay(&mounted, &map, &["--config", s(&ignore)]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (_, err) = text(&o);
    assert!(err.contains("differs from /tf_static's base_link -> camera_optical_frame (x 0.300 m"), "{err}");
    assert!(rmse(&m) < rmse(&c) * 1.35 + 0.02, "mounted {} vs centred {}", rmse(&m), rmse(&c));
    assert!(rmse(&i) > 1.5 * rmse(&m), "ignoring the mount: {} vs {}", rmse(&i), rmse(&m));
    let (out, _) = text(&semloc(&["inspect", s(&mounted)]));
    assert!(
        out.contains(
            "camera mount from /tf_static (base_link -> camera_optical_frame): x 0.300 m, y 0.000 m, yaw 0.00 deg"
        ),
        "{out}"
    );
}

#[test]
fn a_bag_recorded_on_wall_time_with_simulated_stamps_replays_like_the_original() {
    // Written by the reference Python writer: log times 1.7e9 s ahead of the
    // stamps, 0-80 ms of receive jitter; CameraInfo's stamp is unset (0), so
    // it falls back to its log time, moved onto the stamps' clock.
    let d = dir("wall");
    let (sim, map) = simulate(&d, "sim", 120, &["--inject-faults", "nan-imu,future-stamp"]);
    let wall = d.join("wall.mcap");
    let o = std::process::Command::new(python())
        .arg(oracle_script("relog_wall_clock.py"))
        .args([s(&sim), s(&wall)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, _) = replay(&sim, &map, &[]);
    let (b, o) = replay(&wall, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    assert_eq!(b["frames"], a["frames"]);
    assert_eq!(b["late_messages"].as_u64(), Some(0), "{b}");
    // The same faults are found (the stamp test measures against each topic's own clock offset) and nothing else.
    for (topic, reason) in [("/imu/data", "not finite"), ("/detections", "stamp far from log time")] {
        assert_eq!(b["messages"][topic]["skip_reasons"][reason]["count"].as_u64(), Some(3), "{topic}: {b}");
        assert_eq!(b["messages"][topic]["skip_reasons"].as_object().unwrap().len(), 1, "{topic}: {b}");
    }
    assert!((rmse(&a) - rmse(&b)).abs() < 0.03, "{} vs {}", rmse(&a), rmse(&b));
}

#[test]
fn a_realistic_recording_departs_from_the_model_and_the_default_tracks_it_as_well_as_the_plain_reference() {
    // The realistic preset (wheels off their radius, a biased gyro, coarse
    // encoders, stamp jitter, late drifting ground truth, a detector with
    // object widths, its own scores and duplicates), recorded like any bag.
    let d = dir("realism");
    let (rec, map) = simulate(&d, "realistic", 120, &["--realism", "realistic"]);
    let mut f = semloc::io::mcap_file::McapFile::open(&rec).unwrap();
    let meta = f.metadata("semloc").unwrap().expect("a semloc metadata record");
    let described: Value = serde_json::from_str(&meta["realism"]).unwrap();
    assert_eq!(described["wheel_radius_error"], serde_json::json!([0.03, 0.01]), "{described}");
    let (exact, _) = simulate(&d, "exact", 120, &[]);
    let (default, o) = replay(&rec, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (reference, o) = replay(&rec, &map, &["--filter", "reference", "--particles", "5000"]);
    assert!(o.status.success(), "{:?}", text(&o));
    assert_eq!(reference["filter"], "reference", "{reference}");
    let (model, o) = replay(&exact, &map, &[]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (a, r, m) = (rmse(&default), rmse(&reference), rmse(&model));
    eprintln!(
        "RMSE after convergence: realistic default {a:.3} m, plain reference {r:.3} m; the model's own recording {m:.3} m"
    );
    assert!(m < a, "the mismatch costs accuracy: {m} vs {a}");
    assert!(
        a <= 1.1 * r,
        "the default tracks the realistic recording about as well as the plain reference: {a} vs {r}"
    );
    assert!(a < 0.5, "{a}");
    // A realism file changes a preset; a bad one names its field.
    let file = d.join("realism.json");
    std::fs::write(&file, r#"{"base": "realistic", "gyro_bias_rad_s": 0.0, "detector": {"duplicate_probability": 2}}"#)
        .unwrap();
    let o = semloc(&[
        "simulate",
        "--scenario",
        "hallway",
        "--frames",
        "5",
        "--output",
        s(&d.join("bad.mcap")),
        "--realism",
        s(&file),
    ]);
    super::common::failed(&o, 1);
    assert!(
        text(&o).1.contains("realism.json") && text(&o).1.contains("detector.duplicate_probability"),
        "{}",
        text(&o).1
    );
}
