//! The static picture of a replay for people who will not open a viewer
//! (`semloc replay --plot out.png`): on the left the map with the semantic
//! estimate, the lidar (AMCL) ground truth and the odometry paths, as in the
//! paper's Fig. 1; on the right the position and heading errors over time, as
//! in its Fig. 8; and the line charts of the evaluation (Fig. 6, scaling).
//! Drawn with plotters into PNGs, with the font compiled in (no system fonts
//! needed).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use super::SummaryBuilder;
use crate::map::SemanticMap;
use crate::palette::class_color;

/// Errors of drawing or writing the PNG.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw the plot: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is a constant of a well-kept crate; registering it cannot fail for a valid TTF.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT);
    });
}

const ESTIMATE: RGBColor = RGBColor(40, 120, 255);
const GROUND_TRUTH: RGBColor = RGBColor(30, 190, 80);
const ODOMETRY: RGBColor = RGBColor(150, 150, 150);

/// Draws `data` over `map` into a 1600-pixel wide PNG at `path`; `title`
/// heads the map panel. A long map (more than twice as wide as tall, like a
/// corridor) goes on top across the width with the error panels below it;
/// otherwise the map is a square on the left and the errors are on the right.
pub fn write_png(path: &Path, title: &str, map: &SemanticMap, data: &SummaryBuilder) -> Result<(), PlotError> {
    register_font();
    let fail = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let (xs, ys) = bounds(map, data);
    let aspect = (xs.end - xs.start) / (ys.end - ys.start);
    let long = aspect > 2.0;
    let (width, height) = if long { (1600, 700 + (1500.0 / aspect).clamp(200.0, 500.0) as u32) } else { (1600, 800) };
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let (map_area, errors_area) = if long { root.split_vertically(height - 420) } else { root.split_horizontally(800) };
    draw_map(&map_area, title, map, data, (xs, ys)).map_err(|e| fail(&e))?;
    let panels = if long { errors_area.split_evenly((1, 2)) } else { errors_area.split_evenly((2, 1)) };
    let t0 = data.first_t_ns.unwrap_or(0);
    let series = |pick: fn(&(i64, u64, f64, f64)) -> f64| -> Vec<(f64, f64)> {
        data.errors.iter().map(|e| ((e.0 - t0) as f64 * 1e-9, pick(e))).collect()
    };
    draw_errors(&panels[0], "position error", "m", 0.01, &series(|e| e.2)).map_err(|e| fail(&e))?;
    draw_errors(&panels[1], "heading error", "deg", 0.1, &series(|e| e.3)).map_err(|e| fail(&e))?;
    root.present().map_err(|e| fail(&e))
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
type DrawResult<'a> = Result<(), DrawingAreaErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>>;

/// The box around every landmark and path point, with a margin.
fn bounds(map: &SemanticMap, data: &SummaryBuilder) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let points = map
        .landmarks()
        .iter()
        .map(|l| (l.position[0], l.position[1]))
        .chain(data.estimate.iter().chain(&data.ground_truth).chain(&data.odometry).map(|p| (p.x, p.y)))
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in points {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        return (-1.0..1.0, -1.0..1.0);
    }
    let margin = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    (x0 - margin..x1 + margin, y0 - margin..y1 + margin)
}

/// `bounds` widened along one axis so a metre is as long both ways in a `w` x `h` pixel plot.
fn equal_scale(
    (xs, ys): (std::ops::Range<f64>, std::ops::Range<f64>),
    w: f64,
    h: f64,
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (dx, dy) = (xs.end - xs.start, ys.end - ys.start);
    let scale = (dx / w).max(dy / h);
    let (cx, cy) = (0.5 * (xs.start + xs.end), 0.5 * (ys.start + ys.end));
    let (hx, hy) = (0.5 * scale * w, 0.5 * scale * h);
    (cx - hx..cx + hx, cy - hy..cy + hy)
}

