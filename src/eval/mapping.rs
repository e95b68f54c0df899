//! The mapping study (`semloc eval mapping`): for each scenario and seed a
//! fresh simulation is mapped from what its recording holds (the
//! ground-truth track interpolated to the camera frames, with its noise,
//! drift and latency, and the detections; `mapping::build_map` with the
//! scenario's sensor model) and scored against the true map over the
//! objects detected at least [`MIN_DETECTIONS`] times (`mapping::score`).
//! Then a second run through the same world with fresh noise is filtered
//! ([`REPLAY_FILTERS`], local and global start) with the built map, the
//! true one and the true one perturbed (`sim::map_error::MapError::STUDY`),
//! the true and the perturbed stating no uncertainty (a hand-made map's
//! defaults, `map::UNSTATED_*`); the map's health (`crate::health`) of the
//! default filter's local replays is scored against what is wrong with the
//! map ([`HealthFigures`]); and the world is changed ([`MOVED`] objects moved by 1-2 m,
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
use crate::filter::{Localization, ParticleFilter, StepReport};
use crate::geometry::Pose2;
use crate::health::{Health, HealthParams, MapHealth, SuspectKind};
use crate::likelihood::{Scratch, set_association_marginals};
use crate::map::{Landmark, SemanticMap};
use crate::mapping::score::{MATCH_RADIUS_M, MapScore, detection_counts, score_map};
use crate::mapping::{Change, MappingParams, MappingResult, area, build_map};
use crate::model::PreparedDetections;
use crate::model::SensorModel;
use crate::replay::{GroundTruthTrack, Resolved};
use crate::sim::SimFrame;
use crate::sim::map_error::{MapError, Perturbation, perturb};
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
pub(super) const REPLAY_SEED_OFFSET: u64 = 1000;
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

/// The second run through the world, filtered with each map: the true
/// one, the one built from the first run, and the true one with
/// [`MapError::STUDY`]'s errors (seeded by the seed).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayPair {
    pub filter: &'static str,
    /// `local` or `global`.
    pub init: &'static str,
    pub true_map: ReplayFigures,
    pub built_map: ReplayFigures,
    #[serde(default)]
    pub perturbed_map: Option<ReplayFigures>,
}

/// An unmapped object reported within this of a left-out object of its class found it (m).
pub const FOUND_RADIUS_M: f64 = 1.5;
/// A landmark this far from its object has moved (m; the threshold) ...
pub const MOVED_M: f64 = 0.5;
/// ... and a `moved` flag on one closer than this is false (m).
pub const NOT_MOVED_M: f64 = 0.25;

/// What the map's health (`crate::health`) flagged in one replay (the
/// default filter from a local start) against what is wrong with the map.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct HealthFigures {
    /// Phantom landmarks; those judged (enough detections expected at the
    /// estimates); those flagged missing.
    pub phantoms: usize,
    pub phantoms_judged: usize,
    pub phantoms_flagged: usize,
    /// Objects left out of the map; those the robot passed within range (at
    /// least `HealthParams::min_expected` detections expected along the
    /// true path); those reported unmapped (within [`FOUND_RADIUS_M`], same class).
    pub left_out: usize,
    pub left_out_passed: usize,
    pub left_out_found: usize,
    /// Landmarks more than [`MOVED_M`] from their object; those judged; those flagged moved.
    pub moved: usize,
    pub moved_judged: usize,
    pub moved_flagged: usize,
    /// Flags that are none of these: `missing` on a landmark whose object
    /// is there with its class within [`MOVED_M`], `moved` on one within
    /// [`NOT_MOVED_M`], `unmapped` with no left-out object near (nor the
    /// object of a wrong-class or moved landmark).
    pub false_flags: usize,
}

/// The map's health with the true map and with the perturbed one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HealthPair {
    pub true_map: HealthFigures,
    pub perturbed_map: HealthFigures,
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
    #[serde(default)]
    pub health: Option<HealthPair>,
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

