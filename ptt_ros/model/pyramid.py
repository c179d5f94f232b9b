"""Point pyramid for the KPConv backbone, computed outside the autograd graph (numpy + pykdtree).

Rigid KPConv influence weights depend only on geometry, so they are computed here once per scan and stage and
shared by every convolution of that stage: the network itself only gathers features and multiplies.
"""
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch
from pykdtree.kdtree import KDTree

from ptt_ros.model.config import BackboneConfig


def grid_subsample(points: np.ndarray, voxel: float):
    """Barycentres of the occupied cells of a `voxel` grid.

    points: (N, 3) float. Returns (centres (M, 3) float32, cell (N,) int64: the centre index of each input point).
    """
    cells = np.floor(points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, cell, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(cell, points[:, i], minlength=len(counts)) for i in range(3)], axis=1)
    return (sums / counts[:, None]).astype(np.float32), cell


def radius_neighbors(support: np.ndarray, queries: np.ndarray, radius: float, k: int) -> np.ndarray:
    """Up to k nearest support points within radius of each query: (Q, k) int64, missing = len(support)."""
    k = min(k, len(support))
    _, idx = KDTree(support).query(queries, k=k, distance_upper_bound=radius)
    idx = idx.reshape(len(queries), k).astype(np.int64)
    idx[idx >= len(support)] = len(support)
    return idx


def kernel_points(count: int) -> np.ndarray:
    """A fixed rigid kernel on the unit ball: the centre plus points spread on a sphere (Fibonacci lattice).

    Returns (count, 3) float32 with radius 1 for all but the first point.
    """
    n = count - 1
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azimuth = np.pi * (1 + 5 ** 0.5) * i
    shell = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)
    return np.concatenate([np.zeros((1, 3)), shell]).astype(np.float32)


def kernel_influence(support: np.ndarray, queries: np.ndarray, neighbors: np.ndarray, voxel: float,
                     cfg: BackboneConfig) -> torch.Tensor:
    """Linear correlation of each neighbour with each kernel point, divided by the valid neighbour count.

    Returns (Q, K, P) float32; padded neighbours get weight 0. Kernel shell radius: 0.5 * conv_radius voxels.
    """
    kp = torch.from_numpy(kernel_points(cfg.kernel_points) * (0.5 * cfg.conv_radius * voxel))
    sup, nbr = torch.from_numpy(support), torch.from_numpy(neighbors)
    padded = torch.cat([sup, sup.new_full((1, 3), 1e6)])
    rel = (padded.index_select(0, nbr.view(-1)).view(*nbr.shape, 3) - torch.from_numpy(queries)[:, None, :])
    rel = rel.view(-1, 3)                                                             # (Q*K, 3)
    # |rel - kp|^2 as one matrix product (rel is local, so float32 cancellation is harmless); torch, not numpy:
    # numpy's products on these skinny arrays are many times slower here
    sq = torch.addmm((kp * kp).sum(1)[None], rel, kp.t(), alpha=-2.0).add_(rel.square().sum(1, keepdim=True))
    # max(0, 1 - d / extent) / valid as max(0, a - d * a / extent) with a = 1 / valid: two passes fewer
    valid = (nbr < len(support)).sum(1).clamp(min=1).to(sq.dtype)
    a = (1.0 / valid)[:, None, None]
    dist = sq.clamp_(min=0).sqrt_().view(*nbr.shape, -1)
    return dist.mul_(-a / (cfg.kernel_extent * voxel)).add_(a).clamp_(min=0)


def stage_weights(support: np.ndarray, queries: np.ndarray, voxel: float, cfg: BackboneConfig):
    """A convolution's neighbours (Q, K) int64 tensor (padding len(support)) and influences (Q, K, P), for a stage
    of `voxel` metres."""
    nbr = radius_neighbors(support, queries, cfg.conv_radius * voxel, cfg.max_neighbors)
    return torch.from_numpy(nbr), kernel_influence(support, queries, nbr, voxel, cfg)


def support_of(pts: list, s: int, pool: bool, cfg: BackboneConfig):
    """(support points, voxel m) of stage s's convolution (pool=False) or of its pooling from stage s-1; pts: every
    stage's points."""
    return (pts[s - 1], cfg.first_voxel * 2 ** (s - 1)) if pool else (pts[s], cfg.first_voxel * 2 ** s)


@dataclass
class Pyramid:
    """Per backbone stage s: points[s] (N_s, 3); conv_nbr[s] (N_s, K) into points[s] (pad N_s) with
    conv_w[s] (N_s, K, P); for s >= 1, pool_nbr[s] (N_s, K) into points[s-1] (pad N_{s-1}) with pool_w[s];
    cell[s] (N_{s-1},) the stage-s point that holds each stage-(s-1) point (cell[0] is None)."""
    points: list
    conv_nbr: list
    conv_w: list
    pool_nbr: list
    pool_w: list
    cell: list

    def to(self, device) -> 'Pyramid':
        move = lambda xs: [None if x is None else x.to(device) for x in xs]  # noqa: E731
        return Pyramid(move(self.points), move(self.conv_nbr), move(self.conv_w), move(self.pool_nbr),
                       move(self.pool_w), move(self.cell))


def build_pyramid(points: np.ndarray, cfg: BackboneConfig, threads: int = 1) -> Pyramid:
    """points: (N, 3) float, already on the first voxel grid. Returns a CPU Pyramid of torch tensors.

    threads > 1 computes the stages' neighbourhoods and kernel weights (independent once the grids are known) on
    that many threads: pykdtree and torch release the interpreter lock (simulated HDL-64E scans, 3.8k first-stage
    points: 15 ms on 2 threads, 25.5 ms on one). The result does not depend on `threads`."""
    pts = [np.ascontiguousarray(points, dtype=np.float32)]
    cells = [None]
    for s in range(1, cfg.num_stages):
        centres, cell = grid_subsample(pts[-1], cfg.first_voxel * 2 ** s)
        pts.append(centres)
        cells.append(cell)

    def weights(s, pool):
        """(neighbours, influence) of stage s's convolution (pool=False) or of its pooling from stage s-1."""
        support, voxel = support_of(pts, s, pool, cfg)
        return stage_weights(support, pts[s], voxel, cfg)

    jobs = [(s, False) for s in range(cfg.num_stages)] + [(s, True) for s in range(1, cfg.num_stages)]
    if threads > 1:
        with ThreadPoolExecutor(threads) as executor:
            done = dict(zip(jobs, executor.map(lambda job: weights(*job), jobs)))
    else:
        done = {job: weights(*job) for job in jobs}
    conv = [done[(s, False)] for s in range(cfg.num_stages)]
    pool = [(None, None)] + [done[(s, True)] for s in range(1, cfg.num_stages)]
    cells = [None if c is None else torch.from_numpy(c) for c in cells]
    return Pyramid([torch.from_numpy(p) for p in pts], [n for n, _ in conv], [w for _, w in conv],
                   [n for n, _ in pool], [w for _, w in pool], cells)
