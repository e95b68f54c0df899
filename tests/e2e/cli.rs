//! Process-level tests of the `semloc` binary.

use std::path::Path;
use std::process::Command;

use super::common::{oracle_script, semloc, text, third_party};

#[test]
fn version_and_help() {
    let o = semloc(&["--version"]);
    assert!(o.status.success());
    assert!(text(&o).0.starts_with(&format!("semloc {}", env!("CARGO_PKG_VERSION"))));
    let o = semloc(&["--help"]);
    assert!(o.status.success());
    assert!(text(&o).0.contains("likelihood"));
}

#[test]
fn bad_arguments_are_usage_errors_that_list_the_choices() {
    for (args, expected) in [
        (&["likelihood", "--pose", "1,2,3"][..], "--map <MAP>"),
        (
            &["likelihood", "--map", "maps/demo.json", "--pose", "0,0,0", "--method", "magic"][..],
            "[possible values: auto, exact, gated, approximate, theorem1-ryser]",
        ),
        (
            &["replay", "recordings/hallway.mcap", "--map", "maps/hallway.json", "--association", "nn"][..],
            "[possible values: rfs, mld]",
        ),
        (
            &["replay", "recordings/hallway.mcap", "--map", "maps/hallway.json", "--without", "kld,magic"][..],
            "[possible values: area, proposal, augmented, kld, check, rival]",
        ),
        (
            &["simulate", "--scenario", "fig4", "--format", "xml", "--output", "x.mcap"][..],
            "[possible values: ros2, json]",
        ),
    ] {
        let o = semloc(args);
        let err = super::common::failed(&o, 2);
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}

/// Parses the "method  value" rows of the likelihood table.
fn table(stdout: &str) -> Vec<(String, f64)> {
    stdout
        .lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            let name = it.next()?.to_string();
            let value: f64 = it.next()?.parse().ok()?;
            ["auto", "exact", "gated", "approximate", "theorem1-ryser"]
                .contains(&name.as_str())
                .then_some((name, value))
        })
        .collect()
}

