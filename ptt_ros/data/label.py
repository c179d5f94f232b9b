"""Pseudo ground truth for a recording without any: KISS-ICP odometry, then GICP-refined and checked pairs.

`label(INPUT, OUT)` reads a KITTI-layout folder or a bag and writes a KITTI-layout folder: `velodyne/%06d.bin`
(float32 x, y, z, intensity), `poses.txt` (chained KISS-ICP poses in the LiDAR frame, the first identity, no
calib.txt), `times.txt` (seconds since the first scan), `pairs.csv` (the refined T_i_j of every pair that passed
the checks, with its quality figures) and `label.json` (input, config, counts, dropped pairs per reason, measured
distributions, seconds). `labelled_pairs.read_pairs(folder)` reads pairs.csv back for training and
evaluation.

The checks, per pair (i, j): (a) `chain`: the refined pose agrees with the chained one (a bound that grows with the
distance), (b) `fwd_bwd`: GICP of j onto i agrees with the inverse of GICP of i onto j, (c) `inliers`: both
directions align enough of the source. A pair that fails any is dropped; label.json counts each failed check.
"""
import json
import os
import shutil
import tempfile
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from ptt_ros.data.labelled_pairs import PAIRS_FILE, QUALITY_COLUMNS, LabelledPair, write_pairs
from ptt_ros.data.recording import ScanInput
from ptt_ros.errors import UserError

SUMMARY_FILE = 'label.json'
REASONS = ('chain', 'fwd_bwd', 'inliers')
CLOUD_CACHE = 64  # prepared GICP clouds kept at most (a few MB each); 20 m spans about 50 scans at 10 Hz


@dataclass(frozen=True)
class LabelConfig:
    """Every default of `ptt label` (the CLI flags read theirs from here). Metres and degrees."""
    max_range: float = 100.0  # KISS-ICP's crop; its voxel is max_range / 100, KISS-ICP's own rule
    max_distance: float = 20.0  # pairs up to this straight-line distance between the chained positions
    pairs_per_scan: int = 8  # partners of a scan, spread evenly over the distances (j = i + 1 always among them)
    gicp_resolution: float = 0.25  # refine_points' defaults: the reference refinement of training and evaluation
    gicp_max_distance: float = 1.0
    threads: int = 2
    # Chain vs refined, measured over 20 m on the three real recordings: up to 1.34 deg (hdl32_campus's keyframes
    # at 8 deg turns) and 0.27-0.38 m, but 1.92 m on lidar128_drive, whose chain is 6-10 % shorter than GICP,
    # point-to-plane ICP and FPFH + RANSAC measure on scans 5 or more apart: so the bound grows with the distance.
    max_chain_deg: float = 2.0
    max_chain_m: float = 0.5
    max_chain_drift: float = 0.1  # plus this share of the pair's distance (lidar128_drive: 0.1 * d + 0.28 m spare)
    # Forward vs inverse(backward), the refinement's own precision: 0.14 / 0.22 / 0.29 m and 0.20 / 0.44 / 0.27 deg
    # at most on hdl64_city / hdl32_campus / lidar128_drive; 0.1 m keeps a label consistent to 0.1 m at the cost
    # of 2 / 3 / 29 % of the pairs.
    max_fwd_bwd_deg: float = 0.5
    max_fwd_bwd_m: float = 0.1
    # The worse direction's inlier ratio: 0.59-0.99 on real pairs up to 20 m; scans of different places 33-70 m
    # apart still align 0.41-0.49 (the ground), so the ratio only catches pairs that do not overlap.
    min_inlier_ratio: float = 0.5

    def __post_init__(self):
        for name in ('max_range', 'max_distance', 'gicp_resolution', 'gicp_max_distance', 'max_chain_deg',
                     'max_chain_m', 'max_fwd_bwd_deg', 'max_fwd_bwd_m'):
            if not getattr(self, name) > 0:
                raise UserError(f'{name} must be positive, got {getattr(self, name)}')
        if self.pairs_per_scan < 1 or self.threads < 1:
            raise UserError(f'pairs_per_scan and threads must be at least 1, got {self.pairs_per_scan} and '
                            f'{self.threads}')
        if self.max_chain_drift < 0:
            raise UserError(f'max_chain_drift must not be negative, got {self.max_chain_drift}')
        if not 0 <= self.min_inlier_ratio <= 1:
            raise UserError(f'min_inlier_ratio must lie in [0, 1], got {self.min_inlier_ratio}')


