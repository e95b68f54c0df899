//! The replay's side of a divergence's explanation (`explain`): eq. (8) and
//! the support at each released frame with ground truth, the window of the
//! last frames, and the frame ranges asked for (`--explain`), each
//! explained once, when its last frame is released or at the end.

use super::{Event, EventKind, FrameEvidence, FrameRecord, Replay, explain};
use crate::geometry::Pose2;

impl Replay {
    /// Eq. (8) at the truth and at the estimate, and the support, of a released frame with ground truth.
    pub(super) fn evidence(&mut self, record: &FrameRecord, cloud: &(Vec<Pose2>, Vec<f64>)) -> Option<FrameEvidence> {
        let (truth, filter) = (record.ground_truth?, self.filter.as_ref()?);
        let prepared = filter.model().prepare(&record.detections).ok()?;
        Some(explain::frame_evidence(
            filter.model(),
            filter.map().landmarks(),
            &prepared,
            &truth,
            &record.report.estimate.pose,
            (&cloud.0, &cloud.1),
            &self.params.explain,
            &mut self.scratch,
        ))
    }

    /// Keeps what an explanation needs of a released frame.
    pub(super) fn remember(&mut self, record: &FrameRecord) {
        let kept = explain::WindowFrame {
            frame: record.frame,
            t_ns: record.t_ns,
            detections: record.detections.clone(),
            truth: record.ground_truth,
            estimate: record.report.estimate.pose,
            odometry: record.odometry,
            evidence: record.evidence,
        };
        if self.params.explain_ranges.iter().any(|&(a, b)| (a..=b).contains(&record.frame)) {
            self.asked.push(kept.clone());
        }
        if self.window.len() == self.params.explain.window_frames.max(1) {
            self.window.pop_front();
        }
        self.window.push_back(kept);
    }

    /// Explains the ranges asked for that end at `frame` (`None`: every one not explained yet, the
    /// ranges that ran past the last frame), each once.
    pub(super) fn explain_asked(&mut self, frame: Option<u64>) {
        let ranges: Vec<(u64, u64)> = self
            .params
            .explain_ranges
            .iter()
            .copied()
            .filter(|r| frame.is_none_or(|f| r.1 == f) && !self.explained.contains(r))
            .collect();
        for (a, b) in ranges {
            self.explained.insert((a, b));
            let window: Vec<_> = self.asked.iter().filter(|f| (a..=b).contains(&f.frame)).cloned().collect();
            self.push_explanation(None, &window);
        }
    }

    pub(super) fn push_explanation(&mut self, divergence: Option<u64>, window: &[explain::WindowFrame]) {
        let Some(filter) = self.filter.as_ref() else { return };
        if let Some(explanation) =
            explain::explain(filter.model(), filter.map().landmarks(), window, &self.params.explain)
        {
            let last = window.last().expect("explained windows are not empty");
            self.events.push(Event {
                frame: last.frame,
                t_ns: last.t_ns,
                kind: EventKind::Explained { divergence, explanation: Box::new(explanation) },
            });
        }
    }
}
