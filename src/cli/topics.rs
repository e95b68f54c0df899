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
    /// Topic of the ground-truth (AMCL) pose (geometry_msgs/msg/PoseWithCovarianceStamped, or a
    /// nav_msgs/msg/Odometry of a simulator's ground truth or motion capture).
    #[arg(long)]
    pub ground_truth_topic: Option<String>,
    /// Topic of the detections (vision_msgs/msg/Detection2DArray or Detection3DArray).
    #[arg(long)]
    pub detections_topic: Option<String>,
    /// Topic of the camera calibration (sensor_msgs/msg/CameraInfo).
    #[arg(long)]
    pub camera_info_topic: Option<String>,
    /// Topic of the camera images (sensor_msgs/msg/Image; only their stamps are read, as a frame clock).
    #[arg(long)]
    pub image_topic: Option<String>,
}

impl TopicArgs {
    /// The overrides given, by role.
    pub fn overrides(&self) -> BTreeMap<Role, String> {
        semloc::io::ros2::role_topics(&[
            (Role::Imu, &self.imu_topic),
            (Role::Encoders, &self.encoder_topic),
            (Role::Odometry, &self.odom_topic),
            (Role::GroundTruth, &self.ground_truth_topic),
            (Role::Detections, &self.detections_topic),
            (Role::CameraInfo, &self.camera_info_topic),
            (Role::Image, &self.image_topic),
        ])
    }
}
