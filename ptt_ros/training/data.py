"""Training pairs: sequences (real or simulated, generated once into a cache), seeded sampling, augmentation.

Pair k is a pure function of (seed, k): sampling needs no state beyond the step, so resuming is exact and the
data loader's workers need no coordination.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ptt_ros.data.kitti import KittiSequence
from ptt_ros.geometry import rotation, transform_points
from ptt_ros.errors import UserError
from ptt_ros.model import prepare_scan
from ptt_ros.training.config import DataConfig


@dataclass
class Source:
    """One training or validation sequence: pairs come from `pairs` (labelled, checked pairs of `ptt label`) or, when
    None, from frame offsets; only scans first..last (inclusive) are used. weight: its share of the sampling, or
    None to weigh it by its length."""
    sequence: KittiSequence
    first: int
    last: int
    pairs: list = None
    weight: float = None
    at_scale: bool = False   # each pair shown in the units of the scale the Registrar registers it at

    @property
    def name(self):
        return self.sequence.name

    def span(self) -> int:
        return self.last - self.first + 1


def resolve_sources(sources: list, cache_dir) -> list:
    """[{'kitti': PATH, 'scans': [first, last], 'weight': W} | {'sim': {sensor, seeds, frames, scene}, 'weight': W}]
    -> [Source], simulating missing drives. A KITTI folder with a pairs.csv (`ptt label`) gives its labelled pairs
    (those with both scans in `scans`); `labels: false` samples it by frame offsets instead. `at_scale: true`: each
    pair in the units of the scale the Registrar takes for it (a room at 0.25 is shown four times its size, as
    the Registrar's grids see it: registrar/scale.py)."""
    out = []
    for source in sources:
        weight = source.get('weight')
        if weight is not None and not float(weight) > 0:
            raise UserError(f'data source {source!r}: weight must be positive')
        unknown = set(source) - {'kitti', 'sim', 'scans', 'weight', 'labels', 'at_scale'}
        if unknown:
            raise UserError(f'data source {source!r}: unknown keys {sorted(unknown)}')
        at_scale = bool(source.get('at_scale', False))
        if 'kitti' in source:
            out.append(_kitti_source(source, weight, at_scale))
        elif 'sim' in source:
            spec = dict(source['sim'])
            sensor, frames = spec.get('sensor', 'hdl64'), int(spec.get('frames', 100))
            seeds, scene = spec.get('seeds', [0]), str(spec.get('scene', 'street'))
            for seed in seeds:
                folder = Path(cache_dir) / (f'sim_{sensor}_s{seed}_f{frames}' if scene == 'street' else
                                            f'sim_{sensor}_{scene}_s{seed}_f{frames}')
                if not (folder / 'poses.txt').is_file():
                    from ptt_ros.data.sim import simulate_sequence
                    simulate_sequence(folder, sensor=sensor, frames=frames, seed=int(seed), force=True, scene=scene)
                seq = KittiSequence(folder)
                out.append(Source(seq, 0, len(seq) - 1, weight=None if weight is None else weight / len(seeds),
                                  at_scale=at_scale))
        else:
            raise UserError(f'data source {source!r}: expected a "kitti" or "sim" key')
    return out


def _kitti_source(source: dict, weight, at_scale: bool):
    from ptt_ros.data.labelled_pairs import PAIRS_FILE, read_pairs
    seq = KittiSequence(source['kitti'])
    first, last = source.get('scans', [0, len(seq) - 1])
    if not 0 <= first < last < len(seq):
        raise UserError(f"data source {source['kitti']}: scans {[first, last]} outside 0..{len(seq) - 1}")
    pairs = None
    if source.get('labels', True) and (Path(source['kitti']) / PAIRS_FILE).is_file():
        pairs = [p for p in read_pairs(source['kitti']) if first <= min(p.i, p.j) and max(p.i, p.j) <= last]
        if not pairs:
            raise UserError(f"data source {source['kitti']}: no labelled pair within scans {[first, last]}")
    return Source(seq, int(first), int(last), pairs, weight, at_scale)


def source_weights(sources, min_offset) -> np.ndarray:
    """Sampling probability of each Source: by length, unless some source has a weight (then the others weigh 1,
    shared by length among a source's sequences)."""
    lengths = np.array([s.span() - min_offset for s in sources], dtype=np.float64)
    if all(s.weight is None for s in sources):
        return lengths / lengths.sum()
    weights = np.array([1.0 if s.weight is None else s.weight for s in sources])
    return weights / weights.sum()


def pick_pair(source: Source, rng, d: DataConfig):
    """(target scan i, source scan j, T_target_source (4, 4)) of one sampled pair of `source`."""
    if source.pairs is not None:
        pair = source.pairs[int(rng.integers(len(source.pairs)))]
        i, j, T = pair.i, pair.j, pair.T
        if rng.random() < 0.5:
            i, j, T = j, i, np.linalg.inv(T)
        return i, j, T
    offset = int(rng.integers(d.min_offset, min(d.max_offset, source.span() - 1) + 1))
    i = source.first + int(rng.integers(0, source.span() - offset))
    j = i + offset
    if rng.random() < 0.5:
        i, j = j, i                                   # target later than source half of the time
    return i, j, source.sequence.relative_pose(i, j)


def registered_units(src, tgt, T):
    """A pair (points (N, >=3), (M, >=3), T_target_source (4, 4)) in the units of the scale the Registrar takes for
    it at its defaults (the finer of the two scans' scale.level): the points and T's translation divided by it."""
    from ptt_ros.registrar.config import PreprocessConfig
    from ptt_ros.registrar.domain import scan_extent
    from ptt_ros.registrar.preprocess import preprocess
    from ptt_ros.registrar.scale import level
    grid = PreprocessConfig()
    scale = min(level(scan_extent(preprocess(p, grid))) for p in (src, tgt))
    if scale == 1.0:
        return src, tgt, T
    src, tgt = (np.array(p, dtype=np.float32, copy=True) for p in (src, tgt))
    src[:, :3] /= scale
    tgt[:, :3] /= scale
    T = np.array(T, dtype=np.float64, copy=True)
    T[:3, 3] /= scale
    return src, tgt, T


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


def degrade(points, rng, jitter_m, dropout, range_cut_prob=0.0, range_cut_m=(30.0, 80.0)) -> np.ndarray:
    """points (N, >=3) in the sensor frame -> a copy with a random share up to `dropout` dropped, cut at a random
    range with probability range_cut_prob, and jittered by jitter_m."""
    keep = rng.random(len(points)) >= rng.uniform(0, dropout)
    if rng.random() < range_cut_prob:
        keep &= np.linalg.norm(points[:, :3], axis=1) <= rng.uniform(*range_cut_m)
    out = points[keep].copy()
    out[:, :3] += rng.normal(0, jitter_m, (len(out), 3)).astype(np.float32)
    return out


class TrainPairs(torch.utils.data.Dataset):
    """Item k -> (source ScanInput, target ScanInput, T_target_source (4, 4) float64 tensor, info dict)."""

    def __init__(self, sources, data: DataConfig, model_cfg, seed: int, augment: bool = True):
        self.sources = [s for s in sources if s.pairs is not None or s.span() > data.min_offset]
        if not self.sources:
            raise UserError('no training sequence is longer than min_offset frames')
        self.data, self.model_cfg, self.seed, self.augment = data, model_cfg, seed, augment
        self.weights = source_weights(self.sources, data.min_offset)

    def __len__(self):
        return 1 << 40  # an endless, seeded stream; the sampler decides which items

    def sample(self, k):
        """(points_src, points_tgt, T_target_source, info) of item k, before preparation."""
        d = self.data
        rng = np.random.default_rng([self.seed, k])
        source = self.sources[rng.choice(len(self.sources), p=self.weights)]
        seq = source.sequence
        i, j, T = pick_pair(source, rng, d)               # T maps the source (scan j) into the target (scan i)
        tgt, src = seq.scan(i), seq.scan(j)
        if source.at_scale:
            src, tgt, T = registered_units(src, tgt, T)
        is_global = False
        if self.augment:
            src = degrade(src, rng, d.jitter_m, d.dropout, d.range_cut_prob, d.range_cut_m)
            tgt = degrade(tgt, rng, d.jitter_m, d.dropout, d.range_cut_prob, d.range_cut_m)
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


def validation_pairs(sources, data: DataConfig, seed: int = 12345):
    """Fixed pairs, alternately plain and with the global random motion: `val_offset` frames apart, or for a labelled
    source its pairs at least 10 m apart (the KITTI protocol).

    Returns [(src (N, 4), tgt (M, 4), T_target_source (4, 4), is_global)]."""
    rng = np.random.default_rng(seed)
    candidates = []   # (source, target scan, source scan, T or None)
    for source in sources:
        if source.pairs is not None:
            candidates += [(source, p.i, p.j, p.T) for p in source.pairs if p.distance >= 10.0]
        else:
            candidates += [(source, i, i + data.val_offset, None)
                           for i in range(source.first, source.last + 1 - data.val_offset, 5)]
    if not candidates:
        raise UserError(f'no validation sequence has more than val_offset={data.val_offset} frames')
    picks = rng.choice(len(candidates), min(data.val_pairs, len(candidates)), replace=False)
    pairs = []
    for n, p in enumerate(sorted(picks)):
        source, i, j, T = candidates[p]
        seq = source.sequence
        src, tgt = seq.scan(j), seq.scan(i)
        T = seq.relative_pose(i, j) if T is None else T
        is_global = n % 2 == 1
        if is_global:
            M = random_motion(rng, data.yaw_deg, data.tilt_deg, data.translation_m)
            src, T = moved(M, src), T @ np.linalg.inv(M)
        pairs.append((src, tgt, T, is_global))
    return pairs
