"""The shipped model against the targets of weights/MODEL_CARD.md: network alone (no ICP refinement).

1. Held-out simulated test split (config/splits.yaml), HDL-64E, pairs 10 frames apart; also reported on the pairs
   whose travel is observable (travel_information): one test drive is a featureless corridor.
2. Real scans never seen in training, the source moved by a seeded random rigid motion (yaw +-180 deg, tilt <= 5
   deg, translation <= 10 m; 20 draws a pair): ../shared/data/velodyne32_pair, consecutive balm_realworld pairs.
3. Cost of one KITTI-size pair (120k points each): median latency on 2 threads, peak RSS.
4. The real validation sets (bench/real_sets.py): the validation parts of the real recordings, per sensor and
   distance band, the network alone and with GICP next to GICP from identity, FPFH + RANSAC + ICP and KISS-Matcher
   on the same pairs, and a global set of their pairs under 10 m moved by random motions. `--part train` runs
   them on the training parts instead: no weights saw those scans and nothing was chosen on them, so their RR is a
   test figure (the calibration was fitted there, so their accepted / wrong counts are not).

    .venv/bin/python bench/registration_targets.py [--weights weights/ptt_cpu.pt] [--json out.json] [--quick]
        [--headings 4] [--fine-iterations N]
        [--pairs-per-drive 10] [--sets sim,global,cost,real] [--labels runs/labels] [--per-band 10]
        [--ablate [--variants "all,no heading retry"]] [--part val|train]

The global sets run the network at `--headings` source headings (Registrar.register(..., headings=N)) without a
prior; the default is config.GLOBAL_HEADINGS.
"""
import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros.data.clouds import read_balm_poses, read_cloud
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.evaluation.pairwise import pair_errors, summarize_pairs
from ptt_ros.paths import shared_data_dir
from ptt_ros import Registrar
from ptt_ros.registrar.config import GLOBAL_HEADINGS
from ptt_ros.training.data import moved, random_motion

OBSERVABLE_MIN = 0.02   # travel_information below this: the shift along the road is not observable


def evaluate(registrar, pairs, headings=0, observable=None):
    """pairs: [(src, tgt, T_gt)] -> summary dict with RR, mean/median errors, and per-hypothesis counts.
    observable: optional (K,) bool; the summary then also holds 'observable', the same figures on those pairs."""
    est, gt, hyps, fine, flagged, degenerate, landmarks = [], [], [], 0, 0, 0, 0
    t0 = time.perf_counter()
    for src, tgt, T in pairs:
        res = registrar.register(src, tgt, headings=headings)
        est.append(res.transform)
        gt.append(T)
        hyps.append(res.hypothesis)
        fine += res.fine
        flagged += not res.success
        degenerate += res.degenerate
        landmarks += res.landmarks > 0
    rre, rte, ok = pair_errors(np.array(est), np.array(gt))
    out = summarize_pairs(rre, rte, ok)
    out['RRE_deg_all_mean'] = float(rre.mean())
    out['RTE_m_all_mean'] = float(rte.mean())
    out['hypotheses'] = {h: hyps.count(h) for h in sorted(set(hyps))}
    out['fine_kept'] = fine   # pairs where the fine matcher's correction was kept
    out['flagged'] = flagged       # pairs the Registrar's quality gates rejected
    out['degenerate'] = degenerate   # pairs whose target cannot pin down a horizontal shift (a corridor)
    out['landmarks'] = landmarks     # low-observability targets whose shift the landmarks settled (not degenerate)
    out['seconds_per_pair'] = (time.perf_counter() - t0) / len(pairs)
    if observable is not None:
        keep = np.asarray(observable, dtype=bool)
        out['observable'] = summarize_pairs(rre[keep], rte[keep], ok[keep])
    return out


