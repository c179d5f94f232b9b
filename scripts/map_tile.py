"""A map tile from a KITTI-layout recording, to try `ptt register SCAN TILE.npy` against a map.

    .venv/bin/python scripts/map_tile.py build ../shared/data/real/hdl64_city --scan 65 --out runs/tile
    .venv/bin/ptt register ../shared/data/real/hdl64_city/velodyne/000065.bin runs/tile/tile.npy \
        --initial runs/tile/guess.txt --json runs/tile/result.json
    .venv/bin/python scripts/map_tile.py error runs/tile

`build` joins every K-th scan in the recording's world frame (its poses.txt), leaves out the scans within
--exclude metres of --scan (the map must not hold the scan being located), cuts the square --size m across
around --scan's position moved by --centre-offset, and writes OUT/tile.npy, OUT/truth.txt (the scan's pose in the
tile: the T_target_source to find) and OUT/guess.txt (the truth moved by --guess-error x y yaw, m and deg).
`error` prints how far OUT/result.json lies from OUT/truth.txt.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ptt_ros.data.kitti import KittiSequence  # noqa: E402
from ptt_ros.geometry import motion_size, planar_offset, transform_points  # noqa: E402


def build(args):
    import small_gicp
    sequence = KittiSequence(args.recording)
    poses = sequence.poses
    here = poses[args.scan][:2, 3]
    near = np.linalg.norm(poses[:, :2, 3] - here, axis=1) < args.exclude
    parts = [transform_points(sequence.scan(k), poses[k]) for k in range(0, len(sequence), args.every) if not near[k]]
    tile = small_gicp.voxelgrid_sampling(np.concatenate(parts), args.voxel, num_threads=2).points()[:, :3]
    if args.size:
        centre = here + np.asarray(args.centre_offset)
        tile = tile[np.all(np.abs(tile[:, :2] - centre) <= args.size / 2, axis=1)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / 'tile.npy', tile.astype(np.float32))
    np.savetxt(out / 'truth.txt', poses[args.scan])
    np.savetxt(out / 'guess.txt', poses[args.scan] @ planar_offset(*args.guess_error))
    extent = tile[:, :2].max(axis=0) - tile[:, :2].min(axis=0)
    print(f'{out / "tile.npy"}: {len(tile)} points, {extent[0]:.0f} x {extent[1]:.0f} m, from '
          f'{len(parts)} scans; truth.txt, guess.txt beside it')


def error(args):
    out = Path(args.out)
    result = json.loads((out / 'result.json').read_text())
    metres, radians = motion_size(np.linalg.inv(np.loadtxt(out / 'truth.txt')) @ np.array(result['T_target_source']))
    print(f"error {metres:.3f} m {np.degrees(radians):.3f} deg; success {result['success']}, confidence "
          f"{result['confidence']:.3f}, {result['target_mode']}, total {result['timings_ms']['total']:.0f} ms")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    make = sub.add_parser('build', help='write OUT/tile.npy, truth.txt, guess.txt')
    make.add_argument('recording', help='KITTI-layout folder with poses.txt')
    make.add_argument('--scan', type=int, required=True, help='the scan to locate')
    make.add_argument('--out', required=True, help='output folder')
    make.add_argument('--every', type=int, default=4, help='every K-th scan goes into the map (default 4)')
    make.add_argument('--exclude', type=float, default=4.0, help='m around the scan kept out of the map')
    make.add_argument('--voxel', type=float, default=0.2, help='the map\'s voxel grid (m, default 0.2)')
    make.add_argument('--size', type=float, help='cut the square this many m across (default: all of it)')
    make.add_argument('--centre-offset', type=float, nargs=2, default=(0.0, 0.0), metavar=('X', 'Y'),
                      help='the square\'s centre from the scan\'s position (m)')
    make.add_argument('--guess-error', type=float, nargs=3, default=(3.0, 2.0, 5.0), metavar=('X', 'Y', 'YAW'),
                      help='guess.txt = truth moved by this (m, m, deg; default 3 2 5)')
    score = sub.add_parser('error', help="OUT/result.json against OUT/truth.txt")
    score.add_argument('out')
    args = parser.parse_args()
    build(args) if args.command == 'build' else error(args)


if __name__ == '__main__':
    main()
