//! Fleet replay (`semloc batch`): a manifest of recordings, one result per
//! recording taken from its replay summary, the aggregate report, the
//! regression verdict of a candidate against a baseline, and shards with
//! their merge. No I/O: `semloc batch` reads the manifest, runs the replays
//! and writes the files.
//!
//! A shard is every `n`-th entry of the manifest from `i` (as `eval`'s), so
//! the shards of a manifest are fixed by its order alone, and merged shards
//! hold every entry exactly once. Results do not depend on the thread count
//! (per-particle random streams), so a shard's results equal the unsharded
//! run's apart from the timing fields.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::report::Summary;
use crate::stats::Spread;

/// Errors of a manifest, of the shard settings or of a merge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    #[error("{path}: {message}")]
    Manifest { path: PathBuf, message: String },
    #[error(transparent)]
    Shard(#[from] crate::shard::ShardError),
    #[error("merge: {0}")]
    Merge(String),
}

/// One recording of a batch, its paths resolved against the manifest's folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    /// Unique within the manifest; names the recording's output folder.
    pub name: String,
    pub recording: PathBuf,
    /// `None` (a folder of recordings without `--map`): the map the recording's `semloc` metadata names.
    pub map: Option<PathBuf>,
    /// The entry's own configuration (wins over `--config`).
    pub config: Option<PathBuf>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    recordings: Vec<EntryFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryFile {
    name: String,
    recording: PathBuf,
    map: PathBuf,
    #[serde(default)]
    config: Option<PathBuf>,
}

/// The entries of a JSON manifest (`{"recordings": [{"name", "recording",
/// "map", "config"?}]}`) whose text is `text`, read from `path`; relative
/// paths are taken from the manifest's folder.
pub fn parse_manifest(text: &str, path: &Path) -> Result<Vec<Entry>, BatchError> {
    let fail = |message: String| BatchError::Manifest { path: path.into(), message };
    let file: ManifestFile = serde_json::from_str(text).map_err(|e| fail(format!("not a batch manifest: {e}")))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let resolve = |p: PathBuf| if p.is_absolute() { p } else { base.join(p) };
    let entries = file
        .recordings
        .into_iter()
        .map(|e| Entry {
            name: e.name,
            recording: resolve(e.recording),
            map: Some(resolve(e.map)),
            config: e.config.map(resolve),
        })
        .collect();
    check_entries(entries, path)
}

/// Names of the batch's own files beside the recordings' folders.
pub const RESERVED: [&str; 3] = ["report.json", "report.md", "report.png"];

/// Rejects an empty list, names that cannot be folder names, and repeated names.
pub fn check_entries(entries: Vec<Entry>, path: &Path) -> Result<Vec<Entry>, BatchError> {
    let fail = |message: String| BatchError::Manifest { path: path.into(), message };
    if entries.is_empty() {
        return Err(fail("no recordings".into()));
    }
    for (k, e) in entries.iter().enumerate() {
        let bad = e.name.is_empty()
            || e.name == "."
            || e.name == ".."
            || e.name.contains(['/', '\\'])
            || e.name.chars().any(char::is_control);
        if bad {
            return Err(fail(format!("recordings[{k}].name {:?} cannot name a folder", e.name)));
        }
        if RESERVED.contains(&e.name.as_str()) || e.name.starts_with("shard-") {
            return Err(fail(format!(
                "recordings[{k}].name {:?} is taken by the batch's own outputs ({}, shard-*)",
                e.name,
                RESERVED.join(", ")
            )));
        }
        if entries[..k].iter().any(|o| o.name == e.name) {
            return Err(fail(format!("recordings[{k}].name {:?} appears twice", e.name)));
        }
    }
    Ok(entries)
}

