//! What a replay reports: error statistics (`crate::stats`, under evo's
//! names), the summary of a whole replay (a plain struct written
//! as JSON by `serde` and as a table for people), and the static plot in
//! [`plot`]. The numbers come from [`SummaryBuilder`], fed one
//! `replay::FrameRecord` at a time.

pub mod divergence;
pub mod health;
pub mod plot;

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use crate::filter::Localization;
use crate::geometry::Pose2;
use crate::io::faults::{SkipLog, reason_summary};
use crate::replay::input::Role;
use crate::replay::{DivergenceDetector, Event, EventKind, FrameRecord, ReplayCounts};
use crate::stats::{ErrorStats, RpeDelta, RpeStats, quantile};
pub use divergence::DivergenceReport;

/// Errors over all frames with ground truth and from the first convergence on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorSummary {
    pub all: Option<ErrorStats>,
    pub after_convergence: Option<ErrorStats>,
}

/// evo's RPE over all frames with ground truth (what `evo_rpe` gives on the `--export-tum` files) and from
/// the first convergence on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RpeSummary {
    pub all: Option<RpeStats>,
    pub after_convergence: Option<RpeStats>,
}

/// Time per filter step (predict + update + resample), ms.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimingSummary {
    pub median_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
}

/// Messages per topic: those used, those skipped because they were broken,
/// and those not used though nothing was wrong with them (a second motion
/// source, another publisher's `JointState`, detections of classes the map
/// does not have). Only the broken ones say anything about the data.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TopicCounts {
    pub role: String,
    pub read: u64,
    /// Messages skipped as broken (a fault: undecodable, not finite, a glitched stamp, ...).
    pub skipped: u64,
    /// Detections in the topic's messages, and those skipped as broken inside messages that were used.
    #[serde(skip_serializing_if = "is_zero")]
    pub detections: u64,
    #[serde(skip_serializing_if = "is_zero")]
    pub skipped_detections: u64,
    /// Why they were skipped (`reason: count, ...`, the most frequent first).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skip_reason: Option<String>,
    /// Count per reason, with the first skip's text.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub skip_reasons: BTreeMap<String, SkipCount>,
    /// Messages and detections read but not used, nothing wrong with them.
    #[serde(skip_serializing_if = "is_zero")]
    pub unused: u64,
    #[serde(skip_serializing_if = "is_zero")]
    pub unused_detections: u64,
    /// Why not (`reason: count, ...`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unused_reason: Option<String>,
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub unused_reasons: BTreeMap<String, SkipCount>,
}

/// One skip reason on a topic.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SkipCount {
    pub count: u64,
    /// The first one, in full.
    pub first: String,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// The odometry topic's reason when the encoders are the motion source.
pub const ODOMETRY_UNUSED: &str = "not used: the wheel encoders are the motion source";

impl TopicCounts {
    /// The larger of the fractions of messages and of detections skipped
    /// as broken (unused messages left out).
    pub fn skipped_fraction(&self) -> f64 {
        let frac = |k: u64, n: u64| if n == 0 { 0.0 } else { k as f64 / n as f64 };
        frac(self.skipped, self.read).max(frac(self.skipped_detections, self.detections))
    }

