//! The named scenarios, mirroring the paper's experiments (Sec. V). Their
//! parameters are fixed here (and in docs/recordings.md, "Scenarios") before any filter is tuned
//! on them; only the seed varies.
//!
//! | name | world | objects | classes | clutter | frames |
//! |---|---|---|---|---|---|
//! | `hallway` | a 3 m wide, 60 m long corridor in the 60 m x 10 m frame of Fig. 1 | doors every 5 m on both walls, 10 chairs along them | 2 | 1 | 240 |
//! | `fig4` | 25 m x 25 m | 45 random | 2 | 2 | 462 |
//! | `fig5` | 25 m x 25 m | 150 random | 5 | 4 | 300 |
//! | `fig9` | 40 m x 40 m, a 20 m tile repeated 2 x 2 (aliasing) plus 3 objects that break the symmetry | 83 | 2 | 2 | 400 |
//! | `office` | 34 m x 22 m: a ring of 2.4 m corridors with an off-centre cross corridor (free space declared) | 34 doors on both sides of the corridors, 3 clusters of 3 chairs | 2 | 1.5 | 300 |
//!
//! All use the paper's sensor constants (fig5 adds a 5-class confusion
//! matrix: 0.88 on the diagonal, 0.03 elsewhere) and semloc's simulated
//! robot (0.5 m/s, IMU 100 Hz, encoders 40 Hz, ground truth 10 Hz, camera 1 Hz).
//!
//! The hallway was first a 10 m wide hall with the doors on its outer edges:
//! the robot was never nearer than 5 m to a door, where eq. (2) gives a
//! detection probability of at most 0.27, so the frames carried almost no
//! information and no filter could reach the paper's real-robot accuracy.
//! Fig. 1 plots the paper's hallway in a 60 m x 10 m frame; a building
//! corridor is about 3 m wide, which is what the scenario now is (changed when
//! the replay issue measured it, before the defaults were chosen).

use super::SimError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{SimParams, random_map, square_tour};
use crate::geometry::Pose2;
use crate::map::{Landmark, SemanticMap};
use crate::model::{ClassId, ConfusionMatrix, SensorModelParams};

/// The hallway's walls (y, m): a 3 m wide corridor.
pub const HALLWAY_WALLS_M: [f64; 2] = [3.5, 6.5];

/// Scenario names, for the CLI.
pub const NAMES: [&str; 5] = ["hallway", "fig4", "fig5", "fig9", "office"];
/// [`NAMES`] with [`REALISTIC_SUFFIX`].
pub const REALISTIC_NAMES: [&str; 5] =
    ["hallway-realistic", "fig4-realistic", "fig5-realistic", "fig9-realistic", "office-realistic"];

/// The office's corridors (beyond the paper, for global localization):
/// centre lines of a ring around `[0, 34] x [0, 22]` m and a cross corridor
/// at x = 13 m, each 2.4 m wide.
pub const OFFICE_CORRIDOR_WIDTH_M: f64 = 2.4;
const OFFICE_SIZE_M: [f64; 2] = [34.0, 22.0];
const OFFICE_CROSS_X_M: f64 = 13.0;

/// The office's corridor centre lines, as segments.
fn office_corridors() -> Vec<([f64; 2], [f64; 2])> {
    let h = 0.5 * OFFICE_CORRIDOR_WIDTH_M;
    let [w, t] = OFFICE_SIZE_M;
    vec![
        ([h, h], [w - h, h]),
        ([w - h, h], [w - h, t - h]),
        ([w - h, t - h], [h, t - h]),
        ([h, t - h], [h, h]),
        ([OFFICE_CROSS_X_M, h], [OFFICE_CROSS_X_M, t - h]),
    ]
}

