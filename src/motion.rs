//! Motion: differential-drive odometry from wheel encoders and an IMU's yaw
//! rate (paper Sec. V-A: "IMU and wheel encoders integrated with a
//! differential-drive model, plus Gaussian noise"), and the sampling motion
//! model of Probabilistic Robotics, Table 5.6 (`sample_motion_model_odometry`).
//!
//! [`OdometryIntegrator`] integrates the sensors at their own rates into a
//! pose in the odometry frame (dead reckoning, no noise): translation from
//! the encoders, rotation from the gyro when an IMU is present, else from the
//! encoders. Each encoder increment is a constant-curvature arc (exact for
//! constant wheel speeds). Between camera frames the filter takes the
//! relative motion [`RelativeMotion::between`] and [`OdometryNoise::sample`]
//! perturbs it once per particle, so the noise does not depend on sensor rates.

use crate::param::ParamError;
use rand::Rng;
use rand_distr::StandardNormal;

use crate::geometry::{Pose2, wrap_angle};
use crate::math;

/// Wheel geometry of a differential-drive robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiffDriveParams {
    /// Wheel radius, metres (semloc's simulated robot: 0.1 m).
    pub wheel_radius_m: f64,
    /// Distance between the wheels' contact points, metres (simulated robot: 0.5 m).
    pub track_width_m: f64,
}

impl Default for DiffDriveParams {
    fn default() -> Self {
        Self { wheel_radius_m: 0.1, track_width_m: 0.5 }
    }
}

impl DiffDriveParams {
    /// Rejects non-positive or non-finite geometry.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (name, v) in [("wheel_radius_m", self.wheel_radius_m), ("track_width_m", self.track_width_m)] {
            ParamError::check(v.is_finite() && v > 0.0, format!("motion.{name}"), v, "a length > 0 (metres)")?;
        }
        Ok(())
    }
}

/// A gyro older than this (0.5 s) no longer gives the heading: the encoders do.
pub const GYRO_TIMEOUT_NS: i64 = 500_000_000;

/// A sensor sample that cannot be integrated.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("non-finite {what} {value} at t = {t_ns} ns")]
pub struct InvalidSample {
    pub t_ns: i64,
    pub what: &'static str,
    pub value: f64,
}

/// Dead reckoning from encoders (cumulative wheel angles, radians) and an
/// optional gyro (yaw rate, rad/s), each at its own rate. Times are nanoseconds.
#[derive(Clone, Debug)]
pub struct OdometryIntegrator {
    params: DiffDriveParams,
    pose: Pose2,
    last_encoders: Option<(i64, f64, f64)>,
    /// Last gyro sample (time, yaw rate); once set, rotation comes from the gyro.
    last_gyro: Option<(i64, f64)>,
    /// Heading at the last encoder sample (for the arc's chord direction).
    heading_at_encoders: f64,
}

impl OdometryIntegrator {
    pub fn new(params: DiffDriveParams) -> Self {
        Self { params, pose: Pose2::default(), last_encoders: None, last_gyro: None, heading_at_encoders: 0.0 }
    }

    /// The dead-reckoned pose in the odometry frame (starts at the origin).
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// A gyro sample: the heading integrates the previous rate over the gap
    /// (zero-order hold). Samples out of time order are ignored; a
    /// non-finite rate is rejected.
    pub fn push_imu(&mut self, t_ns: i64, yaw_rate_rad_s: f64) -> Result<(), InvalidSample> {
        if !yaw_rate_rad_s.is_finite() {
            return Err(InvalidSample { t_ns, what: "yaw rate", value: yaw_rate_rad_s });
        }
        if let Some((t0, w0)) = self.last_gyro {
            if t_ns < t0 {
                return Ok(());
            }
            if t_ns - t0 <= GYRO_TIMEOUT_NS {
                self.pose.theta = wrap_angle(self.pose.theta + w0 * (t_ns - t0) as f64 * 1e-9);
            }
        } else {
            self.heading_at_encoders = self.pose.theta;
        }
        self.last_gyro = Some((t_ns, yaw_rate_rad_s));
        Ok(())
    }

    /// Heading at time `t` from the gyro, extrapolating its last rate; `None`
    /// without a gyro or when its last sample is older than [`GYRO_TIMEOUT_NS`]
    /// (then the encoders give the rotation).
    fn gyro_heading(&self, t_ns: i64) -> Option<f64> {
        let (t0, w0) = self.last_gyro?;
        let gap = (t_ns - t0).max(0);
        (gap <= GYRO_TIMEOUT_NS).then_some(self.pose.theta + w0 * gap as f64 * 1e-9)
    }

