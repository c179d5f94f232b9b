"""PointCloud2 messages of bags (rosbags types) <-> numpy (N, 4) x, y, z, intensity.

Decoding reuses the duck-typed reader of `ptt_ros.ros.pointcloud` (it imports no rclpy), so rosbags, mcap_ros2
and rclpy messages decode the same way; encoding builds rosbags messages for the bag writer.
"""
import numpy as np

from ptt_ros.errors import UserError
from ptt_ros.ros.pointcloud import FLOAT32, MalformedCloud, from_pointcloud2, pack


def cloud_to_xyzi(msg):
    """PointCloud2 -> (N, 4) float32 x, y, z, intensity (intensity 0 when the cloud has none; non-finite dropped)."""
    try:
        cloud = from_pointcloud2(msg, with_intensity=True)
    except MalformedCloud as err:
        raise UserError(f'unreadable PointCloud2 ({err.kind}): {err}') from None
    points = np.zeros((len(cloud.xyz), 4), dtype=np.float32)
    points[:, :3] = cloud.xyz
    if cloud.intensity is not None:
        points[:, 3] = cloud.intensity
    return points


def xyzi_to_cloud(points, stamp_ns, frame_id, typestore):
    """(N, 4) float points -> a rosbags sensor_msgs/msg/PointCloud2 (FLOAT32 x, y, z, intensity, little endian)."""
    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f'points must be (N, 4) x, y, z, intensity, got {points.shape}')
    names, point_step, data = pack(points[:, :3], intensity=points[:, 3])
    point_field = typestore.types['sensor_msgs/msg/PointField']
    fields = [point_field(name=n, offset=4 * i, datatype=FLOAT32, count=1) for i, n in enumerate(names)]
    return typestore.types['sensor_msgs/msg/PointCloud2'](
        header=make_header(stamp_ns, frame_id, typestore), height=1, width=len(points), fields=fields,
        is_bigendian=False, point_step=point_step, row_step=point_step * len(points),
        data=np.frombuffer(data, dtype=np.uint8), is_dense=bool(np.isfinite(points[:, :3]).all()))


def make_header(stamp_ns, frame_id, typestore):
    """A rosbags std_msgs/msg/Header for an integer nanosecond stamp."""
    types = typestore.types
    stamp = types['builtin_interfaces/msg/Time'](sec=int(stamp_ns) // 1_000_000_000,
                                                 nanosec=int(stamp_ns) % 1_000_000_000)
    return types['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)


def stamp_to_ns(stamp):
    """builtin_interfaces/Time (sec, nanosec) or ROS 1 time (sec, nsec) -> integer nanoseconds."""
    nanosec = getattr(stamp, 'nanosec', None)
    if nanosec is None:
        nanosec = getattr(stamp, 'nsec', 0)
    return int(stamp.sec) * 1_000_000_000 + int(nanosec)
