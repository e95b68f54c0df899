//! `semloc replay RECORDING --map MAP`: the main job. Streams a recording
//! through the filter (`replay`), logs every frame to Rerun (`viz`: a file by
//! default, or a viewer), prints the summary (`report`) and optionally writes
//! it as JSON and a PNG; `--fail-if-*` turn it into a CI gate.
//!
//! Parameters come from `--config`, else the recording's `semloc` metadata
//! record (written by `semloc simulate`), else the defaults for the map's
//! classes; flags override the filter's settings.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};

use semloc::choice::Choice;
use semloc::filter::{Association, FilterParams, Init, Localization, Preset};
use semloc::health::{Health, HealthParams, MapHealth};
use semloc::io::config::{Config, ConfigFile};
use semloc::io::faults::DetectionLimits;
use semloc::io::mcap_file::McapFile;
use semloc::io::recording::{Probe, ReadOptions, Recording};
use semloc::io::setup::{GroundTruthChoice, GroundTruthSource, MotionSource, Setup};
use semloc::likelihood::LikelihoodMethod;
use semloc::map::SemanticMap;
use semloc::replay::input::Role;
use semloc::replay::{Event, FrameRecord, Replay, ReplayParams, Start};
use semloc::report::health::HealthReport;
use semloc::report::{Extra, RunInfo, Summary, SummaryBuilder, TopicCounts};
use semloc::viz::camera::{CameraLog, Images};
use semloc::viz::{Scene, VizParams};

/// Rerun's default gRPC proxy address (a viewer started with `rerun`).
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP recording.
    pub recording: PathBuf,
    /// Semantic map (JSON, see docs/recordings.md, "Map files").
    #[arg(long)]
    pub map: PathBuf,
    /// The .rrd file to write (default: the recording's name with .rrd, in the current directory).
    #[arg(long, conflicts_with_all = ["connect", "spawn", "stdout", "no_rrd"])]
    pub output: Option<PathBuf>,
    /// Stream to a running viewer instead of a file: `--connect` (Rerun's local proxy) or `--connect URL`.
    #[arg(long, num_args = 0..=1, default_missing_value = DEFAULT_CONNECT_URL, conflicts_with_all = ["spawn", "stdout", "no_rrd"])]
    pub connect: Option<String>,
    /// Start a viewer (`rerun` on PATH) and stream to it.
    #[arg(long, conflicts_with_all = ["stdout", "no_rrd"])]
    pub spawn: bool,
    /// Write the .rrd stream to standard output (`semloc replay ... --stdout | rerun -`); the summary goes to stderr.
    #[arg(long, conflicts_with = "no_rrd")]
    pub stdout: bool,
    /// Log nothing to Rerun (summary, plot and gates only).
    #[arg(long)]
    pub no_rrd: bool,
    /// Write the summary as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Draw the map, the trajectories and the errors over time into this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Start pose for --init local as X,Y,YAW_DEG (default: the ground truth at the first frame).
    #[arg(long, allow_hyphen_values = true)]
    pub initial_pose: Option<String>,
    /// Exit non-zero unless the filter converged and its position RMSE after convergence is at most this (m).
    #[arg(long)]
    pub fail_if_rmse_above: Option<f64>,
    /// Exit non-zero unless the filter converged and its heading RMSE after convergence is at most this (deg).
    #[arg(long)]
    pub fail_if_heading_rmse_above: Option<f64>,
    /// Exit non-zero when a divergence is detected.
    #[arg(long)]
    pub fail_on_divergence: bool,
    /// No progress bar and no settings line.
    #[arg(long)]
    pub quiet: bool,
    /// Print the full effective configuration (JSON) to stderr before the run (it is in the .rrd either way).
    #[arg(long)]
    pub print_config: bool,
    /// Write the estimate (every frame) and the ground truth (where there is one) as TUM files,
    /// `estimate.tum` and `ground_truth.tum`, into this folder (for evo: `evo_ape tum ground_truth.tum estimate.tum`).
    #[arg(long, value_name = "DIR")]
    pub export_tum: Option<PathBuf>,
    /// Explain frames A..B (inclusive; repeatable) as a divergence is explained: the evidence at the ground
    /// truth and at the estimate, the support, the motion and a verdict (summary, `.rrd` and JSON `explanations`).
    #[arg(long, value_name = "A..B")]
    pub explain: Vec<String>,
    #[command(flatten)]
    pub settings: Settings,
}

