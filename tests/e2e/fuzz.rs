//! A mutation fuzzer over the decoders, on stable Rust: MCAP files (summary,
//! chunk index, chunks, zstd), every ROS 2 CDR message type semloc reads,
//! semloc's JSON messages, configuration files and maps. Seeds are small
//! recordings written by `semloc simulate` in every variant (TF, 3D boxes,
//! broken messages) and the third-party files; each execution mutates one
//! seed (bit flips, interesting integers at CDR length positions, inserted,
//! deleted and duplicated bytes, truncation) and runs it through the reader.
//! A panic anywhere is a failure, reported with the execution's index and seed
//! so it can be replayed.
//!
//! CI runs it for `SEMLOC_FUZZ_SECONDS` (default 20 s); a long run:
//! `SEMLOC_FUZZ_EXECS=1000000 SEMLOC_FUZZ_SECONDS=100000 scripts/test` (or
//! `cargo test --release --test e2e fuzz -- --nocapture` with the same
//! variables), which prints executions per target.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use semloc::io::config::ConfigFile;
use semloc::io::mcap_file::McapFile;
use semloc::io::recording::{ReadOptions, Recording, decode_message};

use super::common::{s, semloc, third_party};

/// One message of a seed recording.
struct MessageSeed {
    topic: String,
    schema: String,
    data: Vec<u8>,
}

struct Seeds {
    files: Vec<Vec<u8>>,
    messages: Vec<MessageSeed>,
    texts: Vec<(bool, String)>,
}

