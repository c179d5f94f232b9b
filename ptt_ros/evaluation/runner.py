"""`ptt eval`'s core: stream the frames once, feed the chosen chain of frames to every method, score them.

All methods see the same frames in the same process; each chain pair (previous frame = target, current = source)
is scored against ground truth (RRE, RTE, RR), and the chained relative motions form a trajectory scored with the
KITTI segment metrics, ATE and RPE.
"""
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from ptt_ros.errors import UserError
from ptt_ros.evaluation.geometry import chain, rebase, relative
from ptt_ros.evaluation.methods import make_method
from ptt_ros.evaluation.odometry import ate_rmse, kitti_metrics, path_distances, rpe
from ptt_ros.evaluation.pairs import ChainSelector
from ptt_ros.evaluation.pairwise import Thresholds, pair_errors, summarize_pairs


@dataclass
class MethodRun:
    """What one method produced: per pair (K,) relative motions T_target_source, flags and step latencies."""
    name: str
    relatives: list = field(default_factory=list)
    flagged: list = field(default_factory=list)
    latency_ms: list = field(default_factory=list)


@dataclass
class Evaluation:
    """Chain frames (indices (F,), stamps (F,) ns, ground truth (F, 4, 4)) and every method's run."""
    indices: np.ndarray
    stamps_ns: np.ndarray
    gt_poses: np.ndarray
    runs: dict


def run_methods(source, method_names, spec, progress=True, methods=None, **method_options):
    """Stream `source` once and step every method on the chain frames chosen by `spec` (a PairSpec)."""
    methods = methods if methods is not None else [make_method(n, **method_options) for n in method_names]
    runs = {m.name: MethodRun(m.name) for m in methods}
    selector = ChainSelector(spec)
    indices, stamps, poses = [], [], []
    for frame in tqdm(source.frames(), total=source.count, desc='eval', unit='scan', disable=not progress):
        if not selector.keep(frame.index, frame.gt_pose):
            continue
        points = frame.load()
        if not len(points):
            raise UserError(f'scan {frame.index} (stamp {frame.stamp_ns / 1e9:.6f} s) has no valid points')
        indices.append(frame.index)
        stamps.append(frame.stamp_ns)
        poses.append(frame.gt_pose)
        for method in methods:
            step = method.step(points, frame.stamp_ns / 1e9)
            if len(indices) > 1:
                run = runs[method.name]
                run.relatives.append(np.asarray(step.relative, dtype=np.float64))
                run.flagged.append(bool(step.flagged))
                run.latency_ms.append(float(step.latency_ms))
    if len(indices) < 2:
        raise UserError(f'--pairs {spec.text} selects {len(indices)} frame(s) of {source.count}; need at least 2')
    return Evaluation(np.asarray(indices), np.asarray(stamps, dtype=np.int64), np.stack(poses), runs)


@dataclass
class Scores:
    """metrics.json's per-method entries, per-pair errors and trajectories (ground truth first)."""
    methods: dict
    pair_errors: dict        # name -> (rre (K,), rte (K,), success (K,))
    trajectories: dict       # name -> (F, 4, 4) in the first chain frame; 'ground truth' included
    notes: list
    distance_m: float


def _median(values):
    return float(np.median(values)) if len(values) else None


def score(evaluation, thresholds=Thresholds()):
    """Scores of every method of an Evaluation."""
    gt = rebase(evaluation.gt_poses)
    k = np.arange(len(gt) - 1)
    gt_relative = relative(gt, k, k + 1)
    distance = float(path_distances(gt)[-1])
    methods, errors, trajectories = {}, {}, {'ground truth': gt}
    for name, run in evaluation.runs.items():
        estimated = np.stack(run.relatives)
        rre, rte, success = pair_errors(estimated, gt_relative, thresholds)
        trajectory = chain(estimated)
        t_rel, r_rel = kitti_metrics(gt, trajectory)
        rpe_t, rpe_r = rpe(gt, trajectory)
        entry = summarize_pairs(rre, rte, success)
        accepted = ~np.asarray(run.flagged, dtype=bool)
        entry.update({
            'latency_ms_median': _median(run.latency_ms),
            'failures_flagged': int(np.sum(run.flagged)),
            'accepted_right': int(np.sum(accepted & success)),   # what a SLAM stack acting on the flag keeps
            'accepted_wrong': int(np.sum(accepted & ~success)),  # a wrong pose reported as a success
            'rejected': int(np.sum(~accepted)),
            't_rel_pct': t_rel,
            'r_rel_deg_per_100m': r_rel,
            'ate_rmse_m': ate_rmse(gt, trajectory) if len(gt) >= 3 else None,
            'rpe_trans_rmse_m': rpe_t,
            'rpe_rot_rmse_deg': rpe_r,
        })
        methods[name], errors[name], trajectories[name] = entry, (rre, rte, success), trajectory
    notes = []
    if any(m['t_rel_pct'] is None for m in methods.values()):
        notes.append(f't_rel and r_rel are null: the evaluated drive ({distance:.1f} m) holds no KITTI segment '
                     f'(100-800 m, starting every 10th frame).')
    if len(gt) < 3:
        notes.append('ate_rmse_m is null: fewer than 3 frames.')
    return Scores(methods, errors, trajectories, notes, distance)
