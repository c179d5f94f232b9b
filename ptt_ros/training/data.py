"""Training pairs: sequences (real or simulated, generated once into a cache), seeded sampling, augmentation.

Pair k is a pure function of (seed, k): sampling needs no state beyond the step, so resuming is exact and the
data loader's workers need no coordination.
"""
from pathlib import Path

import numpy as np
import torch

from ptt_ros.data.kitti import KittiSequence
from ptt_ros.geometry import rotation, transform_points
from ptt_ros.errors import UserError
from ptt_ros.model import prepare_scan
from ptt_ros.training.config import DataConfig


def resolve_sources(sources: list, cache_dir) -> list:
    """[{'kitti': PATH} | {'sim': {sensor, seeds, frames}}] -> [KittiSequence], simulating missing ones."""
    sequences = []
    for source in sources:
        if 'kitti' in source:
            sequences.append(KittiSequence(source['kitti']))
        elif 'sim' in source:
            spec = dict(source['sim'])
            sensor, frames = spec.get('sensor', 'hdl64'), int(spec.get('frames', 100))
            for seed in spec.get('seeds', [0]):
                folder = Path(cache_dir) / f'sim_{sensor}_s{seed}_f{frames}'
                if not (folder / 'poses.txt').is_file():
                    from ptt_ros.data.sim import simulate_sequence
                    simulate_sequence(folder, sensor=sensor, frames=frames, seed=int(seed), force=True)
                sequences.append(KittiSequence(folder))
        else:
            raise UserError(f'data source {source!r}: expected a "kitti" or "sim" key')
    return sequences


def random_motion(rng, yaw_deg, tilt_deg, translation_m) -> np.ndarray:
    """A rigid (4, 4): yaw uniform in +-yaw_deg, tilt up to tilt_deg about a random horizontal axis,
    translation of length uniform in [0, translation_m] in a random horizontal direction."""
    M = np.eye(4)
    tilt = np.deg2rad(rng.uniform(0, tilt_deg))
    axis = rng.uniform(0, 2 * np.pi)
    M[:3, :3] = rotation(np.deg2rad(rng.uniform(-yaw_deg, yaw_deg)), tilt * np.cos(axis), tilt * np.sin(axis))
    heading = rng.uniform(0, 2 * np.pi)
    M[:3, 3] = rng.uniform(0, translation_m) * np.array([np.cos(heading), np.sin(heading), 0.0])
    return M


def moved(T, points):
    """T (4, 4), points (N, >=3) float32 -> a copy with xyz moved (extra columns kept)."""
    out = np.array(points, dtype=np.float32, copy=True)
    out[:, :3] = transform_points(points, T)
    return out


def degrade(points, rng, jitter_m, dropout) -> np.ndarray:
    keep = rng.random(len(points)) >= rng.uniform(0, dropout)
    out = points[keep].copy()
    out[:, :3] += rng.normal(0, jitter_m, (len(out), 3)).astype(np.float32)
    return out


class TrainPairs(torch.utils.data.Dataset):
    """Item k -> (source ScanInput, target ScanInput, T_target_source (4, 4) float64 tensor, info dict)."""

    def __init__(self, sequences, data: DataConfig, model_cfg, seed: int, augment: bool = True):
        self.sequences = [s for s in sequences if len(s) > data.min_offset]
        if not self.sequences:
            raise UserError('no training sequence is longer than min_offset frames')
        self.data, self.model_cfg, self.seed, self.augment = data, model_cfg, seed, augment
        lengths = np.array([len(s) - data.min_offset for s in self.sequences], dtype=np.float64)
        self.weights = lengths / lengths.sum()

    def __len__(self):
        return 1 << 40  # an endless, seeded stream; the sampler decides which items

    def sample(self, k):
        """(points_src, points_tgt, T_target_source, info) of item k, before preparation."""
        d = self.data
        rng = np.random.default_rng([self.seed, k])
        s = rng.choice(len(self.sequences), p=self.weights)
        seq = self.sequences[s]
        offset = int(rng.integers(d.min_offset, min(d.max_offset, len(seq) - 1) + 1))
        i = int(rng.integers(0, len(seq) - offset))
        j = i + offset
        if rng.random() < 0.5:
            i, j = j, i                                   # target later than source half of the time
        tgt, src = seq.scan(i), seq.scan(j)
        T = seq.relative_pose(i, j)                       # maps source (scan j) into target (scan i)
        is_global = False
        if self.augment:
            src = degrade(src, rng, d.jitter_m, d.dropout)
            tgt = degrade(tgt, rng, d.jitter_m, d.dropout)
            is_global = rng.random() < d.global_prob
            if is_global:
                M = random_motion(rng, d.yaw_deg, d.tilt_deg, d.translation_m)
            elif d.prealign_prob > 0 and rng.random() < d.prealign_prob:
                # the source already in the target's frame up to a small error E: T becomes E^-1, and the
                # sensor origins differ by the whole motion (the view difference stays, the offset goes)
                M = random_motion(rng, d.prealign_deg, 0.5, d.prealign_m) @ T
            else:
                M = random_motion(rng, d.small_yaw_deg, 1.0, 0.5)
            src = moved(M, src)
            T = T @ np.linalg.inv(M)
            # the whole pair turns about the up axis too, so no heading is special
            W = np.eye(4)
            W[:3, :3] = rotation(np.deg2rad(rng.uniform(-d.pair_yaw_deg, d.pair_yaw_deg)))
            src, tgt = moved(W, src), moved(W, tgt)
            T = W @ T @ np.linalg.inv(W)
        info = dict(seq=seq.name, i=i, j=j, is_global=is_global)
        return src, tgt, T, info

    def __getitem__(self, k):
        src, tgt, T, info = self.sample(k)
        return (prepare_scan(src, self.model_cfg, seed=k), prepare_scan(tgt, self.model_cfg, seed=k + 1),
                torch.from_numpy(T), info)


def validation_pairs(sequences, data: DataConfig, seed: int = 12345):
    """Fixed pairs `val_offset` frames apart, alternately plain and with the global random motion.

    Returns [(src (N, 4), tgt (M, 4), T_target_source (4, 4), is_global)]."""
    rng = np.random.default_rng(seed)
    candidates = [(s, i) for s, seq in enumerate(sequences) for i in range(0, len(seq) - data.val_offset, 5)]
    if not candidates:
        raise UserError(f'no validation sequence has more than val_offset={data.val_offset} frames')
    picks = rng.choice(len(candidates), min(data.val_pairs, len(candidates)), replace=False)
    pairs = []
    for n, p in enumerate(sorted(picks)):
        s, i = candidates[p]
        seq = sequences[s]
        j = i + data.val_offset
        src, tgt, T = seq.scan(j), seq.scan(i), seq.relative_pose(i, j)
        is_global = n % 2 == 1
        if is_global:
            M = random_motion(rng, data.yaw_deg, data.tilt_deg, data.translation_m)
            src, T = moved(M, src), T @ np.linalg.inv(M)
        pairs.append((src, tgt, T, is_global))
    return pairs
