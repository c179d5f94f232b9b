"""4x4 poses <-> pose-carrying ROS messages (Odometry, PoseStamped, PoseWithCovarianceStamped, TransformStamped)."""
import numpy as np
from scipy.spatial.transform import Rotation

from ptt_ros.bag.pointcloud import make_header, stamp_to_ns

POSE_TYPES = (
    'nav_msgs/msg/Odometry',
    'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/PoseWithCovarianceStamped',
    'geometry_msgs/msg/TransformStamped',
)


def _matrix(translation, quaternion_xyzw):
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(quaternion_xyzw).as_matrix()
    pose[:3, 3] = translation
    return pose


def msg_to_pose(msg, msgtype):
    """A pose message -> (stamp_ns, (4, 4) float64 pose of the child/body frame in the header frame)."""
    if msgtype == 'geometry_msgs/msg/TransformStamped':
        t, q = msg.transform.translation, msg.transform.rotation
    else:
        pose = msg.pose.pose if msgtype in ('nav_msgs/msg/Odometry',
                                            'geometry_msgs/msg/PoseWithCovarianceStamped') else msg.pose
        t, q = pose.position, pose.orientation
    return stamp_to_ns(msg.header.stamp), _matrix([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])


def pose_to_odometry(pose, stamp_ns, frame_id, child_frame_id, typestore):
    """(4, 4) pose of `child_frame_id` in `frame_id` -> a rosbags nav_msgs/msg/Odometry (zero twist/covariance)."""
    types = typestore.types
    pose = np.asarray(pose, dtype=np.float64)
    qx, qy, qz, qw = Rotation.from_matrix(pose[:3, :3]).as_quat()
    geometry = types['geometry_msgs/msg/Pose'](
        position=types['geometry_msgs/msg/Point'](x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]),
        orientation=types['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw))
    vector3 = types['geometry_msgs/msg/Vector3']
    twist = types['geometry_msgs/msg/Twist'](linear=vector3(x=0.0, y=0.0, z=0.0),
                                             angular=vector3(x=0.0, y=0.0, z=0.0))
    return types['nav_msgs/msg/Odometry'](
        header=make_header(stamp_ns, frame_id, typestore), child_frame_id=child_frame_id,
        pose=types['geometry_msgs/msg/PoseWithCovariance'](pose=geometry, covariance=np.zeros(36)),
        twist=types['geometry_msgs/msg/TwistWithCovariance'](twist=twist, covariance=np.zeros(36)))
