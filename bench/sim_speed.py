"""Simulator speed: seconds per simulated scan and scans per second for a whole sequence (scene build included).

Wall-clock times depend on what else runs on the machine: the load average is printed beside them, and the CPU
time per scan (all threads) is a load-independent measure of the work.

Usage: .venv/bin/python bench/sim_speed.py [--sensor hdl64] [--frames 200] [--threads 2] [--json PATH]
"""
import argparse
import json
import os
import time

import numpy as np

from ptt_ros.data.sim import Simulator


def measure(sensor, frames, threads, seed):
    t0 = time.perf_counter()
    sim = Simulator(seed=seed, sensor=sensor, frames=frames, threads=threads)
    build = time.perf_counter() - t0
    per_scan, points = [], []
    cpu0 = time.process_time()
    for i in range(frames):
        t = time.perf_counter()
        points.append(len(sim.scan(i)))
        per_scan.append(time.perf_counter() - t)
    total = time.perf_counter() - t0
    cpu = (time.process_time() - cpu0) / frames
    per_scan = np.asarray(per_scan)
    return dict(sensor=sensor, seed=seed, frames=frames, threads=threads, scene_build_s=build,
                triangles=int(len(sim.mesh[1])), points_mean=float(np.mean(points)),
                scan_median_s=float(np.median(per_scan)), scan_p10_s=float(np.percentile(per_scan, 10)),
                scan_p90_s=float(np.percentile(per_scan, 90)), scan_cpu_s=cpu, sequence_s=total, scans_per_s=frames / total)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sensor', default='hdl64')
    parser.add_argument('--frames', type=int, default=200)
    parser.add_argument('--threads', type=int, default=2)
    parser.add_argument('--seeds', default='7', help='comma-separated seeds (default 7)')
    parser.add_argument('--json', default=None, help='write the results to this JSON file')
    args = parser.parse_args()
    rows = [measure(args.sensor, args.frames, args.threads, int(s)) for s in args.seeds.split(',')]
    print(f'{"sensor":8} {"seed":>4} {"frames":>6} {"points":>8} {"tris":>8} {"build s":>8} '
          f'{"scan p10/med/p90 ms":>20} {"cpu ms":>7} {"scans/s":>8}')
    for r in rows:
        print(f'{r["sensor"]:8} {r["seed"]:4d} {r["frames"]:6d} {r["points_mean"]:8.0f} {r["triangles"]:8d} '
              f'{r["scene_build_s"]:8.2f} {1e3 * r["scan_p10_s"]:6.1f}/{1e3 * r["scan_median_s"]:5.1f}/'
              f'{1e3 * r["scan_p90_s"]:5.1f} {1e3 * r["scan_cpu_s"]:7.1f} {r["scans_per_s"]:8.1f}')
    print(f'({args.threads} ray-casting threads, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f})')
    if args.json:
        with open(args.json, 'w') as handle:
            json.dump(dict(results=rows, load_average=os.getloadavg()[0], cpus=os.cpu_count()), handle, indent=1)


if __name__ == '__main__':
    main()
