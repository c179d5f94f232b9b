"""Trajectory metrics: KITTI odometry segment errors (t_rel %, r_rel deg/100 m), ATE RMSE, RPE.

Inputs are poses (M, 4, 4) float64 of the same frames, ground truth first. The KITTI metrics follow the
benchmark's devkit (evaluate_odometry.cpp): segments of 100, 200, ..., 800 m of driven distance starting every
10th frame; for each, error = inv(est_first^-1 est_last) @ (gt_first^-1 gt_last), translation and rotation
angle divided by the segment length, averaged over all segments.
"""
import numpy as np

from ptt_ros.evaluation.geometry import invert, relative, rotation_angle, umeyama_alignment

KITTI_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_STEP = 10


def path_distances(poses):
    """Driven distance (M,) along the positions of poses (M, 4, 4), starting at 0."""
    steps = np.linalg.norm(np.diff(np.asarray(poses)[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def kitti_segment_errors(gt, est, lengths=KITTI_LENGTHS, step=KITTI_STEP):
    """Per-segment errors (S, 4): first frame, rotation error rad/m, translation error m/m, length (m)."""
    gt, est = np.asarray(gt, np.float64), np.asarray(est, np.float64)
    if gt.shape != est.shape:
        raise ValueError(f'ground truth {gt.shape} and estimate {est.shape} differ in shape')
    distances = path_distances(gt)
    first = np.arange(0, len(gt), step)
    first, length = [a.reshape(-1) for a in np.meshgrid(first, np.asarray(lengths, np.float64), indexing='ij')]
    last = np.searchsorted(distances, distances[first] + length, side='right')  # first frame beyond the length
    keep = last < len(gt)
    first, last, length = first[keep], last[keep], length[keep]
    error = invert(relative(est, first, last)) @ relative(gt, first, last)
    return np.stack([first, rotation_angle(error[:, :3, :3]) / length,
                     np.linalg.norm(error[:, :3, 3], axis=1) / length, length], axis=1).reshape(-1, 4)


def kitti_metrics(gt, est, lengths=KITTI_LENGTHS, step=KITTI_STEP):
    """(t_rel in %, r_rel in deg per 100 m) over all segments, or (None, None) when the drive is too short."""
    errors = kitti_segment_errors(gt, est, lengths, step)
    if not len(errors):
        return None, None
    return float(errors[:, 2].mean() * 100.0), float(np.degrees(errors[:, 1].mean()) * 100.0)


def ate_rmse(gt, est, align=True):
    """Absolute trajectory error: RMSE (m) of positions after the rigid (no scale) Umeyama alignment est -> gt."""
    gt_xyz = np.asarray(gt, np.float64)[:, :3, 3]
    est_xyz = np.asarray(est, np.float64)[:, :3, 3]
    if align:
        transform = umeyama_alignment(est_xyz, gt_xyz)
        est_xyz = est_xyz @ transform[:3, :3].T + transform[:3, 3]
    return float(np.sqrt(np.mean(np.sum((est_xyz - gt_xyz) ** 2, axis=1))))


def rpe(gt, est, delta=1):
    """Relative pose error over `delta` frames: (translation RMSE m, rotation RMSE deg).

    E_i = inv(gt_i^-1 gt_{i+delta}) @ (est_i^-1 est_{i+delta}), as evo's RPE computes it.
    """
    first = np.arange(0, len(gt) - delta)
    if not len(first):
        return None, None
    errors = invert(relative(gt, first, first + delta)) @ relative(est, first, first + delta)
    trans = np.linalg.norm(errors[:, :3, 3], axis=1)
    rot = np.degrees(rotation_angle(errors[:, :3, :3]))
    return float(np.sqrt(np.mean(trans ** 2))), float(np.sqrt(np.mean(rot ** 2)))
