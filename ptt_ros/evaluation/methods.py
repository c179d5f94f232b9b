"""Registration methods behind one sequence interface, so that `ptt eval` runs them all on the same frames.

A method sees the evaluated frames in order: `reset()`, then `step(points, stamp_s)` per frame, returning a
`Step` whose `relative` is T_previous_current (4, 4) float64 (identity for the first frame), `flagged` says the
method itself reported a failure, and `latency_ms` is the wall time of the step (preprocessing included).

- gicp: scan-to-scan small_gicp GICP; initial guess = the previous relative motion (constant velocity).
- kiss-icp: the KISS-ICP pipeline (scan-to-local-map, adaptive threshold), no deskewing; it never flags.
- fpfh / kiss-matcher: the classical global registrations (evaluation/global_methods.py), scan to previous scan,
  no initial guess; flagged when the method reports a failure.
- ptt / ptt+gicp: the Point Tree Transformer through the Registrar, without / with GICP refinement; no initial
  guess; each scan prepared once (backbone features cached); flagged when the Registrar's gates reject the result
  or the scan has too few points.
- ptt-odometry: what register_node runs on a scan stream (ScanOdometry at the node's defaults: each scan to the
  last keyframe, GICP from the constant-velocity guess first, the network where the guess is not trusted, the
  recovery after a failure); flagged when the node would flag the step (a fallback, or chained from one).
"""
import time
from dataclasses import dataclass

import numpy as np

from ptt_ros.errors import UserError

METHODS = ('ptt', 'ptt+gicp', 'ptt-odometry', 'gicp', 'kiss-icp', 'fpfh', 'kiss-matcher')
DESCRIPTIONS = {
    'ptt': 'Point Tree Transformer (Registrar, no refinement), scan to previous scan, no initial guess',
    'ptt+gicp': 'Point Tree Transformer + small_gicp GICP refinement (Registrar), scan to previous scan',
    'ptt-odometry': "register_node's odometry (ScanOdometry: scan to keyframe, GICP from the constant-velocity "
                    'guess first, the network where it is not trusted)',
    'gicp': 'small_gicp GICP scan to previous scan, initial guess = previous relative motion',
    'kiss-icp': 'KISS-ICP pipeline (scan to local map, adaptive threshold, no deskew); never flags failures',
    'fpfh': 'Open3D FPFH + RANSAC + point-to-plane ICP, scan to previous scan, no initial guess',
    'kiss-matcher': 'KISS-Matcher global registration, scan to previous scan, no initial guess',
}


@dataclass
class Step:
    relative: np.ndarray
    flagged: bool
    latency_ms: float


class GicpMethod:
    """small_gicp GICP between consecutive evaluated frames, each frame preprocessed once."""

    name = 'gicp'

    def __init__(self, voxel=0.5, max_correspondence=2.0, neighbors=20, threads=2, max_iterations=50):
        self.voxel, self.max_correspondence = voxel, max_correspondence
        self.neighbors, self.threads, self.max_iterations = neighbors, threads, max_iterations
        self.reset()

    def reset(self):
        self._previous = None  # (PointCloud, KdTree) of the previous frame
        self._motion = np.eye(4)

    def step(self, points, stamp_s=None):
        from ptt_ros.registrar.refine import align, gicp_cloud
        start = time.perf_counter()
        current = gicp_cloud(points, self.voxel, self.threads, neighbors=self.neighbors)
        if self._previous is None:
            self._previous = current
            return Step(np.eye(4), False, (time.perf_counter() - start) * 1e3)
        self._motion, _, converged = align(current, self._previous, self._motion, self.threads,
                                           (self.max_correspondence,), self.max_iterations)
        self._previous = current
        return Step(self._motion.copy(), not converged, (time.perf_counter() - start) * 1e3)


def kiss_icp_config(max_range=100.0, min_range=0.0):
    """KISS-ICP's default config without deskewing, cropped to [min_range, max_range] m, voxel max_range / 100
    (KISS-ICP's own rule)."""
    from kiss_icp.config import load_config
    config = load_config(None)
    config.data.deskew = False
    config.data.max_range, config.data.min_range = max_range, min_range
    config.mapping.voxel_size = max_range / 100.0
    return config


class KissIcpMethod:
    """The KISS-ICP odometry pipeline (`KissICP.register_frame`) on the evaluated frames."""

    name = 'kiss-icp'

    def __init__(self, max_range=100.0, min_range=0.0):
        self.config = kiss_icp_config(max_range, min_range)
        self.reset()

    def reset(self):
        from kiss_icp.kiss_icp import KissICP
        self._odometry = KissICP(self.config)
        self._pose = np.eye(4)

    def step(self, points, stamp_s=None):
        start = time.perf_counter()
        self._odometry.register_frame(np.asarray(points[:, :3], dtype=np.float64), np.empty(0))
        pose = np.asarray(self._odometry.last_pose, dtype=np.float64)
        relative = np.linalg.inv(self._pose) @ pose
        self._pose = pose
        return Step(relative, False, (time.perf_counter() - start) * 1e3)


