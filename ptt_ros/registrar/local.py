"""The local hypothesis: mutual nearest neighbours of one backbone stage's features (local geometry, which transfers
from simulated to real scans where the encoder's global context does not), pruned by max clique and solved by GNC
(KISS-Matcher's `prune_and_solve`, a solver that survives 90 % outliers). Coarse to fine (`patch_hypothesis`): the
superpoint pairs that match best say where to look, and a finer stage is matched inside their patches only, which
leaves far fewer wrong matches than matching it over the whole scans.

Every way it can fail (too few matches, too few inliers, matches on one line, a solver error) drops the hypothesis
with its reason; nothing here raises on data."""
from dataclasses import dataclass

import numpy as np
from pykdtree.kdtree import KDTree

from ptt_ros.registrar.config import LocalConfig


@dataclass
class LocalSolve:
    """transform (4, 4) T_target_source or None (dropped, `reason` says why); matches: mutual matches;
    inliers: the solver's inliers."""
    transform: np.ndarray
    matches: int
    inliers: int
    reason: str = ''


def unit_rows(f: np.ndarray) -> np.ndarray:
    """f (M, C) with each row scaled to length 1 (a zero row stays zero)."""
    return f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)


def cosine_similarity(fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """fx (M, C), fy (N, C) -> (M, N) cosine similarities."""
    return unit_rows(fx) @ unit_rows(fy).T


def mutual_matches(fx: np.ndarray, fy: np.ndarray):
    """Mutual nearest neighbours by cosine similarity. fx (M, C), fy (N, C) -> (i (K,), j (K,)) into each."""
    sim = cosine_similarity(fx, fy)
    best_j = sim.argmax(axis=1)
    # a row's best is mutual where it is also its column's first maximum (argmax's choice among equals): numpy's
    # max down the columns is vectorised, its argmax there is not (2.3k x 2.3k: 2 ms against 67)
    col_max = sim.max(axis=0)
    i = np.nonzero(sim[np.arange(len(fx)), best_j] >= col_max[best_j])[0]
    j = best_j[i]
    at_max = sim[:, j] == col_max[j]                  # (M, K): equal features tie
    tied = at_max.sum(axis=0) > 1
    if tied.any():
        keep = ~tied
        keep[tied] = at_max[:, tied].argmax(axis=0) == i[tied]
        i = i[keep]
    return i, best_j[i]


def collinear(points: np.ndarray, tolerance: float) -> bool:
    """Whether points (K, 3) lie within `tolerance` m of one line (a rotation about it is then unknown)."""
    centred = points - points.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False) / np.sqrt(max(len(points), 1))
    return bool(len(spread) < 2 or spread[1] < tolerance)


def solve(src: np.ndarray, dst: np.ndarray, noise_bound: float, quatro: bool = False):
    """KISS-Matcher's max clique + GNC (with `quatro`: Quatro, yaw and translation only) on putative matches
    src[k] <-> dst[k] (K, 3): (T (4, 4) or None, inliers)."""
    import kiss_matcher
    # no clamping: the clamp prints a warning on every call and shrinks the bound to 1 m
    config = kiss_matcher.KISSMatcherConfig(noise_bound, enable_noise_bound_clamping=False)
    config.use_quatro = bool(quatro)
    matcher = kiss_matcher.KISSMatcher(config)
    solution = matcher.prune_and_solve(np.ascontiguousarray(src, dtype=np.float32),
                                       np.ascontiguousarray(dst, dtype=np.float32))
    if not solution.valid:
        return None, 0
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(solution.rotation), np.asarray(solution.translation).reshape(3)
    return T, int(matcher.get_num_final_inliers())


def beyond(points: np.ndarray, feats: np.ndarray, radius: float):
    """The points (K, 3) and features (K, C) at least `radius` m from the sensor's vertical axis; all of them where
    fewer than half lie that far (a scan of a small room)."""
    keep = np.hypot(points[:, 0], points[:, 1]) >= radius
    return (points[keep], feats[keep]) if 2 * keep.sum() >= len(points) else (points, feats)


