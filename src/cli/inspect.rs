//! `semloc inspect FILE`: what an MCAP file holds and what semloc would do
//! with each channel: topic, schema, encodings, message count and rate, the
//! time range, and the role semloc assigns (or why it assigns none); then
//! the setup a replay would use (`io::setup`): the ground-truth and motion
//! sources, the frame clock it found, the camera's angle of view and mount.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use semloc::io::mcap_file::McapFile;
use semloc::io::recording::{ReadOptions, Recording, role_of};
use semloc::io::setup::{GroundTruthChoice, GroundTruthSource, MotionSource};
use semloc::replay::input::Role;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The MCAP file.
    pub file: PathBuf,
    #[command(flatten)]
    pub topics: super::topics::TopicArgs,
    /// Fail (exit 1) unless these roles have a topic, e.g. `--require imu,encoders,detections`.
    #[arg(long, value_delimiter = ',', value_parser = parse_role)]
    pub require: Vec<Role>,
    /// Configuration JSON for the setup lines (default: the recording's `semloc` metadata, else the defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

fn parse_role(s: &str) -> Result<Role, String> {
    Role::ALL
        .into_iter()
        .find(|r| r.name() == s)
        .ok_or_else(|| format!("unknown role {s:?} (expected one of {})", Role::ALL.map(|r| r.name()).join(", ")))
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    // The roles replay would use. With overrides, exactly what the reader
    // assigns (a topic that does not fit is an error); without, a role with
    // two candidate topics is shown as ambiguous rather than failing.
    let overrides = args.topics.overrides();
    let mut file = McapFile::open(&args.file)?;
    let mut candidates: BTreeMap<Role, Vec<String>> = BTreeMap::new();
    for c in file.channels() {
        if let Ok(r) = role_of(&c) {
            candidates.entry(r).or_default().push(c.topic.clone());
        }
    }
    let assigned: Vec<(Role, String)> = if overrides.is_empty() {
        candidates.iter().filter(|(_, t)| t.len() == 1).map(|(r, t)| (*r, t[0].clone())).collect()
    } else {
        Recording::open(&args.file, &ReadOptions { topics: overrides.clone(), ..Default::default() })?.roles()
    };
    let ambiguous: Vec<Role> =
        candidates.iter().filter(|(r, t)| t.len() > 1 && !overrides.contains_key(r)).map(|(r, _)| *r).collect();
    for role in &args.require {
        if ambiguous.contains(role) {
            anyhow::bail!(
                "{}: several topics could be the {} role ({}): choose one with --{}-topic",
                args.file.display(),
                role.name(),
                candidates[role].join(", "),
                role.name()
            );
        }
        if !assigned.iter().any(|(r, _)| r == role) {
            anyhow::bail!(
                "{}: no topic for the {} role (type {}); name one with --{}-topic",
                args.file.display(),
                role.name(),
                role.ros2_type(),
                role.name()
            );
        }
    }
    let channels = file.channels();
    // One pass over the messages for per-channel counts and rates.
    let mut seen: BTreeMap<u16, (u64, u64, u64)> = BTreeMap::new();
    for msg in file.messages()? {
        let msg = msg?;
        let e = seen.entry(msg.channel_id).or_insert((0, msg.log_time_ns, msg.log_time_ns));
        e.0 += 1;
        e.1 = e.1.min(msg.log_time_ns);
        e.2 = e.2.max(msg.log_time_ns);
    }
    writeln!(out, "file: {}", args.file.display())?;
    let first = seen.values().map(|s| s.1).min();
    let last = seen.values().map(|s| s.2).max();
    match (first, last) {
        (Some(a), Some(b)) => writeln!(out, "time range: {a} .. {b} ns ({:.3} s)", (b - a) as f64 * 1e-9)?,
        _ => writeln!(out, "time range: no messages")?,
    }
    writeln!(out, "channels: {}", channels.len())?;
    let tw = channels.iter().map(|c| c.topic.len()).max().unwrap_or(5).max(5);
    let sw = channels.iter().map(|c| c.schema_name.len()).max().unwrap_or(6).max(6);
    writeln!(
        out,
        "{:>4}  {:<tw$}  {:<sw$}  {:<8} {:<10} {:>8} {:>9}  role",
        "id", "topic", "schema", "encoding", "schema-enc", "messages", "rate Hz"
    )?;
    for c in &channels {
        let (count, first, last) = seen.get(&c.id).copied().unwrap_or((0, 0, 0));
        let rate = if count > 1 && last > first {
            format!("{:.2}", (count - 1) as f64 / ((last - first) as f64 * 1e-9))
        } else {
            "-".into()
        };
        let role = match (assigned.iter().find(|(_, t)| *t == c.topic), role_of(c)) {
            (Some((r, _)), _) => r.name().to_string(),
            (None, Ok(r)) if ambiguous.contains(&r) => {
                format!("{}? (ambiguous: choose with --{}-topic)", r.name(), r.name())
            }
            (None, Ok(r)) => format!("none (another topic is the {} role)", r.name()),
            (None, Err(why)) => format!("none ({why})"),
        };
        writeln!(
            out,
            "{:>4}  {:<tw$}  {:<sw$}  {:<8} {:<10} {:>8} {:>9}  {role}",
            c.id, c.topic, c.schema_name, c.message_encoding, c.schema_encoding, count, rate
        )?;
    }
    for role in &ambiguous {
        writeln!(
            out,
            "warning: several topics could be the {} role ({}): choose one with --{}-topic",
            role.name(),
            candidates[role].join(", "),
            role.name()
        )?;
    }
    match setup(args, &mut file) {
        Ok(lines) => {
            for l in lines {
                writeln!(out, "{l}")?;
            }
        }
        Err(e) => writeln!(out, "setup: a replay could not start: {}", super::error_text(&e))?,
    }
    Ok(())
}

