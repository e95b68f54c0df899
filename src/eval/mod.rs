//! The evaluation of the paper's Sec. V: a grid of (scenario) x (association)
//! x (initialisation) x (particles) x (seed) runs, each a fresh simulation of
//! the scenario (`sim::scenarios`) through Algorithm 1 in memory, summarised
//! as in Table I (NP particles, PE / OE position and orientation error
//! averaged over all frames, UT update time), with the per-frame errors kept
//! for Fig. 6 (RMSE per iteration across repetitions). No I/O: `cli::eval`
//! writes the files.
//!
//! Grids are enumerated in a fixed order, so `shard::slice(.., i, n)` (every n-th cell
//! from i) is a deterministic slice and merged shards equal the whole grid
//! (timing fields aside: results do not depend on thread count).

pub mod alias;
pub mod kidnap;
pub mod mapping;
pub mod study;
pub mod table;

pub use kidnap::kidnap_pose;

use serde::{Deserialize, Serialize};

use crate::filter::{Association, FilterParams, Init, Initialisation, Localization, ParticleFilter, Preset, Technique};
use crate::geometry::Pose2;
use crate::likelihood::{LikelihoodConfig, LikelihoodMethod};
use crate::model::{PreparedDetections, SensorModel};
use crate::replay::{DivergenceDetector, DivergenceParams, pose_error};
use crate::sim::scenarios::{Scenario, simulated};
use crate::sim::{SimFrame, SimRun};
use crate::stats::{ErrorStats, Spread, quantile};

/// Why a cell, a study or a merge cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Filter(#[from] crate::filter::FilterError),
    #[error(transparent)]
    Likelihood(#[from] crate::likelihood::LikelihoodError),
    #[error(transparent)]
    Motion(#[from] crate::motion::InvalidSample),
    #[error(transparent)]
    Mapping(#[from] crate::mapping::MappingError),
    /// A cell this study cannot run (what it needs, or why not).
    #[error("{0}")]
    Cell(String),
    /// Shards that do not merge into one grid.
    #[error("{0}")]
    Merge(String),
}

/// Which filter a run uses: the paper's Algorithm 1 (`plain`), semloc's
/// default mix (`adaptive`, `filter::FilterParams::adaptive`), that mix
/// with one technique off (the ablation) or with the tempered search, or an
/// oracle (no filter).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Filter {
    #[default]
    Plain,
    Adaptive,
    NoArea,
    NoProposal,
    NoAugmented,
    NoKld,
    NoCheck,
    /// The default with a tempered search (`FilterParams::SEARCH_TEMPERING`; not in the study).
    Tempered,
    /// A plain reference implementation of the paper (`FilterParams::reference`).
    Reference,
    /// No filter: the copy of the true path the exact alias posterior favours (`alias`).
    AliasOracle,
    /// No filter: the kidnapping's clairvoyant detector (`kidnap`), knowing both poses.
    KidnapOracle,
}

impl Filter {
    /// The global-localization study's filters: the default, the paper's, and each technique off in turn.
    pub const STUDY: [Filter; 7] = [
        Filter::Adaptive,
        Filter::Plain,
        Filter::NoArea,
        Filter::NoProposal,
        Filter::NoAugmented,
        Filter::NoKld,
        Filter::NoCheck,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Filter::Plain => "plain",
            Filter::Adaptive => "adaptive",
            Filter::NoArea => "adaptive without area prior",
            Filter::NoProposal => "adaptive without proposals",
            Filter::NoAugmented => "adaptive without augmented MCL",
            Filter::NoKld => "adaptive without KLD",
            Filter::NoCheck => "adaptive without predictive check",
            Filter::Tempered => "adaptive with tempered search",
            Filter::Reference => "plain reference",
            Filter::AliasOracle => "exact alias posterior (oracle)",
            Filter::KidnapOracle => "likelihood ratio knowing both poses (oracle)",
        }
    }

    /// No filter runs: an oracle that knows the truth.
    pub fn is_oracle(self) -> bool {
        matches!(self, Filter::AliasOracle | Filter::KidnapOracle)
    }

    /// The filter settings with at most `particles` particles (`None` for an oracle).
    pub fn params(self, particles: usize) -> Option<FilterParams> {
        let a = Preset::Adaptive.params(particles);
        Some(match self {
            Filter::AliasOracle | Filter::KidnapOracle => return None,
            Filter::Plain => Preset::Plain.params(particles),
            Filter::Adaptive => a,
            Filter::NoArea => a.without(Technique::AreaPrior),
            Filter::NoProposal => a.without(Technique::Proposal),
            Filter::NoAugmented => a.without(Technique::Augmented),
            Filter::NoKld => a.without(Technique::Kld),
            Filter::NoCheck => a.without(Technique::Check),
            Filter::Tempered => FilterParams { search_tempering: Some(FilterParams::SEARCH_TEMPERING), ..a },
            Filter::Reference => Preset::Reference.params(particles),
        })
    }
}

