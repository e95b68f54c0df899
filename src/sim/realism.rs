//! Realism (beyond the paper): how a real robot's recording departs from
//! the models the filter assumes, for `sim::simulate` to draw. Without it
//! the simulator draws exactly what the filter assumes: zero-mean slip per
//! wheel increment, a white-noise gyro, exact encoder angles, stamps on the
//! nominal rates, eq. (2)-(4) detections and white ground-truth noise.
//!
//! [`Realism::REALISTIC`] (`semloc simulate --realism realistic`) is a
//! small indoor robot with the imperfections of docs/recordings.md,
//! "Realism": wheels a few percent off their nominal radius, a biased,
//! drifting gyro, 4096-tick encoders, stamp jitter and dropped samples,
//! AMCL-like correlated ground-truth error with latency, and a detector
//! that sees objects with a width (box centres clipped to the image),
//! scores from other densities than the configured model and an
//! occasional duplicate detection.

use crate::model::{DetectorMismatch, ScoreMismatch};
use crate::param::ParamError;

/// The departures from the filter's models; every field 0 (or `None`) is
/// the model exactly ([`Realism::NONE`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Realism {
    /// Relative error of the left and right wheel radius: the true radius
    /// is `(1 + e)` times the configured one, so odometry reports `1 / (1 + e)`
    /// of each wheel's travel.
    pub wheel_radius_error: [f64; 2],
    /// Gyro bias at the start (rad/s) and its random walk (rad/s per sqrt(s)).
    pub gyro_bias_rad_s: f64,
    pub gyro_bias_walk_rad_s_sqrt_s: f64,
    /// Encoder resolution (ticks per wheel turn; 0: exact angles).
    pub encoder_ticks_per_rev: u32,
    /// Standard deviation of every stamp about the sample's true time (s),
    /// clipped to 2 standard deviations; a sensor's stamps stay increasing.
    pub stamp_jitter_s: f64,
    /// Probability that an IMU or encoder sample is lost.
    pub sample_drop_probability: f64,
    /// Ground truth as AMCL gives it: an error that drifts (first-order
    /// Gauss-Markov, this standard deviation and time constant) on top of
    /// the scenario's white noise, and published `latency_s` late: the pose
    /// stamped `t` is the robot's at `t - latency_s`.
    pub ground_truth_drift_m: f64,
    pub ground_truth_drift_rad: f64,
    pub ground_truth_drift_time_s: f64,
    pub ground_truth_latency_s: f64,
    /// The detector's departures from eq. (2)-(4).
    pub detector: DetectorMismatch,
}

impl Realism {
    /// The model exactly.
    pub const NONE: Self = Self {
        wheel_radius_error: [0.0, 0.0],
        gyro_bias_rad_s: 0.0,
        gyro_bias_walk_rad_s_sqrt_s: 0.0,
        encoder_ticks_per_rev: 0,
        stamp_jitter_s: 0.0,
        sample_drop_probability: 0.0,
        ground_truth_drift_m: 0.0,
        ground_truth_drift_rad: 0.0,
        ground_truth_drift_time_s: 1.0,
        ground_truth_latency_s: 0.0,
        detector: DetectorMismatch {
            object_width_m: 0.0,
            scores: None,
            duplicate_probability: 0.0,
            duplicate_bearing_sd_rad: 0.0,
        },
    };

    /// A small indoor robot as its bags show it (docs/recordings.md, "Realism").
    pub const REALISTIC: Self = Self {
        // One wheel 3 % large (worn tread, pressure), the other 1 %: 2 %
        // short on distance and a heading pull the gyro must correct.
        wheel_radius_error: [0.03, 0.01],
        // A MEMS gyro after a warm-up without calibration: a few mrad/s,
        // wandering by about 1 mrad/s over a minute.
        gyro_bias_rad_s: 0.005,
        gyro_bias_walk_rad_s_sqrt_s: 0.000_15,
        encoder_ticks_per_rev: 4096,
        // Host receive stamps: a few ms of jitter; a sample in a hundred lost.
        stamp_jitter_s: 0.003,
        sample_drop_probability: 0.01,
        // AMCL on a good lidar map: ~5 cm / 1 deg that drifts over seconds, 50 ms late.
        ground_truth_drift_m: 0.05,
        ground_truth_drift_rad: 0.017_453_292_519_943_295,
        ground_truth_drift_time_s: 3.0,
        ground_truth_latency_s: 0.05,
        detector: DetectorMismatch {
            // Doors and chairs are 0.5-0.9 m wide.
            object_width_m: 0.7,
            // A trained detector: confident on its hits, unsure on its
            // confusions, false alarms near its threshold (not uniform).
            scores: Some(ScoreMismatch { matched: (5.0, 2.0), mismatched: (2.0, 3.0), clutter: (2.0, 5.0) }),
            // Non-maximum suppression that lets one in 20 objects through twice.
            duplicate_probability: 0.05,
            duplicate_bearing_sd_rad: 0.026_179_938_779_914_945, // 1.5 deg
        },
    };

