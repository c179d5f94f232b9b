"""Structure alignment: the score every hypothesis, pass and start is compared by.

Ground aligns under any horizontal shift, so only the above-ground structure tells a right pose from a wrong one.
"""
import numpy as np
from pykdtree.kdtree import KDTree

from ptt_ros.geometry import transform_points


def structure_points(points: np.ndarray, ground_margin: float = 0.4) -> np.ndarray:
    """The points (N, 3) above the ground: everything higher than the 30th height percentile + margin."""
    z = points[:, 2]
    return points[z > np.percentile(z, 30) + ground_margin]


def alignment_score(src_points: np.ndarray, target_tree: KDTree, T: np.ndarray, radius: float) -> float:
    """Share of source points (N, 3) that land within `radius` of a target point under T (0 if none)."""
    if len(src_points) == 0:
        return 0.0
    moved = transform_points(src_points, T).astype(np.float32)
    dist, _ = target_tree.query(moved, k=1, distance_upper_bound=radius)
    return float(np.isfinite(dist).mean())


class Scorer:
    """score(source, target, T): share of the source's above-ground first-stage structure that lands within
    `radius` m of the target's under T (4, 4)."""

    def __init__(self, radius: float):
        self.radius = radius

    def __call__(self, source, target, T) -> float:
        src_struct = source.structure_points()
        _, tgt_tree = target.structure()
        if tgt_tree is None:
            return 0.0
        return alignment_score(src_struct, tgt_tree, T, self.radius)