    /// An encoder sample: cumulative left and right wheel angles (radians).
    /// Samples out of time order are ignored; non-finite angles are rejected.
    pub fn push_encoders(&mut self, t_ns: i64, left_rad: f64, right_rad: f64) -> Result<(), InvalidSample> {
        for (what, value) in [("left wheel angle", left_rad), ("right wheel angle", right_rad)] {
            if !value.is_finite() {
                return Err(InvalidSample { t_ns, what, value });
            }
        }
        let Some((t0, l0, r0)) = self.last_encoders else {
            self.last_encoders = Some((t_ns, left_rad, right_rad));
            self.heading_at_encoders = self.pose.theta;
            return Ok(());
        };
        if t_ns < t0 {
            return Ok(());
        }
        let r = self.params.wheel_radius_m;
        let (dl, dr) = ((left_rad - l0) * r, (right_rad - r0) * r);
        let ds = 0.5 * (dl + dr);
        let heading_now = match self.gyro_heading(t_ns) {
            Some(h) => h,
            None => {
                self.pose.theta = wrap_angle(self.pose.theta + (dr - dl) / self.params.track_width_m);
                self.pose.theta
            }
        };
        let dtheta = wrap_angle(heading_now - self.heading_at_encoders);
        let (dx, dy) = arc(ds, self.heading_at_encoders, dtheta);
        self.pose.x += dx;
        self.pose.y += dy;
        self.heading_at_encoders = heading_now;
        self.last_encoders = Some((t_ns, left_rad, right_rad));
        Ok(())
    }

    /// Pre-integrated wheel odometry (e.g. `nav_msgs/Odometry`): adopt its pose.
    pub fn set_pose(&mut self, pose: Pose2) {
        self.pose = pose;
        self.heading_at_encoders = pose.theta;
    }
}

/// Dead reckoning cut at camera frames: feed sensor samples, then
/// [`FrameOdometry::take_frame`] at each camera frame returns the motion
/// since the previous one (Algorithm 1's control input `u`).
#[derive(Clone, Debug)]
pub struct FrameOdometry {
    pub integrator: OdometryIntegrator,
    at_last_frame: Pose2,
}

impl FrameOdometry {
    pub fn new(params: DiffDriveParams) -> Self {
        Self { integrator: OdometryIntegrator::new(params), at_last_frame: Pose2::default() }
    }

    /// The motion since the last call (or since the start).
    pub fn take_frame(&mut self) -> RelativeMotion {
        let now = self.integrator.pose();
        let m = RelativeMotion::between(&self.at_last_frame, &now);
        self.at_last_frame = now;
        m
    }
}

/// Displacement along a constant-curvature arc of length `ds` that starts at
/// `heading` and turns by `dtheta`: the chord, `ds * sinc(dtheta / 2)`, along
/// the mean heading.
fn arc(ds: f64, heading: f64, dtheta: f64) -> (f64, f64) {
    let half = 0.5 * dtheta;
    let chord = if half.abs() < 1e-9 { ds } else { ds * math::sin_cos(half).0 / half };
    let (sin, cos) = math::sin_cos(heading + half);
    (chord * cos, chord * sin)
}

/// Below this translation (1 cm) `rot1` is taken as 0.
pub const MIN_TRANSLATION_FOR_ROT1_M: f64 = 0.01;

/// Motion between two odometry poses, decomposed as in Probabilistic
/// Robotics Table 5.6: rotate `rot1`, translate `trans`, rotate `rot2`.
/// Backward motion has a negative `trans` (so reversing is not a half turn).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RelativeMotion {
    pub rot1: f64,
    pub trans: f64,
    pub rot2: f64,
}