    /// Presets by name, for the CLI.
    pub const PRESETS: [(&'static str, Realism); 2] = [("none", Self::NONE), ("realistic", Self::REALISTIC)];

    /// The preset called `name`.
    pub fn preset(name: &str) -> Option<Self> {
        Self::PRESETS.iter().find(|(n, _)| *n == name).map(|(_, r)| *r)
    }

    /// Whether it departs from the model at all.
    pub fn is_none(&self) -> bool {
        *self == Self::NONE
    }

    /// Rejects non-finite or out-of-range values, naming the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        let check = |name: &str, v: f64, ok: bool, expected: &'static str| {
            ParamError::check(v.is_finite() && ok, format!("realism.{name}"), v, expected)
        };
        for (k, e) in self.wheel_radius_error.iter().enumerate() {
            check(
                ["wheel_radius_error[0]", "wheel_radius_error[1]"][k],
                *e,
                e.abs() < 0.5,
                "a relative error in (-0.5, 0.5)",
            )?;
        }
        check("gyro_bias_rad_s", self.gyro_bias_rad_s, true, "a finite rate")?;
        let d = &self.detector;
        for (name, v) in [
            ("gyro_bias_walk_rad_s_sqrt_s", self.gyro_bias_walk_rad_s_sqrt_s),
            ("stamp_jitter_s", self.stamp_jitter_s),
            ("ground_truth_drift_m", self.ground_truth_drift_m),
            ("ground_truth_drift_rad", self.ground_truth_drift_rad),
            ("ground_truth_latency_s", self.ground_truth_latency_s),
            ("detector.object_width_m", d.object_width_m),
            ("detector.duplicate_bearing_sd_rad", d.duplicate_bearing_sd_rad),
        ] {
            check(name, v, v >= 0.0, "a finite value >= 0")?;
        }
        check(
            "ground_truth_drift_time_s",
            self.ground_truth_drift_time_s,
            self.ground_truth_drift_time_s > 0.0,
            "a time > 0 (s)",
        )?;
        check("stamp_jitter_s", self.stamp_jitter_s, self.stamp_jitter_s <= 0.05, "a jitter <= 0.05 s")?;
        for (name, v) in [
            ("sample_drop_probability", self.sample_drop_probability),
            ("detector.duplicate_probability", d.duplicate_probability),
        ] {
            check(name, v, (0.0..1.0).contains(&v), "a probability in [0, 1)")?;
        }
        if let Some(s) = d.scores {
            for (name, (a, b)) in [("matched", s.matched), ("mismatched", s.mismatched), ("clutter", s.clutter)] {
                for (which, v) in [("a", a), ("b", b)] {
                    check(&format!("detector.scores.{name}.{which}"), v, v > 0.0, "a Beta shape > 0")?;
                }
            }
        }
        Ok(())
    }
}

