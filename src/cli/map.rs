//! `semloc map RECORDING`: builds the semantic map (`mapping::build_map`,
//! EM over the association marginals of eq. (8)) from a recording's
//! detections at its ground-truth (lidar AMCL or TF) poses and writes it in
//! the `maps/` format, each landmark with its position covariance and
//! detection count (optional fields replay ignores); `bounds` from the
//! trajectory padded by the sensor range, `free_space` (optional) the path
//! swept by `--free-space-radius-m`. `--prior-map` starts from an existing
//! map and reports what was added, moved and is missing; `--plot` and
//! `--rrd` show the rays and the landmarks.
//!
//! The sensor model comes from `--config` (e.g. what `semloc calibrate`
//! wrote), else the recording's `semloc` metadata (a simulation's), else
//! the defaults for the classes of `--prior-map` or `--true-map`. When it
//! is not known, `--calibrate` alternates: map with the defaults, calibrate
//! the sensor against that map, map again (docs/mapping.md).

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;

use semloc::calibrate::{CalibrationFrame, CalibrationParams};
use semloc::io::config::{Config, ConfigFile};
use semloc::io::map::{LandmarkExtras, map_to_json_with};
use semloc::io::mcap_file::McapFile;
use semloc::map::SemanticMap;
use semloc::mapping::score::{MATCH_RADIUS_M, score_map};
use semloc::mapping::{Change, ChangeEvidence, MappingParams, MappingResult, area, build_map};
use semloc::model::SensorModel;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP recordings (detections and ground-truth poses): one map from all of them, each run with its own
    /// ground truth in the same map frame.
    #[arg(required = true, num_args = 1..)]
    pub recordings: Vec<PathBuf>,
    /// The sensor (classes, camera, observation model; what `semloc calibrate` writes). Default: the recording's semloc metadata, else the defaults for the classes of --prior-map or --true-map.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The map to write (JSON, the maps/ format).
    #[arg(long, default_value = "map.json")]
    pub output: PathBuf,
    /// Draw the rays, the built landmarks with 95 % ellipses (and the true map when given) into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the mapping frame by frame (rays, landmarks appearing) and EM round by round (candidates, landmarks) to this .rrd.
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// An existing map to start from: report the objects added, moved (more than 0.5 m) and missing, and write the updated map.
    #[arg(long)]
    pub prior_map: Option<PathBuf>,
    /// The true map, when known (a simulation): drawn in the plot and the .rrd, and the built map scored against it.
    #[arg(long)]
    pub true_map: Option<PathBuf>,
    /// Leave out built landmarks explaining fewer expected detections than this.
    #[arg(long, default_value_t = MappingParams::default().min_detections)]
    pub min_detections: f64,
    /// Leave out built landmarks placed less precisely than this (m, sd along the covariance's major axis).
    #[arg(long, default_value_t = MappingParams::default().max_position_sd_m)]
    pub max_position_sd_m: f64,
    /// Also declare the free space: the ground-truth path swept by this radius (m).
    #[arg(long)]
    pub free_space_radius_m: Option<f64>,
    /// Nats a landmark must explain to exist (default: BIC, ln of the number of detections).
    #[arg(long)]
    pub penalty_nats: Option<f64>,
    /// The sensor is not known: map with the configuration, calibrate it against that map (`semloc calibrate`), map again; write the calibrated sensor here.
    #[arg(long)]
    pub calibrate: Option<PathBuf>,
    /// Write a summary (counts, landmarks, changes, score) as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub truth: super::paired::TruthArgs,
}

/// What `--summary` writes.
#[derive(Debug, Serialize)]
struct Summary<'a> {
    /// The first run's recording (`runs` lists them all).
    recording: String,
    runs: Vec<SummaryRun>,
    output: String,
    config_from: String,
    /// Where the ground truth, the angle of view and the camera mount came from.
    sources: Vec<String>,
    frames: usize,
    frames_without_ground_truth: usize,
    frames_skipped: usize,
    detections: usize,
    unknown_class_detections: &'a BTreeMap<String, u64>,
    expected_matched: f64,
    expected_clutter: f64,
    rounds: usize,
    converged: bool,
    penalty_nats: f64,
    seconds: f64,
    landmarks: Vec<SummaryLandmark>,
    /// Built landmarks left out: too few detections or too imprecise.
    dropped: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    changes: Option<Vec<SummaryChange>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    unobserved_prior: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    against_true_map: Option<semloc::mapping::score::MapScore>,
}

