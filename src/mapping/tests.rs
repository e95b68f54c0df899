use super::*;
use crate::geometry::{Pose2, wrap_angle};
use crate::likelihood::set_log_likelihood;
use crate::model::{Detection, SensorModelParams};
use crate::sim::scenarios::simulated;

#[test]
fn the_birth_score_is_the_single_object_likelihood_ratio_of_eq_8() {
    // Against an empty map every detection is clutter, and a landmark alone
    // changes each frame's eq. (8) by exactly the closed form's ratio.
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let d = |class: usize, score: f64, b: f64| Detection { class: ClassId(class), score, bearing_rad: b };
    let frames = vec![
        CalibrationFrame {
            t_ns: 0,
            pose: Pose2::new(0.0, 0.0, 0.0),
            detections: vec![d(0, 0.8, 0.3), d(1, 0.2, -0.4), d(0, 0.5, 0.1)],
        },
        CalibrationFrame { t_ns: 1, pose: Pose2::new(1.0, 0.5, 0.4), detections: vec![] },
        CalibrationFrame { t_ns: 2, pose: Pose2::new(2.0, -1.0, 1.2), detections: vec![d(1, 0.9, 0.05)] },
    ];
    let problem = Problem::new(&model, &frames).unwrap();
    let e = problem.e_step(&[]).unwrap();
    let grid = Grid { origin: [1.0, 0.0], cell: 0.7, cols: 6, rows: 5 };
    let scores = problem.birth_scores(&e, &grid);
    let mut scratch = Scratch::default();
    let config = LikelihoodConfig::with_method(crate::likelihood::LikelihoodMethod::Exact);
    let mut checked = 0;
    for t in 0..2 {
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let y = [Landmark {
                    id: 0,
                    class: ClassId(t),
                    position: grid.centre(r, c),
                    yaw_rad: 0.0,
                    ..Default::default()
                }];
                let mut ratio = 0.0;
                for (f, p) in frames.iter().zip(&problem.prepared) {
                    let with =
                        set_log_likelihood(&model, &f.pose, &y, p, &config, &mut scratch).unwrap().log_likelihood;
                    let without =
                        set_log_likelihood(&model, &f.pose, &[], p, &config, &mut scratch).unwrap().log_likelihood;
                    ratio += with - without;
                }
                let got = scores[(t * grid.rows + r) * grid.cols + c];
                assert!(
                    (got - ratio).abs() < 1e-9 * (1.0 + ratio.abs()),
                    "class {t} cell ({r}, {c}): {got} vs {ratio}"
                );
                checked += usize::from(ratio != 0.0);
            }
        }
    }
    assert!(checked > 20, "most cells are in view of some frame: {checked}");
}

/// The birth grid one cell at a time, as `Problem::birth_scores` was
/// written before its blocks of eight.
fn birth_scores_one_cell_at_a_time(problem: &Problem, e: &[Option<em::FrameE>], grid: &Grid) -> Vec<f64> {
    let model = problem.model;
    let (k, range, alpha) = (model.classes().len(), model.params().detection.max_range_m, model.half_fov_rad());
    let mut out = vec![0.0; k * grid.rows * grid.cols];
    for (f, fe) in e.iter().enumerate() {
        let Some(fe) = fe else { continue };
        let p = &problem.prepared[f];
        let scale = 1.0 / p.clutter_intensity().max(1e-300);
        let weighted: Vec<(f64, Vec<f64>)> = (0..p.len())
            .filter(|&j| fe.clutter[j] > 1e-4)
            .map(|j| {
                let w = (0..k).map(|t| fe.clutter[j] * p.class_score(j, ClassId(t)) * scale).collect();
                (p.detections()[j].bearing_rad, w)
            })
            .collect();
        for r in 0..grid.rows {
            for col in 0..grid.cols {
                let [x, y] = grid.centre(r, col);
                let c = problem.cameras[f];
                let (dx, dy) = (x - c[0], y - c[1]);
                let r2 = dx * dx + dy * dy;
                if dy.abs() > range || r2 > range * range {
                    continue;
                }
                let beta = wrap_angle(crate::math::atan2(dy, dx) - problem.headings[f]);
                if beta.abs() > alpha {
                    continue;
                }
                let pd = model.detection_probability_at(r2.sqrt());
                let mut sums = vec![0.0; k];
                for (b, w) in &weighted {
                    let g = model.bearing_factor(wrap_angle(b - beta));
                    if g > births::BEARING_FACTOR_CUT {
                        sums.iter_mut().zip(w).for_each(|(s, w)| *s += w * g);
                    }
                }
                for (t, s) in sums.iter().enumerate() {
                    out[(t * grid.rows + r) * grid.cols + col] += (pd * (s - 1.0)).ln_1p();
                }
            }
        }
    }
    out
}

