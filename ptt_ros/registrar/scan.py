"""PreparedScan: one scan after preprocessing and the backbone, with what later stages derive from it, built on first
use and cached, because in odometry each scan is the source once and the target once. Importing it needs no torch.

A scan can defer its network input (pyramid, tree, backbone features) until a stage asks for it
(`PreparedScan.deferred`): in odometry GICP from the prior settles most scans without the network (prior first), and
the backbone is most of a scan's preparation."""
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pykdtree.kdtree import KDTree

from ptt_ros.registrar.domain import scan_coverage, scan_extent
from ptt_ros.registrar.landmarks import horizontal_observability, weak_landmarks
from ptt_ros.registrar.refine import gicp_cloud
from ptt_ros.registrar.scoring import structure_points


@dataclass
class PreparedScan:
    points: np.ndarray            # (N, 3) float32 preprocessed points
    _scan: object                 # model.ScanInput on the registrar's device (None while deferred)
    _feats: object                # (M, D) torch.Tensor, backbone features of the superpoints (None while deferred)
    timings_ms: dict
    first_feats: object = None    # (N_0, C) torch.Tensor, first-stage backbone features, for the fine matcher
    _local: tuple = None          # per local stage: (points (N_s, 3) float32, features (N_s, C) float32)
    _network: Callable = None     # while deferred: () -> the PreparedScan with the network input
    _first_points: np.ndarray = None   # (N_0, 3) float32 first-stage points, known before the network input
    _gicp: dict = field(default_factory=dict)   # grid (m) -> (small_gicp.PointCloud, small_gicp.KdTree)
    _structure: np.ndarray = None  # above-ground first-stage points
    _structure_tree: object = None  # their KDTree (None: not built yet, or no structure)
    _first_stage: object = None   # model.FirstStage
    _observability: tuple = None  # horizontal_observability of the structure
    _dense_structure: tuple = None  # (above-ground preprocessed points, their KDTree)
    _landmarks: dict = field(default_factory=dict)   # reach -> (landmarks along the weak direction, KDTree)
    _first_tree: object = None    # KDTree of the first-stage points
    _extent: float = None         # domain.scan_extent of the points
    _coverage: float = None       # domain.scan_coverage of the points
    scale: float = 1.0            # the scale of the Registrar's lengths it was prepared at (registrar/scale.py)

    @classmethod
    def deferred(cls, points: np.ndarray, first_points: np.ndarray, network: Callable, timings_ms: dict,
                 scale: float = 1.0):
        """A scan whose network input `network()` builds on first use of `scan` or `feats`; first_points (N_0, 3)
        must be the first stage that input will have."""
        return cls(points, None, None, timings_ms, _network=network, _first_points=first_points, scale=scale)

    def _build(self):
        if self._network is not None:
            built = self._network()
            self._scan, self._feats, self.first_feats, self._local = built.scan, built.feats, built.first_feats, \
                built._local
            self.timings_ms.update({k: v for k, v in built.timings_ms.items() if k != 'preprocess'})
            self._network = None

    @property
    def scan(self):
        """model.ScanInput on the registrar's device (built now when deferred)."""
        self._build()
        return self._scan

    @property
    def feats(self):
        """(M, D) backbone features of the superpoints (built now when deferred)."""
        self._build()
        return self._feats

    @property
    def local(self):
        """((points (N_s, 3), features (N_s, C)) numpy float32 of each backbone stage the local hypothesis
        matches, in Registrar.local_stages' order), or None when the Registrar did not keep them (built now when
        deferred)."""
        self._build()
        return self._local

    @property
    def has_network_input(self) -> bool:
        """Whether the pyramid and backbone features exist already (a deferred scan builds them on first use)."""
        return self._network is None

    @property
    def first_points(self) -> np.ndarray:
        """(N_0, 3) float32 first-stage points, without building a deferred network input."""
        if self._first_points is None:
            self._first_points = np.ascontiguousarray(self.scan.first_points.cpu().numpy())
        return self._first_points

    def first_stage(self, model) -> tuple:
        """(FirstStage, first-stage backbone features) for the fine matcher; rebuilt from the first-stage points when
        the scan came without them (from register_node's preparation process)."""
        if self._first_stage is None:
            from ptt_ros.model import first_stage_on
            self._first_stage = (self.scan.first_stage if self.scan.pyramid.conv_nbr
                                 else first_stage_on(self.scan.first_points, model.cfg))
        if self.first_feats is None:
            self.first_feats = model.backbone.first_stage(self._first_stage.conv_nbr, self._first_stage.conv_w)
        return self._first_stage, self.first_feats

    def structure_points(self) -> np.ndarray:
        """(S, 3) above-ground first-stage points: what a source aligns (no tree needed)."""
        if self._structure is None:
            self._structure = structure_points(self.first_points)
        return self._structure

    def structure(self):
        """(above-ground first-stage points (S, 3), their KDTree or None): what a target is aligned to."""
        pts = self.structure_points()
        if self._structure_tree is None and len(pts):
            self._structure_tree = KDTree(pts)
        return pts, self._structure_tree

    def extent(self) -> float:
        """domain.scan_extent of the preprocessed points (m): each gate of the domain reads it again."""
        if self._extent is None:
            self._extent = scan_extent(self.points)
        return self._extent

    def coverage(self) -> float:
        """domain.scan_coverage of the preprocessed points."""
        if self._coverage is None:
            self._coverage = scan_coverage(self.points)
        return self._coverage

    def first_tree(self) -> KDTree:
        """KDTree of the first-stage points (N_0, 3): where the other scan's points find their overlap."""
        if self._first_tree is None:
            self._first_tree = KDTree(self.first_points)
        return self._first_tree

    def observability(self):
        """(observability, weak direction (3,)) of this scan's above-ground structure (horizontal_observability)."""
        if self._observability is None:
            pts, tree = self.structure()
            self._observability = horizontal_observability(pts, tree)   # no structure: observability 0
        return self._observability

    def dense_structure(self):
        """(above-ground preprocessed points (N, 3), their KDTree or None): the structure at the finest grid."""
        if self._dense_structure is None:
            pts = structure_points(self.points)
            self._dense_structure = (pts, KDTree(pts) if len(pts) else None)
        return self._dense_structure

    def landmarks(self, reach: float):
        """(weak_landmarks (L, 3) within `reach` m along this scan's weak direction, their KDTree or None)."""
        if reach not in self._landmarks:
            found = weak_landmarks(*self.dense_structure(), self.observability()[1], max_range=reach)
            self._landmarks[reach] = (found, KDTree(found) if len(found) else None)
        return self._landmarks[reach]

    def gicp_cloud(self, resolution, threads):
        """(small_gicp.PointCloud, KdTree) of the points on GICP's grid of `resolution` (m): one per grid asked for
        (a scan is the source on one grid and the target on another)."""
        if resolution not in self._gicp:
            self._gicp[resolution] = gicp_cloud(self.points, resolution, threads)
        return self._gicp[resolution]

    def ready_as_target(self, resolution, threads):
        """Build now what registering a scan to this one from a prior reads of it (GICP's cloud on the grid of
        `resolution`, the structure and first-stage trees, the observability, the domain's measures), so that a
        caller can do it between scans instead of in the next one's latency."""
        self.gicp_cloud(resolution, threads)
        self.first_tree()
        self.observability()
        self.extent()
        self.coverage()

    def attach_gicp_cloud(self, points: np.ndarray, cloud: tuple, resolution: float):
        """Use `cloud`, gicp_cloud() of `points` on a grid of `resolution` built beforehand, when `points` are
        this scan's; returns whether it was attached."""
        if resolution not in self._gicp and np.array_equal(points, self.points):
            self._gicp[resolution] = cloud
            return True
        return False


def build_together(*scans):
    """Builds the deferred network inputs of PreparedScans at once, one scan a thread (a pyramid and a backbone
    gain little from a second thread of their own); a scan built already builds nothing, one named twice once."""
    pending = []
    for scan in scans:
        if not scan.has_network_input and all(scan is not other for other in pending):
            pending.append(scan)
    if len(pending) < 2:
        for scan in pending:
            scan.local   # noqa: B018  (builds it)
        return
    with ThreadPoolExecutor(len(pending) - 1) as pool:
        others = [pool.submit(lambda scan=scan: scan.local) for scan in pending[1:]]
        pending[0].local   # noqa: B018  (builds it, on this thread)
        for built in others:
            built.result()
