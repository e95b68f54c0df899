//! The mapping study (`semloc eval mapping`): for each scenario and seed a
//! fresh simulation is mapped from what its recording holds (the
//! ground-truth track interpolated to the camera frames, with its noise,
//! drift and latency, and the detections; `mapping::build_map` with the
//! scenario's sensor model) and scored against the true map over the
//! objects detected at least [`MIN_DETECTIONS`] times (`mapping::score`).
//! Then a second run through the same world with fresh noise is filtered
//! ([`REPLAY_FILTERS`], local and global start) with the built map and with
//! the true one; and the world is changed ([`MOVED`] objects moved by 1-2 m,
//! [`REMOVED`] removed, among those seen often), simulated again and mapped
//! with the true map as the prior: every change should be reported, and
//! nothing else.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{Cell, Column, EvalError, Filter, filter_frames};
use crate::calibrate::CalibrationFrame;
use crate::filter::{Association, DEFAULT_PARTICLES, FilterParams, Init};
use crate::map::{Landmark, SemanticMap};
use crate::mapping::score::{MATCH_RADIUS_M, MapScore, detection_counts, score_map};
use crate::mapping::{Change, MappingParams, MappingResult, area, build_map};
use crate::model::SensorModel;
use crate::replay::{GroundTruthTrack, Resolved};
use crate::sim::scenarios::{Scenario, scenario};
use crate::sim::{SensorEvent, SimRun, simulate};

/// Scenarios of the study: each as the model draws it and realistic.
pub const SCENARIOS: [&str; 6] =
    ["hallway", "hallway-realistic", "fig4", "fig4-realistic", "office", "office-realistic"];
/// Objects detected in at least this many frames are the ones the map must have.
pub const MIN_DETECTIONS: usize = 5;
/// Objects moved and removed for the change-detection check.
pub const MOVED: usize = 3;
pub const REMOVED: usize = 2;
/// The second run's and the changed world's noise seeds: the map seed plus these.
const REPLAY_SEED_OFFSET: u64 = 1000;
const CHANGE_SEED_OFFSET: u64 = 2000;
/// Ground truth within this of a frame is used for it (as `semloc map` defaults to).
pub const GROUND_TRUTH_TOLERANCE_NS: i64 = 500_000_000;

/// A replay's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayFigures {
    pub rmse_after_convergence_m: Option<f64>,
    /// Seconds from the start to the convergence (10 frames under 1 m).
    pub converged_by_s: Option<f64>,
    pub divergences: usize,
}

/// The second run through the world, filtered with each map.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayPair {
    pub filter: &'static str,
    /// `local` or `global`.
    pub init: &'static str,
    pub true_map: ReplayFigures,
    pub built_map: ReplayFigures,
}

/// Change detection against the true map as the prior.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChangeFigures {
    pub moved: Vec<u32>,
    pub removed: Vec<u32>,
    pub reported_moved: Vec<u32>,
    pub reported_missing: Vec<u32>,
    pub reported_added: Vec<u32>,
    /// Of the `moved` and `removed`, reported as such.
    pub found: usize,
    /// Reports that are not one of those changes.
    pub false_reports: usize,
    pub mapping_s: f64,
}

/// One scenario and seed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MappingSeed {
    pub scenario: String,
    pub seed: u64,
    pub frames: usize,
    pub detections: usize,
    /// Wall time of `build_map` (s).
    pub mapping_s: f64,
    pub rounds: usize,
    pub score: MapScore,
    /// Position errors (m) of the objects seen often, located with their
    /// detections known (`mapping::locate_known` from the true position):
    /// what the recording allows without association uncertainty.
    pub known_association_errors_m: Vec<f64>,
    pub replays: Vec<ReplayPair>,
    pub change: Option<ChangeFigures>,
}

/// What the study runs besides the map itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Parts {
    pub replays: bool,
    pub changes: bool,
    /// Frames per run (default: each scenario's).
    pub frames: Option<usize>,
    /// The built map also declares the free space: the path swept by this radius (m).
    pub free_space_radius_m: Option<f64>,
    /// The filters the second run is replayed with (each with the built and the true map).
    pub filters: &'static [Filter],
}

/// The replays' filters by default: semloc's, semloc's without its
/// detection-driven proposals (with a built map they draw poses that fit its
/// errors: docs/mapping.md), and the plain reference of the paper.
pub const REPLAY_FILTERS: [Filter; 3] = [Filter::Adaptive, Filter::NoProposal, Filter::Reference];

/// The camera frames of a simulated recording as `semloc map` sees them:
/// the detections paired with the recorded ground truth interpolated to
/// their stamps (frames without one left out).
pub fn recorded_frames(run: &SimRun) -> Vec<CalibrationFrame> {
    recorded_frames_indexed(run).into_iter().map(|(_, f)| f).collect()
}