/// The blocks of eight, and the rows clipped to the field of view, give
/// each cell the bits of one at a time, also for headings several turns
/// out (the bearing's wrap past a turn), for the paper's 94 degrees, a view
/// nearly as wide as a half plane (clipped) and one just wider than the
/// clipping takes (not clipped).
#[test]
fn the_birth_grid_in_blocks_is_the_one_at_a_time_bits() {
    let (_, model, run) = simulated("hallway", 3, Some(120)).unwrap();
    let mut frames = crate::eval::mapping::recorded_frames(&run);
    for (f, frame) in frames.iter_mut().enumerate() {
        frame.pose.theta += [0.0, 4.0, -6.0][f % 3] * std::f64::consts::PI;
    }
    for fov_deg in [94.0, 176.0, 179.95] {
        let mut params = model.params().clone();
        params.detection.fov_rad = f64::to_radians(fov_deg);
        let model = SensorModel::new(params).unwrap();
        let problem = Problem::new(&model, &frames).unwrap();
        let e = problem.e_step(&[]).unwrap();
        let grid = births::birth_grid(&problem, 0.3);
        assert!(grid.cols >= 40 && grid.rows >= 10, "{grid:?}");
        let (blocks, one) = (problem.birth_scores(&e, &grid), birth_scores_one_cell_at_a_time(&problem, &e, &grid));
        let differ = blocks.iter().zip(&one).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
        assert_eq!(differ, 0, "{fov_deg} deg: {differ} of {} scores differ", one.len());
        assert!(one.iter().filter(|s| **s != 0.0).count() > one.len() / 4, "most cells are seen");
    }
}

/// The field-of-view clipping keeps every cell the view test can pass:
/// every point the exact test keeps (`wrap_angle(atan2 - heading) <= alpha`,
/// as `add_frame_to_cells` has it) lies in the clipped row without its
/// padding. Points anywhere round the camera, and on the view's edges to
/// within a few ulp (where the margin is all that keeps them: with none,
/// this fails); views up to and past the widest the clip takes (where it
/// declines); and the headings that put a boundary normal's x at 0.
#[test]
fn the_clipped_row_keeps_every_cell_in_view() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let (mut kept, mut on_edge, mut declined) = (0, 0, 0);
    for k in 0..200_000 {
        let alpha = rng.random_range(0.05..std::f64::consts::FRAC_PI_2 - 1e-4);
        let heading = match k % 8 {
            0 => -(alpha + births::Wedge::MARGIN_RAD),
            1 => alpha + births::Wedge::MARGIN_RAD,
            _ => rng.random_range(-10.0..10.0),
        };
        let Some(w) = births::Wedge::of(heading, alpha) else {
            declined += 1;
            continue;
        };
        let camera = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
        let edge = k % 2 == 0;
        let b = if edge {
            let side = if rng.random::<bool>() { alpha } else { -alpha };
            side + rng.random_range(-8i32..=8) as f64 * f64::EPSILON * side.abs()
        } else {
            rng.random_range(-3.2..3.2)
        };
        let r = rng.random_range(0.0..10.0);
        let q = [camera[0] + r * (heading + b).cos(), camera[1] + r * (heading + b).sin()];
        let (dx, dy) = (q[0] - camera[0], q[1] - camera[1]);
        if wrap_angle(crate::math::atan2(dy, dx) - heading).abs() > alpha {
            continue;
        }
        let (x0, x1) = w.clip(camera, dy, q[0] - 20.0, q[0] + 20.0);
        assert!(x0 <= q[0] && q[0] <= x1, "heading {heading}, alpha {alpha}, camera {camera:?}, q {q:?}: [{x0}, {x1}]");
        kept += 1;
        on_edge += usize::from(edge);
    }
    assert!(
        kept > 50_000 && on_edge > 20_000 && declined > 50,
        "{kept} kept, {on_edge} on an edge, {declined} declined"
    );
}

