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
use semloc::sim::scenarios;
use semloc::sim::write::{Fault, GroundTruthOut, WriteOptions, write_sim_run};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario: hallway, fig4, fig5, fig9 or office.
    #[arg(long)]
    pub scenario: String,
    /// Seed of the map layout and of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of this run's noise (motion, detector, realism) when it is not --seed's: another run through the
    /// same world (--seed keeps the map), as a robot drives the same building every day.
    #[arg(long)]
    pub run_seed: Option<u64>,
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
    /// Where the ground truth goes: pose (/amcl_pose), tf (map -> odom on /tf, as AMCL publishes it) or odometry (nav_msgs/Odometry on /ground_truth/odom).
    #[arg(long, default_value_t = GroundTruthOut::Pose, value_parser = super::choice::<GroundTruthOut>())]
    pub ground_truth_as: GroundTruthOut,
    /// Write no IMU or encoders: the motion is only odom -> base_link on /tf.
    #[arg(long)]
    pub motion_on_tf_only: bool,
    /// Mount the camera at X,Y (m) with yaw YAW_DEG in base_link, written on /tf_static (not in the metadata configuration).
    #[arg(long, allow_hyphen_values = true)]
    pub camera_mount: Option<String>,
    /// The detector publishes nothing on frames where it saw nothing (CameraInfo then comes at every frame: the camera's clock).
    #[arg(long)]
    pub silent_detector: bool,
    /// Write CameraInfo at every camera frame, not once.
    #[arg(long)]
    pub camera_info_every_frame: bool,
    /// Detections as vision_msgs/msg/Detection3DArray boxes.
    #[arg(long)]
    pub detections_3d: bool,
    /// Broken messages to write, each 3 times (comma-separated, or `all`): nan-imu, truncated-imu, foreign-joint-state,
    /// nan-ground-truth, box-outside-image, bearing-outside-fov, unknown-class, no-hypothesis, future-stamp.
    #[arg(long, value_delimiter = ',')]
    pub inject_faults: Vec<String>,
    /// How the recording departs from the filter's models: a preset (none, realistic) or a realism JSON file
    /// (docs/recordings.md, "Realism").
    /// (default: the scenario's: none, or realistic for a `NAME-realistic` scenario)
    #[arg(long)]
    pub realism: Option<String>,
    /// Kidnap the robot just before this camera frame: carried to the mirror image of its pose through the map's centre, turned round, without its wheels or gyro noticing
    #[arg(long)]
    pub kidnap: Option<usize>,
    /// Wheel slip FIRST,LAST,FACTOR: over camera frames FIRST..=LAST the encoders turn FACTOR times what the robot moves (e.g. 3: spinning wheels, 0: locked)
    #[arg(long)]
    pub slip: Option<String>,
    /// A stretch with no objects FIRST,LAST: the objects detectable from the route over these camera frames are taken out of the world and of the map written
    #[arg(long)]
    pub clear_stretch: Option<String>,
    /// A map error FIRST,LAST,DX,DY: the map written (--map-output) has the objects detectable from the route over these camera frames DX,DY metres from where they are in the world
    #[arg(long, allow_hyphen_values = true)]
    pub shift_stretch: Option<String>,
    /// Also write the map as a user has it: the written map (--map-output's) with the study's seeded errors
    /// (semloc::sim::map_error: 0.2 m per axis, 10 % left out, 5 % phantoms, 3 % wrong class), seeded by --seed
    #[arg(long)]
    pub perturbed_map_output: Option<PathBuf>,
    /// Write a synthetic camera image (PNG, sensor_msgs/CompressedImage on /camera/image_raw/compressed) at every camera frame, and detection boxes the size of their objects
    #[arg(long)]
    pub images: bool,
}

/// `A,B[,F]` of a trouble option.
fn numbers(flag: &str, s: &str, count: usize) -> anyhow::Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("{flag} {s:?}: {e}"))?;
    if v.len() != count || v.iter().any(|x| !x.is_finite()) {
        anyhow::bail!("{flag} {s:?}: expected {count} comma-separated numbers");
    }
    Ok(v)
}