/// [`recorded_frames`] with each one's index among the run's camera frames
/// (`SimRun::truth_at_frames`, `SimRun::sources_at_frames`): the detection
/// events come in that order (every sensor's stamps increase).
fn recorded_frames_indexed(run: &SimRun) -> Vec<(usize, CalibrationFrame)> {
    let mut track = GroundTruthTrack::new(GROUND_TRUTH_TOLERANCE_NS);
    for e in &run.events {
        if let SensorEvent::GroundTruth { t_ns, pose } = e {
            track.push(*t_ns, *pose);
        }
    }
    run.events
        .iter()
        .filter_map(|e| match e {
            SensorEvent::Detections { t_ns, detections } => Some((*t_ns, detections)),
            _ => None,
        })
        .enumerate()
        .filter_map(|(k, (t_ns, detections))| match track.resolve_final(t_ns) {
            Resolved::Pose(pose) => Some((k, CalibrationFrame { t_ns, pose, detections: detections.clone() })),
            Resolved::Missing => None,
        })
        .collect()
}

/// The built map as `semloc map` writes it: bounds from the trajectory
/// padded by the range, and with a radius the free space (`--free-space-radius-m`).
pub fn built_map(
    result: &MappingResult,
    model: &SensorModel,
    frames: &[CalibrationFrame],
    free_space_radius_m: Option<f64>,
) -> Result<SemanticMap, EvalError> {
    let path: Vec<[f64; 2]> = frames.iter().map(|f| [f.pose.x, f.pose.y]).collect();
    let bounds = area::bounds_of(path.iter().copied(), model.params().detection.max_range_m);
    let free_space = free_space_radius_m.map_or_else(Vec::new, |r| area::swept_path(&path, r));
    Ok(result.to_map(model.classes(), Some(bounds), free_space)?)
}

fn simulate_in(
    sc: &Scenario,
    model: &SensorModel,
    world: &SemanticMap,
    frames: Option<usize>,
    seed: u64,
) -> Result<SimRun, EvalError> {
    Ok(simulate(model, world, sc.start, &sc.waypoints, sc.laps, frames.unwrap_or(sc.frames), &sc.sim, seed)?)
}

/// Runs one scenario and seed (module doc).
pub fn run_seed(name: &str, seed: u64, params: &MappingParams, parts: Parts) -> Result<MappingSeed, EvalError> {
    let sc = scenario(name, seed)?;
    let model = SensorModel::new(sc.sensor.clone())?;
    let run = simulate_in(&sc, &model, &sc.map, parts.frames, seed)?;
    let frames = recorded_frames(&run);
    let started = std::time::Instant::now();
    let result = build_map(&model, &frames, None, params, &mut |_| {})?;
    let mapping_s = started.elapsed().as_secs_f64();
    let counts = detection_counts(&run.sources_at_frames);
    let seen_often = |l: &Landmark| counts.get(&l.id).copied().unwrap_or(0) >= MIN_DETECTIONS;
    let built: Vec<Landmark> = result.landmarks.iter().map(|l| l.landmark.clone()).collect();
    let score = score_map(&built, sc.map.landmarks(), seen_often, MATCH_RADIUS_M);
    let known_association_errors_m = known_association_errors(&model, &run, &sc.map, &seen_often, params)?;
    let mut replays = Vec::new();
    if parts.replays {
        let map = built_map(&result, &model, &frames, parts.free_space_radius_m)?;
        let again = simulate_in(&sc, &model, &sc.map, parts.frames, seed + REPLAY_SEED_OFFSET)?;
        let sim_frames = again.frames(sc.sim.robot)?;
        let prepared = sim_frames.iter().map(|f| model.prepare(&f.detections)).collect::<Result<Vec<_>, _>>()?;
        let start = sim_frames.first().map_or(sc.start, |f| f.truth);
        for &filter in parts.filters {
            for (init, label) in [(Init::Local, "local"), (Init::Global, "global")] {
                let particles =
                    if filter == Filter::Reference { crate::filter::REFERENCE_PARTICLES } else { DEFAULT_PARTICLES };
                let cell = Cell {
                    scenario: name.to_string(),
                    column: Column { association: Association::Rfs, init, particles, filter },
                    seed,
                    kidnap_frame: None,
                };
                let filter_params = FilterParams {
                    seed,
                    ..filter
                        .params(particles)
                        .ok_or_else(|| EvalError::Cell(format!("{} runs no filter", filter.name())))?
                };
                let figures = |m: SemanticMap| -> Result<ReplayFigures, EvalError> {
                    let r = filter_frames(&cell, model.clone(), m, start, &sim_frames, &prepared, filter_params)?;
                    Ok(ReplayFigures {
                        rmse_after_convergence_m: r.rmse_after_convergence_m,
                        converged_by_s: r.converged_by_s,
                        divergences: r.diverged_frames.len(),
                    })
                };
                replays.push(ReplayPair {
                    filter: filter.name(),
                    init: label,
                    true_map: figures(sc.map.clone())?,
                    built_map: figures(map.clone())?,
                });
            }
        }
    }
    let change =
        if parts.changes { Some(change_detection(&sc, &model, &counts, params, parts.frames, seed)?) } else { None };
    Ok(MappingSeed {
        scenario: name.to_string(),
        seed,
        frames: frames.len(),
        detections: result.detections,
        mapping_s,
        rounds: result.rounds.len(),
        score,
        known_association_errors_m,
        replays,
        change,
    })
}

