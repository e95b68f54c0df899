//! End-to-end: the filter on in-memory simulations of the paper's Fig. 4 world.
//! World parameters fixed before looking at results: 25 m x 25 m, 45 objects,
//! 2 classes, clutter 2, paper sensor constants, 300 camera frames, 5000 particles.

use super::common::{errors, fig4_run, last_half_errors, run_filter, run_filter_to_end};
use semloc::eval::{Cell, Column, Filter, KIDNAP, run_cell};
use semloc::filter::DEFAULT_PARTICLES;
use semloc::filter::{Association, FilterParams, Initialisation, StepReport};
use semloc::filter::{Association as Assoc, Init};
use semloc::geometry::Pose2;
use semloc::likelihood::LikelihoodMethod;
use semloc::model::{SensorModel, SensorModelParams};
use semloc::sim::{SimParams, random_map, simulate, square_tour};

const KIDNAP_SCENARIO: &str = KIDNAP.0;
const KIDNAP_FRAME: usize = KIDNAP.1;
const KIDNAP_FRAMES: usize = KIDNAP.2;

const FRAMES: usize = 300;
const PARTICLES: usize = 5000;

#[test]
fn rfs_global_converges_and_mld_global_does_worse() {
    // Seeds 1-6 were looked at while choosing the motion-noise defaults; 7 and 8 were not.
    for seed in [1u64, 2, 3, 7, 8] {
        let (model, run) = fig4_run(seed, FRAMES);
        let rfs =
            run_filter(&model, &run, FilterParams { seed, ..FilterParams::plain(PARTICLES) }, Initialisation::Global);
        let (pe, oe, _, _) = last_half_errors(&rfs);
        eprintln!("seed {seed}: RFS(G) last-half mean errors {pe:.3} m, {oe:.2} deg");
        // Acceptance: position under 1 m and heading under 10 deg over the last half.
        assert!(pe < 1.0 && oe < 10.0, "seed {seed}: RFS(G) did not converge: {pe} m, {oe} deg");
        let mld_params = FilterParams { seed, association: Association::Mld, ..FilterParams::plain(PARTICLES) };
        let mld = run_filter(&model, &run, mld_params, Initialisation::Global);
        let (mpe, moe, _, _) = last_half_errors(&mld);
        eprintln!("seed {seed}: MLD(G) last-half mean errors {mpe:.3} m, {moe:.2} deg");
        // "Measurably worse": at least twice the RFS position error and 0.5 m more.
        assert!(mpe > 2.0 * pe && mpe > pe + 0.5, "seed {seed}: MLD(G) {mpe} m not worse than RFS(G) {pe} m");
    }
}

#[test]
fn same_seed_is_bit_identical_with_one_and_two_threads() {
    let (model, run) = fig4_run(7, 40);
    let presets = [
        FilterParams { seed: 11, ..FilterParams::plain(2000) },
        FilterParams { seed: 11, association: Association::Mld, ..FilterParams::plain(2000) },
        FilterParams { seed: 11, ..FilterParams::with_recovery(2000) },
        FilterParams { seed: 11, ..FilterParams::adaptive(2000) },
    ];
    for params in presets {
        let with = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| run_filter_to_end(&model, &run, params, Initialisation::Global))
        };
        let ((a, fa), (b, fb)) = (with(1), with(2));
        assert_eq!(a.len(), b.len());
        // StepReport equality compares every estimate, covariance and count bit for bit
        // (timings aside); the final clouds must match particle by particle.
        for ((ra, _), (rb, _)) in a.iter().zip(&b) {
            assert_eq!(ra.estimate, rb.estimate, "{:?}", params.association);
            assert_eq!(ra.log_mean_likelihood.to_bits(), rb.log_mean_likelihood.to_bits());
            assert_eq!((ra.resampled, ra.injected, ra.degenerate), (rb.resampled, rb.injected, rb.degenerate));
        }
        assert_eq!(fa.poses(), fb.poses());
        let bits = |f: &semloc::filter::ParticleFilter| f.log_weights().iter().map(|w| w.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fa), bits(&fb));
    }
}