impl RelativeMotion {
    /// The motion taking odometry pose `from` to `to`.
    pub fn between(from: &Pose2, to: &Pose2) -> Self {
        let (dx, dy) = (to.x - from.x, to.y - from.y);
        let dtheta = wrap_angle(to.theta - from.theta);
        let mut trans = (dx * dx + dy * dy).sqrt();
        if trans < MIN_TRANSLATION_FOR_ROT1_M {
            // Turning in place: the direction of a millimetre of slip is
            // meaningless, so all rotation goes into rot2 (as nav2_amcl does).
            let (sin, cos) = math::sin_cos(from.theta);
            let along = dx * cos + dy * sin;
            return Self { rot1: 0.0, trans: if along < 0.0 { -trans } else { trans }, rot2: dtheta };
        }
        let mut rot1 = wrap_angle(math::atan2(dy, dx) - from.theta);
        if rot1.abs() > std::f64::consts::FRAC_PI_2 {
            rot1 = wrap_angle(rot1 + std::f64::consts::PI);
            trans = -trans;
        }
        Self { rot1, trans, rot2: wrap_angle(dtheta - rot1) }
    }

    /// Applies the motion to a pose (in the pose's own frame).
    pub fn apply(&self, pose: &Pose2) -> Pose2 {
        let (sin, cos) = math::sin_cos(pose.theta + self.rot1);
        Pose2::new(pose.x + self.trans * cos, pose.y + self.trans * sin, wrap_angle(pose.theta + self.rot1 + self.rot2))
    }
}

/// Noise of the odometry motion model, Probabilistic Robotics Table 5.6:
/// variances `alpha1 rot1^2 + alpha2 trans^2` (rotations) and
/// `alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)` (translation), plus small
/// floors (beyond the book) so a standing robot's cloud does not collapse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometryNoise {
    /// Rotation noise from rotation (rad^2 / rad^2). Default 0.02: a gyro-aided
    /// heading (nav2_amcl's 0.2 is for wheel-only odometry). Chosen with the
    /// replay of the hallway (seeds 1-3, 20K particles) and Fig. 4 (seeds 1, 3,
    /// 7 at 5K) recordings from a global start: 0.03 tracks worse (hallway
    /// 0.13-0.21 m after convergence, with a divergence in seed 3, against
    /// 0.11-0.15 m); 0.01 tracks a little better but a 5K global start on
    /// Fig. 4 converges late or not at all.
    pub alpha1: f64,
    /// Rotation noise from translation (rad^2 / m^2). Default 0.01.
    pub alpha2: f64,
    /// Translation noise from translation (m^2 / m^2). Default 0.02.
    pub alpha3: f64,
    /// Translation noise from rotation (m^2 / rad^2). Default 0.01.
    pub alpha4: f64,
    /// Standard deviation added to the translation every frame, metres. Default 0.02.
    pub translation_floor_m: f64,
    /// Standard deviation added to each rotation every frame, radians. Default 0.01.
    pub rotation_floor_rad: f64,
}

impl Default for OdometryNoise {
    fn default() -> Self {
        Self {
            alpha1: 0.02,
            alpha2: 0.01,
            alpha3: 0.02,
            alpha4: 0.01,
            translation_floor_m: 0.02,
            rotation_floor_rad: 0.01,
        }
    }
}

impl OdometryNoise {
    /// No noise at all: `sample` returns the motion unchanged.
    pub const ZERO: Self =
        Self { alpha1: 0.0, alpha2: 0.0, alpha3: 0.0, alpha4: 0.0, translation_floor_m: 0.0, rotation_floor_rad: 0.0 };

    pub fn validate(&self) -> Result<(), ParamError> {
        let fields = [
            ("alpha1", self.alpha1),
            ("alpha2", self.alpha2),
            ("alpha3", self.alpha3),
            ("alpha4", self.alpha4),
            ("translation_floor_m", self.translation_floor_m),
            ("rotation_floor_rad", self.rotation_floor_rad),
        ];
        for (name, v) in fields {
            ParamError::check(v.is_finite() && v >= 0.0, format!("motion noise {name}"), v, "a finite value >= 0")?;
        }
        Ok(())
    }

    /// Standard deviations of (rot1, trans, rot2) for a motion.
    pub fn sigmas(&self, m: &RelativeMotion) -> [f64; 3] {
        let (r1, t, r2) = (m.rot1 * m.rot1, m.trans * m.trans, m.rot2 * m.rot2);
        let fr = self.rotation_floor_rad * self.rotation_floor_rad;
        let ft = self.translation_floor_m * self.translation_floor_m;
        [
            (self.alpha1 * r1 + self.alpha2 * t + fr).sqrt(),
            (self.alpha3 * t + self.alpha4 * (r1 + r2) + ft).sqrt(),
            (self.alpha1 * r2 + self.alpha2 * t + fr).sqrt(),
        ]
    }

