//! `semloc simulate`: a named scenario (see `sim::scenarios`) simulated with
//! the paper's sensor model and written as an MCAP recording (ROS 2 CDR by
//! default, or semloc's JSON), with its map, and a `semloc` metadata record
//! holding the configuration that replays it.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use crate::io::config::{Config, ConfigFile};
use crate::io::recording::{Camera, MessageEncoding, write_sim_run};
use crate::sim::scenarios;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Format {
    Ros2,
    Json,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario: hallway, fig4, fig5 or fig9.
    #[arg(long)]
    pub scenario: String,
    /// Seed of the map layout and of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Camera frames to simulate (default: the scenario's).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Message encoding.
    #[arg(long, value_enum, default_value_t = Format::Ros2)]
    pub format: Format,
    /// The recording to write.
    #[arg(long)]
    pub output: PathBuf,
    /// Also write the scenario's map (JSON) here.
    #[arg(long)]
    pub map_output: Option<PathBuf>,
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    let (sc, model, run) = scenarios::simulated(&args.scenario, args.seed, args.frames).map_err(anyhow::Error::msg)?;
    let frames = args.frames.unwrap_or(sc.frames);
    let camera = Camera::with_fov(model.params().detection.fov_rad);
    // The scenario's sensor and robot; everything else at the configuration defaults.
    let defaults = ConfigFile::default().resolve(std::path::Path::new("(defaults)"))?;
    let config = Config { sensor: model.clone(), robot: sc.sim.robot, ..defaults };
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
    let encoding = match args.format {
        Format::Ros2 => MessageEncoding::Ros2,
        Format::Json => MessageEncoding::Json,
    };
    write_sim_run(&args.output, &run, encoding, &camera, (sc.sim.ground_truth_noise_m, sc.sim.ground_truth_noise_rad), &metadata)?;
    if let Some(p) = &args.map_output {
        std::fs::write(p, crate::io::map::map_to_json(&sc.map)).with_context(|| format!("{}: cannot write the map", p.display()))?;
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