pub use super::settings::Settings;

/// The configuration and where it came from.
pub fn load_config(
    config: Option<&Path>,
    recording: &mut McapFile,
    classes: &[String],
) -> anyhow::Result<(Config, String)> {
    if let Some(path) = config {
        return Ok((ConfigFile::read(path)?.resolve(path)?, path.display().to_string()));
    }
    if let Some(text) = recording.metadata("semloc")?.and_then(|m| m.get("config").cloned()) {
        let source = PathBuf::from(format!("{}: semloc metadata record, key config", recording.path().display()));
        return Ok((ConfigFile::parse(&text, &source)?.resolve(&source)?, "recording metadata".into()));
    }
    let defaults = ConfigFile { classes: Some(classes.to_vec()), ..ConfigFile::default() };
    Ok((defaults.resolve(Path::new("(defaults for the map's classes)"))?, "defaults for the map's classes".into()))
}

fn default_output(recording: &Path) -> PathBuf {
    let stem = recording.file_stem().map_or_else(|| "replay".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from(format!("{stem}.rrd"))
}

fn open_stream(sink: &Sink, blueprint: rerun::blueprint::Blueprint) -> anyhow::Result<Option<rerun::RecordingStream>> {
    if *sink == Sink::Nothing {
        return Ok(None);
    }
    let builder = rerun::RecordingStreamBuilder::new("semloc").with_blueprint(blueprint);
    // Files and pipes: chunks of 64 rows per entity (not cut by a wall-clock
    // tick or by estimated sizes), so the same replay gives the same chunks.
    // At most 64 frames of particles (64 x 5,000 x 24 bytes) wait in memory.
    let by_rows = rerun::log::ChunkBatcherConfig {
        flush_tick: std::time::Duration::MAX,
        flush_num_bytes: u64::MAX,
        flush_num_rows: 64,
        ..rerun::log::ChunkBatcherConfig::DEFAULT
    };
    let rec = match sink {
        Sink::Nothing => return Ok(None),
        Sink::Connect(url) => {
            check_viewer_listening(url)?;
            builder.connect_grpc_opts(url.clone()).with_context(|| format!("--connect {url}"))?
        }
        Sink::Spawn => builder.spawn().context("--spawn: cannot start the Rerun viewer (is `rerun` on PATH?)")?,
        Sink::Stdout => {
            if std::io::stdout().is_terminal() {
                bail!("--stdout writes a binary stream: pipe it, e.g. `semloc replay ... --stdout | rerun -`");
            }
            builder.batcher_config(by_rows).stdout().context("--stdout")?
        }
        Sink::File(path) => builder
            .batcher_config(by_rows)
            .save(path)
            .with_context(|| format!("{}: cannot write the .rrd", path.display()))?,
    };
    // The `log_time` timeline is the recording's clock, not the wall clock.
    rec.set_log_time_enabled(false);
    Ok(Some(rec))
}

/// Fails fast when nothing listens at the viewer's address (Rerun's gRPC
/// sink would otherwise wait for it forever).
fn check_viewer_listening(url: &str) -> anyhow::Result<()> {
    use std::net::{TcpStream, ToSocketAddrs};
    let authority = url.split_once("://").map_or(url, |(_, rest)| rest).split('/').next().unwrap_or("");
    let addrs: Vec<_> = authority
        .to_socket_addrs()
        .with_context(|| format!("--connect {url}: cannot resolve {authority:?}"))?
        .collect();
    if addrs.iter().any(|a| TcpStream::connect_timeout(a, std::time::Duration::from_secs(2)).is_ok()) {
        Ok(())
    } else {
        bail!("--connect {url}: no Rerun viewer is listening at {authority} (start one with `rerun`, or use --spawn)")
    }
}

/// Where the replay's Rerun stream goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// `--no-rrd`.
    Nothing,
    File(PathBuf),
    Connect(String),
    Spawn,
    Stdout,
}

