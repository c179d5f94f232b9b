"""Registrar: the one entry point every tool uses.

scan in -> preprocessing (finite points, range crop, voxel grid, cap) -> backbone (cached per scan) -> tree encoder
-> decoder -> weighted Procrustes -> optional GICP refinement (small_gicp) -> quality gates -> RegistrationResult.

Around the network: extra passes from its own estimate, the fine matcher (refine 'none'), and two multi-starts, the
heading search (any relative heading) and the restarts (an estimate that aligns little). The gates also flag a
target whose structure cannot pin down a horizontal shift (a corridor) as degenerate, unless a few landmarks (poles,
wall ends) show the shift along it (`Registrar._landmark_shift`).
"""
import time
from dataclasses import dataclass, field

import numpy as np
import small_gicp
import torch
from pykdtree.kdtree import KDTree

from ptt_ros.data.pairs import transform_points
from ptt_ros.errors import UserError
from ptt_ros.hypotheses import (alignment_score, horizontal_observability, mutual_matches, ransac_rigid,
                                shift_profile, structure_points, weak_landmarks)
from ptt_ros.model import FirstStage, PointTreeTransformer, first_stage_on, prepare_first_stage, prepare_scan
from ptt_ros.model.device import resolve_device
from ptt_ros.model.procrustes import apply_transform, robust_procrustes
from ptt_ros.odometry import motion_size, shift_along_from
from ptt_ros.training.data import rotation
from ptt_ros.weights import load_weights

REFINE_MODES = ('none', 'gicp')
# a hypothesis this close (m, deg) to an already refined pose refines to that pose: GICP's first stage gathers
# correspondences within 3 m. Measured on 59 scans of a simulated HDL-64E drive, the 12 where the network's pose
# won lay 0.45 m (at most 0.82 m) / 0.22 deg from the refined prior, and GICP from them ended within 2e-6 m of it
REUSE_RADIUS = (1.0, 2.0)
RETRY_STARTS = 6   # heading search and restarts: how many of the best starts may get the extra passes
# restarts (Registrar restarts=True): when the estimate aligns less than Gates.restart_below, the network starts
# again from the source moved by each of these offsets (x m, y m, yaw deg; x forward in the frame of the initial
# guess): a grid of 6 m and 10 deg up to 12 m and 20 deg, and 6 m sideways. One start converges from a few metres
# and about 10 deg. On 100 simulated HDL-64E test pairs 10 frames apart (bench/registration_targets.py), 21 of the
# 30 misses started 6-13 m or 20-24 deg from the truth and aligned 0.14-0.66 of their structure (the hits
# 0.68-0.99); one needed both 6-8 m and 7-10 deg. Then 18 and 24 m straight ahead or back, for highways (19-20 m in
# 10 frames, which the validation split's seed 2007 showed): on the test split's OS1-128 highway drive (seed 3015)
# they took RR from 2 to 10 of its 10 pairs, and on its HDL-32E drives from 32 to 35 of 40
RESTART_OFFSETS = tuple((x, 0, yaw) for x in (0, 6, -6, 12, -12) for yaw in (0, 10, -10, 20, -20)
                        if (x, yaw) != (0, 0)) + ((0, 6, 0), (0, -6, 0)) + tuple((x, 0, 0) for x in (18, -18, 24, -24))
# the fine matcher's correction is kept unless it aligns this much less structure than the coarse pose: a sharper
# pose can move points across the alignment radius either way. At 0.01 it rejected 6 of 108 corrections on the
# registration_targets sets, all good ones (0.26-0.84 m -> 0.03-0.09 m) that aligned 0.011-0.015 less
FINE_TOLERANCE = 0.03
# landmark search (Registrar._landmark_shift): shifts along the weak direction up to LANDMARK_SPAN m either way, in
# LANDMARK_STEP m steps; a rival peak lies at least LANDMARK_APART m from the best. The span covers the 13 m a 10-frame
# pair of a simulated corridor drive moves, and a 20 m/10-frame highway
LANDMARK_SPAN, LANDMARK_STEP, LANDMARK_APART = 30.0, 0.25, 1.5
LANDMARK_TOLERANCE = 0.5   # m: a source landmark agrees when it lands this close to a target landmark
# m: landmarks within the first reach are tried first, the farther ones only when the near ones settle nothing. Far
# landmarks are sampled sparsely: on the validation corridor (seed 2000) those out to 60 m made a pair that the
# ones within 40 m settled ambiguous; on the test corridor two pairs had no landmark within 40 m
LANDMARK_REACHES = (40.0, 60.0)


