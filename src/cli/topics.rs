//! Per-role topic overrides shared by the subcommands that read recordings.

use std::collections::BTreeMap;

use semloc::replay::input::Role;

#[derive(Debug, Default, Clone, clap::Args)]
pub struct TopicArgs {
    /// Topic of the IMU (sensor_msgs/msg/Imu).
    #[arg(long)]
    pub imu_topic: Option<String>,
    /// Topic of the wheel encoders (sensor_msgs/msg/JointState).
    #[arg(long)]
    pub encoder_topic: Option<String>,
    /// Topic of pre-integrated wheel odometry (nav_msgs/msg/Odometry).
    #[arg(long)]
    pub odom_topic: Option<String>,
    /// Topic of the ground-truth (AMCL) pose (geometry_msgs/msg/PoseWithCovarianceStamped).
    #[arg(long)]
    pub ground_truth_topic: Option<String>,
    /// Topic of the detections (vision_msgs/msg/Detection2DArray).
    #[arg(long)]
    pub detections_topic: Option<String>,
    /// Topic of the camera calibration (sensor_msgs/msg/CameraInfo).
    #[arg(long)]
    pub camera_info_topic: Option<String>,
}

impl TopicArgs {
    /// The overrides given, by role.
    pub fn overrides(&self) -> BTreeMap<Role, String> {
        semloc::io::ros2::role_topics([
            &self.imu_topic,
            &self.encoder_topic,
            &self.odom_topic,
            &self.ground_truth_topic,
            &self.detections_topic,
            &self.camera_info_topic,
        ])
    }
}
