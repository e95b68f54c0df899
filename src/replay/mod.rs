//! The replay loop: a recording's stamped inputs in, one [`FrameRecord`] per
//! camera frame out (no I/O, no Rerun here; `cli::replay` wires the file in
//! and `viz` / `report` take the records out).
//!
//! It runs the paper's Algorithm 1 over a recording: wheel encoders and gyro
//! (or pre-integrated odometry) are accumulated between camera frames into the
//! control input `u` (`motion::FrameOdometry`); at each detection frame the
//! filter predicts with `u` and updates with the set likelihood of eq. (8);
//! the association marginals of eq. (8) are evaluated once more at the
//! estimate, for display. Ground-truth (lidar AMCL) poses are interpolated to
//! the frame time (position linearly, heading on the circle) from the samples
//! either side within a tolerance; a frame with no sample close enough has no
//! error rather than a stale one. Since the sample after a frame arrives
//! after it, a frame is held back until its ground truth is settled; frames
//! come out in order.
//!
//! Beyond the paper: the convergence / divergence detector of [`divergence`];
//! ground truth and motion from a transform tree ([`tf`]: `map -> base`
//! and `odom -> base`); and a camera frame clock: when the detector
//! publishes nothing on frames where it saw nothing, the camera's own
//! stamps (CameraInfo or Image) number the frames, and a camera stamp with
//! no detection message at it is a frame that saw nothing.

pub mod divergence;
pub mod explain;
mod explained;
pub mod input;
pub mod tf;
pub mod track;

use std::collections::{BTreeMap, VecDeque};

use crate::filter::Association;
use crate::filter::{FilterError, FilterParams, Initialisation, Localization, ParticleFilter, StepReport};
use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::{AssociationMarginals, Scratch, mld_assignment, set_association_marginals};
use crate::map::SemanticMap;
use crate::model::{Detection, ModelError, SensorModel};
use crate::motion::{DiffDriveParams, FrameOdometry, RelativeMotion};
use crate::replay::input::Role;
use crate::replay::input::{Input, NamedDetection};

pub use divergence::{DivergenceDetector, DivergenceParams, Transition};
pub use explain::{Cause, ExplainParams, Explanation, FrameEvidence};
pub use track::{GroundTruthTrack, Resolved};

/// Where the particles start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// Uniform over the map's robot bounds (Table I, "G").
    Global,
    /// Around a pose with the paper's spread (1 m, 30 deg; Table I, "L"):
    /// the pose given, or the ground-truth pose at the first frame.
    Local(Option<Pose2>),
}

/// Parameters of a replay.
#[derive(Clone, Debug)]
pub struct ReplayParams {
    pub filter: FilterParams,
    pub start: Start,
    /// Largest distance in time (ns) from a frame to a ground-truth sample
    /// used for it. Default 0.5 s (AMCL publishes at a few Hz).
    pub ground_truth_tolerance_ns: i64,
    /// Particles kept in each [`FrameRecord`] (the most probable). Default 5000.
    pub recorded_particles: usize,
    pub divergence: DivergenceParams,
    /// Use `nav_msgs/Odometry` poses as the motion source (when the recording
    /// has no wheel encoders).
    pub odometry_from_messages: bool,
    /// Frame names of the transform tree (`map`, `odom`, `base_link`).
    pub frames: Frames,
    /// Take the ground truth from the transform tree (`frames.map -> frames.base`).
    pub ground_truth_from_tf: bool,
    /// Take the motion from the transform tree (`frames.odom -> frames.base`).
    pub odometry_from_tf: bool,
    /// What numbers the frames.
    pub clock: FrameClock,
    /// How divergences are explained ([`explain`]).
    pub explain: ExplainParams,
    /// Frame ranges (first, last; inclusive) explained on demand, divergence or not.
    pub explain_ranges: Vec<(u64, u64)>,
}

/// Frame names of the transform tree (REP 105).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frames {
    pub map: String,
    pub odom: String,
    pub base: String,
}

impl Default for Frames {
    fn default() -> Self {
        Self { map: "map".into(), odom: "odom".into(), base: "base_link".into() }
    }
}

/// Where frames come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameClock {
    /// Each detection message is a frame.
    Detections,
    /// Each stamp of the camera (its `CameraInfo`, or its images: the
    /// role named) is a frame; a detection message at that stamp (within
    /// 1 ms) holds its detections, none means it saw nothing.
    Camera(Role),
}

/// A detection message belongs to a camera stamp within this (ns).
pub const CLOCK_MATCH_NS: i64 = 1_000_000;

