"""The overlap scores register_node publishes (`~/overlap`: each source point's score against the keyframe it
registered to) in odometry on real scans, against the true overlap under the reference pose.

Each real recording's validation part (config/splits.yaml `real:`) goes through ScanOdometry at its defaults
(Registrar with GICP, what register_node runs), at every K-th scan. Per step: the ROC AUC, precision and recall
(score >= 0.5) of `result.overlap_source` against the true overlap of `result.points_source` with the keyframe's
first-stage points (a point overlaps within twice the first voxel) under the reference, the `ptt label` chain
refined by GICP. The table gives, per recording and K, the steps, those accepted, the mean AUC over every step and
over the rejected ones (which publish the network's prediction).

    .venv/bin/python bench/odometry_overlap.py [--keep-every 1 2 5] [--labels runs/labels] [--json out.json]
"""
import argparse
import json
import sys
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.splits import real_splits
from ptt_ros.evaluation.confidence import overlap_scores, true_overlap
from ptt_ros.odometry import ScanOdometry
from ptt_ros.paths import shared_data_dir
from ptt_ros.registrar.refine import refine_points


def run(registrar, seq, indices):
    """[dict per step] of ScanOdometry over scans `indices` of `seq`: accepted, the overlap scores' figures."""
    odometry, poses, prepared, rows = ScanOdometry(registrar), [], [], []
    for k, index in enumerate(indices):
        points = seq.scan(index)
        scan = registrar.prepare(points)
        step = odometry.add(scan, stamp=float(seq.times[index]) if seq.times is not None else 0.1 * index)
        poses.append(step.pose)
        prepared.append((index, scan, points))
        if step.result is None or step.result.overlap_source is None:
            continue
        key_pose = step.pose @ np.linalg.inv(step.key_current)
        key = next(i for i in range(k) if np.allclose(poses[i], key_pose, atol=1e-6))
        key_index, key_scan, key_points = prepared[key]
        chained = np.linalg.inv(seq.poses[key_index]) @ seq.poses[index]
        T_ref, _ = refine_points(key_points, points, chained)
        truth = true_overlap(step.result.points_source, key_scan.first_points, T_ref, registrar.overlap_radius)
        rows.append(dict(scan=int(index), keyframe=int(key_index), accepted=bool(step.result.success),
                         **overlap_scores(step.result.overlap_source, truth)))
    return rows


def summary(rows):
    aucs = [r['auc'] for r in rows if r['auc'] is not None]
    rejected = [r['auc'] for r in rows if r['auc'] is not None and not r['accepted']]
    return dict(steps=len(rows), accepted=sum(r['accepted'] for r in rows),
                auc=float(np.mean(aucs)) if aucs else None, auc_rejected=float(np.mean(rejected)) if rejected else None,
                precision=float(np.mean([r['precision'] for r in rows])) if rows else None,
                recall=float(np.mean([r['recall'] for r in rows])) if rows else None)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--labels', default='runs/labels', help='`ptt label` folders of the real recordings')
    parser.add_argument('--keep-every', type=int, nargs='+', default=[1, 2, 5], metavar='K')
    parser.add_argument('--json', default='', help='write the summary and the steps here')
    args = parser.parse_args()
    splits = real_splits()
    missing = [n for n in splits if not (Path(args.labels) / n / 'poses.txt').is_file()]
    if missing:
        sys.exit(f'no `ptt label` folder for {missing[0]} under {args.labels}: run `ptt label '
                 f'{shared_data_dir() / "real" / missing[0]} --out {Path(args.labels) / missing[0]}` first')
    registrar = Registrar.from_pretrained(refine='gicp')
    out = {}
    f = lambda v: '-' if v is None else f'{v:.3f}'  # noqa: E731
    print(f"{'recording':<16} {'K':>3} {'steps':>5} {'accepted':>8} {'AUC':>6} {'AUC rejected':>12} {'prec':>6} "
          f"{'recall':>6}")
    for name, split in splits.items():
        seq = KittiSequence(Path(args.labels) / name)
        first, last = split.val
        for k in args.keep_every:
            rows = run(registrar, seq, list(range(first, last + 1, k)))
            s = summary(rows)
            out[f'{name}_val_every{k}'] = dict(summary=s, steps=rows)
            print(f"{name:<16} {k:>3} {s['steps']:>5} {s['accepted']:>8} {f(s['auc']):>6} {f(s['auc_rejected']):>12} "
                  f"{f(s['precision']):>6} {f(s['recall']):>6}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == '__main__':
    main()
