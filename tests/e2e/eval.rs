//! `semloc eval` end to end: the quick grid shows the paper's qualitative
//! result (from a global start RFS converges and MLD does not, at the same
//! particle count), and shards merged equal the unsharded run.

use std::path::Path;

use super::common::{artifact, s, semloc, text};

fn cells(dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("results.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    // Timing fields aside.
    v["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let mut c = c.clone();
            c.as_object_mut().unwrap().retain(|k, _| !k.starts_with("ut_"));
            c
        })
        .collect()
}

#[test]
fn quick_eval_shows_rfs_converging_where_mld_does_not() {
    let dir = artifact("eval-quick");
    let page = dir.join("results.md");
    let o = semloc(&["eval", "--quick", "--output-dir", s(&dir), "--results-md", s(&page)]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("| fig4 | metric | MLD(G) | RFS(G) |"), "{out}");
    let cells = cells(&dir);
    assert_eq!(cells.len(), 4, "2 associations x 2 seeds (Fig. 6 reuses them)");
    for c in &cells {
        let assoc = c["cell"]["column"]["association"].as_str().unwrap();
        assert_eq!(c["cell"]["column"]["particles"], 2000);
        let converged = !c["convergence_frame"].is_null();
        let pe = c["pe_m"].as_f64().unwrap();
        println!("{assoc} seed {}: converged {converged}, PE {pe:.2} m", c["cell"]["seed"]);
        match assoc {
            "rfs" => assert!(converged, "RFS(G) converges: {c}"),
            "mld" => assert!(!converged && pe > 5.0, "MLD(G) does not: {c}"),
            other => panic!("unexpected association {other}"),
        }
    }
    for f in ["results.csv", "table.md", "fig6.csv", "fig6.png"] {
        assert!(dir.join(f).exists(), "{f} is written");
    }
    let md = std::fs::read_to_string(&page).unwrap();
    assert!(md.contains("semloc eval --quick") && md.contains("## Table I") && md.contains("## Fig. 6"), "{md}");
}

#[test]
fn shards_merged_equal_the_unsharded_run() {
    let whole = artifact("eval-whole");
    let o = semloc(&["eval", "--quick", "--output-dir", s(&whole)]);
    assert!(o.status.success(), "{}", text(&o).1);
    let parts: Vec<_> = (0..3).map(|i| artifact(&format!("eval-shard-{i}"))).collect();
    for (i, dir) in parts.iter().enumerate() {
        let o = semloc(&["eval", "--quick", "--shard", &format!("{i}/3"), "--output-dir", s(dir)]);
        assert!(o.status.success(), "{}", text(&o).1);
    }
    let merged = artifact("eval-merged");
    let inputs: Vec<String> = parts.iter().map(|d| d.join("results.json").to_string_lossy().into_owned()).collect();
    let mut args = vec!["eval", "merge"];
    args.extend(inputs.iter().map(String::as_str));
    args.extend(["--output-dir", s(&merged)]);
    let o = semloc(&args);
    assert!(o.status.success(), "{}", text(&o).1);
    assert_eq!(cells(&merged), cells(&whole));
    assert_eq!(
        std::fs::read_to_string(merged.join("table.md")).unwrap().lines().count(),
        std::fs::read_to_string(whole.join("table.md")).unwrap().lines().count()
    );
    // A missing shard is an error, and so is a bad slice.
    let o = semloc(&["eval", "merge", &inputs[0], &inputs[1], "--output-dir", s(&artifact("eval-incomplete"))]);
    let err = super::common::failed(&o, 1);
    assert!(err.contains("a shard is missing"), "{err}");
    let o = semloc(&["eval", "--quick", "--shard", "3/3"]);
    let err = super::common::failed(&o, 2);
    assert!(err.contains("--shard"), "{err}");
}