/// What a batch keeps of one recording's replay.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordingResult {
    pub name: String,
    pub recording: String,
    /// Why the recording gave no result (a missing or broken file, a bad map); the fields below are then empty.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub frames: u64,
    pub converged: bool,
    pub convergence_frame: Option<u64>,
    /// From the first frame to the first frame of the convergence run, s.
    pub time_to_convergence_s: Option<f64>,
    /// Position RMSE after convergence, m.
    pub rmse_m: Option<f64>,
    /// Heading RMSE after convergence, deg.
    pub heading_rmse_deg: Option<f64>,
    pub divergences: usize,
    /// Frames the filter reported itself lost.
    pub lost_reports: usize,
    /// Messages skipped as broken.
    pub skipped_messages: u64,
    /// Messages read but not used, nothing wrong with them (a second motion source, another publisher).
    #[serde(default)]
    pub unused_messages: u64,
    pub frames_without_ground_truth: u64,
    /// Median filter step, ms (a timing field).
    pub median_update_ms: Option<f64>,
    /// Wall time of the replay, s (a timing field).
    pub wall_time_s: f64,
}

impl RecordingResult {
    /// The result of a replay that ran.
    pub fn of(name: &str, s: &Summary) -> Self {
        Self {
            name: name.into(),
            recording: s.run.recording.clone(),
            error: None,
            frames: s.frames,
            converged: s.converged,
            convergence_frame: s.convergence_frame,
            time_to_convergence_s: s.time_to_convergence_s,
            rmse_m: s.position_error_m.after_convergence.as_ref().map(|e| e.rmse),
            heading_rmse_deg: s.orientation_error_deg.after_convergence.as_ref().map(|e| e.rmse),
            divergences: s.divergence_frames.len(),
            lost_reports: s.self_lost_frames.len(),
            skipped_messages: s.messages.values().map(|c| c.skipped).sum(),
            unused_messages: s.messages.values().map(|c| c.unused).sum(),
            frames_without_ground_truth: s.frames_without_ground_truth,
            median_update_ms: s.update_time.as_ref().map(|t| t.median_ms),
            wall_time_s: s.wall_time_s,
        }
    }

    /// A recording that gave no result, and why.
    pub fn failed(name: &str, recording: &str, error: String) -> Self {
        Self {
            name: name.into(),
            recording: recording.into(),
            error: Some(error),
            frames: 0,
            converged: false,
            convergence_frame: None,
            time_to_convergence_s: None,
            rmse_m: None,
            heading_rmse_deg: None,
            divergences: 0,
            lost_reports: 0,
            skipped_messages: 0,
            unused_messages: 0,
            frames_without_ground_truth: 0,
            median_update_ms: None,
            wall_time_s: 0.0,
        }
    }
}

/// `report.json`: the batch's results, in manifest order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BatchReport {
    /// Every entry name of the manifest, in its order (a shard's report too: what a merge checks against).
    pub manifest: Vec<String>,
    /// The shard this report holds (`None`: the whole manifest).
    pub shard: Option<(usize, usize)>,
    /// The replay settings every recording ran with (one line).
    pub settings: String,
    /// The command lines that made it (a merge: every shard's, then its own).
    pub commands: Vec<String>,
    pub recordings: Vec<RecordingResult>,
}

/// The fleet's totals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Totals {
    pub recordings: usize,
    pub failed: usize,
    pub converged: usize,
    pub divergences: usize,
    pub lost_reports: usize,
    pub skipped_messages: u64,
    pub frames: u64,
    /// Mean and spread over the converged recordings of the position RMSE after convergence, m.
    pub rmse_m: Spread,
    pub time_to_convergence_s: Spread,
}