    /// Per topic of `roles` (role, topic): the inputs the replay read
    /// (`counts`), and the messages passed over, by the reader (`skipped`,
    /// per topic: count and first reason, broken and benign apart) or by the
    /// replay (odometry when the encoders are the motion source: unused).
    pub fn per_topic(
        roles: &[(Role, String)],
        counts: &ReplayCounts,
        skipped: &SkipLog,
    ) -> BTreeMap<String, TopicCounts> {
        let counted = |reasons: &BTreeMap<&'static str, (u64, String)>| -> BTreeMap<String, SkipCount> {
            reasons
                .iter()
                .map(|(k, (n, first))| (k.to_string(), SkipCount { count: *n, first: first.clone() }))
                .collect()
        };
        let mut messages = BTreeMap::new();
        for (role, topic) in roles {
            let mut c = TopicCounts { role: role.name().into(), ..TopicCounts::default() };
            if let Some(t) = skipped.topics.get(topic) {
                c.read = t.messages;
                c.detections = t.detections;
                c.skipped = t.skipped_messages - t.benign_messages;
                c.skipped_detections = t.skipped_detections - t.benign_detections;
                c.unused = t.benign_messages;
                c.unused_detections = t.benign_detections;
                if !t.reasons.is_empty() {
                    c.skip_reason = Some(reason_summary(&t.reasons));
                    c.skip_reasons = counted(&t.reasons);
                }
                if !t.benign_reasons.is_empty() {
                    c.unused_reason = Some(reason_summary(&t.benign_reasons));
                    c.unused_reasons = counted(&t.benign_reasons);
                }
            }
            if *role == Role::Odometry && counts.odometry_messages_unused > 0 {
                c.unused += counts.odometry_messages_unused;
                c.unused_reason = Some(ODOMETRY_UNUSED.into());
            }
            messages.insert(topic.clone(), c);
        }
        messages
    }
}

/// A planar trajectory as a TUM file: seconds with nine decimals (the
/// nanoseconds exactly), positions and the yaw quaternion in Rust's
/// shortest round-trip form (a reader gets the same `f64`s back).
pub fn tum(poses: &[(i64, Pose2)]) -> String {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for (t, p) in poses {
        let (sign, t) = (if *t < 0 { "-" } else { "" }, t.unsigned_abs());
        let (secs, nanos) = (t / 1_000_000_000, t % 1_000_000_000);
        let half = 0.5 * p.theta;
        let _ = writeln!(s, "{sign}{secs}.{nanos:09} {} {} 0 0 0 {} {}", p.x, p.y, half.sin(), half.cos());
    }
    s
}

/// How the replay was run (what a reader needs to reproduce it).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunInfo {
    pub recording: String,
    pub map: String,
    /// Where the sensor parameters came from.
    pub config: String,
    pub particles: usize,
    pub association: String,
    pub init: String,
    pub filter: String,
    pub likelihood: String,
    pub seed: u64,
}

/// The summary of one replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    #[serde(flatten)]
    pub run: RunInfo,
    /// Camera frames (detection messages) replayed.
    pub frames: u64,
    /// Filter updates (one per frame).
    pub updates: u64,
    pub frames_with_ground_truth: u64,
    pub converged: bool,
    pub convergence_frame: Option<u64>,
    /// From the first frame to the first frame of the convergence run, s.
    pub time_to_convergence_s: Option<f64>,
    pub position_error_m: ErrorSummary,
    pub orientation_error_deg: ErrorSummary,
    /// evo's RPE (`evo_rpe --delta 1 --delta_unit m`, and `f`) over the frames with ground truth, and from
    /// the first convergence on.
    pub rpe_per_m: RpeSummary,
    pub rpe_per_frame: RpeSummary,
    /// First frame of each divergence.
    pub divergence_frames: Vec<u64>,
    /// Each divergence explained: its cause, verdict and evidence (`replay::explain`).
    pub divergences: Vec<DivergenceReport>,
    /// The frame ranges asked for with `--explain`, explained.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub explanations: Vec<DivergenceReport>,
    /// The filter's own assessment (no ground truth): first frame it
    /// reported itself converged, the frames it reported itself lost, and its
    /// status at the last frame.
    pub self_converged_frame: Option<u64>,
    pub self_lost_frames: Vec<u64>,
    pub final_status: String,
    pub frames_without_ground_truth: u64,
    /// Detection frames before a local start found its ground-truth pose (not replayed).
    pub frames_before_start: u64,
    pub update_time: Option<TimingSummary>,
    pub messages: BTreeMap<String, TopicCounts>,
    /// Inputs dropped by the stamp reorder window (more than the window late).
    pub late_messages: u64,
    /// Detections of classes the model does not know, by class.
    pub unknown_class_detections: BTreeMap<String, u64>,
    /// Frames of the camera clock no detection message came for (they saw nothing).
    #[serde(skip_serializing_if = "is_zero")]
    pub empty_camera_frames: u64,
    /// Landmarks the map's health judged (enough detections expected at the estimate while converged).
    pub map_landmarks_judged: usize,
    /// Where the map looks wrong (`crate::health`): landmarks missing or moved, unmapped objects.
    pub map_suspects: Vec<health::MapSuspect>,
    /// The evidence of every landmark seen, map order.
    pub map_landmarks: Vec<health::LandmarkEvidence>,
    /// Wall time of the whole replay, s (a timing field: differs run to run).
    pub wall_time_s: f64,
}

