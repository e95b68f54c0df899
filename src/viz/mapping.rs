//! The Rerun view of `semloc map` (beyond the paper): the mapping frame by
//! frame on the recording's timelines (`frame`, `log_time`; several
//! recordings: `frame` only, each run's path in its own colour): the robot at
//! its ground-truth pose, its detection rays (in the class colour when a
//! built landmark explains them, grey when clutter does) and the built
//! landmarks appearing at the frame that first detected them, with their
//! 95 % ellipses, with the count seen so far and the frame's detections
//! explained and left to clutter; and EM round by round on the `em_round`
//! timeline: the birth candidates (born ones large) and the landmarks after
//! the round, with their count and the log-likelihood. Static: the true map
//! when given (light points).

use rerun::{LineStrips2D, Points2D, RecordingStream, RecordingStreamResult, Scalars};

use super::{CLUTTER_COLOR, class_color, color, set_time};
use crate::calibrate::CalibrationFrame;
use crate::map::SemanticMap;
use crate::mapping::MappingResult;
use crate::model::SensorModel;
use crate::palette::run_color;

/// Entity paths of the mapping view.
pub mod paths {
    pub const TRUE_MAP: &str = "world/true_map";
    pub const ROBOT: &str = "world/robot";
    pub const PATH: &str = "world/robot/path";
    pub const RAYS: &str = "world/rays";
    pub const LANDMARKS: &str = "world/landmarks";
    pub const ELLIPSES: &str = "world/landmarks/ellipse95";
    pub const CANDIDATES: &str = "world/em/candidates";
    pub const ROUND_LANDMARKS: &str = "world/em/landmarks";
    pub const LANDMARKS_SEEN: &str = "metrics/landmarks_seen";
    pub const EXPLAINED: &str = "metrics/detections/explained";
    pub const CLUTTER: &str = "metrics/detections/clutter";
    pub const ROUND_LANDMARK_COUNT: &str = "metrics/em/landmarks";
    pub const ROUND_LOG_LIKELIHOOD: &str = "metrics/em/log_likelihood";
}

/// The true map's points: light, on the viewer's dark background.
const TRUE_MAP_COLOR: [u8; 4] = [225, 225, 225, 255];

/// The timeline of EM rounds.
pub const TIMELINE_ROUND: &str = "em_round";

/// The mapping view's layout: the map, and per frame the landmarks seen so
/// far and the detections explained and left to clutter (the `em_round`
/// timeline's series, `metrics/em/*`, are in the streams panel).
pub fn blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, TimePanel, TimeSeriesView, Vertical};
    let series = |name: &str, paths: &[&str]| {
        TimeSeriesView::new(name).with_origin("/").with_contents(paths.iter().map(|p| format!("+ /{p}"))).into()
    };
    Blueprint::new(
        Horizontal::new([
            Spatial2DView::new("map").with_origin("/world").into(),
            Vertical::new([
                series("landmarks seen so far", &[paths::LANDMARKS_SEEN]),
                series("detections: explained by a landmark, clutter", &[paths::EXPLAINED, paths::CLUTTER]),
            ])
            .into(),
        ])
        .with_column_shares([0.72, 0.28]),
    )
    .with_time_panel(TimePanel::new().with_timeline(super::TIMELINE_FRAME))
}

fn xy(p: [f64; 2]) -> [f32; 2] {
    [p[0] as f32, p[1] as f32]
}