/// [`MappingSeed::known_association_errors_m`] of `run`'s recorded frames.
fn known_association_errors(
    model: &SensorModel,
    run: &SimRun,
    map: &SemanticMap,
    seen_often: &dyn Fn(&Landmark) -> bool,
    params: &MappingParams,
) -> Result<Vec<f64>, EvalError> {
    let indexed = recorded_frames_indexed(run);
    let frames: Vec<CalibrationFrame> = indexed.iter().map(|(_, f)| f.clone()).collect();
    let mut errors = Vec::new();
    for l in map.landmarks().iter().filter(|l| seen_often(l)) {
        let assigned: Vec<(usize, usize)> = indexed
            .iter()
            .enumerate()
            .flat_map(|(k, (sim_frame, _))| {
                run.sources_at_frames[*sim_frame]
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| **s == Some(l.id))
                    .map(move |(j, _)| (k, j))
            })
            .collect();
        let (p, _) = crate::mapping::locate_known(model, &frames, &assigned, l.position, params.max_step_m)?;
        errors.push((p[0] - l.position[0]).hypot(p[1] - l.position[1]));
    }
    Ok(errors)
}

/// Moves [`MOVED`] objects seen often by 1-2 m (uniform direction) and
/// removes [`REMOVED`] others, simulates the changed world and maps it
/// with the true map as the prior.
fn change_detection(
    sc: &Scenario,
    model: &SensorModel,
    counts: &std::collections::HashMap<u32, usize>,
    params: &MappingParams,
    frames: Option<usize>,
    seed: u64,
) -> Result<ChangeFigures, EvalError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xc4a9_6e00);
    let mut often: Vec<u32> = sc
        .map
        .landmarks()
        .iter()
        .filter(|l| counts.get(&l.id).copied().unwrap_or(0) >= MIN_DETECTIONS)
        .map(|l| l.id)
        .collect();
    if often.len() < MOVED + REMOVED {
        return Err(EvalError::Cell(format!(
            "{}: only {} objects detected {MIN_DETECTIONS} times or more",
            sc.name,
            often.len()
        )));
    }
    often.shuffle(&mut rng);
    let (moved, removed) = (often[..MOVED].to_vec(), often[MOVED..MOVED + REMOVED].to_vec());
    let world: Vec<Landmark> = sc
        .map
        .landmarks()
        .iter()
        .filter(|l| !removed.contains(&l.id))
        .map(|l| {
            if !moved.contains(&l.id) {
                return l.clone();
            }
            let (d, a) = (rng.random_range(1.0..2.0), rng.random_range(0.0..std::f64::consts::TAU));
            Landmark { position: [l.position[0] + d * f64::cos(a), l.position[1] + d * f64::sin(a)], ..l.clone() }
        })
        .collect();
    let world = SemanticMap::new(sc.map.classes().to_vec(), world)?;
    let run = simulate_in(sc, model, &world, frames, seed + CHANGE_SEED_OFFSET)?;
    let started = std::time::Instant::now();
    let result = build_map(model, &recorded_frames(&run), Some(&sc.map), params, &mut |_| {})?;
    let mapping_s = started.elapsed().as_secs_f64();
    let (mut reported_moved, mut reported_missing, mut reported_added) = (Vec::new(), Vec::new(), Vec::new());
    for c in &result.changes {
        match c {
            Change::Moved { id, .. } => reported_moved.push(*id),
            Change::Missing { id, .. } => reported_missing.push(*id),
            Change::Added { id, .. } => reported_added.push(*id),
        }
    }
    let found = reported_moved.iter().filter(|id| moved.contains(id)).count()
        + reported_missing.iter().filter(|id| removed.contains(id)).count();
    let false_reports = reported_moved.len() + reported_missing.len() + reported_added.len() - found;
    Ok(ChangeFigures {
        moved,
        removed,
        reported_moved,
        reported_missing,
        reported_added,
        found,
        false_reports,
        mapping_s,
    })
}