impl BatchReport {
    pub fn totals(&self) -> Totals {
        let ok: Vec<&RecordingResult> = self.recordings.iter().filter(|r| r.error.is_none()).collect();
        let rmse: Vec<f64> = ok.iter().filter_map(|r| r.rmse_m).collect();
        let ttc: Vec<f64> = ok.iter().filter_map(|r| r.time_to_convergence_s).collect();
        Totals {
            recordings: self.recordings.len(),
            failed: self.recordings.len() - ok.len(),
            converged: ok.iter().filter(|r| r.converged).count(),
            divergences: ok.iter().map(|r| r.divergences).sum(),
            lost_reports: ok.iter().map(|r| r.lost_reports).sum(),
            skipped_messages: ok.iter().map(|r| r.skipped_messages).sum(),
            frames: ok.iter().map(|r| r.frames).sum(),
            rmse_m: Spread::of(&rmse),
            time_to_convergence_s: Spread::of(&ttc),
        }
    }

    /// `report.md`: settings, one row per recording, the totals, and the verdict when `deltas` are given.
    pub fn markdown(&self, deltas: Option<&[Delta]>) -> String {
        let opt = |v: Option<f64>, digits: usize| {
            v.filter(|v| v.is_finite()).map_or_else(|| "-".to_string(), |v| format!("{v:.digits$}"))
        };
        let cell = |s: &str| s.replace(['|', '\n'], " ");
        let mut s = String::from("# semloc batch\n\n");
        s.push_str(&format!("Settings: {}\n\n", self.settings));
        if let Some((i, n)) = self.shard {
            s.push_str(&format!("Shard {i}/{n} of a manifest of {} recordings.\n\n", self.manifest.len()));
        }
        s.push_str("| recording | frames | converged (frame, s) | RMSE after convergence (m) | heading RMSE (deg) | divergences | lost reports | broken messages skipped | unused messages | median update (ms) |\n|---|---|---|---|---|---|---|---|---|---|\n");
        for r in &self.recordings {
            if let Some(e) = &r.error {
                s.push_str(&format!("| {} | error: {} | | | | | | | | |\n", cell(&r.name), cell(e)));
                continue;
            }
            let conv = match (r.convergence_frame, r.time_to_convergence_s) {
                (Some(f), Some(t)) => format!("yes ({f}, {t:.1})"),
                _ => "no".into(),
            };
            s.push_str(&format!(
                "| {} | {} | {conv} | {} | {} | {} | {} | {} | {} | {} |\n",
                cell(&r.name),
                r.frames,
                opt(r.rmse_m, 3),
                opt(r.heading_rmse_deg, 2),
                r.divergences,
                r.lost_reports,
                r.skipped_messages,
                r.unused_messages,
                opt(r.median_update_ms, 2)
            ));
        }
        let t = self.totals();
        s.push_str(&format!(
            "\nFleet: {} recordings ({} failed), {} converged, {} frames; RMSE after convergence {} m mean ({} m std) over the converged; time to converge {} s mean; {} divergences, {} lost reports, {} broken messages skipped.\n",
            t.recordings,
            t.failed,
            t.converged,
            t.frames,
            opt(Some(t.rmse_m.mean), 3),
            opt(Some(t.rmse_m.std), 3),
            opt(Some(t.time_to_convergence_s.mean), 1),
            t.divergences,
            t.lost_reports,
            t.skipped_messages
        ));
        if let Some(deltas) = deltas {
            let regressed: Vec<&Delta> = deltas.iter().filter(|d| !d.regressions.is_empty()).collect();
            s.push_str(&format!(
                "\n## Against the baseline\n\n{}\n\n",
                if regressed.is_empty() {
                    "No recording regressed.".to_string()
                } else {
                    format!("{} of {} recordings regressed.", regressed.len(), deltas.len())
                }
            ));
            s.push_str("| recording | RMSE (m): baseline, now | time to converge (s): baseline, now | divergences: baseline, now | verdict |\n|---|---|---|---|---|\n");
            for d in deltas {
                let pair =
                    |a: Option<f64>, b: Option<f64>, digits: usize| format!("{}, {}", opt(a, digits), opt(b, digits));
                let verdict = if d.regressions.is_empty() {
                    "ok".to_string()
                } else {
                    d.regressions.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("; ")
                };
                s.push_str(&format!(
                    "| {} | {} | {} | {}, {} | {verdict} |\n",
                    cell(&d.name),
                    pair(d.baseline.rmse_m, d.candidate.rmse_m, 3),
                    pair(d.baseline.time_to_convergence_s, d.candidate.time_to_convergence_s, 1),
                    d.baseline.divergences,
                    d.candidate.divergences,
                ));
            }
        }
        s
    }
}