/// One column of Table I: association, initialisation, particle count (and filter).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Column {
    pub association: Association,
    pub init: Init,
    pub particles: usize,
    #[serde(default, skip_serializing_if = "is_plain")]
    pub filter: Filter,
}

fn is_plain(f: &Filter) -> bool {
    *f == Filter::Plain
}

impl Column {
    /// `RFS(G)`, `MLD(L)`, ... (the paper's plain filter).
    pub fn plain(association: Association, init: Init, particles: usize) -> Self {
        Self { association, init, particles, filter: Filter::Plain }
    }

    /// `RFS(G)`, `MLD(L)`, ..., then the filter unless plain.
    pub fn label(&self) -> String {
        let a = match self.association {
            Association::Mld => "MLD",
            Association::Rfs => "RFS",
        };
        let i = match self.init {
            Init::Local => "L",
            Init::Global => "G",
        };
        match self.filter {
            Filter::Plain => format!("{a}({i})"),
            f => format!("{a}({i}) {}", f.name()),
        }
    }
}

/// One run of the grid.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    pub scenario: String,
    pub column: Column,
    pub seed: u64,
    /// The robot is teleported at this camera frame ([`kidnap_pose`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kidnap_frame: Option<usize>,
}

/// Scenarios of the sim-to-real study (`semloc eval --realistic-seeds`):
/// each as the model draws it and with the realistic preset.
pub const REALISTIC_SCENARIOS: [&str; 6] =
    ["hallway", "hallway-realistic", "fig4", "fig4-realistic", "office", "office-realistic"];

/// Scenarios of the global-localization study (`semloc eval --global-seeds`).
pub const GLOBAL_SCENARIOS: [&str; 4] = ["hallway", "fig4", "fig9", "office"];
/// The kidnapping study (`semloc eval --kidnap-seeds`): scenario, camera
/// frame of the kidnapping, frames per run.
pub const KIDNAP: (&str, usize, usize) = ("fig4", 150, 300);

/// Table I's columns for a scenario, with the paper's particle counts
/// (hallway stands for its real-robot column).
pub fn table1_columns(scenario: &str) -> Vec<Column> {
    let (g, big) = match scenario {
        "hallway" => (3000, 40_000),
        "fig9" => (24_000, 100_000),
        _ => (5000, 100_000),
    };
    let c = Column::plain;
    vec![
        c(Association::Mld, Init::Local, 500),
        c(Association::Mld, Init::Global, g),
        c(Association::Mld, Init::Global, big),
        c(Association::Rfs, Init::Local, 500),
        c(Association::Rfs, Init::Global, g),
    ]
}

/// Every cell of `scenarios` x `columns(scenario)` x `seeds`, in a fixed order.
pub fn grid(scenarios: &[String], columns: impl Fn(&str) -> Vec<Column>, seeds: &[u64]) -> Vec<Cell> {
    let mut cells = Vec::new();
    for s in scenarios {
        for column in columns(s) {
            for &seed in seeds {
                cells.push(Cell { scenario: s.clone(), column, seed, kidnap_frame: None });
            }
        }
    }
    cells
}

/// What one run gives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    pub cell: Cell,
    pub frames: usize,
    /// Position error (m) and orientation error (deg) averaged over all frames (Table I's PE, OE).
    pub pe_m: f64,
    pub oe_deg: f64,
    /// First frame of 10 consecutive frames under 1 m (`replay::divergence`).
    pub convergence_frame: Option<u64>,
    /// Seconds from the recording's start to the last of those 10 frames.
    #[serde(default)]
    pub converged_by_s: Option<f64>,
    /// Position RMSE (m) from the convergence frame on.
    #[serde(default)]
    pub rmse_after_convergence_m: Option<f64>,
    /// First frame the filter itself reported converged, and the frames it reported itself lost.
    #[serde(default)]
    pub self_converged_frame: Option<u64>,
    #[serde(default)]
    pub lost_frames: Vec<u64>,
    /// Frames where the filter stopped reporting itself converged (to uncertain or lost).
    #[serde(default)]
    pub unconverged_frames: Vec<u64>,
    /// First frames of the divergences after a convergence (3 frames over 2 m, `replay::divergence`).
    #[serde(default)]
    pub diverged_frames: Vec<u64>,
    /// Kidnapped runs: the first frame of 10 under 1 m after the kidnapping,
    /// and seconds from the kidnapping to the last of those 10 frames.
    #[serde(default)]
    pub reconvergence_frame: Option<u64>,
    #[serde(default)]
    pub reconverged_after_s: Option<f64>,
    /// Mean particle count over the frames (KLD sampling varies it).
    #[serde(default)]
    pub mean_particles: f64,
    /// The kidnapping oracle's per-frame log-likelihood ratios (nats,
    /// `eval::kidnap::log_ratios`; empty for every other column).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub log_ratios_nats: Vec<f64>,
    /// Per-frame errors (m, deg), for Fig. 6.
    pub position_errors_m: Vec<f64>,
    pub orientation_errors_deg: Vec<f64>,
    /// Timing: median and mean filter step (ms). Differ run to run.
    pub ut_median_ms: f64,
    pub ut_mean_ms: f64,
}