/// Logs the whole mapping (module doc) of `frames` with `model`'s camera;
/// frame `k` is of run `run_of_frame[k]` (several recordings: each run's
/// path in its colour, `palette::run_color`, the frames numbered on across
/// the runs and `log_time` left out, since each run has its own clock).
pub fn log_mapping(
    rec: &RecordingStream,
    model: &SensorModel,
    (frames, run_of_frame): (&[CalibrationFrame], &[usize]),
    result: &MappingResult,
    truth: Option<&SemanticMap>,
) -> RecordingStreamResult<()> {
    let runs = run_of_frame.iter().max().map_or(1, |m| m + 1);
    let classes = model.classes();
    if let Some(truth) = truth {
        let lm = truth.landmarks();
        rec.log_static(
            paths::TRUE_MAP,
            &Points2D::new(lm.iter().map(|l| xy(l.position)))
                .with_colors([color(TRUE_MAP_COLOR)])
                .with_labels(
                    lm.iter().map(|l| format!("true {} #{}", classes.get(l.class.0).map_or("?", |c| c.as_str()), l.id)),
                )
                .with_radii([0.1f32])
                .with_show_labels(false),
        )?;
    }
    // One strip per run so far.
    let mut strips: Vec<Vec<[f32; 2]>> = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        if runs > 1 {
            rec.set_time_sequence(super::TIMELINE_FRAME, k as i64 + 1);
        } else {
            set_time(rec, k as u64 + 1, f.t_ns);
        }
        let run = run_of_frame.get(k).copied().unwrap_or(0);
        if strips.len() <= run {
            strips.resize(run + 1, Vec::new());
        }
        let at = [f.pose.x as f32, f.pose.y as f32];
        strips[run].push(at);
        rec.log(paths::ROBOT, &Points2D::new([at]).with_colors([color(run_color(run))]).with_radii([0.2f32]))?;
        rec.log(
            paths::PATH,
            &LineStrips2D::new(strips.clone())
                .with_colors((0..strips.len()).map(|r| color(run_color(r))))
                .with_labels((0..strips.len()).map(|r| format!("run {}", r + 1)))
                .with_show_labels(false)
                .with_radii([0.03f32]),
        )?;
        let (mut strips, mut colors) = (Vec::new(), Vec::new());
        let mut explained = 0;
        for (j, d) in f.detections.iter().enumerate() {
            let (from, to, by_landmark) = result.ray(model, k, f, j);
            strips.push(vec![xy(from), xy(to)]);
            colors.push(color(if by_landmark { class_color(d.class.0) } else { CLUTTER_COLOR }));
            explained += usize::from(by_landmark);
        }
        rec.log(paths::RAYS, &LineStrips2D::new(strips).with_colors(colors).with_radii([0.02f32]))?;
        rec.log(paths::EXPLAINED, &Scalars::new([explained as f64]))?;
        rec.log(paths::CLUTTER, &Scalars::new([(f.detections.len() - explained) as f64]))?;
        let known: Vec<&crate::mapping::MappedLandmark> =
            result.landmarks.iter().filter(|l| l.first_frame.is_some_and(|first| first <= k) || l.prior).collect();
        rec.log(
            paths::LANDMARKS,
            &Points2D::new(known.iter().map(|l| xy(l.landmark.position)))
                .with_colors(known.iter().map(|l| color(class_color(l.landmark.class.0))))
                .with_labels(known.iter().map(|l| {
                    format!("{} #{} ({:.1} detections)", classes[l.landmark.class.0], l.landmark.id, l.detections)
                }))
                .with_radii([0.25f32])
                .with_show_labels(false),
        )?;
        rec.log(paths::LANDMARKS_SEEN, &Scalars::new([known.len() as f64]))?;
        rec.log(
            paths::ELLIPSES,
            &LineStrips2D::new(known.iter().map(|l| {
                crate::geometry::ellipse_outline(l.landmark.position, l.covariance_m2, super::ELLIPSE_95_SIGMAS)
                    .into_iter()
                    .map(xy)
                    .collect::<Vec<_>>()
            }))
            .with_colors(known.iter().map(|l| color(class_color(l.landmark.class.0))))
            .with_radii([0.02f32]),
        )?;
    }
    rec.reset_time();
    for r in &result.rounds {
        rec.set_time_sequence(TIMELINE_ROUND, r.round as i64);
        rec.log(
            paths::CANDIDATES,
            &Points2D::new(r.candidates.iter().map(|c| xy(c.position)))
                .with_colors(
                    r.candidates.iter().map(|c| color(if c.born { class_color(c.class.0) } else { CLUTTER_COLOR })),
                )
                .with_radii(r.candidates.iter().map(|c| if c.born { 0.3f32 } else { 0.12 }))
                .with_labels(r.candidates.iter().map(|c| {
                    format!("{} {:.1} nats{}", classes[c.class.0], c.score_nats, if c.born { " (born)" } else { "" })
                }))
                .with_show_labels(false),
        )?;
        rec.log(
            paths::ROUND_LANDMARKS,
            &Points2D::new(r.landmarks.iter().map(|l| xy(l.1)))
                .with_colors(r.landmarks.iter().map(|l| color(class_color(l.0.0))))
                .with_radii([0.2f32]),
        )?;
        rec.log(paths::ROUND_LANDMARK_COUNT, &Scalars::new([r.landmarks.len() as f64]))?;
        rec.log(paths::ROUND_LOG_LIKELIHOOD, &Scalars::new([r.log_likelihood]))?;
    }
    Ok(())
}
