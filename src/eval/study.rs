//! The evaluation's design: which cells a `semloc eval` command line runs
//! (Table I's grid, Fig. 6, the global-localization and kidnapping studies,
//! the scaling study), the results they make, how shards merge back into
//! one grid, and the Markdown those results are reported in. No I/O: the
//! command writes the files.

use serde::{Deserialize, Serialize};

use super::{
    Cell, CellResult, Column, EvalError, Filter, GLOBAL_SCENARIOS, KIDNAP, REALISTIC_SCENARIOS, ScalingRow, Spread,
    grid, scaling_point, table, table1_columns,
};
use crate::filter::{Association, Init};
use crate::likelihood::LikelihoodMethod;
use crate::stats::quantile;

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
    #[serde(default)]
    pub realistic_seeds: Option<u64>,
}

/// The global study's columns: every study filter at the default budget,
/// then the default and the plain filter at Table I's RFS(G) particle count
/// where the paper has one (the Table I comparison of the default filter),
/// and on maps that repeat themselves the exact alias posterior's choice.
pub fn global_columns(scenario: &str) -> Vec<Column> {
    let at = |filter, particles| Column { filter, ..Column::plain(Association::Rfs, Init::Global, particles) };
    let mut columns: Vec<Column> = Filter::STUDY.map(|f| at(f, crate::filter::DEFAULT_PARTICLES)).to_vec();
    if let Some(paper) =
        table1_columns(scenario).into_iter().find(|c| c.association == Association::Rfs && c.init == Init::Global)
        && table::paper_table1(scenario).is_some()
    {
        columns.extend([at(Filter::Adaptive, paper.particles), at(Filter::Plain, paper.particles)]);
    }
    // Where the map repeats itself, the copy the exact alias posterior favours.
    if !crate::sim::scenarios::aliases(scenario).is_empty() {
        columns.push(at(Filter::AliasOracle, 0));
    }
    columns
}

/// The sim-to-real study's columns: the default filter at its budget and
/// the plain reference at its particle count, from a local and a global start.
pub fn realistic_columns(_: &str) -> Vec<Column> {
    let mut columns = Vec::new();
    for init in [Init::Local, Init::Global] {
        for (filter, particles) in [
            (Filter::Adaptive, crate::filter::DEFAULT_PARTICLES),
            (Filter::Reference, crate::filter::REFERENCE_PARTICLES),
        ] {
            columns.push(Column { filter, ..Column::plain(Association::Rfs, init, particles) });
        }
    }
    columns
}

