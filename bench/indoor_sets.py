"""Scans unlike a street: simulated indoor and solid-state test drives, real balm_realworld and 3dmatch_pair, the
Registrar (its defaults, or settings given with --set) next to KISS-Matcher and FPFH + RANSAC on the same pairs in
the same run.

Simulated sets (`ptt sim --scene office|warehouse`, seeds no training uses; `--split val` for choosing, `test`
for reporting): per drive, pairs 1 to 20 frames apart (a seeded draw), the source turned about its sensor by a
random yaw (any). Real sets: balm_realworld's consecutive scans (2 Hz, up to 48 deg a step) turned the same way;
3dmatch_pair as recorded. A pose is right at RRE < 5 deg and RTE < 0.3 m (a room's tolerance, not a street's 2 m).
Columns: RR, `wrong` (a wrong pose reported as a success), `flagged` (the method reported a failure), `overlap`
(right / pairs among those whose source has at least OVERLAP_MIN of its points within OVERLAP_M of the target under
the reference: a narrow view that turned away from what the other scan saw leaves nothing to register) and for the
Registrar its rejection reasons.

    .venv/bin/python bench/indoor_sets.py [--split val|test] [--pairs 10] [--frames 80]
        [--set local.noise_bound=0.3 ...] [--sets sim,balm,3dmatch] [--methods ptt,kiss-matcher,fpfh-ransac]
        [--json out.json]
"""
import argparse
import json
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros import Registrar
from ptt_ros.data.clouds import read_balm_poses, read_cloud
from ptt_ros.data.sim import Simulator
from ptt_ros.evaluation.confidence import true_overlap
from ptt_ros.evaluation.global_methods import FpfhRansac, KissMatcher
from ptt_ros.evaluation.pairwise import Thresholds
from ptt_ros.paths import shared_data_dir
from ptt_ros.training.data import moved, random_motion
from bench_args import parse_settings, run_bench   # bench/ is on sys.path as a script
from real_sets import Classical, PttMethod, score

# (scene, sensor): the solid-state rosette and short-range spinning sensors in both indoor kinds; a drive's seed
# is its split's first seed plus its index
DRIVES = (('office', 'mid70'), ('warehouse', 'mid70'), ('office', 'os0-128'), ('warehouse', 'vlp16'),
          ('office', 'vlp16'), ('warehouse', 'os0-128'))
SPLIT_SEEDS = {'val': 9100, 'test': 9000}
RIGHT = Thresholds(rre_max_deg=5.0, rte_max_m=0.3)
OVERLAP_M, OVERLAP_MIN = 0.2, 0.3   # a source point overlaps within this (m) of the target; a pair, with this share


def overlap_shares(pairs) -> np.ndarray:
    """(P,) the share of each pair's source points within OVERLAP_M of its target under the reference."""
    return np.array([true_overlap(src[:, :3], tgt[:, :3], T, OVERLAP_M).mean() for src, tgt, T in pairs])


def turned(rng, src, T):
    """The source turned about its sensor by a random yaw: (points, T_target_source of the turned points)."""
    M = random_motion(rng, 180.0, 0.0, 0.0)
    return moved(M, src), T @ np.linalg.inv(M)


def sim_sets(split, pairs, frames, seed=0):
    """Yields (name, [(source, target, T)]): `pairs` pairs a drive, 1 to 20 frames apart, sources turned."""
    rng = np.random.default_rng(seed)
    for k, (scene, sensor) in enumerate(DRIVES):
        sim = Simulator(seed=SPLIT_SEEDS[split] + k, sensor=sensor, frames=frames, scene=scene)
        out = []
        for _ in range(pairs):
            gap = int(rng.integers(1, 21))
            i = int(rng.integers(0, frames - gap))
            src, T = turned(rng, sim.scan(i + gap), sim.relative_pose(i, i + gap))
            out.append((src, sim.scan(i), T))
        yield f'sim_{scene}_{sensor}', out