impl CellResult {
    /// The result without its timing fields (for comparing runs).
    pub fn without_timing(&self) -> Self {
        Self { ut_median_ms: 0.0, ut_mean_ms: 0.0, ..self.clone() }
    }
}

/// Runs one cell: simulates `cell.scenario` with `cell.seed` (`frames`
/// frames, default the scenario's) and filters it with the paper's
/// Algorithm 1 at the column's settings; the filter's seed is the cell's seed.
/// The oracles compute eq. (8) exactly, whatever `likelihood` says.
pub fn run_cell(cell: &Cell, frames: Option<usize>, likelihood: LikelihoodMethod) -> Result<CellResult, EvalError> {
    match cell.column.filter {
        Filter::AliasOracle => run_alias_cell(cell, frames),
        Filter::KidnapOracle => run_kidnap_oracle_cell(cell, frames),
        f => {
            let params = f
                .params(cell.column.particles)
                .ok_or_else(|| EvalError::Cell(format!("{} runs no filter", f.name())))?;
            // The reference computes eq. (8) exactly whatever the grid's method.
            let likelihood =
                if f == Filter::Reference { params.likelihood } else { LikelihoodConfig::with_method(likelihood) };
            run_cell_with(
                cell,
                frames,
                FilterParams { association: cell.column.association, likelihood, seed: cell.seed, ..params },
            )
        }
    }
}

/// As [`run_cell`] with the filter settings given (the cell's association,
/// particle count and filter are not applied).
pub fn run_cell_with(cell: &Cell, frames: Option<usize>, params: FilterParams) -> Result<CellResult, EvalError> {
    let CellRun { sc, model, run, frames, prepared } = CellRun::new(cell, frames)?;
    let start = run.truth_at_frames.first().map_or(sc.start, |t| t.1);
    filter_frames(cell, model, run.map, start, &frames, &prepared, params)
}

/// Filters `frames` (their detections `prepared`) in `map` with `params`,
/// from `cell`'s initialisation (a local start at `start`), and scores the
/// estimates against the frames' true poses.
pub fn filter_frames(
    cell: &Cell,
    model: SensorModel,
    map: crate::map::SemanticMap,
    start: Pose2,
    frames: &[SimFrame],
    prepared: &[PreparedDetections],
    params: FilterParams,
) -> Result<CellResult, EvalError> {
    let init = match cell.column.init {
        Init::Global => Initialisation::Global,
        Init::Local => Initialisation::local(start),
    };
    let mut filter = ParticleFilter::new(params, model, map, init)?;
    let mut track = Track::new(cell);
    let mut ut = Vec::new();
    let (mut self_converged, mut lost, mut unconverged, mut particles) = (None, Vec::new(), Vec::new(), 0usize);
    for (k, (f, prepared)) in frames.iter().zip(prepared).enumerate() {
        let frame = k as u64 + 1;
        let report = filter.step(&f.motion, prepared)?;
        track.push(f, &report.estimate.pose);
        if let Some(previous) = report.status_changed_from {
            if previous == Localization::Converged {
                unconverged.push(frame);
            }
            match report.status {
                Localization::Converged if self_converged.is_none() => self_converged = Some(frame),
                Localization::Lost => lost.push(frame),
                _ => {}
            }
        }
        particles += report.particles;
        ut.push(report.predict_ms + report.update_ms + report.resample_ms);
    }
    let mean = |v: &[f64]| Spread::of(v).mean;
    Ok(CellResult {
        self_converged_frame: self_converged,
        lost_frames: lost,
        unconverged_frames: unconverged,
        mean_particles: particles as f64 / ut.len().max(1) as f64,
        ut_median_ms: if ut.is_empty() { f64::NAN } else { quantile(&ut, 0.5) },
        ut_mean_ms: mean(&ut),
        ..track.finish()
    })
}