/// The office map for `seed`: doors on both walls of every corridor at
/// irregular spacing, three clusters of chairs, free space = the corridors.
fn office_map(seed: u64) -> Result<SemanticMap, crate::model::ModelError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let h = 0.5 * OFFICE_CORRIDOR_WIDTH_M;
    let mut landmarks: Vec<Landmark> = Vec::new();
    let mut free_space = Vec::new();
    let corridors = office_corridors();
    let in_other_corridor = |p: [f64; 2], own: usize| {
        corridors.iter().enumerate().any(|(k, (a, b))| {
            k != own
                && p[0] > a[0].min(b[0]) - h - 0.3
                && p[0] < a[0].max(b[0]) + h + 0.3
                && p[1] > a[1].min(b[1]) - h - 0.3
                && p[1] < a[1].max(b[1]) + h + 0.3
        })
    };
    for (k, (a, b)) in corridors.iter().enumerate() {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let (ux, uy) = ((b[0] - a[0]) / len, (b[1] - a[1]) / len);
        free_space.push(vec![
            [a[0].min(b[0]) - h, a[1].min(b[1]) - h],
            [a[0].max(b[0]) + h, a[1].min(b[1]) - h],
            [a[0].max(b[0]) + h, a[1].max(b[1]) + h],
            [a[0].min(b[0]) - h, a[1].max(b[1]) + h],
        ]);
        // Doors every 3-6 m along each wall, skipping junctions.
        for side in [-1.0, 1.0] {
            let mut s = rng.random_range(1.0..4.0);
            while s < len - 1.0 {
                let p = [a[0] + ux * s - side * uy * h, a[1] + uy * s + side * ux * h];
                if !in_other_corridor(p, k) {
                    let yaw = (side * ux).atan2(-side * uy);
                    landmarks.push(Landmark {
                        id: landmarks.len() as u32,
                        class: ClassId(0),
                        position: p,
                        yaw_rad: yaw,
                        ..Default::default()
                    });
                }
                s += rng.random_range(3.0..9.0);
            }
        }
    }
    // Three clusters of three chairs against a wall: near a corner, in the cross corridor, on the top corridor.
    for c in [[30.5, 1.9], [12.4, 9.0], [22.0, 20.3]] {
        for _ in 0..3 {
            let p = [c[0] + rng.random_range(-0.6..0.6), c[1] + rng.random_range(-0.3..0.3)];
            landmarks.push(Landmark {
                id: landmarks.len() as u32,
                class: ClassId(1),
                position: p,
                yaw_rad: rng.random_range(-3.1..3.1),
                ..Default::default()
            });
        }
    }
    SemanticMap::new(two_classes(), landmarks)?.with_bounds([0.0, 0.0], OFFICE_SIZE_M)?.with_free_space(free_space)
}

/// fig9's tile side (m): the map is this tile repeated 2 x 2.
pub const FIG9_TILE_M: f64 = 20.0;

/// Everything needed to simulate one named scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: &'static str,
    pub map: SemanticMap,
    pub sensor: SensorModelParams,
    pub start: Pose2,
    pub waypoints: Vec<[f64; 2]>,
    pub laps: usize,
    pub frames: usize,
    pub sim: SimParams,
}

impl Scenario {
    /// This scenario's [`aliases`].
    pub fn aliases(&self) -> Vec<[f64; 2]> {
        aliases(self.name)
    }
}

/// Translations that carry scenario `name`'s repeated structure onto itself
/// (fig9: its tile, one step in x, y or both, either way; empty for the
/// others, which repeat nothing exactly, and for unknown names).
/// `eval::alias` compares the true path with its copies shifted by these.
pub fn aliases(name: &str) -> Vec<[f64; 2]> {
    match name.strip_suffix(REALISTIC_SUFFIX).unwrap_or(name) {
        "fig9" => {
            let steps = [-FIG9_TILE_M, 0.0, FIG9_TILE_M];
            steps.iter().flat_map(|&dx| steps.iter().map(move |&dy| [dx, dy])).filter(|d| *d != [0.0, 0.0]).collect()
        }
        _ => Vec::new(),
    }
}

fn two_classes() -> Vec<String> {
    vec!["door".into(), "chair".into()]
}

/// A fresh simulation of scenario `name` with `seed` (map layout and sensor
/// noise): the scenario, its sensor model and the run of `frames` camera
/// frames (default: the scenario's).
pub fn simulated(
    name: &str,
    seed: u64,
    frames: Option<usize>,
) -> Result<(Scenario, crate::model::SensorModel, super::SimRun), SimError> {
    simulated_with(name, seed, frames, |_| {})
}