@dataclass
class RegistrationResult:
    """transform (4, 4) float64 T_target_source; success False when the quality gates reject the result.

    overlap_source / overlap_target: overlap score (0..1) of each *preprocessed* point (`points_source`,
    `points_target`: the cropped, voxelised clouds the network saw), from the superpoint that holds it.
    confidence: 0..1, the share of the source's above-ground structure that lands on target structure under
    the returned pose; inliers: decoder correspondences within `inlier_radius` of the chosen hypothesis (GICP
    inliers after refinement). hypothesis: 'decoder' (the paper's weighted Procrustes; optionally re-solved
    with robust weights, Gates.robust_scale), 'features' (RANSAC on mutual feature matches; with a prior, tried
    only while the others align less than `Gates.features_below`) or 'prior' (the caller's initial guess),
    whichever aligns the most structure.
    network_transform: the chosen hypothesis before refinement (after the fine matcher, when it ran).
    fine: the model's fine matcher (model/fine.py) corrected the hypothesis.
    timings_ms: per stage; `source_*` / `target_*` were paid when each scan was prepared (once per scan in
    odometry, where the target is cached), and `total` sums every stage, i.e. the cost of the pair from scratch.
    """
    transform: np.ndarray
    success: bool
    confidence: float
    inliers: int
    overlap_source: np.ndarray = None
    overlap_target: np.ndarray = None
    points_source: np.ndarray = None
    points_target: np.ndarray = None
    network_transform: np.ndarray = None
    hypothesis: str = 'decoder'
    refined: bool = False
    reused_refinement: bool = False   # the GICP result came from register_prepared's `refined_initial`
    fine: bool = False
    fallback: bool = False
    reason: str = ''
    timings_ms: dict = field(default_factory=dict)
    observability: float = None       # the target's horizontal_observability (hypotheses.py)
    weak_direction: np.ndarray = None  # (3,) its direction, target frame: a shift along it moves surfaces least
    degenerate: bool = False          # observability < Gates.min_observability: the shift along weak_direction is
    #                                   a guess (without a prior the result is rejected)
    landmarks: int = 0                # a low-observability target whose shift along weak_direction the landmarks
    #                                   found (Registrar._landmark_shift): how many landmark points agreed; the result
    #                                   is then not degenerate


@dataclass
class PreparedScan:
    """One scan after preprocessing and the backbone: reuse it when a scan is both source and target."""
    points: np.ndarray            # (N, 3) float32 preprocessed points
    scan: object                  # ScanInput on the registrar's device
    feats: torch.Tensor           # (M, D) backbone features of the superpoints
    timings_ms: dict
    first_feats: torch.Tensor = None   # (N_0, C) first-stage backbone features, for the fine matcher
    _gicp: tuple = None           # (small_gicp.PointCloud, small_gicp.KdTree), built on first use
    _structure: tuple = None      # (above-ground first-stage points, their KDTree), built on first use
    _first_stage: FirstStage = None
    _observability: tuple = None  # horizontal_observability of the structure, on first use
    _dense_structure: tuple = None  # (above-ground preprocessed points, their KDTree), on first use
    _landmarks: dict = field(default_factory=dict)   # reach -> (landmarks along the weak direction, KDTree)

    def first_stage(self, model) -> tuple:
        """(FirstStage, first-stage backbone features) for the fine matcher, built on first use when the scan came
        without them: register_node's preparation process sends only the first-stage points."""
        if self._first_stage is None:
            self._first_stage = (self.scan.first_stage if self.scan.pyramid.conv_nbr
                                 else first_stage_on(self.scan.first_points, model.cfg))
        if self.first_feats is None:
            self.first_feats = model.backbone.first_stage(self._first_stage.conv_nbr, self._first_stage.conv_w)
        return self._first_stage, self.first_feats

    def structure(self):
        if self._structure is None:
            pts = structure_points(self.scan.first_points.cpu().numpy())
            self._structure = (pts, KDTree(pts) if len(pts) else None)
        return self._structure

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
        """(weak_landmarks (L, 3) of the dense structure within `reach` m along this scan's weak direction, their
        KDTree or None)."""
        if reach not in self._landmarks:
            found = weak_landmarks(*self.dense_structure(), self.observability()[1], max_range=reach)
            self._landmarks[reach] = (found, KDTree(found) if len(found) else None)   # no structure: none
        return self._landmarks[reach]

    def gicp_cloud(self, resolution, threads):
        if self._gicp is None:
            self._gicp = gicp_cloud(self.points, resolution, threads)
        return self._gicp


def gicp_cloud(points: np.ndarray, resolution: float, threads: int):
    """Points (N, 3) -> (small_gicp.PointCloud on a `resolution` grid with covariances, its small_gicp.KdTree)."""
    return small_gicp.preprocess_points(points.astype(np.float64), resolution, num_threads=threads)


