//! `semloc calibrate RECORDING --map MAP`: learns the observation model
//! (`calibrate`, by EM over the association marginals) from a recording's
//! detections at its ground-truth (lidar AMCL) poses, and writes it as the
//! configuration `semloc replay --config` reads, with a summary of sample
//! counts and 95 % intervals; `--plot` draws the learned score densities
//! (like the paper's Fig. 7) and the detection probability against distance.
//!
//! `--config` supplies what is known: classes, camera (yaw; range unless
//! `--estimate-range-m`; the angle of view, else the recording's
//! `CameraInfo`'s, else estimated from the bearings), score range, topics,
//! robot. Its sensor values are EM's starting point. The
//! recording's own `semloc` metadata is not read: for a simulated recording
//! it holds the answer.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;

use semloc::calibrate::{CalibrationParams, CalibrationReport, PairedFrames, calibrate, pair_with_ground_truth};
use semloc::io::config::{Config, ConfigFile, ScoreSection, TabulatedSection};
use semloc::io::faults::{DetectionLimits, reason_summary};
use semloc::io::recording::{ReadOptions, Recording};
use semloc::model::SensorModel;
use semloc::replay::input::Role;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP recording (detections and ground-truth poses).
    pub recording: PathBuf,
    /// Semantic map of the place it was recorded in (JSON).
    #[arg(long)]
    pub map: PathBuf,
    /// What is known (classes, camera, topics, robot) and EM's starting point (default: the defaults for the map's classes).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The configuration to write.
    #[arg(long, default_value = "sensor.json")]
    pub output: PathBuf,
    /// Draw the learned score densities and detection probability into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the calibration report (counts, estimates, intervals) as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Estimate the detection range in LO,HI metres by profile likelihood (default: the configuration's range, taken as given).
    #[arg(long, value_delimiter = ',', num_args = 1)]
    pub estimate_range_m: Vec<f64>,
    /// Bootstrap resamples for the 95 % intervals (0: none).
    #[arg(long, default_value_t = 200)]
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Largest time (s) between a frame and a ground-truth pose used for it.
    #[arg(long, default_value_t = 0.5)]
    pub ground_truth_tolerance_s: f64,
    #[command(flatten)]
    pub topics: super::topics::TopicArgs,
}