/// The default, the paper's filter, the default without its check, and the
/// clairvoyant reference detector (how much the frames after the kidnapping tell).
pub fn kidnap_columns(_: &str) -> Vec<Column> {
    let mut columns: Vec<Column> = [Filter::Adaptive, Filter::Plain, Filter::NoCheck]
        .map(|filter| Column {
            filter,
            ..Column::plain(Association::Rfs, Init::Local, crate::filter::DEFAULT_PARTICLES)
        })
        .to_vec();
    columns.push(Column { filter: Filter::KidnapOracle, ..Column::plain(Association::Rfs, Init::Local, 0) });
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

impl Spec {
    /// `--quick` fixes the grid: fig4, 2 seeds, [`QUICK_FRAMES`] frames, and Fig. 6 over the same seeds.
    pub fn with_quick_grid(self) -> Self {
        if !self.quick {
            return self;
        }
        Self { scenarios: vec!["fig4".into()], seeds: 2, frames: Some(QUICK_FRAMES), fig6_seeds: Some(2), ..self }
    }

    /// Frames a cell runs: the kidnapping's own length, else the spec's (`None`: the scenario's).
    pub fn frames_of(&self, cell: &Cell) -> Option<usize> {
        if cell.kidnap_frame.is_some() { Some(KIDNAP.2) } else { self.frames }
    }
}

pub const QUICK_PARTICLES: usize = 2000;
pub const QUICK_FRAMES: usize = 150;

pub fn quick_columns(_: &str) -> Vec<Column> {
    [Association::Mld, Association::Rfs]
        .map(|association| Column::plain(association, Init::Global, QUICK_PARTICLES))
        .to_vec()
}

pub fn fig6_columns(spec: &Spec) -> Vec<Column> {
    if spec.quick {
        return quick_columns("fig4");
    }
    let all = table1_columns("fig4");
    // The paper's three curves (plain filter), then semloc's default at
    // RFS(G)'s count, without and with a tempered search.
    vec![
        all[3],
        all[4],
        all[1],
        Column { filter: Filter::Adaptive, ..all[4] },
        Column { filter: Filter::Tempered, ..all[4] },
    ]
}

/// Every cell of a spec: Table I's grid, then Fig. 6's (without repeats), in a fixed order.
pub fn cells(spec: &Spec) -> Vec<Cell> {
    let seeds: Vec<u64> = (1..=spec.seeds).collect();
    let mut cells = if spec.quick {
        grid(&["fig4".to_string()], quick_columns, &seeds)
    } else if spec.skip_table1 {
        Vec::new()
    } else {
        grid(&spec.scenarios, table1_columns, &seeds)
    };
    if let Some(n) = spec.global_seeds {
        let names: Vec<String> = GLOBAL_SCENARIOS.iter().map(|s| s.to_string()).collect();
        // The plain RFS(G) runs at Table I's count are Table I's own: run once.
        for c in grid(&names, global_columns, &(1..=n).collect::<Vec<_>>()) {
            if !cells.contains(&c) {
                cells.push(c);
            }
        }
    }
    if let Some(n) = spec.realistic_seeds {
        let names: Vec<String> = REALISTIC_SCENARIOS.iter().map(|s| s.to_string()).collect();
        for c in grid(&names, realistic_columns, &(1..=n).collect::<Vec<_>>()) {
            if !cells.contains(&c) {
                cells.push(c);
            }
        }
    }
    if let Some(n) = spec.kidnap_seeds {
        let seeds: Vec<u64> = (1..=n).collect();
        cells.extend(
            grid(&[KIDNAP.0.to_string()], kidnap_columns, &seeds)
                .into_iter()
                .map(|c| Cell { kidnap_frame: Some(KIDNAP.1), ..c }),
        );
    }
    if let Some(n) = spec.fig6_seeds {
        let seeds: Vec<u64> = (1..=n).collect();
        for c in grid(&["fig4".to_string()], |_| fig6_columns(spec), &seeds) {
            if !cells.contains(&c) {
                cells.push(c);
            }
        }
    }
    cells
}

/// Update time per likelihood method: against particles on fig4, and at fig5's object density.
pub fn scaling_study(quick: bool, mut progress: impl FnMut(&ScalingRow, f64)) -> Result<Vec<ScalingRow>, EvalError> {
    let (counts, frames): (&[usize], usize) =
        if quick { (&[1000, 5000], 12) } else { (&[1000, 5000, 20_000, 50_000, 100_000, 200_000], 25) };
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
            let row = scaling_point(scenario, method, n, frames)?;
            progress(&row, started.elapsed().as_secs_f64());
            rows.push(row);
        }
    }
    Ok(rows)
}