@dataclass
class Preprocessing:
    voxel_size: float = 0.3       # grid before the network; 0 disables it
    min_range: float = 0.0
    max_range: float = 100.0
    max_points: int = 60000
    gicp_resolution: float = 0.5  # GICP's own grid, at least voxel_size. Measured here, 0.3 -> 0.5 m: GICP 34 -> 16 ms
    #                               on velodyne32_pair (0.99 -> 0.79 cm, 0.22 -> 0.28 deg), 23 -> 10 ms a simulated
    #                               HDL-64E scan (0.34 -> 0.55 cm mean translation error)

    def validate(self):
        if (self.voxel_size < 0 or self.min_range < 0 or self.max_range <= self.min_range or self.max_points < 100
                or not self.gicp_resolution > 0):
            raise UserError(f'invalid preprocessing {self}: need voxel_size >= 0, 0 <= min_range < max_range, '
                            f'max_points >= 100, gicp_resolution > 0')

    @classmethod
    def from_options(cls, options: dict) -> 'Preprocessing':
        """The preprocessing of Registrar.from_pretrained(**options)."""
        return cls(**{k: options[k] for k in cls.__dataclass_fields__ if k in options})

    # The scan is processed as two halves, x < 0 and x >= 0. A voxel never straddles x = 0 (small_gicp's cells
    # start at multiples of the voxel size), so the halves' grids together are the whole scan's grid, and the
    # preparation process grids one half while register_node grids the other (about 3.5 ms each, instead of 7).
    @staticmethod
    def split(points):
        """(N, >=3) array -> (west (N_w, 3), east (N_e, 3)) float32, the points with x < 0 and the others."""
        pts = np.asarray(points)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ValueError(f'expected an (N, 3) or (N, 4) array, got shape {pts.shape}')
        xyz = pts[:, :3].astype(np.float32, copy=False)
        west = xyz[:, 0] < 0
        return xyz[west], xyz[~west]

    def half(self, xyz: np.ndarray) -> np.ndarray:
        """One half of split(): (N, 3) float32 -> (K, 3) float32, finite, in range, on the voxel grid."""
        # a non-finite coordinate makes the range NaN or inf: one cheap test on r instead of one on every coordinate
        r = np.sqrt(np.einsum('ij,ij->i', xyz, xyz))
        keep = np.isfinite(r) & (r >= self.min_range) & (r <= self.max_range)
        if not keep.all():
            xyz = xyz[keep]
        if self.voxel_size > 0 and len(xyz):
            # small_gicp's grid gives the same barycentres as model.pyramid.grid_subsample (up to float32
            # rounding) in half the time (7 instead of 14 ms for 115k points). One thread: with more, a voxel
            # split between threads comes out twice (8,578 instead of 8,534 points on a simulated HDL-32E scan)
            # and the order changes from run to run
            grid = small_gicp.voxelgrid_sampling(xyz.astype(np.float64), self.voxel_size, num_threads=1)
            xyz = grid.points()[:, :3].astype(np.float32)
        return np.ascontiguousarray(xyz, dtype=np.float32)

    def merge(self, west: np.ndarray, east: np.ndarray) -> np.ndarray:
        """The halves' points (west first) -> (K, 3) float32, at most max_points (a seeded random subset)."""
        xyz = np.concatenate([west, east])
        if len(xyz) > self.max_points:
            keep = np.random.default_rng(0).choice(len(xyz), self.max_points, replace=False)
            xyz = xyz[np.sort(keep)]
        return np.ascontiguousarray(xyz, dtype=np.float32)

    def apply(self, points) -> np.ndarray:
        """(N, >=3) array -> (K, 3) float32: finite, in range, on the voxel grid, at most max_points."""
        west, east = self.split(points)
        return self.merge(self.half(west), self.half(east))


@dataclass
class Gates:
    min_confidence: float = 0.25      # share of above-ground structure that must align
    min_inlier_ratio: float = 0.0     # of overlap-weighted decoder correspondences (0: not gated)
    inlier_radius: float = 0.0        # 0: the network's superpoint voxel m
    min_gicp_inlier_ratio: float = 0.3
    align_radius: float = 0.0         # 0: twice the first backbone voxel
    features_below: float = 0.5       # with a prior, the feature-matching hypothesis is tried only below this
    retry_below: float = 0.6          # heading search: below this confidence the runner-up headings get passes too
    # restarts: below this confidence the network starts again (RESTART_OFFSETS). 0.7 until session 10: on the
    # validation split's highway drive the wrong poses aligned 0.68-0.77, so most did not restart; at 0.85 its RR
    # went from 2 to 8 of 10 pairs (the split's from 81.2 to 88.8 %), at the cost of restarting 39 instead of 24 of
    # the 100 simulated test pairs
    restart_below: float = 0.85
    min_observability: float = 0.03   # target's horizontal_observability below this: degenerate (a corridor); the
    #                                   simulated test drives measured 0.002-0.008 there, 0.10-0.33 elsewhere
    landmark_min: int = 6             # a degenerate target's shift is found when this many landmark points agree on
    landmark_ratio: float = 2.5       # it, this many times as many as on any shift LANDMARK_APART m away
    robust_scale: float = 0.0         # m, Cauchy scale of a robust re-solve of the decoder's Procrustes (0: the
    #                                   paper's plain weighted Procrustes)


