//! semloc's side of the peer benchmark (`scripts/bench-peers` runs it and
//! then the peers on the same data, and prints the ratios).
//!
//! `cargo bench --bench peers -- DIR` writes into `DIR`:
//! - `matrices.json`: random positive matrices, n = 16, 20, 24 (seeded);
//! - `office.json`: the office scenario (seed 1) as the numpy reference of
//!   Algorithm 1 reads it: the sensor constants, the map, the start, and per
//!   camera frame the odometry increment, semloc's motion-noise standard
//!   deviations for it (`motion_sigmas`, rot1 / trans / rot2), and the detections with their
//!   pose-independent terms of eq. (3)-(4) (`class_score[c]` for each true
//!   class `c`, the clutter term `lambda kappa`), which semloc's
//!   `SensorModel::prepare` also computes before a step; plus eq. (8) at a
//!   few poses of the first frames (`check`), for the reference to match;
//! - `semloc.json`: semloc's timings on that data. The permanent on one
//!   thread with the default kernel (after a 0.2 s warm-up, best of 5
//!   batches of at least 20 ms); the filter step at
//!   `PARTICLES` particles, `plain` and the default (`adaptive`, KLD off so
//!   the count stays fixed), on 1 and on all threads (mean over the frames,
//!   best of 3 runs), whether the two thread counts gave bit-identical
//!   particles and weights, and a hash of them (`final_state_fnv1a`) to
//!   compare across builds.
//!
//! Without `--bench` (as `cargo test --benches` runs it) it does the same on
//! a few frames and particles into a temporary folder: a smoke test.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng, rngs::StdRng};
use semloc::filter::{FilterParams, Initialisation, ParticleFilter};
use semloc::geometry::Pose2;
use semloc::likelihood::{LikelihoodConfig, Scratch, set_log_likelihood};
use semloc::model::{ClassId, PreparedDetections, SensorModel};
use semloc::motion::{DiffDriveParams, RelativeMotion};
use semloc::permanent::{Kernel, Threads, permanent_with};
use serde_json::{Value, json};
use std::hint::black_box;

mod common;
use std::path::{Path, PathBuf};
use std::time::Duration;

const PARTICLES: usize = 10_000;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let timed = args.iter().any(|a| a == "--bench");
    let dir = match args.iter().find(|a| !a.starts_with("--")) {
        Some(d) => PathBuf::from(d),
        None if timed => {
            eprintln!("usage: cargo bench --bench peers -- DIR");
            std::process::exit(2);
        }
        None => std::env::temp_dir().join(format!("semloc-peers-smoke-{}", std::process::id())),
    };
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    let (sizes, particles, frames) =
        if timed { (vec![16usize, 20, 24], PARTICLES, None) } else { (vec![12usize], 200, Some(5)) };
    let permanents = permanent_side(&dir, &sizes, if timed { 5 } else { 1 });
    let filter = filter_side(&dir, particles, frames, if timed { 3 } else { 1 });
    let out = json!({
        "cpu": common::cpu_name(),
        "arch": std::env::consts::ARCH,
        "threads": rayon::current_num_threads(),
        "kernel": Kernel::best().name(),
        "permanent_one_thread_ms": permanents,
        "filter": filter,
    });
    write(&dir.join("semloc.json"), &out);
    println!("{}", serde_json::to_string_pretty(&out).expect("json"));
    if !timed {
        std::fs::remove_dir_all(&dir).ok();
    }
}

fn write(path: &Path, v: &Value) {
    std::fs::write(path, serde_json::to_string(v).expect("json"))
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
}

/// Writes the matrices and times semloc's permanent on one thread.
fn permanent_side(dir: &Path, sizes: &[usize], runs: usize) -> Value {
    let mut rng = StdRng::seed_from_u64(2014);
    let mut matrices = Vec::new();
    let mut times = serde_json::Map::new();
    for &n in sizes {
        // Row-major values, as numpy reads them.
        let rows: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| rng.random_range(0.0..1.0)).collect()).collect();
        let a = DMatrix::from_fn(n, n, |i, j| rows[i][j]);
        let mut value = 0.0;
        let mut once =
            || value = black_box(permanent_with(black_box(&a), Kernel::best(), Threads::One).expect("supported"));
        // Warm up for 0.2 s, then time batches of at least 20 ms: one
        // n = 16 permanent (tens of microseconds) is too short to time alone.
        let calls = common::warm_up(Duration::from_millis(200), &mut once);
        let batch = ((calls as f64 * 0.1).ceil() as u32).max(1);
        let t = common::best_of(runs, || (0..batch).for_each(|_| once()));
        times.insert(n.to_string(), json!(t.as_secs_f64() * 1e3 / batch as f64));
        matrices.push(json!({"n": n, "rows": rows, "permanent": value}));
    }
    write(&dir.join("matrices.json"), &json!(matrices));
    Value::Object(times)
}

