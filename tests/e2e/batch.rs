//! `semloc batch`: a fleet of recordings, its report, the regression gate
//! against a baseline, shards (the flag and a Slurm array's environment)
//! merged back, and broken entries reported while the rest run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use super::common::{artifact, s, text};

/// A fresh folder under target/ci-artifacts/.
fn folder(name: &str) -> PathBuf {
    let dir = artifact(name);
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn batch(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_semloc"));
    c.arg("batch").args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    for k in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "JOB_COMPLETION_INDEX",
        "SEMLOC_SHARD_COUNT",
    ] {
        c.env_remove(k);
    }
    c.envs(env.iter().copied()).output().expect("run semloc batch")
}

/// A manifest of three shipped recordings (absolute paths) in `dir`, plus `extra` entries.
fn manifest(dir: &Path, extra: &[serde_json::Value]) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut recordings: Vec<serde_json::Value> = ["hallway", "fig4", "office"]
        .iter()
        .map(|n| serde_json::json!({"name": n, "recording": root.join(format!("recordings/{n}.mcap")), "map": root.join(format!("maps/{n}.json"))}))
        .collect();
    recordings.extend(extra.iter().cloned());
    let path = dir.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&serde_json::json!({ "recordings": recordings })).unwrap())
        .unwrap();
    path
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The report's recordings with the timing fields taken out.
fn without_timing(r: &serde_json::Value) -> Vec<serde_json::Value> {
    r["recordings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| {
            let mut x = x.clone();
            let o = x.as_object_mut().unwrap();
            o.remove("median_update_ms");
            o.remove("wall_time_s");
            x
        })
        .collect()
}