/// The replays' filters by default: semloc's and the plain reference of
/// the paper (which takes every map as exact, as the paper does).
pub const REPLAY_FILTERS: [Filter; 2] = [Filter::Adaptive, Filter::Reference];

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

pub(super) fn simulate_in(
    sc: &Scenario,
    model: &SensorModel,
    world: &SemanticMap,
    frames: Option<usize>,
    seed: u64,
) -> Result<SimRun, EvalError> {
    Ok(simulate(model, world, sc.start, &sc.waypoints, sc.laps, frames.unwrap_or(sc.frames), &sc.sim, seed)?)
}

/// The cell and the parameters of a replay of the study's second run by
/// `filter` from `init` (the reference with its particles, the others with
/// the default's).
pub(super) fn replay_cell(
    name: &str,
    filter: Filter,
    init: Init,
    seed: u64,
) -> Result<(Cell, FilterParams), EvalError> {
    let particles = if filter == Filter::Reference { crate::filter::REFERENCE_PARTICLES } else { DEFAULT_PARTICLES };
    let cell = Cell {
        scenario: name.to_string(),
        column: Column { association: Association::Rfs, init, particles, filter },
        seed,
        kidnap_frame: None,
    };
    let params = FilterParams {
        seed,
        ..filter.params(particles).ok_or_else(|| EvalError::Cell(format!("{} runs no filter", filter.name())))?
    };
    Ok((cell, params))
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
    let known_association_errors_m = known_association_errors(&model, &[&run], &sc.map, &seen_often, params)?;
    let mut replays = Vec::new();
    let mut health = None;
    if parts.replays {
        let map = built_map(&result, &model, &frames, parts.free_space_radius_m)?;
        // The true and the perturbed map as a user has them: stating nothing of their errors.
        let unstated = crate::io::map::UNSTATED.uncertainty();
        let true_map = sc.map.clone().with_uncertainty(unstated);
        let (perturbed, perturbation) = perturb(&sc.map, &MapError::STUDY, seed)?;
        let perturbed = perturbed.with_uncertainty(unstated);
        let again = simulate_in(&sc, &model, &sc.map, parts.frames, seed + REPLAY_SEED_OFFSET)?;
        let sim_frames = again.frames(sc.sim.robot)?;
        let prepared = sim_frames.iter().map(|f| model.prepare(&f.detections)).collect::<Result<Vec<_>, _>>()?;
        let start = sim_frames.first().map_or(sc.start, |f| f.truth);
        for &filter in parts.filters {
            for (init, label) in [(Init::Local, "local"), (Init::Global, "global")] {
                let (cell, filter_params) = replay_cell(name, filter, init, seed)?;
                // The map's health is judged with the default filter from a local start.
                let judge = filter == Filter::Adaptive && init == Init::Local;
                let figures = |m: &SemanticMap| -> Result<(ReplayFigures, Option<MapHealth>), EvalError> {
                    let mut h = judge.then(|| (MapHealth::new(m, HealthParams::default()), Scratch::default()));
                    let mut observe = |f: &ParticleFilter, _: &SimFrame, z: &PreparedDetections, r: &StepReport| {
                        let Some((h, scratch)) = h.as_mut().filter(|_| r.status == Localization::Converged) else {
                            return;
                        };
                        let pose = &r.estimate.pose;
                        let config = &f.params().likelihood;
                        if let Ok(marginals) =
                            set_association_marginals(f.model(), pose, f.map().landmarks(), z, config, scratch)
                        {
                            h.observe(f.model(), f.map(), (0, pose), z.detections(), &marginals);
                        }
                    };
                    let r = filter_frames(
                        &cell,
                        model.clone(),
                        m.clone(),
                        start,
                        &sim_frames,
                        &prepared,
                        filter_params,
                        &mut observe,
                    )?;
                    let figures = ReplayFigures {
                        rmse_after_convergence_m: r.rmse_after_convergence_m,
                        converged_by_s: r.converged_by_s,
                        divergences: r.diverged_frames.len(),
                    };
                    Ok((figures, h.map(|h| h.0)))
                };
                let (true_figures, true_health) = figures(&true_map)?;
                let (perturbed_figures, perturbed_health) = figures(&perturbed)?;
                if let (Some(t), Some(p)) = (true_health, perturbed_health) {
                    let truth: Vec<Pose2> = sim_frames.iter().map(|f| f.truth).collect();
                    health = Some(HealthPair {
                        true_map: score_health(&model, &sc.map, &true_map, None, &t, &truth)?,
                        perturbed_map: score_health(&model, &sc.map, &perturbed, Some(&perturbation), &p, &truth)?,
                    });
                }
                replays.push(ReplayPair {
                    filter: filter.name(),
                    init: label,
                    true_map: true_figures,
                    built_map: figures(&map)?.0,
                    perturbed_map: Some(perturbed_figures),
                });
            }
        }
    }
    let change = if parts.changes {
        Some(change_detection(&sc, &model, &counts, params, (parts.frames, 1), seed)?)
    } else {
        None
    };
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
        health,
        change,
    })
}

