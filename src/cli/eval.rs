//! `semloc eval`: the paper's Table I, Fig. 6 and a scaling study from fresh
//! simulations (`eval`), written as JSON, CSV, Markdown and PNG into an
//! output folder; `--shard I/N` runs a deterministic slice of the grid and
//! `semloc eval merge` puts slices back together; `--results-md` writes the
//! results page (with the command that made it).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use rayon::prelude::*;

use super::{command_line, write_text as write};
use semloc::eval::study::{self, Results, Spec, cells};
use semloc::eval::{self, Cell, CellResult, table};
use semloc::likelihood::LikelihoodMethod;
use semloc::report::plot::{Panel, write_lines_png};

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
    /// Combine the results.json of shards into one set of outputs.
    Merge(MergeArgs),
    /// The mapping study: `semloc map`'s method on fresh simulations, scored against the true map, replayed with the built map, and change detection.
    Mapping(MappingArgs),
}

#[derive(Debug, clap::Args)]
pub struct MappingArgs {
    /// Scenarios (default: hallway, fig4 and office, each also realistic).
    #[arg(long, value_delimiter = ',')]
    pub scenarios: Vec<String>,
    /// Seeds 1..=N per scenario.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub seeds: u64,
    /// Frames per run (default: each scenario's).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub frames: Option<usize>,
    /// Leave out the replays of a second run with the built and the true map.
    #[arg(long)]
    pub no_replays: bool,
    /// Leave out change detection.
    #[arg(long)]
    pub no_changes: bool,
    /// One seed at a time (the mapping times as on an otherwise idle machine; each map still uses every core).
    #[arg(long)]
    pub sequential: bool,
    /// Nats a landmark must explain to exist (default: BIC, ln of the detections).
    #[arg(long)]
    pub penalty_nats: Option<f64>,
    /// The built maps also declare the free space: the mapping run's path swept by this radius (m), as `semloc map --free-space-radius-m`.
    #[arg(long)]
    pub free_space_radius_m: Option<f64>,
    /// Leave out built landmarks less precise than this (m, sd along the major axis).
    #[arg(long, default_value_t = semloc::mapping::MappingParams::default().max_position_sd_m)]
    pub max_position_sd_m: f64,
    /// Side of the birth grid's cells (m).
    #[arg(long, default_value_t = semloc::mapping::MappingParams::default().cell_m)]
    pub cell_m: f64,
    /// Also map each world from 1..=N runs (the first the study's, the others with fresh noise), beside the
    /// known-association limit of the same runs; replay the second run with the N-run map; and detect the changes
    /// from one and two runs after them (whatever --no-replays and --no-changes say of the single-run study; 0: not run).
    #[arg(long, default_value_t = 0)]
    pub runs: usize,
    /// Where results.json and table.md go.
    #[arg(long, default_value = "eval-mapping")]
    pub output_dir: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// results.json files written by `semloc eval --shard I/N`.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    #[arg(long, default_value = "eval-results")]
    pub output_dir: PathBuf,
    /// Also write the results page here.
    #[arg(long)]
    pub results_md: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// A grid small enough for CI: fig4, RFS(G) and MLD(G) at 2000 particles, 2 seeds, 150 frames (and Fig. 6 over the same).
    #[arg(long, conflicts_with_all = ["scenarios", "seeds", "frames", "fig6_seeds"])]
    pub quick: bool,
    /// Scenarios of the Table I grid.
    #[arg(long, value_delimiter = ',', default_value = "hallway,fig4,fig9")]
    pub scenarios: Vec<String>,
    /// Seeds 1..=N per Table I column (fresh simulations).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    pub seeds: u64,
    /// Frames per run (default: each scenario's).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub frames: Option<usize>,
    /// Also Fig. 6: fig4, RMSE per iteration across this many seeds for RFS(L), RFS(G) and MLD(G) (the plain filter), and for the default filter's RFS(G), without and with a tempered search.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub fig6_seeds: Option<u64>,
    /// Also the scaling study: update time against particles (fig4) and object density (fig5) per likelihood method.
    #[arg(long)]
    pub scaling: bool,
    /// Also the global-localization study (beyond the paper) over seeds 1..=N: hallway, fig4, fig9 and office, RFS(G) at the default particle budget, the default filter, the plain one and each technique off in turn (on fig9 also the copy of the path the exact alias posterior favours).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub global_seeds: Option<u64>,
    /// Also the kidnapping study over seeds 1..=N: fig4 from a local start, the robot carried away at frame 150; the default filter, the plain one, the default without its check, and a reference detector knowing both poses (how much the frames after the kidnapping tell).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub kidnap_seeds: Option<u64>,
    /// Also the sim-to-real study over seeds 1..=N: hallway, fig4 and office as the model draws them and realistic
    /// (`NAME-realistic`), the default filter and the plain reference, local and global start.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub realistic_seeds: Option<u64>,
    /// Leave out the Table I grid (run only the studies asked for).
    #[arg(long, conflicts_with = "quick")]
    pub skip_table1: bool,
    /// Likelihood method of the grid runs.
    #[arg(long, default_value_t = LikelihoodMethod::Auto, value_parser = super::choice::<LikelihoodMethod>())]
    pub likelihood: LikelihoodMethod,
    /// One run at a time (each filter still uses every core): update times as on an otherwise idle machine.
    #[arg(long)]
    pub sequential: bool,
    /// Run only slice I of N (0-based), e.g. `--shard 0/4`; combine with `semloc eval merge`.
    #[arg(long, value_parser = |s: &str| semloc::shard::parse(s))]
    pub shard: Option<(usize, usize)>,
    #[arg(long, default_value = "eval-results")]
    pub output_dir: PathBuf,
    /// Also write the results page here (e.g. docs/results.md).
    #[arg(long)]
    pub results_md: Option<PathBuf>,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    match &args.merge {
        Some(MergeCommand::Merge(m)) => merge(m, out),
        Some(MergeCommand::Mapping(m)) => mapping(m, out),
        None => run_grid(&args.run, out),
    }
}

