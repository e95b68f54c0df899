//! semloc's APE and RPE against evo's own tools on the TUM files semloc exports.

use super::common::{oracle_script, python, s, semloc, text};

#[test]
fn ape_and_rpe_agree_with_evo_on_the_exported_tum_files() {
    let dir = std::env::temp_dir().join(format!("semloc-evo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let summary = dir.join("summary.json");
    // A realistic recording: odometry and ground truth that disagree, a noisy estimate.
    let o = semloc(&[
        "replay",
        "recordings/hallway-realistic.mcap",
        "--map",
        "maps/hallway.json",
        "--no-rrd",
        "--particles",
        "5000",
        "--quiet",
        "--summary",
        s(&summary),
        "--export-tum",
        s(&dir),
    ]);
    assert!(o.status.success(), "{:?}", text(&o));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let tum = std::fs::read_to_string(dir.join("estimate.tum")).unwrap();
    assert_eq!(tum.lines().filter(|l| !l.starts_with('#')).count() as u64, v["frames"].as_u64().unwrap());
    let o = std::process::Command::new(python())
        .arg(oracle_script("evo_stats.py"))
        .args([s(&dir.join("ground_truth.tum")), s(&dir.join("estimate.tum"))])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let evo: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ours = [
        ("ape_translation_m", &v["position_error_m"]["all"]),
        ("ape_rotation_deg", &v["orientation_error_deg"]["all"]),
        ("rpe_per_m_translation_m", &v["rpe_per_m"]["all"]["translation_m"]),
        ("rpe_per_m_rotation_deg", &v["rpe_per_m"]["all"]["rotation_deg"]),
        ("rpe_per_frame_translation_m", &v["rpe_per_frame"]["all"]["translation_m"]),
        ("rpe_per_frame_rotation_deg", &v["rpe_per_frame"]["all"]["rotation_deg"]),
    ];
    for (name, ours) in ours {
        let theirs = &evo[name];
        assert_eq!(ours["count"], theirs["count"], "{name}: the same pairs");
        for stat in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
            let (a, b) = (ours[stat].as_f64().unwrap(), theirs[stat].as_f64().unwrap());
            assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{name} {stat}: semloc {a}, evo {b}");
        }
    }
    // The RPE pairs per metre are fewer than per frame (0.5 m per frame) and not empty.
    let per_m = evo["rpe_per_m_translation_m"]["count"].as_u64().unwrap();
    assert!(per_m > 50 && per_m < evo["rpe_per_frame_translation_m"]["count"].as_u64().unwrap(), "{per_m}");
    std::fs::remove_dir_all(&dir).ok();
}