def travel_information(target, T, radius=50.0):
    """How well the target's geometry pins down a shift along the travel direction: the mean of (n . d)^2 over the
    surface normals n of the target (0.3 m grid, within `radius`), d the direction from the target's sensor to the
    source's. About 0.15-0.2 in streets; near 0 in a featureless corridor, where no registration can tell how far
    the vehicle moved (a pure corridor drive of the test split measured 0.00)."""
    import open3d as o3d
    p = np.asarray(target[:, :3], dtype=np.float64)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p[np.linalg.norm(p, axis=1) < radius]))
    cloud = cloud.voxel_down_sample(0.3)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    d = T[:3, 3] / max(np.linalg.norm(T[:3, 3]), 1e-9)
    return float(np.mean((np.asarray(cloud.normals) @ d) ** 2))


def moved_pairs(src, tgt, T, draws, seed):
    """The protocol of the real-data targets: `draws` random motions of the source."""
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(draws):
        M = random_motion(rng, 180.0, 5.0, 10.0)
        pairs.append((moved(M, src), tgt, T @ np.linalg.inv(M)))
    return pairs


def hdl64_test_drives(frames):
    """Simulators of the test split's HDL-64E sequences (config/splits.yaml), `frames` scans each."""
    from dataclasses import replace
    from ptt_ros.data.splits import load_splits
    return [replace(spec, frames=frames).make() for spec in load_splits()['test'] if spec.sensor == 'hdl64']


def sim_test_pairs(per_seq):
    pairs = []
    for sim in hdl64_test_drives(10 * per_seq + 1):
        for k in range(per_seq):
            i, j = 10 * k, 10 * k + 10
            pairs.append((sim.scan(j), sim.scan(i), np.linalg.inv(sim.poses[i]) @ sim.poses[j]))
    return pairs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--weights', default=None)
    parser.add_argument('--json', default=None)
    parser.add_argument('--quick', action='store_true', help='fewer pairs (smoke run)')
    parser.add_argument('--headings', type=int, default=GLOBAL_HEADINGS,
                        help='global sets: the network at this many source headings (Registrar.register)')
    parser.add_argument('--pairs-per-drive', type=int, default=10,
                        help='simulated test pairs per HDL-64E test drive (frames 0-10, 10-20, ...)')
    parser.add_argument('--fine-iterations', type=int, default=None,
                        help="iterations of the weights' fine matcher (default: the weights' own; "
                             "0: the coarse network alone)")
    parser.add_argument('--sets', default='sim,global,cost,real',
                        help='which sets to run: sim, global, cost, real (comma-separated)')
    parser.add_argument('--labels', default='runs/labels',
                        help='folder of the real recordings labelled by `ptt label` (labelled there when missing)')
    parser.add_argument('--per-band', type=int, default=10, help='real sets: pairs per distance band and sensor')
    parser.add_argument('--part', default='val', choices=('val', 'train'),
                        help="real sets: the recordings' validation parts, or their training parts (test RR)")
    parser.add_argument('--ablate', action='store_true',
                        help='real sets: the network alone with each search heuristic taken away, instead of the '
                             'method comparison')
    parser.add_argument('--variants', default=None,
                        help="with --ablate: the variants to run, comma-separated ('all', "
                             "'no fine matcher', 'no landmarks', '24 headings', ...; default: every one)")
    args = parser.parse_args()
    sets = set(args.sets.split(','))
    torch.set_num_threads(2)
    data = shared_data_dir()
    net = Registrar.from_pretrained(args.weights, device='cpu', refine='none', fine_iterations=args.fine_iterations)
    rows = {}
    draws = 4 if args.quick else 20

    t0 = time.time()
    if 'sim' in sets:
        sim_pairs = sim_test_pairs(1 if args.quick else args.pairs_per_drive)
        observable = [travel_information(tgt, T) >= OBSERVABLE_MIN for _, tgt, T in sim_pairs]
        rows['sim_test_hdl64_10frames'] = evaluate(net, sim_pairs, observable=observable)
    if 'global' in sets:
        global_sets(rows, net, data, draws, args)
    if 'cost' in sets:
        cost(rows, net, data, args)
    real = {}
    if 'real' in sets:
        from real_sets import ablation_rows, print_rows, real_rows   # bench/ is on sys.path as a script
        per_band = 2 if args.quick else args.per_band
        if args.ablate:
            real = ablation_rows(net, data, args.labels, per_band, args.headings,
                                 None if args.variants is None else set(args.variants.split(',')))
        else:
            real = real_rows(net, net.configured(refine='gicp'), data, args.labels, per_band,
                             args.headings, args.part)
    report(rows, net, args, time.time() - t0)
    if real:
        print_rows(real)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(rows, real=real, headings=args.headings,
                                                   fine_iterations=net.fine_iterations), indent=2))
    return 0