impl Default for ReplayParams {
    fn default() -> Self {
        Self {
            filter: FilterParams::default(),
            start: Start::Global,
            ground_truth_tolerance_ns: 500_000_000,
            recorded_particles: 5000,
            divergence: DivergenceParams::default(),
            odometry_from_messages: false,
            frames: Frames::default(),
            ground_truth_from_tf: false,
            odometry_from_tf: false,
            clock: FrameClock::Detections,
            explain: ExplainParams::default(),
            explain_ranges: Vec::new(),
        }
    }
}

/// Something worth a line in the log, at the frame it concerns.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    pub frame: u64,
    pub t_ns: i64,
    pub kind: EventKind,
}

/// What happened.
#[derive(Clone, Debug, PartialEq)]
pub enum EventKind {
    /// The detector's convergence (see [`divergence`]); the frame is the first of the good run.
    Converged,
    /// The detector's divergence; the frame is the first of the bad run.
    Diverged { position_error_m: f64 },
    /// Every particle had zero likelihood: the update was skipped and the prior weights kept.
    WeightsCollapsed,
    /// Systematic resampling (ESS below the threshold).
    Resampled { ess: f64 },
    /// Particles redrawn for the "could be anywhere" part of the prior (resets).
    Injected { particles: usize, from_proposal: bool, prior_mass: f64 },
    /// The filter's own assessment changed (no ground truth involved).
    Status { status: Localization },
    /// Detections of a class the model does not know were left out.
    UnknownClass { class: String },
    /// Why the frames of `explanation.frames` went wrong: after each
    /// divergence (`divergence`: its first frame), or a range asked for.
    Explained { divergence: Option<u64>, explanation: Box<Explanation> },
}

/// Everything one camera frame did, owned (the filter has moved on when it is read).
#[derive(Clone, Debug)]
pub struct FrameRecord {
    /// Camera frame index, 1 for the first.
    pub frame: u64,
    /// Frame time: the detections' stamp (ns, the recording's clock).
    pub t_ns: i64,
    /// The detections used (classes known to the model).
    pub detections: Vec<Detection>,
    /// Their 2D boxes in the image, `[centre u, centre v, width, height]` (pixels), where the detector gave one.
    pub boxes: Vec<Option<[f64; 4]>>,
    pub report: StepReport,
    /// The most probable particles (at most `recorded_particles`) with their
    /// normalised weights, in particle order, after the update and before resampling.
    pub particles: Vec<(Pose2, f64)>,
    /// Particles in the filter.
    pub particle_count: usize,
    /// The associations at the estimate (`report.estimate.pose`): the
    /// marginals of eq. (8) (RFS), or MLD's choice as 0/1 (MLD); none when the
    /// estimate explains nothing (every pose had zero likelihood).
    pub marginals: AssociationMarginals,
    /// Dead-reckoned pose from the same start as the ground truth.
    pub odometry: Pose2,
    /// Ground truth interpolated to `t_ns`, when a sample is within the tolerance.
    pub ground_truth: Option<Pose2>,
    /// `(position m, heading deg)` of the estimate against `ground_truth`.
    pub error: Option<(f64, f64)>,
    /// Eq. (8) at the ground truth and at the estimate, and the particles' support of the truth.
    pub evidence: Option<FrameEvidence>,
    /// The filter step's wall time: predict + update + resample (ms).
    pub update_ms: f64,
}

/// Errors of a replay, naming the time and the input.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("detections at t = {t_ns} ns: {cause}")]
    Detections { t_ns: i64, cause: ModelError },
    #[error("{what} at t = {t_ns} ns is not finite ({value})")]
    Motion { t_ns: i64, what: &'static str, value: f64 },
    #[error("filter at frame {frame} (t = {t_ns} ns): {cause}")]
    Filter { frame: u64, t_ns: i64, cause: FilterError },
    #[error(
        "--init local needs a start pose: no ground-truth pose within {tolerance_s} s before any of the {frames} detection frames; give --initial-pose"
    )]
    NoStartPose { frames: u64, tolerance_s: f64 },
}