/// When a recording counts as regressed against its baseline. Defaults:
/// position RMSE after convergence up by more than 10 % and more than 2 cm
/// (both, so that neither noise on a tight track nor a relative wobble on a
/// loose one alone trips it), convergence lost, a divergence where the
/// baseline had fewer, the time to converge up by more than 50 % and more
/// than 2 s (one or two frames at the shipped recordings' 1 Hz).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    pub rmse_increase_fraction: f64,
    pub rmse_increase_m: f64,
    pub convergence_time_increase_fraction: f64,
    pub convergence_time_increase_s: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            rmse_increase_fraction: 0.10,
            rmse_increase_m: 0.02,
            convergence_time_increase_fraction: 0.5,
            convergence_time_increase_s: 2.0,
        }
    }
}

/// Why a recording regressed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Regression {
    #[error("failed: {0}")]
    Failed(String),
    #[error("not in this batch")]
    Missing,
    #[error("no longer converges")]
    ConvergenceLost,
    #[error("RMSE after convergence {baseline_m:.3} -> {now_m:.3} m")]
    Rmse { baseline_m: f64, now_m: f64 },
    #[error("divergences {baseline} -> {now}")]
    NewDivergence { baseline: usize, now: usize },
    #[error("time to converge {baseline_s:.1} -> {now_s:.1} s")]
    SlowerConvergence { baseline_s: f64, now_s: f64 },
}

/// One recording of the baseline against the candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct Delta {
    pub name: String,
    pub baseline: RecordingResult,
    pub candidate: RecordingResult,
    pub regressions: Vec<Regression>,
}

/// Each recording of `baseline` against the same name in `candidate`
/// (recordings only in the candidate are new, not regressions; a baseline
/// recording that failed is compared with nothing). A sharded candidate is
/// compared on its own shard of its manifest, and shard 0 also answers for
/// the baseline's recordings that no longer are in the manifest, so that
/// the shards' verdicts together are the whole batch's.
pub fn compare(baseline: &BatchReport, candidate: &BatchReport, t: &Thresholds) -> Vec<Delta> {
    let own: Option<(usize, Vec<String>)> =
        candidate.shard.map(|(i, n)| (i, crate::shard::slice(candidate.manifest.clone(), i, n)));
    let compared = |name: &String| match &own {
        None => true,
        Some((i, names)) => names.contains(name) || (*i == 0 && !candidate.manifest.contains(name)),
    };
    let mut out = Vec::new();
    for b in baseline.recordings.iter().filter(|b| b.error.is_none() && compared(&b.name)) {
        let Some(c) = candidate.recordings.iter().find(|c| c.name == b.name) else {
            out.push(Delta {
                name: b.name.clone(),
                baseline: b.clone(),
                candidate: RecordingResult::failed(&b.name, &b.recording, "not in this batch".into()),
                regressions: vec![Regression::Missing],
            });
            continue;
        };
        let mut r = Vec::new();
        if let Some(e) = &c.error {
            r.push(Regression::Failed(e.clone()));
        } else {
            if b.converged && !c.converged {
                r.push(Regression::ConvergenceLost);
            }
            if let (Some(bm), Some(cm)) = (b.rmse_m, c.rmse_m)
                && cm > bm * (1.0 + t.rmse_increase_fraction)
                && cm > bm + t.rmse_increase_m
            {
                r.push(Regression::Rmse { baseline_m: bm, now_m: cm });
            }
            if c.divergences > b.divergences {
                r.push(Regression::NewDivergence { baseline: b.divergences, now: c.divergences });
            }
            if let (Some(bs), Some(cs)) = (b.time_to_convergence_s, c.time_to_convergence_s)
                && cs > bs * (1.0 + t.convergence_time_increase_fraction)
                && cs > bs + t.convergence_time_increase_s
            {
                r.push(Regression::SlowerConvergence { baseline_s: bs, now_s: cs });
            }
        }
        out.push(Delta { name: b.name.clone(), baseline: b.clone(), candidate: c.clone(), regressions: r });
    }
    out
}