/// One replay: a recording, its map, the settings and where the stream goes.
#[derive(Debug, Clone)]
pub struct Job<'a> {
    pub recording: &'a Path,
    pub map: &'a Path,
    pub settings: &'a Settings,
    /// `--initial-pose` as given (X,Y,YAW_DEG).
    pub initial_pose: Option<&'a str>,
    pub sink: Sink,
    /// No settings line and no progress bar.
    pub quiet: bool,
    pub print_config: bool,
    /// Frame ranges to explain (`--explain`).
    pub explain: Vec<(u64, u64)>,
}

/// `A..B` of `--explain`.
pub fn parse_frame_range(s: &str) -> anyhow::Result<(u64, u64)> {
    let parsed =
        s.split_once("..").and_then(|(a, b)| Some((a.trim().parse::<u64>().ok()?, b.trim().parse::<u64>().ok()?)));
    match parsed {
        Some((a, b)) if a >= 1 && a <= b => Ok((a, b)),
        _ => bail!("--explain {s:?}: expected frames A..B with 1 <= A <= B (e.g. 40..60)"),
    }
}

/// What a replay produced: the summary, the per-frame data behind the plot, and the map.
pub struct Outcome {
    pub summary: Summary,
    pub data: SummaryBuilder,
    pub map: SemanticMap,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    let sink = if args.no_rrd {
        Sink::Nothing
    } else if let Some(url) = &args.connect {
        Sink::Connect(url.clone())
    } else if args.spawn {
        Sink::Spawn
    } else if args.stdout {
        Sink::Stdout
    } else {
        Sink::File(args.output.clone().unwrap_or_else(|| default_output(&args.recording)))
    };
    let job = Job {
        recording: &args.recording,
        map: &args.map,
        settings: &args.settings,
        initial_pose: args.initial_pose.as_deref(),
        sink,
        quiet: args.quiet,
        print_config: args.print_config,
        explain: args.explain.iter().map(|r| parse_frame_range(r)).collect::<anyhow::Result<_>>()?,
    };
    let Outcome { summary, data, map } = replay(&job)?;
    let table = summary.table();
    if args.stdout {
        eprint!("{table}");
    } else {
        write!(out, "{table}")?;
    }
    write_files(&summary, &data, &map, args.summary.as_deref(), args.plot.as_deref())?;
    if let Some(dir) = &args.export_tum {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--export-tum {}: cannot create the folder", dir.display()))?;
        let (estimate, truth) = data.tum_files();
        for (name, text) in [("estimate.tum", estimate), ("ground_truth.tum", truth)] {
            let path = dir.join(name);
            std::fs::write(&path, text).with_context(|| format!("{}: cannot write", path.display()))?;
        }
    }
    gates(args, &summary)
}

/// The summary as JSON and the plot, where asked for.
pub fn write_files(
    summary: &Summary,
    data: &SummaryBuilder,
    map: &SemanticMap,
    json: Option<&Path>,
    plot: Option<&Path>,
) -> anyhow::Result<()> {
    if let Some(path) = json {
        std::fs::write(path, summary.to_json() + "\n")
            .with_context(|| format!("{}: cannot write the summary", path.display()))?;
    }
    if let Some(path) = plot {
        let title = format!("{}: semantic ({}) vs lidar and odometry", summary.run.recording, summary.run.association);
        semloc::report::plot::write_png(path, &title, map, data)?;
    }
    Ok(())
}

