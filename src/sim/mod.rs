//! The simulator core (no I/O): random semantic maps, trajectories through
//! waypoints followed by a unicycle controller, and noisy IMU, wheel-encoder,
//! ground-truth and detection samples. Detections are drawn from the paper's
//! sensor model itself (eq. (2)-(4), `model::sample_detections`), and every
//! sample exactly as the filter models it, unless `SimParams::realism`
//! departs from the models (`realism`).
//!
//! The paper's scenarios (Sec. V-B): a 25 m x 25 m area with randomly placed
//! objects; Fig. 4: 45 objects, 2 classes, clutter 2.

pub mod image;
pub mod map_error;
pub mod realism;
pub mod scenarios;
pub mod write;

pub use realism::Realism;

use crate::param::ParamError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::geometry::{Pose2, wrap_angle};
use crate::map::{Landmark, SemanticMap};
use crate::model::{ClassId, Detection, ModelError, SensorModel, sample_detections_sourced};
use crate::motion::{DiffDriveParams, FrameOdometry, InvalidSample, RelativeMotion};

/// One sensor sample, times in nanoseconds since the start.
#[derive(Clone, Debug, PartialEq)]
pub enum SensorEvent {
    /// Yaw rate from the IMU, rad/s.
    Imu { t_ns: i64, yaw_rate_rad_s: f64 },
    /// Cumulative wheel angles, radians.
    Encoders { t_ns: i64, left_rad: f64, right_rad: f64 },
    /// A lidar-AMCL-like pose (small noise).
    GroundTruth { t_ns: i64, pose: Pose2 },
    /// One camera frame's detection set.
    Detections { t_ns: i64, detections: Vec<Detection> },
}

impl SensorEvent {
    pub fn t_ns(&self) -> i64 {
        match self {
            Self::Imu { t_ns, .. }
            | Self::Encoders { t_ns, .. }
            | Self::GroundTruth { t_ns, .. }
            | Self::Detections { t_ns, .. } => *t_ns,
        }
    }
}

/// Sensor rates and noise of the simulated robot (the paper's robot: IMU
/// 100 Hz, encoders 40 Hz, lidar 40 Hz, camera 1 Hz).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimParams {
    pub robot: DiffDriveParams,
    pub imu_hz: f64,
    pub encoder_hz: f64,
    pub ground_truth_hz: f64,
    pub camera_hz: f64,
    /// Forward speed, m/s.
    pub speed_m_s: f64,
    /// Largest yaw rate of the controller, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// Gyro white noise, rad/s.
    pub gyro_noise_rad_s: f64,
    /// Relative noise of each wheel increment (slip).
    pub wheel_slip: f64,
    /// Ground-truth (AMCL) position noise, m, and heading noise, rad.
    pub ground_truth_noise_m: f64,
    pub ground_truth_noise_rad: f64,
    /// Kidnapping: just before camera frame `k` (1-based) the robot is carried
    /// to the given pose without its wheels or gyro noticing.
    pub kidnap: Option<(usize, Pose2)>,
    /// Wheel slip: from camera frame `first` to `last` (1-based, inclusive)
    /// the encoders turn `factor` times what the robot moves (the wheels spin, or lock at 0).
    pub slip: Option<(usize, usize, f64)>,
    /// How the recording departs from the filter's models (default: not at all).
    pub realism: Realism,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            robot: DiffDriveParams::default(),
            imu_hz: 100.0,
            encoder_hz: 40.0,
            ground_truth_hz: 40.0,
            camera_hz: 1.0,
            speed_m_s: 0.5,
            max_yaw_rate_rad_s: 0.8,
            gyro_noise_rad_s: 0.01,
            wheel_slip: 0.02,
            ground_truth_noise_m: 0.02,
            ground_truth_noise_rad: 0.5f64.to_radians(),
            kidnap: None,
            slip: None,
            realism: Realism::NONE,
        }
    }
}

/// Why a simulation cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("the map's classes {map:?} differ from the sensor model's {model:?}")]
    ClassMismatch { map: Vec<String>, model: Vec<String> },
    #[error("start pose and waypoints must be finite")]
    NonFinitePath,
    #[error("unknown scenario {name:?} (expected one of {expected})")]
    UnknownScenario { name: String, expected: String },
    #[error("{0}")]
    Trouble(String),
}