class GlobalMethod:
    """A global registration (global_methods.FpfhRansac or KissMatcher) between consecutive evaluated frames."""

    def __init__(self, registration):
        self.registration, self.name = registration, registration.name
        self.reset()

    def reset(self):
        self._previous = None

    def step(self, points, stamp_s=None):
        start = time.perf_counter()
        previous, self._previous = self._previous, np.asarray(points[:, :3])
        if previous is None:
            return Step(np.eye(4), False, (time.perf_counter() - start) * 1e3)
        result = self.registration.register(self._previous, previous)
        return Step(result.transform, not result.success, (time.perf_counter() - start) * 1e3)


class PttMethod:
    """The Point Tree Transformer (`ptt`, `ptt+gicp`): scan to previous scan, no initial guess."""

    def __init__(self, refine='gicp', weights=None, device=None, config=None):
        """weights, device: None keeps the config's (RegistrarConfig, None: the defaults)."""
        self.name = 'ptt+gicp' if refine == 'gicp' else 'ptt'
        self.registrar = _registrar(config, weights, device, refine=refine)
        self.reset()

    def reset(self):
        self._previous = None

    def step(self, points, stamp_s=None):
        start = time.perf_counter()
        try:
            current = self.registrar.prepare(points)
        except ValueError:  # too few points: flagged; identity keeps this frame at the last good pose, and the
            # next scan registers to the last good scan, so the chain stays right
            return Step(np.eye(4), True, (time.perf_counter() - start) * 1e3)
        previous, self._previous = self._previous, current
        if previous is None:
            return Step(np.eye(4), False, (time.perf_counter() - start) * 1e3)
        result = self.registrar.register_prepared(current, previous)
        return Step(np.asarray(result.transform, dtype=np.float64), not bool(result.success),
                    (time.perf_counter() - start) * 1e3)


class PttOdometryMethod:
    """register_node's sequence mode offline (`ptt-odometry`): ScanOdometry at the node's defaults."""

    name = 'ptt-odometry'

    def __init__(self, weights=None, device=None, config=None):
        """weights, device: None keeps the config's (RegistrarConfig, None: the defaults)."""
        from ptt_ros.odometry import ScanOdometry
        self.odometry = ScanOdometry(_registrar(config, weights, device))

    def reset(self):
        self.odometry.reset()

    def step(self, points, stamp_s=None):
        start = time.perf_counter()
        try:
            step = self.odometry.add(points, stamp_s)
        except ValueError:  # too few points: flagged; identity keeps the frame at the odometry's last pose, which
            # the next step starts from
            return Step(np.eye(4), True, (time.perf_counter() - start) * 1e3)
        return Step(step.relative, bool(step.fallback or not step.anchored), (time.perf_counter() - start) * 1e3)


def _registrar(config, weights, device, **options):
    """The PTT methods' Registrar: `config` (a RegistrarConfig, None: the defaults) with weights and device where
    given."""
    from ptt_ros.registrar.registrar import Registrar
    given = dict(weights=None if weights is None else str(weights), device=device)
    return Registrar.from_config(config, **options, **{k: v for k, v in given.items() if v is not None})


def parse_methods(text):
    """'ptt+gicp,kiss-icp' -> ['ptt+gicp', 'kiss-icp'] (known names, no repeats)."""
    names = [n.strip() for n in str(text).split(',') if n.strip()]
    unknown = [n for n in names if n not in METHODS]
    if unknown or not names:
        raise UserError(f'unknown method {", ".join(unknown) or "(none)"}; choose from {", ".join(METHODS)}')
    if len(set(names)) != len(names):
        raise UserError(f'method list {text!r} repeats a method')
    return names


def make_method(name, weights=None, device=None, config=None):
    """An evaluation method by name (see METHODS); weights, device and config (a RegistrarConfig, or None
    for the defaults) are the PTT methods'."""
    if name == 'gicp':
        return GicpMethod()
    if name == 'kiss-icp':
        return KissIcpMethod()
    if name in ('fpfh', 'kiss-matcher'):
        from ptt_ros.evaluation.global_methods import FpfhRansac, KissMatcher
        return GlobalMethod(FpfhRansac() if name == 'fpfh' else KissMatcher())
    if name == 'ptt-odometry':
        return PttOdometryMethod(weights=weights, device=device, config=config)
    return PttMethod(refine='gicp' if name == 'ptt+gicp' else 'none', weights=weights, device=device,
                     config=config)