fn draw_map<'a>(
    area: &Area<'a>,
    title: &str,
    map: &SemanticMap,
    data: &SummaryBuilder,
    bounds: (std::ops::Range<f64>, std::ops::Range<f64>),
) -> DrawResult<'a> {
    let (w, h) = area.dim_in_pixel();
    // Caption, margins and label areas (see below) taken off the plotting area.
    let (xs, ys) = equal_scale(bounds, (w as f64 - 72.0).max(1.0), (h as f64 - 92.0).max(1.0));
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(xs, ys)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").label_style((FONT, 14)).draw()?;
    for (k, class) in map.classes().iter().enumerate() {
        let [r, g, b, _] = class_color(k);
        let c = RGBColor(r, g, b);
        chart
            .draw_series(
                map.landmarks()
                    .iter()
                    .filter(|l| l.class.0 == k)
                    .map(|l| Circle::new((l.position[0], l.position[1]), 4, c.filled())),
            )?
            .label(class.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
    }
    for (name, color, path) in [
        ("odometry", ODOMETRY, &data.odometry),
        ("lidar (AMCL)", GROUND_TRUTH, &data.ground_truth),
        ("semantic estimate", ESTIMATE, &data.estimate),
    ] {
        chart
            .draw_series(LineSeries::new(path.iter().map(|p| (p.x, p.y)), color.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Errors over time on a log scale (the global search's metres and the tracking's centimetres both show), floored at `floor`.
fn draw_errors<'a>(area: &Area<'a>, what: &str, unit: &str, floor: f64, points: &[(f64, f64)]) -> DrawResult<'a> {
    let t_max = points.iter().map(|p| p.0).fold(1.0, f64::max);
    let y_max = points.iter().map(|p| p.1).filter(|v| v.is_finite()).fold(10.0 * floor, f64::max) * 1.5;
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{what} of the semantic estimate against lidar"), (FONT, 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..t_max, (floor..y_max).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(format!("{what} ({unit}, log scale)"))
        .label_style((FONT, 14))
        .draw()?;
    chart.draw_series(LineSeries::new(points.iter().map(|&(t, v)| (t, v.max(floor))), ESTIMATE.stroke_width(2)))?;
    Ok(())
}

/// One chart of [`write_lines_png`]: named series of `(x, y)` points.
pub struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<(String, Vec<(f64, f64)>)>,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(40, 120, 255),
    RGBColor(230, 80, 30),
    RGBColor(30, 170, 80),
    RGBColor(150, 80, 200),
    RGBColor(200, 160, 0),
    RGBColor(90, 90, 90),
];

/// Panels stacked vertically in a 1200-pixel wide PNG (evaluation figures).
pub fn write_lines_png(path: &Path, panels: &[Panel]) -> Result<(), PlotError> {
    register_font();
    let fail = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let root = BitMapBackend::new(path, (1200, 450 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    for (panel, area) in panels.iter().zip(root.split_evenly((panels.len().max(1), 1))) {
        draw_panel(&area, panel).map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))
}

fn draw_panel<'a>(area: &Area<'a>, p: &Panel) -> DrawResult<'a> {
    let points = || p.series.iter().flat_map(|(_, s)| s.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
    let positive = |v: f64, log: bool| !log || v > 0.0;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in points().filter(|(x, y)| positive(*x, p.log_x) && positive(*y, p.log_y)) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (1.0, 2.0, 1.0, 2.0);
    }
    let pad = |lo: f64, hi: f64, log: bool| {
        if log { (lo / 1.3, hi * 1.3) } else { (lo.min(0.0), hi + 0.05 * (hi - lo).max(1e-9)) }
    };
    let ((x0, x1), (y0, y1)) = (pad(x0, x1, p.log_x), pad(y0, y1, p.log_y));
    let mut builder = ChartBuilder::on(area);
    builder.caption(&p.title, (FONT, 20)).margin(12).x_label_area_size(36).y_label_area_size(64);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(p.x_desc.as_str())
                .y_desc(p.y_desc.as_str())
                .label_style((FONT, 14))
                .draw()?;
            for (k, (name, s)) in p.series.iter().enumerate() {
                let color = PALETTE[k % PALETTE.len()];
                let keep: Vec<(f64, f64)> =
                    s.iter().copied().filter(|(x, y)| positive(*x, p.log_x) && positive(*y, p.log_y)).collect();
                chart
                    .draw_series(LineSeries::new(keep.iter().copied(), color.stroke_width(2)))?
                    .label(name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
                // Markers only where there are few points (a scaling curve, not Fig. 6's 462 iterations).
                if keep.len() <= 50 {
                    chart.draw_series(keep.iter().map(|&(x, y)| Circle::new((x, y), 3, color.filled())))?;
                }
            }
            chart
                .configure_series_labels()
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }};
    }
    match (p.log_x, p.log_y) {
        (false, false) => draw!(builder.build_cartesian_2d(x0..x1, y0..y1)?),
        (true, false) => draw!(builder.build_cartesian_2d((x0..x1).log_scale(), y0..y1)?),
        (false, true) => draw!(builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?),
        (true, true) => draw!(builder.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?),
    }
    Ok(())
}

