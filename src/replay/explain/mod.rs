//! Why a replay diverged (beyond the paper): the evidence, the support and
//! the motion over the frames leading up to a divergence, and a verdict in
//! words drawn from those figures. No I/O; `report` and `viz` show it.
//!
//! Per frame with ground truth ([`frame_evidence`]):
//! - **evidence**: `ln p(Z | x)` of eq. (8), computed exactly, at the ground
//!   truth and at the estimate;
//! - **support**: the posterior mass (the particles' normalised weights after
//!   the update) within [`ExplainParams::support_radius_m`] and
//!   [`ExplainParams::support_heading_rad`] of the ground truth, and the
//!   nearest particle's distance.
//!
//! Over a window ([`explain`]):
//! - the cumulative difference `sum_t ln p(Z_t | x̂_t) - ln p(Z_t | x_t)`
//!   (positive: the detections favoured the estimate over the truth), with
//!   each detection's and each landmark's share, leave-one-out: detection
//!   `j`'s share is `[ln L(Z | x̂) - ln L(Z \ z_j | x̂)] - [ln L(Z | x) - ln L(Z \ z_j | x)]`,
//!   a landmark's the same with the landmark left out of the map (a
//!   landmark expected but not seen at the truth, a phantom, has a
//!   positive share). Shares need not add up to the total: associations
//!   interact;
//! - the odometry increment of each frame against the ground truth's;
//! - the marginals of eq. (8) of the named detections at both poses.
//!
//! The verdict, first match ([`Cause`]):
//! 1. **lost support, carried**: in one frame the ground truth moved
//!    [`ExplainParams::carried_m`] more than the odometry, or turned
//!    [`ExplainParams::carried_rad`] more (a kidnapping, or a jump of the
//!    ground truth);
//! 2. **odometry slip**: the frames whose odometry increment is off the
//!    truth's by more than `slip_step_m` / `slip_step_rad` add up to
//!    `slip_total_m` / `slip_total_rad`;
//! 3. **evidence for the wrong pose**: the detections favoured the estimate by
//!    more than `wrong_pose_nats` (a map error or a detector error);
//! 4. **no detections**: at least `empty_fraction` of the frames saw nothing;
//! 5. otherwise **lost support** when the mass near the truth fell below
//!    `lost_support_mass` (the detections favoured the truth, the particles were
//!    elsewhere), else evidence for the wrong pose, weakly (the truth kept
//!    support; the estimate took another mode).

use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::{LikelihoodConfig, LikelihoodMethod, Scratch, association_marginals, log_likelihood};
use crate::model::{AssociationTerms, ClassId, Detection, Landmark, PreparedDetections, SensorModel};

/// Thresholds of the explanation; the defaults are set against the constructed cases (tests/e2e/explain.rs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExplainParams {
    /// Frames before a divergence was detected that it is explained from (with the detection frame). Default 20.
    pub window_frames: usize,
    /// Support gate around the ground truth: 0.5 m and 10 deg (the figures).
    pub support_radius_m: f64,
    pub support_heading_rad: f64,
    /// Mass near the truth below which it has lost support. Default 0.01.
    pub lost_support_mass: f64,
    /// The truth moving this much more than the odometry in one frame, or turning this much more, is a
    /// carried robot. Default 1 m (twice the simulated robot's distance per frame) and 90 deg.
    pub carried_m: f64,
    pub carried_rad: f64,
    /// A frame's odometry increment this far off the truth's counts towards a slip: 0.2 m or 10 deg,
    /// ten times the increments' noise on the realistic recordings.
    pub slip_step_m: f64,
    pub slip_step_rad: f64,
    /// The counted frames' discrepancies adding up to this are a slip: 1 m or 30 deg.
    pub slip_total_m: f64,
    pub slip_total_rad: f64,
    /// Cumulative nats in favour of the estimate that make a wrong-pose verdict. Default 3 (e^3 = 20:1).
    pub wrong_pose_nats: f64,
    /// Fraction of the window's frames without detections that make a no-detections verdict. Default 0.5.
    pub empty_fraction: f64,
    /// Detections and landmarks named. Default 3.
    pub named: usize,
}