impl SimParams {
    /// Rejects rates outside (0, 200] Hz (the simulator's base rate) and
    /// negative or non-finite speeds and noise.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, hz) in [
            ("imu_hz", self.imu_hz),
            ("encoder_hz", self.encoder_hz),
            ("ground_truth_hz", self.ground_truth_hz),
            ("camera_hz", self.camera_hz),
        ] {
            ParamError::check(
                hz.is_finite() && hz > 0.0 && hz <= 200.0,
                format!("sim.{name}"),
                hz,
                "a rate in (0, 200] Hz",
            )?;
        }
        let nonneg = [
            ("speed_m_s", self.speed_m_s),
            ("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s),
            ("gyro_noise_rad_s", self.gyro_noise_rad_s),
            ("wheel_slip", self.wheel_slip),
            ("ground_truth_noise_m", self.ground_truth_noise_m),
            ("ground_truth_noise_rad", self.ground_truth_noise_rad),
        ];
        for (name, v) in nonneg {
            ParamError::check(v.is_finite() && v >= 0.0, format!("sim.{name}"), v, "a finite value >= 0")?;
        }
        if let Some((first, last, factor)) = self.slip {
            ParamError::check(factor.is_finite() && factor >= 0.0, "sim.slip.factor", factor, "a finite value >= 0")?;
            ParamError::check(first >= 1 && first <= last, "sim.slip.first", first as f64, "1 <= first <= last")?;
        }
        self.realism.validate()
    }
}

/// A simulated run: the map, the sensor samples in time order and the exact
/// pose at every camera frame.
#[derive(Clone, Debug)]
pub struct SimRun {
    pub map: SemanticMap,
    pub events: Vec<SensorEvent>,
    /// `(t_ns, true pose)` at each camera frame, in order.
    pub truth_at_frames: Vec<(i64, Pose2)>,
    /// Per camera frame, the id of the map object behind each detection
    /// (in the detections' order), `None` for a false alarm: what no
    /// recording tells, for scoring maps built from the run.
    pub sources_at_frames: Vec<Vec<Option<u32>>>,
}

/// One camera frame of a simulated run, as the filter consumes it.
#[derive(Clone, Debug)]
pub struct SimFrame {
    pub t_ns: i64,
    /// Dead-reckoned motion since the previous frame (from the run's IMU and encoders).
    pub motion: RelativeMotion,
    pub detections: Vec<Detection>,
    /// The exact pose at this frame.
    pub truth: Pose2,
}

impl SimRun {
    /// Integrates the IMU and encoder samples with `robot`'s geometry and cuts
    /// them at the camera frames.
    pub fn frames(&self, robot: DiffDriveParams) -> Result<Vec<SimFrame>, InvalidSample> {
        let mut odo = FrameOdometry::new(robot);
        let mut out = Vec::with_capacity(self.truth_at_frames.len());
        for event in &self.events {
            match event {
                SensorEvent::Imu { t_ns, yaw_rate_rad_s } => odo.integrator.push_imu(*t_ns, *yaw_rate_rad_s)?,
                SensorEvent::Encoders { t_ns, left_rad, right_rad } => {
                    odo.integrator.push_encoders(*t_ns, *left_rad, *right_rad)?
                }
                SensorEvent::GroundTruth { .. } => {}
                SensorEvent::Detections { t_ns, detections } => out.push(SimFrame {
                    t_ns: *t_ns,
                    motion: odo.take_frame(),
                    detections: detections.clone(),
                    truth: self.truth_at_frames[out.len()].1,
                }),
            }
        }
        Ok(out)
    }
}