/// Merges shards' results into the whole grid: the same spec, every cell of
/// the grid exactly once (copies of a cell must agree apart from timing),
/// scaling rows without repeats. `inputs` are (name, results) in the order given.
pub fn merge(inputs: Vec<(String, Results)>, command: String) -> Result<Results, EvalError> {
    let first = inputs.first().map(|(n, _)| n.clone()).unwrap_or_default();
    let mut merged: Option<Results> = None;
    let mut seen_shards = Vec::new();
    for (name, r) in inputs {
        seen_shards.push(r.shard);
        match &mut merged {
            None => merged = Some(r),
            Some(acc) => {
                if acc.spec != r.spec {
                    return Err(EvalError::Merge(format!(
                        "{name}: made with a different grid than {first} ({:?} vs {:?})",
                        r.spec, acc.spec
                    )));
                }
                acc.commands.extend(r.commands);
                acc.cells.extend(r.cells);
                acc.scaling.extend(r.scaling);
            }
        }
    }
    let mut r = merged.ok_or_else(|| EvalError::Merge("no results to merge".into()))?;
    r.commands.push(command);
    let mut by_cell: std::collections::HashMap<Cell, CellResult> = std::collections::HashMap::new();
    for c in std::mem::take(&mut r.cells) {
        match by_cell.get(&c.cell) {
            Some(prev) if prev.without_timing() != c.without_timing() => {
                return Err(EvalError::Merge(format!(
                    "two inputs hold different results for {} {} seed {}",
                    c.cell.scenario,
                    c.cell.column.label(),
                    c.cell.seed
                )));
            }
            Some(_) => {}
            None => {
                by_cell.insert(c.cell.clone(), c);
            }
        }
    }
    let grid = cells(&r.spec);
    let missing: Vec<String> = grid
        .iter()
        .filter(|c| !by_cell.contains_key(c))
        .map(|c| format!("{} {} seed {}", c.scenario, c.column.label(), c.seed))
        .collect();
    if !missing.is_empty() {
        return Err(EvalError::Merge(format!(
            "the inputs (shards {:?}) lack {} of the grid's {} runs, e.g. {}: a shard is missing",
            seen_shards,
            missing.len(),
            grid.len(),
            missing[0]
        )));
    }
    if by_cell.len() != grid.len() {
        return Err(EvalError::Merge("the inputs hold runs that are not in their grid".into()));
    }
    r.cells = grid.iter().filter_map(|c| by_cell.remove(c)).collect();
    let mut seen = Vec::new();
    r.scaling.retain(|row| {
        let key = (row.scenario.clone(), row.method.clone(), row.particles);
        let new = !seen.contains(&key);
        seen.push(key);
        new
    });
    r.shard = None;
    Ok(r)
}