/// The series a summary and the plot are made of, one entry per frame
/// (about 150 bytes per frame).
#[derive(Clone, Debug, Default)]
pub struct SummaryBuilder {
    pub frames: u64,
    pub first_t_ns: Option<i64>,
    /// `(t_ns, frame, position error m, heading error deg)` for frames with ground truth.
    pub errors: Vec<(i64, u64, f64, f64)>,
    pub update_ms: Vec<f64>,
    pub estimate: Vec<Pose2>,
    pub ground_truth: Vec<Pose2>,
    pub odometry: Vec<Pose2>,
    /// Frames where the filter's own status changed, with the new status.
    pub status_changes: Vec<(u64, Localization)>,
    /// `(t_ns, estimate, ground truth)` of the frames with ground truth (evo's APE / RPE, TUM files).
    pub paired: Vec<(i64, Pose2, Pose2)>,
    /// Frame times, parallel to `estimate`.
    pub estimate_t_ns: Vec<i64>,
    /// Explanations of divergences and of ranges asked for.
    pub divergences: Vec<DivergenceReport>,
    pub explanations: Vec<DivergenceReport>,
}

impl SummaryBuilder {
    pub fn push(&mut self, f: &FrameRecord) {
        self.frames += 1;
        self.first_t_ns.get_or_insert(f.t_ns);
        if let Some((p, o)) = f.error {
            self.errors.push((f.t_ns, f.frame, p, o));
        }
        self.update_ms.push(f.update_ms);
        self.estimate.push(f.report.estimate.pose);
        self.estimate_t_ns.push(f.t_ns);
        if let Some(gt) = f.ground_truth {
            self.ground_truth.push(gt);
            self.paired.push((f.t_ns, f.report.estimate.pose, gt));
        }
        self.odometry.push(f.odometry);
        if f.report.status_changed_from.is_some() {
            self.status_changes.push((f.frame, f.report.status));
        }
    }

    fn rpe(&self, delta: RpeDelta, converged_at: Option<u64>) -> RpeSummary {
        let of = |from: usize| {
            let (est, truth): (Vec<Pose2>, Vec<Pose2>) = self.paired[from..].iter().map(|p| (p.1, p.2)).unzip();
            RpeStats::of(&est, &truth, delta)
        };
        // The frames with ground truth from the first of the convergence run on.
        let from = converged_at.map(|f| self.errors.iter().position(|e| e.1 >= f).unwrap_or(self.errors.len()));
        RpeSummary { all: of(0), after_convergence: from.and_then(of) }
    }

    /// The estimate at every frame and the ground truth where there is one, as TUM trajectory
    /// files (`t x y z qx qy qz qw`; what `evo_ape tum` / `evo_rpe tum` read).
    pub fn tum_files(&self) -> (String, String) {
        let est: Vec<(i64, Pose2)> = self.estimate_t_ns.iter().copied().zip(self.estimate.iter().copied()).collect();
        let truth: Vec<(i64, Pose2)> = self.paired.iter().map(|p| (p.0, p.2)).collect();
        (tum(&est), tum(&truth))
    }

