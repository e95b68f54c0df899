//! `semloc eval`: the paper's Table I, Fig. 6 and a scaling study from fresh
//! simulations (`eval`), written as JSON, CSV, Markdown and PNG into an
//! output folder; `--shard I/N` runs a deterministic slice of the grid and
//! `semloc eval merge` puts slices back together; `--results-md` writes the
//! results page (with the command that made it).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::eval::{self, Assoc, Cell, CellResult, Column, Init, ScalingRow, table};
use crate::likelihood::LikelihoodMethod;
use crate::report::plot::{Panel, write_lines_png};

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
    /// Leave out the Table I grid (run only the studies asked for).
    #[arg(long, conflicts_with = "quick")]
    pub skip_table1: bool,
    /// Likelihood method of the grid runs.
    #[arg(long, default_value = "auto", value_parser = super::likelihood::parse_method)]
    pub likelihood: LikelihoodMethod,
    /// One run at a time (each filter still uses every core): update times as on an otherwise idle machine.
    #[arg(long)]
    pub sequential: bool,
    /// Run only slice I of N (0-based), e.g. `--shard 0/4`; combine with `semloc eval merge`.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    #[arg(long, default_value = "eval-results")]
    pub output_dir: PathBuf,
    /// Also write the results page here (e.g. docs/results.md).
    #[arg(long)]
    pub results_md: Option<PathBuf>,
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--shard {s:?}: expected I/N with 0 <= I < N");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

/// What a grid is: stored with its results so shards can be checked and merged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spec {
    pub quick: bool,
    pub scenarios: Vec<String>,
    pub seeds: u64,
    pub frames: Option<usize>,
    pub fig6_seeds: Option<u64>,
    pub scaling: bool,
    pub likelihood: String,
    /// Runs one at a time (else in parallel): how UT was measured.
    #[serde(default)]
    pub sequential: bool,
    #[serde(default)]
    pub global_seeds: Option<u64>,
    #[serde(default)]
    pub kidnap_seeds: Option<u64>,
    #[serde(default)]
    pub skip_table1: bool,
}

use crate::eval::{GLOBAL_SCENARIOS, KIDNAP};

/// The global study's columns: every study filter at the default budget,
/// then the default and the plain filter at Table I's RFS(G) particle count
/// where the paper has one (the Table I comparison of the default filter),
/// and on maps that repeat themselves the exact alias posterior's choice.
fn global_columns(scenario: &str) -> Vec<Column> {
    let at = |filter, particles| Column { filter, ..Column::plain(Assoc::Rfs, Init::Global, particles) };
    let mut columns: Vec<Column> = eval::Filter::STUDY.map(|f| at(f, crate::filter::DEFAULT_PARTICLES)).to_vec();
    if let Some(paper) = eval::table1_columns(scenario).into_iter().find(|c| c.association == Assoc::Rfs && c.init == Init::Global)
        && table::paper_table1(scenario).is_some()
    {
        columns.extend([at(eval::Filter::Adaptive, paper.particles), at(eval::Filter::Plain, paper.particles)]);
    }
    // Where the map repeats itself, the copy the exact alias posterior favours.
    if !crate::sim::scenarios::aliases(scenario).is_empty() {
        columns.push(at(eval::Filter::AliasOracle, 0));
    }
    columns
}

/// The default, the paper's filter, the default without its check, and the
/// clairvoyant reference detector (how much the frames after the kidnapping tell).
fn kidnap_columns(_: &str) -> Vec<Column> {
    let mut columns: Vec<Column> = [eval::Filter::Adaptive, eval::Filter::Plain, eval::Filter::NoCheck]
        .map(|filter| Column { filter, ..Column::plain(Assoc::Rfs, Init::Local, crate::filter::DEFAULT_PARTICLES) })
        .to_vec();
    columns.push(Column { filter: eval::Filter::KidnapOracle, ..Column::plain(Assoc::Rfs, Init::Local, 0) });
    columns
}

/// The contents of results.json.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub spec: Spec,
    /// The command line that made these results (for a merge: every shard's).
    pub commands: Vec<String>,
    pub shard: Option<(usize, usize)>,
    pub cells: Vec<CellResult>,
    pub scaling: Vec<ScalingRow>,
}

