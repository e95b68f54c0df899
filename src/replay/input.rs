//! What the replay consumes: time-stamped inputs (IMU yaw rate, wheel
//! angles, odometry, ground truth, detections by class name, the camera's
//! calibration, camera image stamps, transforms), each from a topic with a [`Role`]. The reader (`io`)
//! produces them from a recording; the replay (`replay::Replay`) turns them
//! into motion between camera frames and frames of detections.

use crate::geometry::Pose2;

/// What semloc does with a channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    Imu,
    Encoders,
    Odometry,
    GroundTruth,
    Detections,
    CameraInfo,
    /// Transforms (`/tf` and `/tf_static`; every such topic is read).
    Tf,
    /// Camera images: only their stamps are read (a frame clock).
    Image,
}

impl Role {
    pub const ALL: [Role; 8] = [
        Role::Imu,
        Role::Encoders,
        Role::Odometry,
        Role::GroundTruth,
        Role::Detections,
        Role::CameraInfo,
        Role::Tf,
        Role::Image,
    ];

    /// Lower-case name used on the command line (`--imu-topic`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Role::Imu => "imu",
            Role::Encoders => "encoders",
            Role::Odometry => "odometry",
            Role::GroundTruth => "ground-truth",
            Role::Detections => "detections",
            Role::CameraInfo => "camera-info",
            Role::Tf => "tf",
            Role::Image => "image",
        }
    }
}

/// One detection as read, its class still a name (the model turns known
/// names into `ClassId`s; unknown ones are counted and left out).
#[derive(Clone, Debug, PartialEq)]
pub struct NamedDetection {
    pub class: String,
    pub score: f64,
    pub bearing_rad: f64,
    /// Range from the camera (m), when the detector gives one (3D boxes);
    /// kept for display, the model is bearing-only.
    pub range_m: Option<f64>,
    /// The 2D box in the image, `[centre u, centre v, width, height]` (pixels), when it has one (display only).
    pub bbox: Option<[f64; 4]>,
}

/// A pinhole camera for turning bearings into pixel columns and back:
/// `bearing = atan2(cx - u, fx)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub cx: f64,
    /// The vertical focal length and principal point (for drawing on the image; the model is bearing-only).
    pub fy: f64,
    pub cy: f64,
}

impl Camera {
    /// A 640 x 480 camera whose horizontal angle of view is `fov_rad`.
    pub fn with_fov(fov_rad: f64) -> Self {
        let cx = 320.0;
        let fx = cx / (0.5 * fov_rad).tan();
        Self { width: 640, height: 480, fx, cx, fy: fx, cy: 240.0 }
    }

    pub fn bearing_of_column(&self, u: f64) -> f64 {
        (self.cx - u).atan2(self.fx)
    }

    pub fn column_of_bearing(&self, bearing_rad: f64) -> f64 {
        self.cx - self.fx * bearing_rad.tan()
    }

    /// Map point `p` seen by this camera at `camera_pose` (map frame; the map is 2D, so on the camera's
    /// plane): `(column u, distance along the optical axis, range)`, with `u = cx - fx left / forward`
    /// (the inverse of [`Self::bearing_of_column`]); `None` behind the camera.
    pub fn column_of_point(&self, camera_pose: &Pose2, p: [f64; 2]) -> Option<(f64, f64, f64)> {
        let (dx, dy) = (p[0] - camera_pose.x, p[1] - camera_pose.y);
        let (s, c) = camera_pose.theta.sin_cos();
        let (forward, left) = (dx * c + dy * s, -dx * s + dy * c);
        (forward > 0.0).then(|| (self.cx - self.fx * left / forward, forward, dx.hypot(dy)))
    }

    /// The symmetric angle of view `2 alpha` that holds every column's
    /// bearing (the wider side when the principal point is off centre).
    pub fn fov_rad(&self) -> f64 {
        2.0 * self.bearing_of_column(0.0).abs().max(self.bearing_of_column(self.width as f64).abs())
    }
}

/// A camera image as the recording holds it: raw pixels (`sensor_msgs/Image`)
/// or an encoded file (`sensor_msgs/CompressedImage`), not decoded.
#[derive(Clone, Debug, PartialEq)]
pub enum Picture {
    Raw {
        width: u32,
        height: u32,
        /// ROS encoding name (`rgb8`, `bgr8`, `mono8`, `mono16`, `rgba8`, `bgra8`, `16UC1`, `32FC1`, ...).
        encoding: String,
        big_endian: bool,
        /// Bytes per row (at least `width` times the pixel size).
        step: u32,
        data: Vec<u8>,
    },
    Encoded {
        /// `format` of the message (`jpeg`, `png`, `rgb8; jpeg compressed bgr8`, ...).
        format: String,
        data: Vec<u8>,
    },
    /// An image that cannot be shown (an encoding semloc does not draw, or fewer bytes than its size
    /// needs), and why; the message still ticks the camera clock.
    Unshown(String),
}

/// One input of a recording, stamped (header stamp when the message has one).
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Imu {
        t_ns: i64,
        yaw_rate_rad_s: f64,
    },
    Encoders {
        t_ns: i64,
        left_rad: f64,
        right_rad: f64,
    },
    /// Pre-integrated wheel odometry (pose in the odometry frame).
    Odometry {
        t_ns: i64,
        pose: Pose2,
    },
    GroundTruth {
        t_ns: i64,
        pose: Pose2,
    },
    Detections {
        t_ns: i64,
        detections: Vec<NamedDetection>,
    },
    CameraInfo {
        t_ns: i64,
        camera: Camera,
    },
    /// A camera image was taken: its stamp (a frame clock), and its pixels
    /// when the reader was asked for them (`ReadOptions::pictures`).
    CameraImage {
        t_ns: i64,
        picture: Option<Box<Picture>>,
    },
    /// `child`'s pose in `parent` (`parent_from_child`), from `/tf` or,
    /// static (valid at all times), `/tf_static`.
    Transform {
        t_ns: i64,
        parent: String,
        child: String,
        transform: nalgebra::Isometry3<f64>,
        is_static: bool,
    },
}

impl Input {
    /// The role of the topic it came from.
    pub fn role(&self) -> Role {
        match self {
            Input::Imu { .. } => Role::Imu,
            Input::Encoders { .. } => Role::Encoders,
            Input::Odometry { .. } => Role::Odometry,
            Input::GroundTruth { .. } => Role::GroundTruth,
            Input::Detections { .. } => Role::Detections,
            Input::CameraInfo { .. } => Role::CameraInfo,
            Input::CameraImage { .. } => Role::Image,
            Input::Transform { .. } => Role::Tf,
        }
    }

    pub fn t_ns(&self) -> i64 {
        match self {
            Input::Imu { t_ns, .. }
            | Input::Encoders { t_ns, .. }
            | Input::Odometry { t_ns, .. }
            | Input::GroundTruth { t_ns, .. }
            | Input::Detections { t_ns, .. }
            | Input::CameraInfo { t_ns, .. }
            | Input::CameraImage { t_ns, .. }
            | Input::Transform { t_ns, .. } => *t_ns,
        }
    }
}
