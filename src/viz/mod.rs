//! What a replay looks like in Rerun: the entity paths (the documented
//! contract users build blueprints against, listed in docs/replay.md, "What is in the `.rrd`"), colours,
//! and one `log_*` helper per thing drawn, each taking a `&RecordingStream`.
//!
//! Everything lives in the map frame (`world`, metres, angles in radians);
//! static data (the map, the effective configuration) is logged once, per-frame
//! data on the timelines [`TIMELINE_LOG_TIME`] (the recording's clock, as
//! timestamps) and [`TIMELINE_FRAME`] (camera frame index). Rerun's own
//! wall-clock `log_time` is switched off, so the `log_time` timeline is the
//! recording's and the same replay gives the same data.

mod blueprint;
pub mod camera;
pub mod mapping;

use rerun::{
    Arrows2D, Color, LineStrips2D, Points2D, RecordingStream, RecordingStreamResult, Scalars, TextDocument, TextLog,
};

use crate::geometry::Pose2;
use crate::map::SemanticMap;
use crate::model::SensorModel;
use crate::replay::{Event, EventKind, FrameRecord};

/// Entity paths: the contract.
pub mod paths {
    pub const LANDMARKS: &str = "world/map/landmarks";
    /// The map's declared bounds and free-space polygons (only when it declares them).
    pub const MAPPED_AREA: &str = "world/map/area";
    /// The landmarks judged so far by the map's health (`crate::health`): a
    /// disc under each, seen as a ring around the landmark, green healthy,
    /// red missing, amber moved (labelled with the offset), logged at the
    /// frames where a verdict changes.
    pub const MAP_HEALTH: &str = "world/map/health";
    /// Where the moved landmarks' objects are thought to be: an arrow from each.
    pub const MAP_HEALTH_OFFSETS: &str = "world/map/health/offsets";
    pub const PARTICLES: &str = "world/particles";
    pub const PARTICLE_HEADINGS: &str = "world/particles/heading";
    pub const ESTIMATE: &str = "world/estimate";
    pub const ESTIMATE_COVARIANCE: &str = "world/estimate/covariance";
    pub const ESTIMATE_TRAJECTORY: &str = "world/estimate/trajectory";
    pub const GROUND_TRUTH: &str = "world/ground_truth";
    pub const GROUND_TRUTH_TRAJECTORY: &str = "world/ground_truth/trajectory";
    pub const ODOMETRY_TRAJECTORY: &str = "world/odometry/trajectory";
    pub const DETECTIONS: &str = "world/detections";
    pub const ASSOCIATIONS: &str = "world/associations";
    pub const ASSOCIATIONS_CLUTTER: &str = "world/associations/clutter";
    pub const ASSOCIATIONS_MISSED: &str = "world/associations/missed";
    pub const POSITION_ERROR: &str = "metrics/position_error_m";
    pub const ORIENTATION_ERROR: &str = "metrics/orientation_error_deg";
    pub const ESS: &str = "metrics/ess";
    pub const UPDATE_MS: &str = "metrics/update_ms";
    pub const DETECTIONS_COUNT: &str = "metrics/detections";
    pub const DETECTABLE_OBJECTS: &str = "metrics/detectable_objects";
    pub const LOG_LIKELIHOOD: &str = "metrics/log_likelihood";
    /// The filter's own assessment: 0 uncertain, 1 converged, 2 lost (`filter::Localization::code`).
    pub const STATUS: &str = "metrics/status";
    pub const PARTICLE_COUNT: &str = "metrics/particle_count";
    /// Prior mass of this frame's resets ("the robot could be anywhere").
    pub const RESET_MASS: &str = "metrics/reset_mass";
    /// The predictive check (`filter::check`): the frame's fit, the fit the
    /// belief predicts (both nats relative to all clutter), and the
    /// accumulated shortfall that reports the filter lost.
    pub const CHECK_FIT: &str = "metrics/check/fit_nats";
    pub const CHECK_EXPECTED_FIT: &str = "metrics/check/expected_fit_nats";
    pub const LOST_EVIDENCE: &str = "metrics/check/lost_evidence";
    /// The rival hypothesis (`filter::rival`): its log-odds to the belief.
    pub const RIVAL_LOG_ODDS: &str = "metrics/rival/log_odds";
    pub const LOG: &str = "log";
    pub const CONFIG: &str = "config";
    /// Eq. (8) at the ground truth and at the estimate, and the posterior mass near the truth (frames with ground truth).
    pub const EVIDENCE_TRUTH: &str = "metrics/evidence/log_likelihood_truth";
    pub const EVIDENCE_ESTIMATE: &str = "metrics/evidence/log_likelihood_estimate";
    pub const SUPPORT_MASS: &str = "metrics/evidence/support_mass";
    /// One TextDocument per divergence, `divergences/frame_<first frame>`, and per range asked for,
    /// `explanations/frames_<first>_<last>` (logged at the window's last frame).
    pub const DIVERGENCES: &str = "divergences";
    pub const EXPLANATIONS: &str = "explanations";