#[test]
fn likelihood_on_the_demo_map_agrees_across_methods_and_prefers_the_true_pose() {
    assert!(Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/demo.json").exists());
    // Detections consistent with the pose (0, 0, 0): door 0 at atan2(1.5, 5) = 16.7 deg,
    // chair 2 at atan2(0.8, 3) = 14.9 deg, plus one false alarm.
    let dets = ["--detection", "door:0.8:16.7", "--detection", "chair:0.6:14.9", "--detection", "door:0.3:-40"];
    let run = |pose: &str| {
        let mut args = vec!["likelihood", "--map", "maps/demo.json", "--pose", pose];
        args.extend(dets);
        let o = semloc(&args);
        let (out, err) = text(&o);
        assert!(o.status.success(), "stderr: {err}");
        (table(&out), out)
    };
    let (at_truth, out) = run("0,0,0");
    assert_eq!(at_truth.len(), 5, "{out}");
    let exact = at_truth.iter().find(|(n, _)| n == "exact").unwrap().1;
    for (name, v) in &at_truth {
        let tol = if name == "approximate" { 0.5 } else { 1e-8 };
        assert!((v - exact).abs() <= tol, "{name}: {v} vs exact {exact}");
    }
    assert!(out.contains("detection 0 (door 0.80 at +16.7 deg): landmark 0"), "{out}");
    assert!(out.contains("detection 1 (chair 0.60 at +14.9 deg): landmark 2"), "{out}");
    assert!(out.contains("detection 2 (door 0.30 at -40.0 deg): clutter"), "{out}");
    let (shifted, _) = run("1,-1,20");
    let shifted_exact = shifted.iter().find(|(n, _)| n == "exact").unwrap().1;
    assert!(exact > shifted_exact + 1.0, "true pose {exact} vs shifted {shifted_exact}");
}

#[test]
fn bad_input_gives_clear_errors() {
    let cases: &[(&[&str], &str)] = &[
        (&["likelihood", "--map", "maps/missing.json", "--pose", "0,0,0"], "maps/missing.json: cannot read"),
        (&["likelihood", "--map", "maps/demo.json", "--pose", "0,0"], "expected X,Y,YAW_DEG"),
        (&["likelihood", "--map", "maps/demo.json", "--pose", "0,a,0"], "Y \"a\" is not a number"),
        (
            &["likelihood", "--map", "maps/demo.json", "--pose", "0,0,0", "--detection", "sofa:0.5:3"],
            "unknown class \"sofa\"",
        ),
        (
            &["likelihood", "--map", "maps/demo.json", "--pose", "0,0,0", "--detection", "door:0.5:80"],
            "outside the field of view",
        ),
        (
            &["likelihood", "--map", "maps/demo.json", "--pose", "0,0,0", "--detection", "door:5:3"],
            "outside the score range",
        ),
        (&["likelihood", "--map", "maps/demo.json", "--pose", "0,0,0", "--clutter-rate", "-1"], "clutter.rate"),
        (&["likelihood", "--map", "Cargo.toml", "--pose", "0,0,0"], "Cargo.toml: invalid map JSON"),
    ];
    for (args, expected) in cases {
        let o = semloc(args);
        let err = super::common::failed(&o, 1);
        assert!(err.starts_with("Error: ") && err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

fn third_party_arg(name: &str) -> String {
    third_party(name).to_string_lossy().into_owned()
}

#[test]
fn inspect_lists_channels_counts_rates_and_roles() {
    let o = semloc(&["inspect", &third_party_arg("robot_localization_jackal_test2.mcap")]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("channels: 2"), "{out}");
    let imu = out.lines().find(|l| l.contains("/imu/data")).unwrap();
    let cols: Vec<&str> = imu.split_whitespace().collect();
    // id topic schema encoding schema-encoding messages rate role
    assert_eq!(&cols[2..6], ["sensor_msgs/msg/Imu", "cdr", "ros2msg", "3061"], "{imu}");
    let rate: f64 = cols[6].parse().unwrap();
    assert!((rate - 50.0).abs() < 1.0, "the Jackal IMU runs at about 50 Hz: {rate}");
    assert_eq!(cols[7], "imu");
    let odom = out.lines().find(|l| l.contains("/jackal_velocity_controller/odom")).unwrap();
    assert!(
        odom.contains("nav_msgs/msg/Odometry") && odom.contains(" 3060 ") && odom.trim_end().ends_with("odometry"),
        "{odom}"
    );

    let o = semloc(&["inspect", &third_party_arg("rosbags-rs_test_bag_mcap.mcap")]);
    assert!(o.status.success(), "{:?}", text(&o));
    let (out, _) = text(&o);
    assert!(out.contains("channels: 94"), "{out}");
    let roles = out.lines().filter(|l| !l.contains("none (") && l.contains("/test/") && l.starts_with("  ")).count();
    // Imu, JointState, Odometry, PoseWithCovarianceStamped, CameraInfo, TFMessage; Image and CompressedImage (ambiguous).
    assert_eq!(roles, 8, "{out}");
    // Then what a replay would use.
    assert!(
        out.contains("ground truth: topic /test/geometry_msgs/pose_with_covariance_stamped")
            && out.contains("transforms: test_frame -> child_frame"),
        "{out}"
    );
    assert!(out.contains("none (type std_msgs/msg/String has no role)") || out.contains("has no role"), "{out}");

    let o = semloc(&["inspect", &third_party_arg("rosbag2_wrong_rmw_test_0.mcap")]);
    let (out, _) = text(&o);
    assert!(out.contains("none (message encoding \"wrong_format\" is not cdr)"), "{out}");

    let o = semloc(&["inspect", "Cargo.toml"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("Cargo.toml: not an MCAP file"), "{err}");
}

/// (scenario, frames) of the shipped recordings (recordings/README.md).
const SHIPPED: [(&str, u64); 5] = [("hallway", 240), ("fig4", 462), ("fig5", 300), ("fig9", 400), ("office", 300)];

#[test]
fn inspect_reports_every_shipped_recording() {
    for (name, frames) in SHIPPED {
        let path = format!("recordings/{name}.mcap");
        let o = semloc(&["inspect", &path]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{path}: {err}");
        // The hallway also has its camera's images (recordings/README.md).
        assert!(out.contains(if name == "hallway" { "channels: 6" } else { "channels: 5" }), "{out}");
        assert!(out.contains(&format!("time range: 0 .. {} ns", frames * 1_000_000_000)), "{out}");
        let expect = [
            ("/imu/data", "sensor_msgs/msg/Imu", 100 * frames + 1, "100.00", "imu"),
            ("/joint_states", "sensor_msgs/msg/JointState", 40 * frames + 1, "40.00", "encoders"),
            ("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", 10 * frames + 1, "10.00", "ground-truth"),
            ("/detections", "vision_msgs/msg/Detection2DArray", frames, "1.00", "detections"),
        ];
        for (topic, schema, count, rate, role) in expect {
            let line = out
                .lines()
                .find(|l| l.split_whitespace().nth(1) == Some(topic))
                .unwrap_or_else(|| panic!("{path}: no {topic}"));
            let cols: Vec<&str> = line.split_whitespace().collect();
            assert_eq!(cols[2..8], [schema, "cdr", "ros2msg", &count.to_string(), rate, role], "{path}: {line}");
        }
        assert!(
            out.lines().any(|l| l.contains("/camera/camera_info") && l.trim_end().ends_with("camera-info")),
            "{out}"
        );
        if name == "hallway" {
            let line = out.lines().find(|l| l.contains("/camera/image_raw/compressed")).expect("the image topic");
            assert!(line.contains("sensor_msgs/msg/CompressedImage") && line.trim_end().ends_with("image"), "{line}");
        }
    }
}

#[test]
fn simulate_writes_json_and_ros2_recordings_with_their_map() {
    let dir = std::env::temp_dir().join(format!("semloc-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for format in ["json", "ros2"] {
        let rec = dir.join(format!("fig4-{format}.mcap"));
        let map = dir.join("fig4.json");
        let o = semloc(&[
            "simulate",
            "--scenario",
            "fig4",
            "--frames",
            "5",
            "--format",
            format,
            "--output",
            rec.to_str().unwrap(),
            "--map-output",
            map.to_str().unwrap(),
        ]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{err}");
        assert!(out.contains("5 frames"), "{out}");
        let o = semloc(&["inspect", rec.to_str().unwrap()]);
        assert!(o.status.success(), "{:?}", text(&o));
        let (out, _) = text(&o);
        let enc = if format == "json" { "json" } else { "cdr" };
        let detections = out.lines().find(|l| l.contains("/detections")).unwrap();
        assert!(detections.contains(enc) && detections.trim_end().ends_with("detections"), "{out}");
        // The map written beside it is the shipped one for the same seed.
        assert_eq!(std::fs::read_to_string(&map).unwrap(), std::fs::read_to_string("maps/fig4.json").unwrap());
    }
    let o = semloc(&["simulate", "--scenario", "mars", "--output", dir.join("x.mcap").to_str().unwrap()]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("unknown scenario \"mars\""), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_recordings_give_errors_naming_the_file_and_topic() {
    let dir = std::env::temp_dir().join(format!("semloc-badrec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let full = std::fs::read("recordings/hallway.mcap").unwrap();
    let truncated = dir.join("truncated.mcap");
    std::fs::write(&truncated, &full[..full.len() / 2]).unwrap();
    let mut corrupt = full.clone();
    // 64 bytes inside the first chunk's compressed records (the probe reads it).
    let first = mcap::read::Summary::read(&full).unwrap().unwrap().chunk_indexes[0].chunk_start_offset as usize + 200;
    for b in &mut corrupt[first..first + 64] {
        *b ^= 0x5a;
    }
    let corrupt_path = dir.join("corrupt.mcap");
    std::fs::write(&corrupt_path, &corrupt).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["inspect".into(), truncated.to_string_lossy().into()], "truncated.mcap: cannot read the summary"),
        (vec!["inspect".into(), corrupt_path.to_string_lossy().into()], "corrupt.mcap: chunk at byte"),
        (
            vec!["inspect".into(), "recordings/hallway.mcap".into(), "--imu-topic".into(), "/amcl_pose".into()],
            "topic /amcl_pose has type geometry_msgs/msg/PoseWithCovarianceStamped",
        ),
        (
            vec!["inspect".into(), "recordings/hallway.mcap".into(), "--detections-topic".into(), "/nope".into()],
            "--detections-topic /nope: no such topic",
        ),
        (vec!["inspect".into(), "missing.mcap".into()], "missing.mcap: cannot read"),
    ];
    for (args, expected) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = semloc(&args);
        let err = super::common::failed(&o, 1);
        assert!(err.contains(expected) && !err.contains("panicked"), "{args:?}: {err}");
    }
    // An override that fits moves the role.
    let o = semloc(&["inspect", "recordings/hallway.mcap", "--imu-topic", "/imu/data"]);
    assert!(o.status.success());
    // Required roles: present, missing, and an unknown encoding (rosbag2's wrong_rmw_test).
    let o = semloc(&["inspect", "recordings/hallway.mcap", "--require", "imu,encoders,detections,camera-info"]);
    assert!(o.status.success(), "{}", text(&o).1);
    let o = semloc(&["inspect", "recordings/hallway.mcap", "--require", "odometry"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("hallway.mcap: no topic for the odometry role"), "{err}");
    let o = semloc(&["inspect", &third_party_arg("rosbag2_wrong_rmw_test_0.mcap"), "--require", "imu"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("no topic for the imu role"), "{err}");
    let o = semloc(&["inspect", &third_party_arg("rosbag2_wrong_rmw_test_0.mcap"), "--imu-topic", "/test_topic"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("\"wrong_format\" is not cdr"), "{err}");
    // A chunk whose stored CRC does not match its content.
    let summary = mcap::read::Summary::read(&full).unwrap().unwrap();
    let mut bad_crc = full.clone();
    bad_crc[summary.chunk_indexes[0].chunk_start_offset as usize + 33] ^= 0xff;
    let crc_path = dir.join("crc.mcap");
    std::fs::write(&crc_path, &bad_crc).unwrap();
    let o = semloc(&["inspect", crc_path.to_str().unwrap()]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("crc.mcap: chunk at byte") && err.contains("CRC mismatch"), "{err}");
    // A map with an unknown class.
    let bad_map = dir.join("bad-map.json");
    std::fs::write(&bad_map, r#"{"classes":["door"],"landmarks":[{"id":1,"class":"sofa","x":1,"y":2}]}"#).unwrap();
    let o = semloc(&["likelihood", "--map", bad_map.to_str().unwrap(), "--pose", "0,0,0"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("bad-map.json: landmarks[0].class: unknown class \"sofa\""), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn inspect_tables_match_the_reference_reader_on_every_third_party_file() {
    let python = super::common::python();
    let script = oracle_script("channel_counts.py");
    let files = [
        "rosbags-rs_test_bag_mcap.mcap",
        "rosbag2_cdr_test_0.mcap",
        "rosbag2_wrong_rmw_test_0.mcap",
        "rosbag2_talker.mcap",
        "robot_localization_jackal_test2.mcap",
    ];
    for name in files {
        let path = third_party_arg(name);
        let o = Command::new(&python).arg(&script).arg(&path).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let expected: Vec<serde_json::Value> =
            String::from_utf8(o.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let o = semloc(&["inspect", &path]);
        let (out, err) = text(&o);
        assert!(o.status.success(), "{name}: {err}");
        assert!(out.contains(&format!("channels: {}", expected.len())), "{name}: {out}");
        for ch in &expected {
            let id = ch["id"].as_u64().unwrap().to_string();
            let line = out
                .lines()
                .find(|l| l.split_whitespace().next() == Some(id.as_str()))
                .unwrap_or_else(|| panic!("{name}: channel {id}"));
            let cols: Vec<&str> = line.split_whitespace().collect();
            let want = [
                ch["topic"].as_str().unwrap(),
                ch["schema"].as_str().unwrap(),
                ch["encoding"].as_str().unwrap(),
                ch["schema_encoding"].as_str().unwrap(),
            ];
            assert_eq!(cols[1..5], want, "{name}: {line}");
            assert_eq!(cols[5], ch["count"].as_u64().unwrap().to_string(), "{name}: {line}");
        }
    }
}

#[test]
fn inspect_shows_an_ambiguous_role_instead_of_failing() {
    let path = std::env::temp_dir().join(format!("semloc-ambiguous-{}.mcap", std::process::id()));
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::Writer::new(file).unwrap();
        let sid = w.add_schema("semloc/Imu", "jsonschema", b"{}").unwrap();
        let enc = w.add_schema("semloc/WheelEncoders", "jsonschema", b"{}").unwrap();
        for (k, (topic, schema)) in [("/imu1", sid), ("/imu2", sid), ("/wheels", enc)].into_iter().enumerate() {
            let ch = w.add_channel(schema, topic, "json", &Default::default()).unwrap();
            let body = if schema == sid { r#"{"yaw_rate_rad_s": 0.1}"# } else { r#"{"left_rad": 0, "right_rad": 0}"# };
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32,
                log_time: k as u64,
                publish_time: k as u64,
            };
            w.write_to_known_channel(&h, body.as_bytes()).unwrap();
        }
        w.finish().unwrap();
    }
    let p = path.to_str().unwrap();
    let o = semloc(&["inspect", p]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(out.matches("imu? (ambiguous: choose with --imu-topic)").count(), 2, "{out}");
    assert!(out.lines().any(|l| l.contains("/wheels") && l.trim_end().ends_with("encoders")), "{out}");
    assert!(out.contains("warning: several topics could be the imu role (/imu1, /imu2)"), "{out}");
    let o = semloc(&["inspect", p, "--require", "imu"]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("several topics could be the imu role"), "{err}");
    let o = semloc(&["inspect", p, "--imu-topic", "/imu2", "--require", "imu,encoders"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.lines().any(|l| l.contains("/imu2") && l.trim_end().ends_with(" imu")), "{out}");
    std::fs::remove_file(&path).ok();
}
