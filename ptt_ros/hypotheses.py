"""A second pose hypothesis from the network's features, and geometric scoring to choose between hypotheses.

The decoder's weighted Procrustes is the paper's estimator. Early in training, or on unfamiliar data, mutual
nearest neighbours in the learned (InfoNCE) feature space can be right where the regressed coordinates are not,
so the Registrar also runs RANSAC on them and keeps whichever hypothesis explains more of the target geometry.
"""
import numpy as np
from pykdtree.kdtree import KDTree

from ptt_ros.data.pairs import transform_points


def mutual_matches(feat_src: np.ndarray, feat_tgt: np.ndarray, w_f: np.ndarray = None):
    """Mutual nearest neighbours by bilinear similarity. feat_* (M, D), (N, D) L2-normalised.

    Returns (i (K,), j (K,), score (K,)) index pairs into source and target.
    """
    left = feat_src @ w_f if w_f is not None else feat_src
    sim = left @ feat_tgt.T                                   # (M, N)
    best_j = sim.argmax(axis=1)
    best_i = sim.argmax(axis=0)
    i = np.nonzero(best_i[best_j] == np.arange(len(feat_src)))[0]
    j = best_j[i]
    return i, j, sim[i, j]


def _kabsch_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a, b (H, k, 3) -> rigid T (H, 4, 4) mapping a onto b (unweighted, reflection-safe)."""
    ca, cb = a.mean(1, keepdims=True), b.mean(1, keepdims=True)
    cov = np.einsum('hki,hkj->hij', a - ca, b - cb)
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(np.einsum('hji,hkj->hik', vt, u)))
    d[d == 0] = 1
    diag = np.zeros((len(a), 3, 3))
    diag[:, 0, 0] = diag[:, 1, 1] = 1
    diag[:, 2, 2] = d
    rot = np.einsum('hji,hjk,hlk->hil', vt, diag, u)
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = rot
    T[:, :3, 3] = cb[:, 0] - np.einsum('hij,hj->hi', rot, ca[:, 0])
    return T


def ransac_rigid(src: np.ndarray, dst: np.ndarray, threshold: float, iterations: int = 400, seed: int = 0):
    """Rigid T (4, 4) from putative correspondences src[k] <-> dst[k] (K, 3), and its inlier mask (K,).

    Returns (None, None) with fewer than 3 correspondences."""
    k = len(src)
    if k < 3:
        return None, None
    rng = np.random.default_rng(seed)
    picks = np.stack([rng.choice(k, 3, replace=False) for _ in range(iterations)])
    T = _kabsch_batch(src[picks].astype(np.float64), dst[picks].astype(np.float64))
    moved = np.einsum('hij,kj->hki', T[:, :3, :3], src) + T[:, None, :3, 3]
    inliers = np.linalg.norm(moved - dst[None], axis=-1) < threshold       # (H, K)
    best = int(inliers.sum(1).argmax())
    mask = inliers[best]
    if mask.sum() >= 3:
        T_best = _kabsch_batch(src[None, mask].astype(np.float64), dst[None, mask].astype(np.float64))[0]
        refined = np.linalg.norm(src @ T_best[:3, :3].T + T_best[:3, 3] - dst, axis=1) < threshold
        if refined.sum() >= mask.sum():
            return T_best, refined
    return T[best], mask


def structure_points(points: np.ndarray, ground_margin: float = 0.4) -> np.ndarray:
    """The points (N, 3) above the ground: everything higher than the 30th height percentile + margin.

    Ground aligns under any horizontal shift, so only structure tells a right pose from a wrong one."""
    z = points[:, 2]
    return points[z > np.percentile(z, 30) + ground_margin]


def alignment_score(src_points: np.ndarray, target_tree: KDTree, T: np.ndarray, radius: float) -> float:
    """Share of source points (N, 3) that land within `radius` of a target point under T (0 if none)."""
    if len(src_points) == 0:
        return 0.0
    moved = transform_points(src_points, T).astype(np.float32)
    dist, _ = target_tree.query(moved, k=1, distance_upper_bound=radius)
    return float(np.isfinite(dist).mean())


def horizontal_observability(points: np.ndarray, tree: KDTree, k: int = 12, max_points: int = 1500):
    """How well the surfaces of `points` (N, 3) pin down a horizontal shift: the smallest eigenvalue of the mean of
    n_xy n_xy^T over their local normals n (from each point's k nearest neighbours in `tree`, a KDTree of them;
    at most `max_points` evenly strided points get a normal), and its direction (3,) (z = 0). A shift along that
    direction moves the surfaces least. Above-ground structure of the simulated test drives measured 0.10-0.33 in
    streets and 0.002-0.008 in a featureless corridor."""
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
    those whose surface ends within `gap` radii along it, on either side (poles, wall ends, doorways), in a scene
    whose other surfaces (walls, ground) run along it. Returns (L, 3).

    The radius grows with range (radius_per_metre) because a spinning sensor samples a surface it sees at a grazing
    angle sparsely: at a fixed radius, far wall points in a simulated corridor looked like ends of their own, and
    they move with the sensor. Only points within `max_range` (m, horizontally) count, and only those that stand
    `min_height` m tall: other such points within their radius reach that much higher or lower. The far ground on
    hills, sampled ring by ring, showed flat surface ends of its own (on one simulated corridor pair, those 40-50 m
    out lay within 0.16 m of one height), which made landmarks beyond 40 m mislead."""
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
