//! `semloc simulate`: a named scenario (see `sim::scenarios`) simulated with
//! the paper's sensor model (or the sensor and robot of `--config`, e.g. a
//! known detector to calibrate against) and written as an MCAP recording
//! (ROS 2 CDR by default, or semloc's JSON), with its map, and a `semloc`
//! metadata record holding the configuration that replays it.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use semloc::io::config::{Config, ConfigFile};
use semloc::io::recording::MessageEncoding;
use semloc::replay::input::Camera;
use semloc::sim::write::write_sim_run;
use semloc::sim::scenarios;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario: hallway, fig4, fig5, fig9 or office.
    #[arg(long)]
    pub scenario: String,
    /// Seed of the map layout and of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Camera frames to simulate (default: the scenario's).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Times the route is driven (default: the scenario's); more laps for long recordings.
    #[arg(long)]
    pub laps: Option<usize>,
    /// Sensor model and robot to simulate with (configuration JSON; default: the scenario's).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Message encoding: ros2 (CDR) or json (semloc's JSON messages).
    #[arg(long, default_value_t = MessageEncoding::Ros2, value_parser = super::choice::<MessageEncoding>())]
    pub format: MessageEncoding,
    /// The recording to write.
    #[arg(long)]
    pub output: PathBuf,
    /// Also write the scenario's map (JSON) here.
    #[arg(long)]
    pub map_output: Option<PathBuf>,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    if args.laps == Some(0) {
        anyhow::bail!("--laps 0: the route must be driven at least once");
    }
    let given = match &args.config {
        Some(path) => Some(ConfigFile::read(path)?.resolve(path)?),
        None => None,
    };
    // The file's sensor and robot, or the scenario's (`simulate` checks that the map's classes are the sensor's).
    let (sc, model, run) = scenarios::simulated_with(&args.scenario, args.seed, args.frames, |sc| {
        sc.laps = args.laps.unwrap_or(sc.laps);
        if let Some(c) = &given {
            sc.sensor = c.sensor.params().clone();
            sc.sim.robot = c.robot;
        }
    })
    .with_context(|| args.config.as_ref().map_or_else(String::new, |p| format!("simulating with {}", p.display())))?;
    let frames = args.frames.unwrap_or(sc.frames);
    // Everything the recording does not decide at the configuration's (or the defaults').
    let config = match given {
        Some(c) => c,
        None => Config { sensor: model.clone(), robot: sc.sim.robot, ..ConfigFile::default().resolve(std::path::Path::new("(defaults)"))? },
    };
    let camera = Camera::with_fov(model.params().detection.fov_rad);
    let map_name = args.map_output.as_ref().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
    let mut metadata = BTreeMap::from([
        ("config".to_string(), ConfigFile::describe(&config).to_json()),
        ("scenario".to_string(), sc.name.to_string()),
        ("seed".to_string(), args.seed.to_string()),
        ("frames".to_string(), frames.to_string()),
        ("generator".to_string(), format!("semloc {} simulate", env!("CARGO_PKG_VERSION"))),
    ]);
    if let Some(name) = map_name {
        metadata.insert("map".into(), name);
    }
    let encoding = args.format;
    write_sim_run(&args.output, &run, encoding, &camera, (sc.sim.ground_truth_noise_m, sc.sim.ground_truth_noise_rad), &metadata)?;
    if let Some(p) = &args.map_output {
        std::fs::write(p, semloc::io::map::map_to_json(&sc.map)).with_context(|| format!("{}: cannot write the map", p.display()))?;
    }
    let size = std::fs::metadata(&args.output).map(|m| m.len()).unwrap_or(0);
    writeln!(
        out,
        "{}: scenario {} (seed {}), {} frames, {} messages, {:.2} MB",
        args.output.display(),
        sc.name,
        args.seed,
        frames,
        run.events.len(),
        size as f64 / 1e6
    )?;
    Ok(())
}
