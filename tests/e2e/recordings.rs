//! Recordings: simulated runs written as ROS 2 and JSON MCAP read back to the
//! same inputs; role assignment and its errors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::common::third_party;
use semloc::geometry::{Pose2, wrap_angle};
use semloc::io::recording::{MessageEncoding, ReadOptions, Recording};
use semloc::model::{SensorModel, SensorModelParams};
use semloc::replay::input::Role;
use semloc::replay::input::{Camera, Input};
use semloc::sim::write::{WriteOptions, write_sim_run};
use semloc::sim::{SensorEvent, SimParams, SimRun, random_map, simulate, square_tour};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("semloc-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn small_run() -> (SensorModel, SimRun) {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let map = random_map(model.classes(), 45, 25.0, 5).unwrap();
    let run =
        simulate(&model, &map, Pose2::new(3.0, 3.0, 0.0), &square_tour(25.0), 1, 12, &SimParams::default(), 5).unwrap();
    (model, run)
}

/// Writes `run` as the simulator does by default (the model's angle of view,
/// no metadata, no faults).
fn write_plain(path: &Path, run: &SimRun, model: &SensorModel, encoding: MessageEncoding) {
    let camera = Camera::with_fov(model.params().detection.fov_rad);
    write_sim_run(path, run, encoding, &camera, (0.02, 0.01), &BTreeMap::new(), &WriteOptions::default()).unwrap();
}

fn read_all(path: &Path) -> (Vec<(Role, String)>, Vec<Input>) {
    let mut rec = Recording::open(path, &ReadOptions::default()).unwrap();
    let roles = rec.roles();
    let with_times = rec.inputs().unwrap().collect::<Result<Vec<_>, _>>().unwrap();
    // Stamps equal log times in what the simulator writes: the reorder window changes nothing.
    let mut rec = Recording::open(path, &ReadOptions::default()).unwrap();
    let mut ordered = rec.inputs_by_stamp(500_000_000).unwrap();
    let by_stamp: Vec<Input> = ordered.by_ref().collect::<Result<_, _>>().unwrap();
    let late = ordered.late();
    let inputs: Vec<Input> = with_times
        .into_iter()
        .map(|(t, i)| {
            assert_eq!(t as i64, i.t_ns());
            i
        })
        .collect();
    assert_eq!(late, 0);
    assert_eq!(by_stamp, inputs);
    (roles, inputs)
}

/// Compares read-back inputs with the simulated events (`exact`: bit for bit;
/// otherwise angles through quaternions and pixel columns to 1e-12).
fn check_round_trip(run: &SimRun, classes: &[String], inputs: &[Input], exact: bool) {
    // (Camera images are no simulated sensor event: drawn when writing.)
    let inputs: Vec<&Input> =
        inputs.iter().filter(|i| !matches!(i, Input::CameraInfo { .. } | Input::CameraImage { .. })).collect();
    assert_eq!(inputs.len(), run.events.len());
    let close = |a: f64, b: f64| if exact { a.to_bits() == b.to_bits() } else { (a - b).abs() < 1e-12 };
    for (i, e) in inputs.iter().zip(&run.events) {
        assert_eq!(i.t_ns(), e.t_ns());
        match (i, e) {
            (Input::Imu { yaw_rate_rad_s: a, .. }, SensorEvent::Imu { yaw_rate_rad_s: b, .. }) => {
                assert_eq!(a.to_bits(), b.to_bits())
            }
            (Input::Encoders { left_rad, right_rad, .. }, SensorEvent::Encoders { left_rad: l, right_rad: r, .. }) => {
                assert_eq!((left_rad.to_bits(), right_rad.to_bits()), (l.to_bits(), r.to_bits()))
            }
            (Input::GroundTruth { pose, .. }, SensorEvent::GroundTruth { pose: p, .. }) => {
                assert_eq!((pose.x.to_bits(), pose.y.to_bits()), (p.x.to_bits(), p.y.to_bits()));
                assert!(close(wrap_angle(pose.theta - p.theta) + p.theta, p.theta), "{} vs {}", pose.theta, p.theta);
            }
            (Input::Detections { detections, .. }, SensorEvent::Detections { detections: d, .. }) => {
                assert_eq!(detections.len(), d.len());
                for (x, y) in detections.iter().zip(d) {
                    assert_eq!(x.class, classes[y.class.0]);
                    assert_eq!(x.score.to_bits(), y.score.to_bits());
                    assert!(close(x.bearing_rad, y.bearing_rad), "{} vs {}", x.bearing_rad, y.bearing_rad);
                }
            }
            other => panic!("mismatched kinds {other:?}"),
        }
    }
}

