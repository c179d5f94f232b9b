"""Registration results as ROS messages: stamps, poses, covariances, the odometry message of one step."""
import numpy as np
from nav_msgs.msg import Odometry
from scipy.spatial.transform import Rotation

DEGENERATE_SIGMA = 2.0   # m: standard deviation of a step along the weak direction of a degenerate target


def stamp_seconds(stamp):
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def covariance(confidence, fallback, scale=1.0, weak=None):
    """Row-major 6x6 (x, y, z, rot x, rot y, rot z) covariance of one registration step.

    Standard deviations grow from 1 cm / 0.06 deg at confidence 1 to 0.5 m / 3 deg at confidence 0; a fallback
    step counts as confidence 0. weak, optional (3,) unit vector in the covariance's frame: the registration could
    not observe a shift along it (RegistrationResult.degenerate), which adds DEGENERATE_SIGMA along it, so that a
    fusing filter takes that axis from its other sources. `scale` multiplies the variances (1 / dt^2 for twists).
    """
    c = 0.0 if fallback else float(np.clip(confidence, 0.0, 1.0))
    sigma_t, sigma_r = 0.01 + 0.49 * (1.0 - c), 0.001 + 0.05 * (1.0 - c)
    matrix = np.diag(np.array([sigma_t] * 3 + [sigma_r] * 3) ** 2)
    if weak is not None:
        u = np.asarray(weak, dtype=np.float64)
        matrix[:3, :3] += DEGENERATE_SIGMA ** 2 * np.outer(u, u) / max(float(u @ u), 1e-12)
    return (matrix * scale).reshape(-1).tolist()


def set_pose(position, orientation, transform):
    """Write a (4, 4) rigid transform into a geometry_msgs Point/Vector3 and Quaternion."""
    position.x, position.y, position.z = (float(v) for v in transform[:3, 3])
    orientation.x, orientation.y, orientation.z, orientation.w = (
        float(v) for v in Rotation.from_matrix(transform[:3, :3]).as_quat())


def odometry_message(step, header, odom_frame, child, dt):
    """nav_msgs/Odometry of an odometry.OdometryStep: pose in odom_frame, twist over `dt` s (None: no twist), with
    covariances from the step's confidence and, for a degenerate target, its weak direction."""
    odometry = Odometry()
    odometry.header.stamp = header.stamp
    odometry.header.frame_id = odom_frame
    odometry.child_frame_id = child
    set_pose(odometry.pose.pose.position, odometry.pose.pose.orientation, step.pose)
    confidence = 1.0 if step.result is None else step.result.confidence
    weak_odom = weak_child = None
    if step.result is not None and step.result.degenerate:
        # weak_direction is in the keyframe's frame: the pose covariance is the odom frame's, the twist's the
        # current scan's
        key_current = step.key_current[:3, :3]
        weak_odom = step.pose[:3, :3] @ key_current.T @ step.result.weak_direction
        weak_child = key_current.T @ step.result.weak_direction
    odometry.pose.covariance = covariance(confidence, step.fallback, weak=weak_odom)
    if dt and dt > 0:
        linear = step.relative[:3, 3] / dt
        angular = Rotation.from_matrix(step.relative[:3, :3]).as_rotvec() / dt
        twist = odometry.twist.twist
        twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in linear)
        twist.angular.x, twist.angular.y, twist.angular.z = (float(v) for v in angular)
        odometry.twist.covariance = covariance(confidence, step.fallback, scale=1.0 / dt ** 2, weak=weak_child)
    return odometry
