"""Degenerate scenes: how well a target's structure pins down a horizontal shift, and the landmarks (poles, wall
ends) that can still show the shift along its weak direction when its surfaces cannot (a corridor)."""
import numpy as np
from pykdtree.kdtree import KDTree

from ptt_ros.geometry import transform_points
from ptt_ros.registrar.config import LandmarkConfig


def horizontal_observability(points: np.ndarray, tree: KDTree, k: int = 12, max_points: int = 1500):
    """How well the surfaces of `points` (N, 3) pin down a horizontal shift: the smallest eigenvalue of the mean of
    n_xy n_xy^T over their local normals n (from each point's k nearest neighbours in `tree`, a KDTree of them;
    at most `max_points` evenly strided points get a normal), and its direction (3,) (z = 0). A shift along that
    direction moves the surfaces least."""
    if len(points) < k:
        return 0.0, np.array([1.0, 0.0, 0.0])
    _, idx = tree.query(points[::max(1, -(-len(points) // max_points))], k=k)
    near = points[idx].astype(np.float64)                       # (N, k, 3)
    near -= near.mean(axis=1, keepdims=True)
    normals = np.linalg.eigh(np.einsum('nki,nkj->nij', near, near))[1][:, :, 0]
    info = np.einsum('ni,nj->ij', normals[:, :2], normals[:, :2]) / len(normals)
    values, vectors = np.linalg.eigh(info)
    return float(values[0]), np.array([vectors[0, 0], vectors[1, 0], 0.0])


def weak_landmarks(points: np.ndarray, tree: KDTree, direction: np.ndarray, radius: float = 0.45,
                   radius_per_metre: float = 0.02, gap: float = 2.2, max_range: float = 60.0,
                   min_height: float = 0.5) -> np.ndarray:
    """The points of `points` (N, 3) (with `tree`, their KDTree) that show where along `direction` (3,) a scan is:
    those whose surface ends within `gap` radii along it, on either side (poles, wall ends, doorways). Returns
    (L, 3).

    The radius grows with range (radius_per_metre): a spinning sensor samples a surface it sees at a grazing angle
    sparsely, and far wall points would otherwise look like ends of their own, which move with the sensor. Only
    points within `max_range` (m, horizontally) count, and only those that stand `min_height` m tall (other such
    points within their radius reach that much higher or lower): far ground on hills, sampled ring by ring, shows
    flat surface ends of its own."""
    if len(points) == 0:
        return points[:0]
    reach = np.linalg.norm(points[:, :2], axis=1)
    r = np.maximum(radius, radius_per_metre * reach)
    step = (gap * r)[:, None] * np.asarray(direction, dtype=np.float64)
    ahead, _ = tree.query((points + step).astype(np.float32), k=1)
    behind, _ = tree.query((points - step).astype(np.float32), k=1)
    keep = ((ahead > r) | (behind > r)) & (reach < max_range)
    found, r = points[keep], r[keep]
    if min_height <= 0:
        return found
    if len(found) < 2:   # one point stands no height
        return found[:0]
    flat = np.ascontiguousarray(found[:, :2])
    dist, idx = KDTree(flat).query(flat, k=min(16, len(found)), distance_upper_bound=float(r.max()))
    near = np.isfinite(dist) & (dist <= r[:, None])
    z = np.where(near, found[np.minimum(idx, len(found) - 1), 2], np.nan)
    return found[np.nanmax(z, axis=1) - np.nanmin(z, axis=1) >= min_height]


def shift_profile(moved: np.ndarray, tgt_tree: KDTree, direction: np.ndarray, shifts: np.ndarray,
                  tolerance: float = 0.5) -> np.ndarray:
    """How many of the points `moved` (L, 3), already in the target frame, land within `tolerance` of a point of
    `tgt_tree` once shifted by each of `shifts` (K,) m along `direction` (3,). Returns (K,) counts."""
    counts = np.zeros(len(shifts), dtype=np.int64)
    for i, s in enumerate(shifts):
        dist, _ = tgt_tree.query((moved + s * direction).astype(np.float32), k=1, distance_upper_bound=tolerance)
        counts[i] = np.isfinite(dist).sum()
    return counts


def landmark_shift(source, target, T: np.ndarray, weak: np.ndarray, cfg: LandmarkConfig):
    """For a degenerate target (PreparedScan): T (4, 4) shifted along its weak direction `weak` (3,) to where the
    landmarks of both scans agree, and how many landmark points agree there; (T, 0) when they settle nothing.
    Landmarks within each of cfg.reaches are tried in turn, the nearest first."""
    src_pts, src_tree = source.dense_structure()
    if src_tree is None:
        return T, 0
    for reach in cfg.reaches:
        shift, agreeing = _shift_within(reach, src_pts, src_tree, target, T, weak, cfg)
        if agreeing:
            M = np.eye(4)
            M[:3, 3] = shift * weak
            return M @ T, agreeing
    return T, 0


def _shift_within(reach, src_pts, src_tree, target, T, weak, cfg: LandmarkConfig):
    """(shift (m) along `weak`, agreeing landmark points) from the landmarks within `reach` m of each sensor, or
    (0, 0) when fewer than cfg.min_points agree or a rival shift cfg.apart m away has more than 1/cfg.ratio of the
    support (periodic lights in a tunnel)."""
    tgt_marks, tgt_tree = target.landmarks(reach)
    if tgt_tree is None:
        return 0.0, 0
    src_marks = weak_landmarks(src_pts, src_tree, T[:3, :3].T @ weak, max_range=reach)
    if len(src_marks) < cfg.min_points:
        return 0.0, 0
    moved = transform_points(src_marks, T).astype(np.float64)
    shifts = np.arange(-cfg.span, cfg.span + 1e-9, cfg.step)
    counts = shift_profile(moved, tgt_tree, weak, shifts, cfg.tolerance)
    best = int(counts.argmax())
    rival = counts[np.abs(shifts - shifts[best]) >= cfg.apart].max(initial=0)
    # sampling patterns that move with the sensor (far walls, far ground) agree on no motion at all, so a best
    # shift that leaves the scans less than `apart` m apart along `weak` tells nothing
    travel = abs(T[:3, 3] @ weak + shifts[best])
    if counts[best] < cfg.min_points or counts[best] < cfg.ratio * rival or travel < cfg.apart:
        return 0.0, 0
    # the grid shift, then centred on the agreeing landmarks (a few rounds of a 1-D ICP along `weak`)
    shift = float(shifts[best])
    for _ in range(3):
        dist, idx = tgt_tree.query((moved + shift * weak).astype(np.float32), k=1,
                                   distance_upper_bound=cfg.tolerance)
        agree = np.isfinite(dist)
        if not agree.any():
            break
        shift += float(np.mean((tgt_marks[idx[agree]] - moved[agree]) @ weak - shift))
    return shift, int(counts[best])