/// The report with what the reader saw.
#[derive(Debug, Serialize)]
struct Summary<'a> {
    recording: String,
    map: String,
    output: String,
    /// Where the angle of view came from: configuration, camera_info or estimated.
    fov_from: &'static str,
    fov_deg: f64,
    range_m: f64,
    frames_without_ground_truth: usize,
    unknown_class_detections: BTreeMap<String, u64>,
    #[serde(flatten)]
    calibration: &'a CalibrationReport,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    let estimate_range_m = match args.estimate_range_m[..] {
        [] => None,
        [lo, hi] if lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo => Some([lo, hi]),
        _ => bail!("--estimate-range-m {:?}: expected LO,HI in metres with 0 < LO <= HI", args.estimate_range_m),
    };
    let map = semloc::io::map::read_map(&args.map)?;
    let file = match &args.config {
        Some(path) => ConfigFile::read(path)?,
        None => ConfigFile { classes: Some(map.classes().to_vec()), ..ConfigFile::default() },
    };
    let source = args.config.clone().unwrap_or_else(|| PathBuf::from("(defaults)"));
    let config = file.resolve(&source)?;
    if map.classes() != config.sensor.classes() {
        bail!(
            "{}: the map's classes {:?} differ from the configuration's {:?} ({}); use a map and a configuration of the same detector",
            args.map.display(),
            map.classes(),
            config.sensor.classes(),
            source.display()
        );
    }
    let PairedFrames { frames, without_ground_truth, unknown_class_detections: unknown, camera } = read_paired(
        &args.recording,
        &config,
        file.camera.fov_deg.is_some(),
        &args.topics,
        args.ground_truth_tolerance_s,
        "calibrate",
        ("the map", map.classes()),
    )?;
    let model = &config.sensor;
    // The angle of view: the configuration's, else the camera calibration's, else estimated.
    let mut initial = model.params().clone();
    let fov_from = match (file.camera.fov_deg, camera) {
        (Some(_), _) => "configuration",
        (None, Some(c)) => {
            initial.detection.fov_rad = c.fov_rad();
            "camera_info"
        }
        (None, None) => "estimated from the bearings",
    };
    let params = CalibrationParams {
        bootstrap: args.bootstrap,
        seed: args.seed,
        estimate_fov: fov_from.starts_with("estimated"),
        estimate_range_m,
        ..CalibrationParams::default()
    };
    let fitted = calibrate(&initial, &map, &frames, &params).with_context(|| {
        format!(
            "{}: cannot calibrate from {} frames with ground truth ({without_ground_truth} frames had none within {} s)",
            args.recording.display(),
            frames.len(),
            args.ground_truth_tolerance_s
        )
    })?;
    let sensor = SensorModel::new(fitted.params.clone()).context("the fitted model")?;
    let mut written = ConfigFile::describe(&Config { sensor, ..config.clone() });
    if let Some(ScoreSection::Tabulated { densities }) = &mut written.observation.score {
        annotate(densities, &fitted.report);
    }
    std::fs::write(&args.output, written.to_json() + "\n")
        .with_context(|| format!("{}: cannot write the configuration", args.output.display()))?;
    let summary = Summary {
        recording: args.recording.display().to_string(),
        map: args.map.display().to_string(),
        output: args.output.display().to_string(),
        fov_from,
        fov_deg: fitted.params.detection.fov_rad.to_degrees(),
        range_m: fitted.params.detection.max_range_m,
        frames_without_ground_truth: without_ground_truth,
        unknown_class_detections: unknown,
        calibration: &fitted.report,
    };
    write!(out, "{}", table(&summary))?;
    if let Some(path) = &args.summary {
        let text = serde_json::to_string_pretty(&summary).expect("plain data serialises");
        std::fs::write(path, text + "\n").with_context(|| format!("{}: cannot write the summary", path.display()))?;
    }
    if let Some(path) = &args.plot {
        let title = format!("{}: learned observation model", args.recording.display());
        semloc::report::plot::write_calibration_png(path, &title, &fitted.params, &fitted.report)?;
    }
    Ok(())
}

/// Reads `recording`'s detection frames (in stamp order) and pairs each
/// with the ground truth interpolated to its time within `tolerance_s`
/// (`calibrate::pair_with_ground_truth`), for `semloc calibrate` and
/// `semloc map`. Detections outside the image, of unknown classes or with
/// scores outside the range are skipped by the reader and counted (the
/// angle of view limits them only when the configuration sets it,
/// `fov_given`); the skips are reported on stderr by `command`. No ground
/// truth or detection topic is an error naming it, and so is a recording
/// whose every detection is of a class not in `classes` (what has them, and their names).
pub fn read_paired(
    recording: &Path,
    config: &Config,
    fov_given: bool,
    topic_args: &super::topics::TopicArgs,
    tolerance_s: f64,
    command: &str,
    classes: (&str, &[String]),
) -> anyhow::Result<PairedFrames> {
    if !(tolerance_s.is_finite() && tolerance_s >= 0.0) {
        bail!("--ground-truth-tolerance-s {tolerance_s}: expected seconds >= 0");
    }
    let mut topics = config.topics.clone();
    topics.extend(topic_args.overrides());
    let model = &config.sensor;
    let mut limits = DetectionLimits::of(model);
    if !fov_given {
        limits.half_fov_rad = std::f64::consts::PI;
    }
    let options = ReadOptions {
        topics,
        wheel_joints: Some(config.wheel_joints.clone()),
        limits: Some(limits),
        max_stamp_offset_ns: config.max_stamp_offset_ns,
        ..ReadOptions::default()
    };
    let mut file = Recording::open(recording, &options)?;
    file.require(&[Role::Detections, Role::GroundTruth])?;
    let probe = file.probe(200_000)?;
    file.set_checks(options.limits.clone(), probe.clock_offsets_ns);
    let tolerance_ns = (tolerance_s * 1e9).round() as i64;
    let mut paired = pair_with_ground_truth(file.inputs_by_stamp(config.reorder_window_ns)?, model, tolerance_ns)?;
    let skips = file.skips();
    for (class, n) in &skips.borrow().unknown_classes {
        *paired.unknown_class_detections.entry(class.clone()).or_default() += n;
    }
    for (what, benign) in [("skipped (broken)", false), ("not used", true)] {
        let lines: Vec<String> = skips
            .borrow()
            .topics
            .iter()
            .map(|(topic, t)| (topic, if benign { &t.benign_reasons } else { &t.reasons }))
            .filter(|(_, r)| !r.is_empty())
            .map(|(topic, r)| format!("{topic}: {}", reason_summary(r)))
            .collect();
        if !lines.is_empty() {
            eprintln!("semloc {command}: {what} {}", lines.join("; "));
        }
    }
    if paired.frames.iter().all(|f| f.detections.is_empty()) && !paired.unknown_class_detections.is_empty() {
        bail!(
            "{}: every detection is of a class not in {} ({:?}; it has {:?}): use a map and a configuration of the place and detector recorded",
            recording.display(),
            classes.0,
            paired.unknown_class_detections.keys().collect::<Vec<_>>(),
            classes.1
        );
    }
    Ok(paired)
}

