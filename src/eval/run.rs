//! One cell of the grid run: the simulation of its scenario and seed (when
//! kidnapped, carried to [`kidnap_pose`] at the kidnapping frame), filtered
//! by Algorithm 1 at the column's settings or answered by an oracle that
//! computes eq. (8) exactly (`alias`, `kidnap`), and the errors of the
//! estimates against the truth frame by frame with the convergence they show
//! (Table I's PE and OE, `replay::divergence`).

use super::{Cell, CellResult, EvalError, Filter, alias, kidnap};
use crate::filter::{Association, FilterParams, Init, Initialisation, Localization, ParticleFilter};
use crate::geometry::Pose2;
use crate::likelihood::{LikelihoodConfig, LikelihoodMethod};
use crate::model::{PreparedDetections, SensorModel};
use crate::replay::{DivergenceDetector, DivergenceParams, pose_error};
use crate::sim::scenarios::Scenario;
use crate::sim::{SimFrame, SimRun};
use crate::stats::{ErrorStats, Spread, quantile};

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
    run_cell_in(cell, frames, params, |m| m)
}

/// As [`run_cell_with`], filtering with the scenario's map as `map` makes it
/// (the simulation always runs in the true world).
pub fn run_cell_in(
    cell: &Cell,
    frames: Option<usize>,
    params: FilterParams,
    map: impl FnOnce(crate::map::SemanticMap) -> crate::map::SemanticMap,
) -> Result<CellResult, EvalError> {
    let CellRun { sc, model, run, frames, prepared } = CellRun::new(cell, frames)?;
    let start = run.truth_at_frames.first().map_or(sc.start, |t| t.1);
    filter_frames(cell, model, map(run.map), start, &frames, &prepared, params, &mut |_, _, _, _| {})
}

/// Filters `frames` (their detections `prepared`) in `map` with `params`,
/// from `cell`'s initialisation (a local start at `start`), and scores the
/// estimates against the frames' true poses; `observe` sees the filter,
/// each frame, its detections and the step's report.
pub fn filter_frames(
    cell: &Cell,
    model: SensorModel,
    map: crate::map::SemanticMap,
    start: Pose2,
    frames: &[SimFrame],
    prepared: &[PreparedDetections],
    params: FilterParams,
    observe: &mut dyn FnMut(&ParticleFilter, &SimFrame, &PreparedDetections, &crate::filter::StepReport),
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
        observe(&filter, f, prepared, &report);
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
    let troubles = crate::sim::scenarios::Troubles { kidnap_frame: cell.kidnap_frame, ..Default::default() };
    Ok(crate::sim::scenarios::simulated_with_troubles(&cell.scenario, cell.seed, frames, |_| {}, troubles)?)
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