impl Default for ExplainParams {
    fn default() -> Self {
        Self {
            window_frames: 20,
            support_radius_m: 0.5,
            support_heading_rad: 10f64.to_radians(),
            lost_support_mass: 0.01,
            carried_m: 1.0,
            carried_rad: 90f64.to_radians(),
            slip_step_m: 0.2,
            slip_step_rad: 10f64.to_radians(),
            slip_total_m: 1.0,
            slip_total_rad: 30f64.to_radians(),
            wrong_pose_nats: 3.0,
            empty_fraction: 0.5,
            named: 3,
        }
    }
}

/// One frame's evidence and support against its ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameEvidence {
    /// `ln p(Z | x)` of eq. (8) at the ground truth and at the estimate (`-inf`: exactly zero).
    pub log_likelihood_truth: f64,
    pub log_likelihood_estimate: f64,
    /// Posterior mass within the support gate of the truth.
    pub support_mass: f64,
    /// Distance from the truth to the nearest particle, m.
    pub nearest_particle_m: f64,
}

impl FrameEvidence {
    /// `ln p(Z | x̂) - ln p(Z | x)`, clamped to +-[`MAX_FRAME_NATS`] (a zero likelihood is the clamp).
    pub fn difference(&self) -> f64 {
        clamp_nats(self.log_likelihood_estimate - self.log_likelihood_truth)
    }
}

/// Largest difference one frame contributes (a zero likelihood would be infinite).
pub const MAX_FRAME_NATS: f64 = 50.0;

fn clamp_nats(d: f64) -> f64 {
    if d.is_nan() { 0.0 } else { d.clamp(-MAX_FRAME_NATS, MAX_FRAME_NATS) }
}

/// The exact eq. (8) (no gating, no approximation).
fn exact() -> LikelihoodConfig {
    LikelihoodConfig::with_method(LikelihoodMethod::Exact)
}

fn terms_at(
    model: &SensorModel,
    pose: &Pose2,
    landmarks: &[Landmark],
    frame: &PreparedDetections,
    out: &mut AssociationTerms,
) -> bool {
    model.association_terms(pose, landmarks, frame, out).is_ok()
}

/// Eq. (8) exactly; where the exact sum is refused (a component too large), the default method's
/// (gated, approximated beyond its size): a figure, not a zero likelihood.
fn ll(terms: &AssociationTerms, scratch: &mut Scratch) -> f64 {
    log_likelihood(terms, &exact(), scratch)
        .or_else(|_| log_likelihood(terms, &LikelihoodConfig::default(), scratch))
        .map_or(f64::NEG_INFINITY, |l| l.log_likelihood)
}

/// The evidence and support of a frame: eq. (8) at `truth` and `estimate`,
/// and the particles (`poses`, normalised linear `weights`) near `truth`.
pub fn frame_evidence(
    model: &SensorModel,
    landmarks: &[Landmark],
    frame: &PreparedDetections,
    truth: &Pose2,
    estimate: &Pose2,
    cloud: (&[Pose2], &[f64]),
    params: &ExplainParams,
    scratch: &mut Scratch,
) -> FrameEvidence {
    let mut terms = AssociationTerms::default();
    let mut at = |pose: &Pose2| {
        if terms_at(model, pose, landmarks, frame, &mut terms) { ll(&terms, scratch) } else { f64::NEG_INFINITY }
    };
    let (log_likelihood_truth, log_likelihood_estimate) = (at(truth), at(estimate));
    let (poses, weights) = cloud;
    let (mut mass, mut nearest) = (0.0, f64::INFINITY);
    for (p, w) in poses.iter().zip(weights) {
        let d = (p.x - truth.x).hypot(p.y - truth.y);
        nearest = nearest.min(d);
        if d <= params.support_radius_m && wrap_angle(p.theta - truth.theta).abs() <= params.support_heading_rad {
            mass += w;
        }
    }
    FrameEvidence { log_likelihood_truth, log_likelihood_estimate, support_mass: mass, nearest_particle_m: nearest }
}

/// What the explanation keeps of a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowFrame {
    pub frame: u64,
    pub t_ns: i64,
    pub detections: Vec<Detection>,
    pub truth: Option<Pose2>,
    pub estimate: Pose2,
    /// Dead-reckoned pose (world frame).
    pub odometry: Pose2,
    pub evidence: Option<FrameEvidence>,
}