/// Writes the office scenario for the numpy reference and times semloc's step.
fn filter_side(dir: &Path, particles: usize, frames: Option<usize>, runs: usize) -> Value {
    let (sc, model, run) = semloc::sim::scenarios::simulated("office", 1, frames).expect("office scenario");
    let sim_frames = run.frames(DiffDriveParams::default()).expect("frames");
    let truth: Vec<Pose2> = sim_frames.iter().map(|f| f.truth).collect();
    let steps: Vec<(RelativeMotion, PreparedDetections)> =
        sim_frames.into_iter().map(|f| (f.motion, model.prepare(&f.detections).expect("prepared"))).collect();
    write(&dir.join("office.json"), &scenario_json(&sc, &model, &truth, &steps));

    let init = Initialisation::local(sc.start);
    let presets = [
        ("plain", FilterParams::plain(particles)),
        ("default", FilterParams { kld: None, ..FilterParams::adaptive(particles) }),
    ];
    let mut out = serde_json::Map::new();
    for (name, params) in presets {
        let mut entry = serde_json::Map::new();
        let mut finals = Vec::new();
        for (label, threads) in [("1", 1usize), ("all", rayon::current_num_threads())] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
            let mut last = None;
            let t = common::best_of(runs, || {
                last = Some(pool.install(|| run_filter(params, &model, &sc.map, init, &steps)));
            });
            entry.insert(format!("step_ms_{label}_thread"), json!(t.as_secs_f64() * 1e3 / steps.len() as f64));
            finals.push(last.expect("ran"));
        }
        entry.insert("bit_identical_across_threads".into(), json!(finals[0] == finals[1]));
        // FNV-1a over the final particles' and weights' bits: equal across
        // builds when a change keeps the results bit-identical.
        let fnv = finals[0].iter().fold(0xcbf2_9ce4_8422_2325u64, |h, w| (h ^ w).wrapping_mul(0x0100_0000_01b3));
        entry.insert("final_state_fnv1a".into(), json!(format!("{fnv:016x}")));
        out.insert(name.into(), Value::Object(entry));
    }
    json!({"particles": particles, "frames": steps.len(), "presets": out})
}

/// Runs the whole recording; returns the final particles and weights as bits.
fn run_filter(
    params: FilterParams,
    model: &SensorModel,
    map: &semloc::map::SemanticMap,
    init: Initialisation,
    steps: &[(RelativeMotion, PreparedDetections)],
) -> Vec<u64> {
    let mut filter = ParticleFilter::new(params, model.clone(), map.clone(), init).expect("filter");
    for (motion, dets) in steps {
        black_box(filter.step(motion, dets).expect("step"));
    }
    let mut bits: Vec<u64> =
        filter.poses().iter().flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()]).collect();
    bits.extend(filter.log_weights().iter().map(|w| w.to_bits()));
    bits
}

fn scenario_json(
    sc: &semloc::sim::scenarios::Scenario,
    model: &SensorModel,
    truth: &[Pose2],
    steps: &[(RelativeMotion, PreparedDetections)],
) -> Value {
    let p = model.params();
    let classes = p.classes.len();
    let lambda_kappa = model.clutter_rate() * model.clutter_density();
    // semloc's motion noise (Prob. Robotics Table 5.6 with floors): the
    // standard deviations of rot1, trans and rot2 for each frame's increment.
    let noise = FilterParams::plain(1).motion_noise;
    let frames: Vec<Value> = steps
        .iter()
        .map(|(m, dets)| {
            let ds: Vec<Value> = dets
                .detections()
                .iter()
                .map(|d| {
                    let cs: Vec<f64> = (0..classes).map(|c| model.class_score_term(d, ClassId(c))).collect();
                    json!({"class": d.class.0, "score": d.score, "bearing": d.bearing_rad, "class_score": cs, "clutter": lambda_kappa})
                })
                .collect();
            json!({"motion": [m.rot1, m.trans, m.rot2], "motion_sigmas": noise.sigmas(m), "detections": ds})
        })
        .collect();
    // Eq. (8) at poses around the truth of the first frames, for checking.
    let mut scratch = Scratch::default();
    let config = LikelihoodConfig::default();
    let mut rng = StdRng::seed_from_u64(8);
    let mut check = Vec::new();
    for (k, (_, dets)) in steps.iter().enumerate().take(5) {
        let truth = truth[k];
        for _ in 0..4 {
            let pose = Pose2::new(
                truth.x + rng.random_range(-0.5..0.5),
                truth.y + rng.random_range(-0.5..0.5),
                truth.theta + rng.random_range(-0.2..0.2),
            );
            let ll = set_log_likelihood(model, &pose, sc.map.landmarks(), dets, &config, &mut scratch)
                .expect("likelihood")
                .log_likelihood;
            check.push(json!({"frame": k, "pose": [pose.x, pose.y, pose.theta], "log_likelihood": ll}));
        }
    }
    let d = &p.detection;
    json!({
        "scenario": sc.name,
        "classes": p.classes,
        "sensor": {
            "p_d0": d.p_d0, "sigma_d_m": d.sigma_d_m, "half_fov_rad": model.half_fov_rad(),
            "max_range_m": d.max_range_m, "camera_yaw_rad": d.camera_yaw_rad,
            "sigma_bearing_rad": p.observation.sigma_bearing_rad, "clutter_rate": model.clutter_rate(),
            "bearing_term": "exp(-e^2 / (2 sigma_b^2)) / (sqrt(2 pi) sigma_b), e = wrap(b - beta)",
        },
        "landmarks": sc.map.landmarks().iter().map(|l| json!({"x": l.position[0], "y": l.position[1], "class": l.class.0})).collect::<Vec<_>>(),
        "start": [sc.start.x, sc.start.y, sc.start.theta],
        "initial_spread": {"max_position_error_m": 1.0, "max_heading_error_rad": 30f64.to_radians()},
        "frames": frames,
        "check": check,
    })
}