def select_pairs(positions, max_distance, per_scan):
    """Chained positions (M, 3) -> [(i, j, distance)], j > i: for each i, at most `per_scan` of the scans within
    `max_distance`, at distances spread evenly from the nearest to the farthest; j = i + 1 whenever it is within."""
    positions = np.asarray(positions, dtype=np.float64)
    pairs = []
    for i in range(len(positions) - 1):
        distances = np.linalg.norm(positions[i + 1:] - positions[i], axis=1)
        candidates = np.flatnonzero(distances <= max_distance)
        if len(candidates) > per_scan:
            dist = distances[candidates]
            has_next = candidates[0] == 0
            chosen = [0] if has_next else []
            targets = np.linspace(dist[0] if has_next else dist.min(), dist.max(), per_scan)
            for target in targets[1:] if has_next else targets:
                order = np.argsort(np.abs(dist - target), kind='stable')
                chosen.append(next(int(k) for k in order if k not in chosen))
            candidates = candidates[np.sort(chosen)]
        pairs += [(i, i + 1 + int(k), float(distances[k])) for k in candidates]
    return pairs


def check_output(out, input_path, force):
    """The output folder path: an error when it exists (without force), is a file, or would hold the input."""
    if out is None or str(out).strip() == '':
        raise UserError('the output folder path (--out) is empty')
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f'{out} exists and is not a folder')
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UserError(f'{out} exists (use --force to overwrite)')
    resolved, source = out.resolve(), Path(input_path).resolve()
    if resolved == source or resolved in source.parents:
        raise UserError(f'--out {out} would replace the input {input_path}')
    return out


def kiss_icp_poses(scans, velodyne, config, progress=True):
    """Run KISS-ICP over `scans` (a ScanInput), writing each scan to `velodyne/%06d.bin` on the way.

    Returns (poses (M, 4, 4) float64 LiDAR frame, first identity; stamps (M,) int64 ns)."""
    from kiss_icp.kiss_icp import KissICP
    from tqdm import tqdm

    from ptt_ros.data.kitti import write_scan
    from ptt_ros.evaluation.methods import kiss_icp_config
    odometry = KissICP(kiss_icp_config(config.max_range))
    velodyne.mkdir(parents=True)
    poses, stamps = [], []
    for stamp, points in tqdm(scans.frames(), total=scans.count, desc='label: odometry', unit='scan',
                              disable=not progress):
        points = points[np.isfinite(points[:, :3]).all(axis=1)]
        if not len(points):
            raise UserError(f'scan {len(poses)} of {scans.description} has no finite points')
        write_scan(velodyne / f'{len(poses):06d}.bin', points)
        odometry.register_frame(np.asarray(points[:, :3], dtype=np.float64), np.empty(0))
        poses.append(np.array(odometry.last_pose, dtype=np.float64))
        stamps.append(stamp)
    if len(poses) < 2:
        raise UserError(f'{scans.description}: {len(poses)} scan(s), labelling needs at least 2')
    poses = np.asarray(poses)
    return np.linalg.inv(poses[0]) @ poses, np.asarray(stamps, dtype=np.int64)


class _Clouds:
    """GICP clouds of the written scans, each prepared once for all its pairs (LRU)."""

    def __init__(self, velodyne, config):
        self.velodyne, self.config, self._cache = velodyne, config, OrderedDict()

    def __call__(self, i):
        from ptt_ros.registrar.refine import gicp_cloud
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        points = np.fromfile(self.velodyne / f'{i:06d}.bin', dtype=np.float32).reshape(-1, 4)
        self._cache[i] = gicp_cloud(points, self.config.gicp_resolution, self.config.threads)
        if len(self._cache) > CLOUD_CACHE:
            self._cache.popitem(last=False)
        return self._cache[i]

    def forget_before(self, i):
        """Drop the clouds of scans before i (pairs come sorted by i, so they are done)."""
        for k in [k for k in self._cache if k < i]:
            del self._cache[k]


def refine(target_cloud, source_cloud, initial, config):
    """refine_points' GICP on clouds prepared by gicp_cloud: (T_target_source (4, 4), inlier ratio of the source)."""
    # refine_points' own steps, each cloud prepared once for all its pairs: the same result, 3x faster
    from ptt_ros.registrar.refine import align
    T, ratio, _ = align(source_cloud, target_cloud, initial, config.threads, distances=(config.gicp_max_distance,),
                        max_iterations=50)
    return T, ratio