fn run_grid(a: &RunArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let mut scenarios: Vec<String> = Vec::new();
    for s in &a.scenarios {
        semloc::sim::scenarios::scenario(s, 1).context("--scenarios")?;
        if !scenarios.contains(s) {
            scenarios.push(s.clone());
        }
    }
    // Where the outputs go, before hours of runs.
    prepare_outputs(&a.output_dir, a.results_md.as_deref())?;
    let spec = Spec {
        quick: a.quick,
        scenarios,
        seeds: a.seeds,
        frames: a.frames,
        fig6_seeds: a.fig6_seeds,
        scaling: a.scaling,
        likelihood: a.likelihood.name().into(),
        sequential: a.sequential,
        global_seeds: a.global_seeds,
        kidnap_seeds: a.kidnap_seeds,
        skip_table1: a.skip_table1,
        realistic_seeds: a.realistic_seeds,
    }
    .with_quick_grid();
    let mut todo = cells(&spec);
    if let Some((i, n)) = a.shard {
        todo = semloc::shard::slice(todo, i, n);
    }
    writeln!(
        out,
        "semloc eval: {} runs{}",
        todo.len(),
        a.shard.map_or(String::new(), |(i, n)| format!(" (shard {i}/{n})"))
    )?;
    // In parallel across cores (each filter also uses the pool) unless
    // --sequential; results do not depend on it, only the update times do.
    let one = |c: &Cell| {
        eval::run_cell(c, spec.frames_of(c), a.likelihood)
            .map_err(|e| anyhow::anyhow!("{} {} seed {}: {e}", c.scenario, c.column.label(), c.seed))
    };
    let results: Vec<CellResult> = if spec.sequential {
        todo.iter().map(one).collect::<anyhow::Result<_>>()?
    } else {
        todo.par_iter().map(one).collect::<anyhow::Result<_>>()?
    };
    // Timing study: run alone, one point at a time, in the first shard only.
    let scaling = if spec.scaling && a.shard.is_none_or(|(i, _)| i == 0) {
        study::scaling_study(spec.quick, |row, seconds| {
            eprintln!(
                "scaling: {} {} {} particles: {} ({seconds:.1} s)",
                row.scenario,
                row.method,
                row.particles,
                row.median_ms
                    .map_or_else(|| row.error.clone().unwrap_or_default(), |ms| format!("{ms:.2} ms per step"))
            )
        })?
    } else {
        Vec::new()
    };
    let command = command_line();
    let results = Results { spec, commands: vec![command], shard: a.shard, cells: results, scaling };
    write_outputs(&results, &a.output_dir, a.results_md.as_deref(), out)
}

fn merge(m: &MergeArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let mut inputs = Vec::new();
    for path in &m.inputs {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
        let r: Results = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a semloc eval results.json", path.display()))?;
        inputs.push((path.display().to_string(), r));
    }
    let r = study::merge(inputs, command_line())?;
    prepare_outputs(&m.output_dir, m.results_md.as_deref())?;
    write_outputs(&r, &m.output_dir, m.results_md.as_deref(), out)
}