const QUICK_PARTICLES: usize = 2000;
const QUICK_FRAMES: usize = 150;

fn quick_columns(_: &str) -> Vec<Column> {
    [Assoc::Mld, Assoc::Rfs].map(|association| Column::plain(association, Init::Global, QUICK_PARTICLES)).to_vec()
}

fn fig6_columns(spec: &Spec) -> Vec<Column> {
    if spec.quick {
        return quick_columns("fig4");
    }
    let all = eval::table1_columns("fig4");
    // The paper's three curves (plain filter), then semloc's default at
    // RFS(G)'s count, without and with a tempered search.
    vec![all[3], all[4], all[1], Column { filter: eval::Filter::Adaptive, ..all[4] }, Column { filter: eval::Filter::Tempered, ..all[4] }]
}

/// Every cell of a spec: Table I's grid, then Fig. 6's (without repeats), in a fixed order.
fn cells(spec: &Spec) -> Vec<Cell> {
    let seeds: Vec<u64> = (1..=spec.seeds).collect();
    let mut cells = if spec.quick {
        eval::grid(&["fig4".to_string()], quick_columns, &seeds)
    } else if spec.skip_table1 {
        Vec::new()
    } else {
        eval::grid(&spec.scenarios, eval::table1_columns, &seeds)
    };
    if let Some(n) = spec.global_seeds {
        let names: Vec<String> = GLOBAL_SCENARIOS.iter().map(|s| s.to_string()).collect();
        // The plain RFS(G) runs at Table I's count are Table I's own: run once.
        for c in eval::grid(&names, global_columns, &(1..=n).collect::<Vec<_>>()) {
            if !cells.contains(&c) {
                cells.push(c);
            }
        }
    }
    if let Some(n) = spec.kidnap_seeds {
        let seeds: Vec<u64> = (1..=n).collect();
        cells.extend(eval::grid(&[KIDNAP.0.to_string()], kidnap_columns, &seeds).into_iter().map(|c| Cell { kidnap_frame: Some(KIDNAP.1), ..c }));
    }
    if let Some(n) = spec.fig6_seeds {
        let seeds: Vec<u64> = (1..=n).collect();
        for c in eval::grid(&["fig4".to_string()], |_| fig6_columns(spec), &seeds) {
            if !cells.contains(&c) {
                cells.push(c);
            }
        }
    }
    cells
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    match &args.merge {
        Some(MergeCommand::Merge(m)) => merge(m, out),
        None => run_grid(&args.run, out),
    }
}

fn run_grid(a: &RunArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let mut scenarios: Vec<String> = Vec::new();
    for s in &a.scenarios {
        crate::sim::scenarios::scenario(s, 1).map_err(anyhow::Error::msg).context("--scenarios")?;
        if !scenarios.contains(s) {
            scenarios.push(s.clone());
        }
    }
    // Where the outputs go, before hours of runs.
    prepare_outputs(&a.output_dir, a.results_md.as_deref())?;
    let spec = Spec {
        quick: a.quick,
        scenarios: if a.quick { vec!["fig4".into()] } else { scenarios },
        seeds: if a.quick { 2 } else { a.seeds },
        frames: if a.quick { Some(QUICK_FRAMES) } else { a.frames },
        fig6_seeds: if a.quick { Some(2) } else { a.fig6_seeds },
        scaling: a.scaling,
        likelihood: a.likelihood.name().into(),
        sequential: a.sequential,
        global_seeds: a.global_seeds,
        kidnap_seeds: a.kidnap_seeds,
        skip_table1: a.skip_table1,
    };
    let mut todo = cells(&spec);
    if let Some((i, n)) = a.shard {
        todo = eval::shard(todo, i, n);
    }
    writeln!(out, "semloc eval: {} runs{}", todo.len(), a.shard.map_or(String::new(), |(i, n)| format!(" (shard {i}/{n})")))?;
    // In parallel across cores (each filter also uses the pool) unless
    // --sequential; results do not depend on it, only the update times do.
    let one = |c: &Cell| eval::run_cell(c, if c.kidnap_frame.is_some() { Some(KIDNAP.2) } else { spec.frames }, a.likelihood).map_err(|e| anyhow::anyhow!("{} {} seed {}: {e}", c.scenario, c.column.label(), c.seed));
    let results: Vec<CellResult> =
        if spec.sequential { todo.iter().map(one).collect::<anyhow::Result<_>>()? } else { todo.par_iter().map(one).collect::<anyhow::Result<_>>()? };
    // Timing study: run alone, one point at a time, in the first shard only.
    let scaling = if spec.scaling && a.shard.is_none_or(|(i, _)| i == 0) { scaling_study(spec.quick)? } else { Vec::new() };
    let command = command_line();
    let results = Results { spec, commands: vec![command], shard: a.shard, cells: results, scaling };
    write_outputs(&results, &a.output_dir, a.results_md.as_deref(), out)
}