/// Replays `job`'s recording through the filter, logging to its sink; the
/// stream is flushed before it returns.
pub fn replay(job: &Job<'_>) -> anyhow::Result<Outcome> {
    let started = Instant::now();
    let settings = job.settings;
    check_settings(settings)?;
    let map = semloc::io::map::read_map(job.map)?;
    // Roles are assigned after the configuration is known (it may name topics).
    let (config, config_source) =
        load_config(settings.config.as_deref(), &mut McapFile::open(job.recording)?, map.classes())?;
    if map.classes() != config.sensor.classes() {
        bail!(
            "{}: the map's classes {:?} differ from the configuration's {:?} (from {config_source}); use a map and a configuration of the same detector",
            job.map.display(),
            map.classes(),
            config.sensor.classes()
        );
    }
    let (mut recording, setup, probe) = open_recording(
        job.recording,
        &config,
        &settings.truth.topics,
        (settings.truth.ground_truth, true),
        &[Role::Detections],
    )?;
    let roles = recording.roles();
    let images = if job.sink == Sink::Nothing || !roles.iter().any(|(r, _)| *r == Role::Image) {
        Images::Off
    } else {
        settings.images
    };
    recording.set_pictures(images != Images::Off);
    let initial_pose = job.initial_pose.map(|s| super::likelihood::parse_pose("--initial-pose", s)).transpose()?;
    if initial_pose.is_some() && settings.init == Init::Global {
        bail!("--initial-pose is for --init local");
    }
    let preset = settings.without.iter().fold(settings.filter.params(settings.particles), |p, t| p.without(*t));
    // The reference computes eq. (8) exactly unless another method is asked for.
    let likelihood = if settings.filter == Preset::Reference && settings.likelihood == LikelihoodMethod::Auto {
        preset.likelihood
    } else {
        semloc::likelihood::LikelihoodConfig::with_method(settings.likelihood)
    };
    let filter = FilterParams {
        association: settings.association,
        likelihood,
        estimate: settings.estimate.unwrap_or(preset.estimate),
        motion_noise: config.motion_noise.map_or(preset.motion_noise, Into::into),
        seed: settings.seed,
        search_tempering: settings.search_tempering,
        map_exact: settings.map_exact || preset.map_exact,
        ..preset
    };
    let params = ReplayParams {
        filter,
        start: match settings.init {
            Init::Global => Start::Global,
            Init::Local => Start::Local(initial_pose),
        },
        ground_truth_tolerance_ns: (settings.truth.ground_truth_tolerance_s * 1e9).round() as i64,
        recorded_particles: settings.logged_particles,
        odometry_from_messages: setup.motion == MotionSource::Odometry,
        odometry_from_tf: matches!(setup.motion, MotionSource::Tf { .. }),
        ground_truth_from_tf: matches!(setup.ground_truth, GroundTruthSource::Tf { .. }),
        frames: config.frames.clone(),
        clock: setup.clock,
        explain_ranges: job.explain.clone(),
        ..ReplayParams::default()
    };
    let model = setup.sensor.clone();
    let rec = open_stream(&job.sink, semloc::viz::blueprint(&map, images != Images::Off))?;
    let describe = ConfigFile::describe(&Config { sensor: model.clone(), ..config.clone() }).to_json();
    let run_info = RunInfo {
        recording: job.recording.display().to_string(),
        map: job.map.display().to_string(),
        config: config_source,
        particles: settings.particles,
        association: settings.association.name().into(),
        init: settings.init.name().into(),
        filter: filter_name(settings),
        likelihood: settings.likelihood.name().into(),
        seed: settings.seed,
    };
    if !job.quiet {
        eprintln!(
            "semloc replay: {}; configuration from {} (--print-config shows it); {}",
            run_line(job),
            run_info.config,
            setup_line(&setup)
        );
    }
    for w in &setup.warnings {
        eprintln!("warning: {w}");
    }
    if job.print_config {
        eprintln!("{describe}");
    }
    if let Some(rec) = &rec {
        semloc::viz::log_map(rec, &map)?;
        semloc::viz::log_config(
            rec,
            &format!(
                "# semloc replay\n\n{}\n\n{}\n\nconfiguration from {}:\n\n```json\n{describe}\n```\n",
                run_line(job),
                setup_line(&setup),
                run_info.config
            ),
        )?;
        for w in &setup.warnings {
            semloc::viz::log_warning(rec, 0, 0, w.clone())?;
        }
    }
    let detection_topic = roles.iter().find(|(r, _)| *r == Role::Detections).map(|(_, t)| t.clone());
    let total = recording
        .channels()
        .iter()
        .find(|c| Some(&c.topic) == detection_topic.as_ref())
        .and_then(|c| c.message_count)
        .unwrap_or(0);
    let progress = if job.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        // Without statistics in the file the count is unknown: a spinner.
        let (bar, template) = if total > 0 {
            (
                indicatif::ProgressBar::new(total),
                "{spinner} {pos}/{len} frames [{elapsed_precise} < {eta_precise}] {msg}",
            )
        } else {
            (indicatif::ProgressBar::new_spinner(), "{spinner} {pos} frames [{elapsed_precise}] {msg}")
        };
        bar.set_style(indicatif::ProgressStyle::with_template(template).expect("a valid template"));
        bar
    };

    let mut replay = Replay::new(params, model.clone(), map, config.robot);
    replay.preload_static(&probe.static_transforms);
    let mut scene = Scene::new(VizParams::default());
    let mut camera = CameraLog::new(images, probe.camera.as_ref().map(|c| c.0));
    let mut data = SummaryBuilder::default();
    let mut frames = Vec::new();
    let mut last_frame = (0u64, 0i64);
    let mut health = MapHealth::new(replay.map(), HealthParams::default());
    let mut verdicts = vec![Health::Unjudged; replay.map().landmarks().len()];
    let mut emit = |map: &SemanticMap,
                    frames: &mut Vec<FrameRecord>,
                    events: Vec<Event>,
                    camera: &mut CameraLog|
     -> anyhow::Result<()> {
        for f in frames.drain(..) {
            if let Some(rec) = &rec {
                scene.log_frame(rec, &f, &model, map)?;
                camera.log_frame(rec, &f, &model, map)?;
            }
            data.push(&f);
            // The map is judged where the filter says it knows where it is, from
            // eq. (8)'s marginals (MLD's 0/1 choice is no probability).
            if f.report.status == Localization::Converged && settings.association == Association::Rfs {
                health.observe(&model, map, (f.t_ns, &f.report.estimate.pose), &f.detections, &f.marginals);
                let now: Vec<Health> = (0..verdicts.len()).map(|k| health.health(k)).collect();
                // A verdict's change, not a moved landmark's offset moving.
                if now.iter().zip(&verdicts).any(|(a, b)| a.name() != b.name()) {
                    verdicts = now;
                    if let Some(rec) = &rec {
                        semloc::viz::log_map_health(rec, f.frame, f.t_ns, map, &verdicts)?;
                    }
                }
            }
            last_frame = (f.frame, f.t_ns);
            if let Some((e, _)) = f.error {
                progress.set_message(format!("position error {e:.2} m"));
            }
            progress.inc(1);
        }
        for event in &events {
            data.push_event(event, model.classes());
            if let Some(rec) = &rec {
                semloc::viz::log_event(rec, event, model.classes())?;
            }
        }
        Ok(())
    };
    let skips = recording.skips();
    let mut warnings_logged = 0usize;
    // Each skip as a WARN line at the frame it happened in (the first MAX_SKIP_LINES), or --strict's error.
    let mut report_skips = |frame: u64, t_ns: i64| -> anyhow::Result<()> {
        for skip in skips.borrow_mut().take_fresh() {
            if settings.truth.strict {
                bail!("{}: {skip} (--strict)", job.recording.display());
            }
            if let Some(rec) = &rec {
                warnings_logged += 1;
                if warnings_logged <= MAX_SKIP_LINES {
                    let what = if skip.reason.is_benign() { "not used" } else { "skipped" };
                    semloc::viz::log_warning(rec, frame, t_ns, format!("{what}: {skip}"))?;
                } else if warnings_logged == MAX_SKIP_LINES + 1 {
                    semloc::viz::log_warning(
                        rec,
                        frame,
                        t_ns,
                        format!("more than {MAX_SKIP_LINES} skips: the rest are counted in the summary only"),
                    )?;
                }
            }
        }
        Ok(())
    };
    let mut inputs = recording.inputs_by_stamp(config.reorder_window_ns)?;
    let mut now = 0i64;
    for input in inputs.by_ref() {
        let input = camera.take(rec.as_ref(), input?, replay.frames_started())?;
        now = input.t_ns();
        replay.push(input, &mut frames).with_context(|| {
            format!("{} (detections from {})", job.recording.display(), detection_topic.as_deref().unwrap_or("?"))
        })?;
        report_skips(replay.frames_started(), now)?;
        let events = replay.take_events();
        emit(replay.map(), &mut frames, events, &mut camera)?;
    }
    report_skips(replay.frames_started(), now)?;
    let late = inputs.late();
    drop(inputs);
    let map = replay.map().clone();
    // The frames still waiting for ground truth when the input ended.
    let (counts, detector, events) = replay.finish(&mut frames).with_context(|| job.recording.display().to_string())?;
    emit(&map, &mut frames, events, &mut camera)?;
    progress.finish_and_clear();

    // The unmapped objects come last, from the map builder: a map it cannot
    // work with (every landmark dropped, say) costs those, not the replay.
    let mut suspects = health.landmark_suspects(&map);
    match health.unmapped(&model, &map) {
        Ok(u) => suspects.extend(u),
        Err(e) => {
            let w = format!("the map's health found no unmapped objects: the map builder failed ({e})");
            eprintln!("warning: {w}");
            if let Some(rec) = &rec {
                semloc::viz::log_warning(rec, last_frame.0, last_frame.1, w)?;
            }
        }
    }
    let map_health = HealthReport::new(&health, &map, &suspects);
    let messages = TopicCounts::per_topic(&roles, &counts, &recording.skips().borrow());
    let summary = data.summary(
        run_info,
        &detector,
        messages,
        Extra {
            frames_without_ground_truth: counts.frames_without_ground_truth,
            frames_before_start: counts.frames_before_start,
            late_messages: late,
            // (The reader leaves out the unknown classes: the replay sees none.)
            unknown_class_detections: recording.skips().borrow().unknown_classes.clone(),
            empty_camera_frames: counts.empty_camera_frames,
            map_health,
            wall_time_s: started.elapsed().as_secs_f64(),
        },
    );
    if let Some(rec) = &rec {
        let (frame, t) = last_frame;
        for (topic, c) in summary.messages.iter().filter(|(_, c)| c.skipped > 0) {
            semloc::viz::log_warning(
                rec,
                frame,
                t,
                format!("{topic}: {} messages skipped ({})", c.skipped, c.skip_reason.as_deref().unwrap_or("")),
            )?;
        }
        for m in &summary.map_suspects {
            semloc::viz::log_warning(rec, frame, t, format!("map suspect: {}", m.line()))?;
        }
        if late > 0 {
            semloc::viz::log_warning(
                rec,
                frame,
                t,
                format!("{late} messages dropped as late (beyond the reorder window)"),
            )?;
        }
        if counts.frames_without_ground_truth > 0 {
            semloc::viz::log_warning(
                rec,
                frame,
                t,
                format!("{} frames had no ground truth within the tolerance", counts.frames_without_ground_truth),
            )?;
        }
    }
    if let Some(rec) = &rec {
        if matches!(job.sink, Sink::Connect(_) | Sink::Spawn) {
            // A viewer that is not there must not hang the run.
            if let Err(e) = rec.flush_with_timeout(std::time::Duration::from_secs(10)) {
                // Dropping the stream would wait for the viewer forever; the process ends right after.
                std::mem::forget(rec.clone());
                bail!("the viewer did not take the data within 10 s ({e}); is it still running?");
            }
        } else {
            rec.flush_blocking().context("writing the .rrd")?;
        }
    }
    Ok(Outcome { summary, data, map })
}

