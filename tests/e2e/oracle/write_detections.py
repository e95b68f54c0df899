"""Writes a ROS 2 MCAP with vision_msgs/msg/Detection2DArray messages using
the reference writer (mcap-ros2-support 0.6.0), for tests/e2e/third_party.rs."""
import sys

from mcap_ros2.writer import Writer

HEADER = """builtin_interfaces/Time stamp
string frame_id"""

SCHEMA = """std_msgs/Header header
Detection2D[] detections
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: vision_msgs/Detection2D
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
================================================================================
MSG: vision_msgs/ObjectHypothesisWithPose
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
================================================================================
MSG: vision_msgs/ObjectHypothesis
string class_id
float64 score
================================================================================
MSG: geometry_msgs/PoseWithCovariance
Pose pose
float64[36] covariance
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
================================================================================
MSG: vision_msgs/BoundingBox2D
vision_msgs/Pose2D center
float64 size_x
float64 size_y
================================================================================
MSG: vision_msgs/Pose2D
vision_msgs/Point2D position
float64 theta
================================================================================
MSG: vision_msgs/Point2D
float64 x
float64 y
"""


def detection(k, j):
    pose = {"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, "covariance": [0.0] * 36}
    return {
        "header": {"stamp": {"sec": 100 + k, "nanosec": 5000 * j}, "frame_id": "camera"},
        "results": [
            {"hypothesis": {"class_id": ["door", "chair"][(k + j) % 2], "score": 0.25 + 0.1 * j}, "pose": pose},
            {"hypothesis": {"class_id": "chair", "score": 0.125}, "pose": pose},
        ][: 1 + (j % 2)],
        "bbox": {"center": {"position": {"x": 100.5 + 37 * j + k, "y": 240.0}, "theta": 0.0}, "size_x": 40.0, "size_y": 80.0},
        "id": f"d{k}-{j}",
    }


def main(path):
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("vision_msgs/msg/Detection2DArray", SCHEMA)
        for k in range(5):
            msg = {"header": {"stamp": {"sec": 100 + k, "nanosec": 0}, "frame_id": "camera"}, "detections": [detection(k, j) for j in range(k % 4)]}
            w.write_message("/detections", schema, msg, log_time=(100 + k) * 10**9, publish_time=(100 + k) * 10**9)
        w.finish()


if __name__ == "__main__":
    main(sys.argv[1])