    /// One noisy version of `m` (Table 5.6, lines 5-7).
    pub fn sample<R: Rng + ?Sized>(&self, m: &RelativeMotion, rng: &mut R) -> RelativeMotion {
        Self::sample_with_sigmas(m, self.sigmas(m), rng)
    }

    /// As [`Self::sample`] with the standard deviations of [`Self::sigmas`]
    /// computed once (they depend only on the motion, not on the particle).
    pub fn sample_with_sigmas<R: Rng + ?Sized>(
        m: &RelativeMotion,
        [s1, st, s2]: [f64; 3],
        rng: &mut R,
    ) -> RelativeMotion {
        let mut n = || -> f64 { rng.sample(StandardNormal) };
        RelativeMotion { rot1: m.rot1 + s1 * n(), trans: m.trans + st * n(), rot2: m.rot2 + s2 * n() }
    }
}

/// Noise on the distance travelled and the heading change of each frame's
/// motion, standard deviations linear in them: `distance_fraction |trans| +
/// distance_floor_m` and `heading_fraction |rot1 + rot2| + heading_floor_rad`
/// (added to `rot2`; the direction of travel `rot1` is kept). The shape of
/// the plain reference implementation of the paper (issue "sim-to-real"):
/// 5 % + 2 cm and 5 % + 1 deg per frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DistanceHeadingNoise {
    pub distance_fraction: f64,
    pub distance_floor_m: f64,
    pub heading_fraction: f64,
    pub heading_floor_rad: f64,
}

impl DistanceHeadingNoise {
    /// The plain reference's values: 5 % + 2 cm, 5 % + 1 deg.
    pub const REFERENCE: Self = Self {
        distance_fraction: 0.05,
        distance_floor_m: 0.02,
        heading_fraction: 0.05,
        heading_floor_rad: 0.017_453_292_519_943_295,
    };
}

/// The motion model's noise: Probabilistic Robotics Table 5.6 (semloc's
/// default) or noise on distance and heading per frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotionNoise {
    RotTransRot(OdometryNoise),
    DistanceHeading(DistanceHeadingNoise),
}

impl Default for MotionNoise {
    fn default() -> Self {
        Self::RotTransRot(OdometryNoise::default())
    }
}

impl From<OdometryNoise> for MotionNoise {
    fn from(n: OdometryNoise) -> Self {
        Self::RotTransRot(n)
    }
}