#[test]
fn simulated_runs_round_trip_through_ros2_and_json_mcap() {
    let (model, run) = small_run();
    let camera = Camera::with_fov(model.params().detection.fov_rad);
    let meta = BTreeMap::from([("scenario".to_string(), "test".to_string())]);
    for (encoding, exact) in [(MessageEncoding::Json, true), (MessageEncoding::Ros2, false)] {
        let path = temp(&format!("{encoding:?}.mcap"));
        write_sim_run(&path, &run, encoding, &camera, (0.02, 0.01), &meta, &WriteOptions::default()).unwrap();
        let (roles, inputs) = read_all(&path);
        let role_names: Vec<Role> = roles.iter().map(|(r, _)| *r).collect();
        let mut expected = vec![Role::Imu, Role::Encoders, Role::GroundTruth, Role::Detections];
        if encoding == MessageEncoding::Ros2 {
            expected.push(Role::CameraInfo);
        }
        assert_eq!(role_names, expected, "{encoding:?}");
        check_round_trip(&run, run.map.classes(), &inputs, exact);
        let rec = Recording::open(&path, &ReadOptions::default()).unwrap();
        rec.require(&[Role::Imu, Role::Encoders, Role::Detections]).unwrap();
    }
}

#[test]
fn ros2_recordings_decode_with_the_reference_tooling() {
    // The reference Python tooling (mcap-ros2-support) reads what semloc writes,
    // field for field as semloc's own decoder does, and its values are the
    // simulated ones.
    let (model, run) = small_run();
    let path = temp("oracle.mcap");
    write_plain(&path, &run, &model, MessageEncoding::Ros2);
    // Every message and the CameraInfo, every field equal to semloc's decoding.
    super::third_party::same_as_oracle(&path, run.events.len() + 1);
    // And the values are what was simulated: Python's yaw rates, wheel angles,
    // poses and detection classes / scores against the events, in log-time order.
    let flat = super::third_party::oracle(&path);
    let (mut imu, mut wheels, mut poses, mut dets) = (0, 0, 0, 0);
    let mut messages = flat.iter().filter(|f| f.ty != "sensor_msgs/msg/CameraInfo");
    for event in &run.events {
        let m = messages.next().expect("as many messages as events");
        let t = |sec: f64, ns: f64| (sec * 1e9 + ns) as i64;
        assert_eq!(t(m.values[0], m.values[1]), event.t_ns(), "{m:?}");
        match event {
            SensorEvent::Imu { yaw_rate_rad_s, .. } => {
                assert_eq!(m.ty, "sensor_msgs/msg/Imu");
                // stamp (2), orientation (4), angular velocity x, y, z
                assert_eq!(m.values[8], *yaw_rate_rad_s);
                imu += 1;
            }
            SensorEvent::Encoders { left_rad, right_rad, .. } => {
                assert_eq!(m.ty, "sensor_msgs/msg/JointState");
                assert_eq!(m.values[2..4], [*left_rad, *right_rad]);
                wheels += 1;
            }
            SensorEvent::GroundTruth { pose, .. } => {
                assert_eq!(m.ty, "geometry_msgs/msg/PoseWithCovarianceStamped");
                assert_eq!(m.values[2..4], [pose.x, pose.y]);
                let (qz, qw) = (m.values[7], m.values[8]);
                let yaw = 2.0 * qz.atan2(qw);
                assert!(wrap_angle(yaw - pose.theta).abs() < 1e-12, "{yaw} vs {}", pose.theta);
                poses += 1;
            }
            SensorEvent::Detections { detections, .. } => {
                assert_eq!(m.ty, "vision_msgs/msg/Detection2DArray");
                let classes: Vec<&str> = detections.iter().map(|d| model.classes()[d.class.0].as_str()).collect();
                assert_eq!(m.strings[1..], classes);
                // per detection: centre x, centre y, size x, size y, then its score
                let scores: Vec<f64> = m.values[2..].chunks(5).map(|c| c[4]).collect();
                assert_eq!(scores, detections.iter().map(|d| d.score).collect::<Vec<_>>());
                dets += 1;
            }
        }
    }
    assert!(messages.next().is_none());
    assert!(imu > 100 && wheels > 100 && poses > 10 && dets > 10, "{imu} {wheels} {poses} {dets}");
}