/// The simulation of a cell: its scenario and seed, and when kidnapped, the
/// same run up to the kidnapping, then carried to [`kidnap_pose`].
fn simulate_cell(cell: &Cell, frames: Option<usize>) -> Result<(Scenario, SensorModel, SimRun), EvalError> {
    let Some(k) = cell.kidnap_frame else { return Ok(simulated(&cell.scenario, cell.seed, frames)?) };
    let (_, _, before) = simulated(&cell.scenario, cell.seed, Some(k))?;
    let truth =
        before.truth_at_frames.last().ok_or_else(|| EvalError::Cell("kidnapping before the first frame".into()))?.1;
    let sc = crate::sim::scenarios::scenario(&cell.scenario, cell.seed)?;
    let to = kidnap_pose(&sc.map, truth);
    Ok(crate::sim::scenarios::simulated_with(&cell.scenario, cell.seed, frames, |sc| sc.sim.kidnap = Some((k, to)))?)
}

/// A cell's simulation, its camera frames and their detections prepared.
struct CellRun {
    sc: Scenario,
    model: SensorModel,
    run: SimRun,
    frames: Vec<SimFrame>,
    prepared: Vec<PreparedDetections>,
}

impl CellRun {
    fn new(cell: &Cell, frames: Option<usize>) -> Result<Self, EvalError> {
        let (sc, model, run) = simulate_cell(cell, frames)?;
        let frames = run.frames(sc.sim.robot)?;
        let prepared = frames.iter().map(|f| model.prepare(&f.detections)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { sc, model, run, frames, prepared })
    }

    fn truths(&self) -> Vec<Pose2> {
        self.frames.iter().map(|f| f.truth).collect()
    }
}

/// The [`Filter::KidnapOracle`] column: no filter; the CUSUM alarms of
/// its log-likelihood ratios ([`kidnap::log_ratios`], kept in the result,
/// threshold [`kidnap::CLAIRVOYANT_THRESHOLD_NATS`]) are its "lost"
/// reports (and the frames it stops reporting converged), its estimate the
/// pose it believes (the truth, then the stale track: it never re-localises).
fn run_kidnap_oracle_cell(cell: &Cell, frames: Option<usize>) -> Result<CellResult, EvalError> {
    let (Some(kidnap_frame), Association::Rfs, Init::Local) =
        (cell.kidnap_frame, cell.column.association, cell.column.init)
    else {
        return Err(EvalError::Cell("the kidnapping oracle needs a kidnapped run with RFS association from a local start (it weighs the run's two poses by eq. (8))".into()));
    };
    let c = CellRun::new(cell, frames)?;
    if c.frames.len() < kidnap_frame {
        return Err(EvalError::Cell(format!(
            "the run ends at frame {}, before its kidnapping at frame {kidnap_frame}",
            c.frames.len()
        )));
    }
    let map = &c.run.map;
    let ratios = kidnap::log_ratios(&c.model, map, &c.truths(), &c.prepared, kidnap_frame)?;
    let alarms = kidnap::cusum_alarms(&ratios, kidnap::CLAIRVOYANT_THRESHOLD_NATS);
    let mut track = Track::new(cell);
    for (k, f) in c.frames.iter().enumerate() {
        track.push(f, &kidnap::believed_pose(map, f.truth, k + 1, kidnap_frame));
    }
    Ok(CellResult {
        lost_frames: alarms.clone(),
        unconverged_frames: alarms,
        log_ratios_nats: ratios,
        ..track.finish()
    })
}

/// The [`Filter::AliasOracle`] column: no filter; the estimate of each frame
/// is the true pose shifted to the copy the exact alias posterior favours
/// ([`alias::favoured_copies`]), the true pose where it favours the truth.
/// Scenarios without aliases have nothing to rank: the truth throughout.
fn run_alias_cell(cell: &Cell, frames: Option<usize>) -> Result<CellResult, EvalError> {
    if cell.kidnap_frame.is_some() || cell.column.init != Init::Global || cell.column.association != Association::Rfs {
        return Err(EvalError::Cell(
            "the alias oracle ranks copies of a global start's path by eq. (8) (RFS), without kidnapping".into(),
        ));
    }
    let c = CellRun::new(cell, frames)?;
    let exact = LikelihoodConfig::with_method(LikelihoodMethod::Exact);
    let favoured = alias::favoured_copies(&c.model, &c.run.map, &c.truths(), &c.prepared, &c.sc.aliases(), &exact)?;
    let mut track = Track::new(cell);
    for (f, copy) in c.frames.iter().zip(favoured) {
        let [dx, dy] = copy.unwrap_or([0.0, 0.0]);
        track.push(f, &Pose2::new(f.truth.x + dx, f.truth.y + dy, f.truth.theta));
    }
    Ok(track.finish())
}

