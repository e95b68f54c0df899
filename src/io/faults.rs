//! The per-message fault policy of the reader (beyond the paper): a message
//! that cannot be used, or one detection in it, is skipped and counted per
//! topic with its reason, and reading goes on. Reasons: it does not decode,
//! a field is not finite, a box centre lies outside the image or its
//! bearing outside the field of view, the class is unknown, the score is
//! outside the model's range, there is no hypothesis, a `JointState` lacks
//! the wheel joints, or its stamp is implausibly far from its log time.
//!
//! Stamps: real bags are often recorded on another clock than their stamps
//! (simulated time, a robot's unsynchronised clock), so the test is against
//! the topic's *usual* offset `stamp - log time`: the median of its last 15
//! messages once it has 5, before that the offset the probe of the
//! recording's start measured (`Recording::probe`). A stamp farther than the
//! bound (default 10 s) from it is skipped before it reaches the reorder
//! window, so it cannot hold the window back or push the others out as late.

use std::collections::{BTreeMap, VecDeque};

use crate::model::SensorModel;
use crate::replay::input::Role;

/// What a detection must meet to be used: a class of the model, a score in
/// its range `S` and a bearing inside the field of view `[-alpha, alpha]`.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionLimits {
    pub classes: Vec<String>,
    pub score_range: [f64; 2],
    pub half_fov_rad: f64,
}

impl DetectionLimits {
    /// The limits of `model`.
    pub fn of(model: &SensorModel) -> Self {
        Self {
            classes: model.classes().to_vec(),
            score_range: model.params().observation.score_range,
            half_fov_rad: model.half_fov_rad(),
        }
    }

    /// `Ok` when a detection of `class`, `score` and `bearing_rad` can be used.
    pub fn check(&self, class: &str, score: f64, bearing_rad: f64) -> Result<(), SkipReason> {
        if !self.classes.iter().any(|c| c == class) {
            return Err(SkipReason::UnknownClass { class: class.into() });
        }
        let [s0, s1] = self.score_range;
        if !(s0..=s1).contains(&score) {
            return Err(SkipReason::ScoreOutOfRange { score, range: self.score_range });
        }
        if bearing_rad.abs() > self.half_fov_rad {
            return Err(SkipReason::OutsideFov { bearing_rad, half_fov_rad: self.half_fov_rad });
        }
        Ok(())
    }
}

/// Why a message, or one detection in it, was passed over.
#[derive(Clone, Debug, PartialEq)]
pub enum SkipReason {
    /// The bytes do not decode as the channel's type.
    Undecodable(String),
    NotFinite {
        field: String,
        values: Vec<f64>,
    },
    /// A 2D box centre column outside `[0, width]`.
    OutsideImage {
        column: f64,
        width: u32,
    },
    /// A 3D box centre at or behind the camera's image plane.
    BehindCamera {
        forward_m: f64,
    },
    OutsideFov {
        bearing_rad: f64,
        half_fov_rad: f64,
    },
    UnknownClass {
        class: String,
    },
    ScoreOutOfRange {
        score: f64,
        range: [f64; 2],
    },
    /// A detection with no class hypothesis.
    NoHypothesis,
    /// A `JointState` from another publisher: no positions for the wheel joints.
    NoWheelJoints {
        wanted: (String, String),
        names: Vec<String>,
    },
    /// A 2D detection before any `CameraInfo` (its bearing needs `fx` and `cx`).
    BeforeCameraInfo,
    InvalidCamera {
        fx: f64,
        cx: f64,
        width: u32,
    },
    /// `stamp - log time` is `offset_s`, the topic's usual offset `usual_s`.
    StampOffset {
        offset_s: f64,
        usual_s: f64,
        bound_s: f64,
    },
}

impl SkipReason {
    /// Skips that are normal in real bags: a `JointState` of another
    /// publisher on a shared topic, a detector that knows more classes than
    /// the map. They are counted and shown but do not make a bag "bad".
    pub fn is_benign(&self) -> bool {
        matches!(self, SkipReason::NoWheelJoints { .. } | SkipReason::UnknownClass { .. })
    }