/// The verdict's kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    /// The true pose was not among the particles (carried away, or drifted off).
    LostSupport,
    /// The detections favoured the estimate over the truth (a map or detector error).
    WrongPoseEvidence,
    /// The odometry's increments were off the truth's.
    OdometrySlip,
    /// The frames saw (almost) nothing: odometry alone.
    NoDetections,
}

impl Cause {
    pub fn name(self) -> &'static str {
        match self {
            Cause::LostSupport => "lost support",
            Cause::WrongPoseEvidence => "evidence for the wrong pose",
            Cause::OdometrySlip => "odometry slip",
            Cause::NoDetections => "no detections",
        }
    }
}

/// A landmark an association names: its id and probability.
pub type Named = Option<(u32, f64)>;

/// One detection's part in the difference.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionShare {
    pub frame: u64,
    /// Index in the frame's detections.
    pub index: usize,
    pub class: ClassId,
    pub score: f64,
    pub bearing_rad: f64,
    /// The most probable source (landmark id, probability; `None`: clutter) at the truth and at the estimate.
    pub at_truth: Named,
    pub at_estimate: Named,
    /// Nats by which it favoured the estimate (leave-one-out).
    pub share_nats: f64,
}

/// One landmark's part, summed over the window.
#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkShare {
    pub id: u32,
    pub class: ClassId,
    pub share_nats: f64,
    /// Frames it was detectable from either pose.
    pub frames: usize,
}

/// The window's motion against the ground truth.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Motion {
    /// Path lengths over the window, m.
    pub odometry_m: f64,
    pub truth_m: f64,
    /// The odometry's relative motion from the window's first frame to its last against the truth's.
    pub discrepancy_m: f64,
    pub discrepancy_rad: f64,
    /// The frames counted as slipping, and their discrepancies' sums.
    pub slip_frames: Vec<u64>,
    pub slip_m: f64,
    pub slip_rad: f64,
    /// The frame where the truth moved most beyond the odometry: `(frame, truth step m, odometry step m)`.
    pub largest_jump: Option<(u64, f64, f64)>,
}

/// One frame's figures in the window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowRow {
    pub frame: u64,
    pub t_ns: i64,
    pub detections: usize,
    pub evidence: Option<FrameEvidence>,
    /// Running sum of the clamped differences.
    pub cumulative_nats: f64,
    /// At the truth, the larger of the detections explained by mapped objects (`sum_j 1 - P(clutter)`,
    /// eq. (8)'s marginals) and of the detections the map expects (`sum_i p_d`); under 0.5: a frame that saw nothing.
    pub from_objects: Option<f64>,
}

/// Why the filter went wrong over a window of frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Explanation {
    /// First and last frame of the window.
    pub frames: (u64, u64),
    pub cause: Cause,
    /// The verdict in words, with its figures.
    pub verdict: String,
    pub rows: Vec<WindowRow>,
    /// `sum ln p(Z | x̂) - ln p(Z | x)` over the frames with ground truth.
    pub cumulative_nats: f64,
    /// The detections with the largest shares in favour of the estimate, most first.
    pub detections: Vec<DetectionShare>,
    /// The landmarks with the largest shares in favour of the estimate, most first.
    pub landmarks: Vec<LandmarkShare>,
    /// First frame whose mass near the truth was below the threshold (after one above it, or the first).
    pub support_lost_frame: Option<u64>,
    pub motion: Motion,
    pub frames_without_detections: usize,
}

/// Terms with object row `row` or detection column `col` left out.
fn without(t: &AssociationTerms, row: Option<usize>, col: Option<usize>) -> AssociationTerms {
    let (n, m) = (t.n(), t.m());
    let rows: Vec<usize> = (0..n).filter(|&i| Some(i) != row).collect();
    let cols: Vec<usize> = (0..m).filter(|&j| Some(j) != col).collect();
    AssociationTerms {
        objects: rows.iter().map(|&i| t.objects[i]).collect(),
        detection_prob: rows.iter().map(|&i| t.detection_prob[i]).collect(),
        miss: rows.iter().map(|&i| t.miss[i]).collect(),
        clutter: cols.iter().map(|&j| t.clutter[j]).collect(),
        weight: rows.iter().flat_map(|&i| cols.iter().map(move |&j| t.w(i, j))).collect(),
        lambda: t.lambda,
        ..Default::default()
    }
}