/// `count` landmarks uniform over `[0, size]^2` with uniformly drawn classes.
pub fn random_map(classes: &[String], count: usize, size_m: f64, seed: u64) -> Result<SemanticMap, ModelError> {
    if classes.is_empty() {
        return Err(ModelError::NoClasses);
    }
    if !(size_m.is_finite() && size_m > 0.0) {
        return Err(ModelError::InvalidParameter { name: "size_m", value: size_m, expected: "a size > 0 (metres)" });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let landmarks = (0..count)
        .map(|k| Landmark {
            id: k as u32,
            class: ClassId(rng.random_range(0..classes.len())),
            position: [rng.random_range(0.0..size_m), rng.random_range(0.0..size_m)],
            yaw_rad: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            ..Default::default()
        })
        .collect();
    SemanticMap::new(classes.to_vec(), landmarks)
}

/// Simulates the robot following `waypoints` (in order, then stopping at the
/// last; `laps` > 1 repeats the list) from `start`, for at most `frames`
/// camera frames.
pub fn simulate(
    model: &SensorModel,
    map: &SemanticMap,
    start: Pose2,
    waypoints: &[[f64; 2]],
    laps: usize,
    frames: usize,
    params: &SimParams,
    seed: u64,
) -> Result<SimRun, SimError> {
    params.robot.validate()?;
    params.validate()?;
    if map.classes() != model.classes() {
        return Err(SimError::ClassMismatch { map: map.classes().to_vec(), model: model.classes().to_vec() });
    }
    if !start.is_finite() || waypoints.iter().flatten().any(|v| !v.is_finite()) {
        return Err(SimError::NonFinitePath);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e_10c0_51a1);
    // The realism's own draws come from their own stream: the model's noise
    // is the same with and without it.
    let real = params.realism;
    let mut real_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4ea1_1500);
    let mismatch = (real.detector != Realism::NONE.detector).then_some(&real.detector);
    let base_hz = 200.0; // common multiple of 100, 40 and 1 Hz
    let dt = 1.0 / base_hz;
    let every = |hz: f64| ((base_hz / hz).round() as i64).max(1);
    let (imu_every, enc_every, gt_every, cam_every) =
        (every(params.imu_hz), every(params.encoder_hz), every(params.ground_truth_hz), every(params.camera_hz));
    let route: Vec<[f64; 2]> = (0..laps.max(1)).flat_map(|_| waypoints.iter().copied()).collect();
    let mut target = 0;
    let mut pose = start;
    let (mut left, mut right) = (0.0f64, 0.0f64);
    let mut events = Vec::new();
    let mut truth_at_frames = Vec::new();
    let mut sources_at_frames = Vec::new();
    let (r, b) = (params.robot.wheel_radius_m, params.robot.track_width_m);
    let [el, er] = real.wheel_radius_error;
    let tick =
        if real.encoder_ticks_per_rev > 0 { std::f64::consts::TAU / real.encoder_ticks_per_rev as f64 } else { 0.0 };
    let quantised = |a: f64| if tick > 0.0 { (a / tick).floor() * tick } else { a };
    let mut gyro_bias = real.gyro_bias_rad_s;
    let mut gt_drift = [0.0f64; 3];
    let gt_decay = (-dt * gt_every as f64 / real.ground_truth_drift_time_s).exp();
    // Poses of the last steps, for the ground truth's latency.
    let latency_steps = (real.ground_truth_latency_s * base_hz).round() as usize;
    let mut history = std::collections::VecDeque::with_capacity(latency_steps + 1);
    // Last stamp per sensor (IMU, encoders, ground truth, camera): jittered stamps stay increasing.
    let mut last_stamp = [i64::MIN; 4];
    let mut stamp = |sensor: usize, t_ns: i64, rng: &mut ChaCha8Rng| -> i64 {
        if real.stamp_jitter_s <= 0.0 {
            return t_ns;
        }
        let n: f64 = rng.sample(StandardNormal);
        let t = t_ns + (real.stamp_jitter_s * n.clamp(-2.0, 2.0) * 1e9).round() as i64;
        let t = t.max(last_stamp[sensor] + 1);
        last_stamp[sensor] = t;
        t
    };
    let dropped =
        |rng: &mut ChaCha8Rng| real.sample_drop_probability > 0.0 && rng.random::<f64>() < real.sample_drop_probability;
    let mut step: i64 = 0;
    let mut omega = 0.0;
    while truth_at_frames.len() < frames {
        let t_ns = (step as f64 * dt * 1e9).round() as i64;
        if real.gyro_bias_walk_rad_s_sqrt_s > 0.0 {
            let n: f64 = real_rng.sample(StandardNormal);
            gyro_bias += real.gyro_bias_walk_rad_s_sqrt_s * dt.sqrt() * n;
        }
        if step % imu_every == 0 {
            let n: f64 = rng.sample(StandardNormal);
            let yaw_rate_rad_s = omega + gyro_bias + params.gyro_noise_rad_s * n;
            if !dropped(&mut real_rng) {
                events.push(SensorEvent::Imu { t_ns: stamp(0, t_ns, &mut real_rng), yaw_rate_rad_s });
            }
        }
        if step % enc_every == 0 && !dropped(&mut real_rng) {
            events.push(SensorEvent::Encoders {
                t_ns: stamp(1, t_ns, &mut real_rng),
                left_rad: quantised(left),
                right_rad: quantised(right),
            });
        }
        if latency_steps > 0 {
            history.push_back(pose);
            if history.len() > latency_steps + 1 {
                history.pop_front();
            }
        }
        if step % gt_every == 0 {
            let (nx, ny, nt): (f64, f64, f64) =
                (rng.sample(StandardNormal), rng.sample(StandardNormal), rng.sample(StandardNormal));
            if real.ground_truth_drift_m > 0.0 || real.ground_truth_drift_rad > 0.0 {
                let kick = (1.0 - gt_decay * gt_decay).sqrt();
                for (k, sd) in [real.ground_truth_drift_m, real.ground_truth_drift_m, real.ground_truth_drift_rad]
                    .into_iter()
                    .enumerate()
                {
                    let n: f64 = real_rng.sample(StandardNormal);
                    gt_drift[k] = gt_decay * gt_drift[k] + sd * kick * n;
                }
            }
            let seen = history.front().copied().unwrap_or(pose);
            let noisy = Pose2::new(
                seen.x + params.ground_truth_noise_m * nx + gt_drift[0],
                seen.y + params.ground_truth_noise_m * ny + gt_drift[1],
                wrap_angle(seen.theta + params.ground_truth_noise_rad * nt + gt_drift[2]),
            );
            events.push(SensorEvent::GroundTruth { t_ns: stamp(2, t_ns, &mut real_rng), pose: noisy });
        }
        if step % cam_every == 0 && step > 0 {
            if let Some((frame, to)) = params.kidnap
                && truth_at_frames.len() + 1 == frame
            {
                pose = to;
            }
            let (detections, sources): (Vec<Detection>, Vec<Option<u32>>) =
                sample_detections_sourced(model, map.landmarks(), &pose, mismatch, &mut rng)?
                    .into_iter()
                    .map(|(d, s)| (d, s.map(|k| map.landmarks()[k].id)))
                    .unzip();
            let t_ns = stamp(3, t_ns, &mut real_rng);
            events.push(SensorEvent::Detections { t_ns, detections });
            truth_at_frames.push((t_ns, pose));
            sources_at_frames.push(sources);
        }
        // Unicycle controller towards the current waypoint.
        let mut v = 0.0;
        omega = 0.0;
        while target < route.len() {
            let [wx, wy] = route[target];
            if (wx - pose.x).hypot(wy - pose.y) < 0.5 {
                target += 1;
                continue;
            }
            let err = wrap_angle((wy - pose.y).atan2(wx - pose.x) - pose.theta);
            omega = (1.5 * err).clamp(-params.max_yaw_rate_rad_s, params.max_yaw_rate_rad_s);
            v = params.speed_m_s * err.cos().max(0.0);
            break;
        }
        // Exact unicycle motion over dt, and the wheel angles it implies
        // (with slip, and the true wheel radii).
        let dtheta = omega * dt;
        let ds = v * dt;
        let half = 0.5 * dtheta;
        let chord = if half.abs() < 1e-12 { ds } else { ds * half.sin() / half };
        pose = Pose2::new(
            pose.x + chord * (pose.theta + half).cos(),
            pose.y + chord * (pose.theta + half).sin(),
            wrap_angle(pose.theta + dtheta),
        );
        let (sl, sr): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
        // The frame being driven towards is the next camera frame.
        let spin = match params.slip {
            Some((first, last, factor)) if (first..=last).contains(&(truth_at_frames.len() + 1)) => factor,
            _ => 1.0,
        };
        left += spin * (ds - 0.5 * b * dtheta) / (r * (1.0 + el)) * (1.0 + params.wheel_slip * sl);
        right += spin * (ds + 0.5 * b * dtheta) / (r * (1.0 + er)) * (1.0 + params.wheel_slip * sr);
        step += 1;
    }
    if real.stamp_jitter_s > 0.0 {
        // Jittered stamps interleave the sensors differently: back in time order.
        events.sort_by_key(SensorEvent::t_ns);
    }
    Ok(SimRun { map: map.clone(), events, truth_at_frames, sources_at_frames })
}

