"""Where the network's correspondences err: bias of the decoder's matches against the sensor displacement.

On held-out simulated HDL-64E pairs (config/splits.yaml test split) `--offsets` frames apart, the source is first
moved into the target frame by the ground truth, so identity is the right answer. For every source superpoint the
network calls overlapping (sigmoid > 0.5) it compares the decoder's correspondence with the true position; the
error is split into the component along the sensor displacement (from the target's sensor to the moved source's)
and across it. An unbiased matcher has a mean along-error near 0 at every displacement; a matcher that prefers
points at the same position relative to their own sensor (a view-dependent feature) shows an along-error that
grows with the displacement. The last column is the pose the network returns on that aligned pair (ideal: 0 m).
Superpoints sampled on both scans are unbiased (nearest-superpoint pairs give under 0.15 m): any bias is the
network's.

    .venv/bin/python bench/matching_bias.py [--weights PATH] [--offsets 2 5 10] [--pairs 3] [--json out.json]
"""
import argparse
import json
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros import Registrar
from ptt_ros.geometry import transform_points
from registration_targets import hdl64_test_drives   # bench/ is on sys.path when run as a script


@torch.no_grad()
def pair_bias(registrar, source, target, T):
    """(along-errors (K,), across-errors (K,), sensor displacement m, returned translation m) of one pair."""
    moved = registrar.prepare(transform_points(source[:, :3], T))
    target_scan = registrar.prepare(target)
    out = registrar.model(moved.scan, target_scan.scan, moved.feats, target_scan.feats)
    keep = out['src_overlap'].sigmoid() > 0.5
    error = (out['src_corr'] - out['src_xyz'])[keep].double().numpy()   # the truth is the point itself
    displacement = T[:3, 3]
    distance = float(np.linalg.norm(displacement))
    along_axis = displacement / max(distance, 1e-9)
    along = error @ along_axis
    across = np.linalg.norm(error - along[:, None] * along_axis, axis=1)
    returned = float(np.linalg.norm(out['transform'].double().cpu().numpy()[:3, 3]))   # the decoder's pose
    return along, across, distance, returned


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--weights', default=None)
    parser.add_argument('--offsets', type=int, nargs='+', default=[2, 5, 10])
    parser.add_argument('--pairs', type=int, default=3, help='pairs per test drive and offset')
    parser.add_argument('--json', default=None)
    args = parser.parse_args()
    torch.set_num_threads(2)
    registrar = Registrar.from_pretrained(args.weights, device='cpu', refine='none')
    drives = hdl64_test_drives(max(args.offsets) * args.pairs + 1)
    rows = []
    for offset in args.offsets:
        along, across, distances, returned = [], [], [], []
        for sim in drives:
            for k in range(args.pairs):
                i, j = offset * k, offset * k + offset
                T = np.linalg.inv(sim.poses[i]) @ sim.poses[j]
                a, c, d, r = pair_bias(registrar, sim.scan(j), sim.scan(i), T)
                along.append(a)
                across.append(c)
                distances.append(d)
                returned.append(r)
        along, across = np.concatenate(along), np.concatenate(across)
        rows.append(dict(offset_frames=offset, pairs=len(distances), displacement_m=float(np.mean(distances)),
                         along_mean_m=float(along.mean()), along_median_m=float(np.median(along)),
                         across_median_m=float(np.median(across)), returned_translation_m=float(np.mean(returned))))
    print(f"{'offset':>6} {'pairs':>5} {'displ. m':>8} {'along mean':>10} {'along med':>9} {'across med':>10} "
          f"{'returned m':>10}")
    for r in rows:
        print(f"{r['offset_frames']:>6} {r['pairs']:>5} {r['displacement_m']:>8.2f} {r['along_mean_m']:>10.2f} "
              f"{r['along_median_m']:>9.2f} {r['across_median_m']:>10.2f} {r['returned_translation_m']:>10.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(weights=args.weights or 'default', rows=rows), indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
