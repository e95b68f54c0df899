//! The study of maps from several runs (`semloc eval mapping --runs N`,
//! beyond the paper): for each scenario and seed, runs 1..=N through one
//! world (the first run is the mapping study's, the others with fresh noise,
//! seeds `seed + RUNS_SEED_OFFSET + 100 k`) are mapped together
//! (`mapping::build_map` over all their recorded frames, as `semloc map A B
//! C` does) and scored against the true map over the objects detected at
//! least [`MIN_DETECTIONS`] times in all those runs, beside the
//! known-association limit of the same runs (`mapping::locate_known`). The
//! mapping study's second run is replayed by the default filter from a
//! local start with the N-run map and with the true map (stating nothing of
//! its errors, as a user's); and the world changed as in the mapping study
//! is mapped from one and from two runs after the change, with the true map
//! as the prior.

use serde::Serialize;

use super::mapping::{
    ChangeFigures, MIN_DETECTIONS, REPLAY_SEED_OFFSET, ReplayFigures, built_map, change_detection,
    known_association_errors, recorded_frames, replay_cell, simulate_in,
};
use super::{EvalError, Filter, filter_frames};
use crate::filter::Init;
use crate::map::{Landmark, SemanticMap};
use crate::mapping::score::{MATCH_RADIUS_M, MapScore, detection_counts, score_map};
use crate::mapping::{MappingParams, build_map};
use crate::model::SensorModel;
use crate::sim::scenarios::{Scenario, scenario};

/// Run `k` (from 2) of a world with seed `seed` has seed `seed + RUNS_SEED_OFFSET + 100 k` (apart for seeds below 100).
pub const RUNS_SEED_OFFSET: u64 = 3000;

/// The changed world is mapped from this many runs after the change, each.
pub const RUNS_AFTER_CHANGE: [usize; 2] = [1, 2];

/// A map from the first `runs` runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunsFigures {
    pub runs: usize,
    pub frames: usize,
    pub score: MapScore,
    /// Position errors (m) of the objects seen often, located with their detections known.
    pub known_association_errors_m: Vec<f64>,
    /// Wall time of `build_map` (s).
    pub mapping_s: f64,
}

/// One scenario and seed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunsSeed {
    pub scenario: String,
    pub seed: u64,
    /// Maps from 1, 2, ... runs.
    pub maps: Vec<RunsFigures>,
    /// The mapping study's second run, the default filter from a local start, with the true map.
    pub replay_true_map: ReplayFigures,
    /// ... and with the map from every run.
    pub replay_built_map: ReplayFigures,
    /// Change detection from [`RUNS_AFTER_CHANGE`] runs after the change.
    pub changes: Vec<(usize, ChangeFigures)>,
}

/// Runs one scenario and seed with `runs` runs (module doc).
pub fn runs_seed(
    name: &str,
    seed: u64,
    runs: usize,
    params: &MappingParams,
    frames: Option<usize>,
) -> Result<RunsSeed, EvalError> {
    let sc = scenario(name, seed)?;
    let model = SensorModel::new(sc.sensor.clone())?;
    let seeds: Vec<u64> =
        (1..=runs as u64).map(|k| if k == 1 { seed } else { seed + RUNS_SEED_OFFSET + 100 * k }).collect();
    let sims = seeds.iter().map(|&s| simulate_in(&sc, &model, &sc.map, frames, s)).collect::<Result<Vec<_>, _>>()?;
    let mut maps = Vec::with_capacity(runs);
    let mut recorded = Vec::new();
    let mut counts = std::collections::HashMap::new();
    let mut last = None;
    for (k, sim) in sims.iter().enumerate() {
        recorded.extend(recorded_frames(sim));
        for (id, n) in detection_counts(&sim.sources_at_frames) {
            *counts.entry(id).or_insert(0) += n;
        }
        let started = std::time::Instant::now();
        let result = build_map(&model, &recorded, None, params, &mut |_| {})?;
        let mapping_s = started.elapsed().as_secs_f64();
        let seen_often = |l: &Landmark| counts.get(&l.id).copied().unwrap_or(0) >= MIN_DETECTIONS;
        let built: Vec<Landmark> = result.landmarks.iter().map(|l| l.landmark.clone()).collect();
        let score = score_map(&built, sc.map.landmarks(), seen_often, MATCH_RADIUS_M);
        let so_far: Vec<_> = sims[..=k].iter().collect();
        let known = known_association_errors(&model, &so_far, &sc.map, &seen_often, params)?;
        maps.push(RunsFigures {
            runs: k + 1,
            frames: recorded.len(),
            score,
            known_association_errors_m: known,
            mapping_s,
        });
        last = Some(result);
    }
    let result = last.ok_or_else(|| EvalError::Cell(format!("{name}: --runs 0 maps nothing")))?;
    let map = built_map(&result, &model, &recorded, None)?;
    let unstated = crate::io::map::UNSTATED.uncertainty();
    let replay_true_map = replay_local(&sc, &model, &sc.map.clone().with_uncertainty(unstated), seed, frames)?;
    let replay_built_map = replay_local(&sc, &model, &map, seed, frames)?;
    // The objects seen often in the first run are the ones changed, as in the mapping study.
    let first_counts = detection_counts(&sims[0].sources_at_frames);
    let changes = RUNS_AFTER_CHANGE
        .iter()
        .map(|&after| Ok((after, change_detection(&sc, &model, &first_counts, params, (frames, after), seed)?)))
        .collect::<Result<Vec<_>, EvalError>>()?;
    Ok(RunsSeed { scenario: name.to_string(), seed, maps, replay_true_map, replay_built_map, changes })
}

