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
use std::path::PathBuf;

use anyhow::{Context, bail};
use serde::Serialize;

use semloc::calibrate::{CalibrationParams, CalibrationReport, PairedFrames, calibrate};
use semloc::io::config::{Config, ConfigFile, ScoreSection, TabulatedSection};
use semloc::model::SensorModel;

use super::paired::{fail_if_skipped_too_much, read_paired};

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
    #[command(flatten)]
    pub truth: super::paired::TruthArgs,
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
    /// Where the ground truth, the angle of view and the camera mount came from.
    sources: Vec<String>,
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
    let read = read_paired(&args.recording, &config, &args.truth, "calibrate", ("the map", map.classes()))?;
    // The angle of view: the configuration's, else the camera calibration's (the setup's), else estimated.
    let fov_from = if read.fov_from == "none" { "estimated from the bearings" } else { read.fov_from };
    let PairedFrames { frames, without_ground_truth, unknown_class_detections: unknown, .. } = &read.paired;
    let (frames, without_ground_truth) = (frames.as_slice(), *without_ground_truth);
    // The sensor as the recording sets it up: the angle of view from CameraInfo, the camera mount from /tf_static.
    let initial = read.setup.sensor.params().clone();
    let params = CalibrationParams {
        bootstrap: args.bootstrap,
        seed: args.seed,
        estimate_fov: fov_from.starts_with("estimated"),
        estimate_range_m,
        ..CalibrationParams::default()
    };
    let fitted = calibrate(&initial, &map, frames, &params).with_context(|| {
        format!(
            "{}: cannot calibrate from {} frames with ground truth ({without_ground_truth} frames had none within {} s)",
            args.recording.display(),
            frames.len(),
            args.truth.ground_truth_tolerance_s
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
        unknown_class_detections: unknown.clone(),
        sources: read.sources.clone(),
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
    fail_if_skipped_too_much(&read)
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
