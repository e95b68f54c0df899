//! A divergence's explanation (`replay::explain`) as the summary JSON holds
//! it and as text for people (the printed summary and the `.rrd`'s document
//! per divergence): the verdict, the per-frame evidence and support, the
//! detections and landmarks named, the motion.

use std::fmt::Write as _;

use serde::Serialize;

use crate::replay::explain::{DetectionShare, Explanation, Named};

/// One named detection.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectionEvidence {
    pub frame: u64,
    pub index: usize,
    pub class: String,
    pub score: f64,
    pub bearing_rad: f64,
    /// Most probable source at the truth and at the estimate: a landmark id, `null` for clutter, with its probability.
    pub landmark_at_truth: Option<u32>,
    pub probability_at_truth: f64,
    pub landmark_at_estimate: Option<u32>,
    pub probability_at_estimate: f64,
    /// Nats by which it favoured the estimate (leave-one-out).
    pub share_nats: f64,
}

/// One named landmark.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LandmarkEvidence {
    pub id: u32,
    pub class: String,
    pub share_nats: f64,
    pub frames: usize,
}

/// One frame of the window.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameRow {
    pub frame: u64,
    pub t_s: f64,
    pub detections: usize,
    /// Eq. (8) at the truth and the estimate (`null` without ground truth, or a zero likelihood).
    pub log_likelihood_truth: Option<f64>,
    pub log_likelihood_estimate: Option<f64>,
    pub cumulative_nats: f64,
    pub support_mass: Option<f64>,
    pub nearest_particle_m: Option<f64>,
    /// Detections expected from mapped objects at the truth (the rest is clutter).
    pub from_objects: Option<f64>,
}

/// The window's motion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MotionEvidence {
    pub odometry_m: f64,
    pub ground_truth_m: f64,
    pub discrepancy_m: f64,
    pub discrepancy_deg: f64,
    pub slip_frames: Vec<u64>,
    pub slip_m: f64,
    pub slip_deg: f64,
    /// `[frame, ground truth step m, odometry step m]` of the largest jump of the truth, if any.
    pub jump: Option<(u64, f64, f64)>,
}

