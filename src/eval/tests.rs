//! Unit tests of the evaluation: the grid's order and its shards, a
//! deterministic cell, the alias and kidnapping oracles, the results CSV
//! and the kidnapping table, and the RMSE per iteration of Fig. 6.

use super::*;
use crate::likelihood::LikelihoodMethod;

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
