//! `semloc map` as a user runs it: the shipped hallway recording mapped
//! (scored against its true map, written in the maps/ format and replayed
//! with), the `.rrd` checked by the pinned Rerun CLI, change detection
//! against an edited prior map, a realistic recording, a perturbed map's
//! health, a kidnapping with a hand-made map, a recording read as the
//! replay reads it (the camera mount on /tf_static, the ground truth on /tf
//! or an Odometry topic, the fault policy), and bad input.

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
    // Replayed with the built map (its covariances read from the file) the
    // default filter localizes about as well as with the true one.
    let (with_built, with_true) = (d.join("replay-built.json"), d.join("replay-true.json"));
    for (m, out) in [(&map, &with_built), (&PathBuf::from("maps/hallway.json"), &with_true)] {
        run_ok(&["replay", "recordings/hallway.mcap", "--map", s(m), "--no-rrd", "--quiet", "--summary", s(out)]);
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

/// The ids of a map file's landmarks with their positions and classes.
fn landmarks_of(map: &serde_json::Value) -> Vec<(u64, String, [f64; 2])> {
    map["landmarks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| {
            let f = |k: &str| l[k].as_f64().unwrap();
            (l["id"].as_u64().unwrap(), l["class"].as_str().unwrap().to_string(), [f("x"), f("y")])
        })
        .collect()
}

/// A realistic recording replayed with the map as a user has it (the
/// simulator's `--perturbed-map-output`: landmarks 0.2 m off per axis,
/// objects left out, phantoms, a wrong class; no uncertainty stated) and
/// with the true map stated as nothing (a hand-made map): the map's health
/// flags phantoms as missing and left-out objects as unmapped where they
/// are, raises at most one false flag with the true map, and writes its
/// verdicts to the `.rrd`; `--map-exact` takes the map as the paper does.
#[test]
fn a_perturbed_map_is_flagged_where_it_is_wrong() {
    let d = dir("perturbed");
    let (rec, world, perturbed) = (d.join("run.mcap"), d.join("world.json"), d.join("perturbed.json"));
    run_ok(&[
        "simulate",
        "--scenario",
        "hallway-realistic",
        "--seed",
        "3",
        "--output",
        s(&rec),
        "--map-output",
        s(&world),
        "--perturbed-map-output",
        s(&perturbed),
    ]);
    let (w, p) = (read_json(&world), read_json(&perturbed));
    assert!(w["landmark_defaults"]["position_sd_m"].as_f64() == Some(0.0), "the world map says it is exact");
    assert!(
        p.get("landmark_defaults").is_none() && !p["landmarks"][0].as_object().unwrap().contains_key("covariance_m2")
    );
    let (world_lm, map_lm) = (landmarks_of(&w), landmarks_of(&p));
    let in_world = |id: u64| world_lm.iter().any(|l| l.0 == id);
    let phantoms: Vec<u64> = map_lm.iter().map(|l| l.0).filter(|&id| !in_world(id)).collect();
    let left_out: Vec<&(u64, String, [f64; 2])> =
        world_lm.iter().filter(|l| !map_lm.iter().any(|m| m.0 == l.0)).collect();
    assert!(!phantoms.is_empty() && !left_out.is_empty());
    let replay = |map: &Path, extra: &[&str], name: &str| -> serde_json::Value {
        let summary = d.join(format!("summary-{name}.json"));
        let mut args = vec!["replay", s(&rec), "--map", s(map), "--init", "local", "--quiet", "--summary", s(&summary)];
        args.extend_from_slice(extra);
        let out = run_ok(&args);
        assert!(out.contains("map health:"), "{out}");
        read_json(&summary)
    };
    let rrd = d.join("perturbed.rrd");
    let sm = replay(&perturbed, &["--output", s(&rrd)], "perturbed");
    let suspects = sm["map_suspects"].as_array().unwrap();
    let kind = |k: &'static str| suspects.iter().filter(move |x| x["kind"] == k);
    let phantoms_flagged = kind("missing").filter(|x| phantoms.contains(&x["landmark"].as_u64().unwrap())).count();
    let found = left_out
        .iter()
        .filter(|l| {
            kind("unmapped").any(|x| {
                let q = x["position_m"].as_array().unwrap();
                x["class"] == l.1.as_str()
                    && (q[0].as_f64().unwrap() - l.2[0]).hypot(q[1].as_f64().unwrap() - l.2[1]) <= 1.5
            })
        })
        .count();
    assert!(
        phantoms_flagged >= 1 && found >= 1,
        "phantoms {phantoms:?} flagged {phantoms_flagged}, left out found {found}: {suspects:?}"
    );
    for x in suspects {
        assert!(x["evidence"].as_str().is_some_and(|e| e.contains("detections")), "{x}");
    }
    assert!(sm["map_landmarks"].as_array().unwrap().len() >= 20);
    // Near the true map's (0.31 m measured), the rival keeping the
    // estimate from the aliases the map's errors favour (measured: 0.41 m).
    assert!(rmse_after_convergence(&sm) < 0.8, "{}", rmse_after_convergence(&sm));
    let (ok, listing, err) = super::replay::rerun_cli(&["rrd", "print", "-v", s(&rrd)]);
    assert!(ok, "rerun rrd print: {err}");
    assert!(listing.contains("/world/map/health"), "no map health in the .rrd");
    // The map as the paper takes it: another filter, the same health report's shape.
    let exact = replay(&perturbed, &["--no-rrd", "--map-exact"], "exact");
    assert_ne!(exact["position_error_m"], sm["position_error_m"]);
    assert!(exact["filter"].as_str().unwrap().contains("map taken as exact"), "{}", exact["filter"]);
    // The true map, stating nothing (a hand-made map): at most one false flag.
    let mut hand = w.clone();
    hand.as_object_mut().unwrap().remove("landmark_defaults");
    let hand_path = d.join("hand.json");
    std::fs::write(&hand_path, hand.to_string()).unwrap();
    let t = replay(&hand_path, &["--no-rrd"], "true");
    assert!(t["map_suspects"].as_array().unwrap().len() <= 1, "{}", t["map_suspects"]);
    std::fs::remove_dir_all(&d).ok();
}