/// As [`simulated`], with the scenario changed by `adjust` first (e.g. a
/// kidnapping in its simulator settings, more laps, another sensor).
pub fn simulated_with(
    name: &str,
    seed: u64,
    frames: Option<usize>,
    adjust: impl FnOnce(&mut Scenario),
) -> Result<(Scenario, crate::model::SensorModel, super::SimRun), SimError> {
    simulated_in_world(name, (seed, seed), frames, adjust)
}

/// As [`simulated_with`], the world (its map) from `world_seed` and the
/// run's noise from `run_seed`: several runs through one world.
pub fn simulated_in_world(
    name: &str,
    (world_seed, run_seed): (u64, u64),
    frames: Option<usize>,
    adjust: impl FnOnce(&mut Scenario),
) -> Result<(Scenario, crate::model::SensorModel, super::SimRun), SimError> {
    let mut sc = scenario(name, world_seed)?;
    adjust(&mut sc);
    let model = crate::model::SensorModel::new(sc.sensor.clone())?;
    let frames = frames.unwrap_or(sc.frames);
    let run = super::simulate(&model, &sc.map, sc.start, &sc.waypoints, sc.laps, frames, &sc.sim, run_seed)?;
    Ok((sc, model, run))
}

/// Where a kidnapped robot is carried: the mirror image of its true pose
/// through the centre of the map's bounds, turned round (far from where the
/// filter believes it is, inside the bounds; for open maps like fig4: it
/// is not checked against free-space polygons).
pub fn kidnap_pose(map: &SemanticMap, truth: Pose2) -> Pose2 {
    let ([x0, y0], [x1, y1]) = map.robot_bounds().unwrap_or(([0.0, 0.0], [0.0, 0.0]));
    Pose2::new(x0 + x1 - truth.x, y0 + y1 - truth.y, crate::geometry::wrap_angle(truth.theta + std::f64::consts::PI))
}

/// Troubles built into a run (the divergence explanation's constructed cases, the kidnapping study).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Troubles {
    /// Just before this camera frame the robot is carried to [`kidnap_pose`] of the pose it would have had there.
    pub kidnap_frame: Option<usize>,
    /// `(first, last, factor)`: the wheels turn `factor` times the motion over these frames ([`SimParams::slip`]).
    pub slip: Option<(usize, usize, f64)>,
    /// `(first, last)`: the objects detectable from the route over these frames are taken out of
    /// the world and the map (a stretch with no objects).
    pub clear_stretch: Option<(usize, usize)>,
    /// The run's noise from this seed, the world's from the scenario's (another run through the same world).
    pub run_seed: Option<u64>,
}

/// As [`simulated_with`], with `troubles`. A kidnapping and a cleared
/// stretch need the route first: the run is simulated once without them, then
/// again with the same seed (the kidnap pose from the pose the robot would
/// have had at the kidnapping frame; the map without the objects of the
/// stretch, which is the map returned).
pub fn simulated_with_troubles(
    name: &str,
    seed: u64,
    frames: Option<usize>,
    adjust: impl Fn(&mut Scenario),
    troubles: Troubles,
) -> Result<(Scenario, crate::model::SensorModel, super::SimRun), SimError> {
    let seeds = (seed, troubles.run_seed.unwrap_or(seed));
    if troubles.kidnap_frame.is_none() && troubles.clear_stretch.is_none() {
        return simulated_in_world(name, seeds, frames, |sc| {
            adjust(sc);
            sc.sim.slip = troubles.slip.or(sc.sim.slip);
        });
    }
    // The route as far as the troubles reach (a run's frames are a prefix of a longer run's).
    let reach = troubles.kidnap_frame.into_iter().chain(troubles.clear_stretch.map(|s| s.1)).max().unwrap_or(0);
    let length = frames.unwrap_or(scenario(name, seed)?.frames).max(reach);
    let (sc, model, first) = simulated_in_world(name, seeds, Some(length), &adjust)?;
    let truth = |k: usize| first.truth_at_frames.get(k.saturating_sub(1)).map(|t| t.1);
    let to = match troubles.kidnap_frame {
        Some(k) => Some((
            k,
            kidnap_pose(
                &sc.map,
                truth(k).ok_or_else(|| {
                    SimError::Trouble(format!(
                        "kidnapping at frame {k}: the run has {} frames",
                        first.truth_at_frames.len()
                    ))
                })?,
            ),
        )),
        None => None,
    };
    let map = match troubles.clear_stretch {
        Some((a, b)) => Some(edit_stretch(&sc.map, &model, &first.truth_at_frames, (a, b), |_| None)?),
        None => None,
    };
    simulated_in_world(name, seeds, frames, |sc| {
        adjust(sc);
        sc.sim.kidnap = to.or(sc.sim.kidnap);
        sc.sim.slip = troubles.slip.or(sc.sim.slip);
        if let Some(m) = &map {
            sc.map = m.clone();
        }
    })
}