/// WARN lines logged for skipped messages, at most.
const MAX_SKIP_LINES: usize = 200;

/// Messages read from the start of a recording for its setup (`Recording::probe`).
const PROBE_MESSAGES: usize = 200_000;

/// Opens a recording under `config` and the topic flags: roles, the probe
/// of its start and the setup it decides (angle of view, camera mount,
/// sources, clock), with the reader's checks set from the resolved model.
/// `required` roles must have a topic, and a motion source when `needs_motion`.
pub fn open_recording(
    path: &Path,
    config: &Config,
    topic_flags: &super::topics::TopicArgs,
    (ground_truth, needs_motion): (GroundTruthChoice, bool),
    required: &[Role],
) -> anyhow::Result<(Recording, Setup, Probe)> {
    let mut topics = config.topics.clone();
    topics.extend(topic_flags.overrides());
    let options = ReadOptions {
        topics,
        wheel_joints: Some(config.wheel_joints.clone()),
        max_stamp_offset_ns: config.max_stamp_offset_ns,
        ..ReadOptions::default()
    };
    let mut recording = Recording::open(path, &options)?;
    recording.require(required)?;
    let probe = recording.probe(PROBE_MESSAGES)?;
    let setup = semloc::io::setup::resolve(config, &probe, &recording, ground_truth, needs_motion)?;
    recording.set_checks(Some(DetectionLimits::of(&setup.sensor)), probe.clock_offsets_ns.clone());
    Ok((recording, setup, probe))
}