/// The errors of a cell's estimates against the truth, frame by frame, and
/// the convergence they show (before and after its kidnapping, if any).
struct Track {
    cell: Cell,
    detector: DivergenceDetector,
    after: DivergenceDetector,
    pe: Vec<f64>,
    oe: Vec<f64>,
    times: Vec<i64>,
}

impl Track {
    fn new(cell: &Cell) -> Self {
        let d = || DivergenceDetector::new(DivergenceParams::default());
        Self { cell: cell.clone(), detector: d(), after: d(), pe: Vec::new(), oe: Vec::new(), times: Vec::new() }
    }

    fn push(&mut self, f: &crate::sim::SimFrame, estimate: &Pose2) {
        let frame = self.pe.len() as u64 + 1;
        let (p, o) = pose_error(estimate, &f.truth);
        self.detector.observe(frame, f.t_ns, Some(p));
        if self.cell.kidnap_frame.is_some_and(|kf| frame as usize >= kf) {
            self.after.observe(frame, f.t_ns, Some(p));
        }
        self.pe.push(p);
        self.oe.push(o);
        self.times.push(f.t_ns);
    }

    /// The cell's result from the errors (no status, particle or timing figures).
    fn finish(self) -> CellResult {
        let Self { cell, detector, after, pe, oe, times } = self;
        let mean = |v: &[f64]| Spread::of(v).mean;
        let convergence_frame = detector.first_convergence().map(|c| c.0);
        // Seconds at the last of the 10 frames that make a convergence at `frame`.
        let run = DivergenceParams::default().converge_frames as usize;
        let completed_s = |frame: u64| times.get(frame as usize - 1 + run - 1).map(|t| *t as f64 * 1e-9);
        let reconvergence_frame = after.first_convergence().map(|c| c.0);
        let kidnap_s = cell.kidnap_frame.and_then(|k| times.get(k.checked_sub(1)?)).map(|t| *t as f64 * 1e-9);
        CellResult {
            cell,
            frames: pe.len(),
            pe_m: mean(&pe),
            oe_deg: mean(&oe),
            convergence_frame,
            converged_by_s: convergence_frame.and_then(completed_s),
            rmse_after_convergence_m: convergence_frame
                .and_then(|c| ErrorStats::of(&pe[c as usize - 1..]).map(|e| e.rmse)),
            self_converged_frame: None,
            lost_frames: Vec::new(),
            unconverged_frames: Vec::new(),
            diverged_frames: detector.divergence_frames(),
            reconvergence_frame,
            reconverged_after_s: reconvergence_frame.and_then(completed_s).zip(kidnap_s).map(|(a, b)| a - b),
            mean_particles: 0.0,
            log_ratios_nats: Vec::new(),
            ut_median_ms: 0.0,
            ut_mean_ms: 0.0,
            position_errors_m: pe,
            orientation_errors_deg: oe,
        }
    }
}

/// One column of one scenario, summarised across its seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ColumnSummary {
    pub scenario: String,
    pub column: Column,
    pub seeds: usize,
    pub pe_m: Spread,
    pub oe_deg: Spread,
    pub ut_ms: Spread,
    /// Seeds that converged (10 frames under 1 m).
    pub converged: usize,
}

/// The results grouped by (scenario, column), in the order of the results (the grid's).
pub fn groups(results: &[CellResult]) -> Vec<(String, Column, Vec<&CellResult>)> {
    let mut out: Vec<(String, Column, Vec<&CellResult>)> = Vec::new();
    for r in results {
        match out.iter_mut().find(|(s, c, _)| *s == r.cell.scenario && *c == r.cell.column) {
            Some(group) => group.2.push(r),
            None => out.push((r.cell.scenario.clone(), r.cell.column, vec![r])),
        }
    }
    out
}

/// One summary per (scenario, column), in the order of the results (the grid's).
pub fn summarise(results: &[CellResult]) -> Vec<ColumnSummary> {
    groups(results)
        .into_iter()
        .map(|(scenario, column, rs)| {
            let pick = |f: fn(&CellResult) -> f64| Spread::of(&rs.iter().map(|r| f(r)).collect::<Vec<_>>());
            ColumnSummary {
                seeds: rs.len(),
                pe_m: pick(|r| r.pe_m),
                oe_deg: pick(|r| r.oe_deg),
                ut_ms: pick(|r| r.ut_median_ms),
                converged: rs.iter().filter(|r| r.convergence_frame.is_some()).count(),
                scenario,
                column,
            }
        })
        .collect()
}

