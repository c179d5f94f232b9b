"""Where the local hypothesis fails on real pairs far apart: for each backbone stage and matching design, how many
putative matches it hands the solver, how many of them are true, and whether the solve is right.

    .venv/bin/python bench/local_designs.py [--per-recording 8 | --jumps N] [--low 20 --high 50] [--weights W] \
        [--grid-scale S] [--json J]

Pairs and references as bench/long_range.py (GICP from the chained pose, both ways); with --jumps N instead the
pairs of bench/node_latency.py's `--jump` seeds 0..N-1 on each recording (the last scan before the jump and the
first after it, 20-50 m of path apart). A match is true when the reference maps its source point within the
solver's noise bound of its target point. Every design leaves out the points within local.min_range of the sensor,
as the Registrar does. Designs: 'mutual' (the Registrar's, GNC), 'quatro' (the same matches, Quatro's yaw-only
solve), 'top2' (each point's two nearest features, both ways), 'ratio R' (the mutual matches whose feature distance
is under R times the second nearest), 'bound B voxel' (the mutual matches solved with a noise bound of B times the
stage's grid) and 'stages 2+3' (both stages' mutual matches in one solve); 'stage 2 or 3 mutual' counts the pairs
where either stage's solve is right. Right: RRE < 5 deg and RTE < 2 m. The pairs span whole recordings: a
diagnosis, no test figure.
"""
import argparse
import json
import sys
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.registrar.local import beyond, cosine_similarity, mutual_matches, solve
from long_range import RECORDINGS, pairs, reference, right
from recording_replay import seeded_jumps
from ptt_ros.evaluation.odometry import path_distances
from ptt_ros.paths import shared_data_dir


def top_matches(fx, fy, k):
    """Each point's k nearest features, both ways, without repeats: (i (K,), j (K,))."""
    sim = cosine_similarity(fx, fy)
    a = np.argsort(-sim, axis=1)[:, :k]
    b = np.argsort(-sim, axis=0)[:k, :]
    pairs_ = {(i, int(j)) for i in range(len(fx)) for j in a[i]} | {(int(i), j) for j in range(len(fy)) for i in b[:, j]}
    ij = np.array(sorted(pairs_))
    return ij[:, 0], ij[:, 1]


def measure(src_points, tgt_points, i, j, T_ref, bound, quatro=False):
    """dict(matches, true, right, inliers) of one design's matches i <-> j."""
    src, dst = src_points[i], tgt_points[j]
    moved = src @ T_ref[:3, :3].T + T_ref[:3, 3]
    true = int((np.linalg.norm(moved - dst, axis=1) < bound).sum())
    T, inliers = solve(src, dst, bound, quatro) if len(i) >= 3 else (None, 0)
    return dict(matches=int(len(i)), true=true, right=bool(T is not None and right(T, T_ref)), inliers=int(inliers))


def ratio_matches(fx, fy, mutual, ratio):
    """Of the mutual matches (i, j) of features fx, fy, those whose feature distance is under `ratio` times the
    source point's second nearest: (i, j)."""
    i, j = mutual
    distance = np.sqrt(np.maximum(2.0 - 2.0 * np.sort(cosine_similarity(fx[i], fy), axis=1)[:, ::-1][:, :2], 0.0))
    keep = distance[:, 0] < ratio * distance[:, 1]
    return i[keep], j[keep]


def designs(S, G, stages, T_ref, bound, min_range, voxels):
    """{design: measure()} of one pair; every stage's points within min_range m of the sensor left out as the
    Registrar does (local.beyond); voxels: each stage's grid (m)."""
    local = [[beyond(p, f, min_range) for p, f in scan.local] for scan in (S, G)]
    mutual = [mutual_matches(fs, ft) for (_, fs), (_, ft) in zip(*local)]   # each stage's, shared by the designs
    out = {}
    for k, s in enumerate(stages):
        (ps, fs), (pt, ft) = local[0][k], local[1][k]
        out[f'stage {s} mutual'] = measure(ps, pt, *mutual[k], T_ref, bound)
        out[f'stage {s} quatro'] = measure(ps, pt, *mutual[k], T_ref, bound, quatro=True)
        out[f'stage {s} top2'] = measure(ps, pt, *top_matches(fs, ft, 2), T_ref, bound)
        for ratio in (0.95, 0.9):
            out[f'stage {s} ratio {ratio:g}'] = measure(ps, pt, *ratio_matches(fs, ft, mutual[k], ratio), T_ref,
                                                        bound)
        for share in (0.5, 0.75):
            out[f'stage {s} bound {share:g} voxel'] = measure(ps, pt, *mutual[k], T_ref, share * voxels[k])
    if 2 in stages and 3 in stages:
        k2, k3 = stages.index(2), stages.index(3)
        (i2, j2), (i3, j3) = mutual[k2], mutual[k3]
        ps = np.concatenate([local[0][k2][0][i2], local[0][k3][0][i3]])
        pt = np.concatenate([local[1][k2][0][j2], local[1][k3][0][j3]])
        idx = np.arange(len(ps))
        out['stages 2+3'] = measure(ps, pt, idx, idx, T_ref, bound)
    return out