def check_pair(clouds, poses, i, j, distance, config):
    """Refine pair (i, j), `distance` m apart, both ways from the chain: (T_i_j (4, 4), quality dict, failed checks)."""
    from ptt_ros.geometry import invert
    from ptt_ros.evaluation.pairwise import rre_deg, rte_m
    chained = invert(poses[i]) @ poses[j]
    forward, ratio_forward = refine(clouds(i), clouds(j), chained, config)
    backward, ratio_backward = refine(clouds(j), clouds(i), invert(chained), config)
    quality = dict(inlier_ratio=min(ratio_forward, ratio_backward),
                   chain_rre_deg=float(rre_deg(forward, chained)), chain_rte_m=float(rte_m(forward, chained)),
                   fwd_bwd_rre_deg=float(rre_deg(forward, invert(backward))),
                   fwd_bwd_rte_m=float(rte_m(forward, invert(backward))))
    failed = []
    chain_m = config.max_chain_m + config.max_chain_drift * distance
    if quality['chain_rre_deg'] > config.max_chain_deg or quality['chain_rte_m'] > chain_m:
        failed.append('chain')
    if quality['fwd_bwd_rre_deg'] > config.max_fwd_bwd_deg or quality['fwd_bwd_rte_m'] > config.max_fwd_bwd_m:
        failed.append('fwd_bwd')
    if quality['inlier_ratio'] < config.min_inlier_ratio:
        failed.append('inliers')
    return forward, quality, failed


def _quantiles(values):
    values = np.asarray(values, dtype=np.float64)
    if not len(values):
        return None
    return {name: float(np.quantile(values, q)) for name, q in
            (('min', 0.0), ('p50', 0.5), ('p90', 0.9), ('p99', 0.99), ('max', 1.0))}


def _replace(staging, out):
    """Move the finished staging folder to `out`, replacing what is there only once it is complete."""
    if not out.exists():
        os.replace(staging, out)
        return
    trash = Path(tempfile.mkdtemp(prefix=f'.{out.name}.old-', dir=out.parent))
    os.replace(out, trash / out.name)
    os.replace(staging, out)
    shutil.rmtree(trash, ignore_errors=True)


def label(input_path, out, config=LabelConfig(), topic=None, force=False, progress=True):
    """Label a recording (KITTI folder or bag) into the KITTI-layout folder `out`; returns label.json's dict.

    The folder appears complete or not at all: it is written to a hidden sibling and renamed at the end."""
    from tqdm import tqdm

    from ptt_ros.data.kitti import write_poses
    start = time.perf_counter()
    scans = ScanInput(input_path, topic)
    try:
        out = check_output(out, input_path, force)
        if scans.count < 2:
            raise UserError(f'{scans.description}: labelling needs at least 2 scans')
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f'.{out.name}.partial-', dir=out.parent))
        try:
            poses, stamps = kiss_icp_poses(scans, staging / 'velodyne', config, progress)
            odometry_s = time.perf_counter() - start
            write_poses(staging / 'poses.txt', poses)
            with open(staging / 'times.txt', 'w') as handle:
                handle.writelines(f'{(s - stamps[0]) / 1e9:.9f}\n' for s in stamps)
            candidates = select_pairs(poses[:, :3, 3], config.max_distance, config.pairs_per_scan)
            clouds = _Clouds(staging / 'velodyne', config)
            kept, dropped, measured = [], dict.fromkeys(REASONS, 0), {c: [] for c in QUALITY_COLUMNS}
            for i, j, distance in tqdm(candidates, desc='label: pairs', unit='pair', disable=not progress):
                clouds.forget_before(i)
                T, quality, failed = check_pair(clouds, poses, i, j, distance, config)
                for name in QUALITY_COLUMNS:
                    measured[name].append(quality[name])
                for reason in failed:
                    dropped[reason] += 1
                if not failed:
                    kept.append(LabelledPair(i, j, T, distance, quality))
            write_pairs(staging / PAIRS_FILE, kept)
            steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
            summary = dict(
                input=scans.description, config=asdict(config), scans=len(poses),
                first_stamp_ns=int(stamps[0]), path_length_m=float(steps.sum()),
                pairs_checked=len(candidates), pairs_kept=len(kept), pairs_dropped=len(candidates) - len(kept),
                dropped=dropped, measured={name: _quantiles(v) for name, v in measured.items()},
                seconds=dict(odometry=round(odometry_s, 2), pairs=round(time.perf_counter() - start - odometry_s, 2),
                             total=round(time.perf_counter() - start, 2)))
            (staging / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + '\n')
            _replace(staging, out)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
    finally:
        scans.close()
    return summary


def config_fields():
    """LabelConfig's field names, for the CLI."""
    return [f.name for f in fields(LabelConfig)]
