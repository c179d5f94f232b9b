"""One Registrar setting through the odometry (`ScanOdometry`, the node's step) on real drives: per value the
median and p95 ms a scan (`add()`, the node's latency; `ready_keyframe()`, which the node runs once a step is
published, apart), how many steps the prior-first GICP settled, the fallbacks, and the trajectory against
the recording's reference poses, on the same scans in the same run.

    .venv/bin/python bench/odometry_settings.py --setting refine.prior_distances --values '[3.0, 0.75]' '[0.75]' \
        [--parts val] [--recordings hdl64_city,lidar128_drive,hdl32_campus] [--json J]

Scans: each recording's part of config/splits.yaml `real:` ('val' to choose, 'train' for hdl32_campus as a test:
nothing trains on it), in order, at the recording's times.txt rate. ATE: RMS position error of the chained poses
against the reference (KISS-ICP's, cross-checked; both start at the part's first scan); step error: the per-scan
translation error of the relative motion. Pause anything else running on the machine first.
"""
import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.splits import real_splits
from ptt_ros.errors import UserError
from ptt_ros.odometry import ScanOdometry
from ptt_ros.paths import shared_data_dir

RECORDINGS = ('hdl64_city', 'lidar128_drive', 'hdl32_campus')


def run_drive(registrar, scans, stamps, reference):
    """dict(median_ms, p95_ms (of add()), ready_mean_ms (of ready_keyframe() after it), prior, steps, fallbacks,
    ate_m, step_err_max_m, step_err_mean_m) of one drive."""
    odometry = ScanOdometry(registrar)
    ms, hypotheses, poses, fallbacks = [], [], [], 0
    ready_ms = []
    for points, stamp in zip(scans, stamps):
        t0 = time.perf_counter()
        step = odometry.add(points, stamp=stamp)
        ms.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        odometry.ready_keyframe()   # as register_node does once a step is published
        ready_ms.append((time.perf_counter() - t0) * 1e3)
        poses.append(step.pose)
        fallbacks += bool(step.fallback)
        if step.result is not None:
            hypotheses.append(step.result.hypothesis)
    P = np.array(poses)
    R = np.linalg.inv(reference[0]) @ np.array(reference)
    step_err = [np.linalg.norm((np.linalg.inv(R[k]) @ R[k + 1])[:3, 3] - (np.linalg.inv(P[k]) @ P[k + 1])[:3, 3])
                for k in range(len(P) - 1)]
    return dict(median_ms=statistics.median(ms[1:]), p95_ms=float(np.percentile(ms[1:], 95)),
                ready_mean_ms=float(np.mean(ready_ms)),
                prior=hypotheses.count('prior'), steps=len(hypotheses), fallbacks=fallbacks,
                ate_m=float(np.sqrt(np.mean(np.sum((P[:, :3, 3] - R[:, :3, 3]) ** 2, axis=1)))),
                step_err_max_m=float(max(step_err)), step_err_mean_m=float(np.mean(step_err)))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--setting', required=True, help="a RegistrarConfig setting, 'section.field'")
    parser.add_argument('--values', nargs='+', required=True, help='its values, each as JSON (a list for a tuple)')
    parser.add_argument('--parts', default='val', help="comma-separated parts: 'val', 'train'")
    parser.add_argument('--recordings', default=','.join(RECORDINGS))
    parser.add_argument('--json', default='', help='write the table here')
    args = parser.parse_args(argv)
    try:
        values = [json.loads(v) for v in args.values]
    except json.JSONDecodeError as error:
        sys.exit(f'error: --values: each must be JSON ({error})')
    base = Registrar.from_pretrained()
    try:
        registrars = [base.configured(**{args.setting: tuple(v) if isinstance(v, list) else v}) for v in values]
    except UserError as error:
        sys.exit(f'error: {error}')
    shared, splits = shared_data_dir(), real_splits()
    table = {}
    print(f"{'drive':<22} {args.setting:>24} {'median':>7} {'p95':>7} {'prior':>7} {'fallback':>8} {'ATE':>6} "
          f"{'step err mean / max':>20} {'ready':>6}")
    for part in filter(None, args.parts.split(',')):
        for name in args.recordings.split(','):
            seq = KittiSequence(shared / 'real' / name)
            first, last = getattr(splits[name], part)
            scans = [seq.scan(k) for k in range(first, last + 1)]
            stamps = (seq.times[first:last + 1] if seq.times is not None
                      else 0.1 * np.arange(len(scans)))   # no times.txt: 10 Hz
            for text, registrar in zip(args.values, registrars):
                row = run_drive(registrar, scans, stamps, seq.poses[first:last + 1])
                table.setdefault(f'{name}_{part}', {})[text] = row
                print(f"{name + '_' + part:<22} {text:>24} {row['median_ms']:7.1f} {row['p95_ms']:7.1f} "
                      f"{row['prior']:>3}/{row['steps']:<3} {row['fallbacks']:>8} {row['ate_m']:6.3f} "
                      f"{row['step_err_mean_m']:9.4f} / {row['step_err_max_m']:.3f} {row['ready_mean_ms']:6.1f}",
                      flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(setting=args.setting, drives=table), indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
