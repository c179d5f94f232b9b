"""A pose hypothesis from the network's features: RANSAC on mutual nearest neighbours in the learned feature space.

Where the decoder's regressed coordinates are wrong (unfamiliar data), feature matches can still be right; the
Registrar keeps whichever hypothesis aligns more structure.
"""
import numpy as np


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


def kabsch_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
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
    T = kabsch_batch(src[picks].astype(np.float64), dst[picks].astype(np.float64))
    moved = np.einsum('hij,kj->hki', T[:, :3, :3], src) + T[:, None, :3, 3]
    inliers = np.linalg.norm(moved - dst[None], axis=-1) < threshold       # (H, K)
    best = int(inliers.sum(1).argmax())
    mask = inliers[best]
    if mask.sum() >= 3:
        T_best = kabsch_batch(src[None, mask].astype(np.float64), dst[None, mask].astype(np.float64))[0]
        refined = np.linalg.norm(src @ T_best[:3, :3].T + T_best[:3, 3] - dst, axis=1) < threshold
        if refined.sum() >= mask.sum():
            return T_best, refined
    return T[best], mask


def feature_hypothesis(out: dict, feat_proj: np.ndarray, superpoint_voxel: float):
    """RANSAC (threshold half the superpoint voxel) on mutual matches of the network output's conditioned
    features: T (4, 4) or None."""
    import torch
    fx = torch.nn.functional.normalize(out['src_feats'], dim=-1).cpu().numpy()
    fy = torch.nn.functional.normalize(out['tgt_feats'], dim=-1).cpu().numpy()
    i, j, _ = mutual_matches(fx, fy, feat_proj)
    T, _ = ransac_rigid(out['src_xyz'].cpu().numpy()[i], out['tgt_xyz'].cpu().numpy()[j],
                        threshold=0.5 * superpoint_voxel)
    return T
