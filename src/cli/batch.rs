//! `semloc batch MANIFEST --output-dir DIR`: many recordings through the
//! main job (`replay::replay`) with one set of settings, one folder per
//! recording (`.rrd`, `summary.json`, `plot.png`), the aggregate report
//! (`report.json`, `report.md`, `report.png`, from `semloc::batch`) and,
//! with `--baseline`, the regression gate: exit 1 naming each recording
//! that regressed. `--shard I/N` (or a Slurm array's / a Kubernetes Indexed
//! Job's environment) runs a slice into `DIR/shard-I-of-N/`; `semloc batch
//! merge` puts the slices back together.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, bail};

use semloc::batch::{self, BatchReport, Delta, Entry, RecordingResult, Thresholds};
use semloc::report::plot::{Bars, write_bars_png};

use super::replay::{Job, Outcome, Settings, Sink, check_settings, settings_line};
use super::{command_line, write_text as write};

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub merge: Option<MergeCommand>,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum MergeCommand {
    /// Combine shard outputs (folders holding report.json, or their shard-*/ folders) into one report.
    Merge(MergeArgs),
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// Output folders of `semloc batch --shard` (each with report.json, or with shard-I-of-N/ folders).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    #[arg(long)]
    pub output_dir: PathBuf,
    #[command(flatten)]
    pub gate: GateArgs,
}

/// The regression gate (defaults: `semloc::batch::Thresholds`).
#[derive(Debug, Clone, clap::Args)]
pub struct GateArgs {
    /// An earlier batch's output folder: compare with its report.json and exit 1 naming each recording that regressed.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Regressed when the RMSE after convergence rose by more than this percentage ...
    #[arg(long, default_value_t = 10.0)]
    pub max_rmse_increase_pct: f64,
    /// ... and by more than this many metres.
    #[arg(long, default_value_t = 0.02)]
    pub max_rmse_increase_m: f64,
    /// Regressed when the time to converge rose by more than this percentage ...
    #[arg(long, default_value_t = 50.0)]
    pub max_convergence_time_increase_pct: f64,
    /// ... and by more than this many seconds.
    #[arg(long, default_value_t = 2.0)]
    pub max_convergence_time_increase_s: f64,
}

impl GateArgs {
    fn thresholds(&self) -> anyhow::Result<Thresholds> {
        for (flag, v) in [
            ("--max-rmse-increase-pct", self.max_rmse_increase_pct),
            ("--max-rmse-increase-m", self.max_rmse_increase_m),
            ("--max-convergence-time-increase-pct", self.max_convergence_time_increase_pct),
            ("--max-convergence-time-increase-s", self.max_convergence_time_increase_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("{flag} {v}: expected a finite value >= 0");
            }
        }
        Ok(Thresholds {
            rmse_increase_fraction: self.max_rmse_increase_pct / 100.0,
            rmse_increase_m: self.max_rmse_increase_m,
            convergence_time_increase_fraction: self.max_convergence_time_increase_pct / 100.0,
            convergence_time_increase_s: self.max_convergence_time_increase_s,
        })
    }
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The manifest (JSON: {"recordings": [{"name", "recording", "map", "config"?}]}, paths relative to it), or a folder of *.mcap files.
    pub manifest: Option<PathBuf>,
    /// For a folder of recordings: the map of every one (default: the map each recording's `semloc` metadata names, beside it or in ../maps/).
    #[arg(long)]
    pub map: Option<PathBuf>,
    #[arg(long)]
    pub output_dir: Option<PathBuf>,
    /// Recordings replayed at once (the cores are split between them; results do not depend on it).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: u64,
    /// Run only slice I of N (0-based), into DIR/shard-I-of-N/; default: from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT or JOB_COMPLETION_INDEX / SEMLOC_SHARD_COUNT when set.
    #[arg(long, value_parser = |s: &str| semloc::shard::parse(s))]
    pub shard: Option<(usize, usize)>,
    /// Write no .rrd files (summaries, plots and the report only).
    #[arg(long)]
    pub no_rrd: bool,
    /// No line per recording (the report and the verdict are still printed).
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub gate: GateArgs,
    #[command(flatten)]
    pub settings: Settings,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    match &args.merge {
        Some(MergeCommand::Merge(m)) => merge(m, out),
        None => run_batch(&args.run, out),
    }
}

