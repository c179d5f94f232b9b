"""Registration methods behind one sequence interface, so that `ptt eval` runs them all on the same frames.

A method sees the evaluated frames in order: `reset()`, then `step(points, stamp_s)` per frame, returning a
`Step` whose `relative` is T_previous_current (4, 4) float64 (identity for the first frame), `flagged` says the
method itself reported a failure, and `latency_ms` is the wall time of the step (preprocessing included).

- gicp: scan-to-scan small_gicp GICP; initial guess = the previous relative motion (constant velocity).
- kiss-icp: the KISS-ICP pipeline (scan-to-local-map, adaptive threshold), no deskewing; it never flags.
- ptt / ptt+gicp: the Point Tree Transformer through `ptt_ros.registration.Registrar`, without / with GICP
  refinement; no initial guess; flagged when the Registrar's quality gates reject the result.
"""
import time
from dataclasses import dataclass

import numpy as np

from ptt_ros.errors import UserError

METHODS = ('ptt', 'ptt+gicp', 'gicp', 'kiss-icp')
DESCRIPTIONS = {
    'ptt': 'Point Tree Transformer (Registrar, no refinement), scan to previous scan, no initial guess',
    'ptt+gicp': 'Point Tree Transformer + small_gicp GICP refinement (Registrar), scan to previous scan',
    'gicp': 'small_gicp GICP scan to previous scan, initial guess = previous relative motion',
    'kiss-icp': 'KISS-ICP pipeline (scan to local map, adaptive threshold, no deskew); never flags failures',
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
        import small_gicp
        self._gicp = small_gicp
        self.voxel, self.max_correspondence = voxel, max_correspondence
        self.neighbors, self.threads, self.max_iterations = neighbors, threads, max_iterations
        self.reset()

    def reset(self):
        self._previous = None  # (PointCloud, KdTree) of the previous frame
        self._motion = np.eye(4)

    def step(self, points, stamp_s=None):
        start = time.perf_counter()
        current = self._gicp.preprocess_points(np.asarray(points[:, :3], dtype=np.float64), self.voxel,
                                               num_neighbors=self.neighbors, num_threads=self.threads)
        if self._previous is None:
            self._previous = current
            return Step(np.eye(4), False, (time.perf_counter() - start) * 1e3)
        result = self._gicp.align(self._previous[0], current[0], self._previous[1], self._motion,
                                  registration_type='GICP', max_correspondence_distance=self.max_correspondence,
                                  num_threads=self.threads, max_iterations=self.max_iterations)
        self._previous = current
        self._motion = np.asarray(result.T_target_source, dtype=np.float64)
        return Step(self._motion.copy(), not result.converged, (time.perf_counter() - start) * 1e3)


class KissIcpMethod:
    """The KISS-ICP odometry pipeline (`KissICP.register_frame`) on the evaluated frames."""

    name = 'kiss-icp'

    def __init__(self, max_range=100.0, min_range=0.0):
        from kiss_icp.config import load_config
        self.config = load_config(None)
        self.config.data.deskew = False
        self.config.data.max_range, self.config.data.min_range = max_range, min_range
        self.config.mapping.voxel_size = max_range / 100.0  # KISS-ICP's own default rule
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


def parse_methods(text):
    """'ptt+gicp,kiss-icp' -> ['ptt+gicp', 'kiss-icp'] (known names, no repeats)."""
    names = [n.strip() for n in str(text).split(',') if n.strip()]
    unknown = [n for n in names if n not in METHODS]
    if unknown or not names:
        raise UserError(f'unknown method {", ".join(unknown) or "(none)"}; choose from {", ".join(METHODS)}')
    if len(set(names)) != len(names):
        raise UserError(f'method list {text!r} repeats a method')
    return names


def make_method(name, weights=None, device='auto', restarts=False):
    """An evaluation method by name (see METHODS); weights, device and restarts are the PTT methods'."""
    if name == 'gicp':
        return GicpMethod()
    if name == 'kiss-icp':
        return KissIcpMethod()
    from ptt_ros.evaluation.ptt_method import PttMethod
    return PttMethod(refine='gicp' if name == 'ptt+gicp' else 'none', weights=weights, device=device,
                     restarts=restarts)
