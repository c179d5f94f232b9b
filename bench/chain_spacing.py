"""Does a recording's chained reference hold over longer steps? Open3D point-to-plane ICP (neither KISS-ICP, which
made the chain, nor small_gicp nor the network) between scans s apart, started from the chained pose and from it
with the translation 10 % longer: per spacing, the ICP translation's length against the chain's (median, min,
max). A ratio far from 1 that both starts reach is a minimum the chain does not lie in. With --reference FILE, also
the chain of ICP between every K-th scan (--reference-every K) as a trajectory for `bench/node_latency.py
--reference` (the scans between keep the recording's chain from the last K-th one).

    .venv/bin/python bench/chain_spacing.py ../shared/data/real/lidar128_drive [--json J]
"""
import argparse
import json
from pathlib import Path

import numpy as np
import open3d as o3d

from ptt_ros.data.kitti import KittiSequence
from ptt_ros.evaluation.trajectory import write_kitti

VOXEL_M = 0.25
MAX_RANGE_M = 80.0
ICP_DISTANCES_M = (2.0, 0.75, 0.3)   # wide first: the chain's start can be 1 m off over 10 scans
STARTS = (1.0, 1.1)                  # the chained translation scaled by these


def cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    xyz = points[np.linalg.norm(points[:, :3], axis=1) < MAX_RANGE_M, :3].astype(np.float64)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz)).voxel_down_sample(VOXEL_M)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=1.0, max_nn=30))
    return pcd


def icp(source, target, initial) -> np.ndarray:
    """T_target_source, point-to-plane, one round per distance of ICP_DISTANCES_M."""
    T = initial
    for distance in ICP_DISTANCES_M:
        T = o3d.pipelines.registration.registration_icp(
            source, target, distance, T, o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50)).transformation
    return np.asarray(T)


def icp_chain(chain: np.ndarray, every: int, cloud_of) -> np.ndarray:
    """(F, 4, 4) poses: every `every`-th scan chained by ICP from the last one, each started from the chain's step;
    the scans between placed by the chain from the last of those."""
    poses = np.array(chain, dtype=np.float64)
    for a in range(0, len(chain), every):
        if a:
            previous = a - every
            poses[a] = poses[previous] @ icp(cloud_of(a), cloud_of(previous),
                                             np.linalg.inv(chain[previous]) @ chain[a])
        for k in range(a + 1, min(a + every, len(chain))):
            poses[k] = poses[a] @ np.linalg.inv(chain[a]) @ chain[k]
    return poses


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('input', help='a KITTI-layout folder with poses.txt (the chain)')
    parser.add_argument('--spacings', default='1,2,3,4,5,6,8,10,15,20', help='scans apart')
    parser.add_argument('--every', type=int, default=6, help='a pair starts at every this many scans')
    parser.add_argument('--json', default='', help='write the figures here')
    parser.add_argument('--reference', default='', metavar='FILE', help='write the ICP chain here (KITTI text)')
    parser.add_argument('--reference-every', type=int, default=10, metavar='K', help='its scans apart')
    args = parser.parse_args()
    seq = KittiSequence(args.input)
    clouds = {}

    def cloud_of(i):
        if i not in clouds:
            clouds[i] = cloud(seq.scan(i))
        return clouds[i]

    figures = {}
    print(f"{'spacing':>7} {'pairs':>5} {'chain m':>7} " + ' '.join(f"{'ratio from x' + str(k):>24}" for k in STARTS))
    for s in (int(v) for v in args.spacings.split(',')):
        chained = [(i, i + s, np.linalg.inv(seq.poses[i]) @ seq.poses[i + s])
                   for i in range(0, len(seq) - s, args.every)]
        row = dict(pairs=len(chained), chain_m=float(np.median([np.linalg.norm(C[:3, 3]) for _, _, C in chained])))
        for k in STARTS:
            ratios = []
            for i, j, C in chained:
                start = C.copy()
                start[:3, 3] *= k
                T = icp(cloud_of(j), cloud_of(i), start)
                ratios.append(np.linalg.norm(T[:3, 3]) / np.linalg.norm(C[:3, 3]))
            row[f'from_{k}'] = dict(median=float(np.median(ratios)), min=float(min(ratios)), max=float(max(ratios)))
        figures[s] = row
        print(f"{s:>7} {row['pairs']:>5} {row['chain_m']:>7.2f} " + ' '.join(
            f"{row[f'from_{k}']['median']:>10.3f} ({row[f'from_{k}']['min']:.3f}-{row[f'from_{k}']['max']:.3f})"
            for k in STARTS), flush=True)
    out = dict(input=str(args.input), spacings=figures)
    if args.reference:
        poses = icp_chain(seq.poses, args.reference_every, cloud_of)
        kept = list(range(0, len(seq), args.reference_every))
        lengths = [float(np.linalg.norm(np.diff(P[kept, :3, 3], axis=0), axis=1).sum()) for P in (seq.poses, poses)]
        out['reference'] = dict(file=args.reference, every=args.reference_every, chain_path_m=lengths[0],
                                icp_path_m=lengths[1])
        print(f'every {args.reference_every}th scan: path {lengths[0]:.2f} m chained, {lengths[1]:.2f} m by ICP')
        write_kitti(args.reference, poses)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + '\n')


if __name__ == '__main__':
    main()
