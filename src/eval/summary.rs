//! The grid's results summarised: per (scenario, column) across seeds as
//! in Table I (PE, OE position and orientation error, UT update time), the
//! RMSE per iteration across repetitions of Fig. 6, and the points of the
//! scaling study (update time against particle count at a scenario's
//! object density).

use serde::{Deserialize, Serialize};

use super::{CellResult, Column, EvalError};
use crate::filter::{FilterParams, Initialisation, ParticleFilter};
use crate::likelihood::{LikelihoodConfig, LikelihoodMethod};
use crate::sim::scenarios::simulated;
use crate::stats::{Spread, quantile};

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

/// One curve of Fig. 6: per frame index, the RMSE of position (m) and of orientation (deg).
pub type RmseCurve = Vec<(usize, f64, f64)>;

/// RMSE per iteration across repetitions (Fig. 6): for each frame index, the
/// root mean square over the runs that reached it, of position (m) and orientation (deg).
pub fn rmse_per_iteration(runs: &[&CellResult]) -> RmseCurve {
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
