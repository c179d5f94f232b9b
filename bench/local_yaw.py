"""How the local hypothesis depends on the relative heading: its RR on real validation pairs with the source turned
by each yaw, one start, no fine matcher, no heading search, for one or more weights files.

    .venv/bin/python bench/local_yaw.py [--weights weights/ptt_cpu.pt runs/ptt_local_sim/best.pt] \
        [--yaws 0 45 90 135 180] [--per-band 5] [--part val] [--retries [VARIANT ...]] \
        [--set SECTION.FIELD=VALUE] [--json bench/results/local_yaw_turned_retry.json]

Pairs: the d0-5, d5-10 and d10+ bands of bench/real_sets.py (the validation parts of the real recordings, or
`--part train`). Each yaw's RR is given for all pairs and for each recording. With --retries the first weights
file also registers the same turned pairs through Registrar.register (network alone, the gates) without a prior:
from one start, with the retry of an unsure one-start result at the other headings (the default), and at 4
headings from the start (`--retries 'one start'` runs that variant alone; `--set` gives the Registrar other
settings): RR, right and wrong poses accepted, seconds a pair, and in the JSON the pairs each gets wrong ('missed':
recording, band, target <- source scan). The
source is turned about the sensor's up axis; the pose is right when RRE < 5 deg and RTE < 2 m. Each weights file's
local hypothesis is the Registrar's (local.stages, the solver), so a file with its own calibration changes nothing
here: only the features and the solve count.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros import Registrar
from ptt_ros.evaluation.pairwise import pair_errors
from ptt_ros.geometry import rotation
from ptt_ros.paths import shared_data_dir
from ptt_ros.registrar.estimate import geometric_hypotheses
from bench_args import parse_settings, run_bench
from real_sets import recording_bands


def turned(points, yaw_deg):
    """points (N, >=3) turned by yaw_deg about z, and the (4, 4) turn."""
    M = np.eye(4)
    M[:3, :3] = rotation(np.deg2rad(yaw_deg))
    return points[:, :3] @ M[:3, :3].T, M


def turned_pairs(pairs, yaw_deg):
    """[(source turned by yaw_deg, target, T_target_source of the turned source)] of pairs [(src, tgt, T)]."""
    out = []
    for src, tgt, T in pairs:
        moved, M = turned(src, yaw_deg)
        out.append((moved, tgt, T @ np.linalg.inv(M)))
    return out


def local_pose(registrar, source, target):
    """The best local solve by structure alignment, (4, 4) or identity when every solve drops."""
    named = geometric_hypotheses(registrar.prepare(source), registrar.prepare(target), None,
                                 registrar.score, registrar.config.local, ('local',))[0]
    return max(named, key=lambda n: n[1])[0] if named else np.eye(4)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--weights', nargs='+', default=[''], help="weights files ('': the shipped one)")
    parser.add_argument('--yaws', nargs='+', type=float, default=[0, 45, 90, 135, 180])
    parser.add_argument('--per-band', type=int, default=5)
    parser.add_argument('--labels', default='runs/labels')
    parser.add_argument('--retries', nargs='*', default=None, metavar='VARIANT',
                        help="the Registrar without a prior: every variant of RETRIES, or those named")
    parser.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                        help='another Registrar setting of the --retries runs (value as JSON), repeatable')
    parser.add_argument('--part', default='val', choices=('val', 'train'),
                        help='which part of config/splits.yaml real:')
    parser.add_argument('--json', default=None)
    args = parser.parse_args()
    settings = parse_settings(args.set)   # a bad --set fails now, not after the first table
    unknown = [v for v in args.retries or () if v not in RETRIES]
    if unknown:
        sys.exit(f'--retries: unknown variant {unknown[0]!r} (known: {", ".join(RETRIES)})')
    torch.set_num_threads(2)
    pairs, recordings, names = [], [], []
    for name, seq, bands in recording_bands(shared_data_dir(), args.labels, args.per_band, args.part):
        for band, triples in bands.items():
            pairs += [(seq.scan(j), seq.scan(i), T) for i, j, T in triples]
            recordings += [name] * len(triples)
            names += [f'{name} {band} {i}<-{j}' for i, j, _ in triples]
    recordings = np.array(recordings)
    rows, by_recording = {}, {}
    for weights in args.weights:
        registrar = Registrar.from_pretrained(weights or None, device='cpu', refine='none')
        name = weights or 'shipped'
        rows[name] = {}
        t0 = time.perf_counter()
        for yaw in args.yaws:
            cases = turned_pairs(pairs, yaw)
            est = [local_pose(registrar, moved, tgt) for moved, tgt, _ in cases]
            ok = pair_errors(np.array(est), np.array([T for *_, T in cases]))[2]
            rows[name][f'{yaw:g}'] = float(ok.mean())
            for recording in np.unique(recordings):
                by_recording.setdefault(name, {}).setdefault(str(recording), {})[f'{yaw:g}'] = \
                    float(ok[recordings == recording].mean())
        print(f"{name:<40} pairs {len(pairs)}  " + '  '.join(f'{y} deg {100 * r:5.1f} %' for y, r in rows[name].items())
              + f'  ({time.perf_counter() - t0:.0f} s)', flush=True)
        for recording, rr in by_recording[name].items():
            print(f"  {recording:<38} pairs {int((recordings == recording).sum())}  "
                  + '  '.join(f'{y} deg {100 * r:5.1f} %' for y, r in rr.items()), flush=True)
    retries = None
    if args.retries is not None:
        retries = retry_rows(args.weights[0], pairs, names, args.yaws, args.retries or list(RETRIES), settings)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(pairs=len(pairs), part=args.part, rows=rows,
                                                      by_recording=by_recording, retries=retries), indent=1) + '\n')


RETRIES = {'one start': ({'search.retry_headings': 0}, 1),               # variant: (settings, headings)
           'heading retry (the default)': ({}, 1),
           '4 headings': ({'search.retry_headings': 0}, 4)}


def retry_rows(weights, pairs, names, yaws, variants, settings):
    """{variant: {yaw: {RR, accepted_right, accepted_wrong, seconds_per_pair, missed}}} of Registrar.register on
    the turned pairs, without a prior, under each of `variants` (names of RETRIES), with `settings` besides; missed:
    [(pair name 'recording band target<-source', accepted, confidence)] of the pairs it got wrong."""
    base = Registrar.from_pretrained(weights or None, device='cpu', refine='none', **settings)
    rows = {}
    for name in variants:
        variant, headings = RETRIES[name]
        registrar = base.configured(**variant)
        rows[name] = {}
        for yaw in yaws:
            est, gt, accepted, seconds, confidences = [], [], [], [], []
            for moved, tgt, T in turned_pairs(pairs, yaw):
                t0 = time.perf_counter()
                result = registrar.register(moved, tgt, headings=headings)
                seconds.append(time.perf_counter() - t0)
                est.append(result.transform)
                gt.append(T)
                accepted.append(bool(result.success))
                confidences.append(float(result.confidence))
            ok, accepted = pair_errors(np.array(est), np.array(gt))[2], np.array(accepted)
            rows[name][f'{yaw:g}'] = dict(RR=float(ok.mean()), accepted_right=int((ok & accepted).sum()),
                                          accepted_wrong=int((~ok & accepted).sum()),
                                          seconds_per_pair=float(np.mean(seconds)),
                                          missed=[(names[k], bool(accepted[k]), confidences[k])
                                                  for k in np.flatnonzero(~ok)])
        print(f"{name:<22} " + '  '.join(f"{y} deg {100 * r['RR']:5.1f} % ({r['accepted_right']} / "
                                          f"{r['accepted_wrong']}, {r['seconds_per_pair']:.2f} s)"
                                          for y, r in rows[name].items()), flush=True)
    return rows


if __name__ == '__main__':
    run_bench(main)