/// The setup lines: what a replay of the file would use.
fn setup(args: &Args, file: &mut McapFile) -> anyhow::Result<Vec<String>> {
    let classes = semloc::model::SensorModelParams::default().classes;
    let (config, _) = super::replay::load_config(args.config.as_deref(), file, &classes)?;
    let (_, s, probe) =
        super::replay::open_recording(&args.file, &config, &args.topics, (GroundTruthChoice::Auto, false), &[])?;
    let mut lines = vec![match &s.ground_truth {
        GroundTruthSource::Topic(t) => format!("ground truth: topic {t}"),
        GroundTruthSource::Tf { map, base } => format!("ground truth: tf ({map} -> {base})"),
        GroundTruthSource::None => "ground truth: none (no pose topic, and no transforms link map to base)".into(),
    }];
    lines.push(match &s.motion {
        MotionSource::Encoders => "motion: wheel encoders".into(),
        MotionSource::Odometry => "motion: odometry messages".into(),
        MotionSource::Tf { odom, base } => format!("motion: tf ({odom} -> {base})"),
        MotionSource::None => "motion: none (no encoders, no odometry topic, no odom -> base transforms: a replay needs one; semloc map and calibrate do not)".into(),
    });
    lines.push(format!(
        "frame clock: {} (at the start: {} detection messages, {} camera stamps, {} detection messages on a camera stamp)",
        s.clock.describe(),
        probe.detection_messages,
        probe.camera_stamps,
        probe.detections_on_camera_stamps
    ));
    if !probe.tf_edges.is_empty() {
        lines.push(format!(
            "transforms: {}",
            probe.tf_edges.iter().map(|(p, c)| format!("{p} -> {c}")).collect::<Vec<_>>().join(", ")
        ));
    }
    lines.extend(s.notes.iter().map(|n| format!("camera: {n}")));
    lines.extend(s.warnings.iter().map(|w| format!("warning: {w}")));
    Ok(lines)
}
