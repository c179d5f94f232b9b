"""Dropped scans in the odometry: three scans at the recording's rate, then the scan `gap` scans later (the ones
between lost), through `ScanOdometry` (the node's step). The constant-velocity prior is then off by the lost
scans' motion: per prior-first threshold, how often GICP from that prior is kept (prior first) and how often the
network's path answers, and how many of the jumped steps are right, accepted and wrong but accepted.

    .venv/bin/python bench/odometry_gaps.py [--parts val] [--gaps 3,5,8,12] [--stride 3] \
        [--prior-thresholds 0.9,0.99] [--recordings hdl64_city,lidar128_drive,hdl32_campus] [--json J]

Scans: each recording's part of config/splits.yaml `real:` ('val' to choose; 'train' is what the calibration was
fitted on). A jumped step is right when its pose from the third scan is within 2 m / 5 deg (the node bench's
registered step) of the reference refined by GICP both ways from the chained one (bench/long_range.py's
`reference`; steps whose two refinements disagree are left out). The prior-first threshold replaces the 'prior'
calibration's for the run (registrar/prior_first.py).
"""
import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from long_range import reference
from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.splits import real_splits
from ptt_ros.evaluation.pairwise import pair_errors
from ptt_ros.odometry import ScanOdometry
from ptt_ros.paths import shared_data_dir

RECORDINGS = ('hdl64_city', 'lidar128_drive', 'hdl32_campus')
LEAD = 3   # scans at the rate before the gap: the prior's velocity


def jumped_step(registrar, seq, start, gap, scan):
    """The OdometryStep of scan start + LEAD - 1 + gap after scans start .. start + LEAD - 1, and its ms."""
    odometry = ScanOdometry(registrar)
    for i in range(LEAD):
        odometry.add(scan(start + i), stamp=0.1 * i)
    t0 = time.perf_counter()
    step = odometry.add(scan(start + LEAD - 1 + gap), stamp=0.1 * LEAD)
    return step, (time.perf_counter() - t0) * 1e3


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--parts', default='val', help="comma-separated parts: 'val', 'train'")
    parser.add_argument('--gaps', default='3,5,8,12', help='scans skipped after the lead scans, comma-separated')
    parser.add_argument('--stride', type=int, default=3, help='scans between the starts')
    parser.add_argument('--prior-thresholds', default='',
                        help="comma-separated thresholds of the 'prior' calibration (default: the weights' own)")
    parser.add_argument('--recordings', default=','.join(RECORDINGS))
    parser.add_argument('--json', default='', help='write the table here')
    args = parser.parse_args(argv)
    try:
        gaps = [int(g) for g in args.gaps.split(',') if g]
        thresholds = [float(t) for t in args.prior_thresholds.split(',') if t]
    except ValueError as error:
        sys.exit(f'error: --gaps / --prior-thresholds: {error}')
    registrar = Registrar.from_pretrained()
    calibration = registrar.calibrations.get('prior')
    if calibration is None:
        sys.exit("error: these weights have no 'prior' calibration")
    thresholds = thresholds or [calibration.threshold]
    shared, splits = shared_data_dir(), real_splits()
    rows = []
    print(f"{'drive':<22} {'gap':>3} {'threshold':>9} {'steps':>5} {'prior first':>11} {'right':>5} {'accepted':>8} "
          f"{'wrong acc.':>10} {'max RTE acc.':>12} {'median ms':>9}")
    for part in filter(None, args.parts.split(',')):
        for name in filter(None, args.recordings.split(',')):
            seq = KittiSequence(shared / 'real' / name)
            first, last = getattr(splits[name], part)
            cache = {}

            def scan(k):   # raw points: each run prepares its own
                if k not in cache:
                    cache[k] = seq.scan(k)
                return cache[k]
            for gap in gaps:
                starts = list(range(first, last - LEAD - gap + 2, args.stride))
                refs = {}
                for s in starts:
                    j, i = s + LEAD - 1 + gap, s
                    chained = np.linalg.inv(seq.poses[i]) @ seq.poses[j]
                    refs[s] = reference(scan(i)[:, :3], scan(j)[:, :3], chained)
                for threshold in thresholds:
                    calibration.threshold = threshold
                    out = []
                    for s in starts:
                        if refs[s] is None:
                            continue
                        step, ms = jumped_step(registrar, seq, s, gap, scan)
                        _, rte, ok = (float(e[0]) for e in pair_errors(step.pose[None], refs[s][None]))
                        accepted = not step.fallback and step.result.success
                        out.append(dict(start=s, right=bool(ok), accepted=accepted, rte_m=rte, ms=ms,
                                        prior_first='prior_first' in step.result.timings_ms,
                                        confidence=float(step.result.confidence)))
                    row = dict(drive=f'{name}_{part}', gap=gap, threshold=threshold, steps=len(out),
                               prior_first=sum(o['prior_first'] for o in out), right=sum(o['right'] for o in out),
                               accepted=sum(o['accepted'] for o in out),
                               wrong_accepted=sum(o['accepted'] and not o['right'] for o in out),
                               max_rte_accepted_m=max((o['rte_m'] for o in out if o['accepted']), default=0.0),
                               median_ms=statistics.median(o['ms'] for o in out) if out else 0.0, pairs=out)
                    rows.append(row)
                    print(f"{row['drive']:<22} {gap:>3} {threshold:>9.3f} {row['steps']:>5} {row['prior_first']:>11} "
                          f"{row['right']:>5} {row['accepted']:>8} {row['wrong_accepted']:>10} "
                          f"{row['max_rte_accepted_m']:>12.2f} {row['median_ms']:>9.0f}", flush=True)
    totals = {}
    for row in rows:
        t = totals.setdefault(row['threshold'], dict(steps=0, right=0, accepted=0, wrong_accepted=0, prior_first=0))
        for key in t:
            t[key] += row[key]
    for threshold, t in totals.items():
        print(f'threshold {threshold:.3f}: {t["steps"]} steps, {t["prior_first"]} prior first, {t["right"]} right, '
              f'{t["accepted"]} accepted, {t["wrong_accepted"]} wrong accepted')
    if args.json:
        Path(args.json).write_text(json.dumps(dict(args=vars(args), totals={str(k): v for k, v in totals.items()},
                                                   rows=rows), indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