fn mapping(a: &MappingArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    use semloc::eval::mapping::{self, Parts, SCENARIOS};
    let scenarios: Vec<String> =
        if a.scenarios.is_empty() { SCENARIOS.iter().map(|s| s.to_string()).collect() } else { a.scenarios.clone() };
    for s in &scenarios {
        semloc::sim::scenarios::scenario(s, 1).context("--scenarios")?;
    }
    std::fs::create_dir_all(&a.output_dir).with_context(|| format!("{}: cannot create", a.output_dir.display()))?;
    let parts = Parts {
        replays: !a.no_replays,
        changes: !a.no_changes,
        frames: a.frames,
        free_space_radius_m: a.free_space_radius_m,
        filters: &mapping::REPLAY_FILTERS,
    };
    let todo: Vec<(String, u64)> =
        scenarios.iter().flat_map(|s| (1..=a.seeds).map(move |seed| (s.clone(), seed))).collect();
    writeln!(out, "semloc eval mapping: {} runs", todo.len())?;
    let params = semloc::mapping::MappingParams {
        penalty_nats: a.penalty_nats,
        cell_m: a.cell_m,
        max_position_sd_m: a.max_position_sd_m,
        ..semloc::mapping::MappingParams::default()
    };
    let one = |(s, seed): &(String, u64)| {
        let r = mapping::run_seed(s, *seed, &params, parts).map_err(|e| anyhow::anyhow!("{s} seed {seed}: {e}"));
        if let Ok(r) = &r {
            eprintln!(
                "{s} seed {seed}: {} of {} recalled, {} spurious of {}, {:.2} s",
                r.score.recalled, r.score.eligible, r.score.spurious, r.score.built, r.mapping_s
            );
        }
        r
    };
    let results: Vec<mapping::MappingSeed> = if a.sequential {
        todo.iter().map(one).collect::<anyhow::Result<_>>()?
    } else {
        todo.par_iter().map(one).collect::<anyhow::Result<_>>()?
    };
    // The kidnapping with the true map exact and hand-made (the rival hypothesis's part).
    let kidnapping: Vec<mapping::KidnapRun> = if parts.replays {
        let runs: Vec<(u64, bool)> = (1..=a.seeds).flat_map(|s| [(s, false), (s, true)]).collect();
        let one = |&(s, hand_made): &(u64, bool)| mapping::kidnap_run(s, hand_made);
        if a.sequential {
            runs.iter().map(one).collect::<Result<_, _>>()?
        } else {
            runs.par_iter().map(one).collect::<Result<_, _>>()?
        }
    } else {
        Vec::new()
    };
    // Several runs per world (issue 33's study).
    let runs: Vec<semloc::eval::runs::RunsSeed> = if a.runs > 0 {
        let one = |(s, seed): &(String, u64)| {
            let r = semloc::eval::runs::runs_seed(s, *seed, a.runs, &params, a.frames)
                .map_err(|e| anyhow::anyhow!("{s} seed {seed}, {} runs: {e}", a.runs));
            if let Ok(r) = &r
                && let Some(m) = r.maps.last()
            {
                eprintln!(
                    "{s} seed {seed}, {} runs: {} of {} recalled, {} spurious of {}, {:.2} s",
                    m.runs, m.score.recalled, m.score.eligible, m.score.spurious, m.score.built, m.mapping_s
                );
            }
            r
        };
        if a.sequential {
            todo.iter().map(one).collect::<anyhow::Result<_>>()?
        } else {
            todo.par_iter().map(one).collect::<anyhow::Result<_>>()?
        }
    } else {
        Vec::new()
    };
    let mut table_md = mapping::table_markdown(&results);
    if !kidnapping.is_empty() {
        table_md += &format!("\n{}", mapping::kidnap_table_markdown(&kidnapping));
    }
    if !runs.is_empty() {
        table_md += &format!("\n{}", semloc::eval::runs::table_markdown(&runs));
    }
    #[derive(serde::Serialize)]
    struct Written<'a> {
        command: String,
        results: &'a [mapping::MappingSeed],
        kidnapping: &'a [mapping::KidnapRun],
        #[serde(skip_serializing_if = "<[_]>::is_empty")]
        runs: &'a [semloc::eval::runs::RunsSeed],
    }
    write(
        &a.output_dir.join("results.json"),
        &(serde_json::to_string_pretty(&Written {
            command: command_line(),
            results: &results,
            kidnapping: &kidnapping,
            runs: &runs,
        })? + "\n"),
    )?;
    write(&a.output_dir.join("table.md"), &table_md)?;
    writeln!(out, "{table_md}")?;
    Ok(())
}