/// One run's part in the map.
#[derive(Debug, Serialize)]
struct SummaryRun {
    recording: String,
    frames: usize,
    frames_without_ground_truth: usize,
    detections: usize,
    /// Its detections whose most likely source is a built landmark.
    explained_detections: usize,
    /// Built landmarks it gave at least one detection.
    landmarks_seen: usize,
    /// Where its ground truth, angle of view and camera mount came from.
    sources: Vec<String>,
}

#[derive(Debug, Serialize)]
struct SummaryLandmark {
    id: u32,
    class: String,
    x: f64,
    y: f64,
    detections: f64,
    /// Position sd along the covariance's major axis (m).
    sd_m: f64,
    /// Detections each run gave it (most likely source), in `runs` order.
    per_run: Vec<usize>,
}

#[derive(Debug, Serialize)]
struct SummaryChange {
    change: &'static str,
    id: u32,
    class: String,
    /// Where a moved landmark was.
    #[serde(skip_serializing_if = "Option::is_none")]
    from: Option<[f64; 2]>,
    /// Where it is (a missing one: where it was).
    to: [f64; 2],
    /// How much better the frames that see the place fit eq. (8) with the change than without it (nats).
    nats: f64,
    /// Detections the landmark explains (added, moved), or that its place was expected to give (missing).
    detections: f64,
    /// The runs that detected its landmark (added, moved), or whose frames should have (missing): their recordings.
    seen_by: Vec<String>,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    if let Some(r) = args.free_space_radius_m
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--free-space-radius-m {r}: expected a radius > 0 (metres)");
    }
    let prior = args.prior_map.as_deref().map(semloc::io::map::read_map).transpose()?;
    let truth = args.true_map.as_deref().map(semloc::io::map::read_map).transpose()?;
    let classes: Option<Vec<String>> = prior.as_ref().or(truth.as_ref()).map(|m| m.classes().to_vec());
    let (config, config_from) = load_sensor(args, classes.as_deref())?;
    for (flag, m) in [("--prior-map", &prior), ("--true-map", &truth)] {
        if let Some(m) = m
            && m.classes() != config.sensor.classes()
        {
            bail!(
                "{flag}: the map's classes {:?} differ from the sensor's {:?} ({config_from})",
                m.classes(),
                config.sensor.classes()
            );
        }
    }
    let params = MappingParams {
        min_detections: args.min_detections,
        max_position_sd_m: args.max_position_sd_m,
        penalty_nats: args.penalty_nats,
        ..MappingParams::default()
    };
    params.validate().context("--min-detections, --max-position-sd-m or --penalty-nats")?;
    let classes_from = if args.config.is_some() { "the configuration" } else { "the sensor's classes" };
    let runs = read_runs(args, &config, classes_from)?;
    let read = &runs[0].read;
    // The sensor as the recordings set it up: the angle of view from CameraInfo, the camera mount from /tf_static.
    let config = Config { sensor: read.setup.sensor.clone(), ..config };
    let frames: Vec<CalibrationFrame> = runs.iter().flat_map(|r| r.frames.iter().cloned()).collect();
    let run_of_frame: Vec<usize> =
        runs.iter().enumerate().flat_map(|(k, r)| std::iter::repeat_n(k, r.frames.len())).collect();
    let without_ground_truth: usize = runs.iter().map(|r| r.read.paired.without_ground_truth).sum();
    let mut unknown: BTreeMap<String, u64> = BTreeMap::new();
    for r in &runs {
        for (class, n) in &r.read.paired.unknown_class_detections {
            *unknown.entry(class.clone()).or_default() += n;
        }
    }
    for (class, n) in &unknown {
        eprintln!("semloc map: warning: {n} detections of class {class:?} (not in the configuration) left out");
    }
    let name = recordings_name(&args.recordings);
    let started = std::time::Instant::now();
    let mut model = config.sensor.clone();
    let mut result = map_with_progress(&model, &frames, prior.as_ref(), &params, args.quiet, &name)?;
    if let Some(path) = &args.calibrate {
        model = calibrate_against(&model, &result, &frames, &name)?;
        result = map_with_progress(&model, &frames, prior.as_ref(), &params, args.quiet, &name)?;
        let written = ConfigFile::describe(&Config { sensor: model.clone(), ..config.clone() });
        super::write_text(path, &(written.to_json() + "\n"))?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let bounds = area::bounds_of(frames.iter().map(|f| [f.pose.x, f.pose.y]), model.params().detection.max_range_m);
    // Each run's path swept on its own (the end of one and the start of the next are not joined).
    let free_space = args.free_space_radius_m.map_or_else(Vec::new, |radius| {
        runs.iter()
            .flat_map(|run| {
                area::swept_path(&run.frames.iter().map(|f| [f.pose.x, f.pose.y]).collect::<Vec<_>>(), radius)
            })
            .collect()
    });
    let map = result.to_map(model.classes(), Some(bounds), free_space).context("the built map")?;
    let extras: Vec<LandmarkExtras> =
        result.landmarks.iter().map(|l| LandmarkExtras { detections: l.detections }).collect();
    super::write_text(&args.output, &(map_to_json_with(&map, Some(&extras)) + "\n"))?;
    let score = match &truth {
        Some(t) => {
            let counts = semloc::mapping::explained_detections(&model, &frames, t.landmarks()).context("--true-map")?;
            let eligible = |l: &semloc::map::Landmark| {
                t.landmarks().iter().position(|x| x.id == l.id).is_some_and(|k| counts[k] >= 5.0)
            };
            Some(score_map(map.landmarks(), t.landmarks(), eligible, MATCH_RADIUS_M))
        }
        None => None,
    };
    let names = model.classes();
    let per_run = result.detections_per_run(&run_of_frame, runs.len());
    // The runs that detected a change's landmark (added, moved), or whose frames should have (missing).
    let seen_by = |c: &Change, frames: &[usize]| -> Vec<String> {
        let mut k: Vec<usize> = match c {
            Change::Added { id, .. } | Change::Moved { id, .. } => result
                .landmarks
                .iter()
                .position(|l| l.landmark.id == *id)
                .map_or_else(Vec::new, |i| (0..runs.len()).filter(|&k| per_run[i][k] > 0).collect()),
            Change::Missing { .. } => frames.iter().filter_map(|&f| run_of_frame.get(f).copied()).collect(),
        };
        k.dedup();
        k.iter().map(|&k| args.recordings[k].display().to_string()).collect()
    };
    let summary = Summary {
        recording: args.recordings[0].display().to_string(),
        runs: runs
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let first = run_of_frame.iter().position(|&x| x == k).unwrap_or(0);
                let assoc = &result.associations[first..first + r.frames.len()];
                SummaryRun {
                    recording: r.recording.display().to_string(),
                    frames: r.frames.len(),
                    frames_without_ground_truth: r.read.paired.without_ground_truth,
                    detections: r.frames.iter().map(|f| f.detections.len()).sum(),
                    explained_detections: assoc.iter().flatten().flatten().count(),
                    landmarks_seen: per_run.iter().filter(|c| c[k] > 0).count(),
                    sources: r.read.sources.clone(),
                }
            })
            .collect(),
        output: args.output.display().to_string(),
        config_from,
        sources: read.sources.clone(),
        frames: frames.len(),
        frames_without_ground_truth: without_ground_truth,
        frames_skipped: result.frames_skipped,
        detections: result.detections,
        unknown_class_detections: &unknown,
        expected_matched: result.expected_matched,
        expected_clutter: result.expected_clutter,
        rounds: result.rounds.len(),
        converged: result.converged,
        penalty_nats: result.penalty_nats,
        seconds,
        landmarks: result
            .landmarks
            .iter()
            .enumerate()
            .map(|(i, l)| SummaryLandmark {
                id: l.landmark.id,
                class: names[l.landmark.class.0].clone(),
                x: l.landmark.position[0],
                y: l.landmark.position[1],
                detections: l.detections,
                sd_m: semloc::mapping::major_sd(l.covariance_m2),
                per_run: per_run[i].clone(),
            })
            .collect(),
        dropped: result.dropped,
        changes: prior.as_ref().map(|_| {
            result
                .changes
                .iter()
                .zip(&result.change_evidence)
                .map(|(c, e)| summary_change(c, e, names, seen_by(c, &e.frames)))
                .collect()
        }),
        unobserved_prior: prior.as_ref().map(|_| result.unobserved_prior),
        against_true_map: score,
    };
    write!(out, "{}", table(&summary, args))?;
    if let Some(path) = &args.summary {
        super::write_text(path, &(serde_json::to_string_pretty(&summary).expect("plain data serialises") + "\n"))?;
    }
    if let Some(path) = &args.plot {
        let plot = semloc::report::plot::MappingPlot {
            classes: names,
            paths: runs.iter().map(|r| r.frames.iter().map(|f| [f.pose.x, f.pose.y]).collect()).collect(),
            rays: rays(&model, &frames, &result),
            landmarks: result
                .landmarks
                .iter()
                .map(|l| (l.landmark.class.0, l.landmark.position, l.covariance_m2))
                .collect(),
            truth: truth.as_ref(),
        };
        semloc::report::plot::write_mapping_png(
            path,
            &format!("{}: built map ({} landmarks)", name, map.landmarks().len()),
            &plot,
        )?;
    }
    if let Some(path) = &args.rrd {
        let rec = rerun::RecordingStreamBuilder::new("semloc-map")
            .with_blueprint(semloc::viz::mapping::blueprint())
            .save(path)
            .with_context(|| format!("{}: cannot write the .rrd", path.display()))?;
        rec.set_log_time_enabled(false);
        semloc::viz::mapping::log_mapping(&rec, &model, (&frames, &run_of_frame), &result, truth.as_ref())
            .with_context(|| format!("{}: cannot log the mapping", path.display()))?;
        rec.flush_blocking().with_context(|| format!("{}: cannot write the .rrd", path.display()))?;
    }
    let failed: Vec<String> = runs
        .iter()
        .flat_map(|r| r.read.too_many_skipped.iter().map(|m| format!("{}: {m}", r.recording.display())))
        .collect();
    if failed.is_empty() { Ok(()) } else { bail!("{}", failed.join("; ")) }
}

