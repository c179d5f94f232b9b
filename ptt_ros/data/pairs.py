"""Scan pairs for training and evaluation, from any mix of KittiSequence-like sequences (real or simulated).

A sequence needs `__len__`, `scan(i)` -> (N, 4) float32, `poses` (M, 4, 4) LiDAR-frame and a `name`.
An item is dict(src (N, 4) float32, tgt (M, 4) float32, T (4, 4) float64 T_target_source, seq, i, j):
target = scan i, source = scan j (j > i), so T = inv(pose_i) @ pose_j.
"""
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ptt_ros.errors import UserError
from ptt_ros.geometry import transform_points


@dataclass(frozen=True)
class Augment:
    """Random rigid motion and point noise applied independently to source and target.

    yaw_deg: rotations about z drawn from [-yaw_deg, yaw_deg] (180 = full circle, vehicle data);
    tilt_deg: small roll/pitch; full_rotation: uniform random rotations instead (handheld data);
    jitter_sigma / jitter_clip: Gaussian point noise (m); dropout: fraction of points removed.
    """
    yaw_deg: float = 180.0
    tilt_deg: float = 2.0
    full_rotation: bool = False
    jitter_sigma: float = 0.01
    jitter_clip: float = 0.05
    dropout: float = 0.1

    def rotation(self, rng):
        """(3, 3) random rotation."""
        from scipy.spatial.transform import Rotation
        if self.full_rotation:
            return Rotation.random(random_state=rng).as_matrix()
        yaw = np.radians(rng.uniform(-self.yaw_deg, self.yaw_deg))
        tilt = np.radians(self.tilt_deg) * rng.uniform(-1.0, 1.0, 2)
        return Rotation.from_euler('zyx', [yaw, tilt[0], tilt[1]]).as_matrix()

    def points(self, points, rotation, rng):
        """(N, 4) -> rotated, jittered, thinned (K, 4) float32."""
        keep = rng.random(len(points)) >= self.dropout
        pts = points[keep].astype(np.float64)
        pts[:, :3] = np.einsum('ij,kj->ik', pts[:, :3], rotation)
        noise = np.clip(rng.normal(0.0, self.jitter_sigma, (len(pts), 3)), -self.jitter_clip, self.jitter_clip)
        pts[:, :3] += noise
        return pts.astype(np.float32)


def consecutive_pairs(sequence, offsets=(1,)):
    """[(i, i + k)] for every frame i and offset k."""
    n = len(sequence)
    return [(i, i + k) for k in offsets for i in range(n - k)]


def distance_pairs(sequence, min_distance=10.0, max_gap=100):
    """KITTI registration protocol: from frame i, pair it with the first later frame at least min_distance metres
    away (within max_gap frames), then continue from that frame. -> [(i, j)]."""
    positions = sequence.poses[:, :3, 3]
    pairs, i, n = [], 0, len(sequence)
    while i < n - 1:
        window = positions[i + 1:min(n, i + 1 + max_gap)]
        far = np.flatnonzero(np.linalg.norm(window - positions[i], axis=1) >= min_distance)
        if len(far) == 0:
            i += 1
            continue
        j = i + 1 + int(far[0])
        pairs.append((i, j))
        i = j
    return pairs


def refine_gicp(tgt_xyz, src_xyz, T, voxel=0.25, max_distance=1.0, threads=2):
    """Reference refinement: GICP from T -> refined T_target_source (4, 4)."""
    from ptt_ros.registrar.refine import refine_points
    return refine_points(tgt_xyz, src_xyz, T, voxel, max_distance, threads)[0]


def overlap_labels(src_xyz, tgt_xyz, T, radius):
    """Points with a counterpart within radius after aligning: (src_mask (N,), tgt_mask (M,)) bool.

    src_xyz (N, 3), tgt_xyz (M, 3), T (4, 4) T_target_source.
    """
    src = transform_points(src_xyz, T)
    tgt = np.asarray(tgt_xyz, np.float64)[:, :3]
    d_src, _ = cKDTree(tgt).query(src, distance_upper_bound=radius)
    d_tgt, _ = cKDTree(src).query(tgt, distance_upper_bound=radius)
    return np.isfinite(d_src), np.isfinite(d_tgt)


class PairDataset:
    """Pairs over sequences: consecutive pairs `offsets` frames apart, or (min_distance set) the KITTI protocol.

    augment: an Augment or None; refine: 'gicp' to refine ground truth with GICP (cached per pair); cache: how
    many scans to keep in memory (simulated scans are computed on demand);
    set_epoch(e) changes the augmentation draw; everything is seeded.
    """

    def __init__(self, sequences, offsets=(1,), min_distance=None, augment=None, refine=None, seed=0, cache=8):
        if not sequences:
            raise UserError('PairDataset needs at least one sequence')
        if refine not in (None, 'gicp'):
            raise UserError(f'refine must be None or "gicp", got {refine!r}')
        self.sequences = list(sequences)
        self.augment, self.refine, self.seed, self.epoch = augment, refine, int(seed), 0
        self.index = []
        for s, seq in enumerate(self.sequences):
            pairs = distance_pairs(seq, min_distance) if min_distance else consecutive_pairs(seq, offsets)
            self.index += [(s, i, j) for i, j in pairs]
        self._refined = {}
        self._cache, self._cache_size = OrderedDict(), int(cache)

    def _scan(self, s, i):
        """Scan i of sequence s, kept in a small LRU cache (a scan is the target of one pair, the source of another)."""
        key = (s, i)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        points = self.sequences[s].scan(i)
        if self._cache_size > 0:
            self._cache[key] = points
            if len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return points

    def set_epoch(self, epoch):
        self.epoch = int(epoch)

    def __len__(self):
        return len(self.index)

    def ground_truth(self, k, tgt=None, src=None):
        """T_target_source of pair k (GICP-refined when refine='gicp')."""
        s, i, j = self.index[k]
        seq = self.sequences[s]
        T = np.linalg.inv(seq.poses[i]) @ seq.poses[j]
        if self.refine == 'gicp':
            if k not in self._refined:
                tgt = self._scan(s, i) if tgt is None else tgt
                src = self._scan(s, j) if src is None else src
                self._refined[k] = refine_gicp(tgt[:, :3], src[:, :3], T)
            T = self._refined[k]
        return T

    def __getitem__(self, k):
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        k %= len(self)
        s, i, j = self.index[k]
        seq = self.sequences[s]
        tgt, src = self._scan(s, i), self._scan(s, j)
        T = self.ground_truth(k, tgt, src)
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, self.epoch, k])
            r_src, r_tgt = self.augment.rotation(rng), self.augment.rotation(rng)
            src = self.augment.points(src, r_src, rng)
            tgt = self.augment.points(tgt, r_tgt, rng)
            a_src, a_tgt = np.eye(4), np.eye(4)
            a_src[:3, :3], a_tgt[:3, :3] = r_src, r_tgt
            T = a_tgt @ T @ a_src.T
        else:
            src, tgt = src.copy(), tgt.copy()                   # callers may edit them; the cache keeps its own
        return dict(src=src, tgt=tgt, T=T, seq=getattr(seq, 'name', str(s)), i=i, j=j)