/// [`HealthFigures`] of one replay with `map` (`world` perturbed as
/// `perturbation` says; `None`: the true map, where every flag is false),
/// `truth` the second run's true poses.
fn score_health(
    model: &SensorModel,
    world: &SemanticMap,
    map: &SemanticMap,
    perturbation: Option<&Perturbation>,
    health: &MapHealth,
    truth: &[Pose2],
) -> Result<HealthFigures, EvalError> {
    let suspects = health.suspects(model, map)?;
    let none = Perturbation::default();
    let p = perturbation.unwrap_or(&none);
    let object = |id: u32| world.landmarks().iter().find(|l| l.id == id);
    let offset =
        |l: &Landmark| object(l.id).map(|w| (l.position[0] - w.position[0]).hypot(l.position[1] - w.position[1]));
    let judged = |k: usize| health.health(k) != Health::Unjudged;
    let flagged = |kind: SuspectKind, id: u32| suspects.iter().any(|s| s.kind == kind && s.landmark == Some(id));
    let mut f = HealthFigures::default();
    for (k, l) in map.landmarks().iter().enumerate() {
        if p.phantoms.contains(&l.id) {
            f.phantoms += 1;
            f.phantoms_judged += usize::from(judged(k));
            f.phantoms_flagged += usize::from(flagged(SuspectKind::Missing, l.id));
        } else if offset(l).is_some_and(|d| d > MOVED_M) {
            f.moved += 1;
            f.moved_judged += usize::from(judged(k));
            f.moved_flagged += usize::from(flagged(SuspectKind::Moved, l.id));
        }
    }
    let left_out: Vec<&Landmark> = p.left_out.iter().filter_map(|&id| object(id)).collect();
    let near = |s: &crate::health::Suspect, w: &Landmark| {
        s.class == w.class && (s.position[0] - w.position[0]).hypot(s.position[1] - w.position[1]) <= FOUND_RADIUS_M
    };
    let unmapped: Vec<&crate::health::Suspect> = suspects.iter().filter(|s| s.kind == SuspectKind::Unmapped).collect();
    for w in &left_out {
        f.left_out += 1;
        let expected: f64 = truth.iter().map(|x| model.detection_probability(x, w)).sum();
        if expected >= health.params.min_expected {
            f.left_out_passed += 1;
            f.left_out_found += usize::from(unmapped.iter().any(|s| near(s, w)));
        }
    }
    // A flag on a landmark that is wrong in another way than the flag says
    // (a wrong class or a moved one flagged missing, the object of either
    // reported unmapped) is not false.
    let wrong_in_map = |id: u32| {
        p.phantoms.contains(&id)
            || p.wrong_class.contains(&id)
            || map.landmarks().iter().find(|l| l.id == id).and_then(offset).is_some_and(|d| d > MOVED_M)
    };
    let misplaced: Vec<&Landmark> = world.landmarks().iter().filter(|w| wrong_in_map(w.id)).collect();
    for s in &suspects {
        let id = s.landmark.unwrap_or(u32::MAX);
        let wrong = match s.kind {
            SuspectKind::Missing => !wrong_in_map(id),
            SuspectKind::Moved => {
                map.landmarks().iter().find(|l| l.id == id).and_then(offset).is_none_or(|d| d < NOT_MOVED_M)
            }
            SuspectKind::Unmapped => !left_out.iter().chain(&misplaced).any(|w| near(s, w)),
        };
        f.false_flags += usize::from(wrong);
    }
    Ok(f)
}