#[test]
fn role_errors_name_the_topic_and_the_fix() {
    let (model, run) = small_run();
    let path = temp("roles.mcap");
    write_plain(&path, &run, &model, MessageEncoding::Ros2);
    let rec = Recording::open(&path, &ReadOptions::default()).unwrap();
    let e = rec.require(&[Role::Odometry]).unwrap_err().to_string();
    assert!(
        e.contains("roles.mcap") && e.contains("no topic for the odometry role") && e.contains("--odometry-topic"),
        "{e}"
    );
    let wrong = ReadOptions { topics: BTreeMap::from([(Role::Imu, "/amcl_pose".to_string())]), ..Default::default() };
    let e = Recording::open(&path, &wrong).err().unwrap().to_string();
    assert!(e.contains("topic /amcl_pose has type geometry_msgs/msg/PoseWithCovarianceStamped"), "{e}");
    let missing = ReadOptions { topics: BTreeMap::from([(Role::Imu, "/nope".to_string())]), ..Default::default() };
    assert!(Recording::open(&path, &missing).err().unwrap().to_string().contains("--imu-topic /nope: no such topic"));
    // JointStates without the configured wheel joints are passed over and counted.
    let joints = ReadOptions { wheel_joints: Some(("l".into(), "r".into())), ..Default::default() };
    let mut rec = Recording::open(&path, &joints).unwrap();
    let inputs: Vec<Input> = rec.inputs().unwrap().map(|r| r.unwrap().1).collect();
    assert!(!inputs.iter().any(|i| matches!(i, Input::Encoders { .. })));
    let skips = rec.skips();
    let t = &skips.borrow().topics["/joint_states"];
    assert_eq!(
        t.skipped_messages,
        run.events.iter().filter(|e| matches!(e, SensorEvent::Encoders { .. })).count() as u64
    );
    let (_, why) = &t.benign_reasons["no wheel joints"];
    assert!(why.contains("\"l\""), "{why}");
    let wrong_rmw = third_party("rosbag2_wrong_rmw_test_0.mcap");
    let rec = Recording::open(&wrong_rmw, &ReadOptions::default()).unwrap();
    let e = rec.require(&[Role::Imu]).unwrap_err().to_string();
    assert!(e.contains("no topic for the imu role"), "{e}");
}