/// The learned observation model (`semloc calibrate --plot`): on the left
/// the score densities `p_s(s | detected, true)`, as in the paper's Fig. 7;
/// on the right eq. (2)'s detection probability against distance, fitted,
/// beside the observed rate (expected detections per object in view).
pub fn write_calibration_png(
    path: &Path,
    title: &str,
    params: &crate::model::SensorModelParams,
    report: &crate::calibrate::CalibrationReport,
) -> Result<(), PlotError> {
    register_font();
    let fail = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let classes = &params.classes;
    let [s0, s1] = params.observation.score_range;
    let scores = match &params.observation.score {
        crate::model::ScoreModel::Tabulated(t) => t
            .densities
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let step = (s1 - s0) / (v.len() - 1) as f64;
                let name = format!("detected {}, true {}", classes[k / t.classes], classes[k % t.classes]);
                (name, v.iter().enumerate().map(|(n, d)| (s0 + n as f64 * step, *d)).collect())
            })
            .collect(),
        _ => Vec::new(),
    };
    let d = &params.detection;
    let fitted = (0..=200)
        .map(|n| {
            let r = d.max_range_m * n as f64 / 200.0;
            (r, d.p_d0 * (-r * r / (d.sigma_d_m * d.sigma_d_m)).exp())
        })
        .collect();
    let observed = report
        .detection_curve
        .iter()
        .filter(|b| b.objects > 0)
        .map(|b| (0.5 * (b.from_m + b.to_m), b.detected / b.objects as f64))
        .collect();
    let panels = [
        Panel {
            title: "score densities p_s(s | detected, true) (Fig. 7)".into(),
            x_desc: "detection score".into(),
            y_desc: "density".into(),
            log_x: false,
            log_y: false,
            series: scores,
        },
        Panel {
            title: format!("detection probability (eq. 2): p_d0 {:.3}, sigma_d {:.2} m", d.p_d0, d.sigma_d_m),
            x_desc: "distance to the object (m)".into(),
            y_desc: "probability of a detection".into(),
            log_x: false,
            log_y: false,
            series: vec![
                ("fitted".into(), fitted),
                ("observed (expected detections per object in view)".into(), observed),
            ],
        },
    ];
    let root = BitMapBackend::new(path, (1600, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let (head, body) = root.split_vertically(40);
    head.titled(title, (FONT, 22)).map_err(|e| fail(&e))?;
    for (panel, area) in panels.iter().zip(body.split_evenly((1, 2))) {
        draw_panel(&area, panel).map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))
}

/// A bar chart per panel over named items (`semloc batch`'s report.png):
/// `series` are (legend, one value per label, `None` drawn as no bar),
/// side by side for each label.
pub struct Bars {
    pub title: String,
    pub y_desc: String,
    pub series: Vec<(String, Vec<Option<f64>>)>,
}

