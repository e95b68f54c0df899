"""Oracle for tests/e2e/third_party.rs: decodes an MCAP file with the reference
Python tooling (mcap 1.6.0, mcap-ros2-support 0.6.0) and prints, for every
message of a type semloc reads, one JSON line with the same flattening of
fields that the Rust test computes."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def stamp(h):
    return [h.stamp.sec, h.stamp.nanosec]


def v3(v):
    return [v.x, v.y, v.z]


def quat(q):
    return [q.x, q.y, q.z, q.w]


def pose(p):
    return v3(p.position) + quat(p.orientation)


def flatten(ty, m):
    if ty == "sensor_msgs/msg/Imu":
        return stamp(m.header) + quat(m.orientation) + v3(m.angular_velocity) + v3(m.linear_acceleration) + list(m.angular_velocity_covariance), [m.header.frame_id]
    if ty == "sensor_msgs/msg/JointState":
        return stamp(m.header) + list(m.position) + list(m.velocity) + list(m.effort), [m.header.frame_id] + list(m.name)
    if ty == "nav_msgs/msg/Odometry":
        return stamp(m.header) + pose(m.pose.pose) + list(m.pose.covariance) + v3(m.twist.twist.linear) + v3(m.twist.twist.angular), [m.header.frame_id, m.child_frame_id]
    if ty == "geometry_msgs/msg/PoseWithCovarianceStamped":
        return stamp(m.header) + pose(m.pose.pose) + list(m.pose.covariance), [m.header.frame_id]
    if ty == "sensor_msgs/msg/CameraInfo":
        return stamp(m.header) + [m.height, m.width] + list(m.d) + list(m.k) + list(m.p), [m.header.frame_id, m.distortion_model]
    if ty == "tf2_msgs/msg/TFMessage":
        vals, strs = [], []
        for t in m.transforms:
            vals += stamp(t.header) + v3(t.transform.translation) + quat(t.transform.rotation)
            strs += [t.header.frame_id, t.child_frame_id]
        return vals, strs
    if ty == "sensor_msgs/msg/Image":
        data = bytes(m.data)
        return stamp(m.header) + [m.height, m.width, m.is_bigendian, m.step, len(data), sum(data)], [m.header.frame_id, m.encoding]
    if ty == "sensor_msgs/msg/CompressedImage":
        data = bytes(m.data)
        return stamp(m.header) + [len(data), sum(data)], [m.header.frame_id, m.format]
    if ty == "vision_msgs/msg/Detection3DArray":
        vals = stamp(m.header)
        strs = [m.header.frame_id]
        for d in m.detections:
            vals += v3(d.bbox.center.position) + v3(d.bbox.size)
            for r in d.results:
                vals.append(r.hypothesis.score)
                strs.append(r.hypothesis.class_id)
        return vals, strs
    if ty == "vision_msgs/msg/Detection2DArray":
        vals = stamp(m.header)
        strs = [m.header.frame_id]
        for d in m.detections:
            vals += [d.bbox.center.position.x, d.bbox.center.position.y, d.bbox.size_x, d.bbox.size_y]
            for r in d.results:
                vals.append(r.hypothesis.score)
                strs.append(r.hypothesis.class_id)
        return vals, strs
    return None


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            ty = schema.name if "/msg/" in schema.name else schema.name.replace("/", "/msg/", 1)
            out = flatten(ty, decoded)
            if out is None:
                continue
            vals, strs = out
            print(json.dumps({"topic": channel.topic, "log_time": message.log_time, "type": ty, "values": [float(v) for v in vals], "strings": strs}))


if __name__ == "__main__":
    main(sys.argv[1])
