"""Real pairs 20-50 m apart, as a relocation or a long stall leaves them (register_node's `--jump` case): what
each way of recovering registers, and whether the Registrar's gate would accept the right pose at all.

Per pair (scans i < j of one recording, 20-50 m of path apart; the source j into the target i):
- reference: GICP from the recording's chained pose, wide then fine, both ways; a pair whose two directions
  disagree (more than 0.3 m or 1 deg) or align under 40 % of their points is replaced by the next draw, and
  counted;
- 'reference as prior': the Registrar with GICP handed the reference itself as its prior: how often the gate
  accepts the right pose when a recovery proposes it;
- 'global N headings': the network's global mode with GICP (`Registrar.register_global`), what ScanOdometry tries;
  'global N headings, network alone': the same without GICP, judged by its own calibration;
- 'fpfh' / 'kiss-matcher': the classical global registrations on their own (raw) and their pose handed to the
  Registrar as a prior (verified).
Right: RRE < 5 deg and RTE < 2 m against the reference. The pairs span whole recordings (training and validation
parts), so this diagnoses the jump case; it is no test figure.

    .venv/bin/python bench/long_range.py [--per-recording 8] [--headings 4] [--json bench/results/long_range.json]
"""
import argparse
import json
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.evaluation.global_methods import FpfhRansac, KissMatcher
from ptt_ros.evaluation.odometry import path_distances
from ptt_ros.evaluation.pairwise import pair_errors
from ptt_ros.paths import shared_data_dir
from ptt_ros.registrar.config import GLOBAL_HEADINGS
from recording_replay import refined_reference as reference

RECORDINGS = ('hdl64_city', 'lidar128_drive', 'hdl32_campus')
LOW_M, HIGH_M = 20.0, 50.0


def pairs(folder, rng):
    """[(i, j, distance m)]: every pair 20-50 m of path apart, in a seeded random order."""
    path = path_distances(KittiSequence(folder).poses)
    candidates = [(i, j) for i in range(len(path)) for j in range(i + 1, len(path))
                  if LOW_M <= path[j] - path[i] <= HIGH_M]
    return [(i, j, float(path[j] - path[i])) for i, j in (candidates[k] for k in rng.permutation(len(candidates)))]


def right(T, T_ref):
    return bool(pair_errors(np.asarray(T)[None], T_ref[None])[2][0])


def run_pair(registrar, network_alone, source, target, T_ref, headings, classical):
    """{method: dict(right, accepted, ms)} for one pair; network_alone: `registrar` without GICP."""
    S, G = registrar.prepare(source), registrar.prepare(target)
    out = {}
    t0 = time.perf_counter()
    r = registrar.register_prepared(S, G, initial=T_ref)
    out['reference as prior'] = dict(right=right(r.transform, T_ref), accepted=bool(r.success),
                                     confidence=r.confidence, ms=(time.perf_counter() - t0) * 1e3)
    t0 = time.perf_counter()
    r = registrar.register_global(S, G, headings)
    out[f'global {headings} headings'] = dict(right=right(r.transform, T_ref), accepted=bool(r.success),
                                              confidence=r.confidence, ms=(time.perf_counter() - t0) * 1e3)
    t0 = time.perf_counter()
    r = network_alone.register_global(S, G, headings)
    out[f'global {headings} headings, network alone'] = dict(right=right(r.transform, T_ref), accepted=bool(r.success),
                                                             confidence=r.confidence,
                                                             ms=(time.perf_counter() - t0) * 1e3)
    for method in classical:
        t0 = time.perf_counter()
        g = method.register(source, target)
        raw_ms = (time.perf_counter() - t0) * 1e3
        out[f'{method.name} raw'] = dict(right=right(g.transform, T_ref), accepted=bool(g.success), ms=raw_ms)
        r = registrar.register_prepared(S, G, initial=g.transform)
        out[f'{method.name} verified'] = dict(right=right(r.transform, T_ref), accepted=bool(r.success),
                                              ms=(time.perf_counter() - t0) * 1e3)
    return out


def summary(rows, method):
    found = [r['methods'][method] for r in rows]
    ok = np.array([f['right'] for f in found])
    accepted = np.array([f['accepted'] for f in found])
    return dict(pairs=len(found), right=int(ok.sum()), accepted_right=int((ok & accepted).sum()),
                accepted_wrong=int((~ok & accepted).sum()), ms_median=float(np.median([f['ms'] for f in found])))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--labels', default='runs/labels', help='`ptt label` folders of the real recordings')
    parser.add_argument('--per-recording', type=int, default=8, help='pairs drawn from each recording')
    parser.add_argument('--headings', type=int, default=GLOBAL_HEADINGS,
                        help="the global mode's headings (default: the node's recovery's)")
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--weights', default=None, help='weights file (default: the shipped one; without a '
                                                        'calibration beside it the accepted columns mean little)')
    parser.add_argument('--json', default='', help='write the rows and the summary here')
    args = parser.parse_args()
    labels = Path(args.labels)
    missing = [n for n in RECORDINGS if not (labels / n / 'poses.txt').is_file()]
    if missing:
        sys.exit(f'no `ptt label` folder for {", ".join(missing)} under {labels}: run `ptt label '
                 f'{shared_data_dir() / "real" / missing[0]} --out {labels / missing[0]}` first')
    registrar = Registrar.from_pretrained(args.weights, refine='gicp')
    network_alone = registrar.configured(**{'refine.method': 'none'})
    classical = (FpfhRansac(), KissMatcher())
    rng = np.random.default_rng(args.seed)
    rows, dropped = [], {}
    for name in RECORDINGS:
        seq = KittiSequence(labels / name)
        kept = 0
        for i, j, distance in pairs(labels / name, rng):
            if kept == args.per_recording:
                break
            target, source = seq.scan(i), seq.scan(j)
            T_ref = reference(target, source, np.linalg.inv(seq.poses[i]) @ seq.poses[j])
            if T_ref is None:
                dropped[name] = dropped.get(name, 0) + 1
                continue
            kept += 1
            found = run_pair(registrar, network_alone, source, target, T_ref, args.headings, classical)
            rows.append(dict(recording=name, i=i, j=j, distance_m=distance, methods=found))
            print(f'{name:<15} {i:>3} {j:>3} {distance:5.1f} m  ' + '  '.join(
                f"{m}: {'R' if f['right'] else '-'}{'A' if f['accepted'] else '-'}" for m, f in found.items()),
                flush=True)
    if not rows:
        sys.exit('no pair kept a consistent reference')
    methods = list(rows[0]['methods'])
    table = {m: summary(rows, m) for m in methods}
    by_recording = {n: {m: summary([r for r in rows if r['recording'] == n], m) for m in methods}
                    for n in RECORDINGS if any(r['recording'] == n for r in rows)}
    print(f"\n{len(rows)} pairs {LOW_M:g}-{HIGH_M:g} m apart (draws replaced for an inconsistent reference: "
          f"{sum(dropped.values())})")
    print(f"{'method':<34} {'pairs':>5} {'right':>5} {'acc right':>9} {'acc wrong':>9} {'ms':>7}")
    for m, s in table.items():
        print(f"{m:<34} {s['pairs']:>5} {s['right']:>5} {s['accepted_right']:>9} {s['accepted_wrong']:>9} "
              f"{s['ms_median']:>7.0f}")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(summary=table, by_recording=by_recording, dropped=dropped,
                                                   rows=rows, headings=args.headings, seed=args.seed), indent=2))


if __name__ == '__main__':
    main()