/// `panels` of bars over `labels`, stacked vertically, into a PNG at `path`.
pub fn write_bars_png(path: &Path, labels: &[String], panels: &[Bars]) -> Result<(), PlotError> {
    register_font();
    let fail = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let width = (200 + 90 * labels.len().max(1)).clamp(800, 4000) as u32;
    let root = BitMapBackend::new(path, (width, 420 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    for (panel, area) in panels.iter().zip(root.split_evenly((panels.len().max(1), 1))) {
        draw_bars(&area, labels, panel).map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))
}

fn draw_bars<'a>(area: &Area<'a>, labels: &[String], p: &Bars) -> DrawResult<'a> {
    let top =
        p.series.iter().flat_map(|(_, v)| v.iter().flatten()).copied().filter(|v| v.is_finite()).fold(0.0f64, f64::max);
    // Headroom above the tallest bar for the legend in the upper right.
    let top = if top > 0.0 { top * 1.4 } else { 1.0 };
    let n = labels.len().max(1) as u32;
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 20))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d((0u32..n - 1).into_segmented(), 0.0..top)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(labels.len().max(1))
        .x_label_formatter(&|v| match v {
            SegmentValue::CenterOf(k) => labels.get(*k as usize).cloned().unwrap_or_default(),
            _ => String::new(),
        })
        .y_desc(p.y_desc.as_str())
        .label_style((FONT, 14))
        .draw()?;
    // Side by side within each label's segment: pixel margins from the segment's width.
    let (w, _) = area.dim_in_pixel();
    let segment = (w.saturating_sub(100) / n).max(4);
    let groups = p.series.len().max(1) as u32;
    let bar = (segment * 8 / 10 / groups).max(1);
    for (s, (name, values)) in p.series.iter().enumerate() {
        let color = PALETTE[s % PALETTE.len()];
        let left = segment / 10 + s as u32 * bar;
        let right = segment.saturating_sub(left + bar);
        let bars = values.iter().enumerate().filter_map(|(k, v)| {
            let v = (*v)?;
            v.is_finite().then(|| {
                let mut r = Rectangle::new(
                    [(SegmentValue::Exact(k as u32), 0.0), (SegmentValue::Exact(k as u32 + 1), v.max(0.0))],
                    color.filled(),
                );
                r.set_margin(0, 0, left, right);
                r
            })
        });
        chart
            .draw_series(bars)?
            .label(name.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// What `semloc map --plot` draws: the detection rays, the built landmarks
/// with their 95 % ellipses, the path, and the true map when given.
pub struct MappingPlot<'a> {
    pub classes: &'a [String],
    /// Robot positions in order (ground truth), one path per run.
    pub paths: Vec<Vec<[f64; 2]>>,
    /// Rays: from, to, detected class, whether a landmark explains it.
    pub rays: Vec<([f64; 2], [f64; 2], usize, bool)>,
    /// Built landmarks: class, position, covariance (m^2).
    pub landmarks: Vec<(usize, [f64; 2], [[f64; 2]; 2])>,
    pub truth: Option<&'a SemanticMap>,
}

/// Draws `plot` into a PNG at `path` (1600 pixels wide, a metre as long both ways).
pub fn write_mapping_png(path: &Path, title: &str, plot: &MappingPlot) -> Result<(), PlotError> {
    register_font();
    let fail = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let points = plot
        .paths
        .iter()
        .flatten()
        .chain(plot.landmarks.iter().map(|l| &l.1))
        .copied()
        .chain(plot.truth.into_iter().flat_map(|m| m.landmarks().iter().map(|l| l.position)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for [x, y] in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let margin = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    let aspect = ((x1 - x0) + 2.0 * margin) / ((y1 - y0) + 2.0 * margin);
    let (width, height) = (1600u32, (1600.0 / aspect).clamp(500.0, 1400.0) as u32);
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let draw = || -> DrawResult<'_> {
        let (xs, ys) = equal_scale(
            (x0 - margin..x1 + margin, y0 - margin..y1 + margin),
            (width as f64 - 72.0).max(1.0),
            (height as f64 - 92.0).max(1.0),
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(xs, ys)?;
        chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").label_style((FONT, 14)).draw()?;
        let rgb = |k: usize| {
            let [r, g, b, _] = class_color(k);
            RGBColor(r, g, b)
        };
        chart
            .draw_series(plot.rays.iter().filter(|r| !r.3).map(|r| {
                PathElement::new(vec![(r.0[0], r.0[1]), (r.1[0], r.1[1])], RGBColor(160, 160, 160).mix(0.15))
            }))?
            .label("detection ray (clutter)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(160, 160, 160)));
        for (k, class) in plot.classes.iter().enumerate() {
            let c = rgb(k);
            chart
                .draw_series(
                    plot.rays
                        .iter()
                        .filter(|r| r.3 && r.2 == k)
                        .map(move |r| PathElement::new(vec![(r.0[0], r.0[1]), (r.1[0], r.1[1])], c.mix(0.12))),
                )?
                .label(format!("detection ray ({class}, explained)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
        for (k, path) in plot.paths.iter().enumerate() {
            let [r, g, b, _] = crate::palette::run_color(k);
            let c = RGBColor(r, g, b);
            let label = if plot.paths.len() == 1 {
                "ground-truth path".to_string()
            } else {
                format!("run {}: ground-truth path", k + 1)
            };
            chart
                .draw_series(LineSeries::new(path.iter().map(|p| (p[0], p[1])), c.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        if let Some(truth) = plot.truth {
            chart
                .draw_series(
                    truth
                        .landmarks()
                        .iter()
                        .map(|l| Cross::new((l.position[0], l.position[1]), 6, BLACK.stroke_width(2))),
                )?
                .label("true map")
                .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
        }
        for (k, class) in plot.classes.iter().enumerate() {
            let c = rgb(k);
            let mine: Vec<&_> = plot.landmarks.iter().filter(|l| l.0 == k).collect();
            chart.draw_series(mine.iter().map(|l| PathElement::new(ellipse_95(l.1, l.2), c.stroke_width(2))))?;
            chart
                .draw_series(mine.iter().map(|l| Circle::new((l.1[0], l.1[1]), 4, c.filled())))?
                .label(format!("built {class} (95 % ellipse)"))
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    };
    draw().map_err(|e| fail(&e))?;
    root.present().map_err(|e| fail(&e))
}

/// The 95 % ellipse of a 2-D Gaussian, as a closed outline.
fn ellipse_95(centre: [f64; 2], cov: [[f64; 2]; 2]) -> Vec<(f64, f64)> {
    crate::geometry::ellipse_outline(centre, cov, crate::geometry::ELLIPSE_95_SIGMAS)
        .into_iter()
        .map(|[x, y]| (x, y))
        .collect()
}