/// One recording's part: its frames (the angle of view applied) and what its reading found.
struct Run {
    recording: PathBuf,
    frames: Vec<CalibrationFrame>,
    read: super::paired::Read,
}

/// Reads every recording (`read_paired`), each with its own ground truth
/// and setup; one line per run on stderr. Their sensors must agree (the
/// camera's mount and angle of view from each recording's setup): one map
/// is built with one model.
fn read_runs(args: &Args, config: &Config, classes_from: &str) -> anyhow::Result<Vec<Run>> {
    let n = args.recordings.len();
    let mut runs: Vec<Run> = Vec::with_capacity(n);
    for (k, recording) in args.recordings.iter().enumerate() {
        let mut read =
            super::paired::read_paired(recording, config, &args.truth, "map", (classes_from, config.sensor.classes()))?;
        // The run's frames are held once, here.
        let mut frames = std::mem::take(&mut read.paired.frames);
        // The angle of view not from the configuration: the CameraInfo's, else the model's default; detections
        // outside it are left out and counted.
        if read.fov_from != "configuration" {
            let half = read.setup.sensor.half_fov_rad();
            let before: usize = frames.iter().map(|f| f.detections.len()).sum();
            frames.iter_mut().for_each(|f| f.detections.retain(|d| d.bearing_rad.abs() <= half));
            let outside = before - frames.iter().map(|f| f.detections.len()).sum::<usize>();
            if outside > 0 {
                eprintln!(
                    "semloc map: {}: {outside} detections outside the angle of view ({:.1} deg, {}) left out",
                    recording.display(),
                    read.setup.sensor.params().detection.fov_rad.to_degrees(),
                    if read.fov_from == "camera_info" { "CameraInfo" } else { "the default" }
                );
            }
        }
        if frames.is_empty() {
            bail!(
                "{}: no detection frame has a ground-truth pose within {} s ({} frames have none): the map needs the robot's poses",
                recording.display(),
                args.truth.ground_truth_tolerance_s,
                read.paired.without_ground_truth
            );
        }
        if let Some(first) = runs.first() {
            let (a, b) = (&first.read.setup.sensor.params().detection, &read.setup.sensor.params().detection);
            let camera = |d: &semloc::model::DetectionParams| (d.camera_x_m, d.camera_y_m, d.camera_yaw_rad, d.fov_rad);
            let words = |d: &semloc::model::DetectionParams| {
                format!(
                    "x {:.3} m, y {:.3} m, yaw {:.2} deg, angle of view {:.2} deg",
                    d.camera_x_m,
                    d.camera_y_m,
                    d.camera_yaw_rad.to_degrees(),
                    d.fov_rad.to_degrees()
                )
            };
            if camera(a) != camera(b) {
                bail!(
                    "{} and {}: the cameras differ ({} against {}, from each recording's setup): one map is built with one sensor; map them apart, or give --config with the camera",
                    first.recording.display(),
                    recording.display(),
                    words(a),
                    words(b)
                );
            }
        }
        if n > 1 {
            eprintln!(
                "semloc map: run {}/{n} {}: {} frames with ground truth, {} detections",
                k + 1,
                recording.display(),
                frames.len(),
                frames.iter().map(|f| f.detections.len()).sum::<usize>()
            );
        }
        runs.push(Run { recording: recording.clone(), frames, read });
    }
    Ok(runs)
}