/// Shards' reports (name of each input, report) merged into the whole
/// batch: the same manifest and settings throughout, every shard of one
/// count exactly once, every entry of the manifest exactly once.
pub fn merge(inputs: Vec<(String, BatchReport)>, command: String) -> Result<BatchReport, BatchError> {
    let Some((first_name, first)) = inputs.first().cloned() else {
        return Err(BatchError::Merge("no reports to merge".into()));
    };
    let mut shards = Vec::new();
    let mut recordings: Vec<RecordingResult> = Vec::new();
    let mut commands = Vec::new();
    for (name, r) in inputs {
        if r.manifest != first.manifest {
            return Err(BatchError::Merge(format!("{name}: made from another manifest than {first_name}")));
        }
        if r.settings != first.settings {
            return Err(BatchError::Merge(format!(
                "{name}: ran with other settings than {first_name} ({:?} vs {:?})",
                r.settings, first.settings
            )));
        }
        shards.push(r.shard);
        commands.extend(r.commands);
        for rec in r.recordings {
            if recordings.iter().any(|x| x.name == rec.name) {
                return Err(BatchError::Merge(format!("{name}: recording {:?} appears in two inputs", rec.name)));
            }
            recordings.push(rec);
        }
    }
    if let Some(Some((_, n))) = shards.first() {
        let mut seen: Vec<usize> =
            shards.iter().map(|s| s.filter(|(_, m)| m == n).map_or(usize::MAX, |(i, _)| i)).collect();
        seen.sort_unstable();
        if seen != (0..*n).collect::<Vec<_>>() {
            return Err(BatchError::Merge(format!("expected shards 0..{n} of {n} once each, got {shards:?}")));
        }
    } else if shards.len() > 1 {
        return Err(BatchError::Merge(format!("an unsharded report merges with nothing (got {shards:?})")));
    }
    let missing: Vec<&String> = first.manifest.iter().filter(|m| !recordings.iter().any(|r| &r.name == *m)).collect();
    if !missing.is_empty() {
        return Err(BatchError::Merge(format!(
            "the inputs lack {} of the manifest's {} recordings, e.g. {:?}",
            missing.len(),
            first.manifest.len(),
            missing[0]
        )));
    }
    if recordings.len() != first.manifest.len() {
        return Err(BatchError::Merge("the inputs hold recordings that are not in their manifest".into()));
    }
    let ordered = first.manifest.iter().filter_map(|m| recordings.iter().find(|r| &r.name == m).cloned()).collect();
    commands.push(command);
    Ok(BatchReport { manifest: first.manifest, shard: None, settings: first.settings, commands, recordings: ordered })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(name: &str, rmse: f64, ttc: f64, divergences: usize) -> RecordingResult {
        RecordingResult {
            error: None,
            converged: true,
            convergence_frame: Some(3),
            time_to_convergence_s: Some(ttc),
            rmse_m: Some(rmse),
            heading_rmse_deg: Some(2.0),
            divergences,
            frames: 100,
            median_update_ms: Some(1.0),
            wall_time_s: 1.0,
            ..RecordingResult::failed(name, "x.mcap", String::new())
        }
    }

    fn report(recordings: Vec<RecordingResult>, shard: Option<(usize, usize)>, manifest: &[&str]) -> BatchReport {
        BatchReport {
            manifest: manifest.iter().map(|s| s.to_string()).collect(),
            shard,
            settings: "s".into(),
            commands: vec!["c".into()],
            recordings,
        }
    }

    #[test]
    fn manifest_paths_are_relative_to_the_manifest_and_names_are_checked() {
        let text = r#"{"recordings": [{"name": "a", "recording": "r/a.mcap", "map": "/abs/a.json"}, {"name": "b", "recording": "b.mcap", "map": "m.json", "config": "c.json"}]}"#;
        let e = parse_manifest(text, Path::new("fleet/manifest.json")).unwrap();
        assert_eq!(e[0].recording, Path::new("fleet/r/a.mcap"));
        assert_eq!(e[0].map.as_deref(), Some(Path::new("/abs/a.json")));
        assert_eq!(e[1].config.as_deref(), Some(Path::new("fleet/c.json")));
        for (bad, why) in [
            (r#"{"recordings": []}"#, "no recordings"),
            (r#"{"recordings": [{"name": "a/b", "recording": "x", "map": "m"}]}"#, "cannot name a folder"),
            (
                r#"{"recordings": [{"name": "a", "recording": "x", "map": "m"}, {"name": "a", "recording": "y", "map": "m"}]}"#,
                "appears twice",
            ),
            (r#"{"recordings": [{"name": "a", "recording": "x"}]}"#, "missing field `map`"),
            (
                r#"{"recordings": [{"name": "report.json", "recording": "x", "map": "m"}]}"#,
                "taken by the batch's own outputs",
            ),
            (
                r#"{"recordings": [{"name": "shard-0-of-2", "recording": "x", "map": "m"}]}"#,
                "taken by the batch's own outputs",
            ),
            (r#"{"recordings": [{"name": "a", "recording": "x", "map": "m", "colour": 1}]}"#, "unknown field `colour`"),
        ] {
            let err = parse_manifest(bad, Path::new("m.json")).unwrap_err().to_string();
            assert!(err.starts_with("m.json: ") && err.contains(why), "{bad}: {err}");
        }
    }

    #[test]
    fn the_fleet_line_counts_only_broken_messages() {
        let mut a = result("a", 0.2, 10.0, 0);
        a.unused_messages = 38_832;
        let mut b = result("b", 0.2, 10.0, 0);
        b.skipped_messages = 3;
        let md = report(vec![a, b], None, &["a", "b"]).markdown(None);
        assert!(md.contains("| 0 | 38832 |") && md.contains("| 3 | 0 |"), "{md}");
        assert!(md.contains("3 broken messages skipped.") && !md.contains("38835"), "{md}");
        // A baseline written before the split reads (no `unused_messages`).
        let mut old = serde_json::to_value(result("a", 0.2, 10.0, 0)).unwrap();
        old.as_object_mut().unwrap().remove("unused_messages");
        assert_eq!(serde_json::from_value::<RecordingResult>(old).unwrap().unused_messages, 0);
    }

    #[test]
    fn the_verdict_follows_the_thresholds() {
        let base = report(
            vec![
                result("a", 0.20, 10.0, 0),
                result("b", 0.20, 10.0, 0),
                result("c", 0.20, 10.0, 0),
                result("d", 0.20, 10.0, 0),
                result("e", 0.20, 10.0, 0),
            ],
            None,
            &["a", "b", "c", "d", "e"],
        );
        let mut weak_c = result("c", 0.20, 10.0, 0);
        weak_c.converged = false;
        let cand = report(
            vec![
                result("a", 0.215, 14.0, 0), // +7.5 % and +1.5 cm, +40 %: within
                result("b", 0.23, 10.0, 0),  // +15 % and +3 cm: regressed
                weak_c,
                result("d", 0.20, 16.0, 1), // slower by 60 % and 6 s, and a divergence
            ],
            None,
            &["a", "b", "c", "d"],
        );
        let d = compare(&base, &cand, &Thresholds::default());
        let verdicts: Vec<(&str, Vec<Regression>)> =
            d.iter().map(|d| (d.name.as_str(), d.regressions.clone())).collect();
        assert_eq!(verdicts[0], ("a", vec![]));
        assert_eq!(verdicts[1], ("b", vec![Regression::Rmse { baseline_m: 0.20, now_m: 0.23 }]));
        assert_eq!(verdicts[2], ("c", vec![Regression::ConvergenceLost]));
        assert_eq!(
            verdicts[3],
            (
                "d",
                vec![
                    Regression::NewDivergence { baseline: 0, now: 1 },
                    Regression::SlowerConvergence { baseline_s: 10.0, now_s: 16.0 }
                ]
            )
        );
        assert_eq!(verdicts[4], ("e", vec![Regression::Missing]));
        // Against itself: nothing.
        assert!(compare(&base, &base, &Thresholds::default()).iter().all(|d| d.regressions.is_empty()));
        // A shard is compared on its own recordings: a, c, e of shard 0/2.
        let shard0 = report(
            vec![result("a", 0.20, 10.0, 0), result("e", 0.20, 10.0, 0)],
            Some((0, 2)),
            &["a", "b", "c", "d", "e"],
        );
        let d0 = compare(&base, &shard0, &Thresholds::default());
        assert_eq!(
            d0.iter().map(|d| (d.name.as_str(), d.regressions.clone())).collect::<Vec<_>>(),
            [("a", vec![]), ("c", vec![Regression::Missing]), ("e", vec![])]
        );
        // A baseline recording dropped from the manifest: shard 0 answers for it, shard 1 does not.
        let shard1 = report(vec![result("b", 0.20, 10.0, 0)], Some((1, 2)), &["a", "b", "c"]);
        let shard0 =
            report(vec![result("a", 0.20, 10.0, 0), result("c", 0.20, 10.0, 0)], Some((0, 2)), &["a", "b", "c"]);
        let names = |d: Vec<Delta>| d.into_iter().map(|d| d.name).collect::<Vec<_>>();
        assert_eq!(names(compare(&base, &shard1, &Thresholds::default())), ["b"]);
        assert_eq!(names(compare(&base, &shard0, &Thresholds::default())), ["a", "c", "d", "e"]);
        let md = cand.markdown(Some(&d));
        assert!(
            md.contains("4 of 5 recordings regressed") && md.contains("RMSE after convergence 0.200 -> 0.230 m"),
            "{md}"
        );
    }

    #[test]
    fn merge_needs_every_shard_and_recording_once() {
        let names = ["a", "b", "c"];
        let s0 = report(vec![result("a", 0.1, 1.0, 0), result("c", 0.1, 1.0, 0)], Some((0, 2)), &names);
        let s1 = report(vec![result("b", 0.1, 1.0, 0)], Some((1, 2)), &names);
        let m = merge(vec![("1".into(), s1.clone()), ("0".into(), s0.clone())], "merge".into()).unwrap();
        assert_eq!(m.recordings.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(), names);
        assert_eq!(m.commands, vec!["c", "c", "merge"]);
        assert_eq!(m.shard, None);
        let e = merge(vec![("0".into(), s0.clone())], "m".into()).unwrap_err().to_string();
        assert!(e.contains("expected shards 0..2"), "{e}");
        let e =
            merge(vec![("0".into(), s0.clone()), ("0 again".into(), s0.clone())], "m".into()).unwrap_err().to_string();
        assert!(e.contains("appears in two inputs"), "{e}");
        let other = BatchReport { settings: "other".into(), ..s1.clone() };
        assert!(
            merge(vec![("0".into(), s0.clone()), ("1".into(), other)], "m".into())
                .unwrap_err()
                .to_string()
                .contains("other settings")
        );
        let lacking = BatchReport { recordings: vec![], ..s1 };
        assert!(
            merge(vec![("0".into(), s0), ("1".into(), lacking)], "m".into())
                .unwrap_err()
                .to_string()
                .contains("lack 1 of the manifest's 3")
        );
    }
}
