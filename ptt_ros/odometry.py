"""Scan-to-keyframe LiDAR odometry on top of a `Registrar`: each scan is prepared once and reused as target.

Poses are `world <- current` (4, 4) float64, the first scan being the world frame. A registration the quality
gates reject is replaced by a constant-velocity prediction refined by GICP, and the step is flagged `fallback`.
In a degenerate scene (a corridor) the translation along the unobservable direction keeps the constant-velocity
prediction (`hold_degenerate`), and the step is flagged `held`. A scan outside the calibration's domain (a
solid-state sensor's narrow view) is such a fallback every time; its GICP aligns it to the last such scans merged
(a local map), not to one keyframe.
"""
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ptt_ros.geometry import motion_size, scale_motion, shift_along_from, transform_points
from ptt_ros.registrar import refine
from ptt_ros.registrar.config import GLOBAL_HEADINGS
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
    recovered: str = ''  # how a step that did not register to the last keyframe was saved: 'older_keyframe',
    #                      'global' (the network at many headings) or '' (it was not needed, or it failed)
    step_covariance: np.ndarray = None   # (6, 6) of this step, the scan's frame (uncertainty.step_covariance):
    #                                      wider as the confidence falls, and along a degenerate target's weak axis
    pose_covariance: np.ndarray = None   # (6, 6) of `pose`, world frame: the keyframe's, grown by step_covariance
    anchored: bool = True   # the pose is tied to the keyframes before the last fallback: False for a fallback and
    #                         for the scans after it (while the odometry is lost) that did not re-anchor on those
    #                         keyframes, whose poses carry the fallback's guess; with recovery off, never lost
    chain_kept: bool = False  # the scan that ends the lost scans without a re-anchor: the odometry goes on from
    #                           the chain since the fallback, and the keyframes before it are given up