/// Counts kept by the replay for the summary.
#[derive(Clone, Debug, Default)]
pub struct ReplayCounts {
    /// Inputs consumed, by role.
    pub inputs: BTreeMap<Role, u64>,
    /// Detections left out because their class is not in the model, by class.
    pub unknown_class_detections: BTreeMap<String, u64>,
    /// Frames with no ground-truth sample within the tolerance.
    pub frames_without_ground_truth: u64,
    /// Odometry messages not used (the wheel encoders are the motion source).
    pub odometry_messages_unused: u64,
    /// Detection frames before a local start found its ground-truth pose (not replayed).
    pub frames_before_start: u64,
    /// Frames of the camera clock with no detection message (they saw nothing).
    pub empty_camera_frames: u64,
    /// Ground-truth / odometry samples taken from the transform tree.
    pub tf_ground_truth_samples: u64,
    pub tf_odometry_samples: u64,
}

/// A frame stepped by the filter whose ground truth is not settled yet.
struct Pending {
    record: FrameRecord,
    /// Integrator pose at the frame (odometry frame).
    odometry_raw: Pose2,
    /// Every particle and its normalised weight after the update (for the support of the ground truth).
    cloud: (Vec<Pose2>, Vec<f64>),
}

/// The replay state machine: feed [`Input`]s in stamp order with
/// [`Replay::push`], collect finished frames, then [`Replay::finish`].
pub struct Replay {
    params: ReplayParams,
    model: SensorModel,
    map: Option<SemanticMap>,
    filter: Option<ParticleFilter>,
    odometry: FrameOdometry,
    ground_truth: GroundTruthTrack,
    pending: VecDeque<Pending>,
    /// World pose of the odometry start and the integrator pose there.
    odometry_origin: Option<(Pose2, Pose2)>,
    detector: DivergenceDetector,
    scratch: Scratch,
    frames: u64,
    counts: ReplayCounts,
    events: Vec<Event>,
    tf: tf::TfTree,
    /// A camera stamp not yet matched by a detection message.
    pending_tick: Option<i64>,
    /// The time of the last frame (a camera stamp at it is that frame's).
    last_frame_t: Option<i64>,
    /// The last released frames (for a divergence's explanation).
    window: VecDeque<explain::WindowFrame>,
    /// Released frames of the ranges asked for (`params.explain_ranges`), and the ranges explained.
    asked: Vec<explain::WindowFrame>,
    explained: std::collections::BTreeSet<(u64, u64)>,
}

impl Replay {
    pub fn new(params: ReplayParams, model: SensorModel, map: SemanticMap, robot: DiffDriveParams) -> Self {
        Self {
            ground_truth: GroundTruthTrack::new(params.ground_truth_tolerance_ns),
            detector: DivergenceDetector::new(params.divergence),
            model,
            map: Some(map),
            filter: None,
            odometry: FrameOdometry::new(robot),
            pending: VecDeque::new(),
            odometry_origin: None,
            scratch: Scratch::default(),
            frames: 0,
            counts: ReplayCounts::default(),
            events: Vec::new(),
            tf: tf::TfTree::new(params.ground_truth_tolerance_ns),
            pending_tick: None,
            last_frame_t: None,
            window: VecDeque::new(),
            asked: Vec::new(),
            explained: Default::default(),
            params,
        }
    }

    pub fn model(&self) -> &SensorModel {
        &self.model
    }

    /// The map (owned by the filter once the first frame created it).
    pub fn map(&self) -> &SemanticMap {
        match (&self.filter, &self.map) {
            (Some(f), _) => f.map(),
            (None, Some(m)) => m,
            (None, None) => unreachable!("the map is either held or moved into the filter"),
        }
    }

    /// Loads static transforms (`/tf_static`, read by the probe of the
    /// recording's start) into the transform tree before the first input.
    pub fn preload_static(&mut self, transforms: &[Input]) {
        self.tf.insert_static(transforms);
    }

    /// Frames started so far (the one being stepped included).
    pub fn frames_started(&self) -> u64 {
        self.frames
    }

    pub fn counts(&self) -> &ReplayCounts {
        &self.counts
    }

    pub fn detector(&self) -> &DivergenceDetector {
        &self.detector
    }