/// Leave-one-out shares of one frame at one pose: `ln L - ln L_-j` per
/// detection, `ln L - ln L_-i` per landmark index (into the map), and the
/// most probable source per detection.
struct AtPose {
    detections: Vec<f64>,
    landmarks: Vec<(usize, f64)>,
    sources: Vec<Named>,
    /// `sum_j 1 - P(z_j is clutter)`: the detections expected to come from mapped objects.
    from_objects: f64,
    /// `sum_i p_d(y_i | x)`: the detections the map expects.
    expected: f64,
}

fn at_pose(
    model: &SensorModel,
    landmarks: &[Landmark],
    frame: &PreparedDetections,
    pose: &Pose2,
    scratch: &mut Scratch,
) -> Option<AtPose> {
    let mut t = AssociationTerms::default();
    if !terms_at(model, pose, landmarks, frame, &mut t) {
        return None;
    }
    let full = ll(&t, scratch);
    if !full.is_finite() {
        return None;
    }
    let diff = |l: f64| clamp_nats(full - l);
    let detections = (0..t.m()).map(|j| diff(ll(&without(&t, None, Some(j)), scratch))).collect();
    let landmark_shares = (0..t.n()).map(|i| (t.objects[i], diff(ll(&without(&t, Some(i), None), scratch)))).collect();
    let (sources, from_objects) = match association_marginals(&t, &exact(), scratch) {
        Ok(m) => (
            (0..t.m())
                .map(|j| match m.best_for_detection(j) {
                    (Some(i), p) => Some((landmarks[m.objects[i]].id, p)),
                    (None, _) => None,
                })
                .collect(),
            m.clutter.iter().map(|c| 1.0 - c).sum(),
        ),
        Err(_) => (vec![None; t.m()], 0.0),
    };
    Some(AtPose {
        detections,
        landmarks: landmark_shares,
        sources,
        from_objects,
        expected: t.detection_prob.iter().sum(),
    })
}

/// Explains `window` (in frame order); `None` when it is empty.
pub fn explain(
    model: &SensorModel,
    landmarks: &[Landmark],
    window: &[WindowFrame],
    params: &ExplainParams,
) -> Option<Explanation> {
    let (first, last) = (window.first()?, window.last()?);
    let mut scratch = Scratch::default();
    let mut rows = Vec::with_capacity(window.len());
    let mut cumulative = 0.0;
    let mut shares: Vec<DetectionShare> = Vec::new();
    let mut by_landmark: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
    let mut support_lost_frame = None;
    let mut had_support = false;
    for f in window {
        if let Some(e) = f.evidence {
            cumulative += e.difference();
            if e.support_mass >= params.lost_support_mass {
                had_support = true;
                support_lost_frame = None;
            } else if support_lost_frame.is_none() && (had_support || f.frame == first.frame) {
                support_lost_frame = Some(f.frame);
            }
        }
        rows.push(WindowRow {
            frame: f.frame,
            t_ns: f.t_ns,
            detections: f.detections.len(),
            evidence: f.evidence,
            cumulative_nats: cumulative,
            from_objects: None,
        });
        let Some(truth) = f.truth else { continue };
        let Ok(prepared) = model.prepare(&f.detections) else { continue };
        let (Some(at_t), Some(at_e)) = (
            at_pose(model, landmarks, &prepared, &truth, &mut scratch),
            at_pose(model, landmarks, &prepared, &f.estimate, &mut scratch),
        ) else {
            continue;
        };
        // Only a frame where the map expects (almost) nothing counts as seeing nothing: detections that
        // are clutter at the truth where the map expects objects are a map error, not an empty frame.
        rows.last_mut().expect("pushed above").from_objects = Some(at_t.from_objects.max(at_t.expected));
        for (j, d) in f.detections.iter().enumerate() {
            shares.push(DetectionShare {
                frame: f.frame,
                index: j,
                class: d.class,
                score: d.score,
                bearing_rad: d.bearing_rad,
                at_truth: at_t.sources[j],
                at_estimate: at_e.sources[j],
                share_nats: at_e.detections[j] - at_t.detections[j],
            });
        }
        let mut seen = std::collections::BTreeMap::<usize, f64>::new();
        for &(k, s) in &at_e.landmarks {
            *seen.entry(k).or_default() += s;
        }
        for &(k, s) in &at_t.landmarks {
            *seen.entry(k).or_default() -= s;
        }
        for (k, s) in seen {
            let e = by_landmark.entry(k).or_default();
            e.0 += s;
            e.1 += 1;
        }
    }
    // Most in favour of the estimate first: what pulled the filter away.
    let by_size = |a: f64, b: f64| b.total_cmp(&a);
    shares.sort_by(|a, b| by_size(a.share_nats, b.share_nats));
    shares.truncate(params.named);
    let mut landmark_shares: Vec<LandmarkShare> = by_landmark
        .into_iter()
        .map(|(k, (s, n))| LandmarkShare { id: landmarks[k].id, class: landmarks[k].class, share_nats: s, frames: n })
        .collect();
    landmark_shares.sort_by(|a, b| by_size(a.share_nats, b.share_nats));
    landmark_shares.truncate(params.named);
    let motion = motion(window, params);
    // A frame saw nothing when it had no detection, or when at the truth its detections were clutter
    // and the map expected none.
    let frames_without_detections =
        rows.iter().filter(|r| r.detections == 0 || r.from_objects.is_some_and(|n| n < 0.5)).count();
    let mut e = Explanation {
        frames: (first.frame, last.frame),
        cause: Cause::LostSupport,
        verdict: String::new(),
        rows,
        cumulative_nats: cumulative,
        detections: shares,
        landmarks: landmark_shares,
        support_lost_frame,
        motion,
        frames_without_detections,
    };
    (e.cause, e.verdict) = verdict(&e, window.len(), model, params);
    Some(e)
}