def balm_set(data, seed=0):
    """balm_realworld's consecutive pairs, sources turned."""
    rng = np.random.default_rng(seed)
    balm = data / 'balm_realworld'
    poses, _ = read_balm_poses(balm / 'alidarPose.csv')
    frames = sorted(int(p.stem[4:]) for p in (balm / 'pcd').glob('full*.pcd'))
    out = []
    for a, b in zip(frames, frames[1:]):
        src, T = turned(rng, read_cloud(balm / 'pcd' / f'full{b}.pcd'), np.linalg.inv(poses[a]) @ poses[b])
        out.append((src, read_cloud(balm / 'pcd' / f'full{a}.pcd'), T))
    return out


def match_set(data):
    folder = data / '3dmatch_pair'
    return [(np.load(folder / 'src.npy'), np.load(folder / 'ref.npy'), np.load(folder / 'gt.npy'))]


def methods(names, settings):
    """{name: pair method (bench/real_sets.py)} of `names`; the Registrar with `settings`, at its own headings."""
    table = {'ptt': lambda: PttMethod('ptt', Registrar.from_pretrained(**settings), headings=None),
             'kiss-matcher': lambda: Classical(KissMatcher()), 'fpfh-ransac': lambda: Classical(FpfhRansac())}
    return {name: table[name]() for name in names}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--split', default='val', choices=tuple(SPLIT_SEEDS),
                        help='simulated drives: val (for choosing) or test (for reporting); default val')
    parser.add_argument('--pairs', type=int, default=10, help='pairs a simulated drive (default 10)')
    parser.add_argument('--frames', type=int, default=80, help='scans a simulated drive (default 80)')
    parser.add_argument('--sets', default='sim,balm,3dmatch')
    parser.add_argument('--methods', default='ptt,kiss-matcher,fpfh-ransac')
    parser.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                        help="a Registrar setting (JSON value), e.g. network.grid_scale=0.3")
    parser.add_argument('--json', default=None)
    args = parser.parse_args(argv)
    data = shared_data_dir()
    sets = args.sets.split(',')
    todo = []
    if 'sim' in sets:
        todo += list(sim_sets(args.split, args.pairs, args.frames))
    if 'balm' in sets:
        todo.append(('balm_consecutive_turned', balm_set(data)))
    if '3dmatch' in sets:
        todo.append(('3dmatch_pair', match_set(data)))
    settings = parse_settings(args.set)
    runners = methods(args.methods.split(','), settings)
    rows = {}
    print(f'{"set":28s} {"method":13s} {"RR":>6s} {"right":>5s} {"wrong":>5s} {"flagged":>7s} {"overlap":>7s} '
          f'{"s/pair":>7s}  reasons')
    for name, pairs in todo:
        rows[name] = {}
        overlapping = overlap_shares(pairs) >= OVERLAP_MIN
        for method, pair_method in runners.items():
            r = rows[name][method] = score(pair_method, pairs, RIGHT, per_pair=True)
            ok = np.array([p['right'] for p in r['per_pair']], dtype=bool)
            r.update(overlapping=int(overlapping.sum()), right_overlapping=int((ok & overlapping).sum()))
            overlap = f'{r["right_overlapping"]}/{r["overlapping"]}'
            print(f'{name:28s} {method:13s} {r["RR"]:6.3f} {r["right"]:5d} {r["wrong"]:5d} {r["flagged"]:7d} '
                  f'{overlap:>7s} {r["seconds_per_pair"]:7.2f}  {r["reasons"]}', flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(settings={k: list(v) if isinstance(v, tuple) else v
                                                             for k, v in settings.items()},
                                                   split=args.split, pairs=args.pairs, frames=args.frames,
                                                   right=dict(rre_deg=RIGHT.rre_max_deg, rte_m=RIGHT.rte_max_m),
                                                   overlap=dict(radius_m=OVERLAP_M, min_share=OVERLAP_MIN),
                                                   rows=rows), indent=1))
    return 0


if __name__ == '__main__':
    run_bench(main)