SOLVERS = {'gnc': (False,), 'quatro': (True,), 'both': (False, True)}   # local.solver: use_quatro of each solve


def local_hypothesis(src_points: np.ndarray, src_feats: np.ndarray, tgt_points: np.ndarray,
                     tgt_feats: np.ndarray, cfg: LocalConfig) -> list:
    """Points (M, 3), (N, 3) of the matched stage with their features (M, C), (N, C), each in its sensor's frame
    -> [LocalSolve] of each solver of cfg.solver, on the same matches."""
    if cfg.min_range > 0:
        src_points, src_feats = beyond(src_points, src_feats, cfg.min_range)
        tgt_points, tgt_feats = beyond(tgt_points, tgt_feats, cfg.min_range)
    if len(src_points) < cfg.min_matches or len(tgt_points) < cfg.min_matches:
        return [LocalSolve(None, 0, 0, f'too few points on the stage grid ({len(src_points)}, {len(tgt_points)})')]
    if not all(np.isfinite(a).all() for a in (src_points, src_feats, tgt_points, tgt_feats)):
        return [LocalSolve(None, 0, 0, 'non-finite points or features')]
    i, j = mutual_matches(src_feats, tgt_feats)
    return solved_matches(src_points[i], tgt_points[j], cfg, 'mutual matches')


def solved_matches(src: np.ndarray, dst: np.ndarray, cfg: LocalConfig, kind: str) -> list:
    """Matches src[k] <-> dst[k] (K, 3) through each solver of cfg.solver -> [LocalSolve], or one dropped with its
    reason (too few of this `kind` of matches, all on one line)."""
    if len(src) < cfg.min_matches:
        return [LocalSolve(None, len(src), 0, f'too few {kind} ({len(src)}, needs {cfg.min_matches})')]
    if collinear(src, cfg.noise_bound) or collinear(dst, cfg.noise_bound):
        return [LocalSolve(None, len(src), 0, 'the matches lie on one line')]
    return [solved(src, dst, cfg, quatro) for quatro in SOLVERS[cfg.solver]]


DUAL_TEMPERATURE = 0.1   # of the dual softmax that ranks superpoint pairs (GeoTransformer's coarse matching)
PATCH_POINTS = 24        # at most this many finer-stage points a patch


def dual_softmax_pairs(fx: np.ndarray, fy: np.ndarray, count: int):
    """The `count` pairs (i (K,), j (K,)) of rows of fx (M, C) and fy (N, C) with the highest dual-softmax score
    (the product of the softmaxes of the cosine similarity along each axis), best first."""
    e = np.exp((cosine_similarity(fx, fy) - 1.0) / DUAL_TEMPERATURE)
    score = (e / e.sum(axis=1, keepdims=True)) * (e / e.sum(axis=0, keepdims=True))
    count = min(count, score.size)
    best = np.argpartition(-score.ravel(), count - 1)[:count]
    best = best[np.argsort(-score.ravel()[best], kind='stable')]
    return np.unravel_index(best, score.shape)