fn motion(window: &[WindowFrame], params: &ExplainParams) -> Motion {
    let mut m = Motion::default();
    let with_truth: Vec<(&WindowFrame, Pose2)> = window.iter().filter_map(|f| f.truth.map(|t| (f, t))).collect();
    let mut largest = 0.0;
    for pair in with_truth.windows(2) {
        let ((a, ta), (b, tb)) = (pair[0], pair[1]);
        let (odo, tru) = (a.odometry.between(&b.odometry), ta.between(&tb));
        let (odo_m, tru_m) = (odo.x.hypot(odo.y), tru.x.hypot(tru.y));
        m.odometry_m += odo_m;
        m.truth_m += tru_m;
        let (dm, dr) = ((odo.x - tru.x).hypot(odo.y - tru.y), wrap_angle(odo.theta - tru.theta).abs());
        let jump = tru_m - odo_m;
        let turned = tru.theta.abs() - odo.theta.abs();
        // A jump in metres, or a turn scaled to the same threshold.
        let size = jump.max(turned / params.carried_rad * params.carried_m);
        if (jump >= params.carried_m || turned >= params.carried_rad) && size > largest {
            largest = size;
            m.largest_jump = Some((b.frame, tru_m, odo_m));
        } else if dm > params.slip_step_m || dr > params.slip_step_rad {
            m.slip_frames.push(b.frame);
            m.slip_m += dm;
            m.slip_rad += dr;
        }
    }
    if let (Some((a, ta)), Some((b, tb))) = (with_truth.first(), with_truth.last()) {
        let (odo, tru) = (a.odometry.between(&b.odometry), ta.between(tb));
        m.discrepancy_m = (odo.x - tru.x).hypot(odo.y - tru.y);
        m.discrepancy_rad = wrap_angle(odo.theta - tru.theta).abs();
    }
    m
}