/// The study's tables (Markdown): the map against the truth, the replays
/// with the built map against the true one, change detection; per scenario
/// over its seeds, in the order of `results`.
pub fn table_markdown(results: &[MappingSeed]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.scenario.as_str()) {
            names.push(&r.scenario);
        }
    }
    fn of<'a>(results: &'a [MappingSeed], name: &'a str) -> impl Iterator<Item = &'a MappingSeed> {
        results.iter().filter(move |r| r.scenario == name)
    }
    let pct =
        |a: usize, b: usize| if b == 0 { "-".to_string() } else { format!("{:.1} %", 100.0 * a as f64 / b as f64) };
    let mut t = format!(
        "| scenario | seeds | objects seen >= {MIN_DETECTIONS} times | recall | position error median / p95 (m) | known associations: median / p95 (m) | class correct | spurious | mapping time median / max (s) |\n|---|---|---|---|---|---|---|---|---|\n"
    );
    for name in &names {
        let mut s = MapScore::default();
        let mut times: Vec<f64> = Vec::new();
        let mut known: Vec<f64> = Vec::new();
        for r in of(results, name) {
            s.add(&r.score);
            times.push(r.mapping_s);
            known.extend_from_slice(&r.known_association_errors_m);
        }
        let q = |v: &[f64], p: f64| if v.is_empty() { f64::NAN } else { crate::stats::quantile(v, p) };
        t += &format!(
            "| {name} | {} | {} | {} | {:.3} / {:.3} | {:.3} / {:.3} | {} | {} ({} of {}) | {:.2} / {:.2} |\n",
            times.len(),
            s.eligible,
            pct(s.recalled, s.eligible),
            q(&s.position_errors_m, 0.5),
            q(&s.position_errors_m, 0.95),
            q(&known, 0.5),
            q(&known, 0.95),
            pct(s.class_correct, s.recalled),
            pct(s.spurious, s.built),
            s.spurious,
            s.built,
            q(&times, 0.5),
            times.iter().copied().fold(0.0, f64::max),
        );
    }
    if results.iter().any(|r| !r.replays.is_empty()) {
        t += "\n| scenario | filter | local RMSE after convergence, true map / built map (m) | ratio | global: converged within 60 s, true / built | global RMSE, true / built (m) | divergences, true / built |\n|---|---|---|---|---|---|---|\n";
        let mut filters: Vec<&str> = Vec::new();
        for p in results.iter().flat_map(|r| &r.replays) {
            if !filters.contains(&p.filter) {
                filters.push(p.filter);
            }
        }
        for name in &names {
            for filter in &filters {
                let pick = |init: &str, built: bool| -> Vec<&ReplayFigures> {
                    of(results, name)
                        .flat_map(|r| {
                            r.replays
                                .iter()
                                .filter(|p| p.init == init && p.filter == *filter)
                                .map(move |p| if built { &p.built_map } else { &p.true_map })
                        })
                        .collect()
                };
                let rmse = |v: &[&ReplayFigures]| {
                    let x: Vec<f64> = v.iter().filter_map(|f| f.rmse_after_convergence_m).collect();
                    if x.is_empty() { f64::NAN } else { x.iter().sum::<f64>() / x.len() as f64 }
                };
                let within =
                    |v: &[&ReplayFigures]| v.iter().filter(|f| f.converged_by_s.is_some_and(|s| s <= 60.0)).count();
                let div = |v: &[&ReplayFigures]| v.iter().map(|f| f.divergences).sum::<usize>();
                let (lt, lb, gt, gb) =
                    (pick("local", false), pick("local", true), pick("global", false), pick("global", true));
                t += &format!(
                    "| {name} | {filter} | {:.3} / {:.3} | {:.2} | {}/{} / {}/{} | {:.3} / {:.3} | {} / {} |\n",
                    rmse(&lt),
                    rmse(&lb),
                    rmse(&lb) / rmse(&lt),
                    within(&gt),
                    gt.len(),
                    within(&gb),
                    gb.len(),
                    rmse(&gt),
                    rmse(&gb),
                    div(&lt) + div(&gt),
                    div(&lb) + div(&gb),
                );
            }
        }
    }
    if results.iter().any(|r| r.change.is_some()) {
        t += &format!(
            "\n| scenario | seeds with all {} changes and nothing else | changes found | false reports |\n|---|---|---|---|\n",
            MOVED + REMOVED
        );
        for name in &names {
            let c: Vec<&ChangeFigures> = of(results, name).filter_map(|r| r.change.as_ref()).collect();
            let perfect = c.iter().filter(|c| c.found == MOVED + REMOVED && c.false_reports == 0).count();
            t += &format!(
                "| {name} | {perfect}/{} | {}/{} | {} |\n",
                c.len(),
                c.iter().map(|c| c.found).sum::<usize>(),
                c.len() * (MOVED + REMOVED),
                c.iter().map(|c| c.false_reports).sum::<usize>()
            );
        }
    }
    t
}
