"""How well scores tell right from wrong: ROC AUC, the reliability table of a confidence, accept counts, and the
true overlap of a pair under its reference pose (the per-point overlap scores are measured against it)."""
import numpy as np
from pykdtree.kdtree import KDTree
from scipy.stats import rankdata

from ptt_ros.geometry import transform_points


def roc_auc(scores, labels) -> float:
    """Area under the ROC curve of `scores` (N,) for bool `labels` (N,) (ties count half); None without both
    classes."""
    scores, labels = np.asarray(scores, dtype=np.float64), np.asarray(labels, dtype=bool)
    positives, negatives = int(labels.sum()), int((~labels).sum())
    if not positives or not negatives:
        return None
    ranks = rankdata(scores)
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))


def true_overlap(points: np.ndarray, other: np.ndarray, T: np.ndarray, radius: float) -> np.ndarray:
    """(N,) bool: the points (N, 3) with a point of `other` (M, 3) within `radius` once moved by T (4, 4)."""
    if len(other) == 0:
        return np.zeros(len(points), dtype=bool)
    dist, _ = KDTree(np.ascontiguousarray(other, dtype=np.float32)).query(
        transform_points(points, T).astype(np.float32), k=1, distance_upper_bound=radius)
    return np.isfinite(dist)


def overlap_scores(predicted, truth, threshold=0.5) -> dict:
    """Precision and recall of `predicted` (N,) >= threshold against bool `truth` (N,), and the ROC AUC."""
    predicted, truth = np.asarray(predicted), np.asarray(truth, dtype=bool)
    said = predicted >= threshold
    return dict(precision=float((said & truth).sum() / max(said.sum(), 1)),
                recall=float((said & truth).sum() / max(truth.sum(), 1)), auc=roc_auc(predicted, truth))


def reliability(confidence, right, bins=10) -> list:
    """One row per confidence decile: [low, high, pairs, mean confidence, share right] (None where empty)."""
    confidence, right = np.asarray(confidence, dtype=np.float64), np.asarray(right, dtype=bool)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(confidence, edges[1:-1]), 0, bins - 1)
    rows = []
    for b in range(bins):
        inside = which == b
        n = int(inside.sum())
        rows.append([float(edges[b]), float(edges[b + 1]), n, float(confidence[inside].mean()) if n else None,
                     float(right[inside].mean()) if n else None])
    return rows


def accept_counts(accepted, right) -> dict:
    """Pairs, right ones, accepted right / wrong, rejected; with the shares the targets speak of."""
    accepted, right = np.asarray(accepted, dtype=bool), np.asarray(right, dtype=bool)
    n = len(accepted)
    return dict(pairs=n, right=int(right.sum()), accepted_right=int((accepted & right).sum()),
                accepted_wrong=int((accepted & ~right).sum()), rejected=int((~accepted).sum()),
                right_accepted_share=float((accepted & right).sum() / max(right.sum(), 1)) if right.any() else None,
                wrong_accepted_share=float((accepted & ~right).sum() / max(n, 1)))