#[test]
fn gauss_newton_triangulates_noiseless_bearings() {
    // A detection probability flat in range: the bearings alone place the object.
    let mut params = SensorModelParams::default();
    params.detection.sigma_d_m = 1e5;
    let model = SensorModel::new(params).unwrap();
    let object = [4.0, 2.0];
    let poses =
        [Pose2::new(0.0, 0.0, 0.3), Pose2::new(1.0, 0.0, 0.4), Pose2::new(2.0, -0.5, 0.6), Pose2::new(3.0, -1.0, 1.0)];
    let frames: Vec<CalibrationFrame> = poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let (_, b) = model.observe(p, object).unwrap();
            CalibrationFrame {
                t_ns: k as i64,
                pose: *p,
                detections: vec![Detection { class: ClassId(0), score: 0.8, bearing_rad: b }],
            }
        })
        .collect();
    let problem = Problem::new(&model, &frames).unwrap();
    let obs: Vec<Obs> = (0..frames.len()).map(|frame| Obs { frame, detection: 0, weight: 1.0 }).collect();
    let (p, cov) = problem.refine([4.6, 1.5], &obs, &[], 0.5);
    assert!(distance(p, object) < 1e-6, "{p:?}");
    assert!(cov[0][0] > 0.0 && cov[1][1] > 0.0 && cov[0][0] * cov[1][1] > cov[0][1] * cov[1][0]);
}

/// A map built from the hallway finds the objects seen often, where they are.
#[test]
fn builds_the_map_of_a_simulation() {
    let (_, model, run) = simulated("hallway", 3, None).unwrap();
    let frames = crate::eval::mapping::recorded_frames(&run);
    let built = build_map(&model, &frames, None, &MappingParams::default(), &mut |_| {}).unwrap();
    let counts = score::detection_counts(&run.sources_at_frames);
    let landmarks: Vec<Landmark> = built.landmarks.iter().map(|l| l.landmark.clone()).collect();
    let s = score::score_map(
        &landmarks,
        run.map.landmarks(),
        |l| counts.get(&l.id).copied().unwrap_or(0) >= 5,
        score::MATCH_RADIUS_M,
    );
    assert!(s.eligible >= 25, "{s:?}");
    assert!(s.recalled as f64 >= 0.9 * s.eligible as f64, "{s:?}");
    assert!(s.spurious as f64 <= 0.1 * s.built as f64, "{s:?}");
    assert!(s.class_correct == s.recalled, "{s:?}");
    assert!(crate::stats::quantile(&s.position_errors_m, 0.5) < 0.2, "{s:?}");
    assert!(built.converged && built.rounds.len() >= 2, "{} rounds", built.rounds.len());
    assert_eq!(built.associations.len(), frames.len());
}