#[test]
fn a_batch_reports_each_recording_passes_its_own_baseline_and_catches_a_weak_candidate() {
    let dir = folder("batch-gate");
    let m = manifest(&dir, &[]);
    let base = dir.join("base");
    let o = batch(&[s(&m), "--output-dir", s(&base), "--jobs", "2", "--logged-particles", "100"], &[]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    for name in ["hallway", "fig4", "office"] {
        for f in [format!("{name}.rrd"), "summary.json".into(), "plot.png".into()] {
            assert!(base.join(name).join(&f).exists(), "{name}/{f} missing");
        }
        assert!(err.contains(&format!("  {name}: ")), "a line per recording: {err}");
    }
    for f in ["report.json", "report.md", "report.png"] {
        assert!(base.join(f).exists(), "{f} missing");
    }
    let r = report(&base);
    let names: Vec<&str> = r["recordings"].as_array().unwrap().iter().map(|x| x["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["hallway", "fig4", "office"], "manifest order");
    for x in r["recordings"].as_array().unwrap() {
        assert!(x["converged"].as_bool().unwrap() && x["rmse_m"].as_f64().unwrap() < 0.4, "{x}");
    }
    // The per-recording summary is the replay's own.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("fig4/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["position_error_m"]["after_convergence"]["rmse"], r["recordings"][1]["rmse_m"]);
    assert!(out.contains("| hallway |") && out.contains("Fleet: 3 recordings (0 failed), 3 converged"), "{out}");

    // The same code and settings against it: exit 0 (results do not depend on --jobs).
    let again = dir.join("again");
    let o = batch(&[s(&m), "--output-dir", s(&again), "--no-rrd", "--baseline", s(&base)], &[]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}\n{err}");
    assert!(out.contains("No recording regressed."), "{out}");
    assert_eq!(without_timing(&report(&again)), without_timing(&r));
    assert!(!again.join("hallway/hallway.rrd").exists(), "--no-rrd");

    // A deliberately weak candidate: exit 1 naming what regressed.
    let weak = dir.join("weak");
    let o = batch(
        &[
            s(&m),
            "--output-dir",
            s(&weak),
            "--no-rrd",
            "--quiet",
            "--particles",
            "300",
            "--filter",
            "plain",
            "--baseline",
            s(&base),
        ],
        &[],
    );
    let err = super::common::failed(&o, 1);
    assert!(err.contains("regressed against the baseline"), "{err}");
    let deltas = std::fs::read_to_string(weak.join("report.md")).unwrap();
    let regressed: Vec<&str> =
        ["hallway", "fig4", "office"].into_iter().filter(|n| err.contains(&format!("{n} ("))).collect();
    assert!(!regressed.is_empty(), "{err}");
    for n in &regressed {
        assert!(deltas.contains(&format!("| {n} |")), "{deltas}");
    }
    assert!(!err.contains("  hallway: "), "--quiet: no line per recording: {err}");
}

#[test]
fn shards_by_flag_and_by_slurm_array_merge_into_the_unsharded_report() {
    let dir = folder("batch-shards");
    let m = manifest(&dir, &[]);
    let common = ["--no-rrd", "--quiet", "--particles", "3000"];
    let whole = dir.join("whole");
    let o = batch(&[&[s(&m), "--output-dir", s(&whole)][..], &common].concat(), &[]);
    assert!(o.status.success(), "{}", text(&o).1);
    let sharded = dir.join("sharded");
    // Task 1 of a Slurm array --array=1-2, then shard 1/2 by the flag.
    let o = batch(
        &[&[s(&m), "--output-dir", s(&sharded)][..], &common].concat(),
        &[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_COUNT", "2"), ("SLURM_ARRAY_TASK_MIN", "1")],
    );
    assert!(o.status.success(), "{}", text(&o).1);
    assert!(
        sharded.join("shard-0-of-2/report.json").exists() && sharded.join("shard-0-of-2/hallway/summary.json").exists()
    );
    assert!(!sharded.join("shard-0-of-2/fig4").exists(), "fig4 is shard 1's");
    // Only one shard: the merge says which is missing.
    let merged = dir.join("merged");
    let o = batch(&["merge", s(&sharded), "--output-dir", s(&merged)], &[]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("expected shards 0..2 of 2 once each"), "{err}");
    let o = batch(&[&[s(&m), "--output-dir", s(&sharded), "--shard", "1/2"][..], &common].concat(), &[]);
    assert!(o.status.success(), "{}", text(&o).1);
    let o = batch(&["merge", s(&sharded), "--output-dir", s(&merged)], &[]);
    assert!(o.status.success(), "{}", text(&o).1);
    let (a, b) = (report(&whole), report(&merged));
    assert_eq!(without_timing(&a), without_timing(&b));
    assert_eq!(
        (&a["manifest"], &a["settings"], &b["shard"]),
        (&b["manifest"], &b["settings"], &serde_json::Value::Null)
    );
    assert_eq!(b["commands"].as_array().unwrap().len(), 3, "both shards' commands and the merge's");
    // Merging a shard twice is refused.
    let o = batch(
        &["merge", s(&sharded.join("shard-0-of-2")), s(&sharded.join("shard-0-of-2")), "--output-dir", s(&merged)],
        &[],
    );
    let err = super::common::failed(&o, 1);
    assert!(err.contains("appears in two inputs"), "{err}");
}

#[test]
fn broken_entries_are_reported_while_the_others_run() {
    let dir = folder("batch-broken");
    let corrupt = dir.join("corrupt.mcap");
    std::fs::write(&corrupt, b"\x89MCAP0\r\nthis is not an MCAP file").unwrap();
    let map = Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/hallway.json");
    let m = manifest(
        &dir,
        &[
            serde_json::json!({"name": "missing", "recording": "nowhere.mcap", "map": map}),
            serde_json::json!({"name": "corrupt", "recording": "corrupt.mcap", "map": map}),
        ],
    );
    let out_dir = dir.join("out");
    // A user's own files in the recordings' folders are never touched; an
    // earlier run's summary of a now failing entry is removed.
    for name in ["hallway", "missing"] {
        std::fs::create_dir_all(out_dir.join(name)).unwrap();
        std::fs::write(out_dir.join(name).join("notes.txt"), "mine").unwrap();
    }
    std::fs::write(out_dir.join("missing/summary.json"), "{}").unwrap();
    let o = batch(&[s(&m), "--output-dir", s(&out_dir), "--no-rrd", "--particles", "3000"], &[]);
    let (out, err) = text(&o);
    super::common::failed(&o, 1);
    for name in ["hallway", "missing"] {
        assert_eq!(std::fs::read_to_string(out_dir.join(name).join("notes.txt")).unwrap(), "mine");
    }
    assert!(!out_dir.join("missing/summary.json").exists() && out_dir.join("hallway/summary.json").exists());
    assert!(!out_dir.join("corrupt").exists(), "a failed entry leaves no folder of its own");
    assert!(err.contains("2 of 5 recordings failed: missing, corrupt"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let r = report(&out_dir);
    let by_name = |n: &str| r["recordings"].as_array().unwrap().iter().find(|x| x["name"] == n).unwrap().clone();
    assert!(by_name("missing")["error"].as_str().unwrap().contains("nowhere.mcap"), "{r}");
    assert!(by_name("corrupt")["error"].as_str().unwrap().contains("corrupt.mcap"), "{r}");
    for n in ["hallway", "fig4", "office"] {
        assert!(by_name(n)["error"].is_null() && by_name(n)["converged"].as_bool().unwrap(), "{n}: {r}");
    }
    assert!(out.contains("| missing | error:"), "{out}");
    assert_eq!(
        (r["totals"]["recordings"].as_u64(), r["totals"]["failed"].as_u64(), r["totals"]["converged"].as_u64()),
        (Some(5), Some(2), Some(3)),
        "{}",
        r["totals"]
    );
    // A bad manifest is an error naming it and the field.
    std::fs::write(dir.join("bad.json"), r#"{"recordings": [{"name": "a", "recording": "x.mcap"}]}"#).unwrap();
    let o = batch(&[s(&dir.join("bad.json")), "--output-dir", s(&out_dir)], &[]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("bad.json: not a batch manifest: missing field `map`"), "{err}");
}

#[test]
fn a_folder_of_recordings_takes_each_map_from_its_metadata() {
    let dir = folder("batch-folder");
    let recs = dir.join("recordings");
    std::fs::create_dir_all(&recs).unwrap();
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for n in ["hallway", "office"] {
        std::fs::copy(root.join(format!("recordings/{n}.mcap")), recs.join(format!("{n}.mcap"))).unwrap();
        std::fs::copy(root.join(format!("maps/{n}.json")), dir.join(format!("maps/{n}.json"))).unwrap();
    }
    let out_dir = dir.join("out");
    let o = batch(&[s(&recs), "--output-dir", s(&out_dir), "--no-rrd", "--quiet", "--particles", "3000"], &[]);
    assert!(o.status.success(), "{}", text(&o).1);
    let r = report(&out_dir);
    assert_eq!(r["manifest"], serde_json::json!(["hallway", "office"]));
}