    /// Every contract path with the Rerun archetype logged there.
    pub const CONTRACT: [(&str, &str); 38] = [
        (LANDMARKS, "Points2D"),
        (MAPPED_AREA, "LineStrips2D"),
        (MAP_HEALTH, "Points2D"),
        (MAP_HEALTH_OFFSETS, "Arrows2D"),
        (PARTICLES, "Points2D"),
        (PARTICLE_HEADINGS, "Arrows2D"),
        (ESTIMATE, "Arrows2D"),
        (ESTIMATE_COVARIANCE, "LineStrips2D"),
        (ESTIMATE_TRAJECTORY, "LineStrips2D"),
        (GROUND_TRUTH, "Arrows2D"),
        (GROUND_TRUTH_TRAJECTORY, "LineStrips2D"),
        (ODOMETRY_TRAJECTORY, "LineStrips2D"),
        (DETECTIONS, "Arrows2D"),
        (ASSOCIATIONS, "LineStrips2D"),
        (ASSOCIATIONS_CLUTTER, "Points2D"),
        (ASSOCIATIONS_MISSED, "Points2D"),
        (POSITION_ERROR, "Scalars"),
        (ORIENTATION_ERROR, "Scalars"),
        (ESS, "Scalars"),
        (UPDATE_MS, "Scalars"),
        (DETECTIONS_COUNT, "Scalars"),
        (DETECTABLE_OBJECTS, "Scalars"),
        (LOG_LIKELIHOOD, "Scalars"),
        (STATUS, "Scalars"),
        (PARTICLE_COUNT, "Scalars"),
        (RESET_MASS, "Scalars"),
        (CHECK_FIT, "Scalars"),
        (CHECK_EXPECTED_FIT, "Scalars"),
        (LOST_EVIDENCE, "Scalars"),
        (EVIDENCE_TRUTH, "Scalars"),
        (EVIDENCE_ESTIMATE, "Scalars"),
        (SUPPORT_MASS, "Scalars"),
        (super::camera::paths::IMAGE, "EncodedImage"),
        (super::camera::paths::IMAGE, "Pinhole"),
        (super::camera::paths::BOXES, "Boxes2D"),
        (super::camera::paths::LANDMARKS_ESTIMATE, "Points2D"),
        (super::camera::paths::LANDMARKS_GROUND_TRUTH, "Points2D"),
        (LOG, "TextLog"),
    ];
}

pub use blueprint::blueprint;

/// The recording's clock: message stamps as timestamps (ns since the Unix
/// epoch, the ROS convention; a simulation's clock starts at the epoch).
pub const TIMELINE_LOG_TIME: &str = "log_time";
/// Camera frame index (1 for the first frame).
pub const TIMELINE_FRAME: &str = "frame";

/// Display settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VizParams {
    /// Association lines are drawn for marginals above this. Default 0.05.
    pub association_threshold: f64,
    /// Objects are marked missed when `P(missed)` is above this. Default 0.5.
    pub missed_threshold: f64,
    /// Length of a detection ray (m); default: the sensor's maximum range.
    pub ray_length_m: Option<f64>,
    /// Points kept per trajectory before it is thinned (every other point
    /// dropped), so what is logged per frame stays bounded. Default 2048.
    pub trajectory_points: usize,
}

impl Default for VizParams {
    fn default() -> Self {
        Self { association_threshold: 0.05, missed_threshold: 0.5, ray_length_m: None, trajectory_points: 2048 }
    }
}

/// A path that thins itself: when full, every other point is dropped and
/// only every `stride`-th new point is kept (the newest point is always drawn).
#[derive(Clone, Debug)]
pub struct Trail {
    points: Vec<[f32; 2]>,
    capacity: usize,
    stride: u64,
    seen: u64,
    last: Option<[f32; 2]>,
}