/// Creates the output folder and the results page's folder.
fn prepare_outputs(dir: &Path, results_md: Option<&Path>) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    if let Some(parent) = results_md.and_then(Path::parent).filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("{}: cannot create", parent.display()))?;
    }
    Ok(())
}

/// results.json, results.csv, table.md, fig6.csv/png, scaling.csv/png, and the results page.
fn write_outputs(r: &Results, dir: &Path, results_md: Option<&Path>, out: &mut dyn Write) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    write(&dir.join("results.json"), &(serde_json::to_string_pretty(r)? + "\n"))?;
    write(&dir.join("results.csv"), &table::results_csv(&r.cells))?;
    let table_md = study::tables_markdown(r);
    write(&dir.join("table.md"), &table_md)?;
    writeln!(out, "{table_md}")?;
    let fig6 = study::fig6_curves(r);
    if let Some(n) = r.spec.fig6_seeds {
        write(&dir.join("fig6.csv"), &table::fig6_csv(&fig6))?;
        let series = |pick: fn(&(usize, f64, f64)) -> f64| -> Vec<(String, Vec<(f64, f64)>)> {
            fig6.iter()
                .map(|(name, rows)| (name.clone(), rows.iter().map(|row| (row.0 as f64, pick(row))).collect()))
                .collect()
        };
        let panel = |title: &str, y: &str, s| Panel {
            title: title.into(),
            x_desc: "iteration".into(),
            y_desc: y.into(),
            log_x: false,
            log_y: true,
            series: s,
        };
        write_lines_png(
            &dir.join("fig6.png"),
            &[
                panel(
                    &format!("fig4: position RMSE per iteration over {n} seeds"),
                    "position RMSE (m, log scale)",
                    series(|row| row.1),
                ),
                panel(
                    &format!("fig4: orientation RMSE per iteration over {n} seeds"),
                    "orientation RMSE (deg, log scale)",
                    series(|row| row.2),
                ),
            ],
        )?;
    }
    if !r.scaling.is_empty() {
        write(&dir.join("scaling.csv"), &table::scaling_csv(&r.scaling))?;
        let mut by_method: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
        for row in r.scaling.iter().filter(|row| row.scenario == "fig4") {
            if let Some(ms) = row.median_ms {
                by_method.entry(row.method.as_str()).or_default().push((row.particles as f64, ms));
            }
        }
        write_lines_png(
            &dir.join("scaling.png"),
            &[Panel {
                title: "fig4: filter update time against particles, per likelihood method".into(),
                x_desc: "particles (log scale)".into(),
                y_desc: "median update time (ms, log scale)".into(),
                log_x: true,
                log_y: true,
                series: by_method.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            }],
        )?;
    }
    if let Some(path) = results_md {
        let links = study::PageLinks {
            fig6_csv: relative_to(path, &dir.join("fig6.csv")),
            fig6_png: relative_to(path, &dir.join("fig6.png")),
            scaling_csv: relative_to(path, &dir.join("scaling.csv")),
            scaling_png: relative_to(path, &dir.join("scaling.png")),
        };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        write(path, &study::results_page(r, &table_md, &links, &fig6, cores))?;
    }
    Ok(())
}

/// `target` as a link from the folder of `page` (both exist or are about to:
/// their folders are resolved on disk).
fn relative_to(page: &Path, target: &Path) -> String {
    let resolve = |p: &Path| -> Option<PathBuf> {
        let parent = p.parent().filter(|x| !x.as_os_str().is_empty()).unwrap_or(Path::new("."));
        Some(parent.canonicalize().ok()?.join(p.file_name()?))
    };
    let (Some(from), Some(to)) = (resolve(page), resolve(target)) else { return target.to_string_lossy().into_owned() };
    let from: Vec<_> = from.parent().map(|p| p.components().collect()).unwrap_or_default();
    let to: Vec<_> = to.components().collect();
    let common = from.iter().zip(&to).take_while(|(a, b)| a == b).count();
    let mut link = PathBuf::new();
    (common..from.len()).for_each(|_| link.push(".."));
    to[common..].iter().for_each(|c| link.push(c));
    link.to_string_lossy().into_owned()
}