/// RMSE per iteration across repetitions (Fig. 6): for each frame index, the
/// root mean square over the runs that reached it, of position (m) and orientation (deg).
pub fn rmse_per_iteration(runs: &[&CellResult]) -> Vec<(usize, f64, f64)> {
    let frames = runs.iter().map(|r| r.frames).max().unwrap_or(0);
    (0..frames)
        .map(|k| {
            let at: Vec<&&CellResult> = runs.iter().filter(|r| r.frames > k).collect();
            let n = at.len() as f64;
            let p = (at.iter().map(|r| r.position_errors_m[k].powi(2)).sum::<f64>() / n).sqrt();
            let o = (at.iter().map(|r| r.orientation_errors_deg[k].powi(2)).sum::<f64>() / n).sqrt();
            (k + 1, p, o)
        })
        .collect()
}

/// One point of the scaling study: the median filter step of a tracking run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScalingRow {
    pub scenario: String,
    pub method: String,
    pub particles: usize,
    /// Median step time (ms) over the frames after the first five; `None` when the method failed.
    pub median_ms: Option<f64>,
    /// Mean detectable objects and detections per frame (the instance size).
    pub objects_per_frame: f64,
    pub detections_per_frame: f64,
    pub error: Option<String>,
}

/// Update time of `method` with `particles` particles tracking (local start)
/// through `frames` frames of `scenario` (seed 1): the cost of the update at
/// the object density of the scenario.
pub fn scaling_point(
    scenario_name: &str,
    method: LikelihoodMethod,
    particles: usize,
    frames: usize,
) -> Result<ScalingRow, EvalError> {
    let (sc, model, run) = simulated(scenario_name, 1, Some(frames))?;
    let params =
        FilterParams { likelihood: LikelihoodConfig::with_method(method), seed: 1, ..FilterParams::plain(particles) };
    let init = Initialisation::local(run.truth_at_frames.first().map_or(sc.start, |t| t.1));
    let mut filter = ParticleFilter::new(params, model.clone(), run.map.clone(), init)?;
    let (mut times, mut objects, mut detections) = (Vec::new(), 0.0, 0.0);
    let mut terms = crate::model::AssociationTerms::default();
    let frames_run = run.frames(sc.sim.robot)?;
    let mut row = ScalingRow {
        scenario: scenario_name.into(),
        method: method.name().into(),
        particles,
        median_ms: None,
        objects_per_frame: 0.0,
        detections_per_frame: 0.0,
        error: None,
    };
    for (k, f) in frames_run.iter().enumerate() {
        let prepared = model.prepare(&f.detections)?;
        match filter.step(&f.motion, &prepared) {
            Ok(r) if k >= 5 => times.push(r.predict_ms + r.update_ms + r.resample_ms),
            Ok(_) => {}
            Err(e) => {
                row.error = Some(e.to_string());
                return Ok(row);
            }
        }
        model.association_terms(&f.truth, run.map.landmarks(), &prepared, &mut terms)?;
        objects += terms.n() as f64;
        detections += terms.m() as f64;
    }
    let n = frames_run.len().max(1) as f64;
    row.median_ms = (!times.is_empty()).then(|| quantile(&times, 0.5));
    row.objects_per_frame = objects / n;
    row.detections_per_frame = detections / n;
    Ok(row)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_grid_in_order() {
        let cells = grid(&["fig4".to_string(), "hallway".to_string()], table1_columns, &[1, 2, 3]);
        assert_eq!(cells.len(), 2 * 5 * 3);
        let mut merged: Vec<Cell> = (0..4).flat_map(|i| crate::shard::slice(cells.clone(), i, 4)).collect();
        merged.sort();
        let mut all = cells.clone();
        all.sort();
        assert_eq!(merged, all);
        assert_eq!(crate::shard::slice(cells.clone(), 0, 1), cells);
    }

    #[test]
    fn a_cell_is_deterministic_and_local_starts_converged() {
        let cell = Cell {
            scenario: "fig4".into(),
            column: Column::plain(Association::Rfs, Init::Local, 300),
            seed: 4,
            kidnap_frame: None,
        };
        let a = run_cell(&cell, Some(30), LikelihoodMethod::Auto).unwrap();
        let b = run_cell(&cell, Some(30), LikelihoodMethod::Auto).unwrap();
        assert_eq!(a.without_timing(), b.without_timing());
        assert_eq!(a.frames, 30);
        assert_eq!(a.convergence_frame, Some(1), "{:?}", a.position_errors_m);
        let mean = a.position_errors_m.iter().sum::<f64>() / 30.0;
        assert!((a.pe_m - mean).abs() < 1e-12);
    }

    #[test]
    fn the_alias_oracle_errs_by_whole_tiles_and_only_on_fig9() {
        let oracle = |scenario: &str, seed| {
            let column = Column { filter: Filter::AliasOracle, ..Column::plain(Association::Rfs, Init::Global, 0) };
            run_cell(
                &Cell { scenario: scenario.into(), column, seed, kidnap_frame: None },
                Some(60),
                LikelihoodMethod::Auto,
            )
            .unwrap()
        };
        // Seed 5: the first frames are ties (20 m or more off: a tile or
        // its diagonal), and the truth leads from frame 34 on (measured).
        let r = oracle("fig9", 5);
        let tile = crate::sim::scenarios::FIG9_TILE_M;
        assert!(
            r.position_errors_m
                .iter()
                .all(|e| *e < 1e-9 || (*e - tile).abs() < 1e-9 || (*e - tile * 2f64.sqrt()).abs() < 1e-9),
            "{:?}",
            r.position_errors_m
        );
        assert!(r.position_errors_m[0] > 1.0 && r.orientation_errors_deg.iter().all(|e| *e < 1e-9));
        assert_eq!(r.convergence_frame, Some(34), "{:?}", r.position_errors_m);
        assert!(r.position_errors_m[33..].iter().all(|e| *e < 1e-9));
        // Nothing repeats in fig4: the oracle is the truth throughout.
        assert!(oracle("fig4", 1).position_errors_m.iter().all(|e| *e == 0.0));
        // It has no kidnapping or local start to rank.
        let kidnapped = Cell {
            kidnap_frame: Some(10),
            ..Cell {
                scenario: "fig9".into(),
                column: Column { filter: Filter::AliasOracle, ..Column::plain(Association::Rfs, Init::Global, 0) },
                seed: 1,
                kidnap_frame: None,
            }
        };
        assert!(run_cell(&kidnapped, Some(20), LikelihoodMethod::Auto).is_err());
    }

    #[test]
    fn the_kidnap_oracle_alarms_after_the_kidnapping_and_never_relocalises() {
        let column = Column { filter: Filter::KidnapOracle, ..Column::plain(Association::Rfs, Init::Local, 0) };
        let cell = |seed| Cell { scenario: KIDNAP.0.into(), column, seed, kidnap_frame: Some(KIDNAP.1) };
        // The first alarm after the kidnapping (measured): seed 1 4 frames
        // after it; seed 10 12 frames (the frames after it favour neither pose overall).
        for (seed, first) in [(1, 154), (10, 162)] {
            let r = run_cell(&cell(seed), Some(KIDNAP.2), LikelihoodMethod::Auto).unwrap();
            assert_eq!(
                r.lost_frames.iter().find(|f| **f >= KIDNAP.1 as u64),
                Some(&first),
                "seed {seed}: {:?}",
                r.lost_frames
            );
            assert_eq!(r.log_ratios_nats.len(), KIDNAP.2);
            assert_eq!(r.lost_frames, kidnap::cusum_alarms(&r.log_ratios_nats, kidnap::CLAIRVOYANT_THRESHOLD_NATS));
            assert_eq!(r.unconverged_frames, r.lost_frames);
            // Its estimate: the truth before, the stale track after (twice the
            // robot's distance from the centre off: over 5 m in the first 20 frames).
            let (before, after) = r.position_errors_m.split_at(KIDNAP.1 - 1);
            assert!(before.iter().all(|e| *e == 0.0), "{before:?}");
            assert!(after[..20].iter().all(|e| *e > 5.0), "{after:?}");
            assert_eq!(r.reconverged_after_s, None);
        }
        assert!(run_cell(&Cell { kidnap_frame: None, ..cell(1) }, Some(20), LikelihoodMethod::Auto).is_err());
        assert!(
            run_cell(
                &Cell { column: Column { init: Init::Global, ..column }, ..cell(1) },
                Some(20),
                LikelihoodMethod::Auto
            )
            .is_err()
        );
        let early = run_cell(&cell(1), Some(KIDNAP.1 - 50), LikelihoodMethod::Auto).unwrap_err();
        assert!(early.to_string().contains("before its kidnapping"), "{early}");
        assert!(
            run_cell(
                &Cell { column: Column { association: Association::Mld, ..column }, ..cell(1) },
                Some(20),
                LikelihoodMethod::Auto
            )
            .is_err()
        );
    }

    /// A two-frame result of `cell` (errors 3, 1 m and 0, 2 deg).
    fn two_frames(cell: Cell) -> CellResult {
        CellResult {
            cell,
            frames: 2,
            pe_m: 0.0,
            oe_deg: 0.0,
            convergence_frame: None,
            converged_by_s: None,
            rmse_after_convergence_m: None,
            self_converged_frame: None,
            lost_frames: Vec::new(),
            unconverged_frames: Vec::new(),
            diverged_frames: Vec::new(),
            reconvergence_frame: None,
            reconverged_after_s: None,
            mean_particles: 1.0,
            log_ratios_nats: Vec::new(),
            position_errors_m: vec![3.0, 1.0],
            orientation_errors_deg: vec![0.0, 2.0],
            ut_median_ms: 0.0,
            ut_mean_ms: 0.0,
        }
    }

    #[test]
    fn every_filter_is_one_csv_field() {
        let filters = Filter::STUDY.into_iter().chain([Filter::Tempered, Filter::AliasOracle, Filter::KidnapOracle]);
        let rows: Vec<CellResult> = filters
            .map(|filter| {
                two_frames(Cell {
                    scenario: "fig9".into(),
                    column: Column { filter, ..Column::plain(Association::Rfs, Init::Global, 1) },
                    seed: 1,
                    kidnap_frame: None,
                })
            })
            .collect();
        let csv = table::results_csv(&rows);
        let fields = |line: &str| line.split(',').count();
        let mut lines = csv.lines();
        let header = fields(lines.next().unwrap());
        assert!(lines.all(|l| fields(l) == header), "{csv}");
    }

    #[test]
    fn the_kidnapping_table_counts_reports_before_and_after() {
        // Kidnapped at frame 3 of 9: the filter stops reporting converged at
        // 2 (false) and 5, is lost at 6 and re-converges from frame 6.
        let kidnapped = |filter| Cell {
            scenario: "fig4".into(),
            column: Column { filter, ..Column::plain(Association::Rfs, Init::Local, 1) },
            seed: 1,
            kidnap_frame: Some(3),
        };
        let mut f = two_frames(kidnapped(Filter::Adaptive));
        (f.unconverged_frames, f.lost_frames, f.reconverged_after_s, f.reconvergence_frame) =
            (vec![2, 5], vec![6], Some(30.0), Some(6));
        f.position_errors_m = vec![3.0, 1.0, 9.0, 9.0, 9.0, 1.0, 1.0, 1.0, 1.0];
        // The oracle's CUSUM alarms at 1 nat on frames 2 (false) and 3, at 4
        // on frame 4 (1.5 + 1 + 3), at 6 on frame 8 (5 frames after the
        // kidnapping: within 5), at 8 on frame 9 (6 frames: not within).
        let mut o = two_frames(kidnapped(Filter::KidnapOracle));
        o.log_ratios_nats = vec![0.0, 1.5, 1.0, 3.0, -1.0, 0.5, 0.5, 2.0, 2.0];
        (o.unconverged_frames, o.lost_frames) = (vec![4], vec![4]);
        let md = table::kidnap_markdown(&[f, o]);
        assert!(md.contains("| fig4 | adaptive | 3 | 1/1 | 2.0 | 1/1: 3.0 | 1 / 0 | 1/1 | 30.0 | 1.000 |"), "{md}");
        assert!(
            md.contains(
                "| fig4 | likelihood ratio knowing both poses (oracle) | 3 | 1/1 | 1.0 | 1/1: 1.0 | 0 / 0 | - | - | - |"
            ),
            "{md}"
        );
        for row in [
            "| 1 | 1 | 1/1 | 0.0 | 1: 0 |",
            "| 4 | 0 | 1/1 | 1.0 | 1: 1 |",
            "| 6 | 0 | 1/1 | 5.0 | 1: 5 |",
            "| 8 | 0 | 0/1 | 6.0 | 1: 6 |",
        ] {
            assert!(md.contains(row), "{row} in {md}");
        }
        // A fresh CUSUM over frames 3-8: 1, 4, 3, 3.5, 4, 6 (frame 9 is beyond).
        assert!(md.contains("frames 3-8") && md.contains("per seed: 1: 6.00."), "{md}");
    }

    #[test]
    fn rmse_per_iteration_is_over_runs() {
        let mut r = two_frames(Cell {
            scenario: "x".into(),
            column: Column::plain(Association::Rfs, Init::Local, 1),
            seed: 0,
            kidnap_frame: None,
        });
        let a = r.clone();
        r.position_errors_m = vec![4.0, 1.0];
        let rows = rmse_per_iteration(&[&a, &r]);
        assert!(
            (rows[0].1 - 12.5f64.sqrt()).abs() < 1e-12
                && (rows[1].1 - 1.0).abs() < 1e-12
                && (rows[1].2 - 2.0).abs() < 1e-12
        );
        let s = summarise(&[a, r]);
        assert_eq!((s.len(), s[0].seeds), (1, 2));
    }
}