impl Trail {
    pub fn new(capacity: usize) -> Self {
        Self { points: Vec::new(), capacity: capacity.max(2), stride: 1, seen: 0, last: None }
    }

    pub fn push(&mut self, p: [f32; 2]) {
        if self.seen.is_multiple_of(self.stride) {
            if self.points.len() == self.capacity {
                self.points = self.points.iter().step_by(2).copied().collect();
                self.stride *= 2;
            }
            if self.seen.is_multiple_of(self.stride) {
                self.points.push(p);
            }
        }
        self.seen += 1;
        self.last = Some(p);
    }

    /// The points to draw: the kept ones and the newest.
    pub fn strip(&self) -> Vec<[f32; 2]> {
        let mut s = self.points.clone();
        if let Some(p) = self.last.filter(|p| s.last() != Some(p)) {
            s.push(p);
        }
        s
    }
}

/// Per-replay drawing state: the three trails.
pub struct Scene {
    params: VizParams,
    estimate: Trail,
    ground_truth: Trail,
    odometry: Trail,
}

const ESTIMATE_COLOR: [u8; 4] = [40, 120, 255, 255];
pub(crate) const GROUND_TRUTH_COLOR: [u8; 4] = [30, 190, 80, 255];
const ODOMETRY_COLOR: [u8; 4] = [150, 150, 150, 255];
const AREA_COLOR: [u8; 4] = [90, 90, 110, 255];
pub(crate) const CLUTTER_COLOR: [u8; 4] = [160, 160, 160, 255];
const MISSED_COLOR: [u8; 4] = [230, 40, 40, 255];

pub use crate::palette::class_color;

/// Viridis at `t` in `[0, 1]` (five stops, linear between them): particle weights.
pub fn viridis(t: f64) -> [u8; 4] {
    const STOPS: [[f64; 3]; 5] =
        [[68.0, 1.0, 84.0], [59.0, 82.0, 139.0], [33.0, 145.0, 140.0], [94.0, 201.0, 98.0], [253.0, 231.0, 37.0]];
    let x = t.clamp(0.0, 1.0) * 4.0;
    let k = (x.floor() as usize).min(3);
    let f = x - k as f64;
    let c = |i: usize| (STOPS[k][i] + f * (STOPS[k + 1][i] - STOPS[k][i])).round() as u8;
    [c(0), c(1), c(2), 255]
}

pub(crate) fn color(c: [u8; 4]) -> Color {
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}

/// The box the map view frames: the landmarks' and the robot's bounds, with 1 m around.
fn scene_bounds(map: &SemanticMap) -> Option<([f64; 2], [f64; 2])> {
    let (a, b) = (map.landmark_bounds(), map.robot_bounds());
    let (lo, hi) = match (a, b) {
        (Some((l1, h1)), Some((l2, h2))) => {
            ([l1[0].min(l2[0]), l1[1].min(l2[1])], [h1[0].max(h2[0]), h1[1].max(h2[1])])
        }
        (Some(x), None) | (None, Some(x)) => x,
        (None, None) => return None,
    };
    Some(([lo[0] - 1.0, lo[1] - 1.0], [hi[0] + 1.0, hi[1] + 1.0]))
}

fn inside(p: [f32; 2], lo: [f64; 2], hi: [f64; 2]) -> bool {
    (lo[0]..=hi[0]).contains(&f64::from(p[0])) && (lo[1]..=hi[1]).contains(&f64::from(p[1]))
}