    /// Events since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// Consumes one input; appends the frames it finished to `out`.
    pub fn push(&mut self, input: Input, out: &mut Vec<FrameRecord>) -> Result<(), ReplayError> {
        let role = input.role();
        *self.counts.inputs.entry(role).or_default() += 1;
        let t = input.t_ns();
        // A camera stamp no detection message came for: a frame that saw nothing.
        if let Some(tick) = self.pending_tick {
            let matches_tick =
                matches!(input, Input::Detections { t_ns, .. } if t_ns.abs_diff(tick) <= CLOCK_MATCH_NS as u64);
            if !matches_tick && t > tick.saturating_add(CLOCK_MATCH_NS) {
                self.pending_tick = None;
                self.counts.empty_camera_frames += 1;
                self.frame(tick, &[])?;
            }
        }
        let motion_error =
            |e: crate::motion::InvalidSample| ReplayError::Motion { t_ns: e.t_ns, what: e.what, value: e.value };
        match input {
            Input::Imu { t_ns, yaw_rate_rad_s } => {
                self.odometry.integrator.push_imu(t_ns, yaw_rate_rad_s).map_err(motion_error)?
            }
            Input::Encoders { t_ns, left_rad, right_rad } => {
                self.odometry.integrator.push_encoders(t_ns, left_rad, right_rad).map_err(motion_error)?
            }
            Input::Odometry { t_ns, pose } => {
                if !self.params.odometry_from_messages {
                    self.counts.odometry_messages_unused += 1;
                } else if !pose.is_finite() {
                    return Err(ReplayError::Motion { t_ns, what: "odometry pose", value: f64::NAN });
                } else {
                    self.odometry.integrator.set_pose(pose);
                }
            }
            Input::GroundTruth { t_ns, pose } => {
                // With the ground truth from the transform tree, a pose topic is not mixed in.
                if pose.is_finite() && !self.params.ground_truth_from_tf {
                    self.ground_truth.push(t_ns, pose);
                }
            }
            Input::Detections { t_ns, detections } => {
                if self.pending_tick.is_some_and(|tick| t_ns.abs_diff(tick) <= CLOCK_MATCH_NS as u64) {
                    self.pending_tick = None;
                }
                self.frame(t_ns, &detections)?
            }
            Input::CameraInfo { t_ns, .. } | Input::CameraImage { t_ns, .. } => {
                if self.params.clock == FrameClock::Camera(role) {
                    self.tick(t_ns);
                }
            }
            Input::Transform { t_ns, parent, child, transform, is_static } => {
                self.tf.insert(&parent, &child, t_ns, transform, is_static);
                self.follow_tf(t_ns, &child);
            }
        }
        self.release(Some(t), out);
        Ok(())
    }

    /// A camera stamp: a frame, once it is clear whether a detection message
    /// comes for it (one that came first, at the same stamp, took it).
    fn tick(&mut self, t_ns: i64) {
        if self.last_frame_t.is_some_and(|t| t.abs_diff(t_ns) <= CLOCK_MATCH_NS as u64) {
            return;
        }
        self.pending_tick = Some(t_ns);
    }

    /// Ground truth and motion from the transform tree, after `child`'s
    /// transform at `t_ns` arrived: looked up when it is on the chain.
    fn follow_tf(&mut self, t_ns: i64, child: &str) {
        let f = &self.params.frames;
        if !self.tf.is_ancestor_or_self(child, &f.base) {
            return;
        }
        if self.params.ground_truth_from_tf
            && let Some(pose) = self.tf.planar_pose(&f.map, &f.base, t_ns)
        {
            self.ground_truth.push(t_ns, pose);
            self.counts.tf_ground_truth_samples += 1;
        }
        if self.params.odometry_from_tf
            && !self.tf.is_ancestor_or_self(child, &f.odom)
            && let Some(pose) = self.tf.planar_pose(&f.odom, &f.base, t_ns)
        {
            self.odometry.integrator.set_pose(pose);
            self.counts.tf_odometry_samples += 1;
        }
    }

    /// Settles the frames still waiting for ground truth and returns the
    /// counts; an error when a local start never found its pose.
    pub fn finish(
        mut self,
        out: &mut Vec<FrameRecord>,
    ) -> Result<(ReplayCounts, DivergenceDetector, Vec<Event>), ReplayError> {
        if let Some(tick) = self.pending_tick.take() {
            self.counts.empty_camera_frames += 1;
            self.frame(tick, &[])?;
        }
        if self.filter.is_none() && self.counts.frames_before_start > 0 {
            return Err(ReplayError::NoStartPose {
                frames: self.counts.frames_before_start,
                tolerance_s: self.params.ground_truth_tolerance_ns as f64 * 1e-9,
            });
        }
        self.release(None, out);
        // A range that ran past the last frame is explained as far as it went.
        self.explain_asked(None);
        Ok((self.counts, self.detector, self.events))
    }

