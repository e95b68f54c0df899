//! Reading a recording's detections at its ground-truth poses, for the
//! commands that learn from them (`semloc map`, `semloc calibrate`), the
//! way `semloc replay` reads a recording (whose settings share
//! [`TruthArgs`]): the same setup
//! (`io::setup::resolve`: the angle of view from `CameraInfo`, the camera
//! mount from `/tf_static`, the ground truth from a pose topic, an
//! `Odometry` named as one, or the transform tree's `map -> base`; the frame
//! clock: with the camera's, a camera stamp no detection message came for
//! is a frame that saw nothing) and the same fault policy (broken messages skipped and counted, `--strict`,
//! `--max-skipped-fraction`).

use std::path::Path;

use anyhow::bail;

use semloc::calibrate::{PairedFrames, TruthFrom, pair_with_ground_truth};
use semloc::io::config::Config;
use semloc::io::faults::{DetectionLimits, reason_summary};
use semloc::io::setup::{GroundTruthChoice, GroundTruthSource, Setup};
use semloc::replay::input::Role;
use semloc::report::TopicCounts;

/// How the ground truth is read, and the fault policy.
#[derive(Debug, Clone, clap::Args)]
pub struct TruthArgs {
    /// Largest time (s) between a frame and a ground-truth pose used for it.
    #[arg(long, default_value_t = 0.5)]
    pub ground_truth_tolerance_s: f64,
    /// Ground truth from a pose topic, from the transform tree (map -> base_link), or auto (the topic when there is one).
    #[arg(long, default_value_t = GroundTruthChoice::Auto, value_parser = super::choice::<GroundTruthChoice>())]
    pub ground_truth: GroundTruthChoice,
    /// Stop at the first message (or detection) that cannot be used, naming the file, topic, log time and field.
    #[arg(long)]
    pub strict: bool,
    /// Exit non-zero (after writing the outputs) when more than this fraction of a topic's messages (or of its detections) was skipped as broken.
    #[arg(long, default_value_t = 0.05)]
    pub max_skipped_fraction: f64,
    #[command(flatten)]
    pub topics: super::topics::TopicArgs,
}

impl TruthArgs {
    /// Rejects a negative or non-finite tolerance and a fraction outside [0, 1].
    pub fn check(&self) -> anyhow::Result<()> {
        if !(self.ground_truth_tolerance_s.is_finite() && self.ground_truth_tolerance_s >= 0.0) {
            bail!("--ground-truth-tolerance-s {}: expected seconds >= 0", self.ground_truth_tolerance_s);
        }
        if !(0.0..=1.0).contains(&self.max_skipped_fraction) {
            bail!("--max-skipped-fraction {}: expected a fraction in [0, 1]", self.max_skipped_fraction);
        }
        Ok(())
    }
}

/// What was read.
pub struct Read {
    pub paired: PairedFrames,
    /// The sensor with the recording's angle of view and camera mount, the
    /// ground-truth source, and the notes on where they came from.
    pub setup: Setup,
    /// One line on the sources used: the ground truth, then the setup's notes.
    pub sources: Vec<String>,
    /// Where the angle of view came from: `configuration`, `camera_info`, or
    /// `none` (neither: no detection was left out for its bearing).
    pub fov_from: &'static str,
    /// The topics that skipped more than `--max-skipped-fraction` (the command fails after its outputs).
    pub too_many_skipped: Vec<String>,
}