/// The entries of a folder of recordings: every `*.mcap`, by name, each with `--map` or the map its metadata names.
fn entries_from_dir(dir: &Path, map: Option<&Path>) -> anyhow::Result<Vec<Entry>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the folder", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let mut entries = Vec::new();
    for recording in files {
        let name = recording.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        entries.push(Entry { name, recording, map: map.map(Path::to_path_buf), config: None });
    }
    Ok(batch::check_entries(entries, dir)?)
}

/// The map a recording's `semloc` metadata names, beside it or in `../maps/`.
fn map_of(recording: &Path) -> anyhow::Result<PathBuf> {
    let meta = semloc::io::mcap_file::McapFile::open(recording)?.metadata("semloc")?;
    let Some(name) = meta.as_ref().and_then(|m| m.get("map")) else {
        bail!("{}: its `semloc` metadata names no map; give --map", recording.display())
    };
    let dir = recording.parent().unwrap_or(Path::new(""));
    let tried = [dir.join(name), dir.join("..").join("maps").join(name)];
    match tried.iter().find(|p| p.exists()) {
        Some(p) => Ok(p.clone()),
        None => bail!(
            "{}: its map {name:?} is neither at {} nor at {}; give --map",
            recording.display(),
            tried[0].display(),
            tried[1].display()
        ),
    }
}

fn run_batch(a: &RunArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let Some(manifest) = &a.manifest else {
        bail!("semloc batch: give a MANIFEST (a JSON manifest or a folder of recordings), or use `semloc batch merge`")
    };
    let Some(output_dir) = &a.output_dir else { bail!("semloc batch: --output-dir is required") };
    let thresholds = a.gate.thresholds()?;
    check_settings(&a.settings)?;
    let entries = if manifest.is_dir() {
        entries_from_dir(manifest, a.map.as_deref())?
    } else {
        if a.map.is_some() {
            bail!("--map is for a folder of recordings; a manifest names each recording's map");
        }
        let text = std::fs::read_to_string(manifest)
            .with_context(|| format!("{}: cannot read the manifest", manifest.display()))?;
        batch::parse_manifest(&text, manifest)?
    };
    let names: Vec<String> = entries.iter().map(|e| e.name.clone()).collect();
    let shard = match a.shard {
        Some(s) => Some(s),
        None => semloc::shard::from_env(|k| std::env::var(k).ok())?,
    };
    let (todo, dir) = match shard {
        Some((i, n)) => (semloc::shard::slice(entries, i, n), output_dir.join(format!("shard-{i}-of-{n}"))),
        None => (entries, output_dir.clone()),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let baseline = a.gate.baseline.as_deref().map(read_report).transpose()?;
    let jobs = (a.jobs as usize).min(todo.len().max(1));
    // A Slurm task gets the CPUs it asked for, whatever the node has.
    let cores = std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    writeln!(
        out,
        "semloc batch: {} recordings{} with {jobs} at a time into {}; {}",
        todo.len(),
        shard.map_or(String::new(), |(i, n)| format!(" (shard {i}/{n} of {})", names.len())),
        dir.display(),
        settings_line(&a.settings)
    )?;
    let results: Mutex<Vec<Option<RecordingResult>>> = Mutex::new(vec![None; todo.len()]);
    let next = AtomicUsize::new(0);
    let printed = Mutex::new(());
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let mut workers = Vec::new();
        for _ in 0..jobs {
            // Each worker's replays share its slice of the cores.
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads((cores / jobs).max(1))
                .build()
                .context("cannot start the worker threads")?;
            let (todo, results, next, printed, dir) = (&todo, &results, &next, &printed, &dir);
            workers.push(scope.spawn(move || {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(entry) = todo.get(k) else { break };
                    let result = pool.install(|| replay_entry(entry, a, dir));
                    if !a.quiet {
                        let _guard = printed.lock();
                        eprintln!("  {}", one_line(&result));
                    }
                    results.lock().expect("no worker panicked while holding the results")[k] = Some(result);
                }
            }));
        }
        for w in workers {
            if w.join().is_err() {
                bail!("a batch worker panicked");
            }
        }
        Ok(())
    })?;
    let recordings = results.into_inner().expect("the workers are done").into_iter().flatten().collect();
    let report = BatchReport {
        manifest: names,
        shard,
        settings: settings_line(&a.settings),
        commands: vec![command_line()],
        recordings,
    };
    finish(&report, &dir, baseline.as_ref(), &thresholds, out)
}

