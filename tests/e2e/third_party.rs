//! Real MCAP files written by other people's tools (`tests/data/third_party/`,
//! see its PROVENANCE.md) decode to exactly what the reference Python tooling
//! (mcap 1.6.0 + mcap-ros2-support 0.6.0, pinned in the virtualenv that
//! `scripts/test` creates) reports; bad files give clear errors.

use std::path::Path;
use std::process::Command;

use semloc::io::mcap_file::McapFile;
use semloc::io::ros2;
use semloc::io::ros2::MsgType;
use semloc::replay::input::Role;

use super::common::{oracle_script, python, third_party};

/// One message as `tests/e2e/oracle/ros2_fields.py` flattens it.
#[derive(Debug, PartialEq)]
pub(super) struct Flat {
    pub topic: String,
    pub log_time: u64,
    pub ty: String,
    pub values: Vec<f64>,
    pub strings: Vec<String>,
}

pub(super) fn oracle(path: &Path) -> Vec<Flat> {
    let out =
        Command::new(python()).arg(oracle_script("ros2_fields.py")).arg(path).output().expect("run the Python oracle");
    assert!(out.status.success(), "oracle failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            Flat {
                topic: v["topic"].as_str().unwrap().into(),
                log_time: v["log_time"].as_u64().unwrap(),
                ty: v["type"].as_str().unwrap().into(),
                values: v["values"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect(),
                strings: v["strings"].as_array().unwrap().iter().map(|x| x.as_str().unwrap().into()).collect(),
            }
        })
        .collect()
}

/// The same flattening as `tests/e2e/oracle/ros2_fields.py`, from semloc's decoder.
fn ours(path: &Path) -> Vec<Flat> {
    let mut file = McapFile::open(path).unwrap();
    let channels = file.channels();
    let mut out = Vec::new();
    for msg in file.messages().unwrap() {
        let msg = msg.unwrap();
        let ch = channels.iter().find(|c| c.id == msg.channel_id).unwrap();
        let Ok(ty) = ros2::type_for(&ch.message_encoding, &ch.schema_encoding, &ch.schema_name) else { continue };
        let stamp = |h: &ros2::Header| vec![f64::from(h.stamp.sec), f64::from(h.stamp.nanosec)];
        let v3 = |v: &ros2::Vector3| [v.x, v.y, v.z];
        let q = |q: &ros2::Quaternion| [q.x, q.y, q.z, q.w];
        let (values, strings): (Vec<f64>, Vec<String>) = match ty {
            MsgType::Imu => {
                let m: ros2::Imu = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                v.extend(q(&m.orientation));
                v.extend(v3(&m.angular_velocity));
                v.extend(v3(&m.linear_acceleration));
                v.extend(m.angular_velocity_covariance);
                (v, vec![m.header.frame_id])
            }
            MsgType::JointState => {
                let m: ros2::JointState = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                v.extend(&m.position);
                v.extend(&m.velocity);
                v.extend(&m.effort);
                (v, std::iter::once(m.header.frame_id).chain(m.name).collect())
            }
            MsgType::Odometry => {
                let m: ros2::Odometry = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                v.extend(v3(&m.pose.pose.position));
                v.extend(q(&m.pose.pose.orientation));
                v.extend(m.pose.covariance);
                v.extend(v3(&m.twist.linear));
                v.extend(v3(&m.twist.angular));
                (v, vec![m.header.frame_id, m.child_frame_id])
            }
            MsgType::PoseWithCovarianceStamped => {
                let m: ros2::PoseWithCovarianceStamped = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                v.extend(v3(&m.pose.pose.position));
                v.extend(q(&m.pose.pose.orientation));
                v.extend(m.pose.covariance);
                (v, vec![m.header.frame_id])
            }
            MsgType::CameraInfo => {
                let m: ros2::CameraInfo = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                v.extend([f64::from(m.height), f64::from(m.width)]);
                v.extend(&m.d);
                v.extend(m.k);
                v.extend(m.p);
                (v, vec![m.header.frame_id, m.distortion_model])
            }
            MsgType::TfMessage => {
                let m: ros2::TfMessage = ros2::decode(&msg.data).unwrap();
                let (mut v, mut s) = (Vec::new(), Vec::new());
                for t in &m.transforms {
                    v.extend(stamp(&t.header));
                    v.extend(v3(&t.transform.translation));
                    v.extend(q(&t.transform.rotation));
                    s.extend([t.header.frame_id.clone(), t.child_frame_id.clone()]);
                }
                (v, s)
            }
            MsgType::Image => {
                let m: ros2::Image = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                let sum = m.data.iter().map(|&b| f64::from(b)).sum::<f64>();
                v.extend([m.height, m.width, u32::from(m.is_bigendian), m.step].map(f64::from));
                v.extend([m.data.len() as f64, sum]);
                (v, vec![m.header.frame_id, m.encoding])
            }
            MsgType::CompressedImage => {
                let m: ros2::CompressedImage = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                v.extend([m.data.len() as f64, m.data.iter().map(|&b| f64::from(b)).sum::<f64>()]);
                (v, vec![m.header.frame_id, m.format])
            }
            MsgType::Detection3DArray => {
                let m: ros2::Detection3DArray = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                let mut s = vec![m.header.frame_id];
                for d in &m.detections {
                    v.extend(v3(&d.bbox.center.position));
                    v.extend(v3(&d.bbox.size));
                    for r in &d.results {
                        v.push(r.hypothesis.score);
                        s.push(r.hypothesis.class_id.clone());
                    }
                }
                (v, s)
            }
            MsgType::Detection2DArray => {
                let m: ros2::Detection2DArray = ros2::decode(&msg.data).unwrap();
                let mut v = stamp(&m.header);
                let mut s = vec![m.header.frame_id];
                for d in &m.detections {
                    v.extend([d.bbox.center.position.x, d.bbox.center.position.y, d.bbox.size_x, d.bbox.size_y]);
                    for r in &d.results {
                        v.push(r.hypothesis.score);
                        s.push(r.hypothesis.class_id.clone());
                    }
                }
                (v, s)
            }
        };
        out.push(Flat { topic: ch.topic.clone(), log_time: msg.log_time_ns, ty: ty.name().into(), values, strings });
    }
    out
}

