"""Odometry into a featureless corridor: ScanOdometry (PTT + GICP, what register_node runs) with and without holding
the constant-velocity guess along a degenerate target's weak direction, next to KISS-ICP.

A simulated HDL-64E drive (seed 5055, urban and walls styles) runs about 240 m through streets and then into a
corridor of plain walls, where no scan can tell how far the vehicle moved along the road. Errors: final position
error and ATE (RMSE of positions, no alignment: both trajectories start at the identity).

    .venv/bin/python bench/corridor_odometry.py [--frames 380] [--seed 5055] [--json PATH]
"""
import argparse
import json
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros.data.sim import Simulator
from ptt_ros.evaluation.geometry import chain
from ptt_ros.evaluation.methods import make_method
from ptt_ros.evaluation.odometry import ate_rmse, path_distances
from ptt_ros.odometry import ScanOdometry
from ptt_ros import Registrar


def errors(poses, truth):
    """poses, truth (F, 4, 4) -> (final position error m, ATE RMSE m)."""
    final = float(np.linalg.norm(poses[-1][:3, 3] - truth[-1][:3, 3]))
    return final, ate_rmse(truth, poses, align=False)


def run_ptt(registrar, scans, times, hold):
    odometry = ScanOdometry(registrar, hold_degenerate=hold)
    poses, degenerate, held, ms = [], 0, 0, []
    for scan, stamp in zip(scans, times):
        t = time.perf_counter()
        step = odometry.add(scan, stamp=stamp)
        ms.append((time.perf_counter() - t) * 1e3)
        poses.append(step.pose)
        degenerate += bool(step.result is not None and step.result.degenerate)
        held += step.held
    return np.array(poses), dict(degenerate_steps=degenerate, held_steps=held, median_ms=float(np.median(ms)))


def run_kiss(scans, times):
    method = make_method('kiss-icp')
    steps = [method.step(scan, stamp) for scan, stamp in zip(scans, times)]
    poses = chain([step.relative for step in steps])[1:]   # the first step's relative is the identity
    return poses, dict(median_ms=float(np.median([step.latency_ms for step in steps])))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=380)
    parser.add_argument('--seed', type=int, default=5055)
    parser.add_argument('--json', default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    sim = Simulator(seed=args.seed, sensor='hdl64', frames=args.frames, styles=('urban', 'walls'))
    scans = [scan for scan, _ in sim.scans()]
    path = float(path_distances(sim.poses)[-1])
    registrar = Registrar.from_pretrained(device='cpu', refine='gicp')
    rows = {}
    for name, hold in (('PTT + GICP, holding the guess', True), ('PTT + GICP, not holding it', False)):
        poses, extra = run_ptt(registrar, scans, sim.times, hold)
        rows[name] = dict(zip(('final_error_m', 'ate_m'), errors(poses, sim.poses)), **extra)
    poses, extra = run_kiss(scans, sim.times)
    rows['KISS-ICP'] = dict(zip(('final_error_m', 'ate_m'), errors(poses, sim.poses)), **extra)
    print(f'simulated HDL-64E drive, seed {args.seed}, {args.frames} scans, {path:.0f} m (streets, then a corridor)')
    print(f"{'method':<32} {'final m':>8} {'final %':>8} {'ATE m':>7} {'degenerate':>10} {'held':>5} {'ms':>6}")
    for name, r in rows.items():
        print(f"{name:<32} {r['final_error_m']:>8.2f} {100 * r['final_error_m'] / path:>8.2f} {r['ate_m']:>7.2f} "
              f"{r.get('degenerate_steps', '-'):>10} {r.get('held_steps', '-'):>5} {r['median_ms']:>6.0f}")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(rows, seed=args.seed, frames=args.frames, path_m=path), indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