/// table.md: Table I, then the global-localization and kidnapping studies, as far as the results hold them.
pub fn tables_markdown(r: &Results) -> String {
    let table_cells: Vec<CellResult> = r
        .cells
        .iter()
        .filter(|c| {
            c.cell.seed <= r.spec.seeds
                && (r.spec.quick || (!r.spec.skip_table1 && r.spec.scenarios.contains(&c.cell.scenario)))
        })
        .filter(|c| c.cell.column.filter == Filter::Plain && c.cell.kidnap_frame.is_none())
        .cloned()
        .collect();
    let table_cells: Vec<CellResult> = if r.spec.quick {
        table_cells
    } else {
        // Table I columns only (Fig. 6's runs share fig4's).
        table_cells.into_iter().filter(|c| table1_columns(&c.cell.scenario).contains(&c.cell.column)).collect()
    };
    let summaries = super::summarise(&table_cells);
    let mut table_md = if table_cells.is_empty() { String::new() } else { table::table1_markdown(&summaries) };
    let global: Vec<CellResult> = r
        .cells
        .iter()
        .filter(|c| c.cell.kidnap_frame.is_none() && c.cell.seed <= r.spec.global_seeds.unwrap_or(0))
        .filter(|c| {
            GLOBAL_SCENARIOS.contains(&c.cell.scenario.as_str())
                && global_columns(&c.cell.scenario).contains(&c.cell.column)
        })
        .cloned()
        .collect();
    let global_md = if global.is_empty() { String::new() } else { table::global_markdown(&global) };
    let realistic: Vec<CellResult> = r
        .cells
        .iter()
        .filter(|c| c.cell.kidnap_frame.is_none() && c.cell.seed <= r.spec.realistic_seeds.unwrap_or(0))
        .filter(|c| {
            REALISTIC_SCENARIOS.contains(&c.cell.scenario.as_str())
                && realistic_columns(&c.cell.scenario).contains(&c.cell.column)
        })
        .cloned()
        .collect();
    let realistic_md = if realistic.is_empty() { String::new() } else { table::realistic_markdown(&realistic) };
    let kidnapped: Vec<CellResult> = r.cells.iter().filter(|c| c.cell.kidnap_frame.is_some()).cloned().collect();
    let kidnap_md = if kidnapped.is_empty() { String::new() } else { table::kidnap_markdown(&kidnapped) };
    let studies = [
        (
            "Global localization (beyond the paper)",
            &global_md,
            format!(
                "Fresh simulations of seeds 1..={}, global start, RFS, at most {} particles: semloc's default filter (`adaptive`), the paper's plain filter at the same particle count, and the default with each technique off in turn; then the default and the plain filter at Table I's RFS(G) particle count (hallway 3K, fig4 5K, fig9 24K; the paper's RFS(G) PE / OE there: 0.26 m / 2.69 deg on its real hallway data, 0.72 m / 9.17 deg, 2.35 m / 4.05 deg). `converged within 60 s`: 10 consecutive frames under 1 m, the last of them at most 60 s into the recording. RMSE after convergence: from the first of those frames to the end. Where the map repeats itself (fig9), the `exact alias posterior` row is no filter: each frame it takes the true path or the copy of it shifted by one tile that the exact posterior over those copies favours (its MAP; `eval::alias`; the truth only when it leads outright, a tie counts as the copy), about where an exact filter's heaviest mode would be. It is not a strict bound: a filter may land on the truth by chance where the copies tie or the truth trails narrowly.",
                r.spec.global_seeds.unwrap_or(0),
                crate::filter::DEFAULT_PARTICLES
            ),
        ),
        (
            "Sim to real (beyond the paper)",
            &realistic_md,
            format!(
                "Fresh simulations of seeds 1..={}: hallway, fig4 and office as the filter's models draw them, and each `-realistic` variant, which departs from them as real robots' recordings do (`sim::Realism::REALISTIC`, docs/recordings.md, \"Realism\": wheels 3 % and 1 % off their radius, a 5 mrad/s gyro bias that wanders, 4096-tick encoders, 3 ms stamp jitter and 1 % of the IMU and encoder samples lost, objects 0.7 m wide seen at the image edge with box centres clipped to it, scores from other densities than the model's, 5 % duplicate detections). RFS; semloc's default filter (at most {} particles) and the plain reference (`FilterParams::reference`: Algorithm 1, eq. (8) exact, noise of 5 % + 2 cm and 5 % + 1 deg per frame, the weighted mean, {} particles), from a local start (1 m / 30 deg) and a global one. Errors against the true pose. `diverged`: runs with 3 consecutive frames over 2 m after converging. `false lost`: the filter's own `lost` reports while its estimate is within 2 m of the truth, per 1,000 frames after convergence.",
                r.spec.realistic_seeds.unwrap_or(0),
                crate::filter::DEFAULT_PARTICLES,
                crate::filter::REFERENCE_PARTICLES
            ),
        ),
        (
            "Kidnapping",
            &kidnap_md,
            format!(
                "{} from a local start; just before frame {} the robot is carried to the mirror image of its pose through the map's centre, turned round (`eval::kidnap_pose`), {} frames in all. `stopped reporting converged`: frames from the kidnapping to the filter's own first report of `uncertain` or `lost` (no ground truth used); `reported lost`: runs with a `lost` report after the kidnapping, and frames to it. `re-converged`: 10 consecutive frames under 1 m after the kidnapping, seconds from the kidnapping to the last of them. No report before the kidnapping is about a kidnapping. The `likelihood ratio knowing both poses` row is no filter but a clairvoyant reference (`eval::kidnap`): it knows the true pose and the stale track, and raises an alarm when Page's CUSUM of each frame's exact log-likelihood ratio (eq. (8)) of the other pose against the one it believes (the truth, then the stale track) reaches {} nats; its mean run to a false alarm is at least e^{} frames (up to the simulator's truncation of bearings at the field of view). For identically distributed frames no detector has a smaller worst-case mean delay at the same false-alarm rate (Lorden 1971; Moustakides 1986). It is a reference, not a bound: one run of another detector may alarm sooner by chance, and these frames are not identically distributed, so another detector may be sooner even on average. It never re-localises.",
                KIDNAP.0,
                KIDNAP.1,
                KIDNAP.2,
                super::kidnap::CLAIRVOYANT_THRESHOLD_NATS,
                super::kidnap::CLAIRVOYANT_THRESHOLD_NATS
            ),
        ),
    ];
    for (title, md, text) in studies {
        if !md.is_empty() {
            table_md
                .push_str(&format!("{}## {title}\n\n{text}\n\n{md}\n", if table_md.is_empty() { "" } else { "\n" }));
        }
    }
    table_md
}