/// The recordings as one name: the first, and how many others.
fn recordings_name(recordings: &[PathBuf]) -> String {
    match recordings {
        [one] => one.display().to_string(),
        [first, rest @ ..] => format!("{} and {} more runs", first.display(), rest.len()),
        [] => String::new(),
    }
}

/// The sensor: `--config`, else the recording's metadata, else the
/// defaults for `classes`.
fn load_sensor(args: &Args, classes: Option<&[String]>) -> anyhow::Result<(Config, String)> {
    if let Some(path) = &args.config {
        let file = ConfigFile::read(path)?;
        return Ok((file.resolve(path)?, path.display().to_string()));
    }
    let mut mcap = McapFile::open(&args.recordings[0])?;
    if mcap.metadata("semloc")?.is_some_and(|m| m.contains_key("config")) {
        return super::replay::load_config(None, &mut mcap, &[]);
    }
    let Some(classes) = classes else {
        bail!(
            "{}: no sensor configuration: give --config (the classes and the observation model; `semloc calibrate` writes one), or --prior-map / --true-map for their classes with the paper's defaults (and --calibrate to learn the rest)",
            args.recordings[0].display()
        );
    };
    let defaults = ConfigFile { classes: Some(classes.to_vec()), ..ConfigFile::default() };
    Ok((defaults.resolve(Path::new("(defaults for the map's classes)"))?, "defaults for the map's classes".into()))
}