/// [`MappingSeed::known_association_errors_m`] of `run`'s recorded frames.
/// Of `runs` through one world (their recorded frames one after the other).
pub(super) fn known_association_errors(
    model: &SensorModel,
    runs: &[&SimRun],
    map: &SemanticMap,
    seen_often: &dyn Fn(&Landmark) -> bool,
    params: &MappingParams,
) -> Result<Vec<f64>, EvalError> {
    // Each recorded frame with the sources of its detections.
    let mut frames: Vec<CalibrationFrame> = Vec::new();
    let mut sources: Vec<&[Option<u32>]> = Vec::new();
    for run in runs {
        for (sim_frame, f) in recorded_frames_indexed(run) {
            frames.push(f);
            sources.push(&run.sources_at_frames[sim_frame]);
        }
    }
    let mut errors = Vec::new();
    for l in map.landmarks().iter().filter(|l| seen_often(l)) {
        let assigned: Vec<(usize, usize)> = sources
            .iter()
            .enumerate()
            .flat_map(|(k, sources)| {
                sources.iter().enumerate().filter(|(_, s)| **s == Some(l.id)).map(move |(j, _)| (k, j))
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
/// Change detection from `runs_after` runs through the changed world (seeds
/// `seed + CHANGE_SEED_OFFSET + 100 j`), mapped together with the true map
/// as the prior; the objects seen often (`counts`) are the ones changed.
pub(super) fn change_detection(
    sc: &Scenario,
    model: &SensorModel,
    counts: &std::collections::HashMap<u32, usize>,
    params: &MappingParams,
    (frames, runs_after): (Option<usize>, usize),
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
    let mut recorded = Vec::new();
    for j in 0..runs_after as u64 {
        recorded.extend(recorded_frames(&simulate_in(sc, model, &world, frames, seed + CHANGE_SEED_OFFSET + 100 * j)?));
    }
    let started = std::time::Instant::now();
    let result = build_map(model, &recorded, Some(&sc.map), params, &mut |_| {})?;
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
        t += "\n| scenario | filter | local RMSE after convergence, true / built / perturbed map (m) | ratios to the true map's | global: converged within 60 s, true / built / perturbed | global RMSE, true / built / perturbed (m) | divergences, true / built / perturbed |\n|---|---|---|---|---|---|---|\n";
        let mut filters: Vec<&str> = Vec::new();
        for p in results.iter().flat_map(|r| &r.replays) {
            if !filters.contains(&p.filter) {
                filters.push(p.filter);
            }
        }
        for name in &names {
            for filter in &filters {
                let pick = |init: &str, map: usize| -> Vec<&ReplayFigures> {
                    of(results, name)
                        .flat_map(|r| {
                            r.replays.iter().filter(|p| p.init == init && p.filter == *filter).filter_map(move |p| {
                                [Some(&p.true_map), Some(&p.built_map), p.perturbed_map.as_ref()][map]
                            })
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
                let local: Vec<Vec<&ReplayFigures>> = (0..3).map(|m| pick("local", m)).collect();
                let global: Vec<Vec<&ReplayFigures>> = (0..3).map(|m| pick("global", m)).collect();
                let join = |f: &dyn Fn(usize) -> String| (0..3).map(f).collect::<Vec<_>>().join(" / ");
                let ratio = |m: usize| rmse(&local[m]) / rmse(&local[0]);
                t += &format!(
                    "| {name} | {filter} | {} | {:.2} / {:.2} | {} | {} | {} |\n",
                    join(&|m| format!("{:.3}", rmse(&local[m]))),
                    ratio(1),
                    ratio(2),
                    join(&|m| format!("{}/{}", within(&global[m]), global[m].len())),
                    join(&|m| format!("{:.3}", rmse(&global[m]))),
                    join(&|m| (div(&local[m]) + div(&global[m])).to_string()),
                );
            }
        }
    }
    if results.iter().any(|r| r.health.is_some()) {
        t += "\n| scenario | map | phantoms flagged missing: of those judged (all) | left-out objects found unmapped: of those passed (all) | landmarks moved > 0.5 m flagged: of those judged (all) | false flags per run |\n|---|---|---|---|---|---|\n";
        for name in &names {
            let h: Vec<&HealthPair> = of(results, name).filter_map(|r| r.health.as_ref()).collect();
            for (label, pick) in [
                ("true", (|p: &HealthPair| p.true_map.clone()) as fn(&HealthPair) -> HealthFigures),
                ("perturbed", |p: &HealthPair| p.perturbed_map.clone()),
            ] {
                let f: Vec<HealthFigures> = h.iter().map(|p| pick(p)).collect();
                let sum = |g: fn(&HealthFigures) -> usize| f.iter().map(g).sum::<usize>();
                t += &format!(
                    "| {name} | {label} | {} of {} ({}) | {} of {} ({}) | {} of {} ({}) | {:.2} |\n",
                    sum(|x| x.phantoms_flagged),
                    sum(|x| x.phantoms_judged),
                    sum(|x| x.phantoms),
                    sum(|x| x.left_out_found),
                    sum(|x| x.left_out_passed),
                    sum(|x| x.left_out),
                    sum(|x| x.moved_flagged),
                    sum(|x| x.moved_judged),
                    sum(|x| x.moved),
                    sum(|x| x.false_flags) as f64 / f.len().max(1) as f64,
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

/// One kidnapped run of the default filter ([`super::KIDNAP`]: fig4 from a
/// local start, carried to the mirror pose at frame 150, its full length
/// whatever the study's `--frames`), with the true map given exactly
/// (`exact`, as the global-localization study has it) or as a hand-made map
/// states it (`hand-made`: no uncertainty stated, so the unstated defaults,
/// and the rival hypothesis runs, `filter::rival`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KidnapRun {
    pub map: &'static str,
    pub result: super::CellResult,
}

/// The kidnapped run of `seed` (the true map `hand_made` or exact).
pub fn kidnap_run(seed: u64, hand_made: bool) -> Result<KidnapRun, EvalError> {
    let (scenario, frame, frames) = super::KIDNAP;
    let column = Column { filter: Filter::Adaptive, ..Column::plain(Association::Rfs, Init::Local, DEFAULT_PARTICLES) };
    let cell = Cell { scenario: scenario.into(), column, seed, kidnap_frame: Some(frame) };
    let params = FilterParams { seed, ..FilterParams::adaptive(DEFAULT_PARTICLES) };
    let unstated = crate::io::map::UNSTATED.uncertainty();
    let result =
        super::run_cell_in(&cell, Some(frames), params, |m| if hand_made { m.with_uncertainty(unstated) } else { m })?;
    Ok(KidnapRun { map: if hand_made { "hand-made" } else { "exact" }, result })
}

/// The kidnapping tables (Markdown, `table::kidnap_markdown`), one per way the true map is given.
pub fn kidnap_table_markdown(runs: &[KidnapRun]) -> String {
    let mut t = String::new();
    for map in ["exact", "hand-made"] {
        let of: Vec<super::CellResult> = runs.iter().filter(|r| r.map == map).map(|r| r.result.clone()).collect();
        if !of.is_empty() {
            t += &format!("The true map given as {map}:\n\n{}\n", super::table::kidnap_markdown(&of));
        }
    }
    t
}
