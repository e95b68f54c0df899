//! The layout a replay's `.rrd` opens with (a Rerun blueprint): the views of
//! the entity contract ([`super::paths`], [`super::camera::paths`]) arranged
//! by the map's shape.

use super::{TIMELINE_FRAME, camera, paths};
use crate::map::SemanticMap;

/// The layout the viewer opens with: the map as large as its shape allows
/// (a long map such as a corridor across the whole width on top, a squarer
/// one on the left), the camera view beside it when the recording has
/// images; the errors, the detections and the log; filter internals and
/// the divergences' explanations in tabs; the `frame` timeline selected;
/// the blueprint and selection panels collapsed (the map gets their room).
pub fn blueprint(map: &SemanticMap, with_camera: bool) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::components::PanelState;
    use rerun::blueprint::{
        Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView, Tabs, TextDocumentView,
        TextLogView, TimePanel, TimeSeriesView, Vertical,
    };
    let series = |name: &str, paths: &[&str]| -> ContainerLike {
        TimeSeriesView::new(name).with_origin("/").with_contents(paths.iter().map(|p| format!("+ /{p}"))).into()
    };
    let tabs = || -> ContainerLike {
        Tabs::new([
            TextLogView::new("log").with_origin(format!("/{}", paths::LOG)).into(),
            TextDocumentView::new("divergences").with_origin(format!("/{}", paths::DIVERGENCES)).into(),
            series("eq. (8) at the truth and at the estimate", &[paths::EVIDENCE_TRUTH, paths::EVIDENCE_ESTIMATE]),
            series("posterior mass near the truth", &[paths::SUPPORT_MASS]),
            series("ESS", &[paths::ESS]),
            series("update time (ms)", &[paths::UPDATE_MS]),
            series("log-likelihood", &[paths::LOG_LIKELIHOOD]),
            series("status (0 uncertain, 1 converged, 2 lost)", &[paths::STATUS]),
            series("particles", &[paths::PARTICLE_COUNT]),
            series("reset prior mass", &[paths::RESET_MASS]),
            series("predictive check: fit vs expected (nats)", &[paths::CHECK_FIT, paths::CHECK_EXPECTED_FIT]),
            series("lost evidence", &[paths::LOST_EVIDENCE]),
            series("rival hypothesis: log-odds (swaps above 3)", &[paths::RIVAL_LOG_ODDS]),
            TextDocumentView::new("configuration").with_origin(format!("/{}", paths::CONFIG)).into(),
        ])
        .into()
    };
    let errors = || -> Vec<ContainerLike> {
        vec![
            series("position error (m)", &[paths::POSITION_ERROR]),
            series("heading error (deg)", &[paths::ORIENTATION_ERROR]),
            series("detections", &[paths::DETECTIONS_COUNT, paths::DETECTABLE_OBJECTS]),
        ]
    };
    let map_view: ContainerLike = Spatial2DView::new("map").with_origin("/world").into();
    let camera_view =
        || -> ContainerLike { Spatial2DView::new("camera").with_origin(format!("/{}", camera::paths::IMAGE)).into() };
    let (w, h) = map
        .robot_bounds()
        .or_else(|| map.landmark_bounds())
        .map_or((1.0, 1.0), |(lo, hi)| ((hi[0] - lo[0]).max(1.0), (hi[1] - lo[1]).max(1.0)));
    let root: ContainerLike = if w / h > 2.5 {
        // A long map: the whole width, a third of the height (the rays, the particles and the trajectories
        // around it need room across it too).
        let map_share = (h / w * 4.0).clamp(0.34, 0.5) as f32;
        let mut below = Vec::new();
        if with_camera {
            below.push(camera_view());
        }
        below.push(Vertical::new(errors()).into());
        below.push(tabs());
        let shares: Vec<f32> = if with_camera { vec![0.36, 0.32, 0.32] } else { vec![0.5, 0.5] };
        Vertical::new([map_view, Horizontal::new(below).with_column_shares(shares).into()])
            .with_row_shares([map_share, 1.0 - map_share])
            .into()
    } else {
        let left: ContainerLike = if with_camera {
            Vertical::new([map_view, camera_view()]).with_row_shares([0.6, 0.4]).into()
        } else {
            map_view
        };
        let mut right = errors();
        right.push(tabs());
        Horizontal::new([left, Vertical::new(right).into()]).with_column_shares([0.62, 0.38]).into()
    };
    Blueprint::new(root)
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
        // Frame by frame: the camera frame timeline, not the clock with its gaps.
        .with_time_panel(TimePanel::new().with_timeline(TIMELINE_FRAME))
}
