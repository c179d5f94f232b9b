"""The local hypothesis: mutual nearest neighbours of one backbone stage's features (local geometry, which transfers
from simulated to real scans where the encoder's global context does not), pruned by max clique and solved by GNC
(KISS-Matcher's `prune_and_solve`, a solver that survives 90 % outliers).

Every way it can fail (too few matches, too few inliers, matches on one line, a solver error) drops the hypothesis
with its reason; nothing here raises on data."""
from dataclasses import dataclass

import numpy as np

from ptt_ros.registrar.config import LocalConfig


@dataclass
class LocalSolve:
    """transform (4, 4) T_target_source or None (dropped, `reason` says why); matches: mutual matches;
    inliers: the solver's inliers."""
    transform: np.ndarray
    matches: int
    inliers: int
    reason: str = ''


def cosine_similarity(fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """fx (M, C), fy (N, C) -> (M, N) cosine similarities."""
    fx = fx / np.maximum(np.linalg.norm(fx, axis=1, keepdims=True), 1e-12)
    fy = fy / np.maximum(np.linalg.norm(fy, axis=1, keepdims=True), 1e-12)
    return fx @ fy.T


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
    solvers = SOLVERS[cfg.solver]
    if cfg.min_range > 0:
        src_points, src_feats = beyond(src_points, src_feats, cfg.min_range)
        tgt_points, tgt_feats = beyond(tgt_points, tgt_feats, cfg.min_range)
    if len(src_points) < cfg.min_matches or len(tgt_points) < cfg.min_matches:
        return [LocalSolve(None, 0, 0, f'too few points on the stage grid ({len(src_points)}, {len(tgt_points)})')]
    if not all(np.isfinite(a).all() for a in (src_points, src_feats, tgt_points, tgt_feats)):
        return [LocalSolve(None, 0, 0, 'non-finite points or features')]
    i, j = mutual_matches(src_feats, tgt_feats)
    if len(i) < cfg.min_matches:
        return [LocalSolve(None, len(i), 0, f'too few mutual matches ({len(i)}, needs {cfg.min_matches})')]
    src, dst = src_points[i], tgt_points[j]
    if collinear(src, cfg.noise_bound) or collinear(dst, cfg.noise_bound):
        return [LocalSolve(None, len(i), 0, 'the matches lie on one line')]
    return [solved(src, dst, cfg, quatro) for quatro in solvers]


def solved(src: np.ndarray, dst: np.ndarray, cfg: LocalConfig, quatro: bool) -> LocalSolve:
    """One solve of the matches src[k] <-> dst[k] (K, 3) as a LocalSolve, dropped with its reason."""
    try:
        T, inliers = solve(src, dst, cfg.noise_bound, quatro)
    except (RuntimeError, ValueError) as error:   # the binding's errors; the other hypotheses still compete
        return LocalSolve(None, len(src), 0, f'solver error: {error}')
    if T is None or inliers < cfg.min_inliers or not np.isfinite(T).all():
        return LocalSolve(None, len(src), inliers, f'too few solver inliers ({inliers}, needs {cfg.min_inliers})')
    return LocalSolve(T, len(src), inliers)