    /// Takes the explanations out of the replay's events (`classes`: the model's class names).
    pub fn push_event(&mut self, event: &Event, classes: &[String]) {
        if let EventKind::Explained { divergence, explanation } = &event.kind {
            let r = DivergenceReport::new(*divergence, explanation, classes);
            if divergence.is_some() { self.divergences.push(r) } else { self.explanations.push(r) }
        }
    }

    /// The summary, given the detector's verdicts and the message counts.
    pub fn summary(
        &self,
        run: RunInfo,
        detector: &DivergenceDetector,
        messages: BTreeMap<String, TopicCounts>,
        extra: Extra,
    ) -> Summary {
        let convergence = detector.first_convergence();
        let split = |pick: fn(&(i64, u64, f64, f64)) -> f64| {
            let all: Vec<f64> = self.errors.iter().map(pick).collect();
            let after: Vec<f64> = match convergence {
                Some((frame, _)) => self.errors.iter().filter(|e| e.1 >= frame).map(pick).collect(),
                None => Vec::new(),
            };
            ErrorSummary { all: ErrorStats::of(&all), after_convergence: ErrorStats::of(&after) }
        };
        Summary {
            run,
            frames: self.frames,
            updates: self.update_ms.len() as u64,
            frames_with_ground_truth: self.errors.len() as u64,
            converged: convergence.is_some(),
            convergence_frame: convergence.map(|c| c.0),
            time_to_convergence_s: convergence.zip(self.first_t_ns).map(|((_, t), t0)| (t - t0) as f64 * 1e-9),
            position_error_m: split(|e| e.2),
            orientation_error_deg: split(|e| e.3),
            rpe_per_m: self.rpe(RpeDelta::Metres(1.0), convergence.map(|c| c.0)),
            rpe_per_frame: self.rpe(RpeDelta::Frames(1), convergence.map(|c| c.0)),
            divergence_frames: detector.divergence_frames(),
            divergences: self.divergences.clone(),
            explanations: self.explanations.clone(),
            self_converged_frame: self.status_changes.iter().find(|s| s.1 == Localization::Converged).map(|s| s.0),
            self_lost_frames: self.status_changes.iter().filter(|s| s.1 == Localization::Lost).map(|s| s.0).collect(),
            final_status: self.status_changes.last().map_or(Localization::Uncertain, |s| s.1).name().into(),
            frames_without_ground_truth: extra.frames_without_ground_truth,
            frames_before_start: extra.frames_before_start,
            update_time: (!self.update_ms.is_empty()).then(|| TimingSummary {
                median_ms: quantile(&self.update_ms, 0.5),
                p95_ms: quantile(&self.update_ms, 0.95),
                max_ms: self.update_ms.iter().copied().fold(0.0, f64::max),
            }),
            messages,
            late_messages: extra.late_messages,
            unknown_class_detections: extra.unknown_class_detections,
            empty_camera_frames: extra.empty_camera_frames,
            map_landmarks_judged: extra.map_health.judged,
            map_suspects: extra.map_health.suspects,
            map_landmarks: extra.map_health.landmarks,
            wall_time_s: extra.wall_time_s,
        }
    }
}

/// Suspects printed at most (the JSON has them all).
const MAX_SUSPECT_LINES: usize = 12;

/// Counts from outside the frames.
#[derive(Clone, Debug, Default)]
pub struct Extra {
    pub frames_without_ground_truth: u64,
    pub frames_before_start: u64,
    pub late_messages: u64,
    pub unknown_class_detections: BTreeMap<String, u64>,
    /// Frames of the camera clock that no detection message came for (they saw nothing).
    pub empty_camera_frames: u64,
    pub map_health: health::HealthReport,
    pub wall_time_s: f64,
}