/// A divergence (or a range asked for) explained.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DivergenceReport {
    /// First frame of the divergence (`null`: a range asked for with `--explain`).
    pub frame: Option<u64>,
    pub window: (u64, u64),
    /// `lost support`, `evidence for the wrong pose`, `odometry slip` or `no detections`.
    pub cause: String,
    pub verdict: String,
    /// `sum ln p(Z | estimate) - ln p(Z | truth)` over the window (positive: the detections favoured the estimate).
    pub cumulative_nats: f64,
    pub support_lost_frame: Option<u64>,
    pub frames_without_detections: usize,
    pub detections: Vec<DetectionEvidence>,
    pub landmarks: Vec<LandmarkEvidence>,
    pub motion: MotionEvidence,
    pub frames: Vec<FrameRow>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl DivergenceReport {
    pub fn new(divergence: Option<u64>, e: &Explanation, classes: &[String]) -> Self {
        let class = |c: crate::model::ClassId| classes.get(c.0).cloned().unwrap_or_else(|| format!("#{}", c.0));
        let split = |n: Named| (n.map(|s| s.0), n.map_or(f64::NAN, |s| s.1));
        let detection = |d: &DetectionShare| {
            let ((lt, pt), (le, pe)) = (split(d.at_truth), split(d.at_estimate));
            DetectionEvidence {
                frame: d.frame,
                index: d.index,
                class: class(d.class),
                score: d.score,
                bearing_rad: d.bearing_rad,
                landmark_at_truth: lt,
                probability_at_truth: pt,
                landmark_at_estimate: le,
                probability_at_estimate: pe,
                share_nats: d.share_nats,
            }
        };
        let m = &e.motion;
        Self {
            frame: divergence,
            window: e.frames,
            cause: e.cause.name().into(),
            verdict: e.verdict.clone(),
            cumulative_nats: e.cumulative_nats,
            support_lost_frame: e.support_lost_frame,
            frames_without_detections: e.frames_without_detections,
            detections: e.detections.iter().map(detection).collect(),
            landmarks: e
                .landmarks
                .iter()
                .map(|l| LandmarkEvidence {
                    id: l.id,
                    class: class(l.class),
                    share_nats: l.share_nats,
                    frames: l.frames,
                })
                .collect(),
            motion: MotionEvidence {
                odometry_m: m.odometry_m,
                ground_truth_m: m.truth_m,
                discrepancy_m: m.discrepancy_m,
                discrepancy_deg: m.discrepancy_rad.to_degrees(),
                slip_frames: m.slip_frames.clone(),
                slip_m: m.slip_m,
                slip_deg: m.slip_rad.to_degrees(),
                jump: m.largest_jump,
            },
            frames: e
                .rows
                .iter()
                .map(|r| FrameRow {
                    frame: r.frame,
                    t_s: r.t_ns as f64 * 1e-9,
                    detections: r.detections,
                    log_likelihood_truth: r.evidence.and_then(|v| finite(v.log_likelihood_truth)),
                    log_likelihood_estimate: r.evidence.and_then(|v| finite(v.log_likelihood_estimate)),
                    cumulative_nats: r.cumulative_nats,
                    support_mass: r.evidence.map(|v| v.support_mass),
                    nearest_particle_m: r.evidence.map(|v| v.nearest_particle_m).and_then(finite),
                    from_objects: r.from_objects,
                })
                .collect(),
        }
    }

    /// The title line: which frames, and the verdict.
    pub fn headline(&self) -> String {
        match self.frame {
            Some(f) => {
                format!("divergence at frame {f} (frames {}-{}): {}", self.window.0, self.window.1, self.verdict)
            }
            None => format!("frames {}-{} explained: {}", self.window.0, self.window.1, self.verdict),
        }
    }

    /// Markdown: the headline, the per-frame table, the named detections and landmarks, the motion.
    pub fn markdown(&self) -> String {
        let mut s = format!("# {}\n\n", self.headline());
        let opt = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |v| format!("{v:.d$}"));
        s.push_str("| frame | detections | ln p(Z \\| truth) | ln p(Z \\| estimate) | cumulative (nats) | mass near truth | nearest particle (m) |\n|---|---|---|---|---|---|---|\n");
        for r in &self.frames {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.2} | {} | {} |",
                r.frame,
                r.detections,
                opt(r.log_likelihood_truth, 2),
                opt(r.log_likelihood_estimate, 2),
                r.cumulative_nats,
                opt(r.support_mass, 3),
                opt(r.nearest_particle_m, 2)
            );
        }
        if !self.landmarks.is_empty() {
            s.push_str("\nLandmarks (share in favour of the estimate, nats; leave-one-out):\n\n");
            for l in &self.landmarks {
                let _ =
                    writeln!(s, "- landmark {} ({}): {:.2} nats over {} frames", l.id, l.class, l.share_nats, l.frames);
            }
        }
        if !self.detections.is_empty() {
            s.push_str("\nDetections:\n\n");
            let src = |l: Option<u32>, p: f64| l.map_or("clutter".to_string(), |l| format!("landmark {l} ({p:.2})"));
            for d in &self.detections {
                let _ = writeln!(
                    s,
                    "- frame {} #{} {} {:.2} at {:.1} deg: {} at the estimate, {} at the truth; {:.2} nats",
                    d.frame,
                    d.index,
                    d.class,
                    d.score,
                    d.bearing_rad.to_degrees(),
                    src(d.landmark_at_estimate, d.probability_at_estimate),
                    src(d.landmark_at_truth, d.probability_at_truth),
                    d.share_nats
                );
            }
        }
        let m = &self.motion;
        let _ = writeln!(
            s,
            "\nMotion: the odometry moved {:.2} m, the ground truth {:.2} m; over the window the odometry's motion is {:.2} m and {:.1} deg off the truth's; {} frames off by more than the slip step ({:.2} m, {:.1} deg in all)",
            m.odometry_m,
            m.ground_truth_m,
            m.discrepancy_m,
            m.discrepancy_deg,
            m.slip_frames.len(),
            m.slip_m,
            m.slip_deg
        );
        s
    }
}