/// Reads `recording`'s detection frames (in stamp order) and pairs each
/// with the ground truth interpolated to its time within the tolerance
/// (`calibrate::pair_with_ground_truth`). Detections outside the image, of
/// unknown classes or with scores outside the range are skipped by the
/// reader and counted; unless the configuration gives the angle of view,
/// none is left out for its bearing (the caller applies the `CameraInfo`'s
/// or a default angle, or estimates it). The skips are reported on stderr by
/// `command`. No detection topic, no ground truth, a malformed setting, or
/// a recording whose every detection is of a class not in `classes` (what
/// has them, and their names) is an error naming it.
pub fn read_paired(
    recording: &Path,
    config: &Config,
    args: &TruthArgs,
    command: &str,
    classes: (&str, &[String]),
) -> anyhow::Result<Read> {
    args.check()?;
    let (mut file, setup, probe) = super::replay::open_recording(
        recording,
        config,
        &args.topics,
        (args.ground_truth, false),
        &[Role::Detections],
    )?;
    setup.require_ground_truth(&probe, config, recording)?;
    let fov_from = match (config.fov_given, probe.camera.is_some()) {
        (true, _) => "configuration",
        (false, true) => "camera_info",
        (false, false) => "none",
    };
    if fov_from != "configuration" {
        let mut limits = DetectionLimits::of(&setup.sensor);
        limits.half_fov_rad = std::f64::consts::PI;
        file.set_checks(Some(limits), probe.clock_offsets_ns.clone());
    }
    let truth = match &setup.ground_truth {
        GroundTruthSource::Tf { map, base } => TruthFrom::Tf { map, base, statics: &probe.static_transforms },
        _ => TruthFrom::Poses,
    };
    let tolerance_ns = (args.ground_truth_tolerance_s * 1e9).round() as i64;
    let skips = file.skips();
    let inputs = file.inputs_by_stamp(config.reorder_window_ns)?.map(|input| -> anyhow::Result<_> {
        let input = input?;
        strict_check(&skips, args.strict, recording)?;
        Ok(input)
    });
    let mut paired = pair_with_ground_truth(inputs, &setup.sensor, tolerance_ns, (truth, setup.clock))?;
    strict_check(&skips, args.strict, recording)?;
    for (class, n) in &skips.borrow().unknown_classes {
        *paired.unknown_class_detections.entry(class.clone()).or_default() += n;
    }
    for (what, benign) in [("skipped (broken)", false), ("not used", true)] {
        let lines: Vec<String> = skips
            .borrow()
            .topics
            .iter()
            .map(|(topic, t)| (topic, if benign { &t.benign_reasons } else { &t.reasons }))
            .filter(|(_, r)| !r.is_empty())
            .map(|(topic, r)| format!("{topic}: {}", reason_summary(r)))
            .collect();
        if !lines.is_empty() {
            eprintln!("semloc {command}: {what} {}", lines.join("; "));
        }
    }
    if paired.frames.iter().all(|f| f.detections.is_empty()) && !paired.unknown_class_detections.is_empty() {
        bail!(
            "{}: every detection is of a class not in {} ({:?}; it has {:?}): use a map and a configuration of the place and detector recorded",
            recording.display(),
            classes.0,
            paired.unknown_class_detections.keys().collect::<Vec<_>>(),
            classes.1
        );
    }
    let counts = TopicCounts::per_topic(&file.roles(), &Default::default(), &skips.borrow());
    let too_many_skipped = super::replay::skipped_too_much(&counts, args.max_skipped_fraction);
    let gt = super::replay::ground_truth_line(&setup.ground_truth);
    let clock = match setup.clock {
        semloc::replay::FrameClock::Detections => "frames from detection messages".to_string(),
        semloc::replay::FrameClock::Camera(_) => format!(
            "frames from {} ({} with no detection message: frames that saw nothing)",
            setup.clock.describe(),
            paired.empty_camera_frames
        ),
    };
    let sources: Vec<String> = [gt, clock].into_iter().chain(setup.notes.iter().cloned()).collect();
    eprintln!("semloc {command}: {}", sources.join("; "));
    for w in &setup.warnings {
        eprintln!("semloc {command}: warning: {w}");
    }
    Ok(Read { paired, setup, sources, fov_from, too_many_skipped })
}

/// `--strict`: the first fresh skip is an error; otherwise the fresh skips
/// are dropped (the counts keep them).
fn strict_check(
    skips: &std::cell::RefCell<semloc::io::faults::SkipLog>,
    strict: bool,
    recording: &Path,
) -> anyhow::Result<()> {
    let fresh = skips.borrow_mut().take_fresh();
    match fresh.first() {
        Some(skip) if strict => bail!("{}: {skip} (--strict)", recording.display()),
        _ => Ok(()),
    }
}

/// The error of a command whose outputs are written but whose recording skipped too much.
pub fn fail_if_skipped_too_much(read: &Read) -> anyhow::Result<()> {
    if read.too_many_skipped.is_empty() { Ok(()) } else { bail!("{}", read.too_many_skipped.join("; ")) }
}