/// The position errors (m) of a replay's `--export-tum` files, frame by frame.
fn tum_position_errors(dir: &Path) -> Vec<f64> {
    let rows = |name: &str| -> Vec<[f64; 2]> {
        std::fs::read_to_string(dir.join(name))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
                [v[1], v[2]]
            })
            .collect()
    };
    let (e, g) = (rows("estimate.tum"), rows("ground_truth.tum"));
    assert_eq!(e.len(), g.len());
    e.iter().zip(&g).map(|(e, g)| (e[0] - g[0]).hypot(e[1] - g[1])).collect()
}

#[test]
fn a_kidnapping_with_a_hand_made_map_is_reported_and_recovered_by_the_rival() {
    let d = dir("kidnap");
    let (rec, world) = (d.join("run.mcap"), d.join("world.json"));
    let kidnap = 150;
    run_ok(&[
        "simulate",
        "--scenario",
        "fig4",
        "--seed",
        "2",
        "--kidnap",
        &kidnap.to_string(),
        "--output",
        s(&rec),
        "--map-output",
        s(&world),
    ]);
    // The true map as a hand-made one states it: no uncertainty, so the
    // unstated defaults, and the rival hypothesis runs (docs/filter.md).
    let mut hand = read_json(&world);
    hand.as_object_mut().unwrap().remove("landmark_defaults");
    let hand_path = d.join("hand.json");
    std::fs::write(&hand_path, hand.to_string()).unwrap();
    let replay = |extra: &[&str], name: &str| -> (Vec<u64>, Vec<f64>) {
        let (summary, tum) = (d.join(format!("summary-{name}.json")), d.join(format!("tum-{name}")));
        let mut args = vec!["replay", s(&rec), "--map", s(&hand_path), "--init", "local", "--quiet", "--no-rrd"];
        args.extend_from_slice(&["--summary", s(&summary), "--export-tum", s(&tum)]);
        args.extend_from_slice(extra);
        run_ok(&args);
        let sm = read_json(&summary);
        let lost = sm["self_lost_frames"].as_array().unwrap().iter().map(|f| f.as_u64().unwrap()).collect();
        (lost, tum_position_errors(&tum))
    };
    let (lost, errors) = replay(&[], "rival");
    // Reported lost within 10 frames of the kidnapping (measured: 7), never before it.
    assert!(lost.iter().all(|f| *f >= kidnap), "{lost:?}");
    assert!(lost.first().is_some_and(|f| *f <= kidnap + 10), "{lost:?}");
    // Carried over 5 m, and found again: the last 100 frames under 1 m (measured: 0.42 m at most).
    assert!(errors[kidnap as usize] > 5.0, "{}", errors[kidnap as usize]);
    let worst_end = errors[errors.len() - 100..].iter().copied().fold(0.0, f64::max);
    assert!(worst_end < 1.0, "{worst_end}");
    // Without the rival (the explorers inside the belief) it says so later, if at all (measured: never).
    let (lost_without, _) = replay(&["--without", "rival"], "without");
    let after = |lost: &[u64]| lost.iter().copied().find(|f| *f >= kidnap).unwrap_or(u64::MAX);
    assert!(after(&lost_without) > after(&lost), "{lost_without:?} against {lost:?}");
    std::fs::remove_dir_all(&d).ok();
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
    // Each change with its evidence: the frames fit better with it, by the detections it rests on.
    for c in read_json(&summary)["changes"].as_array().unwrap() {
        let (nats, detections) = (c["nats"].as_f64().unwrap(), c["detections"].as_f64().unwrap());
        assert!(nats >= 3.0 && detections >= 3.0, "{c}");
        assert_eq!(c["seen_by"], serde_json::json!(["recordings/hallway.mcap"]), "{c}");
    }
    assert!(out.contains(" nats, ") && out.contains(" detections)"), "{out}");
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

/// Simulates the hallway (seed 3, 240 frames, ROS 2) with `extra`; the true map beside it.
fn hallway_bag(d: &Path, name: &str, extra: &[&str]) -> (PathBuf, PathBuf) {
    let (rec, truth) = (d.join(format!("{name}.mcap")), d.join("true.json"));
    let mut args = vec!["simulate", "--scenario", "hallway", "--seed", "3", "--format", "ros2"];
    args.extend(["--output", s(&rec), "--map-output", s(&truth)]);
    args.extend(extra);
    run_ok(&args);
    (rec, truth)
}

/// `semloc map` on `rec` scored against `truth`: the summary and stderr.
fn map_scored(rec: &Path, truth: &Path, extra: &[&str]) -> (serde_json::Value, String) {
    let (out, summary) = (rec.with_extension("map.json"), rec.with_extension("summary.json"));
    let mut args =
        vec!["map", s(rec), "--true-map", s(truth), "--output", s(&out), "--summary", s(&summary), "--quiet"];
    args.extend(extra);
    let o = semloc(&args);
    let (_, err) = text(&o);
    assert!(o.status.success(), "semloc {args:?}: {err}");
    (read_json(&summary), err)
}

#[test]
fn a_camera_on_tf_static_and_ground_truth_on_tf_map_as_well_as_a_centred_camera() {
    let d = dir("mounted");
    let (centred, truth) = hallway_bag(&d, "centred", &[]);
    // The camera 0.3 m ahead, 0.15 m left, turned 20 deg, only on /tf_static; the ground truth only on /tf.
    let (mounted, _) = hallway_bag(&d, "mounted", &["--camera-mount", "0.3,0.15,20", "--ground-truth-as", "tf"]);
    let (c, _) = map_scored(&centred, &truth, &[]);
    let (m, err) = map_scored(&mounted, &truth, &[]);
    for said in [
        "ground truth from tf (map -> base_link)",
        "camera mount from /tf_static (base_link -> camera_optical_frame): x 0.300 m, y 0.150 m, yaw 20.00 deg",
    ] {
        assert!(err.contains(said), "{err}");
        assert!(m["sources"].as_array().unwrap().iter().any(|v| v.as_str() == Some(said)), "{}", m["sources"]);
    }
    let ((rc, sc, ec), (rm, sm, em)) = (score(&c), score(&m));
    assert!(rc >= 0.85 && rm >= rc - 0.07, "recall: mounted {rm:.2}, centred {rc:.2}");
    assert!(sm <= sc + 0.07, "spurious: mounted {sm:.2}, centred {sc:.2}");
    assert!(em <= 1.25 * ec + 0.03, "median error: mounted {em:.3} m, centred {ec:.3} m");
    // The mount matters: a configuration that puts the camera at the centre (and wins over /tf_static) maps badly.
    let o = semloc(&["replay", s(&centred), "--map", s(&truth), "--no-rrd", "--print-config"]);
    let (_, printed) = text(&o);
    assert!(o.status.success(), "{printed}");
    let centre = d.join("centred-camera.json");
    std::fs::write(&centre, &printed[printed.find('{').unwrap()..=printed.rfind('}').unwrap()]).unwrap();
    let (i, err) = map_scored(&mounted, &truth, &["--config", s(&centre)]);
    assert!(err.contains("differs from /tf_static's base_link -> camera_optical_frame"), "{err}");
    let (ri, _, ei) = score(&i);
    assert!(ri < 0.5 * rm || ei > 2.0 * em, "ignoring the mount: recall {ri:.2}, median error {ei:.3} m");
    // calibrate reads the mount and the ground truth the same way, and writes the mount into the configuration.
    let sensor = d.join("sensor.json");
    run_ok(&["calibrate", s(&mounted), "--map", s(&truth), "--output", s(&sensor), "--bootstrap", "0"]);
    let config = read_json(&sensor);
    let camera = &config["camera"];
    let f = |k: &str| camera[k].as_f64().unwrap();
    assert!(
        (f("x_m") - 0.3).abs() < 1e-9 && (f("y_m") - 0.15).abs() < 1e-9 && (f("yaw_deg") - 20.0).abs() < 1e-6,
        "{camera}"
    );
    let sigma = config["observation"]["sigma_bearing_deg"].as_f64().unwrap();
    assert!((sigma - 4.0).abs() < 0.5, "the bearing noise with the mount: {sigma} deg (simulated: 4)");
}

#[test]
fn a_detector_silent_on_empty_frames_maps_and_calibrates_as_one_that_is_not() {
    let d = dir("silent");
    let (talking, truth) = hallway_bag(&d, "talking", &[]);
    // No detection message where the detector saw nothing; CameraInfo at every frame (the camera's clock).
    let (silent, _) = hallway_bag(&d, "silent", &["--silent-detector"]);
    let (a, _) = map_scored(&talking, &truth, &[]);
    let (b, err) = map_scored(&silent, &truth, &[]);
    assert!(err.contains("with no detection message: frames that saw nothing"), "{err}");
    for key in ["frames", "detections", "landmarks", "against_true_map"] {
        assert_eq!(a[key], b[key], "{key}");
    }
    let estimates = |rec: &Path| {
        let (sensor, summary) = (rec.with_extension("sensor.json"), rec.with_extension("calibration.json"));
        run_ok(
            &["calibrate", s(rec), "--map", s(&truth), "--output", s(&sensor), "--bootstrap", "0"]
                .iter()
                .copied()
                .chain(["--summary", s(&summary)])
                .collect::<Vec<_>>(),
        );
        read_json(&sensor)["detection"].clone()
    };
    assert_eq!(estimates(&talking), estimates(&silent), "the misses of the empty frames count");
}

#[test]
fn ground_truth_as_odometry_and_the_fault_policy() {
    let d = dir("odometry");
    // Ground truth as nav_msgs/Odometry on /ground_truth/odom; three NaN gyro readings and three glitched detection stamps.
    let (rec, truth) =
        hallway_bag(&d, "odom", &["--ground-truth-as", "odometry", "--inject-faults", "nan-imu,future-stamp"]);
    let out = d.join("never.json");
    let base = ["map", s(&rec), "--true-map", s(&truth), "--quiet"];
    // Not a pose topic: named, it is the ground truth; unnamed, the error says what was looked for.
    let e = run_err(&[&base[..], &["--output", s(&out)]].concat());
    assert!(
        e.contains("no ground truth") && e.contains("--ground-truth-topic") && e.contains("map to base_link"),
        "{e}"
    );
    let gt = ["--ground-truth-topic", "/ground_truth/odom"];
    let (m, err) = map_scored(&rec, &truth, &gt);
    assert!(err.contains("ground truth from /ground_truth/odom"), "{err}");
    assert!(
        err.contains("skipped (broken) /detections: stamp far from log time: 3; /imu/data: not finite: 3"),
        "{err}"
    );
    let (recall, _, median) = score(&m);
    assert!(recall >= 0.85 && median < 0.25, "recall {recall:.2}, median error {median:.3} m");
    // --strict stops at the first broken message, naming it; nothing is written.
    let e = run_err(&[&base[..], &gt, &["--output", s(&out), "--strict"]].concat());
    assert!(e.contains("topic /imu/data") && e.contains("angular_velocity.z") && e.contains("(--strict)"), "{e}");
    assert!(!out.exists());
    // Past --max-skipped-fraction the map is written and the command fails, naming the topic.
    let e = run_err(&[&base[..], &gt, &["--output", s(&out), "--max-skipped-fraction", "0.01"]].concat());
    assert!(e.contains("/detections skipped ") && e.contains("--max-skipped-fraction 0.01"), "{e}");
    assert!(!e.contains("/imu/data skipped"), "3 of 24,000 IMU messages are under 1 %: {e}");
    assert!(out.exists(), "the map is written before the failure");
    // calibrate reads the same way.
    let sensor = d.join("sensor.json");
    let cal = ["calibrate", s(&rec), "--map", s(&truth), "--output", s(&sensor), "--bootstrap", "0"];
    let e = run_err(&[&cal[..], &gt, &["--strict"]].concat());
    assert!(e.contains("(--strict)"), "{e}");
    let o = semloc(&[&cal[..], &gt].concat());
    let (_, err) = text(&o);
    assert!(o.status.success() && err.contains("ground truth from /ground_truth/odom"), "{err}");
}

#[test]
fn three_runs_through_one_world_map_it_better_than_one() {
    let d = dir("runs");
    // The office as the realistic preset records it, driven three times (one world: --seed; fresh noise: --run-seed).
    let truth = d.join("true.json");
    let runs: Vec<PathBuf> = (1..=3)
        .map(|k| {
            let rec = d.join(format!("run{k}.mcap"));
            let seed = (100 + k).to_string();
            run_ok(
                &["simulate", "--scenario", "office", "--realism", "realistic", "--seed", "1", "--run-seed", &seed]
                    .iter()
                    .copied()
                    .chain(["--format", "ros2", "--output", s(&rec), "--map-output", s(&truth)])
                    .collect::<Vec<_>>(),
            );
            rec
        })
        .collect();
    let (one, _) = map_scored(&runs[0], &truth, &[]);
    let (plot, rrd) = (d.join("runs.png"), d.join("runs.rrd"));
    let extra = [s(&runs[1]), s(&runs[2]), "--plot", s(&plot), "--rrd", s(&rrd)];
    let (three, err) = map_scored(&runs[0], &truth, &extra);
    for k in 1..=3 {
        assert!(err.contains(&format!("run {k}/3 ")), "{err}");
    }
    let ((r1, s1, e1), (r3, s3, e3)) = (score(&one), score(&three));
    // One run: 22 of 28 recalled; three: 40 of 45, the objects seen often in any run.
    assert!(r3 >= 0.85 && r3 >= r1 + 0.05, "recall: three runs {r3:.2}, one {r1:.2}");
    assert!(s3 <= s1 + 0.05 && e3 <= e1 * 1.2 + 0.02, "spurious {s3:.2} / {s1:.2}, median error {e3:.3} / {e1:.3} m");
    // Each run's part, and each landmark's detections per run.
    let parts = three["runs"].as_array().unwrap();
    assert_eq!(parts.len(), 3);
    let frames: u64 = parts.iter().map(|r| r["frames"].as_u64().unwrap()).sum();
    assert_eq!(three["frames"].as_u64(), Some(frames));
    for (k, r) in parts.iter().enumerate() {
        assert_eq!(r["recording"].as_str(), Some(s(&runs[k])));
        assert!(r["explained_detections"].as_u64().unwrap() > 100 && r["landmarks_seen"].as_u64().unwrap() > 25, "{r}");
    }
    for l in three["landmarks"].as_array().unwrap() {
        assert_eq!(l["per_run"].as_array().unwrap().len(), 3, "{l}");
    }
    let (ok, _, err) = super::replay::rerun_cli(&["rrd", "verify", s(&rrd)]);
    assert!(ok && plot.exists(), "rerun rrd verify: {err}");
    // Change detection from two runs: the true map without the object the runs saw most is the prior; both
    // runs detected what is added there, with the evidence to show for it.
    let most = three["landmarks"]
        .as_array()
        .unwrap()
        .iter()
        .max_by_key(|l| l["per_run"].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).sum::<u64>())
        .unwrap();
    let at = [most["x"].as_f64().unwrap(), most["y"].as_f64().unwrap()];
    let mut prior = read_json(&truth);
    let landmarks = prior["landmarks"].as_array_mut().unwrap();
    let dist = |l: &serde_json::Value| (l["x"].as_f64().unwrap() - at[0]).hypot(l["y"].as_f64().unwrap() - at[1]);
    let nearest = landmarks.iter().map(dist).enumerate().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    landmarks.remove(nearest);
    let prior_path = d.join("prior.json");
    std::fs::write(&prior_path, serde_json::to_string(&prior).unwrap()).unwrap();
    let (after, _) = map_scored(&runs[1], &truth, &[s(&runs[2]), "--prior-map", s(&prior_path)]);
    let changes = after["changes"].as_array().unwrap();
    let added = changes
        .iter()
        .find(|c| {
            c["change"] == "added"
                && (c["to"][0].as_f64().unwrap() - at[0]).hypot(c["to"][1].as_f64().unwrap() - at[1]) < 1.0
        })
        .unwrap_or_else(|| panic!("the removed object is not reported added near {at:?}: {changes:?}"));
    assert_eq!(added["seen_by"], serde_json::json!([s(&runs[1]), s(&runs[2])]), "{added}");
    assert!(added["nats"].as_f64().unwrap() > 10.0 && added["detections"].as_f64().unwrap() > 10.0, "{added}");
    // Runs whose cameras sit apart on /tf_static (the configuration leaving the mount open) are not mixed into one map.
    let (a, _) = hallway_bag(&d, "mounted-a", &["--camera-mount", "0.3,0,0"]);
    let (b, _) = hallway_bag(&d, "mounted-b", &["--camera-mount", "0.1,0,0"]);
    let e = run_err(&["map", s(&a), s(&b), "--output", s(&d.join("never.json")), "--quiet"]);
    assert!(e.contains("the cameras differ") && e.contains("mounted-b.mcap"), "{e}");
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