KEYFRAME_DISTANCE = 1.0              # m
KEYFRAME_ANGLE = math.radians(10.0)  # rad
RECOVERY_KEYFRAMES = 4               # older keyframes held for a step that does not register to the last one
RECOVERY_HEADINGS = GLOBAL_HEADINGS  # headings of the global registration tried before falling back (0: off)
LOST_SCANS = 3                       # after a fallback, this many scans try to re-anchor on the keyframes before it
# A fallback outside the calibration's domain aligns to the last this many such scans merged: on the simulated
# Mid-70 validation walks (bench/indoor_odometry.py --split val) 8 and 8 steps over 0.2 m off against 15 and 16 with
# the keyframe alone; 5 and 20 scans left the warehouse walk's ATE at 2.7 and 0.44 m against 0.084
LOCAL_MAP_SCANS = 10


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
                 hold_degenerate=True, recovery_keyframes=RECOVERY_KEYFRAMES, recovery_headings=RECOVERY_HEADINGS):
        if keyframe_distance < 0 or keyframe_angle < 0 or recovery_keyframes < 0 or recovery_headings < 0:
            raise ValueError('keyframe_distance, keyframe_angle, recovery_keyframes and recovery_headings must be >= 0')
        self.registrar = registrar
        self.recovery_keyframes, self.recovery_headings = int(recovery_keyframes), int(recovery_headings)
        self.keyframe_distance = float(keyframe_distance)
        self.keyframe_angle = float(keyframe_angle)
        self.hold_degenerate = bool(hold_degenerate)
        self._version = 0              # changes with every add() and reset(): tells a stale prior() apart
        self._slow = False             # add() is on the network's path (see `recovering`)
        self.reset()

    @property
    def recovering(self) -> bool:
        """Whether add() is running now and has left GICP from the prior for the network's path (a jump, a
        relocalisation, the scans while lost): a caller can hold the scans that arrive meanwhile. Safe to read
        from another thread."""
        return self._slow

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
        self._older = deque(maxlen=self.recovery_keyframes)   # (scan, pose, covariance) of earlier keyframes
        self._relocalize = False       # relocalize(): the next scan registers globally against the keyframes
        self._lost = 0                 # scans left to re-anchor on the trusted keyframes after a fallback
        self._trusted = True           # the keyframe's pose did not come from a fallback
        self._outside = deque(maxlen=LOCAL_MAP_SCANS)   # (points (N, 3), world pose) of the last scans in a row
        #                                                  outside the calibration's domain
        self._version += 1

    def relocalize(self):
        """The next scan skips the constant-velocity prior: it registers globally (recovery_headings) against the
        keyframes held, newest first, as after a relocation."""
        self._relocalize = True

    def _predict(self, stamp):
        """Constant-velocity guess of world <- current from the last motion, scaled to the time since the last scan."""
        factor = 1.0
        if self._last_dt and stamp is not None and self._stamp is not None and stamp > self._stamp:
            factor = (stamp - self._stamp) / self._last_dt
        return self._pose @ scale_motion(self._last_motion, factor)

    def prior(self, stamp=None):
        """(keyframe PreparedScan, keyframe <- current initial guess (4, 4), state version) that add() at `stamp`
        would use, or None before the first scan. Lets a caller refine the guess with
        `Registrar.refine_cloud(..., prior=True)` before the scan is prepared, and hand the result to add() as
        `refined_prior`."""
        if self._keyframe is None:
            return None
        return self._keyframe, np.linalg.inv(self._keyframe_pose) @ self._predict(stamp), self._version

    def ready_keyframe(self):
        """Build what registering the next scan to the keyframe reads of it (Registrar.ready_target). add() would
        build it in the next step; a caller that calls this after handing a step on takes it out of the next
        step's latency."""
        if self._keyframe is not None:
            self.registrar.ready_target(self._keyframe)

    def add(self, points, stamp=None, refined_prior=None):
        """Register scan `points` ((N, 3) or (N, 4) float, or the PreparedScan of `Registrar.prepare`) taken at
        `stamp` (seconds) and return its OdometryStep.

        refined_prior, optional: (version, T, inlier ratio, ms), `Registrar.refine_cloud` of this scan from the
        guess that `prior(stamp)` gave at state `version`; ignored when the state has changed since.

        Raises ValueError (from Registrar.prepare) when too few points remain after preprocessing; the odometry
        state is then unchanged.
        """
        try:
            return self._add(points, stamp, refined_prior)
        finally:
            self._slow = False

    def _mark_slow(self):
        self._slow = True

    def _add(self, points, stamp, refined_prior):
        scan = points if isinstance(points, PreparedScan) else self.registrar.prepare(points)
        if self._keyframe is None:
            self._keyframe, self._keyframe_pose, self._pose, self._stamp = scan, np.eye(4), np.eye(4), stamp
            self._version += 1
            return OdometryStep(np.eye(4), np.eye(4), None, fallback=False, keyframe=True, stamp=stamp,
                                step_covariance=step_covariance(1.0, False), pose_covariance=np.zeros((6, 6)))

        predicted = self._predict(stamp)
        current = (self._keyframe, self._keyframe_pose, self._keyframe_covariance)
        initial = np.linalg.inv(current[1]) @ predicted  # keyframe <- current
        refined = None
        if refined_prior is not None and refined_prior[0] == self._version:
            refined = tuple(refined_prior[1:])
        result, key, recovered = None, current, ''
        lost = self._lost > 0   # after a fallback: this scan tries to re-anchor on the keyframes before it
        reanchored = False
        # a scan the calibration's domain leaves out fails every registration alike: no recovery is tried on it
        outside = bool(self.registrar.out_of_domain(scan, current[0]))
        if (self._relocalize or self._lost) and not outside:
            # the keyframe may be wrong (after a fallback) or the robot elsewhere: the trusted keyframes, globally
            result, key, recovered = self._recover(scan, predicted, prior=False)
            reanchored = lost and bool(recovered)
            self._lost = max(self._lost - 1, 0) if not recovered else 0
            if not self._lost and not recovered:
                self._trusted = True     # the chain since the fallback is all there is now
        if not recovered:
            result = self.registrar.register_prepared(scan, current[0], initial=initial, refined_initial=refined,
                                                      on_network=self._mark_slow)
            key = current
            refined = result.prior_refinement   # GICP from the prediction (given or run there), for a fallback
            if not result.success and not self._lost and not self._relocalize and not outside:
                result, key, recovered = self._recover(scan, predicted, prior=True, failed=(result, current))
        self._version += 1
        self._relocalize = self._relocalize and outside   # a relocalisation waits for a scan it can run on
        fallback = not result.success
        if fallback and outside and self._outside:
            key = current
            key_current = self._to_local_map(scan, key[1], initial)
        elif fallback:
            key = current
            key_current = (refined[0] if refined is not None
                           else self.registrar.refine_gicp(scan, key[0], initial, prior=True)[0])
        else:
            key_current = np.asarray(result.transform, dtype=np.float64)
        held = False
        if result.degenerate and self.hold_degenerate and self._observed:
            # along the weak direction the scan cannot tell how far it moved: keep the constant-velocity guess there,
            # that is the speed from before the corridor
            key_current = shift_along_from(key_current, np.linalg.inv(key[1]) @ predicted, result.weak_direction)
            held = True
        self._observed = self._observed or (result.success and not result.degenerate)
        result.fallback = fallback
        step = self._advance(scan, stamp, key, key_current, result, fallback, held, recovered)
        if outside:
            self._outside.append((scan.points, step.pose))
        else:
            self._outside.clear()
        # a recovery once the lost scans ran out lands on the chain since the fallback: no re-anchor either
        step.anchored = not fallback and (reanchored or not lost)
        step.chain_kept = lost and not reanchored and not self._lost
        return step

    def _to_local_map(self, scan, keyframe_pose, initial):
        """GICP of `scan` from `initial` (keyframe <- scan (4, 4)) onto the last scans outside the domain, merged in
        the keyframe's frame (world <- keyframe: keyframe_pose): keyframe <- scan (4, 4). A narrow view shares more
        with the few metres of scene those scans saw than with one of them."""
        registrar = self.registrar.at_scale(scan.scale)
        to_key = np.linalg.inv(keyframe_pose)
        merged = np.concatenate([transform_points(points, to_key @ pose) for points, pose in self._outside])
        cfg = registrar.config.refine
        target = refine.gicp_cloud(merged, registrar.gicp_resolution(), cfg.threads)
        # the scan's cloud on the prior grid, as prior first built it for the keyframe's GICP (kept on the scan)
        source = scan.gicp_cloud(registrar.gicp_resolution(prior=True), cfg.threads)
        T, _, _ = refine.align(source, target, initial, cfg.threads, cfg.prior_distances, cfg.max_iterations)
        return T

    def _recover(self, scan, predicted, prior, failed=None):
        """A step that did not register to the last keyframe, a scan while lost, or after relocalize(): the
        trusted keyframes from the prediction (with `prior`: the older ones, the last one has failed), then the
        global mode against the newest. Returns (result, its keyframe (scan, pose, covariance), how): the
        first success, else `failed` (or the last try) and ''."""
        self._slow = True
        keys = ([(self._keyframe, self._keyframe_pose, self._keyframe_covariance)] if self._trusted else []) + \
            list(reversed(self._older))
        last = failed
        if prior:
            for key in keys[1:]:
                result = self.registrar.register_prepared(scan, key[0], initial=np.linalg.inv(key[1]) @ predicted)
                if result.success:
                    return result, key, 'older_keyframe'
        if self.recovery_headings and keys:   # the newest trusted keyframe: seconds a try on 2 cores
            result = self.registrar.register_global(scan, keys[0][0], self.recovery_headings)
            if result.success:
                return result, keys[0], 'global'
            last = last or (result, keys[0])
        if last is None:
            return None, None, ''
        return last[0], last[1], ''

    def _advance(self, scan, stamp, key, key_current, result, fallback, held, recovered):
        """Chain the step onto keyframe `key` (scan, pose, covariance), move the keyframe on, return the step."""
        pose = key[1] @ key_current
        relative = np.linalg.inv(self._pose) @ pose
        if stamp is not None and self._stamp is not None and stamp > self._stamp:
            self._last_dt = stamp - self._stamp
        else:
            self._last_dt = None
        self._last_motion, self._pose, self._stamp = relative, pose, stamp
        # the weak direction is the keyframe's (the target's); the step's covariance is in the scan's frame
        weak = key_current[:3, :3].T @ result.weak_direction if result.degenerate else None
        step = step_covariance(result.confidence, fallback, weak)
        covariance = chain_covariance(key[2], key[1], pose, step)
        distance, angle = motion_size(key_current)
        keyframe = fallback or bool(recovered) or distance >= self.keyframe_distance or angle >= self.keyframe_angle
        if keyframe:
            if self.recovery_keyframes and self._trusted:   # a keyframe chained from a fallback is no anchor
                self._older.append((self._keyframe, self._keyframe_pose, self._keyframe_covariance))
            self._keyframe, self._keyframe_pose, self._keyframe_covariance = scan, pose, covariance
            self._trusted = not (fallback or self._lost)
        if fallback and (self.recovery_keyframes or self.recovery_headings):
            self._lost = LOST_SCANS
        return OdometryStep(pose.copy(), relative, result, fallback=fallback, keyframe=keyframe, stamp=stamp,
                            key_current=key_current, held=held, step_covariance=step, pose_covariance=covariance,
                            recovered=recovered)