impl Summary {
    /// The JSON written by `--summary`.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a summary always serialises")
    }

    /// The table printed at the end of a replay.
    pub fn table(&self) -> String {
        let r = &self.run;
        let mut s = String::new();
        let _ = writeln!(s, "semloc replay: {} (map {}, config {})", r.recording, r.map, r.config);
        let _ = writeln!(
            s,
            "  {} frames, {} updates, {} particles, association {}, init {}, filter {}, likelihood {}, seed {}",
            self.frames, self.updates, r.particles, r.association, r.init, r.filter, r.likelihood, r.seed
        );
        match (self.convergence_frame, self.time_to_convergence_s) {
            (Some(f), Some(t)) => {
                let _ = writeln!(s, "  converged at frame {f}, {t:.1} s after the first frame");
            }
            _ => {
                let _ = writeln!(s, "  did not converge");
            }
        }
        if self.divergence_frames.is_empty() {
            let _ = writeln!(s, "  divergences: none");
        } else {
            let frames: Vec<String> = self.divergence_frames.iter().map(u64::to_string).collect();
            let _ = writeln!(s, "  DIVERGED at frame{} {}", if frames.len() > 1 { "s" } else { "" }, frames.join(", "));
        }
        for d in self.divergences.iter().chain(&self.explanations) {
            let _ = writeln!(s, "    {}", d.headline());
        }
        let _ = writeln!(
            s,
            "  map health: {} landmarks judged, {}",
            self.map_landmarks_judged,
            match self.map_suspects.len() {
                0 => "no suspects".to_string(),
                n => format!("{n} suspect{}", if n > 1 { "s" } else { "" }),
            }
        );
        for m in self.map_suspects.iter().take(MAX_SUSPECT_LINES) {
            let _ = writeln!(s, "    {}", m.line());
        }
        if self.map_suspects.len() > MAX_SUSPECT_LINES {
            let _ = writeln!(s, "    ... and {} more in the JSON summary", self.map_suspects.len() - MAX_SUSPECT_LINES);
        }
        let lost: Vec<String> = self.self_lost_frames.iter().map(u64::to_string).collect();
        let _ = writeln!(
            s,
            "  the filter's own view: {}{}; {} at the end",
            self.self_converged_frame
                .map_or("never reported converged".to_string(), |f| format!("reported converged at frame {f}")),
            if lost.is_empty() {
                ", never lost".to_string()
            } else {
                format!(", lost at frame{} {}", if lost.len() > 1 { "s" } else { "" }, lost.join(", "))
            },
            self.final_status
        );
        let _ = writeln!(
            s,
            "  {:<40}{:>8}{:>8}{:>8}{:>8}{:>8}{:>8}{:>8}",
            "", "rmse", "mean", "median", "std", "min", "max", "frames"
        );
        for (name, e) in
            [("position error (m)", &self.position_error_m), ("heading error (deg)", &self.orientation_error_deg)]
        {
            for (part, stats) in [("all frames", &e.all), ("after convergence", &e.after_convergence)] {
                let label = format!("{name}, {part}");
                match stats {
                    Some(x) => {
                        let _ = writeln!(
                            s,
                            "  {label:<40}{:>8.3}{:>8.3}{:>8.3}{:>8.3}{:>8.3}{:>8.3}{:>8}",
                            x.rmse, x.mean, x.median, x.std, x.min, x.max, x.count
                        );
                    }
                    None => {
                        let _ = writeln!(s, "  {label:<40}{:>8}", "-");
                    }
                }
            }
        }
        for (name, r) in [("per 1 m travelled", &self.rpe_per_m), ("per frame", &self.rpe_per_frame)] {
            let line = |r: &RpeStats| {
                format!(
                    "{:.3} m, {:.3} deg ({} pairs)",
                    r.translation_m.rmse, r.rotation_deg.rmse, r.translation_m.count
                )
            };
            if let Some(all) = &r.all {
                let _ = writeln!(
                    s,
                    "  relative pose error (evo's RPE) {name}, rmse: all frames {}{}",
                    line(all),
                    r.after_convergence.as_ref().map_or(String::new(), |a| format!("; after convergence {}", line(a)))
                );
            }
        }
        if let Some(t) = &self.update_time {
            let _ = writeln!(
                s,
                "  update time: median {:.2} ms, p95 {:.2} ms, max {:.2} ms",
                t.median_ms, t.p95_ms, t.max_ms
            );
        }
        let _ = writeln!(s, "  {:<32}{:<14}{:>10}{:>10}{:>10}  reason", "topic", "role", "read", "skipped", "unused");
        let with_detections = |m: u64, d: u64| if d > 0 { format!("{m}+{d}d") } else { m.to_string() };
        for (topic, c) in &self.messages {
            let reason =
                [c.skip_reason.as_deref(), c.unused_reason.as_deref()].into_iter().flatten().collect::<Vec<_>>();
            let line = format!(
                "  {topic:<32}{:<14}{:>10}{:>10}{:>10}  {}",
                c.role,
                c.read,
                with_detections(c.skipped, c.skipped_detections),
                with_detections(c.unused, c.unused_detections),
                reason.join("; ")
            );
            let _ = writeln!(s, "{}", line.trim_end());
        }
        if self.frames_without_ground_truth > 0 {
            let _ =
                writeln!(s, "  frames without ground truth within the tolerance: {}", self.frames_without_ground_truth);
        }
        if self.frames_before_start > 0 {
            let _ = writeln!(
                s,
                "  frames before the first ground-truth pose (local start, not replayed): {}",
                self.frames_before_start
            );
        }
        if self.empty_camera_frames > 0 {
            let _ =
                writeln!(s, "  camera frames without a detection message (saw nothing): {}", self.empty_camera_frames);
        }
        if self.late_messages > 0 {
            let _ = writeln!(s, "  messages dropped as late (beyond the reorder window): {}", self.late_messages);
        }
        for (class, n) in &self.unknown_class_detections {
            let _ = writeln!(s, "  detections of unknown class {class:?} not used: {n}");
        }
        let _ = writeln!(s, "  wall time {:.2} s", self.wall_time_s);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::faults::{Skip, SkipReason, Unit};

    #[test]
    fn unused_messages_are_counted_apart_from_broken_ones() {
        let mut log = SkipLog::new(1, BTreeMap::new());
        let skip =
            |topic: &str, role, reason| Skip { topic: topic.into(), role, log_time_ns: 1, unit: Unit::Message, reason };
        for _ in 0..4 {
            log.read("/joint_states", Role::Encoders, 0);
            log.read("/odom", Role::Odometry, 0);
        }
        let foreign = || SkipReason::NoWheelJoints { wanted: ("l".into(), "r".into()), names: vec!["arm".into()] };
        log.record(skip("/joint_states", Role::Encoders, foreign()), 0);
        log.record(skip("/joint_states", Role::Encoders, foreign()), 0);
        log.record(skip("/joint_states", Role::Encoders, SkipReason::Undecodable("short".into())), 0);
        let counts = ReplayCounts { odometry_messages_unused: 4, ..ReplayCounts::default() };
        let roles = [(Role::Encoders, "/joint_states".to_string()), (Role::Odometry, "/odom".to_string())];
        let m = TopicCounts::per_topic(&roles, &counts, &log);
        let (j, o) = (&m["/joint_states"], &m["/odom"]);
        assert_eq!((j.read, j.skipped, j.unused), (7, 1, 2));
        assert_eq!(j.skip_reason.as_deref(), Some("undecodable: 1"));
        assert_eq!(j.unused_reason.as_deref(), Some("no wheel joints: 2"));
        assert!((j.skipped_fraction() - 1.0 / 7.0).abs() < 1e-12, "only the broken one counts");
        assert_eq!((o.read, o.skipped, o.unused), (4, 0, 4));
        assert_eq!(o.unused_reason.as_deref(), Some(ODOMETRY_UNUSED));
        assert_eq!(o.skipped_fraction(), 0.0);
    }
}