#[test]
fn the_sim_to_real_study_puts_the_plain_reference_beside_the_default() {
    let dir = artifact("eval-realistic");
    let page = dir.join("sim-to-real.md");
    let o = semloc(&[
        "eval",
        "--skip-table1",
        "--realistic-seeds",
        "1",
        "--frames",
        "40",
        "--output-dir",
        s(&dir),
        "--results-md",
        s(&page),
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let cells = cells(&dir);
    assert_eq!(cells.len(), 6 * 4, "6 scenarios x (default, reference) x (local, global)");
    let md = std::fs::read_to_string(&page).unwrap();
    assert!(md.contains("## Sim to real"), "{md}");
    for scenario in ["hallway", "fig4-realistic", "office-realistic"] {
        for (start, filter) in
            [("local", "adaptive"), ("local", "plain reference"), ("global", "adaptive"), ("global", "plain reference")]
        {
            assert!(md.contains(&format!("| {scenario} | {start} | {filter} |")), "{scenario} {start} {filter}: {md}");
        }
    }
    // The reference runs its own particle count and the weighted mean.
    assert!(cells.iter().any(|c| c["cell"]["column"]["filter"] == "reference"
        && c["cell"]["column"]["particles"] == 5000
        && c["mean_particles"] == 5000.0));
}

/// `semloc eval mapping ARGS --output-dir DIR`: its results.json and stdout.
fn mapping_study(args: &[&str], dir: &std::path::Path) -> (serde_json::Value, String) {
    let o = semloc(&[&["eval", "mapping"][..], args, &["--output-dir", s(dir)]].concat());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    (serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap(), out)
}

#[test]
fn the_study_of_several_runs_maps_each_world_from_one_and_two_runs() {
    let dir = artifact("eval-mapping-runs");
    let args = ["--scenarios", "hallway", "--seeds", "1", "--frames", "120", "--no-replays", "--no-changes"];
    let (v, out) = mapping_study(&[&args[..], &["--runs", "2"]].concat(), &dir);
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 1);
    let maps = runs[0]["maps"].as_array().unwrap();
    assert_eq!(maps.len(), 2);
    // The first run is the mapping study's own: the same map, scored the same.
    assert_eq!(maps[0]["score"], v["results"][0]["score"]);
    assert_eq!(maps[0]["frames"], v["results"][0]["frames"]);
    let n = |m: &serde_json::Value, k: &str| m["score"][k].as_u64().unwrap();
    assert!(maps[1]["frames"].as_u64() > maps[0]["frames"].as_u64(), "{maps:?}");
    assert!(n(&maps[1], "eligible") >= n(&maps[0], "eligible") && n(&maps[1], "recalled") >= 5, "{maps:?}");
    for m in maps {
        assert_eq!(m["known_association_errors_m"].as_array().unwrap().len() as u64, n(m, "eligible"), "{m}");
    }
    for key in ["replay_true_map", "replay_built_map"] {
        assert!(runs[0][key]["divergences"].as_u64().is_some(), "{key}: {}", runs[0][key]);
    }
    let changes = runs[0]["changes"].as_array().unwrap();
    assert_eq!(changes.iter().map(|c| c[0].as_u64().unwrap()).collect::<Vec<_>>(), [1, 2]);
    for c in changes {
        assert_eq!((c[1]["moved"].as_array().unwrap().len(), c[1]["removed"].as_array().unwrap().len()), (3, 2));
    }
    for row in ["| hallway | 1 | 1 |", "| hallway | 2 | 1 |", "false reports per mapping |", " of 5 ("] {
        assert!(out.contains(row), "{row}: {out}");
    }
}

#[test]
fn the_mapping_study_scores_maps_replays_them_and_detects_changes() {
    let dir = artifact("eval-mapping");
    let (v, out) = mapping_study(&["--scenarios", "hallway,office-realistic", "--seeds", "1", "--frames", "120"], &dir);
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    // The kidnapping, fig4 at full length whatever --frames says: the true map exact and hand-made.
    let kidnapping = v["kidnapping"].as_array().unwrap();
    assert_eq!(kidnapping.iter().map(|k| k["map"].as_str().unwrap()).collect::<Vec<_>>(), ["exact", "hand-made"]);
    assert!(kidnapping.iter().all(|k| k["result"]["frames"] == 300), "{kidnapping:?}");
    for r in results {
        let score = &r["score"];
        assert!(score["eligible"].as_u64().unwrap() >= 5 && score["recalled"].as_u64().unwrap() >= 3, "{score}");
        let replays = r["replays"].as_array().unwrap();
        assert_eq!(replays.len(), 2 * 2, "(default, reference) x (local, global)");
        for p in replays {
            for map in ["true_map", "built_map", "perturbed_map"] {
                assert!(p[map]["divergences"].as_u64().is_some(), "{map}: {p}");
            }
        }
        // The map's health, scored with the true map and the perturbed one.
        let h = &r["health"];
        assert!(h["perturbed_map"]["phantoms"].as_u64().unwrap() >= 1, "{h}");
        assert!(h["perturbed_map"]["left_out"].as_u64().is_some() && h["true_map"]["phantoms"] == 0, "{h}");
        let change = &r["change"];
        assert_eq!((change["moved"].as_array().unwrap().len(), change["removed"].as_array().unwrap().len()), (3, 2));
        assert!(
            r["known_association_errors_m"].as_array().unwrap().len() == score["eligible"].as_u64().unwrap() as usize
        );
    }
    for header in [
        "| hallway | 1 |",
        "| office-realistic |",
        "local RMSE after convergence, true / built / perturbed map",
        "phantoms flagged missing",
        "seeds with all 5 changes and nothing else",
        "The true map given as hand-made:",
    ] {
        assert!(out.contains(header), "{header}: {out}");
    }
    let e = text(&semloc(&["eval", "mapping", "--scenarios", "nowhere", "--output-dir", s(&dir)])).1;
    assert!(e.contains("nowhere"), "{e}");
}