/// The files the batch writes into a recording's folder.
fn own_files(folder: &Path, name: &str) -> [PathBuf; 3] {
    [folder.join(format!("{name}.rrd")), folder.join("summary.json"), folder.join("plot.png")]
}

/// One recording into `dir/NAME/`: the replay (quiet), its summary and
/// plot. The batch's own files from an earlier run are removed first
/// (nothing else in the folder is touched). An error, or a panic, becomes
/// the result's, and what this run wrote is removed again.
fn replay_entry(e: &Entry, a: &RunArgs, dir: &Path) -> RecordingResult {
    let folder = dir.join(&e.name);
    let clear = || {
        for f in own_files(&folder, &e.name) {
            std::fs::remove_file(f).ok();
        }
    };
    let run = || -> anyhow::Result<RecordingResult> {
        clear();
        std::fs::create_dir_all(&folder).with_context(|| format!("{}: cannot create", folder.display()))?;
        let map = match &e.map {
            Some(m) => m.clone(),
            None => map_of(&e.recording)?,
        };
        let settings =
            Settings { config: e.config.clone().or_else(|| a.settings.config.clone()), ..a.settings.clone() };
        let [rrd, summary_json, plot] = own_files(&folder, &e.name);
        let sink = if a.no_rrd { Sink::Nothing } else { Sink::File(rrd) };
        let job = Job {
            recording: &e.recording,
            map: &map,
            settings: &settings,
            initial_pose: None,
            sink,
            quiet: true,
            print_config: false,
            explain: Vec::new(),
        };
        let Outcome { summary, data, map } = super::replay::replay(&job)?;
        super::replay::write_files(&summary, &data, &map, Some(&summary_json), Some(&plot))?;
        Ok(RecordingResult::of(&e.name, &summary))
    };
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(anyhow::anyhow!("the replay panicked (a bug in semloc; please report it): {what}"))
    });
    outcome.unwrap_or_else(|err| {
        clear();
        // Only when nothing else is in it.
        std::fs::remove_dir(&folder).ok();
        RecordingResult::failed(&e.name, &e.recording.display().to_string(), super::error_text(&err))
    })
}

fn one_line(r: &RecordingResult) -> String {
    match &r.error {
        Some(e) => format!("{}: error: {e}", r.name),
        None => format!(
            "{}: {} frames, {}, RMSE after convergence {}",
            r.name,
            r.frames,
            r.time_to_convergence_s.map_or("never converged".into(), |t| format!("converged after {t:.1} s")),
            r.rmse_m.map_or("-".into(), |m| format!("{m:.3} m"))
        ),
    }
}

