"""Registration results as ROS messages: stamps, poses, covariances, the odometry message of one step."""
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry

from ptt_ros.geometry import quaternion, rotvec


def stamp_seconds(stamp):
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def set_pose(position, orientation, transform):
    """Write a (4, 4) rigid transform into a geometry_msgs Point/Vector3 and Quaternion."""
    position.x, position.y, position.z = (float(v) for v in transform[:3, 3])
    orientation.x, orientation.y, orientation.z, orientation.w = (
        float(v) for v in quaternion(transform[:3, :3]))


def odometry_message(step, header, odom_frame, child, dt):
    """nav_msgs/Odometry of an odometry.OdometryStep: pose in odom_frame with its accumulated covariance
    (step.pose_covariance), twist over `dt` s (None: no twist) with the step's own (step.step_covariance)."""
    odometry = Odometry()
    odometry.header.stamp = header.stamp
    odometry.header.frame_id = odom_frame
    odometry.child_frame_id = child
    set_pose(odometry.pose.pose.position, odometry.pose.pose.orientation, step.pose)
    odometry.pose.covariance = np.asarray(step.pose_covariance, dtype=np.float64).reshape(-1).tolist()
    if dt and dt > 0:
        linear = step.relative[:3, 3] / dt
        angular = rotvec(step.relative[:3, :3]) / dt
        twist = odometry.twist.twist
        twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in linear)
        twist.angular.x, twist.angular.y, twist.angular.z = (float(v) for v in angular)
        odometry.twist.covariance = (np.asarray(step.step_covariance) / dt ** 2).reshape(-1).tolist()
    return odometry


RECOVERY_TEXT = {'older_keyframe': 'to an older keyframe', 'global': "globally (the network's heading search) "
                                                                     'to a keyframe'}

UNANCHORED_TEXT = ('unanchored: registered after a fallback, not to the keyframes before it (the pose carries '
                   "the fallback's guess)")
CHAIN_KEPT_TEXT = '; the odometry goes on from this chain'   # the last such scan: the keyframes before are given up


def step_status(step, header) -> DiagnosticArray:
    """~/step_status of one odometry.OdometryStep, stamped like its scan: level OK (registered to the keyframe),
    WARN (recovered: an older keyframe or the global mode; or unanchored: a scan after a fallback that did not
    re-anchor on the keyframes before it, so its pose carries the fallback's guess, the last one saying that the
    odometry goes on from that chain) or ERROR (rejected; the pose is the constant-velocity fallback), the reason,
    and the step's confidence, keyframe and recovery."""
    status = DiagnosticStatus(name='register_node: step', hardware_id='register_node')
    result = step.result
    if step.fallback:
        status.level, status.message = DiagnosticStatus.ERROR, f'fallback: {result.reason or "rejected"}'
    elif not step.anchored:   # before 'recovered': a recovery onto the chain since the fallback is no re-anchor
        kept = CHAIN_KEPT_TEXT if step.chain_kept else ''
        status.level, status.message = DiagnosticStatus.WARN, UNANCHORED_TEXT + kept
    elif step.recovered:
        status.level, status.message = DiagnosticStatus.WARN, f'recovered {RECOVERY_TEXT[step.recovered]}'
    else:
        status.level, status.message = DiagnosticStatus.OK, 'registered' if result is not None else 'first scan'
    values = dict(confidence=f'{result.confidence:.4f}' if result is not None else '1.0', fallback=step.fallback,
                  recovered=step.recovered, anchored=step.anchored, chain_kept=step.chain_kept, keyframe=step.keyframe,
                  rejection=result.rejection if result else '')
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return DiagnosticArray(header=header, status=[status])