    fn frame(&mut self, t_ns: i64, detections: &[NamedDetection]) -> Result<(), ReplayError> {
        self.last_frame_t = Some(t_ns);
        let frame = self.frames + 1;
        let (known, boxes, first_seen) =
            known_detections(&self.model, detections, &mut self.counts.unknown_class_detections);
        for class in first_seen {
            self.events.push(Event { frame, t_ns, kind: EventKind::UnknownClass { class } });
        }
        let prepared = self.model.prepare(&known).map_err(|cause| ReplayError::Detections { t_ns, cause })?;
        let filter_error = |cause| ReplayError::Filter { frame, t_ns, cause };
        let motion = match self.filter {
            Some(_) => self.odometry.take_frame(),
            None => {
                match self.create_filter(t_ns) {
                    Ok(()) => {}
                    // A local start from the ground truth waits for its first pose.
                    Err(StartError::NoPose) => {
                        self.counts.frames_before_start += 1;
                        return Ok(());
                    }
                    Err(StartError::Filter(cause)) => return Err(filter_error(cause)),
                }
                // The motion before the start is not the filter's business.
                self.odometry.take_frame();
                RelativeMotion::default()
            }
        };
        let filter = self.filter.as_mut().expect("created above");
        let cap = self.params.recorded_particles;
        let mut particles = Vec::new();
        let mut cloud = (Vec::new(), Vec::new());
        let report = filter
            .step_observed(&motion, &prepared, |poses, lw| {
                let weights: Vec<f64> = lw.iter().map(|l| l.exp()).collect();
                particles = most_probable(poses, lw, &weights, cap);
                cloud = (poses.to_vec(), weights);
            })
            .map_err(filter_error)?;
        let marginals = associations(filter, &report.estimate.pose, &prepared, &mut self.scratch);
        let event = |kind| Event { frame, t_ns, kind };
        if report.degenerate {
            self.events.push(event(EventKind::WeightsCollapsed));
        }
        if report.resampled {
            self.events.push(event(EventKind::Resampled { ess: report.estimate.ess }));
        }
        if report.injected > 0 && (report.status != Localization::Converged || report.reset_mass > 0.01) {
            self.events.push(event(EventKind::Injected {
                particles: report.injected,
                from_proposal: report.from_proposal,
                prior_mass: report.reset_mass,
            }));
        }
        if report.status_changed_from.is_some() {
            self.events.push(event(EventKind::Status { status: report.status }));
        }
        self.frames = frame;
        let update_ms = report.predict_ms + report.update_ms + report.resample_ms;
        self.pending.push_back(Pending {
            record: FrameRecord {
                frame,
                t_ns,
                detections: known,
                boxes,
                particle_count: filter.poses().len(),
                report,
                particles,
                marginals,
                odometry: Pose2::default(),
                ground_truth: None,
                error: None,
                evidence: None,
                update_ms,
            },
            odometry_raw: self.odometry.integrator.pose(),
            cloud,
        });
        Ok(())
    }

    fn create_filter(&mut self, t_ns: i64) -> Result<(), StartError> {
        // (See `frame`: a local start without a pose waits for the ground truth.)
        let init = match self.params.start {
            Start::Global => Initialisation::Global,
            Start::Local(Some(pose)) => Initialisation::local(pose),
            Start::Local(None) => {
                Initialisation::local(self.ground_truth.latest_before(t_ns).ok_or(StartError::NoPose)?)
            }
        };
        let map = self.map.take().expect("the filter is created once");
        match ParticleFilter::new(self.params.filter, self.model.clone(), map.clone(), init) {
            Ok(f) => {
                self.filter = Some(f);
                Ok(())
            }
            Err(e) => {
                self.map = Some(map);
                Err(StartError::Filter(e))
            }
        }
    }