/// The mapping study's second run (seed `seed + REPLAY_SEED_OFFSET`)
/// filtered with `map` by the default filter from a local start.
fn replay_local(
    sc: &Scenario,
    model: &SensorModel,
    map: &SemanticMap,
    seed: u64,
    frames: Option<usize>,
) -> Result<ReplayFigures, EvalError> {
    let again = simulate_in(sc, model, &sc.map, frames, seed + REPLAY_SEED_OFFSET)?;
    let sim_frames = again.frames(sc.sim.robot)?;
    let prepared = sim_frames.iter().map(|f| model.prepare(&f.detections)).collect::<Result<Vec<_>, _>>()?;
    let start = sim_frames.first().map_or(sc.start, |f| f.truth);
    let (cell, params) = replay_cell(sc.name, Filter::Adaptive, Init::Local, seed)?;
    let r =
        filter_frames(&cell, model.clone(), map.clone(), start, &sim_frames, &prepared, params, &mut |_, _, _, _| {})?;
    Ok(ReplayFigures {
        rmse_after_convergence_m: r.rmse_after_convergence_m,
        converged_by_s: r.converged_by_s,
        divergences: r.diverged_frames.len(),
    })
}

/// The study's tables (markdown): per scenario and number of runs, the
/// map's recall, spurious landmarks and position errors beside the
/// known-association limit of the same runs, the mapping time; the replay
/// with the map from every run against the true map; change detection
/// from one and two runs after the change.
pub fn table_markdown(results: &[RunsSeed]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.scenario.as_str()) {
            names.push(&r.scenario);
        }
    }
    let of = |name: &str| results.iter().filter(move |r| r.scenario == name).collect::<Vec<_>>();
    let pct =
        |a: usize, b: usize| if b == 0 { "-".to_string() } else { format!("{:.1} %", 100.0 * a as f64 / b as f64) };
    let q = |v: &[f64], p: f64| if v.is_empty() { f64::NAN } else { crate::stats::quantile(v, p) };
    let mut t = format!(
        "| scenario | runs | seeds | objects seen >= {MIN_DETECTIONS} times | recall | spurious | position error median (m) | known associations median (m) | ratio | mapping time median / max (s) |\n|---|---|---|---|---|---|---|---|---|---|\n"
    );
    let most = results.iter().map(|r| r.maps.len()).max().unwrap_or(0);
    for name in &names {
        for k in 0..most {
            let mut s = MapScore::default();
            let (mut known, mut times) = (Vec::new(), Vec::new());
            for m in of(name).iter().filter_map(|r| r.maps.get(k)) {
                s.add(&m.score);
                known.extend_from_slice(&m.known_association_errors_m);
                times.push(m.mapping_s);
            }
            let (median, limit) = (q(&s.position_errors_m, 0.5), q(&known, 0.5));
            t += &format!(
                "| {name} | {} | {} | {} | {} | {} ({} of {}) | {median:.3} | {limit:.3} | {:.2} | {:.2} / {:.2} |\n",
                k + 1,
                times.len(),
                s.eligible,
                pct(s.recalled, s.eligible),
                pct(s.spurious, s.built),
                s.spurious,
                s.built,
                median / limit,
                q(&times, 0.5),
                times.iter().copied().fold(0.0, f64::max),
            );
        }
    }
    t += &format!(
        "\n| scenario | local RMSE after convergence, true map / map from {most} runs (m) | ratio | divergences, true / built |\n|---|---|---|---|\n"
    );
    for name in &names {
        let rmse = |pick: fn(&RunsSeed) -> &ReplayFigures| {
            let x: Vec<f64> = of(name).iter().filter_map(|r| pick(r).rmse_after_convergence_m).collect();
            if x.is_empty() { f64::NAN } else { x.iter().sum::<f64>() / x.len() as f64 }
        };
        let div = |pick: fn(&RunsSeed) -> &ReplayFigures| of(name).iter().map(|r| pick(r).divergences).sum::<usize>();
        let (a, b) = (rmse(|r| &r.replay_true_map), rmse(|r| &r.replay_built_map));
        t += &format!(
            "| {name} | {a:.3} / {b:.3} | {:.2} | {} / {} |\n",
            b / a,
            div(|r| &r.replay_true_map),
            div(|r| &r.replay_built_map)
        );
    }
    t += "\n| scenario | runs after the change | changes found | false reports per mapping |\n|---|---|---|---|\n";
    for name in &names {
        for after in RUNS_AFTER_CHANGE {
            let c: Vec<&ChangeFigures> =
                of(name).iter().flat_map(|r| r.changes.iter().filter(|(a, _)| *a == after).map(|(_, c)| c)).collect();
            let total: usize = c.iter().map(|c| c.moved.len() + c.removed.len()).sum();
            let found: usize = c.iter().map(|c| c.found).sum();
            let false_reports: usize = c.iter().map(|c| c.false_reports).sum();
            t += &format!(
                "| {name} | {after} | {found} of {total} ({}) | {:.2} |\n",
                pct(found, total),
                false_reports as f64 / c.len().max(1) as f64
            );
        }
    }
    t
}