fn verdict(e: &Explanation, frames: usize, model: &SensorModel, params: &ExplainParams) -> (Cause, String) {
    let class = |c: ClassId| model.classes().get(c.0).map_or("?", String::as_str);
    // A figure that is not there (no evidence at that frame) reads as "-".
    let num = |v: f64, d: usize| if v.is_finite() { format!("{v:.d$}") } else { "-".to_string() };
    let at = |frame: u64| e.rows.iter().find(|r| r.frame == frame).and_then(|r| r.evidence);
    let mass_at = |frame: u64| at(frame).map_or(f64::NAN, |ev| ev.support_mass);
    let nearest_at = |frame: u64| at(frame).map_or(f64::NAN, |ev| ev.nearest_particle_m);
    let mass_before = |frame: u64| {
        e.rows.iter().rev().filter(|r| r.frame < frame).find_map(|r| r.evidence).map_or(f64::NAN, |ev| ev.support_mass)
    };
    let m = &e.motion;
    let favour = if e.cumulative_nats >= 0.0 {
        format!("the detections favoured the estimate by {:.1} nats", e.cumulative_nats)
    } else {
        format!("the detections favoured the ground truth by {:.1} nats", -e.cumulative_nats)
    };
    let (a, b) = e.frames;
    if let Some((frame, truth_m, odo_m)) = m.largest_jump {
        return (
            Cause::LostSupport,
            format!(
                "lost support: at frame {frame} the ground truth moved {truth_m:.2} m while the odometry moved {odo_m:.2} m (the robot was carried, or the ground truth jumped); the posterior mass within {:.1} m and {:.0} deg of the truth went from {} to {}, the nearest particle {} m away; {favour}",
                params.support_radius_m,
                params.support_heading_rad.to_degrees(),
                num(mass_before(frame), 3),
                num(mass_at(frame), 3),
                num(nearest_at(frame), 2),
            ),
        );
    }
    if let (Some(&f0), Some(&f1)) = (m.slip_frames.first(), m.slip_frames.last())
        && (m.slip_m >= params.slip_total_m || m.slip_rad >= params.slip_total_rad)
    {
        return (
            Cause::OdometrySlip,
            format!(
                "odometry slip: over frames {f0}-{f1} the odometry's increments were off the ground truth's by {:.2} m and {:.1} deg in all ({} frames off by more than {:.1} m or {:.0} deg; over the window the odometry moved {:.2} m, the truth {:.2} m); {favour}",
                m.slip_m,
                m.slip_rad.to_degrees(),
                m.slip_frames.len(),
                params.slip_step_m,
                params.slip_step_rad.to_degrees(),
                m.odometry_m,
                m.truth_m,
            ),
        );
    }
    let names = || {
        let mut parts: Vec<String> = e
            .landmarks
            .iter()
            .filter(|l| l.share_nats > 0.0)
            .map(|l| {
                format!("landmark {} ({}, {:.1} nats over {} frames)", l.id, class(l.class), l.share_nats, l.frames)
            })
            .collect();
        let source = |s: Named| s.map_or("clutter".to_string(), |(id, p)| format!("landmark {id} ({p:.2})"));
        parts.extend(e.detections.iter().filter(|d| d.share_nats > 0.0).map(|d| {
            format!(
                "detection {} of frame {} ({} {:.2} at {:.1} deg: {} at the estimate, {} at the truth; {:.1} nats)",
                d.index,
                d.frame,
                class(d.class),
                d.score,
                d.bearing_rad.to_degrees(),
                source(d.at_estimate),
                source(d.at_truth),
                d.share_nats
            )
        }));
        if parts.is_empty() { "no single detection or landmark".to_string() } else { parts.join(", ") }
    };
    if e.cumulative_nats > params.wrong_pose_nats {
        return (
            Cause::WrongPoseEvidence,
            format!(
                "evidence for the wrong pose: over frames {a}-{b} the detections favoured the estimate over the ground truth by {:.1} nats, most of it from {} (a map error or a detector error)",
                e.cumulative_nats,
                names()
            ),
        );
    }
    if frames > 0 && e.frames_without_detections as f64 >= params.empty_fraction * frames as f64 {
        return (
            Cause::NoDetections,
            format!(
                "no detections: {} of the {frames} frames {a}-{b} saw no mapped object (no detection, or only clutter at the ground truth), and the filter ran on odometry alone (which ended {:.2} m and {:.1} deg off the ground truth's motion over the window)",
                e.frames_without_detections,
                m.discrepancy_m,
                m.discrepancy_rad.to_degrees()
            ),
        );
    }
    match e.support_lost_frame {
        Some(frame) => (
            Cause::LostSupport,
            format!(
                "lost support: from frame {frame} the posterior mass within {:.1} m and {:.0} deg of the ground truth was below {} (the nearest particle {} m away) though {favour}: the particles drifted off the truth (too few of them, or too little motion noise)",
                params.support_radius_m,
                params.support_heading_rad.to_degrees(),
                params.lost_support_mass,
                num(nearest_at(frame), 2),
            ),
        ),
        None => (
            Cause::WrongPoseEvidence,
            format!(
                "evidence for the wrong pose, weakly: the truth kept support (mass {} at frame {b}) but the estimate took another mode; {favour}, most of it from {}",
                num(mass_at(b), 3),
                names()
            ),
        ),
    }
}

#[cfg(test)]
mod tests;