/// Where the ground truth comes from, in words.
pub fn ground_truth_line(source: &GroundTruthSource) -> String {
    match source {
        GroundTruthSource::Topic(t) => format!("ground truth from {t}"),
        GroundTruthSource::Tf { map, base } => format!("ground truth from tf ({map} -> {base})"),
        GroundTruthSource::None => "no ground truth".into(),
    }
}

/// One line on the sources the run uses.
pub fn setup_line(setup: &Setup) -> String {
    let gt = ground_truth_line(&setup.ground_truth);
    let motion = match &setup.motion {
        MotionSource::Encoders => "motion from the wheel encoders".to_string(),
        MotionSource::Odometry => "motion from odometry messages".to_string(),
        MotionSource::Tf { odom, base } => format!("motion from tf ({odom} -> {base})"),
        MotionSource::None => "no motion source".into(),
    };
    let mut parts = vec![gt, motion, format!("frames from {}", setup.clock.describe())];
    parts.extend(setup.notes.iter().cloned());
    parts.join("; ")
}

/// The checks of the settings alone (before any file is read).
pub fn check_settings(settings: &Settings) -> anyhow::Result<()> {
    if settings.particles == 0 {
        bail!("--particles 0: the filter needs at least one particle");
    }
    settings.truth.check()?;
    if !settings.without.is_empty() && settings.filter != Preset::Adaptive {
        bail!("--without switches techniques of --filter adaptive off; --filter {} has none", settings.filter.name());
    }
    if let Some(beta) = settings.search_tempering
        && !(beta > 0.0 && beta <= 1.0)
    {
        bail!("--search-tempering {beta}: the exponent must be in (0, 1]");
    }
    if settings.search_tempering.is_some() && settings.init == Init::Local {
        bail!("--search-tempering tempers a global search; a local start (--init local) is never tempered");
    }
    Ok(())
}