    /// Emits the pending frames whose ground truth is settled at input time
    /// `now` (all of them when `None`), in order.
    fn release(&mut self, now: Option<i64>, out: &mut Vec<FrameRecord>) {
        while let Some(p) = self.pending.front() {
            let resolved = match now {
                Some(now) => self.ground_truth.resolve(p.record.t_ns, now),
                None => Some(self.ground_truth.resolve_final(p.record.t_ns)),
            };
            let Some(resolved) = resolved else { break };
            let Pending { mut record, odometry_raw, cloud } = self.pending.pop_front().expect("front exists");
            record.ground_truth = match resolved {
                Resolved::Pose(pose) => Some(pose),
                Resolved::Missing => {
                    self.counts.frames_without_ground_truth += 1;
                    None
                }
            };
            let (origin_world, origin_raw) = *self.odometry_origin.get_or_insert_with(|| {
                let start = match (record.ground_truth, self.params.start) {
                    (Some(gt), _) => gt,
                    (None, Start::Local(Some(pose))) => pose,
                    (None, _) => record.report.estimate.pose,
                };
                (start, odometry_raw)
            });
            record.odometry = origin_world.compose(&origin_raw.between(&odometry_raw));
            record.error = record.ground_truth.map(|gt| pose_error(&record.report.estimate.pose, &gt));
            record.evidence = self.evidence(&record, &cloud);
            self.remember(&record);
            if let Some(transition) = self.detector.observe(record.frame, record.t_ns, record.error.map(|e| e.0)) {
                match transition {
                    Transition::Converged { frame, t_ns } => {
                        self.events.push(Event { frame, t_ns, kind: EventKind::Converged })
                    }
                    Transition::Diverged { frame, t_ns, position_error_m } => {
                        self.events.push(Event { frame, t_ns, kind: EventKind::Diverged { position_error_m } });
                        let window: Vec<_> = self.window.iter().cloned().collect();
                        self.push_explanation(Some(frame), &window);
                    }
                }
            }
            self.explain_asked(Some(record.frame));
            out.push(record);
        }
        if let Some(horizon) = self.pending.front().map(|p| p.record.t_ns).or(now) {
            self.ground_truth.forget_before(horizon);
            self.tf.forget_before(horizon);
        }
    }
}

enum StartError {
    Filter(FilterError),
    NoPose,
}

/// The detections of classes the model knows, as the model's `Detection`s,
/// with their 2D boxes; the others are counted per class name in `unknown`,
/// and the names seen for the first time returned.
pub fn known_detections(
    model: &SensorModel,
    detections: &[NamedDetection],
    unknown: &mut BTreeMap<String, u64>,
) -> (Vec<Detection>, Vec<Option<[f64; 4]>>, Vec<String>) {
    let mut known = Vec::with_capacity(detections.len());
    let mut boxes = Vec::with_capacity(detections.len());
    let mut first_seen = Vec::new();
    for d in detections {
        match model.class_id(&d.class) {
            Ok(class) => {
                known.push(Detection { class, score: d.score, bearing_rad: d.bearing_rad });
                boxes.push(d.bbox);
            }
            Err(_) => {
                let n = unknown.entry(d.class.clone()).or_default();
                if *n == 0 {
                    first_seen.push(d.class.clone());
                }
                *n += 1;
            }
        }
    }
    (known, boxes, first_seen)
}

/// The associations drawn for a frame, at `pose` (see [`FrameRecord::marginals`]).
fn associations(
    filter: &ParticleFilter,
    pose: &Pose2,
    frame: &crate::model::PreparedDetections,
    scratch: &mut Scratch,
) -> AssociationMarginals {
    let (model, landmarks) = (filter.model(), filter.map().landmarks());
    // Zero everywhere, with the detectable objects kept (for `metrics/detectable_objects`).
    let none = |scratch: &Scratch| AssociationMarginals::empty(scratch.terms.objects.clone(), frame.len());
    match filter.params().association {
        Association::Rfs => {
            set_association_marginals(model, pose, landmarks, frame, &filter.params().likelihood, scratch)
                .unwrap_or_else(|_| none(scratch))
        }
        Association::Mld => match model.association_terms(pose, landmarks, frame, &mut scratch.terms) {
            Ok(()) => mld_assignment(&scratch.terms),
            Err(_) => none(scratch),
        },
    }
}

/// `(position m, |heading| deg)` of `estimate` against `truth`.
pub fn pose_error(estimate: &Pose2, truth: &Pose2) -> (f64, f64) {
    ((estimate.x - truth.x).hypot(estimate.y - truth.y), wrap_angle(estimate.theta - truth.theta).abs().to_degrees())
}

/// The `cap` particles of largest weight with their normalised weights
/// (`weights`, the exps of `log_weights`), in particle order.
pub fn most_probable(poses: &[Pose2], log_weights: &[f64], weights: &[f64], cap: usize) -> Vec<(Pose2, f64)> {
    let mut index: Vec<usize> = (0..poses.len()).collect();
    if cap < poses.len() {
        // Ties broken by index, so the choice does not depend on the selection algorithm.
        index.select_nth_unstable_by(cap, |&a, &b| log_weights[b].total_cmp(&log_weights[a]).then(a.cmp(&b)));
        index.truncate(cap);
        index.sort_unstable();
    }
    index.into_iter().map(|k| (poses[k], weights[k])).collect()
}

#[cfg(test)]
mod tests;