/// Update time per likelihood method: against particles on fig4, and at fig5's object density.
fn scaling_study(quick: bool) -> anyhow::Result<Vec<ScalingRow>> {
    let (counts, frames): (&[usize], usize) = if quick { (&[1000, 5000], 12) } else { (&[1000, 5000, 20_000, 50_000, 100_000, 200_000], 25) };
    let mut rows = Vec::new();
    for method in LikelihoodMethod::ALL {
        for (scenario, n) in counts.iter().map(|&n| ("fig4", n)).chain([("fig5", 5000)]) {
            let started = std::time::Instant::now();
            if scenario == "fig5" && method == LikelihoodMethod::Theorem1Ryser {
                // Its (n + m)-square permanent reaches n + m = 30 there: 2^30 terms per particle and frame.
                rows.push(ScalingRow {
                    scenario: scenario.into(),
                    method: method.name().into(),
                    particles: n,
                    median_ms: None,
                    objects_per_frame: 0.0,
                    detections_per_frame: 0.0,
                    error: Some("not run: n + m reaches 30 (2^30 terms per particle and frame; a minute for the first frames alone)".into()),
                });
                continue;
            }
            let row = eval::scaling_point(scenario, method, n, frames).map_err(anyhow::Error::msg)?;
            eprintln!(
                "scaling: {scenario} {method} {n} particles: {} ({:.1} s)",
                row.median_ms.map_or_else(|| row.error.clone().unwrap_or_default(), |ms| format!("{ms:.2} ms per step")),
                started.elapsed().as_secs_f64()
            );
            rows.push(row);
        }
    }
    Ok(rows)
}

fn merge(m: &MergeArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let mut merged: Option<Results> = None;
    let mut seen_shards = Vec::new();
    for path in &m.inputs {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
        let r: Results = serde_json::from_str(&text).with_context(|| format!("{}: not a semloc eval results.json", path.display()))?;
        seen_shards.push(r.shard);
        match &mut merged {
            None => merged = Some(r),
            Some(acc) => {
                if acc.spec != r.spec {
                    bail!("{}: made with a different grid than {} ({:?} vs {:?})", path.display(), m.inputs[0].display(), r.spec, acc.spec);
                }
                acc.commands.extend(r.commands);
                acc.cells.extend(r.cells);
                acc.scaling.extend(r.scaling);
            }
        }
    }
    let mut r = merged.expect("at least one input (clap requires it)");
    r.commands.push(command_line());
    // Every run of the grid exactly once (copies of a run must agree).
    let mut by_cell: std::collections::HashMap<Cell, CellResult> = std::collections::HashMap::new();
    for c in std::mem::take(&mut r.cells) {
        match by_cell.get(&c.cell) {
            Some(prev) if prev.without_timing() != c.without_timing() => {
                bail!("two inputs hold different results for {} {} seed {}", c.cell.scenario, c.cell.column.label(), c.cell.seed)
            }
            Some(_) => {}
            None => {
                by_cell.insert(c.cell.clone(), c);
            }
        }
    }
    let grid = cells(&r.spec);
    let missing: Vec<String> =
        grid.iter().filter(|c| !by_cell.contains_key(c)).map(|c| format!("{} {} seed {}", c.scenario, c.column.label(), c.seed)).collect();
    if !missing.is_empty() {
        bail!("the inputs (shards {:?}) lack {} of the grid's {} runs, e.g. {}: a shard is missing", seen_shards, missing.len(), grid.len(), missing[0]);
    }
    if by_cell.len() != grid.len() {
        bail!("the inputs hold runs that are not in their grid");
    }
    r.cells = grid.iter().map(|c| by_cell.remove(c).expect("checked above")).collect();
    let mut seen = Vec::new();
    r.scaling.retain(|row| {
        let key = (row.scenario.clone(), row.method.clone(), row.particles);
        let new = !seen.contains(&key);
        seen.push(key);
        new
    });
    prepare_outputs(&m.output_dir, m.results_md.as_deref())?;
    r.shard = None;
    write_outputs(&r, &m.output_dir, m.results_md.as_deref(), out)
}