/// Puts each score density's provenance beside its values.
fn annotate(densities: &mut [TabulatedSection], report: &CalibrationReport) {
    for d in densities {
        if let Some(p) = report.scores.iter().find(|p| p.detected == d.detected && p.truth == d.truth) {
            d.effective_samples = Some((p.effective_samples * 10.0).round() / 10.0);
            d.bandwidth = p.bandwidth;
            d.fallback = p.fallback.clone();
        }
    }
}

fn table(s: &Summary) -> String {
    let r = s.calibration;
    let mut t = String::new();
    let mut line = |l: String| {
        t.push_str(&l);
        t.push('\n');
    };
    line(format!("calibration from {} (map {})", s.recording, s.map));
    line(format!(
        "  frames            {} with ground truth ({} without, {} left out), {} detections, {} objects in view",
        r.frames, s.frames_without_ground_truth, r.frames_skipped, r.detections, r.objects_in_view
    ));
    line(format!("  camera            angle of view {:.2} deg ({}), range {} m", s.fov_deg, s.fov_from, s.range_m));
    line(format!(
        "  associations      {:.1} detections from objects, {:.1} clutter (expected); {:.2} nats gained per explained detection over all clutter",
        r.expected_matched, r.expected_clutter, r.gain_per_explained_detection
    ));
    line(format!(
        "  EM                {} iterations, {}, log-likelihood {:.1}",
        r.iterations,
        if r.converged { "converged" } else { "NOT converged" },
        r.log_likelihood
    ));
    line(format!("  estimates         value   95 % interval ({} bootstrap resamples of the frames)", r.bootstrap));
    for e in r.estimates.iter().chain(&r.bearing_per_class) {
        let ci = e.ci95.map_or(String::new(), |[lo, hi]| format!("[{lo:.4}, {hi:.4}]"));
        line(format!("    {:<28} {:>9.4} {:<9} {ci}", e.name, e.value, e.unit));
    }
    for p in &r.scores {
        let how = match (&p.fallback, p.bandwidth) {
            (Some(f), _) => f.clone(),
            (None, Some(h)) => format!("kernel density, bandwidth {h:.4}"),
            (None, None) => String::new(),
        };
        line(format!(
            "    score (detected {}, true {}): {:.1} effective samples, {how}",
            p.detected, p.truth, p.effective_samples
        ));
    }
    for (class, n) in &s.unknown_class_detections {
        line(format!("  warning: {n} detections of class {class:?} (not in the map) left out"));
    }
    for w in &r.warnings {
        line(format!("  warning: {w}"));
    }
    line(format!("wrote {} (use it with `semloc replay --config {}`)", s.output, s.output));
    t
}