impl Default for Realism {
    fn default() -> Self {
        Self::NONE
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;
    use crate::model::{SensorModel, SensorModelParams};
    use crate::sim::{SensorEvent, SimParams, random_map, simulate, square_tour};

    fn run(realism: Realism, frames: usize) -> crate::sim::SimRun {
        let model = SensorModel::new(SensorModelParams::default()).unwrap();
        let map = random_map(model.classes(), 45, 25.0, 3).unwrap();
        let params = SimParams { realism, ground_truth_hz: 10.0, ..SimParams::default() };
        simulate(&model, &map, Pose2::new(3.0, 3.0, 0.0), &square_tour(25.0), 1, frames, &params, 4).unwrap()
    }

    fn path_length(poses: impl Iterator<Item = Pose2>) -> f64 {
        let p: Vec<Pose2> = poses.collect();
        p.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum()
    }

    #[test]
    fn the_realistic_preset_departs_from_the_model_as_documented() {
        let exact = run(Realism::NONE, 60);
        let real = run(Realism::REALISTIC, 60);
        // The robot drives the same path (the model's own noise is drawn alike).
        assert_eq!(
            exact.truth_at_frames.iter().map(|t| t.1).collect::<Vec<_>>(),
            real.truth_at_frames.iter().map(|t| t.1).collect::<Vec<_>>()
        );
        // Odometry: the wheels are 3 % and 1 % large, so the distance is 2 % short.
        let robot = SimParams::default().robot;
        let odo =
            |r: &crate::sim::SimRun| r.frames(robot).unwrap()[1..].iter().map(|f| f.motion.trans.abs()).sum::<f64>();
        let truth = path_length(real.truth_at_frames.iter().map(|t| t.1));
        let (short_exact, short_real) = (odo(&exact) / truth, odo(&real) / truth);
        assert!((short_exact - 1.0).abs() < 0.005, "{short_exact}");
        assert!((short_real - 1.0 / 1.02).abs() < 0.005, "{short_real}");
        // The gyro reads 5 mrad/s (wandering a little) on top of the truth.
        let yaw = |r: &crate::sim::SimRun| {
            r.events
                .iter()
                .filter_map(
                    |e| if let SensorEvent::Imu { yaw_rate_rad_s, .. } = e { Some(*yaw_rate_rad_s) } else { None },
                )
                .collect::<Vec<f64>>()
        };
        let (a, b) = (yaw(&exact), yaw(&real));
        assert!(
            b.len() < a.len() && b.len() as f64 > 0.97 * a.len() as f64,
            "1 % of the samples lost: {} of {}",
            b.len(),
            a.len()
        );
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!((mean(&b) - mean(&a) - 0.005).abs() < 0.002, "bias {}", mean(&b) - mean(&a));
        // Encoder angles on 4096 ticks a turn.
        let tick = std::f64::consts::TAU / 4096.0;
        for e in &real.events {
            if let SensorEvent::Encoders { left_rad, right_rad, .. } = e {
                for a in [left_rad, right_rad] {
                    assert!(((a / tick) - (a / tick).round()).abs() < 1e-6, "{a} is not a whole tick");
                }
            }
        }
        // Stamps off the 5 ms grid, still in time order.
        assert!(real.events.windows(2).all(|w| w[0].t_ns() <= w[1].t_ns()));
        assert!(real.events.iter().filter(|e| e.t_ns() % 5_000_000 != 0).count() > real.events.len() / 2);
        // Ground truth 50 ms late with a drifting error: it trails the robot.
        let gt: Vec<(i64, Pose2)> = real
            .events
            .iter()
            .filter_map(|e| if let SensorEvent::GroundTruth { t_ns, pose } = e { Some((*t_ns, *pose)) } else { None })
            .collect();
        let errors: Vec<f64> = real
            .truth_at_frames
            .iter()
            .filter_map(|(t, truth)| {
                gt.iter().min_by_key(|g| (g.0 - t).abs()).map(|g| (g.1.x - truth.x).hypot(g.1.y - truth.y))
            })
            .collect();
        let mean_error = mean(&errors);
        assert!(mean_error > 0.04 && mean_error < 0.15, "ground truth error {mean_error} m");
    }

    #[test]
    fn presets_are_named_and_invalid_values_name_their_field() {
        assert_eq!(Realism::preset("realistic"), Some(Realism::REALISTIC));
        assert!(Realism::preset("rough").is_none() && Realism::NONE.is_none() && !Realism::REALISTIC.is_none());
        Realism::REALISTIC.validate().unwrap();
        let bad = Realism { gyro_bias_walk_rad_s_sqrt_s: -1.0, ..Realism::REALISTIC };
        assert!(bad.validate().unwrap_err().to_string().contains("realism.gyro_bias_walk_rad_s_sqrt_s"));
        let params =
            SimParams { realism: Realism { ground_truth_drift_time_s: 0.0, ..Realism::NONE }, ..SimParams::default() };
        assert!(params.validate().unwrap_err().to_string().contains("ground_truth_drift_time_s"));
    }
}