/// This process's command line, as `semloc ...`.
fn command_line() -> String {
    std::iter::once("semloc".to_string()).chain(std::env::args().skip(1)).collect::<Vec<_>>().join(" ")
}

/// Creates the output folder and the results page's folder.
fn prepare_outputs(dir: &Path, results_md: Option<&Path>) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    if let Some(parent) = results_md.and_then(Path::parent).filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("{}: cannot create", parent.display()))?;
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}

/// results.json, results.csv, table.md, fig6.csv/png, scaling.csv/png, and the results page.
fn write_outputs(r: &Results, dir: &Path, results_md: Option<&Path>, out: &mut dyn Write) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    write(&dir.join("results.json"), &(serde_json::to_string_pretty(r)? + "\n"))?;
    write(&dir.join("results.csv"), &table::results_csv(&r.cells))?;
    let table_cells: Vec<CellResult> = r
        .cells
        .iter()
        .filter(|c| c.cell.seed <= r.spec.seeds && (r.spec.quick || (!r.spec.skip_table1 && r.spec.scenarios.contains(&c.cell.scenario))))
        .filter(|c| c.cell.column.filter == eval::Filter::Plain && c.cell.kidnap_frame.is_none())
        .cloned()
        .collect();
    let table_cells: Vec<CellResult> = if r.spec.quick {
        table_cells
    } else {
        // Table I columns only (Fig. 6's runs share fig4's).
        table_cells.into_iter().filter(|c| eval::table1_columns(&c.cell.scenario).contains(&c.cell.column)).collect()
    };
    let summaries = eval::summarise(&table_cells);
    let mut table_md = if table_cells.is_empty() { String::new() } else { table::table1_markdown(&summaries) };
    let global: Vec<CellResult> = r
        .cells
        .iter()
        .filter(|c| c.cell.kidnap_frame.is_none() && c.cell.seed <= r.spec.global_seeds.unwrap_or(0))
        .filter(|c| GLOBAL_SCENARIOS.contains(&c.cell.scenario.as_str()) && global_columns(&c.cell.scenario).contains(&c.cell.column))
        .cloned()
        .collect();
    let global_md = if global.is_empty() { String::new() } else { table::global_markdown(&global) };
    let kidnapped: Vec<CellResult> = r.cells.iter().filter(|c| c.cell.kidnap_frame.is_some()).cloned().collect();
    let kidnap_md = if kidnapped.is_empty() { String::new() } else { table::kidnap_markdown(&kidnapped) };
    let studies = [
        ("Global localization (beyond the paper)", &global_md, format!("Fresh simulations of seeds 1..={}, global start, RFS, at most {} particles: semloc's default filter (`adaptive`), the paper's plain filter at the same particle count, and the default with each technique off in turn; then the default and the plain filter at Table I's RFS(G) particle count (hallway 3K, fig4 5K, fig9 24K; the paper's RFS(G) PE / OE there: 0.26 m / 2.69 deg on its real hallway data, 0.72 m / 9.17 deg, 2.35 m / 4.05 deg). `converged within 60 s`: 10 consecutive frames under 1 m, the last of them at most 60 s into the recording. RMSE after convergence: from the first of those frames to the end. Where the map repeats itself (fig9), the `exact alias posterior` row is no filter: each frame it takes the true path or the copy of it shifted by one tile that the exact posterior over those copies favours (its MAP; `eval::alias`; the truth only when it leads outright, a tie counts as the copy), about where an exact filter's heaviest mode would be. It is not a strict bound: a filter may land on the truth by chance where the copies tie or the truth trails narrowly.", r.spec.global_seeds.unwrap_or(0), crate::filter::DEFAULT_PARTICLES)),
        ("Kidnapping", &kidnap_md, format!("{} from a local start; just before frame {} the robot is carried to the mirror image of its pose through the map's centre, turned round (`eval::kidnap_pose`), {} frames in all. `stopped reporting converged`: frames from the kidnapping to the filter's own first report of `uncertain` or `lost` (no ground truth used); `reported lost`: runs with a `lost` report after the kidnapping, and frames to it. `re-converged`: 10 consecutive frames under 1 m after the kidnapping, seconds from the kidnapping to the last of them. No report before the kidnapping is about a kidnapping. The `likelihood ratio knowing both poses` row is no filter but a clairvoyant reference (`eval::kidnap`): it knows the true pose and the stale track, and raises an alarm when Page's CUSUM of each frame's exact log-likelihood ratio (eq. (8)) of the other pose against the one it believes (the truth, then the stale track) reaches {} nats; its mean run to a false alarm is at least e^{} frames (up to the simulator's truncation of bearings at the field of view). For identically distributed frames no detector has a smaller worst-case mean delay at the same false-alarm rate (Lorden 1971; Moustakides 1986). It is a reference, not a bound: one run of another detector may alarm sooner by chance, and these frames are not identically distributed, so another detector may be sooner even on average. It never re-localises.", KIDNAP.0, KIDNAP.1, KIDNAP.2, eval::kidnap::CLAIRVOYANT_THRESHOLD_NATS, eval::kidnap::CLAIRVOYANT_THRESHOLD_NATS)),
    ];
    for (title, md, text) in studies {
        if !md.is_empty() {
            table_md.push_str(&format!("{}## {title}\n\n{text}\n\n{md}\n", if table_md.is_empty() { "" } else { "\n" }));
        }
    }
    write(&dir.join("table.md"), &table_md)?;
    writeln!(out, "{table_md}")?;
    let mut fig6 = Vec::new();
    if let Some(n) = r.spec.fig6_seeds {
        for column in fig6_columns(&r.spec) {
            let runs = fig6_runs(r, column);
            fig6.push((format!("{} {}K", column.label(), column.particles as f64 / 1000.0), eval::rmse_per_iteration(&runs)));
        }
        write(&dir.join("fig6.csv"), &table::fig6_csv(&fig6))?;
        let series = |pick: fn(&(usize, f64, f64)) -> f64| -> Vec<(String, Vec<(f64, f64)>)> {
            fig6.iter().map(|(name, rows)| (name.clone(), rows.iter().map(|row| (row.0 as f64, pick(row))).collect())).collect()
        };
        let panel = |title: &str, y: &str, s| Panel { title: title.into(), x_desc: "iteration".into(), y_desc: y.into(), log_x: false, log_y: true, series: s };
        write_lines_png(
            &dir.join("fig6.png"),
            &[
                panel(&format!("fig4: position RMSE per iteration over {n} seeds"), "position RMSE (m, log scale)", series(|row| row.1)),
                panel(&format!("fig4: orientation RMSE per iteration over {n} seeds"), "orientation RMSE (deg, log scale)", series(|row| row.2)),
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
        write(path, &results_page(r, &table_md, dir, path, &fig6))?;
    }
    Ok(())
}

/// Fig. 6's runs of `column`: fig4, seeds 1..=`--fig6-seeds`.
fn fig6_runs(r: &Results, column: Column) -> Vec<&CellResult> {
    let n = r.spec.fig6_seeds.unwrap_or(0);
    r.cells.iter().filter(|c| c.cell.scenario == "fig4" && c.cell.column == column && c.cell.seed <= n).collect()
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

fn results_page(r: &Results, table_md: &str, dir: &Path, page: &Path, fig6: &[(String, Vec<(usize, f64, f64)>)]) -> String {
    let mut s = String::from("# Evaluation results\n\nGenerated by `semloc eval` (do not edit by hand); made with (a merge lists its shards' commands, then its own):\n\n```\n");
    for c in &r.commands {
        s.push_str(c);
        s.push('\n');
    }
    s.push_str("```\n\n");
    if !r.spec.skip_table1 {
        s.push_str(&format!(
            "Fresh simulations per seed (seeds 1..={}), global (G) or local (L) start, the plain filter (Algorithm 1), likelihood `{}`. PE / OE: position / orientation error of the estimate against the true pose averaged over all frames (as Table I); UT: per run the median filter step (s), then the mean over seeds, measured on the machine that ran it ({} cores) {}; `converged`: seeds with 10 consecutive frames under 1 m. The paper's rows are its Table I (MATLAB, i7 2.3 GHz); `hallway` stands for its real-robot column.\n\n",
            r.spec.seeds,
            r.spec.likelihood,
            std::thread::available_parallelism().map_or(1, |n| n.get()),
            if r.spec.sequential { "with one run at a time (`--sequential`)" } else { "with the grid's runs in parallel (sharing the cores)" }
        ));
    }
    if !r.spec.skip_table1 {
        s.push_str("## Table I\n\n");
    }
    s.push_str(table_md);
    if !fig6.is_empty() {
        let curves = if r.spec.quick {
            "the quick grid's two columns with the paper's plain filter".to_string()
        } else {
            format!("the paper's three curves with its plain filter, and semloc's default filter (`adaptive`) from the same global start with as many particles, without and with a tempered search (`FilterParams::search_tempering` = {}: the likelihood to that power until the first convergence, off by default)", crate::filter::FilterParams::SEARCH_TEMPERING)
        };
        s.push_str(&format!("## Fig. 6\n\nRMSE per iteration across {} seeds of fig4 ([CSV]({}), plot below): {curves}. Per-seed PE / OE as Table I's (the error averaged over all frames of a run); the paper's Table I gives RFS(G) with 5K particles on its Fig. 4 scene PE 0.72 m, OE 9.17 deg.\n\n", r.spec.fig6_seeds.unwrap_or(0), relative_to(page, &dir.join("fig6.csv"))));
        s.push_str(&format!("![Fig. 6]({})\n\n", relative_to(page, &dir.join("fig6.png"))));
        s.push_str("| curve | per-iteration RMSE, mean over the last half: position (m) | orientation (deg) | converged seeds | per-seed PE: mean (m) | median (m) | per-seed OE: mean (deg) | median (deg) |\n|---|---|---|---|---|---|---|---|\n");
        for ((name, rows), column) in fig6.iter().zip(fig6_columns(&r.spec)) {
            let half = &rows[rows.len() / 2..];
            let n = half.len().max(1) as f64;
            let runs = fig6_runs(r, column);
            let values = |f: fn(&CellResult) -> f64| runs.iter().map(|c| f(c)).collect::<Vec<_>>();
            let median = |f| crate::report::quantile(&values(f), 0.5);
            let mean = |f| eval::Spread::of(&values(f)).mean;
            s.push_str(&format!(
                "| {name} | {:.3} | {:.2} | {}/{} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
                half.iter().map(|r| r.1).sum::<f64>() / n,
                half.iter().map(|r| r.2).sum::<f64>() / n,
                runs.iter().filter(|c| c.convergence_frame.is_some()).count(),
                runs.len(),
                mean(|c| c.pe_m),
                median(|c| c.pe_m),
                mean(|c| c.oe_deg),
                median(|c| c.oe_deg)
            ));
        }
        s.push('\n');
    }
    if !r.scaling.is_empty() {
        s.push_str(&format!(
            "## Scaling\n\nMedian filter step while tracking (local start, seed 1), per likelihood method, run one at a time ([CSV]({})). fig4: 45 objects, clutter 2; fig5: 150 objects of 5 classes, clutter 4.\n\n![scaling]({})\n\n",
            relative_to(page, &dir.join("scaling.csv")),
            relative_to(page, &dir.join("scaling.png"))
        ));
        s.push_str("| scenario | method | particles | objects / detections per frame | median step (ms) |\n|---|---|---|---|---|\n");
        for row in &r.scaling {
            let t = match (&row.median_ms, &row.error) {
                (Some(ms), _) => format!("{ms:.2}"),
                (None, Some(e)) => e.replace(['|', '\n'], " "),
                (None, None) => "-".into(),
            };
            s.push_str(&format!("| {} | {} | {} | {:.1} / {:.1} | {t} |\n", row.scenario, row.method, row.particles, row.objects_per_frame, row.detections_per_frame));
        }
    }
    s
}