/// With the true map as the prior of a changed world, the changes and only they are reported.
#[test]
fn reports_the_changes_against_a_prior_map() {
    let (sc, model, run) = simulated("hallway", 5, None).unwrap();
    let counts = score::detection_counts(&run.sources_at_frames);
    // The two objects seen most: one moved by 1.5 m, one removed.
    let mut seen: Vec<(usize, u32)> = counts.iter().map(|(id, n)| (*n, *id)).collect();
    seen.sort_unstable_by(|a, b| b.cmp(a));
    let (moved, removed) = (seen[0].1, seen[1].1);
    let world: Vec<Landmark> = sc
        .map
        .landmarks()
        .iter()
        .filter(|l| l.id != removed)
        .map(|l| {
            if l.id == moved {
                Landmark { position: [l.position[0] + 1.5, l.position[1]], ..l.clone() }
            } else {
                l.clone()
            }
        })
        .collect();
    let world = SemanticMap::new(sc.map.classes().to_vec(), world).unwrap();
    let changed =
        crate::sim::simulate(&model, &world, sc.start, &sc.waypoints, sc.laps, sc.frames, &sc.sim, 5).unwrap();
    let built = build_map(
        &model,
        &crate::eval::mapping::recorded_frames(&changed),
        Some(&sc.map),
        &MappingParams::default(),
        &mut |_| {},
    )
    .unwrap();
    let mut got: Vec<(String, u32)> = built
        .changes
        .iter()
        .map(|c| match c {
            Change::Added { id, .. } => ("added".to_string(), *id),
            Change::Moved { id, .. } => ("moved".to_string(), *id),
            Change::Missing { id, .. } => ("missing".to_string(), *id),
        })
        .collect();
    got.sort();
    assert_eq!(got, vec![("missing".to_string(), removed), ("moved".to_string(), moved)], "{:?}", built.changes);
    assert!(built.landmarks.iter().all(|l| l.landmark.id != removed));
    // A move longer than `moved_max_m` is no move: the old place is missing
    // and the new one added (a landmark EM carried there pays for itself as
    // a birth would), with an id after the prior's.
    let params = MappingParams { moved_max_m: 0.7, ..MappingParams::default() };
    let built =
        build_map(&model, &crate::eval::mapping::recorded_frames(&changed), Some(&sc.map), &params, &mut |_| {})
            .unwrap();
    let next = sc.map.landmarks().iter().map(|l| l.id).max().unwrap() + 1;
    let mut got: Vec<(&str, u32)> = built
        .changes
        .iter()
        .map(|c| match c {
            Change::Added { id, .. } => ("added", *id),
            Change::Moved { id, .. } => ("moved", *id),
            Change::Missing { id, .. } => ("missing", *id),
        })
        .collect();
    got.sort();
    let mut want = vec![("added", next), ("missing", moved), ("missing", removed)];
    want.sort();
    assert_eq!(got, want, "{:?}", built.changes);
    let added = built.landmarks.iter().find(|l| l.landmark.id == next).unwrap();
    let truth = world.landmarks().iter().find(|l| l.id == moved).unwrap().position;
    assert!(distance(added.landmark.position, truth) < 0.8, "{added:?}");
}

#[test]
fn refuses_what_it_cannot_map() {
    let model = SensorModel::new(SensorModelParams::default()).unwrap();
    let nothing = |frames: &[CalibrationFrame]| {
        build_map(&model, frames, None, &MappingParams::default(), &mut |_| {}).unwrap_err().to_string()
    };
    assert!(nothing(&[]).contains("no frames"));
    let empty = [CalibrationFrame { t_ns: 0, pose: Pose2::new(0.0, 0.0, 0.0), detections: vec![] }];
    assert!(nothing(&empty).contains("not one detection"));
    // Clutter only, at the configured rate, along fig4's route: no landmark, and an error rather than an empty map.
    let sc = crate::sim::scenarios::scenario("fig4", 1).unwrap();
    let fig4 = SensorModel::new(sc.sensor.clone()).unwrap();
    let empty_world = SemanticMap::new(sc.map.classes().to_vec(), Vec::new()).unwrap();
    let run =
        crate::sim::simulate(&fig4, &empty_world, sc.start, &sc.waypoints, sc.laps, sc.frames, &sc.sim, 1).unwrap();
    let clutter = crate::eval::mapping::recorded_frames(&run);
    let e = build_map(&fig4, &clutter, None, &MappingParams::default(), &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("no landmark explains"), "{e}");
    let bad = MappingParams { cell_m: 0.0, ..MappingParams::default() };
    assert!(build_map(&model, &empty, None, &bad, &mut |_| {}).unwrap_err().to_string().contains("cell_m"));
}