    /// A short key for counting (the summary groups by it).
    pub fn kind(&self) -> &'static str {
        match self {
            SkipReason::Undecodable(_) => "undecodable",
            SkipReason::NotFinite { .. } => "not finite",
            SkipReason::OutsideImage { .. } => "box centre outside the image",
            SkipReason::BehindCamera { .. } => "box behind the camera",
            SkipReason::OutsideFov { .. } => "bearing outside the field of view",
            SkipReason::UnknownClass { .. } => "unknown class",
            SkipReason::ScoreOutOfRange { .. } => "score outside the range",
            SkipReason::NoHypothesis => "no hypothesis",
            SkipReason::NoWheelJoints { .. } => "no wheel joints",
            SkipReason::BeforeCameraInfo => "before any CameraInfo",
            SkipReason::InvalidCamera { .. } => "invalid camera matrix",
            SkipReason::StampOffset { .. } => "stamp far from log time",
        }
    }

    /// The message field at fault.
    pub fn field(&self) -> &str {
        match self {
            SkipReason::Undecodable(_) => "(message)",
            SkipReason::NotFinite { field, .. } => field,
            SkipReason::OutsideImage { .. } => "bbox.center.position.x",
            SkipReason::BehindCamera { .. } => "bbox.center.position",
            SkipReason::OutsideFov { .. } => "bearing (from bbox.center)",
            SkipReason::UnknownClass { .. } => "results[].hypothesis.class_id",
            SkipReason::ScoreOutOfRange { .. } => "results[].hypothesis.score",
            SkipReason::NoHypothesis => "results",
            SkipReason::NoWheelJoints { .. } => "name",
            SkipReason::BeforeCameraInfo => "(camera calibration)",
            SkipReason::InvalidCamera { .. } => "k",
            SkipReason::StampOffset { .. } => "header.stamp",
        }
    }
}

impl std::fmt::Display for SkipReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SkipReason::Undecodable(e) => write!(f, "does not decode: {e}"),
            SkipReason::NotFinite { field, values } => write!(f, "`{field}` is not finite: {values:?}"),
            SkipReason::OutsideImage { column, width } => {
                write!(f, "box centre column {column} is outside the image [0, {width}]")
            }
            SkipReason::BehindCamera { forward_m } => {
                write!(f, "box centre is {forward_m} m along the optical axis (at or behind the camera)")
            }
            SkipReason::OutsideFov { bearing_rad, half_fov_rad } => write!(
                f,
                "bearing {:.2} deg is outside the field of view of +-{:.2} deg (camera.fov_deg narrower than the camera's?)",
                bearing_rad.to_degrees(),
                half_fov_rad.to_degrees()
            ),
            SkipReason::UnknownClass { class } => write!(f, "class {class:?} is not in the map"),
            SkipReason::ScoreOutOfRange { score, range } => {
                write!(f, "score {score} is outside the score range [{}, {}]", range[0], range[1])
            }
            SkipReason::NoHypothesis => write!(f, "detection has no class hypothesis"),
            SkipReason::NoWheelJoints { wanted, names } => write!(
                f,
                "no positions for wheel joints {:?}, {:?} in {names:?} (set the wheel joint names)",
                wanted.0, wanted.1
            ),
            SkipReason::BeforeCameraInfo => {
                write!(f, "detections before any CameraInfo message (the bearing needs fx and cx)")
            }
            SkipReason::InvalidCamera { fx, cx, width } => {
                write!(f, "camera matrix K has fx = {fx}, cx = {cx} (width {width})")
            }
            SkipReason::StampOffset { offset_s, usual_s, bound_s } => {
                write!(
                    f,
                    "stamp is {offset_s:.3} s from the log time, the topic's usual offset being {usual_s:.3} s (bound {bound_s} s)"
                )
            }
        }
    }
}

/// What was skipped: a whole message or one detection in it (0-based index).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unit {
    Message,
    Detection(usize),
}

/// One skip, with where it happened.
#[derive(Clone, Debug, PartialEq)]
pub struct Skip {
    pub topic: String,
    pub role: Role,
    pub log_time_ns: u64,
    pub unit: Unit,
    pub reason: SkipReason,
}