fn frame_range(flag: &str, a: f64, b: f64) -> anyhow::Result<(usize, usize)> {
    if a < 1.0 || b < a || a.fract() != 0.0 || b.fract() != 0.0 {
        anyhow::bail!("{flag}: frames {a},{b}: expected whole frames 1 <= FIRST <= LAST");
    }
    Ok((a as usize, b as usize))
}

fn troubles(args: &Args) -> anyhow::Result<scenarios::Troubles> {
    let slip = match &args.slip {
        Some(s) => {
            let v = numbers("--slip", s, 3)?;
            let (a, b) = frame_range("--slip", v[0], v[1])?;
            if v[2] < 0.0 {
                anyhow::bail!("--slip {s:?}: the factor must be >= 0");
            }
            Some((a, b, v[2]))
        }
        None => None,
    };
    let clear_stretch = match &args.clear_stretch {
        Some(s) => {
            let v = numbers("--clear-stretch", s, 2)?;
            Some(frame_range("--clear-stretch", v[0], v[1])?)
        }
        None => None,
    };
    if args.kidnap == Some(0) || args.kidnap == Some(1) {
        anyhow::bail!(
            "--kidnap {}: the robot can be kidnapped before frame 2 at the earliest",
            args.kidnap.unwrap_or(0)
        );
    }
    Ok(scenarios::Troubles { kidnap_frame: args.kidnap, slip, clear_stretch, run_seed: args.run_seed })
}

