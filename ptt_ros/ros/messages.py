"""Registration results as ROS messages: stamps, poses, covariances, the odometry message of one step."""
import numpy as np
from nav_msgs.msg import Odometry
from scipy.spatial.transform import Rotation

from ptt_ros.uncertainty import step_covariance


def stamp_seconds(stamp):
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def set_pose(position, orientation, transform):
    """Write a (4, 4) rigid transform into a geometry_msgs Point/Vector3 and Quaternion."""
    position.x, position.y, position.z = (float(v) for v in transform[:3, 3])
    orientation.x, orientation.y, orientation.z, orientation.w = (
        float(v) for v in Rotation.from_matrix(transform[:3, :3]).as_quat())


def odometry_message(step, header, odom_frame, child, dt):
    """nav_msgs/Odometry of an odometry.OdometryStep: pose in odom_frame with its accumulated covariance
    (step.pose_covariance), twist over `dt` s (None: no twist) with the step's own covariance (uncertainty.py)."""
    odometry = Odometry()
    odometry.header.stamp = header.stamp
    odometry.header.frame_id = odom_frame
    odometry.child_frame_id = child
    set_pose(odometry.pose.pose.position, odometry.pose.pose.orientation, step.pose)
    odometry.pose.covariance = np.asarray(step.pose_covariance, dtype=np.float64).reshape(-1).tolist()
    if dt and dt > 0:
        confidence = 1.0 if step.result is None else step.result.confidence
        weak = None
        if step.result is not None and step.result.degenerate:
            weak = step.key_current[:3, :3].T @ step.result.weak_direction   # the keyframe's, in the scan's frame
        linear = step.relative[:3, 3] / dt
        angular = Rotation.from_matrix(step.relative[:3, :3]).as_rotvec() / dt
        twist = odometry.twist.twist
        twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in linear)
        twist.angular.x, twist.angular.y, twist.angular.z = (float(v) for v in angular)
        odometry.twist.covariance = (step_covariance(confidence, step.fallback, weak) / dt ** 2).reshape(-1).tolist()
    return odometry