fn map_with_progress(
    model: &SensorModel,
    frames: &[CalibrationFrame],
    prior: Option<&SemanticMap>,
    params: &MappingParams,
    quiet: bool,
    recordings: &str,
) -> anyhow::Result<MappingResult> {
    let bar = if quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(params.max_rounds as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} EM round {pos} (at most {len}) [{elapsed_precise}] {msg}",
            )
            .expect("a valid template"),
        );
        bar
    };
    let result = build_map(model, frames, prior, params, &mut |r| {
        bar.set_position(r.round as u64);
        bar.set_message(format!(
            "{} landmarks, {} born, {} merged, {} removed",
            r.landmarks.len(),
            r.born,
            r.merged,
            r.removed
        ));
    });
    bar.finish_and_clear();
    result.with_context(|| format!("{recordings}: cannot build a map from {} frames with ground truth", frames.len()))
}

/// The sensor calibrated against the built map (`calibrate`, EM over the
/// same marginals with the sensor's parameters as the unknowns).
fn calibrate_against(
    model: &SensorModel,
    result: &MappingResult,
    frames: &[CalibrationFrame],
    recordings: &str,
) -> anyhow::Result<SensorModel> {
    let map = result.to_map(model.classes(), None, Vec::new()).context("the built map")?;
    let params = CalibrationParams { bootstrap: 0, ..CalibrationParams::default() };
    let fitted = semloc::calibrate::calibrate(model.params(), &map, frames, &params)
        .with_context(|| format!("{recordings}: --calibrate: cannot calibrate the sensor against the built map"))?;
    SensorModel::new(fitted.params).context("--calibrate: the fitted sensor")
}

/// Each detection's ray (`MappingResult::ray`) with its class.
fn rays(
    model: &SensorModel,
    frames: &[CalibrationFrame],
    result: &MappingResult,
) -> Vec<([f64; 2], [f64; 2], usize, bool)> {
    let mut out = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        for (j, d) in f.detections.iter().enumerate() {
            let (from, to, explained) = result.ray(model, k, f, j);
            out.push((from, to, d.class.0, explained));
        }
    }
    out
}

