"""The node's odometry on scans unlike a street: the simulated indoor drives of bench/indoor_sets.py (the Mid-70
rosette and the short-range spinning sensors, in an office and a warehouse), every scan in order, `ptt eval`'s
ptt-odometry (ScanOdometry at the node's defaults) next to KISS-ICP and GICP on the same scans in the same run.

Per drive and method: steps right (RRE < 5 deg, RTE < 0.3 m: a room's tolerance), steps more than 0.2 m / 0.5 m
off, steps flagged, ATE and the median latency of a step. The drives are written once to --drives (`ptt sim`'s
KITTI layout). `--split val` for choosing, `test` for reporting.

    .venv/bin/python bench/indoor_odometry.py [--split val|test] [--frames 120] [--sensors mid70]
        [--methods ptt-odometry,kiss-icp,gicp] [--json out.json]
"""
import argparse
import csv
import json
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros.commands.evaluate import evaluate
from ptt_ros.data.sim.simulator import simulate_sequence
from bench_args import run_bench   # bench/ is on sys.path as a script
from indoor_sets import DRIVES, RIGHT, SPLIT_SEEDS

OFF_M = (0.2, 0.5)   # a step this far off counts


def drive_folder(root: Path, split: str, k: int, frames: int) -> Path:
    """The KITTI folder of drive k of DRIVES in `split`, simulated on first use."""
    scene, sensor = DRIVES[k]
    out = root / f'{split}_{scene}_{sensor}_{frames}'
    if not (out / 'poses.txt').is_file():
        simulate_sequence(out, sensor=sensor, frames=frames, seed=SPLIT_SEEDS[split] + k, force=True, scene=scene)
    return out


def run_drive(folder: Path, methods: str, out: Path) -> dict:
    """{method: its figures} of `ptt eval` on one drive."""
    args = argparse.Namespace(input=str(folder), method=methods, pairs='consecutive', topic=None, gt_topic=None,
                              gt_poses=None, gt_calib=None, rre_max=RIGHT.rre_max_deg, rte_max=RIGHT.rte_max_m,
                              weights=None, device=None, out=str(out), quiet=True)
    metrics, eval_dir = evaluate(args)
    with open(eval_dir / 'pairs.csv') as f:
        rows = list(csv.DictReader(f))
    figures = {}
    for name, m in metrics['methods'].items():
        rte = np.array([float(r['rte_m']) for r in rows if r['method'] == name])
        figures[name] = dict(steps=int(m['pairs']), right=int(round(m['RR'] * m['pairs'])),
                             **{f'off_{d:g}m': int((rte > d).sum()) for d in OFF_M},
                             flagged=int(m['failures_flagged']), ate_m=m['ate_rmse_m'],
                             latency_ms=m['latency_ms_median'])
    return figures


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--split', default='val', choices=sorted(SPLIT_SEEDS))
    parser.add_argument('--frames', type=int, default=120, help='scans a drive (default %(default)s)')
    parser.add_argument('--sensors', default='', help='comma-separated sensors of DRIVES to run (default: all)')
    parser.add_argument('--methods', default='ptt-odometry,kiss-icp,gicp')
    parser.add_argument('--drives', default='runs/indoor_drives', help='where the simulated drives are kept')
    parser.add_argument('--out', default='runs/indoor_odometry', help="where each drive's `ptt eval` report goes")
    parser.add_argument('--json', default='')
    args = parser.parse_args()
    sensors = set(filter(None, args.sensors.split(',')))
    table = {}
    print(f"{'drive':<24} {'method':<14} {'right':>9} {'>0.2 m':>7} {'>0.5 m':>7} {'flagged':>8} {'ATE m':>7} "
          f"{'ms':>6}")
    for k, (scene, sensor) in enumerate(DRIVES):
        if sensors and sensor not in sensors:
            continue
        name = f'{scene}_{sensor}'
        folder = drive_folder(Path(args.drives), args.split, k, args.frames)
        table[name] = run_drive(folder, args.methods, Path(args.out) / f'{args.split}_{name}')
        for method, r in table[name].items():
            print(f"{name:<24} {method:<14} {r['right']:>4} / {r['steps']:<3} {r['off_0.2m']:>7} {r['off_0.5m']:>7} "
                  f"{r['flagged']:>8} {r['ate_m']:>7.3f} {r['latency_ms']:>6.1f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(split=args.split, frames=args.frames, methods=args.methods,
                                                   right=dict(rre_deg=RIGHT.rre_max_deg, rte_m=RIGHT.rte_max_m),
                                                   drives=table), indent=1) + '\n')


if __name__ == '__main__':
    run_bench(main)