impl std::fmt::Display for Skip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "topic {}: message at log time {} ns", self.topic, self.log_time_ns)?;
        if let Unit::Detection(k) = self.unit {
            write!(f, ", detection #{k}")?;
        }
        write!(f, ": field `{}`: {}", self.reason.field(), self.reason)
    }
}

/// Counts of one topic.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TopicSkips {
    pub role: Option<Role>,
    /// Messages read (used or skipped).
    pub messages: u64,
    pub skipped_messages: u64,
    /// Detections read in the topic's messages, and those skipped.
    pub detections: u64,
    pub skipped_detections: u64,
    /// Of those, skips that are normal in real bags and do not count towards
    /// `--max-skipped-fraction` ([`SkipReason::is_benign`]).
    pub benign_messages: u64,
    pub benign_detections: u64,
    /// Per reason kind of the faults: how many, and the first one's text.
    pub reasons: BTreeMap<&'static str, (u64, String)>,
    /// The same for the benign reasons (data not for us, not broken).
    pub benign_reasons: BTreeMap<&'static str, (u64, String)>,
}

/// `kind: count` per reason, the most frequent first.
pub fn reason_summary(reasons: &BTreeMap<&'static str, (u64, String)>) -> String {
    let mut v: Vec<_> = reasons.iter().collect();
    v.sort_by(|a, b| b.1.0.cmp(&a.1.0).then(a.0.cmp(b.0)));
    v.iter().map(|(k, (n, _))| format!("{k}: {n}")).collect::<Vec<_>>().join(", ")
}

/// Whether a stamp fits its topic's clock.
#[derive(Clone, Debug, PartialEq)]
pub enum StampCheck {
    Plausible,
    Outlier(SkipReason),
}

/// The skips and counts of a read, per topic; the skips not yet taken by
/// the caller (for a log line at their frame, or `--strict`).
#[derive(Clone, Debug, Default)]
pub struct SkipLog {
    pub topics: BTreeMap<String, TopicSkips>,
    /// Detections of classes not in the map, by class.
    pub unknown_classes: BTreeMap<String, u64>,
    fresh: Vec<Skip>,
    bound_ns: i64,
    initial_offsets: BTreeMap<String, i64>,
    recent_offsets: BTreeMap<String, VecDeque<i64>>,
}

/// Offsets kept per topic for its usual offset, and how many are needed before they replace the probe's.
const OFFSET_HISTORY: usize = 15;
const OFFSET_MIN_HISTORY: usize = 5;

impl SkipLog {
    pub fn new(bound_ns: i64, initial_offsets: BTreeMap<String, i64>) -> Self {
        Self { bound_ns, initial_offsets, ..Self::default() }
    }

    /// Tests `stamp_ns` against the topic's usual offset from the log time
    /// (every stamp, outliers included, enters the history: a clock that
    /// jumps for good is followed after a few messages).
    pub fn check_stamp(&mut self, topic: &str, stamp_ns: i64, log_time_ns: i64) -> StampCheck {
        let offset = stamp_ns.saturating_sub(log_time_ns);
        // (saturating: hostile stamps and log times must not overflow)
        let history = self.recent_offsets.entry(topic.to_string()).or_default();
        let usual = if history.len() >= OFFSET_MIN_HISTORY {
            let mut v: Vec<i64> = history.iter().copied().collect();
            v.sort_unstable();
            v[v.len() / 2]
        } else {
            self.initial_offsets.get(topic).copied().unwrap_or(0)
        };
        if history.len() == OFFSET_HISTORY {
            history.pop_front();
        }
        history.push_back(offset);
        if offset.saturating_sub(usual).saturating_abs() > self.bound_ns {
            StampCheck::Outlier(SkipReason::StampOffset {
                offset_s: offset as f64 * 1e-9,
                usual_s: usual as f64 * 1e-9,
                bound_s: self.bound_ns as f64 * 1e-9,
            })
        } else {
            StampCheck::Plausible
        }
    }

    fn entry(&mut self, topic: &str, role: Role) -> &mut TopicSkips {
        let t = self.topics.entry(topic.to_string()).or_default();
        t.role = Some(role);
        t
    }

    /// A message read and used, with `detections` detections in it.
    pub fn read(&mut self, topic: &str, role: Role, detections: u64) {
        let t = self.entry(topic, role);
        t.messages += 1;
        t.detections += detections;
    }

