"""Scan-to-keyframe LiDAR odometry on top of a `Registrar`: each scan is prepared once and reused as target.

Poses are `world <- current` (4, 4) float64, the first scan being the world frame. A registration the quality
gates reject is replaced by a constant-velocity prediction refined by GICP, and the step is flagged `fallback`.
In a degenerate scene (a corridor) the translation along the unobservable direction keeps the constant-velocity
prediction (`hold_degenerate`), and the step is flagged `held`.
"""
import math
from dataclasses import dataclass

import numpy as np

from ptt_ros.geometry import motion_size, scale_motion, shift_along_from
from ptt_ros.registrar.scan import PreparedScan
from ptt_ros.uncertainty import chain_covariance, step_covariance


@dataclass
class OdometryStep:
    """One scan's outcome.

    pose: (4, 4) float64 world <- current scan. relative: (4, 4) float64 previous scan <- current scan.
    result: the RegistrationResult against the keyframe (None for the first scan after a reset).
    fallback: the pose came from the constant-velocity prediction refined by GICP, not from the network.
    keyframe: this scan became the keyframe later scans register to.
    key_current: (4, 4) float64 the pose of the scan in the frame of the keyframe it registered to (the result's
    target), after any fallback.
    """
    pose: np.ndarray
    relative: np.ndarray
    result: object
    fallback: bool
    keyframe: bool
    stamp: float
    key_current: np.ndarray = None
    held: bool = False   # a degenerate step: the translation along the weak direction is the constant-velocity guess
    pose_covariance: np.ndarray = None   # (6, 6) of `pose`, world frame (uncertainty.py): the keyframe's, grown by
    #                                      this step's, which widens as the confidence falls


KEYFRAME_DISTANCE = 1.0              # m
KEYFRAME_ANGLE = math.radians(10.0)  # rad


class ScanOdometry:
    """Register each new scan to the last keyframe and chain the poses.

    keyframe_distance (m) / keyframe_angle (rad): the current scan becomes the keyframe once it is that far from
    the keyframe; 0 and 0 make every scan a keyframe (scan-to-scan odometry). A fallback step also becomes the
    keyframe, since the old one no longer registers.
    hold_degenerate: a step whose keyframe is degenerate (RegistrationResult.degenerate: a corridor) takes its
    translation along the weak direction from the constant-velocity guess, i.e. keeps the speed from before the
    corridor; only once a step since the reset has registered to a target that was not degenerate.
    """

    def __init__(self, registrar, keyframe_distance=KEYFRAME_DISTANCE, keyframe_angle=KEYFRAME_ANGLE,
                 hold_degenerate=True):
        if keyframe_distance < 0 or keyframe_angle < 0:
            raise ValueError('keyframe_distance and keyframe_angle must be >= 0')
        self.registrar = registrar
        self.keyframe_distance = float(keyframe_distance)
        self.keyframe_angle = float(keyframe_angle)
        self.hold_degenerate = bool(hold_degenerate)
        self._version = 0              # changes with every add() and reset(): tells a stale prior() apart
        self.reset()

    def reset(self):
        """Forget every scan, keyframe and pose: the next scan starts a new world frame."""
        self._keyframe = None          # PreparedScan
        self._keyframe_pose = None     # (4, 4) world <- keyframe
        self._pose = None              # (4, 4) world <- last scan
        self._stamp = None
        self._last_motion = np.eye(4)  # previous scan <- last scan
        self._last_dt = None
        self._observed = False         # a step since the reset registered to a target that was not degenerate
        self._keyframe_covariance = np.zeros((6, 6))   # of the keyframe's pose, world frame
        self._version += 1

    def _predict(self, stamp):
        """Constant-velocity guess of world <- current from the last motion, scaled to the time since the last scan."""
        factor = 1.0
        if self._last_dt and stamp is not None and self._stamp is not None and stamp > self._stamp:
            factor = (stamp - self._stamp) / self._last_dt
        return self._pose @ scale_motion(self._last_motion, factor)

    def prior(self, stamp=None):
        """(keyframe PreparedScan, keyframe <- current initial guess (4, 4), state version) that add() at `stamp`
        would use, or None before the first scan. Lets a caller refine the guess with
        `Registrar.refine_cloud` before the scan is prepared, and hand the result to add() as `refined_prior`."""
        if self._keyframe is None:
            return None
        return self._keyframe, np.linalg.inv(self._keyframe_pose) @ self._predict(stamp), self._version

    def add(self, points, stamp=None, refined_prior=None):
        """Register scan `points` ((N, 3) or (N, 4) float, or the PreparedScan of `Registrar.prepare`) taken at
        `stamp` (seconds) and return its OdometryStep.

        refined_prior, optional: (version, T, inlier ratio, ms), `Registrar.refine_cloud` of this scan from the
        guess that `prior(stamp)` gave at state `version`; ignored when the state has changed since.

        Raises ValueError (from Registrar.prepare) when too few points remain after preprocessing; the odometry
        state is then unchanged.
        """
        scan = points if isinstance(points, PreparedScan) else self.registrar.prepare(points)
        if self._keyframe is None:
            self._keyframe, self._keyframe_pose, self._pose, self._stamp = scan, np.eye(4), np.eye(4), stamp
            self._version += 1
            return OdometryStep(np.eye(4), np.eye(4), None, fallback=False, keyframe=True, stamp=stamp,
                                pose_covariance=np.zeros((6, 6)))

        predicted = self._predict(stamp)
        initial = np.linalg.inv(self._keyframe_pose) @ predicted  # keyframe <- current
        refined = None
        if refined_prior is not None and refined_prior[0] == self._version:
            refined = tuple(refined_prior[1:])
        result = self.registrar.register_prepared(scan, self._keyframe, initial=initial, refined_initial=refined)
        self._version += 1
        fallback = not result.success
        if fallback:
            key_current = refined[0] if refined is not None else \
                self.registrar.refine_gicp(scan, self._keyframe, initial)[0]
        else:
            key_current = np.asarray(result.transform, dtype=np.float64)
        held = False
        if result.degenerate and self.hold_degenerate and self._observed:
            # along the weak direction the scan cannot tell how far it moved: keep the constant-velocity guess there,
            # that is the speed from before the corridor
            key_current = shift_along_from(key_current, initial, result.weak_direction)
            held = True
        self._observed = self._observed or (result.success and not result.degenerate)
        result.fallback = fallback

        pose = self._keyframe_pose @ key_current
        relative = np.linalg.inv(self._pose) @ pose
        if stamp is not None and self._stamp is not None and stamp > self._stamp:
            self._last_dt = stamp - self._stamp
        else:
            self._last_dt = None
        self._last_motion, self._pose, self._stamp = relative, pose, stamp

        # the weak direction is the keyframe's (the target's); the step's covariance is in the scan's frame
        weak = key_current[:3, :3].T @ result.weak_direction if result.degenerate else None
        covariance = chain_covariance(self._keyframe_covariance, self._keyframe_pose, pose,
                                      step_covariance(result.confidence, fallback, weak))
        distance, angle = motion_size(key_current)
        keyframe = fallback or distance >= self.keyframe_distance or angle >= self.keyframe_angle
        if keyframe:
            self._keyframe, self._keyframe_pose, self._keyframe_covariance = scan, pose, covariance
        return OdometryStep(pose.copy(), relative, result, fallback=fallback, keyframe=keyframe, stamp=stamp,
                            key_current=key_current, held=held, pose_covariance=covariance)