def global_sets(rows, net, data, draws, args):
    """The real pairs close together under random global motions (velodyne32_pair, balm_realworld)."""
    vel = data / 'velodyne32_pair'
    src, tgt = read_cloud(vel / 'source.ply'), read_cloud(vel / 'target.ply')
    T_ref = np.loadtxt(vel / 'T_target_source.txt')
    rows['velodyne32_pair_global'] = evaluate(net, moved_pairs(src, tgt, T_ref, draws, seed=1), args.headings)
    balm = data / 'balm_realworld'
    poses, _ = read_balm_poses(balm / 'alidarPose.csv')
    frames = sorted(int(p.stem[4:]) for p in (balm / 'pcd').glob('full*.pcd'))
    pairs = []
    step = 5 if args.quick else 1
    for k in range(0, len(frames) - 1, step):
        a, b = frames[k], frames[k + 1]
        if b != a + 1:
            continue
        s, t = read_cloud(balm / 'pcd' / f'full{b}.pcd'), read_cloud(balm / 'pcd' / f'full{a}.pcd')
        pairs += moved_pairs(s, t, np.linalg.inv(poses[a]) @ poses[b], 1 if args.quick else 2, seed=b)
    rows['balm_consecutive_global'] = evaluate(net, pairs, args.headings)


def cost(rows, net, data, args):
    """A KITTI-size pair, network alone, one start: median latency and peak RSS."""
    kitti = KittiSequence(data / 'kitti07_first4')
    a, b = kitti.scan(3), kitti.scan(0)
    times = []
    for _ in range(2 if args.quick else 7):
        t = time.perf_counter()
        net.register(a, b)
        times.append((time.perf_counter() - t) * 1e3)
    rows['cost_kitti_pair'] = {'points': [len(a), len(b)], 'median_ms': statistics.median(times[1:]),
                               'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def report(rows, net, args, seconds):
    print(f'weights: {args.weights or "default"}   (network alone, no ICP; '
          f'{net.fine_iterations} fine-matcher iterations; '
          f'global sets at {args.headings} headings; '
          f'{seconds:.0f} s)')
    print(f"{'set':<28} {'pairs':>5} {'RR':>6} {'RRE_deg':>8} {'RTE_m':>7} {'fine':>5} "
          f"{'flagged':>7} {'degenerate':>10} {'landmarks':>9} {'s/pair':>6} {'hypotheses'}")
    for name, r in rows.items():
        if name.startswith('cost'):
            continue
        f = lambda v: f'{v:.3f}' if v is not None else '-'  # noqa: E731
        print(f"{name:<28} {r['pairs']:>5} {f(r['RR']):>6} {f(r['RRE_deg']):>8} {f(r['RTE_m']):>7} "
              f"{r['fine_kept']:>5} {r['flagged']:>7} {r['degenerate']:>10} "
              f"{r['landmarks']:>9} {r['seconds_per_pair']:>6.2f} {r['hypotheses']}")
        if 'observable' in r:
            o = r['observable']
            print(f"{'  observable travel only':<28} {o['pairs']:>5} {f(o['RR']):>6} {f(o['RRE_deg']):>8} "
                  f"{f(o['RTE_m']):>7}")
    for name, c in rows.items():
        if name.startswith('cost'):
            print(f"KITTI pair {c['points']}, one start: median {c['median_ms']:.0f} ms, peak RSS "
                  f"{c['peak_rss_mb']:.0f} MB")


if __name__ == '__main__':
    sys.exit(main())