    /// A skip: a whole message (`detections` in it, when known, are
    /// skipped with it) or one detection in a message that is used (and
    /// counted in [`Self::read`]; `detections` is then 0).
    pub fn record(&mut self, skip: Skip, detections: u64) {
        if let SkipReason::UnknownClass { class } = &skip.reason {
            *self.unknown_classes.entry(class.clone()).or_default() += 1;
        }
        let benign = u64::from(skip.reason.is_benign());
        let t = self.entry(&skip.topic, skip.role);
        match skip.unit {
            Unit::Message => {
                t.messages += 1;
                t.skipped_messages += 1;
                t.benign_messages += benign;
                t.detections += detections;
                t.skipped_detections += detections;
            }
            Unit::Detection(_) => {
                t.skipped_detections += 1;
                t.benign_detections += benign;
            }
        }
        let reasons = if benign == 1 { &mut t.benign_reasons } else { &mut t.reasons };
        reasons.entry(skip.reason.kind()).or_insert((0, skip.reason.to_string())).0 += 1;
        self.fresh.push(skip);
    }

    /// The skips since the last call, in reading order.
    pub fn take_fresh(&mut self) -> Vec<Skip> {
        std::mem::take(&mut self.fresh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_outlier_stamp_is_caught_against_the_usual_offset_and_a_clock_offset_is_not_one() {
        let s = 1_000_000_000i64;
        // A bag recorded on wall time with simulated stamps: offset -1e6 s throughout.
        let mut log = SkipLog::new(10 * s, BTreeMap::from([("/imu".to_string(), -1_000_000 * s)]));
        let mut outliers = Vec::new();
        for k in 0..40i64 {
            let log_time = 1_700_000_000 * s + k * s / 10;
            let stamp = log_time - 1_000_000 * s + if k == 20 { 3600 * s } else { 0 };
            if let StampCheck::Outlier(r) = log.check_stamp("/imu", stamp, log_time) {
                outliers.push((k, r.kind()));
            }
        }
        assert_eq!(outliers, [(20, "stamp far from log time")]);
        // Without the probe's offset, the first stamps of such a topic are outliers until the history takes over.
        let mut fresh = SkipLog::new(10 * s, BTreeMap::new());
        let flagged = (0..20)
            .filter(|k| matches!(fresh.check_stamp("/x", k * s - 1_000_000 * s, k * s), StampCheck::Outlier(_)))
            .count();
        assert_eq!(flagged, OFFSET_MIN_HISTORY);
    }

    #[test]
    fn limits_name_the_reason_and_fractions_count_messages_and_detections() {
        let limits = DetectionLimits { classes: vec!["door".into()], score_range: [-0.5, 1.5], half_fov_rad: 0.8 };
        assert!(limits.check("door", 0.5, 0.1).is_ok());
        assert_eq!(limits.check("lamp", 0.5, 0.1).unwrap_err().kind(), "unknown class");
        assert_eq!(limits.check("door", 2.0, 0.1).unwrap_err().kind(), "score outside the range");
        assert_eq!(limits.check("door", 0.5, 0.9).unwrap_err().kind(), "bearing outside the field of view");
        let mut log = SkipLog::new(1, BTreeMap::new());
        for _ in 0..9 {
            log.read("/d", Role::Detections, 2);
        }
        let skip = |unit| Skip {
            topic: "/d".into(),
            role: Role::Detections,
            log_time_ns: 5,
            unit,
            reason: SkipReason::NoHypothesis,
        };
        log.record(skip(Unit::Message), 0);
        log.record(skip(Unit::Detection(1)), 0);
        let t = &log.topics["/d"];
        assert_eq!((t.messages, t.skipped_messages, t.detections, t.skipped_detections), (10, 1, 18, 1));
        assert_eq!(reason_summary(&t.reasons), "no hypothesis: 2");
        let fresh = log.take_fresh();
        assert_eq!(fresh.len(), 2);
        assert_eq!(
            fresh[1].to_string(),
            "topic /d: message at log time 5 ns, detection #1: field `results`: detection has no class hypothesis"
        );
        assert!(log.take_fresh().is_empty());
    }
}