impl MotionNoise {
    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Self::RotTransRot(n) => n.validate(),
            Self::DistanceHeading(n) => {
                let fields = [
                    ("distance_fraction", n.distance_fraction),
                    ("distance_floor_m", n.distance_floor_m),
                    ("heading_fraction", n.heading_fraction),
                    ("heading_floor_rad", n.heading_floor_rad),
                ];
                for (name, v) in fields {
                    ParamError::check(
                        v.is_finite() && v >= 0.0,
                        format!("motion noise {name}"),
                        v,
                        "a finite value >= 0",
                    )?;
                }
                Ok(())
            }
        }
    }

    /// Standard deviations of (rot1, trans, rot2) for a motion (for
    /// [`OdometryNoise::sample_with_sigmas`]).
    pub fn sigmas(&self, m: &RelativeMotion) -> [f64; 3] {
        match self {
            Self::RotTransRot(n) => n.sigmas(m),
            Self::DistanceHeading(n) => [
                0.0,
                n.distance_fraction * m.trans.abs() + n.distance_floor_m,
                n.heading_fraction * wrap_angle(m.rot1 + m.rot2).abs() + n.heading_floor_rad,
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use std::f64::consts::PI;

    /// Drives the integrator with constant wheel speeds (rad/s) for `secs`.
    fn drive(odo: &mut OdometryIntegrator, t0: i64, wl: f64, wr: f64, secs: f64, hz: f64, gyro: Option<f64>) -> i64 {
        let steps = (secs * hz).round() as i64;
        let dt = (1e9 / hz) as i64;
        let (l0, r0) = odo.last_encoders.map_or((0.0, 0.0), |(_, l, r)| (l, r));
        for k in 0..=steps {
            let t = t0 + k * dt;
            if let Some(w) = gyro {
                odo.push_imu(t, w).unwrap();
            }
            let s = (k * dt) as f64 * 1e-9;
            odo.push_encoders(t, l0 + wl * s, r0 + wr * s).unwrap();
        }
        t0 + steps * dt
    }

    #[test]
    fn zero_noise_reproduces_differential_drive_kinematics() {
        let p = DiffDriveParams::default();
        // Straight line: 2 rad/s on both wheels = 0.2 m/s for 5 s = 1 m.
        let mut odo = OdometryIntegrator::new(p);
        drive(&mut odo, 0, 2.0, 2.0, 5.0, 40.0, None);
        let q = odo.pose();
        assert!((q.x - 1.0).abs() < 1e-9 && q.y.abs() < 1e-12 && q.theta.abs() < 1e-12, "{q:?}");
        // Pure rotation: wheels opposite, omega = r (wr - wl) / b = 0.1 * 2 / 0.5 = 0.4 rad/s for 2 s.
        let mut odo = OdometryIntegrator::new(p);
        drive(&mut odo, 0, -1.0, 1.0, 2.0, 40.0, None);
        let q = odo.pose();
        assert!(q.x.abs() < 1e-12 && q.y.abs() < 1e-12 && (q.theta - 0.8).abs() < 1e-9, "{q:?}");
        // Arc: v = 0.15 m/s, omega = 0.2 rad/s -> radius 0.75 m; after pi/2 of turn: (0.75, 0.75).
        let (v, w) = (0.15, 0.2);
        let (wl, wr) =
            ((v - w * p.track_width_m / 2.0) / p.wheel_radius_m, (v + w * p.track_width_m / 2.0) / p.wheel_radius_m);
        for gyro in [None, Some(w)] {
            let mut odo = OdometryIntegrator::new(p);
            let t_end = drive(&mut odo, 0, wl, wr, (PI / 2.0) / w, 40.0, gyro);
            let turned = w * t_end as f64 * 1e-9; // the drive stops on a whole sample, near pi/2
            let radius = v / w;
            let q = odo.pose();
            let tol = 1e-9;
            assert!((turned - PI / 2.0).abs() < 0.01);
            assert!(
                (q.x - radius * turned.sin()).abs() < tol
                    && (q.y - radius * (1.0 - turned.cos())).abs() < tol
                    && (q.theta - turned).abs() < tol,
                "gyro {gyro:?}: {q:?}"
            );
        }
    }

    #[test]
    fn gyro_overrides_encoder_rotation() {
        // Wheels say straight, the gyro says turning (slipping wheels): rotation follows the gyro.
        let mut odo = OdometryIntegrator::new(DiffDriveParams::default());
        drive(&mut odo, 0, 0.0, 0.0, 2.0, 100.0, Some(0.3));
        assert!((odo.pose().theta - 0.6).abs() < 1e-9);
    }

    #[test]
    fn relative_motion_round_trips_and_handles_reversing() {
        let a = Pose2::new(1.0, 2.0, 0.7);
        for b in [Pose2::new(1.5, 2.6, 1.1), Pose2::new(0.5, 1.4, 0.6), Pose2::new(1.0, 2.0, -2.0)] {
            let m = RelativeMotion::between(&a, &b);
            let c = m.apply(&a);
            assert!(
                (c.x - b.x).abs() < 1e-12 && (c.y - b.y).abs() < 1e-12 && wrap_angle(c.theta - b.theta).abs() < 1e-12
            );
        }
        // Backing up 0.5 m: a negative translation, not a half turn.
        let back = RelativeMotion::between(&a, &Pose2::new(1.0 - 0.5 * 0.7f64.cos(), 2.0 - 0.5 * 0.7f64.sin(), 0.7));
        assert!((back.trans + 0.5).abs() < 1e-12 && back.rot1.abs() < 1e-12 && back.rot2.abs() < 1e-12);
        // The same motion in another start frame gives the same decomposition.
        let m = RelativeMotion::between(&a, &Pose2::new(1.5, 2.6, 1.1));
        let shifted = m.apply(&Pose2::new(-3.0, 4.0, 2.0));
        let m2 = RelativeMotion::between(&Pose2::new(-3.0, 4.0, 2.0), &shifted);
        assert!((m.rot1 - m2.rot1).abs() < 1e-12 && (m.trans - m2.trans).abs() < 1e-12);
    }

    #[test]
    fn non_finite_samples_are_rejected_and_a_silent_gyro_times_out() {
        let mut odo = OdometryIntegrator::new(DiffDriveParams::default());
        assert!(odo.push_imu(0, f64::NAN).is_err());
        assert!(odo.push_encoders(0, f64::INFINITY, 0.0).unwrap_err().to_string().contains("left wheel angle"));
        // A gyro that reported "not turning" once and went silent: it is
        // trusted for 0.5 s, then the encoders turn the robot (0.4 rad/s for the last 1.5 s).
        odo.push_imu(0, 0.0).unwrap();
        drive(&mut odo, 0, -1.0, 1.0, 2.0, 40.0, None);
        assert!((odo.pose().theta - 0.6).abs() < 0.02, "{}", odo.pose().theta);
    }

    #[test]
    fn turning_in_place_puts_the_rotation_in_rot2() {
        let a = Pose2::new(0.0, 0.0, 0.5);
        let m = RelativeMotion::between(&a, &Pose2::new(0.002, -0.001, 1.5));
        assert_eq!(m.rot1, 0.0);
        assert!((m.rot2 - 1.0).abs() < 1e-12 && m.trans.abs() < 0.003);
    }

    #[test]
    fn noise_sigmas_are_table_5_6() {
        let noise = OdometryNoise::default();
        let m = RelativeMotion { rot1: 0.3, trans: 0.8, rot2: -0.2 };
        let [s1, st, s2] = noise.sigmas(&m);
        // alpha1 rot1^2 + alpha2 trans^2 + floor^2, etc., with the documented defaults.
        assert!((s1 * s1 - (0.02 * 0.09 + 0.01 * 0.64 + 1e-4)).abs() < 1e-15);
        assert!((st * st - (0.02 * 0.64 + 0.01 * (0.09 + 0.04) + 4e-4)).abs() < 1e-15);
        assert!((s2 * s2 - (0.02 * 0.04 + 0.01 * 0.64 + 1e-4)).abs() < 1e-15);
    }

    #[test]
    fn noise_has_the_documented_mean_and_variance() {
        let noise = OdometryNoise::default();
        let m = RelativeMotion { rot1: 0.3, trans: 0.8, rot2: -0.2 };
        let sig = noise.sigmas(&m);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        let n = 200_000;
        let samples: Vec<RelativeMotion> = (0..n).map(|_| noise.sample(&m, &mut rng)).collect();
        let comps: [fn(&RelativeMotion) -> f64; 3] = [|s| s.rot1, |s| s.trans, |s| s.rot2];
        for (k, (get, truth)) in comps.iter().zip([m.rot1, m.trans, m.rot2]).enumerate() {
            let mean = samples.iter().map(get).sum::<f64>() / n as f64;
            let var = samples.iter().map(|s| (get(s) - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            // Standard error of the mean is sigma / sqrt(n); of the variance about sigma^2 sqrt(2 / n).
            assert!((mean - truth).abs() < 5.0 * sig[k] / (n as f64).sqrt(), "component {k}: mean {mean} vs {truth}");
            assert!(
                (var / (sig[k] * sig[k]) - 1.0).abs() < 5.0 * (2.0 / n as f64).sqrt(),
                "component {k}: variance {var} vs {}",
                sig[k] * sig[k]
            );
        }
        assert_eq!(OdometryNoise::ZERO.sample(&m, &mut rng), m);
        assert!(OdometryNoise { alpha1: -1.0, ..noise }.validate().is_err());
    }

    #[test]
    fn distance_heading_noise_keeps_the_direction_of_travel() {
        let n = MotionNoise::DistanceHeading(DistanceHeadingNoise::REFERENCE);
        let m = RelativeMotion { rot1: 0.1, trans: 0.5, rot2: 0.2 };
        let [s1, st, s2] = n.sigmas(&m);
        assert_eq!(s1, 0.0);
        assert!((st - (0.05 * 0.5 + 0.02)).abs() < 1e-15);
        assert!((s2 - (0.05 * 0.3 + 1f64.to_radians())).abs() < 1e-15);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let moved = OdometryNoise::sample_with_sigmas(&m, n.sigmas(&m), &mut rng);
        assert_eq!(moved.rot1, m.rot1);
        assert!(moved.trans != m.trans && moved.rot2 != m.rot2);
        assert!(
            MotionNoise::DistanceHeading(DistanceHeadingNoise {
                heading_floor_rad: f64::NAN,
                ..DistanceHeadingNoise::REFERENCE
            })
            .validate()
            .is_err()
        );
        assert_eq!(MotionNoise::default(), MotionNoise::RotTransRot(OdometryNoise::default()));
    }
}