fn read_report(dir: &Path) -> anyhow::Result<BatchReport> {
    let path = if dir.is_dir() { dir.join("report.json") } else { dir.to_path_buf() };
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("{}: cannot read the batch report", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a semloc batch report.json", path.display()))
}

fn merge(m: &MergeArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let thresholds = m.gate.thresholds()?;
    let mut inputs = Vec::new();
    for dir in &m.inputs {
        let shards: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("{}: cannot read the folder", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path().join("report.json")))
            .filter(|p| {
                p.parent().and_then(|d| d.file_name()).is_some_and(|n| n.to_string_lossy().starts_with("shard-"))
                    && p.exists()
            })
            .collect();
        let mut reports = match (dir.join("report.json").exists(), shards.is_empty()) {
            (true, true) => vec![dir.join("report.json")],
            (false, false) => shards,
            (true, false) => bail!(
                "{}: holds both a report.json and shard-*/report.json; name the shard folders (or the report) to merge",
                dir.display()
            ),
            (false, true) => bail!("{}: holds no report.json and no shard-*/report.json", dir.display()),
        };
        reports.sort();
        for path in reports {
            inputs.push((path.display().to_string(), read_report(&path)?));
        }
    }
    let report = batch::merge(inputs, command_line())?;
    std::fs::create_dir_all(&m.output_dir).with_context(|| format!("{}: cannot create", m.output_dir.display()))?;
    let baseline = m.gate.baseline.as_deref().map(read_report).transpose()?;
    finish(&report, &m.output_dir, baseline.as_ref(), &thresholds, out)
}

/// Writes report.json / .md / .png, prints the report, and fails naming the
/// recordings that failed or regressed.
fn finish(
    report: &BatchReport,
    dir: &Path,
    baseline: Option<&BatchReport>,
    t: &Thresholds,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    let deltas: Option<Vec<Delta>> = baseline.map(|b| batch::compare(b, report, t));
    // report.json: the report and, for readers, its totals (recomputed from the recordings when read back).
    let mut json = serde_json::to_value(report)?;
    json["totals"] = serde_json::to_value(report.totals())?;
    write(&dir.join("report.json"), &(serde_json::to_string_pretty(&json)? + "\n"))?;
    let md = report.markdown(deltas.as_deref());
    write(&dir.join("report.md"), &md)?;
    write_png(&dir.join("report.png"), report, baseline)?;
    writeln!(out, "{md}")?;
    let failed: Vec<&str> = report.recordings.iter().filter(|r| r.error.is_some()).map(|r| r.name.as_str()).collect();
    let regressed: Vec<String> = deltas
        .iter()
        .flatten()
        .filter(|d| !d.regressions.is_empty())
        .map(|d| format!("{} ({})", d.name, d.regressions.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("; ")))
        .collect();
    match (failed.is_empty(), regressed.is_empty()) {
        (true, true) => Ok(()),
        (false, true) => {
            bail!("{} of {} recordings failed: {}", failed.len(), report.recordings.len(), failed.join(", "))
        }
        (true, false) => {
            bail!("{} recordings regressed against the baseline: {}", regressed.len(), regressed.join(", "))
        }
        (false, false) => bail!(
            "{} recordings failed ({}) and {} regressed against the baseline: {}",
            failed.len(),
            failed.join(", "),
            regressed.len(),
            regressed.join(", ")
        ),
    }
}

fn write_png(path: &Path, r: &BatchReport, baseline: Option<&BatchReport>) -> anyhow::Result<()> {
    let labels: Vec<String> = r.recordings.iter().map(|x| x.name.clone()).collect();
    let of = |rep: &BatchReport, f: fn(&RecordingResult) -> Option<f64>| -> Vec<Option<f64>> {
        labels.iter().map(|n| rep.recordings.iter().find(|x| &x.name == n).and_then(f)).collect()
    };
    let series = |f: fn(&RecordingResult) -> Option<f64>| {
        let mut s = Vec::new();
        if let Some(b) = baseline {
            s.push(("baseline".to_string(), of(b, f)));
        }
        s.push(("this batch".to_string(), of(r, f)));
        s
    };
    write_bars_png(
        path,
        &labels,
        &[
            Bars { title: "position RMSE after convergence".into(), y_desc: "m".into(), series: series(|x| x.rmse_m) },
            Bars { title: "time to converge".into(), y_desc: "s".into(), series: series(|x| x.time_to_convergence_s) },
        ],
    )?;
    Ok(())
}