/// The filter as the summary names it: the preset, the techniques switched off, the tempering.
fn filter_name(s: &Settings) -> String {
    std::iter::once(s.filter.name().to_string())
        .chain(s.without.iter().map(|t| format!("without {}", t.name())))
        .chain(s.search_tempering.map(|b| format!("search tempered to the power {b}")))
        .chain(s.estimate.map(|e| format!("estimate {}", e.name())))
        .chain((s.map_exact && s.filter != Preset::Reference).then(|| "map taken as exact".to_string()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The filter's choices: particles, association, initialisation, filter, likelihood, seed.
fn choices(s: &Settings) -> String {
    format!(
        "{} particles, association {}, init {}, filter {}, likelihood {}, seed {}",
        s.particles,
        s.association.name(),
        s.init.name(),
        filter_name(s),
        s.likelihood.name(),
        s.seed
    )
}

/// The settings as one line (`semloc batch`'s report).
pub fn settings_line(s: &Settings) -> String {
    format!(
        "{}, ground truth within {} s{}; configuration {}",
        choices(s),
        s.truth.ground_truth_tolerance_s,
        s.truth
            .topics
            .overrides()
            .iter()
            .map(|(role, topic)| format!(", {} topic {topic}", role.name()))
            .collect::<String>(),
        s.config.as_ref().map_or_else(
            || "from each recording (its entry's, else its metadata, else the defaults)".to_string(),
            |p| format!("{} unless an entry names its own", p.display())
        )
    )
}

/// The run's line: the recording, the map and the filter's choices.
fn run_line(job: &Job<'_>) -> String {
    format!("recording `{}`, map `{}`, {}", job.recording.display(), job.map.display(), choices(job.settings))
}

/// The topics that skipped more than `limit` of their messages or detections (a bad bag).
pub fn skipped_too_much(messages: &BTreeMap<String, TopicCounts>, limit: f64) -> Vec<String> {
    messages
        .iter()
        .filter(|(_, c)| c.skipped_fraction() > limit)
        .map(|(topic, c)| {
            format!(
                "{topic} skipped {:.1} % of its {} (more than --max-skipped-fraction {limit}): {}",
                100.0 * c.skipped_fraction(),
                if c.skipped_detections > 0 { "messages or detections" } else { "messages" },
                c.skip_reason.as_deref().unwrap_or("")
            )
        })
        .collect()
}

/// The CI gates: an error (exit 1) when one fails.
fn gates(args: &Args, s: &Summary) -> anyhow::Result<()> {
    let mut failed = Vec::new();
    for (limit, stats, what, unit) in [
        (args.fail_if_rmse_above, &s.position_error_m.after_convergence, "position", "m"),
        (args.fail_if_heading_rmse_above, &s.orientation_error_deg.after_convergence, "heading", "deg"),
    ] {
        let Some(limit) = limit else { continue };
        match stats {
            Some(st) if st.rmse <= limit => {}
            Some(st) => {
                failed.push(format!("{what} RMSE after convergence {:.3} {unit} is above {limit} {unit}", st.rmse))
            }
            None => failed.push(format!("the filter never converged, so the {what} RMSE gate ({limit} {unit}) fails")),
        }
    }
    if args.fail_on_divergence && !s.divergence_frames.is_empty() {
        failed.push(format!("divergence detected at frame {:?}", s.divergence_frames));
    }
    failed.extend(skipped_too_much(&s.messages, args.settings.truth.max_skipped_fraction));
    if failed.is_empty() { Ok(()) } else { bail!("{}", failed.join("; ")) }
}