/// semloc's decoder and the reference Python tooling agree on every field of every message.
pub(super) fn same_as_oracle(path: &Path, expect_at_least: usize) {
    let key = |f: &Flat| (f.log_time, f.topic.clone());
    let mut a = ours(path);
    let mut b = oracle(path);
    // Equal log times may come in either order; compare as sorted by (time, topic).
    a.sort_by_key(key);
    b.sort_by_key(key);
    assert!(b.len() >= expect_at_least, "{}: oracle saw {} messages", path.display(), b.len());
    assert_eq!(a.len(), b.len(), "{}: message counts differ", path.display());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y, "{}: message differs", path.display());
    }
}

#[test]
fn rosbags_rs_test_bag_decodes_like_the_reference_tooling() {
    // Imu, JointState, Odometry, PoseWithCovarianceStamped, CameraInfo, TFMessage, Image, CompressedImage: 2 each.
    same_as_oracle(&third_party("rosbags-rs_test_bag_mcap.mcap"), 16);
}

#[test]
fn real_jackal_recording_decodes_like_the_reference_tooling() {
    same_as_oracle(&third_party("robot_localization_jackal_test2.mcap"), 6000);
}

#[test]
fn detections_written_by_mcap_ros2_support_decode() {
    let dir = std::env::temp_dir().join(format!("semloc-dets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("detections.mcap");
    let st = Command::new(python()).arg(oracle_script("write_detections.py")).arg(&path).status().unwrap();
    assert!(st.success());
    same_as_oracle(&path, 5);
    let flat = ours(&path);
    assert_eq!(flat[2].strings, ["camera", "door", "chair", "chair"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn log_time_order_holds_across_chunks() {
    let mut f = McapFile::open(&third_party("robot_localization_jackal_test2.mcap")).unwrap();
    let times: Vec<u64> = f.messages().unwrap().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(times.len(), 6121);
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn roles_follow_schema_names_and_encodings() {
    let f = McapFile::open(&third_party("rosbags-rs_test_bag_mcap.mcap")).unwrap();
    let with_role: Vec<(String, Role)> = f
        .channels()
        .iter()
        .filter_map(|c| {
            ros2::role_for(&c.message_encoding, &c.schema_encoding, &c.schema_name).ok().map(|r| (c.topic.clone(), r))
        })
        .collect();
    assert!(with_role.contains(&("/test/sensor_msgs/imu".into(), Role::Imu)));
    assert!(with_role.contains(&("/test/nav_msgs/odometry".into(), Role::Odometry)));
    assert!(with_role.contains(&("/test/tf2_msgs/tf_message".into(), Role::Tf)));
    assert!(with_role.contains(&("/test/sensor_msgs/image".into(), Role::Image)));
    assert!(with_role.contains(&("/test/sensor_msgs/compressed_image".into(), Role::Image)));
    assert_eq!(with_role.len(), 8, "{with_role:?}");
    let wrong = McapFile::open(&third_party("rosbag2_wrong_rmw_test_0.mcap")).unwrap();
    for c in wrong.channels() {
        let e = ros2::role_for(&c.message_encoding, &c.schema_encoding, &c.schema_name).unwrap_err();
        assert!(e.to_string().contains("\"wrong_format\" is not cdr"), "{e}");
    }
    assert_eq!(ros2::normalise_type("geometry_msgs/Pose"), "geometry_msgs/msg/Pose");
}

#[test]
fn bad_files_give_errors_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("semloc-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Not MCAP at all.
    let not_mcap = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let e = McapFile::open(&not_mcap).err().unwrap().to_string();
    assert!(e.contains("Cargo.toml") && e.contains("not an MCAP file"), "{e}");
    // Truncated: the first half of a real file (no footer, no summary).
    let full = std::fs::read(third_party("robot_localization_jackal_test2.mcap")).unwrap();
    let truncated = dir.join("truncated.mcap");
    std::fs::write(&truncated, &full[..full.len() / 2]).unwrap();
    let e = McapFile::open(&truncated).err().unwrap().to_string();
    assert!(e.contains("truncated.mcap"), "{e}");
    // A corrupted chunk: flip bytes in the middle of the data section.
    let mut corrupt = full.clone();
    for b in &mut corrupt[full.len() / 3..full.len() / 3 + 64] {
        *b ^= 0x5a;
    }
    let corrupt_path = dir.join("corrupt.mcap");
    std::fs::write(&corrupt_path, &corrupt).unwrap();
    let mut f = McapFile::open(&corrupt_path).unwrap();
    let first_error = f.messages().unwrap().find_map(|m| m.err()).expect("a corrupted chunk must be reported");
    let e = first_error.to_string();
    assert!(e.contains("corrupt.mcap") && e.contains("chunk"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn overlapping_chunks_are_merged_in_log_time_order() {
    // Two chunks whose time ranges interleave: 0, 20, 40, ... then 10, 30, 50, ...
    let path = std::env::temp_dir().join(format!("semloc-overlap-{}.mcap", std::process::id()));
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new().chunk_size(Some(1)).create(file).unwrap();
        let sid = w.add_schema("semloc/Imu", "jsonschema", b"{}").unwrap();
        let ch = w.add_channel(sid, "/imu", "json", &Default::default()).unwrap();
        let mut seq = 0;
        for start in [0u64, 10] {
            for k in 0..5u64 {
                seq += 1;
                let t = start + 20 * k;
                let h = mcap::records::MessageHeader { channel_id: ch, sequence: seq, log_time: t, publish_time: t };
                w.write_to_known_channel(&h, format!("{{\"yaw_rate_rad_s\": {t}}}").as_bytes()).unwrap();
            }
            w.flush().unwrap(); // close the chunk
        }
        w.finish().unwrap();
    }
    let mut f = McapFile::open(&path).unwrap();
    let times: Vec<u64> = f.messages().unwrap().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(times, (0..10).map(|k| 10 * k).collect::<Vec<u64>>());
    std::fs::remove_file(&path).ok();
}

#[test]
fn the_rosbags_rs_images_pass_through_or_say_why_not() {
    use semloc::io::decode::decode_message;
    use semloc::replay::input::{Input, Picture};
    use semloc::viz::camera::{Logged, to_rerun};
    // The fixture's images are stubs: a 640 x 480 rgb8 Image with 30 bytes of pixels, and a CompressedImage
    // holding the first 10 bytes of a JPEG. The first cannot be shown and says why (the message still ticks
    // the camera clock); the second is passed through as the JPEG it claims to be, not decoded.
    let path = third_party("rosbags-rs_test_bag_mcap.mcap");
    let mut file = McapFile::open(&path).unwrap();
    let channels = file.channels();
    let (mut unshown, mut passed) = (Vec::new(), 0);
    for msg in file.messages().unwrap() {
        let msg = msg.unwrap();
        let ch = channels.iter().find(|c| c.id == msg.channel_id).unwrap();
        if !["sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"].contains(&ch.schema_name.as_str()) {
            continue;
        }
        let mut camera = None;
        let inputs = decode_message(&ch.topic, &ch.schema_name, &msg.data, msg.log_time_ns as i64, &mut camera, None)
            .unwrap_or_else(|e| panic!("{}: {e}", ch.topic));
        let Input::CameraImage { picture: Some(p), .. } = &inputs[0] else { panic!("{}: no picture", ch.topic) };
        match (p.as_ref(), to_rerun(p)) {
            (Picture::Unshown(why), None) => unshown.push(why.clone()),
            (Picture::Encoded { format, data }, Some(Logged::Encoded(_))) => {
                assert_eq!((format.as_str(), data.len()), ("jpeg", 10));
                assert!(data.starts_with(&[0xff, 0xd8]), "the JPEG bytes as they are");
                passed += 1;
            }
            (p, _) => panic!("{}: {p:?}", ch.topic),
        }
    }
    assert_eq!(passed, 2);
    assert_eq!(unshown, vec!["image 640 x 480 rgb8: step 1920 and 30 bytes do not hold it".to_string(); 2]);
}