#[test]
fn shipped_recordings_are_what_their_readme_command_makes() {
    use semloc::sim::scenarios::scenario;
    for (name, seed) in [
        ("hallway", 1u64),
        ("fig4", 1),
        ("fig5", 1),
        ("fig9", 1),
        ("office", 1),
        ("hallway-realistic", 1),
        ("fig4-realistic", 1),
        ("office-realistic", 1),
    ] {
        let sc = scenario(name, seed).unwrap();
        let model = SensorModel::new(sc.sensor.clone()).unwrap();
        let run = simulate(&model, &sc.map, sc.start, &sc.waypoints, sc.laps, sc.frames, &sc.sim, seed).unwrap();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("recordings/{name}.mcap"));
        let mut rec = Recording::open(&path, &ReadOptions::default()).unwrap();
        let meta = rec.semloc_metadata().unwrap().expect("a semloc metadata record");
        assert_eq!(meta.get("scenario").map(String::as_str), Some(name));
        let config = semloc::io::config::ConfigFile::parse(&meta["config"], &path).unwrap().resolve(&path).unwrap();
        assert_eq!(config.sensor.classes(), sc.map.classes());
        let inputs: Vec<Input> = rec.inputs().unwrap().map(|r| r.unwrap().1).collect();
        check_round_trip(&run, sc.map.classes(), &inputs, false);
        // The hallway has its camera's images (`--images`), one per frame at the detections' stamp.
        let images: Vec<i64> =
            inputs.iter().filter(|i| matches!(i, Input::CameraImage { .. })).map(Input::t_ns).collect();
        let frames: Vec<i64> = run.truth_at_frames.iter().map(|t| t.0).collect();
        assert_eq!(images, if name == "hallway" { frames } else { Vec::new() }, "{name}: images");
        // A realistic variant drives through its scenario's world.
        let world = name.strip_suffix(semloc::sim::scenarios::REALISTIC_SUFFIX).unwrap_or(name);
        assert_eq!(meta.get("map").map(String::as_str), Some(format!("{world}.json").as_str()));
        assert_eq!(meta.contains_key("realism"), world != name, "{name}: the realism is recorded");
        let map = semloc::io::map::read_map(&Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("maps/{world}.json")))
            .unwrap();
        assert_eq!(map, sc.map, "{name}: maps/{world}.json");
    }
}

#[test]
fn a_chunk_whose_crc_does_not_match_is_an_error() {
    let (model, run) = small_run();
    let path = temp("crc.mcap");
    write_plain(&path, &run, &model, MessageEncoding::Ros2);
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
    let chunk = &summary.chunk_indexes[0];
    // The stored CRC of the first chunk: opcode, length, start, end, size, then the CRC.
    let at = chunk.chunk_start_offset as usize + 33;
    bytes[at] ^= 0xff;
    let bad = temp("crc-bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let mut f = semloc::io::mcap_file::McapFile::open(&bad).unwrap();
    let e = f.messages().unwrap().find_map(|m| m.err()).expect("the CRC mismatch must be reported").to_string();
    assert!(e.contains("crc-bad.mcap") && e.contains("CRC mismatch"), "{e}");
    let ok = semloc::io::mcap_file::McapFile::open(&path).unwrap().messages().unwrap().count();
    assert_eq!(ok, run.events.len() + 1);
}

/// A copy of the MCAP file at `src` in which every message is logged
/// `shift_ns` later and every other message of each topic has its stamp
/// unset (`unset` rewrites the payload); returns, per message in log-time
/// order, whether its stamp was unset.
fn relog_with_unset_stamps(src: &Path, dst: &Path, shift_ns: u64, unset: impl Fn(&str, &[u8]) -> Vec<u8>) -> Vec<bool> {
    let bytes = std::fs::read(src).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dst).unwrap())).unwrap();
    let mut ids: BTreeMap<u16, u16> = BTreeMap::new();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut unsets = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let ch = &m.channel;
        let id = *ids.entry(ch.id).or_insert_with(|| {
            let s = ch.schema.as_ref().unwrap();
            let sid = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(sid, &ch.topic, &ch.message_encoding, &ch.metadata).unwrap()
        });
        let k = per_topic.entry(ch.topic.clone()).or_default();
        let strip = *k % 2 == 1;
        *k += 1;
        let data = if strip { unset(&ch.message_encoding, &m.data) } else { m.data.to_vec() };
        let t = m.log_time + shift_ns;
        let h = mcap::records::MessageHeader { channel_id: id, sequence: m.sequence, log_time: t, publish_time: t };
        w.write_to_known_channel(&h, &data).unwrap();
        unsets.push(strip);
    }
    w.finish().unwrap();
    unsets
}