/// Fig. 6's curves: (label, per-iteration (iteration, position RMSE, orientation RMSE)) per column.
pub fn fig6_curves(r: &Results) -> Vec<(String, super::RmseCurve)> {
    if r.spec.fig6_seeds.is_none() {
        return Vec::new();
    }
    fig6_columns(&r.spec)
        .into_iter()
        .map(|column| {
            (
                format!("{} {}K", column.label(), column.particles as f64 / 1000.0),
                super::rmse_per_iteration(&fig6_runs(r, column)),
            )
        })
        .collect()
}

/// Fig. 6's runs of `column`: fig4, seeds 1..=`--fig6-seeds`.
fn fig6_runs(r: &Results, column: Column) -> Vec<&CellResult> {
    let n = r.spec.fig6_seeds.unwrap_or(0);
    r.cells.iter().filter(|c| c.cell.scenario == "fig4" && c.cell.column == column && c.cell.seed <= n).collect()
}

/// Where the results page links to, relative to the page.
#[derive(Clone, Debug)]
pub struct PageLinks {
    pub fig6_csv: String,
    pub fig6_png: String,
    pub scaling_csv: String,
    pub scaling_png: String,
}

/// The results page (docs/results.md): the commands, Table I, the studies, Fig. 6 and the scaling study.
/// `cores`: the machine's, for the timing note.
pub fn results_page(
    r: &Results,
    table_md: &str,
    links: &PageLinks,
    fig6: &[(String, super::RmseCurve)],
    cores: usize,
) -> String {
    let mut s = String::from(
        "# Evaluation results\n\nGenerated by `semloc eval` (do not edit by hand); made with (a merge lists its shards' commands, then its own):\n\n```\n",
    );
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
            cores,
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
            format!(
                "the paper's three curves with its plain filter, and semloc's default filter (`adaptive`) from the same global start with as many particles, without and with a tempered search (`FilterParams::search_tempering` = {}: the likelihood to that power until the first convergence, off by default)",
                crate::filter::FilterParams::SEARCH_TEMPERING
            )
        };
        s.push_str(&format!("## Fig. 6\n\nRMSE per iteration across {} seeds of fig4 ([CSV]({}), plot below): {curves}. Per-seed PE / OE as Table I's (the error averaged over all frames of a run); the paper's Table I gives RFS(G) with 5K particles on its Fig. 4 scene PE 0.72 m, OE 9.17 deg.\n\n", r.spec.fig6_seeds.unwrap_or(0), links.fig6_csv));
        s.push_str(&format!("![Fig. 6]({})\n\n", links.fig6_png));
        s.push_str("| curve | per-iteration RMSE, mean over the last half: position (m) | orientation (deg) | converged seeds | per-seed PE: mean (m) | median (m) | per-seed OE: mean (deg) | median (deg) |\n|---|---|---|---|---|---|---|---|\n");
        for ((name, rows), column) in fig6.iter().zip(fig6_columns(&r.spec)) {
            let half = &rows[rows.len() / 2..];
            let n = half.len().max(1) as f64;
            let runs = fig6_runs(r, column);
            let values = |f: fn(&CellResult) -> f64| runs.iter().map(|c| f(c)).collect::<Vec<_>>();
            let median = |f| quantile(&values(f), 0.5);
            let mean = |f| Spread::of(&values(f)).mean;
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
            links.scaling_csv,
            links.scaling_png
        ));
        s.push_str("| scenario | method | particles | objects / detections per frame | median step (ms) |\n|---|---|---|---|---|\n");
        for row in &r.scaling {
            let t = match (&row.median_ms, &row.error) {
                (Some(ms), _) => format!("{ms:.2}"),
                (None, Some(e)) => e.replace(['|', '\n'], " "),
                (None, None) => "-".into(),
            };
            s.push_str(&format!(
                "| {} | {} | {} | {:.1} / {:.1} | {t} |\n",
                row.scenario, row.method, row.particles, row.objects_per_frame, row.detections_per_frame
            ));
        }
    }
    s
}