fn seeds(dir: &Path) -> Seeds {
    let mut paths: Vec<PathBuf> = ["rosbags-rs_test_bag_mcap.mcap", "rosbag2_cdr_test_0.mcap", "rosbag2_talker.mcap"]
        .iter()
        .map(|n| third_party(n))
        .collect();
    for (name, flags) in [
        ("plain", vec![]),
        ("json", vec!["--format", "json"]),
        ("tf", vec!["--ground-truth-as", "tf", "--camera-mount", "0.3,0.1,5", "--silent-detector"]),
        ("boxes", vec!["--detections-3d", "--ground-truth-as", "odometry"]),
        ("broken", vec!["--inject-faults", "all"]),
    ] {
        let path = dir.join(format!("{name}.mcap"));
        let mut args = vec!["simulate", "--scenario", "hallway", "--frames", "3", "--output", s(&path)];
        args.extend(flags);
        let o = semloc(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        paths.push(path);
    }
    let mut messages = Vec::new();
    for p in &paths {
        let mut f = McapFile::open(p).unwrap();
        let channels = f.channels();
        for m in f.messages().unwrap() {
            let m = m.unwrap();
            let c = channels.iter().find(|c| c.id == m.channel_id).unwrap();
            // A few of each channel: the decoders, not the count, matter.
            if messages.iter().filter(|x: &&MessageSeed| x.topic == c.topic && x.schema == c.schema_name).count() < 4 {
                messages.push(MessageSeed { topic: c.topic.clone(), schema: c.schema_name.clone(), data: m.data });
            }
        }
    }
    let texts = vec![
        (true, std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/hallway.json")).unwrap()),
        (false, r#"{"classes":["door","chair"],"camera":{"fov_deg":94,"x_m":0.3},"observation":{"sigma_bearing_deg":4,"confusion":[[0.94,0.08],[0.06,0.92]],"score":{"kind":"truncated_normal","matched":{"mean":0.6,"sd":0.3},"mismatched":{"mean":0.2,"sd":0.3}}},"frames":{"map":"map","base":"base_footprint"},"max_stamp_offset_s":5,"frame_clock":"camera_info","reorder_window_s":0.5}"#.into()),
    ];
    Seeds { files: paths.iter().map(|p| std::fs::read(p).unwrap()).collect(), messages, texts }
}

/// Integers that break length fields and counts.
const INTERESTING: [u32; 9] = [0, 1, 0x7f, 0x80, 0xff, 0xffff, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff];

fn mutate(data: &[u8], rng: &mut ChaCha8Rng, other: &[u8]) -> Vec<u8> {
    let mut d = data.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let n = d.len();
        match rng.random_range(0..8) {
            0 if n > 0 => {
                let k = rng.random_range(0..n);
                d[k] ^= 1 << rng.random_range(0..8);
            }
            1 if n > 0 => {
                let k = rng.random_range(0..n);
                d[k] = [0u8, 0xff, 0x7f, 0x80, b'{', b'"', 0][rng.random_range(0..7)];
            }
            2 if n >= 4 => {
                // A CDR length or count: 4-aligned after the 4-byte header.
                let k = 4 + 4 * rng.random_range(0..(n - 4) / 4 + 1).min((n - 4) / 4);
                if k + 4 <= n {
                    d[k..k + 4].copy_from_slice(&INTERESTING[rng.random_range(0..INTERESTING.len())].to_le_bytes());
                }
            }
            3 if n >= 8 => {
                let k = rng.random_range(0..n - 7);
                d[k..k + 8].copy_from_slice(
                    &[f64::NAN, f64::INFINITY, -0.0, 1e308, f64::MIN_POSITIVE][rng.random_range(0..5)].to_le_bytes(),
                );
            }
            4 => {
                let k = rng.random_range(0..=n);
                let len = rng.random_range(1..16);
                let bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
                d.splice(k..k, bytes);
            }
            5 if n > 0 => {
                let k = rng.random_range(0..n);
                let end = (k + rng.random_range(1..64)).min(n);
                d.drain(k..end);
            }
            6 if n > 0 => d.truncate(rng.random_range(0..n)),
            _ if !other.is_empty() && n > 0 => {
                // Splice in a piece of another seed.
                let (a, b) = (rng.random_range(0..other.len()), rng.random_range(0..n));
                let len = rng.random_range(1..64).min(other.len() - a);
                d.splice(b..b, other[a..a + len].iter().copied());
            }
            _ => {}
        }
    }
    d
}

/// Executions per target.
#[derive(Default, Debug)]
struct Counts {
    mcap: u64,
    message: u64,
    text: u64,
}

fn exec(seeds: &Seeds, index: u64, seed: u64, scratch: &Path, counts: &mut Counts) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let target = rng.random_range(0..10);
    if target < 2 {
        counts.mcap += 1;
        let k = rng.random_range(0..seeds.files.len());
        let other = &seeds.files[rng.random_range(0..seeds.files.len())];
        let bytes = mutate(&seeds.files[k], &mut rng, other);
        std::fs::write(scratch, &bytes).unwrap();
        if let Ok(mut rec) = Recording::open(scratch, &ReadOptions::default()) {
            let _ = rec.probe(10_000);
            if let Ok(inputs) = rec.inputs_by_stamp(500_000_000) {
                for _ in inputs.take(100_000) {}
            }
        }
    } else if target < 8 {
        counts.message += 1;
        let m = &seeds.messages[rng.random_range(0..seeds.messages.len())];
        let other = &seeds.messages[rng.random_range(0..seeds.messages.len())].data;
        let bytes = mutate(&m.data, &mut rng, other);
        let mut camera = Some(semloc::replay::input::Camera::with_fov(1.6));
        let _ = decode_message(&m.topic, &m.schema, &bytes, 1, &mut camera, None);
        let _ = decode_message(&m.topic, &m.schema, &bytes, 1, &mut None, None);
    } else {
        counts.text += 1;
        let (is_map, text) = &seeds.texts[rng.random_range(0..seeds.texts.len())];
        let bytes = mutate(text.as_bytes(), &mut rng, &[]);
        let text = String::from_utf8_lossy(&bytes);
        if *is_map {
            let _ = semloc::io::map::parse_map(&text, Path::new("fuzz.json"));
        } else if let Ok(c) = ConfigFile::parse(&text, Path::new("fuzz.json")) {
            let _ = c.resolve(Path::new("fuzz.json"));
        }
    }
}

const FUZZ_THREAD: &str = "semloc-fuzz";

#[test]
fn fuzz_the_decoders_for_a_bounded_time_without_a_panic() {
    let env = |k: &str, d: u64| std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d);
    let (seconds, max_execs, seed) =
        (env("SEMLOC_FUZZ_SECONDS", 20), env("SEMLOC_FUZZ_EXECS", u64::MAX), env("SEMLOC_FUZZ_SEED", 1));
    let dir = std::env::temp_dir().join(format!("semloc-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let seeds = seeds(&dir);
    let scratch = dir.join("mutated.mcap");
    if let Ok(only) = std::env::var("SEMLOC_FUZZ_ONLY") {
        // One execution, uncaught: its panic prints with a backtrace.
        exec(
            &seeds,
            only.parse().expect("SEMLOC_FUZZ_ONLY is an execution index"),
            seed,
            &scratch,
            &mut Counts::default(),
        );
        return;
    }
    // Panics in the fuzzing thread are caught and collected (their messages
    // would flood the output); other tests' panics still print.
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if std::thread::current().name() != Some(FUZZ_THREAD) {
            previous(info);
        }
    }));
    let (index, counts, panics, elapsed) = std::thread::Builder::new()
        .name(FUZZ_THREAD.into())
        .spawn(move || {
            let started = Instant::now();
            let mut counts = Counts::default();
            let mut panics = Vec::new();
            let mut index = 0u64;
            while index < max_execs && started.elapsed() < Duration::from_secs(seconds) {
                if std::panic::catch_unwind(AssertUnwindSafe(|| exec(&seeds, index, seed, &scratch, &mut counts)))
                    .is_err()
                {
                    panics.push(index);
                }
                index += 1;
            }
            (index, counts, panics, started.elapsed())
        })
        .unwrap()
        .join()
        .unwrap();
    let started = Instant::now() - elapsed;
    println!(
        "fuzz: {index} executions in {:.1} s (seed {seed}): {counts:?}; {} panics",
        started.elapsed().as_secs_f64(),
        panics.len()
    );
    assert!(
        panics.is_empty(),
        "panics at executions {:?} (replay one with SEMLOC_FUZZ_SEED={seed} SEMLOC_FUZZ_ONLY=index)",
        &panics[..panics.len().min(20)]
    );
    assert!(counts.mcap > 0 && counts.message > 0 && counts.text > 0, "{counts:?}");
}