#[test]
fn augmented_mcl_recovers_from_a_kidnapped_robot() {
    // Converged from a local start at the truth, then at frame 60 the robot is
    // carried to the far corner and turned around without its odometry
    // noticing. Uniform resets find the new pose by chance (2% of 5K
    // particles a frame over 625 m^2), so over seeds 2-7: measured, augmented
    // MCL recovers in 4 of them (in 8 of seeds 1-12), the plain filter in
    // none. Seed 1 is left out: there neither filter tracks before the
    // kidnapping (1.3 m: the tour's second corner sees little).
    let mut recovered = 0;
    for seed in 2..=7u64 {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let map = random_map(model.classes(), 45, 25.0, seed).unwrap();
        let start = Pose2::new(3.0, 3.0, 0.0);
        let sim = SimParams { kidnap: Some((60, Pose2::new(5.0, 20.0, -1.0))), ..SimParams::default() };
        let run = simulate(&model, &map, start, &square_tour(25.0), 3, 240, &sim, seed).unwrap();
        let plain = run_filter(
            &model,
            &run,
            FilterParams { seed, ..FilterParams::plain(PARTICLES) },
            Initialisation::local(start),
        );
        let recovering = run_filter(
            &model,
            &run,
            FilterParams { seed, ..FilterParams::with_recovery(PARTICLES) },
            Initialisation::local(start),
        );
        // Frame 60 is index 59: compare the mean error over frames 11..=58.
        let before = |s: &[(StepReport, Pose2)]| s[10..58].iter().map(|(r, t)| errors(r, t).0).sum::<f64>() / 48.0;
        let (bp, br) = (before(&plain), before(&recovering));
        assert!(bp < 0.5 && br < 0.5, "seed {seed}: both track before the kidnapping: {bp} m, {br} m");
        let (pp, _, _, _) = last_half_errors(&plain);
        let (rp, ro, _, _) = last_half_errors(&recovering);
        let injected: usize = recovering.iter().map(|(r, _)| r.injected).sum();
        eprintln!(
            "seed {seed}: before {bp:.2} / {br:.2} m; kidnapped: plain {pp:.2} m; augmented {rp:.2} m {ro:.2} deg, {injected} particles injected"
        );
        assert!(injected > 0, "seed {seed}: augmented MCL injected nothing");
        assert!(pp > 2.0, "seed {seed}: the plain filter should stay lost after the kidnapping ({pp} m)");
        recovered += usize::from(rp < 1.0 && ro < 10.0);
    }
    assert!(recovered >= 3, "augmented MCL recovered in {recovered} of 6 seeds");
}

#[test]
fn the_default_filter_notices_a_kidnapping_and_relocalizes() {
    // The evaluation's kidnapping study (fig4, local start, carried to the
    // mirror pose at frame 150), seeds 1-4, default filter and plain filter.
    let cell = |seed, filter| Cell {
        scenario: KIDNAP_SCENARIO.into(),
        column: Column { filter, ..Column::plain(Assoc::Rfs, Init::Local, DEFAULT_PARTICLES) },
        seed,
        kidnap_frame: Some(KIDNAP_FRAME),
    };
    let (mut plain_reconverged, mut reconverged_within_60_s, mut false_lost) = (0, 0, 0);
    for seed in 1..=4 {
        let r = run_cell(&cell(seed, Filter::Adaptive), Some(KIDNAP_FRAMES), LikelihoodMethod::Auto).unwrap();
        let left = r.unconverged_frames.iter().find(|f| **f >= KIDNAP_FRAME as u64).copied();
        eprintln!(
            "seed {seed}: self-converged at {:?}, no longer converged at {:?}, lost at {:?}, re-converged {:?} s after the kidnapping, mean particles {:.0}",
            r.self_converged_frame, r.unconverged_frames, r.lost_frames, r.reconverged_after_s, r.mean_particles
        );
        assert!(
            r.self_converged_frame.is_some_and(|f| f < KIDNAP_FRAME as u64),
            "seed {seed}: never reported converged before the kidnapping"
        );
        let left = left.unwrap_or_else(|| panic!("seed {seed}: still reported itself converged after the kidnapping"));
        assert!(left <= KIDNAP_FRAME as u64 + 60, "seed {seed}: stopped reporting converged only at frame {left}");
        let back =
            r.reconverged_after_s.unwrap_or_else(|| panic!("seed {seed}: did not re-localize after the kidnapping"));
        reconverged_within_60_s += usize::from(back <= 60.0);
        // Before the kidnapping (tracking), the check's false alarms are
        // rare (the sim-to-real study: under 1 per 1,000 frames); the
        // explorers re-localise, often before the report.
        false_lost += r.lost_frames.iter().filter(|f| **f < KIDNAP_FRAME as u64).count();
        // KLD sampling: fewer particles than the budget on average (tracking most of the run).
        assert!(
            r.mean_particles < 0.8 * DEFAULT_PARTICLES as f64,
            "seed {seed}: {} particles on average",
            r.mean_particles
        );
        let p = run_cell(&cell(seed, Filter::Plain), Some(KIDNAP_FRAMES), LikelihoodMethod::Auto).unwrap();
        eprintln!("seed {seed}: plain re-converged {:?} s after the kidnapping", p.reconverged_after_s);
        plain_reconverged += usize::from(p.reconverged_after_s.is_some_and(|t| t <= r.reconverged_after_s.unwrap()));
    }
    assert!(plain_reconverged <= 1, "the plain filter re-localized as fast in {plain_reconverged} of 4 seeds");
    assert_eq!(
        false_lost,
        0,
        "{false_lost} lost reports in 4 x {} frames of tracking before the kidnapping",
        KIDNAP_FRAME - 1
    );
    assert!(
        reconverged_within_60_s >= 3,
        "re-converged within 60 s of the kidnapping in {reconverged_within_60_s} of 4 seeds"
    );
}