/// How far from `p` along the unit direction `d` the box `[lo, hi]` is left (0 when `p` is outside it).
fn exit_distance(p: [f64; 2], d: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> f64 {
    let mut t = f64::INFINITY;
    for k in 0..2 {
        if !(lo[k]..=hi[k]).contains(&p[k]) {
            return 0.0;
        }
        if d[k] > 1e-12 {
            t = t.min((hi[k] - p[k]) / d[k]);
        } else if d[k] < -1e-12 {
            t = t.min((lo[k] - p[k]) / d[k]);
        }
    }
    t
}

fn xy(p: &Pose2) -> [f32; 2] {
    [p.x as f32, p.y as f32]
}

fn heading(p: &Pose2, length: f64) -> [f32; 2] {
    [(length * p.theta.cos()) as f32, (length * p.theta.sin()) as f32]
}

/// The map's landmarks, static: coloured by class, labelled `class #id`.
pub fn log_map(rec: &RecordingStream, map: &SemanticMap) -> RecordingStreamResult<()> {
    let lm = map.landmarks();
    rec.log_static(
        paths::LANDMARKS,
        &Points2D::new(lm.iter().map(|l| [l.position[0] as f32, l.position[1] as f32]))
            .with_colors(lm.iter().map(|l| color(class_color(l.class.0))))
            .with_labels(lm.iter().map(|l| format!("{} #{}", map.classes()[l.class.0], l.id)))
            .with_radii([0.25f32])
            .with_show_labels(false),
    )?;
    // The mapped area, when the map declares one: bounds and free-space polygons, closed.
    let mut outlines: Vec<Vec<[f32; 2]>> = Vec::new();
    if let Some((lo, hi)) = map.declared_bounds() {
        outlines.push(
            vec![[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]]
                .into_iter()
                .map(|[x, y]| [x as f32, y as f32])
                .collect(),
        );
    }
    for poly in map.free_space() {
        outlines.push(poly.iter().chain(poly.first()).map(|p| [p[0] as f32, p[1] as f32]).collect());
    }
    if outlines.is_empty() {
        return Ok(());
    }
    rec.log_static(
        paths::MAPPED_AREA,
        &LineStrips2D::new(outlines).with_colors([color(AREA_COLOR)]).with_radii([0.03f32]),
    )
}

/// The map's health at `frame` (`verdicts[k]` for landmark `k`): a disc
/// under each judged landmark (a ring around it, drawn over it) coloured by
/// its verdict, and an arrow from
/// each moved one to where its object is thought to be (cleared when none).
pub fn log_map_health(
    rec: &RecordingStream,
    frame: u64,
    t_ns: i64,
    map: &SemanticMap,
    verdicts: &[crate::health::Health],
) -> RecordingStreamResult<()> {
    use crate::health::Health;
    set_time(rec, frame, t_ns);
    let judged: Vec<(&crate::map::Landmark, &Health)> =
        map.landmarks().iter().zip(verdicts).filter(|(_, h)| **h != Health::Unjudged).collect();
    let rgb = |h: &Health| match h {
        Health::Missing => [214, 39, 40, 255],
        Health::Moved { .. } => [255, 187, 0, 255],
        _ => [44, 160, 44, 255],
    };
    let label = |l: &crate::map::Landmark, h: &Health| match h {
        Health::Moved { offset_m: d } => {
            format!("{} #{}: moved ({:.2}, {:.2}) m", map.classes()[l.class.0], l.id, d[0], d[1])
        }
        _ => format!("{} #{}: {}", map.classes()[l.class.0], l.id, h.name()),
    };
    rec.log(
        paths::MAP_HEALTH,
        &Points2D::new(judged.iter().map(|(l, _)| [l.position[0] as f32, l.position[1] as f32]))
            .with_colors(judged.iter().map(|(_, h)| color(rgb(h))))
            .with_labels(judged.iter().map(|(l, h)| label(l, h)))
            .with_radii([0.4f32])
            // Under the landmarks (Points2D draw at 30 by default): a ring around each.
            .with_draw_order(29.0)
            .with_show_labels(false),
    )?;
    let moved: Vec<([f32; 2], [f32; 2])> = judged
        .iter()
        .filter_map(|(l, h)| match h {
            Health::Moved { offset_m: d } => {
                Some(([l.position[0] as f32, l.position[1] as f32], [d[0] as f32, d[1] as f32]))
            }
            _ => None,
        })
        .collect();
    rec.log(
        paths::MAP_HEALTH_OFFSETS,
        &Arrows2D::from_vectors(moved.iter().map(|m| m.1))
            .with_origins(moved.iter().map(|m| m.0))
            .with_colors([color([255, 187, 0, 255])])
            .with_radii([0.04f32]),
    )
}

/// The effective configuration as static text.
pub fn log_config(rec: &RecordingStream, markdown: &str) -> RecordingStreamResult<()> {
    rec.log_static(paths::CONFIG, &TextDocument::from_markdown(markdown))
}

/// A line in the `log` entity at the time of its frame.
pub fn log_event(rec: &RecordingStream, event: &Event, classes: &[String]) -> RecordingStreamResult<()> {
    set_time(rec, event.frame, event.t_ns);
    let frame = event.frame;
    let (level, text) = match &event.kind {
        EventKind::Converged => (
            rerun::TextLogLevel::INFO,
            format!("converged at frame {frame} (position error below the threshold from here)"),
        ),
        EventKind::Diverged { position_error_m } => (
            rerun::TextLogLevel::ERROR,
            format!(
                "divergence detected: from frame {frame} the position error stays above the threshold ({position_error_m:.2} m here)"
            ),
        ),
        EventKind::WeightsCollapsed => (
            rerun::TextLogLevel::WARN,
            format!("frame {frame}: every particle had zero likelihood; the update was skipped and the weights kept"),
        ),
        EventKind::Resampled { ess } => {
            (rerun::TextLogLevel::DEBUG, format!("frame {frame}: resampled (ESS {ess:.0})"))
        }
        EventKind::Injected { particles, from_proposal, prior_mass } => (
            rerun::TextLogLevel::DEBUG,
            format!(
                "frame {frame}: {particles} particles redrawn {} for a prior mass of {prior_mass:.3}",
                if *from_proposal { "from the detection-driven proposal" } else { "uniformly over the mapped area" }
            ),
        ),
        EventKind::Status { status } => (
            if *status == crate::filter::Localization::Lost {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            },
            format!(
                "frame {frame}: the filter reports itself {} (its own state: cluster weight, likelihood trend and predictive check, no ground truth)",
                status.name()
            ),
        ),
        EventKind::UnknownClass { class } => (
            rerun::TextLogLevel::WARN,
            format!("frame {frame}: detections of class {class:?} are not in the model's classes and are skipped"),
        ),
        EventKind::Explained { divergence, explanation } => {
            let report = crate::report::DivergenceReport::new(*divergence, explanation, classes);
            let (a, b) = report.window;
            let path = match divergence {
                Some(d) => format!("{}/frame_{d}", paths::DIVERGENCES),
                None => format!("{}/frames_{a}_{b}", paths::EXPLANATIONS),
            };
            rec.log(path, &TextDocument::from_markdown(report.markdown()))?;
            let level = if divergence.is_some() { rerun::TextLogLevel::ERROR } else { rerun::TextLogLevel::INFO };
            (level, report.headline())
        }
    };
    rec.log(paths::LOG, &TextLog::new(text).with_level(level))
}

/// A warning in the `log` entity at a given frame (messages skipped, late inputs).
pub fn log_warning(rec: &RecordingStream, frame: u64, t_ns: i64, text: String) -> RecordingStreamResult<()> {
    set_time(rec, frame, t_ns);
    rec.log(paths::LOG, &TextLog::new(text).with_level(rerun::TextLogLevel::WARN))
}

/// Sets both timelines for what follows on this thread.
pub fn set_time(rec: &RecordingStream, frame: u64, t_ns: i64) {
    rec.set_time_sequence(TIMELINE_FRAME, frame as i64);
    rec.set_time(TIMELINE_LOG_TIME, rerun::TimeCell::from_timestamp_nanos_since_epoch(t_ns));
}

fn ellipse(center: &Pose2, cov_xy: [[f64; 2]; 2], sigmas: f64) -> Vec<[f32; 2]> {
    crate::geometry::ellipse_outline([center.x, center.y], cov_xy, sigmas)
        .into_iter()
        .map(|[x, y]| [x as f32, y as f32])
        .collect()
}

pub use crate::geometry::ELLIPSE_95_SIGMAS;

impl Scene {
    pub fn new(params: VizParams) -> Self {
        let t = params.trajectory_points;
        Self { params, estimate: Trail::new(t), ground_truth: Trail::new(t), odometry: Trail::new(t) }
    }

    /// Everything of one frame, at its time.
    pub fn log_frame(
        &mut self,
        rec: &RecordingStream,
        f: &FrameRecord,
        model: &SensorModel,
        map: &SemanticMap,
    ) -> RecordingStreamResult<()> {
        set_time(rec, f.frame, f.t_ns);
        self.log_particles(rec, f)?;
        let est = f.report.estimate.pose;
        let (mean, c) = (f.report.estimate.mean, &f.report.estimate.covariance);
        rec.log(
            paths::ESTIMATE,
            &Arrows2D::from_vectors([heading(&est, 1.0)])
                .with_origins([xy(&est)])
                .with_colors([color(ESTIMATE_COLOR)])
                .with_labels(["estimate"])
                .with_show_labels(false),
        )?;
        // An ellipse larger than the map (a global start) says nothing the particles do not, and would
        // make the viewer frame it instead of the map.
        let ring = ellipse(&mean, [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]], ELLIPSE_95_SIGMAS);
        match scene_bounds(map) {
            Some((lo, hi)) if ring.iter().any(|p| !inside(*p, lo, hi)) => {
                rec.log(paths::ESTIMATE_COVARIANCE, &rerun::Clear::flat())?
            }
            _ => {
                rec.log(paths::ESTIMATE_COVARIANCE, &LineStrips2D::new([ring]).with_colors([color(ESTIMATE_COLOR)]))?
            }
        }
        self.estimate.push(xy(&est));
        rec.log(
            paths::ESTIMATE_TRAJECTORY,
            &LineStrips2D::new([self.estimate.strip()]).with_colors([color(ESTIMATE_COLOR)]),
        )?;
        if let Some(gt) = f.ground_truth {
            rec.log(
                paths::GROUND_TRUTH,
                &Arrows2D::from_vectors([heading(&gt, 1.0)])
                    .with_origins([xy(&gt)])
                    .with_colors([color(GROUND_TRUTH_COLOR)])
                    .with_labels(["ground truth"])
                    .with_show_labels(false),
            )?;
            self.ground_truth.push(xy(&gt));
            rec.log(
                paths::GROUND_TRUTH_TRAJECTORY,
                &LineStrips2D::new([self.ground_truth.strip()]).with_colors([color(GROUND_TRUTH_COLOR)]),
            )?;
        } else {
            // No stale pose on a frame without ground truth.
            rec.log(paths::GROUND_TRUTH, &rerun::Clear::flat())?;
        }
        self.odometry.push(xy(&f.odometry));
        rec.log(
            paths::ODOMETRY_TRAJECTORY,
            &LineStrips2D::new([self.odometry.strip()]).with_colors([color(ODOMETRY_COLOR)]),
        )?;
        self.log_detections(rec, f, model, map)?;
        if let Some((pos, deg)) = f.error {
            rec.log(paths::POSITION_ERROR, &Scalars::single(pos))?;
            rec.log(paths::ORIENTATION_ERROR, &Scalars::single(deg))?;
        }
        rec.log(paths::ESS, &Scalars::single(f.report.estimate.ess))?;
        rec.log(paths::UPDATE_MS, &Scalars::single(f.update_ms))?;
        rec.log(paths::DETECTIONS_COUNT, &Scalars::single(f.detections.len() as f64))?;
        rec.log(paths::DETECTABLE_OBJECTS, &Scalars::single(f.marginals.objects.len() as f64))?;
        if f.report.log_mean_likelihood.is_finite() {
            rec.log(paths::LOG_LIKELIHOOD, &Scalars::single(f.report.log_mean_likelihood))?;
        }
        if let Some(e) = f.evidence {
            for (path, v) in
                [(paths::EVIDENCE_TRUTH, e.log_likelihood_truth), (paths::EVIDENCE_ESTIMATE, e.log_likelihood_estimate)]
            {
                if v.is_finite() {
                    rec.log(path, &Scalars::single(v))?;
                }
            }
            rec.log(paths::SUPPORT_MASS, &Scalars::single(e.support_mass))?;
        }
        rec.log(paths::STATUS, &Scalars::single(f.report.status.code() as f64))?;
        rec.log(paths::PARTICLE_COUNT, &Scalars::single(f.particle_count as f64))?;
        rec.log(paths::RESET_MASS, &Scalars::single(f.report.reset_mass))?;
        if let Some(r) = f.report.residual {
            rec.log(paths::CHECK_FIT, &Scalars::single(r.fit.max(crate::filter::status::WORST_FIT_NATS)))?;
            rec.log(paths::CHECK_EXPECTED_FIT, &Scalars::single(r.expected))?;
        }
        if f.report.residual.is_some() || f.report.lost_evidence > 0.0 {
            rec.log(paths::LOST_EVIDENCE, &Scalars::single(f.report.lost_evidence))?;
        }
        if let Some(r) = f.report.rival.filter(|r| r.log_odds.is_finite()) {
            rec.log(paths::RIVAL_LOG_ODDS, &Scalars::single(r.log_odds))?;
        }
        Ok(())
    }

    /// The particles as points coloured by weight, and their headings as
    /// arrows from them; the arrows take the points' positions and colours
    /// as serialized once (the same Arrow arrays under the arrows' names).
    fn log_particles(&self, rec: &RecordingStream, f: &FrameRecord) -> RecordingStreamResult<()> {
        let max_w = f.particles.iter().map(|p| p.1).fold(0.0, f64::max);
        let colors = f.particles.iter().map(|(_, w)| color(viridis(if max_w > 0.0 { w / max_w } else { 0.0 })));
        let points = Points2D::new(f.particles.iter().map(|(p, _)| xy(p))).with_colors(colors).with_radii([0.05f32]);
        let mut arrows = Arrows2D::from_vectors(f.particles.iter().map(|(p, _)| heading(p, 0.3))).with_radii([0.01f32]);
        let renamed = |batch: &Option<rerun::SerializedComponentBatch>, descriptor: rerun::ComponentDescriptor| {
            batch.clone().map(|b| b.with_descriptor_override(descriptor))
        };
        arrows.origins = renamed(&points.positions, Arrows2D::descriptor_origins());
        arrows.colors = renamed(&points.colors, Arrows2D::descriptor_colors());
        rec.log(paths::PARTICLES, &points)?;
        rec.log(paths::PARTICLE_HEADINGS, &arrows)
    }

    /// Rays from the estimate, association lines from each ray to the objects
    /// it probably came from, clutter marks on the rays, missed objects.
    fn log_detections(
        &self,
        rec: &RecordingStream,
        f: &FrameRecord,
        model: &SensorModel,
        map: &SemanticMap,
    ) -> RecordingStreamResult<()> {
        let est = f.report.estimate.pose;
        let det = &model.params().detection;
        let length = self.params.ray_length_m.unwrap_or(det.max_range_m);
        let dirs: Vec<(f64, f64)> =
            f.detections.iter().map(|d| (est.theta + det.camera_yaw_rad + d.bearing_rad).sin_cos()).collect();
        // Rays start at the camera (the robot's centre unless it is mounted off it), and end where
        // they leave the map's box (nothing to see beyond; a corridor's rays would make the view frame them).
        let camera = est.point_at(det.camera_offset());
        let origin = [camera[0] as f32, camera[1] as f32];
        let bounds = scene_bounds(map);
        let ray = |(s, c): &(f64, f64)| {
            let l = bounds.map_or(length, |(lo, hi)| length.min(exit_distance(camera, [*c, *s], lo, hi)));
            [(l * c) as f32, (l * s) as f32]
        };
        let classes = model.classes();
        rec.log(
            paths::DETECTIONS,
            &Arrows2D::from_vectors(dirs.iter().map(ray))
                .with_origins(std::iter::repeat_n(origin, dirs.len()))
                .with_colors(f.detections.iter().map(|d| color(class_color(d.class.0))))
                .with_labels(f.detections.iter().map(|d| format!("{} {:.2}", classes[d.class.0], d.score)))
                .with_show_labels(false)
                .with_radii([0.03f32]),
        )?;
        let m = &f.marginals;
        let landmarks = map.landmarks();
        let (mut strips, mut colors, mut radii, mut labels) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (row, &obj) in m.objects.iter().enumerate() {
            let l = &landmarks[obj];
            for (j, (s, c)) in dirs.iter().enumerate() {
                let p = m.p(row, j);
                if p <= self.params.association_threshold {
                    continue;
                }
                // From the point of the ray closest to the object, to the object.
                let along = ((l.position[0] - camera[0]) * c + (l.position[1] - camera[1]) * s).max(0.0);
                let foot = [(camera[0] + along * c) as f32, (camera[1] + along * s) as f32];
                strips.push(vec![foot, [l.position[0] as f32, l.position[1] as f32]]);
                let [r, g, b, _] = class_color(l.class.0);
                colors.push(color([r, g, b, (60.0 + 195.0 * p).round() as u8]));
                radii.push(rerun::Radius::new_scene_units((0.02 + 0.08 * p) as f32));
                labels.push(format!("{p:.2}"));
            }
        }
        rec.log(
            paths::ASSOCIATIONS,
            &LineStrips2D::new(strips)
                .with_colors(colors)
                .with_radii(radii)
                .with_labels(labels)
                .with_show_labels(false),
        )?;
        let clutter: Vec<usize> =
            (0..dirs.len()).filter(|&j| m.clutter[j] > self.params.association_threshold).collect();
        // Clutter marks at a third of the ray, apart from the objects' end of it.
        rec.log(
            paths::ASSOCIATIONS_CLUTTER,
            &Points2D::new(clutter.iter().map(|&j| {
                let [dx, dy] = ray(&dirs[j]);
                [origin[0] + dx / 3.0, origin[1] + dy / 3.0]
            }))
            .with_colors([color(CLUTTER_COLOR)])
            .with_radii([0.12f32])
            .with_labels(clutter.iter().map(|&j| format!("clutter {:.2}", m.clutter[j])))
            .with_show_labels(false),
        )?;
        let missed: Vec<usize> = (0..m.objects.len()).filter(|&i| m.missed[i] > self.params.missed_threshold).collect();
        rec.log(
            paths::ASSOCIATIONS_MISSED,
            &Points2D::new(missed.iter().map(|&i| {
                let p = landmarks[m.objects[i]].position;
                [p[0] as f32, p[1] as f32]
            }))
            .with_colors([color(MISSED_COLOR)])
            .with_radii([0.4f32])
            .with_labels(missed.iter().map(|&i| format!("missed {:.2}", m.missed[i])))
            .with_show_labels(false),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ray_ends_where_it_leaves_the_box() {
        let (lo, hi) = ([0.0, 0.0], [10.0, 4.0]);
        assert!((exit_distance([2.0, 1.0], [1.0, 0.0], lo, hi) - 8.0).abs() < 1e-12);
        let d = [0.6, 0.8];
        assert!((exit_distance([2.0, 1.0], d, lo, hi) - 3.75).abs() < 1e-12, "through the top: 3 / 0.8");
        assert_eq!(exit_distance([-1.0, 1.0], d, lo, hi), 0.0);
    }

    #[test]
    fn a_trail_stays_bounded_and_keeps_its_ends() {
        let mut t = Trail::new(8);
        for k in 0..1000 {
            t.push([k as f32, 0.0]);
            assert!(t.strip().len() <= 9, "at {k}: {}", t.strip().len());
        }
        let s = t.strip();
        assert_eq!(s[0], [0.0, 0.0]);
        assert_eq!(*s.last().unwrap(), [999.0, 0.0]);
        assert!(s.windows(2).all(|w| w[0][0] < w[1][0]), "in order: {s:?}");
        let mut short = Trail::new(8);
        (0..5).for_each(|k| short.push([k as f32, 1.0]));
        assert_eq!(short.strip().len(), 5, "nothing thinned before the capacity");
    }

    #[test]
    fn covariance_ellipse_has_the_right_axes() {
        let e = ellipse(&Pose2::new(1.0, 2.0, 0.0), [[4.0, 0.0], [0.0, 1.0]], 1.0);
        let max_dx = e.iter().map(|p| (p[0] - 1.0).abs()).fold(0.0f32, f32::max);
        let max_dy = e.iter().map(|p| (p[1] - 2.0).abs()).fold(0.0f32, f32::max);
        assert!((max_dx - 2.0).abs() < 1e-3 && (max_dy - 1.0).abs() < 1e-2, "{max_dx} {max_dy}");
        // Correlated: variance 2.5 +- 1.5 along the diagonals, so semi-axes 2 (along x = y) and 1.
        let e = ellipse(&Pose2::new(0.0, 0.0, 0.0), [[2.5, 1.5], [1.5, 2.5]], 1.0);
        let along = |d: [f32; 2]| e.iter().map(|p| (p[0] * d[0] + p[1] * d[1]).abs()).fold(0.0f32, f32::max);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert!(
            (along([s, s]) - 2.0).abs() < 1e-2 && (along([s, -s]) - 1.0).abs() < 1e-2,
            "{} {}",
            along([s, s]),
            along([s, -s])
        );
    }

    #[test]
    fn viridis_runs_from_dark_purple_to_yellow() {
        assert_eq!(viridis(0.0), [68, 1, 84, 255]);
        assert_eq!(viridis(1.0), [253, 231, 37, 255]);
        assert_eq!(viridis(0.5), [33, 145, 140, 255]);
    }
}
