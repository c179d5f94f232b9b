"""Pairwise registration metrics: RRE (deg), RTE (m) and registration recall (RR).

RRE = angle(R_gt^T R_est), RTE = |t_est - t_gt|, as GeoTransformer and the PTT paper compute them. A pair is
successful when RRE < rre_max_deg and RTE < rte_max_m (the paper's KITTI thresholds: 5 deg, 2 m).
"""
from dataclasses import dataclass

import numpy as np

from ptt_ros.evaluation.geometry import rotation_angle

KITTI_RRE_MAX_DEG = 5.0
KITTI_RTE_MAX_M = 2.0


def rre_deg(estimated, truth):
    """Relative rotation error in degrees between transforms (..., 4, 4) (or rotations (..., 3, 3))."""
    est = np.asarray(estimated, dtype=np.float64)[..., :3, :3]
    gt = np.asarray(truth, dtype=np.float64)[..., :3, :3]
    return np.degrees(rotation_angle(np.swapaxes(gt, -1, -2) @ est))


def rte_m(estimated, truth):
    """Relative translation error in metres between transforms (..., 4, 4)."""
    est = np.asarray(estimated, dtype=np.float64)
    gt = np.asarray(truth, dtype=np.float64)
    return np.linalg.norm(est[..., :3, 3] - gt[..., :3, 3], axis=-1)


@dataclass
class Thresholds:
    """Success thresholds of registration recall."""
    rre_max_deg: float = KITTI_RRE_MAX_DEG
    rte_max_m: float = KITTI_RTE_MAX_M


def pair_errors(estimated, truth, thresholds=Thresholds()):
    """Per-pair (rre_deg (K,), rte_m (K,), success (K,) bool) for transforms (K, 4, 4)."""
    rre, rte = rre_deg(estimated, truth), rte_m(estimated, truth)
    success = (rre < thresholds.rre_max_deg) & (rte < thresholds.rte_max_m)
    return rre, rte, success


def summarize_pairs(rre, rte, success):
    """RR (0..1) and mean/median RRE, RTE over successful pairs (None when no pair succeeded)."""
    rre, rte, success = np.asarray(rre), np.asarray(rte), np.asarray(success, dtype=bool)

    def stat(values, fn):
        return float(fn(values[success])) if success.any() else None

    return {
        'pairs': int(len(success)),
        'RR': float(success.mean()) if len(success) else None,
        'RRE_deg': stat(rre, np.mean),
        'RTE_m': stat(rte, np.mean),
        'RRE_deg_median': stat(rre, np.median),
        'RTE_m_median': stat(rte, np.median),
    }