/// A loop of waypoints through a `size` square (inset by 3 m), visiting its
/// corners and centre: the paper's simulated robot "moving through" the area.
pub fn square_tour(size_m: f64) -> Vec<[f64; 2]> {
    let (a, b, c) = (3.0, size_m / 2.0, size_m - 3.0);
    vec![[c, a], [c, c], [b, b], [a, c], [a, a], [b, a], [b, c], [a, b], [c, b], [a, a]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{SensorModelParams, sample_detections};

    #[test]
    fn detections_follow_the_model_statistics() {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let classes = model.classes().to_vec();
        let map = SemanticMap::new(
            classes,
            vec![Landmark { id: 0, class: ClassId(0), position: [3.0, 0.0], yaw_rad: 0.0, ..Default::default() }],
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pose = Pose2::default();
        let trials = 20_000;
        let (mut true_hits, mut total, mut right_class) = (0usize, 0usize, 0usize);
        for _ in 0..trials {
            let d = sample_detections(&model, map.landmarks(), &pose, &mut rng).unwrap();
            total += d.len();
            for det in d.iter().filter(|d| d.bearing_rad.abs() < 0.2) {
                true_hits += 1;
                right_class += usize::from(det.class == ClassId(0));
            }
        }
        let pd = model.detection_probability(&pose, &map.landmarks()[0]);
        // Clutter in the same +-0.2 rad window: lambda * 0.4 / |B|.
        let clutter_window = 2.0 * 0.4 / 94f64.to_radians();
        let expected_hits = pd + clutter_window;
        let rate = true_hits as f64 / trials as f64;
        assert!((rate - expected_hits).abs() < 0.02, "hits {rate} vs {expected_hits}");
        let mean_total = total as f64 / trials as f64;
        assert!((mean_total - (pd + 2.0)).abs() < 0.05, "set size {mean_total}");
        // Right class: the object's 0.94 from the confusion matrix, clutter's 1/2.
        let expected_right = (pd * 0.94 + clutter_window * 0.5) / expected_hits;
        let right = right_class as f64 / true_hits as f64;
        assert!((right - expected_right).abs() < 0.02, "right class {right} vs {expected_right}");
    }

    #[test]
    fn simulation_emits_sensors_at_their_rates_in_time_order() {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let map = random_map(model.classes(), 45, 25.0, 3).unwrap();
        let run =
            simulate(&model, &map, Pose2::new(3.0, 3.0, 0.0), &square_tour(25.0), 1, 20, &SimParams::default(), 9)
                .unwrap();
        let bad = SimParams { camera_hz: 0.0, ..SimParams::default() };
        assert!(
            simulate(&model, &map, Pose2::default(), &[], 1, 5, &bad, 1).unwrap_err().to_string().contains("camera_hz")
        );
        assert!(random_map(&[], 3, 10.0, 1).is_err() && random_map(model.classes(), 3, -1.0, 1).is_err());
        assert_eq!(run.truth_at_frames.len(), 20);
        assert!(run.events.windows(2).all(|w| w[0].t_ns() <= w[1].t_ns()));
        let count = |f: fn(&SensorEvent) -> bool| run.events.iter().filter(|e| f(e)).count();
        assert_eq!(count(|e| matches!(e, SensorEvent::Detections { .. })), 20);
        let imu = count(|e| matches!(e, SensorEvent::Imu { .. }));
        let enc = count(|e| matches!(e, SensorEvent::Encoders { .. }));
        assert!((imu as f64 / enc as f64 - 2.5).abs() < 0.05, "{imu} imu vs {enc} encoder samples");
        // The robot moves: about 0.5 m/s for 20 s along the tour.
        let (_, last) = run.truth_at_frames.last().unwrap();
        assert!((last.x - 3.0).hypot(last.y - 3.0) > 5.0);
    }
}