def patches(centres: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """(M, PATCH_POINTS) int64: the nearest points (N, 3) within `radius` of each centre (M, 3); padding N."""
    k = min(PATCH_POINTS, len(points))
    _, idx = KDTree(points).query(np.ascontiguousarray(centres, dtype=np.float32), k=k, distance_upper_bound=radius)
    idx = idx.reshape(len(centres), k).astype(np.int64)
    idx[idx >= len(points)] = len(points)
    return idx


def patch_matches(src_patches: np.ndarray, src_feats: np.ndarray, tgt_patches: np.ndarray, tgt_feats: np.ndarray):
    """Mutual nearest neighbours by cosine similarity inside each pair of patches: src_patches, tgt_patches (K, P)
    into the features (M, C), (N, C) (padding M, N) -> the distinct matches (i (L,), j (L,))."""
    padded = lambda f: np.vstack([unit_rows(f), np.zeros((1, f.shape[1]), f.dtype)])  # noqa: E731
    fs, ft = padded(src_feats)[src_patches], padded(tgt_feats)[tgt_patches]    # (K, P, C)
    sim = fs @ ft.transpose(0, 2, 1)                                            # (K, P, Q)
    sim[src_patches == len(src_feats)] = -np.inf
    sim.transpose(0, 2, 1)[tgt_patches == len(tgt_feats)] = -np.inf
    best_q, best_p = sim.argmax(axis=2), sim.argmax(axis=1)                     # (K, P), (K, Q)
    k, p = np.nonzero(np.take_along_axis(best_p, best_q, axis=1) == np.arange(sim.shape[1])[None])
    q = best_q[k, p]
    i, j = src_patches[k, p], tgt_patches[k, q]
    keep = (i < len(src_feats)) & (j < len(tgt_feats))
    pairs = np.unique(i[keep] * (len(tgt_feats) + 1) + j[keep])   # a match found in two patch pairs counts once
    return pairs // (len(tgt_feats) + 1), pairs % (len(tgt_feats) + 1)


def patch_correspondences(coarse: tuple, fine: tuple, cfg: LocalConfig):
    """Coarse to fine: coarse and fine are (src points (M, 3), src features (M, C), tgt points (N, 3), tgt
    features (N, C)) of two stages, each in its sensor's frame. The cfg.patch_pairs superpoint pairs of the coarse
    stage that match best, then mutual matches of the fine stage inside each pair's patches (points within
    cfg.patch_radius) -> (src (L, 3), dst (L, 3)) the matched fine points, or why there are none (str)."""
    (cs, fcs, ct, fct), (ps, fps, pt, fpt) = coarse, fine
    if cfg.min_range > 0:
        (cs, fcs), (ct, fct) = beyond(cs, fcs, cfg.min_range), beyond(ct, fct, cfg.min_range)
        (ps, fps), (pt, fpt) = beyond(ps, fps, cfg.min_range), beyond(pt, fpt, cfg.min_range)
    if min(len(cs), len(ct), len(ps), len(pt)) < cfg.min_matches:
        return 'too few points for patches'
    if not all(np.isfinite(a).all() for a in (cs, fcs, ct, fct, ps, fps, pt, fpt)):
        return 'non-finite points or features'
    a, b = dual_softmax_pairs(fcs, fct, cfg.patch_pairs)
    i, j = patch_matches(patches(cs, ps, cfg.patch_radius)[a], fps, patches(ct, pt, cfg.patch_radius)[b], fpt)
    return ps[i], pt[j]


def patch_hypothesis(coarse: tuple, fine: tuple, cfg: LocalConfig) -> list:
    """patch_correspondences(coarse, fine, cfg) solved as local_hypothesis solves its matches -> [LocalSolve]."""
    found = patch_correspondences(coarse, fine, cfg)
    if isinstance(found, str):
        return [LocalSolve(None, 0, 0, found)]
    return solved_matches(*found, cfg, 'patch matches')


def solved(src: np.ndarray, dst: np.ndarray, cfg: LocalConfig, quatro: bool) -> LocalSolve:
    """One solve of the matches src[k] <-> dst[k] (K, 3) as a LocalSolve, dropped with its reason."""
    try:
        T, inliers = solve(src, dst, cfg.noise_bound, quatro)
    except (RuntimeError, ValueError) as error:   # the binding's errors; the other hypotheses still compete
        return LocalSolve(None, len(src), 0, f'solver error: {error}')
    if T is None or inliers < cfg.min_inliers or not np.isfinite(T).all():
        return LocalSolve(None, len(src), inliers, f'too few solver inliers ({inliers}, needs {cfg.min_inliers})')
    return LocalSolve(T, len(src), inliers)