#[test]
fn unset_stamps_fall_back_to_the_log_time() {
    // A JSON message may omit stamp_ns and a ROS 2 header may carry a zero
    // stamp: the log time stands in. Every message is re-logged 3 ms late and
    // every other one loses its stamp, so a message read at its log time can
    // only be one whose stamp was unset, and one read at its stamp one that kept it.
    let (model, mut run) = small_run();
    run.events.truncate(200);
    const SHIFT_NS: u64 = 3_000_000;
    for encoding in [MessageEncoding::Json, MessageEncoding::Ros2] {
        let path = temp(&format!("stamped-{encoding}.mcap"));
        write_plain(&path, &run, &model, encoding);
        let (_, stamped) = read_all(&path);
        let relogged = temp(&format!("unstamped-{encoding}.mcap"));
        let unset = relog_with_unset_stamps(&path, &relogged, SHIFT_NS, |enc, data| {
            if enc == "json" {
                let mut v: serde_json::Value = serde_json::from_slice(data).unwrap();
                assert!(v.as_object_mut().unwrap().remove("stamp_ns").is_some(), "the simulator writes stamps");
                serde_json::to_vec(&v).unwrap()
            } else {
                // CDR: the 4-byte encapsulation, then the header's sec (int32) and nanosec (uint32).
                let mut d = data.to_vec();
                assert!(d[4..12].iter().any(|b| *b != 0), "the simulator writes stamps");
                d[4..12].fill(0);
                d
            }
        });
        let mut rec = Recording::open(&relogged, &ReadOptions::default()).unwrap();
        let read: Vec<(u64, Input)> = rec.inputs().unwrap().collect::<Result<_, _>>().unwrap();
        assert_eq!(read.len(), stamped.len(), "{encoding}: nothing skipped");
        assert_eq!(unset.len(), read.len(), "{encoding}: every message relogged");
        let skipped =
            rec.skips().borrow().topics.values().map(|t| t.skipped_messages + t.skipped_detections).sum::<u64>();
        assert_eq!(skipped, 0, "{encoding}");
        let (mut fell_back, mut kept) = (0, 0);
        for (((log_time, got), want), unset) in read.iter().zip(&stamped).zip(&unset) {
            assert_eq!(std::mem::discriminant(got), std::mem::discriminant(want), "{encoding}");
            if matches!(got, Input::CameraInfo { .. }) {
                // written once, with its stamp unset by the simulator itself
                assert_eq!((got.t_ns(), want.t_ns()), (*log_time as i64, *log_time as i64 - SHIFT_NS as i64));
            } else if *unset || (encoding == MessageEncoding::Ros2 && want.t_ns() == 0) {
                // (a ROS 2 stamp of 0 is unset too: the first messages, at time 0)
                assert_eq!(got.t_ns(), *log_time as i64, "{encoding}: an unset stamp takes the log time");
                assert_eq!(got.t_ns(), want.t_ns() + SHIFT_NS as i64, "{encoding}");
                fell_back += 1;
            } else {
                assert_eq!(got.t_ns(), want.t_ns(), "{encoding}: a set stamp is kept");
                kept += 1;
            }
        }
        assert!(fell_back > 50 && kept > 50, "{encoding}: {fell_back} fell back, {kept} kept");
    }
    let j: semloc::io::recording::JsonImu = serde_json::from_str(r#"{"yaw_rate_rad_s": 0.5}"#).unwrap();
    assert_eq!(j.stamp_ns, None);
}