fn summary_change(c: &Change, e: &ChangeEvidence, names: &[String], seen_by: Vec<String>) -> SummaryChange {
    let (change, class, id, from, to) = match *c {
        Change::Added { id, class, position } => ("added", class, id, None, position),
        Change::Moved { id, class, from, to } => ("moved", class, id, Some(from), to),
        Change::Missing { id, class, position } => ("missing", class, id, None, position),
    };
    SummaryChange {
        change,
        id,
        class: names[class.0].clone(),
        from,
        to,
        nats: e.nats,
        detections: e.detections,
        seen_by,
    }
}

fn table(s: &Summary, args: &Args) -> String {
    let mut t = String::new();
    let mut line = |l: String| {
        t.push_str(&l);
        t.push('\n');
    };
    match &s.runs[..] {
        [_] => line(format!("map from {} (sensor: {})", s.recording, s.config_from)),
        runs => {
            line(format!("map from {} runs (sensor: {})", runs.len(), s.config_from));
            for (k, r) in runs.iter().enumerate() {
                line(format!(
                    "  run {}         {}: {} frames, {} detections, {} explained by the map, {} landmarks seen",
                    k + 1,
                    r.recording,
                    r.frames,
                    r.detections,
                    r.explained_detections,
                    r.landmarks_seen
                ));
            }
        }
    }
    line(format!(
        "  frames        {} with ground truth ({} without, {} left out), {} detections: {:.1} from landmarks, {:.1} clutter (expected)",
        s.frames, s.frames_without_ground_truth, s.frames_skipped, s.detections, s.expected_matched, s.expected_clutter
    ));
    line(format!(
        "  EM            {} rounds{}, penalty {:.2} nats per landmark, {:.2} s",
        s.rounds,
        if s.converged { "" } else { " (stopped at the limit: births continued)" },
        s.penalty_nats,
        s.seconds
    ));
    let mut per_class: BTreeMap<&str, usize> = BTreeMap::new();
    for l in &s.landmarks {
        *per_class.entry(l.class.as_str()).or_default() += 1;
    }
    let counts: Vec<String> = per_class.iter().map(|(c, n)| format!("{n} {c}")).collect();
    line(format!(
        "  landmarks     {} ({}), {} left out (fewer than {} detections, or placed less precisely than {} m)",
        s.landmarks.len(),
        counts.join(", "),
        s.dropped,
        args.min_detections,
        args.max_position_sd_m
    ));
    if let Some(changes) = &s.changes {
        let n = |what: &str| changes.iter().filter(|c| c.change == what).count();
        line(format!(
            "  changes       {} added, {} moved, {} missing against {} ({} prior landmarks too rarely in view to judge, kept)",
            n("added"),
            n("moved"),
            n("missing"),
            args.prior_map.as_ref().map_or(String::new(), |p| p.display().to_string()),
            s.unobserved_prior.unwrap_or(0)
        ));
        for c in changes {
            let at = |p: [f64; 2]| format!("({:.2}, {:.2})", p[0], p[1]);
            let text = match c.change {
                "moved" => format!(
                    "moved {} -> {} ({:.2} m)",
                    at(c.from.unwrap_or(c.to)),
                    at(c.to),
                    c.from.map_or(0.0, |f| (f[0] - c.to[0]).hypot(f[1] - c.to[1]))
                ),
                other => format!("{other} at {}", at(c.to)),
            };
            let runs = if s.runs.len() > 1 {
                format!(", seen by {} of {} runs", c.seen_by.len(), s.runs.len())
            } else {
                String::new()
            };
            line(format!(
                "    {} #{}: {text} ({:.1} nats, {:.1} detections{runs})",
                c.class, c.id, c.nats, c.detections
            ));
        }
    }
    if let Some(score) = &s.against_true_map {
        let median = if score.position_errors_m.is_empty() {
            f64::NAN
        } else {
            semloc::stats::quantile(&score.position_errors_m, 0.5)
        };
        line(format!(
            "  vs true map   {} of {} objects with >= 5 expected detections recalled, median error {:.3} m; {} of {} built landmarks match no object",
            score.recalled, score.eligible, median, score.spurious, score.built
        ));
    }
    line(format!("wrote {} (use it with `semloc replay --map {}`)", s.output, s.output));
    t
}