/// `map` with each landmark detectable from the poses of frames `first..=last`
/// (1-based) of `truth_at_frames` replaced by `edit` (`None`: taken out).
pub fn edit_stretch(
    map: &SemanticMap,
    model: &crate::model::SensorModel,
    truth_at_frames: &[(i64, Pose2)],
    (first, last): (usize, usize),
    edit: impl Fn(&Landmark) -> Option<Landmark>,
) -> Result<SemanticMap, SimError> {
    let poses: Vec<Pose2> =
        truth_at_frames.iter().skip(first.saturating_sub(1)).take(last + 1 - first).map(|t| t.1).collect();
    let landmarks = map
        .landmarks()
        .iter()
        .filter_map(|l| {
            if poses.iter().any(|p| model.detection_probability(p, l) > 0.0) { edit(l) } else { Some(l.clone()) }
        })
        .collect();
    Ok(map.with_landmarks(landmarks)?)
}

/// Every scenario also exists with [`super::Realism::REALISTIC`] as
/// `NAME-realistic` (the same map, route and sensor; the recording departs
/// from the filter's models).
pub const REALISTIC_SUFFIX: &str = "-realistic";

/// The scenario `name` with map seed `seed` (a `-realistic` name: with the realistic preset).
pub fn scenario(name: &str, seed: u64) -> Result<Scenario, SimError> {
    if let Some(base) = name.strip_suffix(REALISTIC_SUFFIX) {
        let mut sc = scenario(base, seed)?;
        sc.name = REALISTIC_NAMES
            .iter()
            .find(|n| n.strip_suffix(REALISTIC_SUFFIX) == Some(sc.name))
            .expect("every scenario has a realistic name");
        sc.sim.realism = super::Realism::REALISTIC;
        return Ok(sc);
    }
    let sim = SimParams { ground_truth_hz: 10.0, ..SimParams::default() };
    let sensor = SensorModelParams::default();
    let err = SimError::Model;
    Ok(match name {
        "fig4" => Scenario {
            name: "fig4",
            map: random_map(&two_classes(), 45, 25.0, seed)
                .and_then(|m| m.with_bounds([0.0, 0.0], [25.0, 25.0]))
                .map_err(err)?,
            sensor,
            start: Pose2::new(3.0, 3.0, 0.0),
            waypoints: square_tour(25.0),
            laps: 3,
            frames: 462,
            sim,
        },
        "fig5" => {
            let classes: Vec<String> =
                ["door", "chair", "table", "window", "plant"].iter().map(|s| s.to_string()).collect();
            let mut sensor = SensorModelParams { classes: classes.clone(), ..sensor };
            sensor.clutter.rate = 4.0;
            sensor.observation.confusion =
                ConfusionMatrix(nalgebra::DMatrix::from_fn(5, 5, |i, j| if i == j { 0.88 } else { 0.03 }));
            Scenario {
                name: "fig5",
                map: random_map(&classes, 150, 25.0, seed)
                    .and_then(|m| m.with_bounds([0.0, 0.0], [25.0, 25.0]))
                    .map_err(err)?,
                sensor,
                start: Pose2::new(3.0, 3.0, 0.0),
                waypoints: square_tour(25.0),
                laps: 2,
                frames: 300,
                sim,
            }
        }
        "hallway" => {
            // A 3 m wide corridor (walls at y = 3.5 m and 6.5 m) in the 60 m x 10 m
            // frame of Fig. 1, doors every 5 m on both walls (staggered by 2.5 m),
            // chairs along the walls; the robot drives down the middle and back.
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut landmarks = Vec::new();
            for k in 0..12 {
                let x = 2.5 + 5.0 * k as f64;
                landmarks.push(Landmark {
                    id: landmarks.len() as u32,
                    class: ClassId(0),
                    position: [x, HALLWAY_WALLS_M[0]],
                    yaw_rad: std::f64::consts::FRAC_PI_2,
                    ..Default::default()
                });
                landmarks.push(Landmark {
                    id: landmarks.len() as u32,
                    class: ClassId(0),
                    position: [x + 2.5, HALLWAY_WALLS_M[1]],
                    yaw_rad: -std::f64::consts::FRAC_PI_2,
                    ..Default::default()
                });
            }
            for _ in 0..10 {
                let y = if rng.random::<bool>() { rng.random_range(3.8..4.3) } else { rng.random_range(5.7..6.2) };
                let p = [rng.random_range(1.0..59.0), y];
                landmarks.push(Landmark {
                    id: landmarks.len() as u32,
                    class: ClassId(1),
                    position: p,
                    yaw_rad: rng.random_range(-3.1..3.1),
                    ..Default::default()
                });
            }
            let mut sensor = sensor;
            sensor.clutter.rate = 1.0;
            Scenario {
                name: "hallway",
                map: SemanticMap::new(two_classes(), landmarks)
                    .and_then(|m| m.with_bounds([0.0, HALLWAY_WALLS_M[0]], [60.0, HALLWAY_WALLS_M[1]]))
                    .map_err(err)?,
                sensor,
                start: Pose2::new(2.0, 5.0, 0.0),
                waypoints: vec![[58.0, 5.0], [58.0, 5.3], [2.0, 5.3], [2.0, 5.0]],
                laps: 1,
                frames: 240,
                sim,
            }
        }
        "fig9" => {
            let tile = random_map(&two_classes(), 20, FIG9_TILE_M, seed).map_err(err)?;
            let mut landmarks = Vec::new();
            for (ox, oy) in [(0.0, 0.0), (FIG9_TILE_M, 0.0), (0.0, FIG9_TILE_M), (FIG9_TILE_M, FIG9_TILE_M)] {
                for l in tile.landmarks() {
                    landmarks.push(Landmark {
                        id: landmarks.len() as u32,
                        position: [l.position[0] + ox, l.position[1] + oy],
                        ..l.clone()
                    });
                }
            }
            for (k, p) in [[5.0, 35.0], [33.0, 8.0], [27.0, 27.0]].iter().enumerate() {
                landmarks.push(Landmark {
                    id: landmarks.len() as u32,
                    class: ClassId(k % 2),
                    position: *p,
                    yaw_rad: 0.0,
                    ..Default::default()
                });
            }
            Scenario {
                name: "fig9",
                map: SemanticMap::new(two_classes(), landmarks)
                    .and_then(|m| m.with_bounds([0.0, 0.0], [40.0, 40.0]))
                    .map_err(err)?,
                sensor,
                start: Pose2::new(3.0, 3.0, 0.0),
                waypoints: square_tour(40.0),
                laps: 2,
                frames: 400,
                sim,
            }
        }
        "office" => {
            let mut sensor = sensor;
            sensor.clutter.rate = 1.5;
            let h = 0.5 * OFFICE_CORRIDOR_WIDTH_M;
            let [w, t] = OFFICE_SIZE_M;
            Scenario {
                name: "office",
                map: office_map(seed).map_err(err)?,
                sensor,
                start: Pose2::new(2.5, h, 0.0),
                // East along the bottom, north, west along the top to the
                // cross corridor, down it, west, north up the left side and
                // east along the top again.
                waypoints: vec![
                    [w - h, h],
                    [w - h, t - h],
                    [OFFICE_CROSS_X_M, t - h],
                    [OFFICE_CROSS_X_M, h],
                    [h, h],
                    [h, t - h],
                    [w - h, t - h],
                ],
                laps: 1,
                frames: 300,
                sim,
            }
        }
        other => {
            return Err(SimError::UnknownScenario {
                name: other.into(),
                expected: format!("{}, each also as NAME{REALISTIC_SUFFIX}", NAMES.join(", ")),
            });
        }
    })
}