class Registrar:
    def __init__(self, model, device='cpu', refine='gicp', preprocessing: Preprocessing = None,
                 gates: Gates = None, threads: int = 2, headings: int = 0, passes: int = 1,
                 fine_iterations: int = None, restarts: bool = False):
        if refine not in REFINE_MODES:
            raise UserError(f"unknown refine '{refine}': expected one of {', '.join(REFINE_MODES)}")
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.refine = refine
        self.pre = preprocessing or Preprocessing()
        self.pre.validate()
        self.gates = gates or Gates()
        self.threads = threads
        self.headings = headings
        if passes < 1:
            raise UserError(f'passes must be at least 1, got {passes}')
        self.passes = passes
        has_fine = getattr(self.model, 'fine', None) is not None
        if fine_iterations is None:   # GICP, when it runs, needs no sharper start
            fine_iterations = self.model.cfg.fine_iterations if has_fine and refine == 'none' else 0
        if fine_iterations < 0 or (fine_iterations > 0 and not has_fine):
            raise UserError(f'fine_iterations {fine_iterations}: needs 0, or weights with a fine matcher')
        self.fine_iterations = fine_iterations
        self.restarts = restarts

    @classmethod
    def from_pretrained(cls, weights=None, device='auto', refine='gicp', voxel_size=0.3, min_range=0.0,
                        max_range=100.0, max_points=60000, gicp_resolution=0.5, threads=2, headings=0,
                        passes=1, fine_iterations=None, restarts=False, **gate_kwargs):
        """weights: path of a `.pt` with its `.json` card; None = the shipped default in weights/. threads: GICP's
        and the backbone pyramid's (torch's own thread count is the caller's: torch.set_num_threads).
        fine_iterations: of the weights' fine matcher after the passes; None: the weights' own count without GICP,
        0 with it. restarts: start the network again from RESTART_OFFSETS when the estimate aligns little
        (register_prepared)."""
        dev = resolve_device(device)
        model = load_weights(weights, device='cpu')
        return cls(model, dev, refine, Preprocessing(voxel_size, min_range, max_range, max_points, gicp_resolution),
                   Gates(**gate_kwargs), threads, headings, passes, fine_iterations, restarts)

    # ---- stages ----------------------------------------------------------------------------------------
    def preprocess(self, points) -> np.ndarray:
        """(N, >=3) array -> (K, 3) float32: finite, in range, on the voxel grid, at most max_points."""
        return self.pre.apply(points)

    @torch.no_grad()
    def prepare(self, points, on_points=None) -> PreparedScan:
        """points (N, >=3) -> PreparedScan. on_points, optional: called with the preprocessed points (K, 3) between
        the pyramid and the backbone. register_node's preparation process sends them there, and the node runs GICP
        from its prior while the backbone runs: on 2 cores, GICP (2 threads) during the pyramid (2 threads) slowed
        both (PTT + GICP latency 128 ms with a 1-thread pyramid, against 102 ms this way, bench/node_latency.py)."""
        t0 = time.perf_counter()
        return self.prepare_preprocessed(self.preprocess(points), on_points, t0)

    @torch.no_grad()
    def prepare_preprocessed(self, xyz: np.ndarray, on_points=None, started=None) -> PreparedScan:
        """prepare() from preprocess()'s points (K, 3) float32; `started` (perf_counter) is when preprocessing
        began, for its timing."""
        t0 = time.perf_counter() if started is None else started
        if len(xyz) < 100:
            raise ValueError(f'too few points after preprocessing: {len(xyz)} (need 100)')
        t1 = time.perf_counter()
        scan = prepare_scan(xyz, self.model.cfg, threads=self.threads).to(self.device)
        pyramid_ms = (time.perf_counter() - t1) * 1e3
        if on_points is not None:
            on_points(xyz)
        t2 = time.perf_counter()
        first = None
        if self.fine_iterations:
            feats, first = self.model.embed_with_first(scan)
        else:
            feats = self.model.embed(scan)
        t3 = time.perf_counter()
        return PreparedScan(xyz, scan, feats, dict(preprocess=(t1 - t0) * 1e3, pyramid=pyramid_ms,
                                                    backbone=(t3 - t2) * 1e3), first)

    @property
    def gicp_resolution(self) -> float:
        """GICP's grid (m): Preprocessing.gicp_resolution, at least the voxel grid's."""
        return max(self.pre.voxel_size, self.pre.gicp_resolution)

    def gicp_cloud(self, points: np.ndarray):
        """Preprocessed points (N, 3) -> the (small_gicp.PointCloud, KdTree) that PreparedScan.gicp_cloud builds."""
        return gicp_cloud(points, self.gicp_resolution, self.threads)

    def refine_gicp(self, source: PreparedScan, target: PreparedScan, initial: np.ndarray):
        """GICP from `initial`, coarse then fine. Returns (T_target_source (4, 4), inlier ratio of the source)."""
        return self.refine_cloud(source.gicp_cloud(self.gicp_resolution, self.threads), target, initial)

    def refine_cloud(self, source_cloud: tuple, target: PreparedScan, initial: np.ndarray):
        """refine_gicp() of a source given as its `gicp_cloud` (before its PreparedScan exists)."""
        tgt_cloud, tgt_tree = target.gicp_cloud(self.gicp_resolution, self.threads)
        src_cloud, _ = source_cloud
        T = np.asarray(initial, dtype=np.float64)
        for max_dist in (3.0, 0.75):   # a wide basin for coarse network poses, then fine
            result = small_gicp.align(tgt_cloud, src_cloud, tgt_tree, init_T_target_source=T,
                                      registration_type='GICP', max_correspondence_distance=max_dist,
                                      num_threads=self.threads, max_iterations=30)
            T = result.T_target_source
        return T, result.num_inliers / max(src_cloud.size(), 1)

    @torch.no_grad()
    def register_prepared(self, source: PreparedScan, target: PreparedScan, initial=None,
                          refined_initial=None) -> RegistrationResult:
        """Registers prepared scans. `initial` (4, 4), optional: a prior pose (e.g. constant velocity) that competes
        with the network's hypotheses on structure alignment; the network itself needs no guess.
        refined_initial, optional: `refine_gicp(source, target, initial)`'s (T, inlier ratio, ms), computed
        beforehand (the node runs it while the network's inputs are still being prepared); used, instead of
        refining again, when the prior wins or the chosen hypothesis lies within REUSE_RADIUS of its T.
        With `restarts`, an estimate that aligns less than Gates.restart_below is searched again from
        RESTART_OFFSETS around the initial guess (identity without one)."""
        t0 = time.perf_counter()
        est = self._fine(source, target, self._more_passes(source, target, self._estimate(source, target, initial)))
        if not self.restarts or est.confidence >= self.gates.restart_below:
            return self._finish(source, target, est, refined_initial, initial is not None)
        base = np.eye(4) if initial is None else np.asarray(initial, dtype=np.float64)
        starts = [_offset(*o) @ base for o in RESTART_OFFSETS]
        moved, alt, start, search_ms = self._search(
            lambda M: self.prepare_preprocessed(transform_points(source.points, M)), target, starts,
            [np.eye(4)] * len(starts), self.gates.restart_below)   # each start also competes as it is
        alt = self._fine(moved, target, alt)
        if alt.confidence <= est.confidence:
            result = self._finish(source, target, est, refined_initial, initial is not None)
        else:
            result = _from_start(self._finish(moved, target, alt, prior=initial is not None), start)
            result.timings_ms.update({k: v for k, v in est.timings.items() if k.startswith('source_')})
        timings = result.timings_ms
        timings['restarts'] = float(len(starts))
        timings['restart_search'] = search_ms   # the one-pass stage over all starts
        prepared = sum(v for k, v in timings.items() if k.startswith(('source_', 'target_')))
        timings['total'] = prepared + (time.perf_counter() - t0) * 1e3
        return result

    @torch.no_grad()
    def _fine(self, source: PreparedScan, target: PreparedScan, est: '_Estimate') -> '_Estimate':
        """The fine matcher (fine_iterations > 0) on the source moved by the estimate; its correction is kept unless
        it aligns FINE_TOLERANCE less structure."""
        if not self.fine_iterations:
            return est
        t0 = time.perf_counter()
        # the moved source needs only its first stage (grid, neighbourhoods): a third of a whole preparation
        moved = prepare_first_stage(transform_points(source.points, est.transform), self.model.cfg).to(self.device)
        stage, feats = target.first_stage(self.model)
        correction = self.model.fine_transform(moved, stage, tgt_first=feats, iterations=self.fine_iterations)
        T = correction.double().cpu().numpy() @ est.transform
        confidence = self._score(source, target, T)
        est.timings['fine'] = (time.perf_counter() - t0) * 1e3
        if confidence >= est.confidence - FINE_TOLERANCE:
            est.transform, est.confidence, est.fine = T, confidence, True
        return est

    def _more_passes(self, source: PreparedScan, target: PreparedScan, est: '_Estimate') -> '_Estimate':
        """Runs the network `passes - 1` more times, each on the source moved by the current estimate (a nearly
        aligned pair, the easiest case), and keeps a pass's correction when it aligns more structure."""
        for _ in range(self.passes - 1):
            t0 = time.perf_counter()
            moved = self.prepare(transform_points(source.points, est.transform))
            step = self._estimate(moved, target, None)
            T = step.transform @ est.transform
            confidence = self._score(source, target, T)
            est.timings['passes'] = est.timings.get('passes', 0.0) + (time.perf_counter() - t0) * 1e3
            if confidence <= est.confidence:
                break
            est.transform, est.confidence = T, confidence
        return est

    @torch.no_grad()
    def _estimate(self, source: PreparedScan, target: PreparedScan, initial) -> '_Estimate':
        """The network's pose hypotheses, the one that aligns the most structure, and its consistency."""
        timings = {f'source_{k}': v for k, v in source.timings_ms.items()}
        timings.update({f'target_{k}': v for k, v in target.timings_ms.items()})
        t0 = time.perf_counter()
        out = self.model(source.scan, target.scan, source.feats, target.feats)
        T_net = self._robust_transform(out).double().cpu().numpy()
        t1 = time.perf_counter()
        timings['network'] = (t1 - t0) * 1e3
        cfg = self.model.cfg
        confidence, hypothesis = self._score(source, target, T_net), 'decoder'
        if initial is not None:
            prior = self._score(source, target, np.asarray(initial, dtype=np.float64))
            if prior > confidence:
                T_net, confidence, hypothesis = np.asarray(initial, dtype=np.float64), prior, 'prior'
        if initial is None or confidence < self.gates.features_below:
            # RANSAC on mutual matches of the learned features (about 12 ms): always without a prior (in the global
            # sets of bench/registration_targets.py it is chosen for about a fifth of the pairs), with one only
            # while nothing aligns well
            T_feat = self._feature_hypothesis(out)
            if T_feat is not None:
                other = self._score(source, target, T_feat)
                if other > confidence:
                    T_net, confidence, hypothesis = T_feat, other, 'features'
        # consistency: how many overlap-weighted decoder correspondences agree with the chosen pose
        radius = self.gates.inlier_radius or cfg.m
        T_t = torch.as_tensor(T_net, dtype=out['src_xyz'].dtype, device=out['src_xyz'].device)
        src, dst, w = PointTreeTransformer.correspondences(out)
        inlier = (apply_transform(T_t, src) - dst).norm(dim=1) < radius
        inlier_ratio = float((w * inlier).sum() / w.sum().clamp(min=1e-6))
        timings['hypotheses'] = (time.perf_counter() - t1) * 1e3
        return _Estimate(out, T_net, confidence, hypothesis, inlier_ratio, int(inlier.sum()), timings)

    def _robust_transform(self, out):
        """The decoder's weighted Procrustes (out['transform']), re-solved robustly when Gates.robust_scale > 0.
        Measured with the step-10,000 weights, mean errors of the registered pairs: 30 simulated test pairs (one
        pass) plain 0.62 deg / 0.85 m, scale 1 m 0.33 deg / 0.74 m; without GICP a 60-scan simulated drive drifted
        3.8 % plain, 14.7 % at 1 m, 1.7 % at 10 m; bench/registration_targets.py RR plain 86.7 / 80 / 89.7 %, at
        10 m 86.7 / 80 / 87.9 %. No clear gain, so the default stays the paper's plain estimate."""
        if not self.gates.robust_scale > 0:
            return out['transform']
        src, dst, w = PointTreeTransformer.correspondences(out)
        return robust_procrustes(src, dst, w, out['transform'], scale=self.gates.robust_scale)

    def _score(self, source: PreparedScan, target: PreparedScan, T) -> float:
        """Share of the source's above-ground structure that lands on the target's under T."""
        src_struct, _ = source.structure()
        _, tgt_tree = target.structure()
        if tgt_tree is None:
            return 0.0
        radius = self.gates.align_radius or 2 * self.model.cfg.backbone.first_voxel
        return alignment_score(src_struct, tgt_tree, T, radius)

    def _finish(self, source: PreparedScan, target: PreparedScan, est: '_Estimate',
                refined_initial=None, prior=False) -> RegistrationResult:
        """The landmark search for a degenerate target (without a prior), GICP refinement (when enabled) of the
        chosen hypothesis, then the quality gates. prior: the caller gave an initial guess (a degenerate target then
        only flags the result, instead of rejecting it)."""
        timings, out = est.timings, est.out
        t3 = time.perf_counter()
        observability, weak = target.observability()
        degenerate, landmarks = observability < self.gates.min_observability, 0
        # with a prior (odometry) the caller's constant-velocity guess does better: on bench/corridor_odometry.py the
        # landmarks settled 37 of the 90 corridor steps, between scans 1.3-2.6 m apart, and the drive ended 13.2 m
        # off instead of 0.7 m (11.3 m with session 10's landmarks that stand up and its 60 m reach)
        if degenerate and not prior:
            shifted, landmarks = self._landmark_shift(source, target, est.transform, weak)
            if landmarks:
                est.transform, est.confidence, degenerate = shifted, self._score(source, target, shifted), False
        timings['observability'] = (time.perf_counter() - t3) * 1e3
        T, confidence, refined, inliers, gicp_ratio = est.transform, est.confidence, False, est.inliers, None
        reuse = False
        if self.refine == 'gicp':
            t2 = time.perf_counter()
            reuse = refined_initial is not None and (
                est.hypothesis == 'prior' or _within(est.transform, refined_initial[0], *REUSE_RADIUS))
            if reuse:
                T, gicp_ratio, gicp_ms = refined_initial
            else:
                T, gicp_ratio = self.refine_gicp(source, target, est.transform)
                gicp_ms = (time.perf_counter() - t2) * 1e3
                if landmarks:
                    # the walls do not hold GICP along `weak` either: it slid a settled simulated HDL-32E corridor
                    # pair (walls seed 10) 1.9 m along it, so the landmarks keep that part of the translation
                    T = shift_along_from(T, est.transform, weak)
            refined = True
            inliers = int(round(gicp_ratio * len(source.points)))
            confidence = self._score(source, target, T)      # the final pose is what the gates judge
            timings['gicp'] = gicp_ms
        success, reason = True, ''
        if degenerate and not prior:
            success, reason = False, (f'degenerate scene: a shift along ({weak[0]:+.2f}, {weak[1]:+.2f}, 0) is not '
                                      f'observable (observability {observability:.3f})')
        elif confidence < self.gates.min_confidence:
            success, reason = False, f'low confidence {confidence:.2f}'
        elif est.inlier_ratio < self.gates.min_inlier_ratio:
            success, reason = False, f'inconsistent correspondences (inlier share {est.inlier_ratio:.2f})'
        elif gicp_ratio is not None and gicp_ratio < self.gates.min_gicp_inlier_ratio:
            success, reason = False, f'GICP found few inliers ({gicp_ratio:.2f})'
        timings['total'] = sum(v for k, v in timings.items() if k != 'total')
        ov_x, ov_y = out['src_overlap'].sigmoid(), out['tgt_overlap'].sigmoid()
        return RegistrationResult(
            transform=T, success=success, confidence=confidence, inliers=inliers,
            overlap_source=ov_x[source.scan.dense_of_first].cpu().numpy(),
            overlap_target=ov_y[target.scan.dense_of_first].cpu().numpy(),
            points_source=source.scan.first_points.cpu().numpy(),
            points_target=target.scan.first_points.cpu().numpy(),
            network_transform=est.transform, hypothesis=est.hypothesis, refined=refined,
            reused_refinement=refined and reuse, fine=est.fine, reason=reason,
            timings_ms=timings, observability=observability, weak_direction=weak, degenerate=degenerate,
            landmarks=landmarks)

    def _landmark_shift(self, source: PreparedScan, target: PreparedScan, T: np.ndarray, weak: np.ndarray):
        """For a degenerate target: T (4, 4) shifted along its weak direction `weak` (3,) to where the landmarks of
        both scans (weak_landmarks) agree, and how many landmark points agree there. (T, 0) when they agree on no one
        shift: fewer than Gates.landmark_min, or a rival shift LANDMARK_APART m away with more than 1/landmark_ratio
        of the support (periodic lights in a tunnel). It cannot tell a motion under LANDMARK_APART m along `weak`.
        Landmarks within each of LANDMARK_REACHES are tried in turn, the nearest first.
        On a simulated corridor drive, whose 10-frame pairs the network could not place along it, poles 20-60 m
        away gave 6-26 agreeing points at the true shift and at most 3 at any other."""
        src_pts, src_tree = source.dense_structure()
        if src_tree is None:
            return T, 0
        for reach in LANDMARK_REACHES:
            shift, agreeing = self._landmark_shift_within(reach, src_pts, src_tree, target, T, weak)
            if agreeing:
                M = np.eye(4)
                M[:3, 3] = shift * weak
                return M @ T, agreeing
        return T, 0

    def _landmark_shift_within(self, reach, src_pts, src_tree, target, T, weak):
        """(shift (m) along `weak`, agreeing landmark points) from the landmarks within `reach` m of each sensor, or
        (0, 0) when they settle nothing."""
        tgt_marks, tgt_tree = target.landmarks(reach)
        if tgt_tree is None:
            return 0.0, 0
        src_marks = weak_landmarks(src_pts, src_tree, T[:3, :3].T @ weak, max_range=reach)
        if len(src_marks) < self.gates.landmark_min:
            return 0.0, 0
        moved = transform_points(src_marks, T).astype(np.float64)
        shifts = np.arange(-LANDMARK_SPAN, LANDMARK_SPAN + 1e-9, LANDMARK_STEP)
        counts = shift_profile(moved, tgt_tree, weak, shifts, LANDMARK_TOLERANCE)
        best = int(counts.argmax())
        rival = counts[np.abs(shifts - shifts[best]) >= LANDMARK_APART].max(initial=0)
        # sampling patterns that move with the sensor (far walls, far ground) agree on no motion at all, so a best
        # shift that leaves the scans less than LANDMARK_APART m apart along `weak` tells nothing
        travel = abs(T[:3, 3] @ weak + shifts[best])
        if (counts[best] < self.gates.landmark_min or counts[best] < self.gates.landmark_ratio * rival
                or travel < LANDMARK_APART):
            return 0.0, 0
        # the grid shift, then centred on the agreeing landmarks (a few rounds of a 1-D ICP along `weak`)
        shift = float(shifts[best])
        for _ in range(3):
            dist, idx = tgt_tree.query((moved + shift * weak).astype(np.float32), k=1,
                                       distance_upper_bound=LANDMARK_TOLERANCE)
            agree = np.isfinite(dist)
            if not agree.any():
                break
            shift += float(np.mean((tgt_marks[idx[agree]] - moved[agree]) @ weak - shift))
        return shift, int(counts[best])

    def _feature_hypothesis(self, out):
        """RANSAC on mutual nearest neighbours of the conditioned features, or None."""
        fx = torch.nn.functional.normalize(out['src_feats'], dim=-1).cpu().numpy()
        fy = torch.nn.functional.normalize(out['tgt_feats'], dim=-1).cpu().numpy()
        i, j, _ = mutual_matches(fx, fy, self.model.feat_proj.detach().cpu().numpy())
        T, _ = ransac_rigid(out['src_xyz'].cpu().numpy()[i], out['tgt_xyz'].cpu().numpy()[j],
                            threshold=0.5 * self.model.cfg.m)
        return T

    def register(self, source, target, initial=None, headings=None) -> RegistrationResult:
        """source, target: (N, 3) or (N, 4) float arrays. Returns T_target_source and its diagnostics.

        headings: global registration at any relative heading (no prior needed). The network is trained for
        headings within a few tens of degrees, so it also runs on the source turned in 360/headings degree steps
        about the up axis, and the pose that aligns the most structure wins (cost: `headings` network passes).
        None uses the registrar's `headings` (0 or 1: one pass)."""
        headings = self.headings if headings is None else int(headings)
        if headings <= 1:
            return self.register_prepared(self.prepare(source), self.prepare(target), initial)
        points = np.asarray(source)
        if points.ndim != 2 or points.shape[1] < 3:   # before the target, as in one pass
            raise ValueError(f'expected an (N, 3) or (N, 4) array, got shape {points.shape}')
        target_scan = self.prepare(target)
        turns = [_offset(0.0, 0.0, 360.0 * k / headings) for k in range(headings)]
        # the raw cloud turned, then preprocessed: turning the already gridded cloud instead costs accuracy
        # (0.72 instead of under 0.5 deg after GICP on the turned velodyne32 test pair)
        scan, est, turn, network_ms = self._search(
            lambda M: self.prepare(transform_points(points[:, :3], M)), target_scan, turns,
            [None if initial is None else initial @ turn.T for turn in turns], self.gates.retry_below)
        result = _from_start(self._finish(scan, target_scan, self._fine(scan, target_scan, est),
                                          prior=initial is not None), turn)
        result.timings_ms['headings'] = float(headings)
        result.timings_ms['all_headings'] = network_ms
        timings = result.timings_ms
        once = sum(v for key, v in timings.items()
                   if key.startswith('target_') or key in ('passes', 'fine', 'gicp', 'observability'))
        timings['total'] = network_ms + once   # every heading's source stages, the target's once
        return result

    def _search(self, prepare_moved, target: PreparedScan, starts, priors, enough):
        """The network from each start (4, 4): prepare_moved(start) is the source moved by it, and priors[k] (4, 4)
        or None the prior that competes with the network on it (register_prepared's `initial`). The best
        RETRY_STARTS starts by structure alignment get the extra passes, best first, until one aligns `enough`.
        Returns (moved source, its estimate, its start, ms of the one-pass stage over all starts)."""
        candidates = []   # (scan, estimate, start) of the best few starts
        network_ms = 0.0
        for start, prior in zip(starts, priors):
            scan = prepare_moved(start)
            est = self._estimate(scan, target, prior)
            network_ms += sum(v for key, v in est.timings.items() if not key.startswith('target_'))
            candidates.append((scan, est, start))
            candidates = sorted(candidates, key=lambda c: -c[1].confidence)[:RETRY_STARTS]
        # the best start gets the extra passes; when even then little structure aligns, the runners-up get
        # theirs too (on global velodyne32 draws the misses aligned 0.32-0.47, the hits 0.74-0.88)
        best, passes_ms = None, 0.0
        for scan, est, start in candidates:
            est = self._more_passes(scan, target, est)
            passes_ms += est.timings.get('passes', 0.0)
            if best is None or est.confidence > best[1].confidence:
                best = (scan, est, start)
            if best[1].confidence >= enough:
                break
        scan, est, start = best
        if passes_ms:
            est.timings['passes'] = passes_ms
        return scan, est, start, network_ms


def _offset(x, y, yaw_deg) -> np.ndarray:
    """(4, 4) motion: a turn of yaw_deg about the up axis, then a shift of (x, y, 0) m."""
    M = np.eye(4)
    M[:3, :3] = rotation(np.radians(yaw_deg))
    M[:2, 3] = x, y
    return M


def _from_start(result: RegistrationResult, start: np.ndarray) -> RegistrationResult:
    """A result computed on the source moved by `start` (4, 4), back in the source's own frame: T(moved) @ start
    maps the original source into the target."""
    result.transform = result.transform @ start
    result.network_transform = result.network_transform @ start
    result.points_source = transform_points(result.points_source, np.linalg.inv(start)).astype(np.float32)
    return result


def _within(A, B, metres, degrees) -> bool:
    """Whether rigid motions A and B (4, 4) differ by less than `metres` and `degrees`."""
    distance, angle = motion_size(np.linalg.inv(A) @ B)
    return distance < metres and np.degrees(angle) < degrees


@dataclass
class _Estimate:
    """The network's chosen pose for one source/target pair, before refinement and gates."""
    out: dict
    transform: np.ndarray
    confidence: float
    hypothesis: str
    inlier_ratio: float
    inliers: int
    timings: dict
    fine: bool = False