def jump_pairs(folder, seeds):
    """[(i, j, distance m)]: the last scan before and the first after bench/node_latency.py's jump of each seed."""
    path = path_distances(KittiSequence(folder).poses)
    return [(indices[at - 1], indices[at], float(path[indices[at]] - path[indices[at - 1]]))
            for indices, at in seeded_jumps(path, seeds)]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--labels', default='runs/labels', help='the recordings labelled by `ptt label`')
    parser.add_argument('--per-recording', type=int, default=8, help='pairs a recording')
    parser.add_argument('--low', type=float, default=20.0, help='the least path between a pair (m)')
    parser.add_argument('--high', type=float, default=50.0, help='the most path between a pair (m)')
    parser.add_argument('--jumps', type=int, default=0, metavar='N',
                        help="the node's jump pairs of seeds 0..N-1 a recording instead of --per-recording pairs")
    parser.add_argument('--stages', type=int, nargs='+', default=[1, 2, 3], help='the backbone stages matched')
    parser.add_argument('--weights', default=None, help='a checkpoint (default: the shipped weights)')
    parser.add_argument('--grid-scale', type=float, default=None,
                        help="the backbone's grids at this multiple of the weights' (default: network.grid_scale)")
    parser.add_argument('--seed', type=int, default=0, help='the pairs drawn')
    parser.add_argument('--json', default='', help='write the figures here')
    args = parser.parse_args()
    registrar = Registrar.from_pretrained(args.weights, refine='none', **{'local.stages': tuple(args.stages),
                                                                       'network.grid_scale': args.grid_scale})
    stages = list(registrar.local_stages)
    bound = registrar.config.local.noise_bound
    voxels = [registrar.model.cfg.backbone.first_voxel * 2 ** s for s in stages]
    rng = np.random.default_rng(args.seed)
    rows = []
    for name in RECORDINGS:
        seq = KittiSequence(Path(args.labels) / name)
        kept = 0
        # the jumps on the recording's own poses, as bench/node_latency.py draws them
        drawn = (jump_pairs(shared_data_dir() / 'real' / name, args.jumps) if args.jumps
                 else pairs(Path(args.labels) / name, rng))
        for i, j, distance in drawn:
            if not args.jumps and kept == args.per_recording:
                break
            if not args.low <= distance <= args.high:
                continue
            target, source = seq.scan(i), seq.scan(j)
            T_ref = reference(target, source, np.linalg.inv(seq.poses[i]) @ seq.poses[j])
            if T_ref is None:
                continue
            kept += 1
            found = designs(registrar.prepare(source), registrar.prepare(target), stages, T_ref, bound,
                            registrar.config.local.min_range, voxels)
            rows.append(dict(recording=name, i=i, j=j, distance_m=distance, designs=found))
            print(f'{name:<15} {i:>3} {j:>3} {distance:5.1f} m  ' + '  '.join(
                f"{d}: {f['true']}/{f['matches']} {'R' if f['right'] else '-'}" for d, f in found.items()), flush=True)
    if 2 in stages and 3 in stages:
        for r in rows:
            d = r['designs']
            d['stage 2 or 3 mutual'] = dict(right=d['stage 2 mutual']['right'] or d['stage 3 mutual']['right'])
    names = list(rows[0]['designs'])
    print(f'\n{len(rows)} pairs {args.low:g}-{args.high:g} m apart; true matches / matches (median), right solves')
    summary = {}
    for d in names:
        f = [r['designs'][d] for r in rows]
        summary[d] = dict(right=sum(x['right'] for x in f))
        line = f"{d:<19} right {summary[d]['right']:>3} of {len(rows)}"
        if 'true' in f[0]:
            summary[d].update(median_true=float(np.median([x['true'] for x in f])),
                              median_matches=float(np.median([x['matches'] for x in f])))
            line += f"  true {summary[d]['median_true']:6.1f} of {summary[d]['median_matches']:7.1f}"
        print(line)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(rows=rows, summary=summary), indent=1) + '\n')


if __name__ == '__main__':
    sys.exit(main())
