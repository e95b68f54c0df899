//! Divergences explained: the constructed cases (a kidnapping, a wheel slip,
//! a stretch with no objects, phantom landmarks: a stretch of the map 2.5 m
//! off), ten seeds each, simulated and replayed by the binary at the
//! defaults (5000 particles), each must get its own verdict in at least 9
//! of 10 seeds; and what a divergence leaves in the `.rrd` and the summary.

use std::path::{Path, PathBuf};

use super::common::{s, semloc, text};
use super::replay::rerun_cli;

struct Case {
    name: &'static str,
    simulate: &'static [&'static str],
    /// First and last frame of the trouble.
    frames: (u64, u64),
    cause: &'static str,
    /// What the verdict says.
    says: &'static str,
}

const CASES: [Case; 4] = [
    Case {
        name: "kidnapping",
        simulate: &["--scenario", "fig4", "--frames", "150", "--kidnap", "120"],
        frames: (120, 121),
        cause: "lost support",
        says: "the robot was carried",
    },
    Case {
        name: "wheel slip",
        simulate: &["--scenario", "fig4", "--frames", "130", "--slip", "100,110,3"],
        frames: (100, 110),
        cause: "odometry slip",
        says: "the odometry's increments were off the ground truth's",
    },
    Case {
        name: "no objects",
        simulate: &["--scenario", "fig4-realistic", "--frames", "190", "--clear-stretch", "100,170"],
        frames: (100, 170),
        cause: "no detections",
        says: "saw no mapped object",
    },
    Case {
        name: "phantom landmarks",
        simulate: &["--scenario", "hallway", "--frames", "150", "--shift-stretch", "60,140,2.5,0"],
        frames: (60, 140),
        cause: "evidence for the wrong pose",
        says: "a map error or a detector error",
    },
];

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("semloc-explain-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Simulates `case` with `seed` and replays it; the summary JSON.
fn run(d: &Path, case: &Case, seed: u64, extra: &[&str]) -> serde_json::Value {
    let stem = format!("{}-{seed}", case.name.replace(' ', "-"));
    let (rec, map, sum) =
        (d.join(format!("{stem}.mcap")), d.join(format!("{stem}.json")), d.join(format!("{stem}.sum.json")));
    let seed = seed.to_string();
    let mut args = vec!["simulate", "--seed", &seed, "--output", s(&rec), "--map-output", s(&map)];
    args.extend(case.simulate);
    let o = semloc(&args);
    assert!(o.status.success(), "{}: {:?}", case.name, text(&o));
    let mut args = vec!["replay", s(&rec), "--map", s(&map), "--particles", "5000", "--quiet", "--summary", s(&sum)];
    args.extend(if extra.is_empty() { &["--no-rrd"][..] } else { extra });
    let o = semloc(&args);
    assert!(o.status.success(), "{}: {:?}", case.name, text(&o));
    serde_json::from_str(&std::fs::read_to_string(&sum).unwrap()).unwrap()
}

/// The explanation of the first divergence from a few frames before the trouble on, if any.
fn first_near(v: &serde_json::Value, (a, b): (u64, u64)) -> Option<serde_json::Value> {
    let d = v["divergences"].as_array().unwrap();
    assert_eq!(d.len(), v["divergence_frames"].as_array().unwrap().len(), "every divergence is explained");
    d.iter().find(|x| (a.saturating_sub(10)..=b + 30).contains(&x["frame"].as_u64().unwrap())).cloned()
}

#[test]
fn each_constructed_case_gets_its_verdict_in_nine_of_ten_seeds() {
    let d = dir();
    let jobs: Vec<(usize, u64)> = (0..CASES.len()).flat_map(|c| (1..=10).map(move |seed| (c, seed))).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                while let Some(&(c, seed)) = jobs.get(next.fetch_add(1, std::sync::atomic::Ordering::SeqCst)) {
                    let v = run(&d, &CASES[c], seed, &[]);
                    results.lock().unwrap().push((c, seed, first_near(&v, CASES[c].frames)));
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    for (c, case) in CASES.iter().enumerate() {
        let mine: Vec<_> = results.iter().filter(|r| r.0 == c).collect();
        let right: Vec<u64> = mine
            .iter()
            .filter(|r| {
                r.2.as_ref()
                    .is_some_and(|x| x["cause"] == case.cause && x["verdict"].as_str().unwrap().contains(case.says))
            })
            .map(|r| r.1)
            .collect();
        let report: Vec<String> = mine
            .iter()
            .map(|r| {
                format!("seed {}: {}", r.1, r.2.as_ref().map_or("no divergence".into(), |x| x["verdict"].to_string()))
            })
            .collect();
        assert!(right.len() >= 9, "{}: right in {} of 10 seeds\n{}", case.name, right.len(), report.join("\n"));
    }
    // The phantom landmarks are among those named (the three most in favour of the estimate): the landmarks the map moved.
    for (c, seed, x) in &results {
        let (case, Some(x)) = (&CASES[*c], x) else { continue };
        if case.name == "phantom landmarks" && x["cause"] == case.cause {
            let world = d.join(format!("world-{seed}.json"));
            let o = semloc(&[
                "simulate",
                "--scenario",
                "hallway",
                "--frames",
                "2",
                "--seed",
                &seed.to_string(),
                "--output",
                s(&d.join(format!("world-{seed}.mcap"))),
                "--map-output",
                s(&world),
            ]);
            assert!(o.status.success());
            let (w, m): (serde_json::Value, serde_json::Value) = (
                serde_json::from_str(&std::fs::read_to_string(&world).unwrap()).unwrap(),
                serde_json::from_str(
                    &std::fs::read_to_string(d.join(format!("phantom-landmarks-{seed}.json"))).unwrap(),
                )
                .unwrap(),
            );
            let moved: Vec<u64> = w["landmarks"]
                .as_array()
                .unwrap()
                .iter()
                .zip(m["landmarks"].as_array().unwrap())
                .filter(|(a, b)| a["x"] != b["x"])
                .map(|(a, _)| a["id"].as_u64().unwrap())
                .collect();
            let named: Vec<u64> =
                x["landmarks"].as_array().unwrap().iter().map(|l| l["id"].as_u64().unwrap()).collect();
            assert!(
                named.iter().any(|n| moved.contains(n)),
                "seed {seed}: landmarks {named:?} named, none of the moved {moved:?}"
            );
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_divergence_is_in_the_summary_the_table_and_the_rrd_and_a_range_is_explained_on_demand() {
    let d = dir().join("rrd");
    std::fs::create_dir_all(&d).unwrap();
    let rrd = d.join("kidnap.rrd");
    let v = run(
        &d,
        &CASES[0],
        1,
        &["--output", s(&rrd), "--explain", "30..40", "--explain", "50..55", "--logged-particles", "200"],
    );
    let x = first_near(&v, CASES[0].frames).expect("the kidnapping diverges");
    assert_eq!(x["cause"], "lost support", "{x:#}");
    // The evidence: per frame of the window, eq. (8) at both poses and the support.
    let rows = x["frames"].as_array().unwrap();
    assert_eq!(rows.len(), 20, "{x:#}");
    let at = |f: u64| rows.iter().find(|r| r["frame"] == f).unwrap();
    assert!(at(x["frame"].as_u64().unwrap() - 1)["support_mass"].as_f64().unwrap() > 0.5, "supported before: {x:#}");
    assert!(x["motion"]["jump"][1].as_f64().unwrap() > 5.0, "{x:#}");
    // The range asked for: explained whatever happened, all its frames.
    let e = &v["explanations"][0];
    assert_eq!((e["window"][0].as_u64(), e["window"][1].as_u64()), (Some(30), Some(40)), "{v:#}");
    assert_eq!(e["frames"].as_array().unwrap().len(), 11);
    assert!(e["frame"].is_null());
    // Each range once, in the order their last frames came.
    let windows: Vec<&serde_json::Value> = v["explanations"].as_array().unwrap().iter().map(|e| &e["window"]).collect();
    assert_eq!(windows, [&serde_json::json!([30, 40]), &serde_json::json!([50, 55])], "{v:#}");
    // The .rrd: a document per divergence, the log line, the evidence series.
    let (ok, out, err) = rerun_cli(&["rrd", "verify", s(&rrd)]);
    assert!(ok, "{out}\n{err}");
    let (ok, out, err) = rerun_cli(&["rrd", "print", "-v", s(&rrd)]);
    assert!(ok, "{err}");
    let frame = x["frame"].as_u64().unwrap();
    for column in [
        format!("/divergences/frame_{frame}@TextDocument:text"),
        "/explanations/frames_30_40@TextDocument:text".to_string(),
        "/metrics/evidence/log_likelihood_truth@Scalars:scalars".to_string(),
        "/metrics/evidence/support_mass@Scalars:scalars".to_string(),
    ] {
        assert!(out.contains(&column), "the .rrd has no {column}");
    }
    std::fs::remove_dir_all(&d).ok();
}