pub fn run(args: &Args, out: &mut dyn Write) -> anyhow::Result<()> {
    if args.laps == Some(0) {
        anyhow::bail!("--laps 0: the route must be driven at least once");
    }
    let mount = args.camera_mount.as_deref().map(|s| super::likelihood::parse_pose("--camera-mount", s)).transpose()?;
    let mut faults = Vec::new();
    for name in &args.inject_faults {
        if name == "all" {
            faults.extend(<Fault as semloc::choice::Choice>::ALL.iter().copied());
        } else {
            faults.push(semloc::choice::parse::<Fault>(name)?);
        }
    }
    let realism =
        args.realism.as_deref().map(semloc::io::realism::realism_from_arg).transpose().context("--realism")?;
    let given = match &args.config {
        Some(path) => Some(ConfigFile::read(path)?.resolve(path)?),
        None => None,
    };
    // The file's sensor and robot, or the scenario's (`simulate` checks that the map's classes are the sensor's).
    let troubles = troubles(args)?;
    let (sc, model, run) = scenarios::simulated_with_troubles(
        &args.scenario,
        args.seed,
        args.frames,
        |sc| {
            sc.laps = args.laps.unwrap_or(sc.laps);
            if let Some(r) = &realism {
                sc.sim.realism = *r;
            }
            if let Some(c) = &given {
                sc.sensor = c.sensor.params().clone();
                sc.sim.robot = c.robot;
            }
            if let Some(m) = mount {
                (sc.sensor.detection.camera_x_m, sc.sensor.detection.camera_y_m, sc.sensor.detection.camera_yaw_rad) =
                    (m.x, m.y, m.theta);
            }
        },
        troubles,
    )
    .with_context(|| args.config.as_ref().map_or_else(String::new, |p| format!("simulating with {}", p.display())))?;
    let frames = args.frames.unwrap_or(sc.frames);
    // Everything the recording does not decide at the configuration's (or the defaults').
    let config = match given {
        Some(c) => c,
        None => Config {
            sensor: model.clone(),
            robot: sc.sim.robot,
            ..ConfigFile::default().resolve(std::path::Path::new("(defaults)"))?
        },
    };
    let camera = Camera::with_fov(model.params().detection.fov_rad);
    let map_name = args.map_output.as_ref().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
    let mut described = ConfigFile::describe(&config);
    if mount.is_some() {
        // The mount is on /tf_static, as a real robot's is: the replay reads it there.
        (described.camera.x_m, described.camera.y_m, described.camera.yaw_deg) = (None, None, None);
    }
    let mut metadata = BTreeMap::from([
        ("config".to_string(), described.to_json()),
        ("scenario".to_string(), sc.name.to_string()),
        ("seed".to_string(), args.seed.to_string()),
        ("frames".to_string(), frames.to_string()),
        ("generator".to_string(), format!("semloc {} simulate", env!("CARGO_PKG_VERSION"))),
    ]);
    if let Some(name) = map_name {
        metadata.insert("map".into(), name);
    }
    if troubles != scenarios::Troubles::default() {
        metadata.insert("troubles".into(), format!("{troubles:?}"));
    }
    if !sc.sim.realism.is_none() {
        metadata.insert("realism".into(), semloc::io::realism::RealismFile::describe(&sc.sim.realism).to_json());
    }
    let encoding = args.format;
    let options = WriteOptions {
        ground_truth: args.ground_truth_as,
        motion_on_tf_only: args.motion_on_tf_only,
        camera_mount: mount.map(|m| (m.x, m.y, m.theta)),
        silent_detector: args.silent_detector,
        camera_info_every_frame: args.camera_info_every_frame || args.silent_detector,
        detections_3d: args.detections_3d,
        faults,
        robot: config.robot,
        images: args.images.then(|| {
            let d = &model.params().detection;
            semloc::sim::image::SyntheticImages {
                camera_mount: (d.camera_x_m, d.camera_y_m, d.camera_yaw_rad),
                max_range_m: d.max_range_m,
            }
        }),
    };
    if encoding == MessageEncoding::Json
        && (options.ground_truth != GroundTruthOut::Pose
            || options.camera_mount.is_some()
            || args.motion_on_tf_only
            || args.detections_3d
            || !options.faults.is_empty()
            || args.silent_detector
            || args.images)
    {
        anyhow::bail!(
            "--format json writes semloc's own messages only; the ROS 2 variants (--ground-truth-as, --camera-mount, --motion-on-tf-only, --silent-detector, --detections-3d, --inject-faults, --images) need --format ros2"
        );
    }
    write_sim_run(
        &args.output,
        &run,
        encoding,
        &camera,
        (sc.sim.ground_truth_noise_m, sc.sim.ground_truth_noise_rad),
        &metadata,
        &options,
    )?;
    let map = match &args.shift_stretch {
        Some(s) => {
            let v = numbers("--shift-stretch", s, 4)?;
            let frames = frame_range("--shift-stretch", v[0], v[1])?;
            if args.map_output.is_none() {
                anyhow::bail!("--shift-stretch changes the map written: give --map-output");
            }
            if frames.0 > run.truth_at_frames.len() {
                anyhow::bail!("--shift-stretch {s}: the run has {} frames", run.truth_at_frames.len());
            }
            let moved = |l: &semloc::model::Landmark| {
                Some(semloc::model::Landmark { position: [l.position[0] + v[2], l.position[1] + v[3]], ..l.clone() })
            };
            scenarios::edit_stretch(&sc.map, &model, &run.truth_at_frames, frames, moved)?
        }
        None => sc.map.clone(),
    };
    if let Some(p) = &args.map_output {
        std::fs::write(p, semloc::io::map::map_to_json(&map))
            .with_context(|| format!("{}: cannot write the map", p.display()))?;
    }
    if let Some(p) = &args.perturbed_map_output {
        let error = semloc::sim::map_error::MapError::STUDY;
        let (perturbed, _) = semloc::sim::map_error::perturb(&map, &error, args.seed)?;
        // A user's map states nothing of its errors: the unstated defaults apply when it is read.
        let perturbed = perturbed.with_uncertainty(semloc::io::map::UNSTATED.uncertainty());
        std::fs::write(p, semloc::io::map::map_to_json(&perturbed))
            .with_context(|| format!("{}: cannot write the perturbed map", p.display()))?;
    }
    let size = std::fs::metadata(&args.output).map(|m| m.len()).unwrap_or(0);
    writeln!(
        out,
        "{}: scenario {} (seed {}{}), {} frames, {} messages, {:.2} MB",
        args.output.display(),
        sc.name,
        args.seed,
        args.run_seed.map_or(String::new(), |r| format!(", run seed {r}")),
        frames,
        run.events.len(),
        size as f64 / 1e6
    )?;
    Ok(())
}
