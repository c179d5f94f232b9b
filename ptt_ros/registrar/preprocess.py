"""Preprocessing: finite points, range crop, voxel grid, cap on points.

A scan is gridded as two halves, x < 0 (west) and x >= 0 (east). A voxel never straddles x = 0 (small_gicp's cells
start at multiples of the voxel size), so the halves' grids together are the whole scan's grid, and two processes
can each grid one half (register_node's pipeline does).
"""
import numpy as np
import small_gicp

from ptt_ros.registrar.config import PreprocessConfig


def split_halves(points):
    """(N, >=3) array -> (west (N_w, 3), east (N_e, 3)) float32, the points with x < 0 and the others."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f'expected an (N, 3) or (N, 4) array, got shape {pts.shape}')
    xyz = pts[:, :3].astype(np.float32, copy=False)
    west = xyz[:, 0] < 0
    return xyz[west], xyz[~west]


def grid_half(xyz: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """One half of split_halves(): (N, 3) float32 -> (K, 3) float32, finite, in range, on the voxel grid."""
    # a non-finite coordinate makes the range NaN or inf: one cheap test on r instead of one on every coordinate
    r = np.sqrt(np.einsum('ij,ij->i', xyz, xyz))
    keep = np.isfinite(r) & (r >= cfg.min_range) & (r <= cfg.max_range)
    if not keep.all():
        xyz = xyz[keep]
    if cfg.voxel_size > 0 and len(xyz):
        # small_gicp's grid gives model.pyramid.grid_subsample's barycentres in half the time; one thread, because
        # with more a voxel split between threads comes out twice and the order changes from run to run
        grid = small_gicp.voxelgrid_sampling(xyz.astype(np.float64), cfg.voxel_size, num_threads=1)
        xyz = grid.points()[:, :3].astype(np.float32)
    return np.ascontiguousarray(xyz, dtype=np.float32)


def merge_halves(west: np.ndarray, east: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """The halves' grids (west first) -> (K, 3) float32, at most max_points (a seeded random subset)."""
    xyz = np.concatenate([west, east])
    if len(xyz) > cfg.max_points:
        keep = np.random.default_rng(0).choice(len(xyz), cfg.max_points, replace=False)
        xyz = xyz[np.sort(keep)]
    return np.ascontiguousarray(xyz, dtype=np.float32)


def preprocess(points, cfg: PreprocessConfig) -> np.ndarray:
    """(N, >=3) array -> (K, 3) float32: finite, in range, on the voxel grid, at most max_points."""
    west, east = split_halves(points)
    return merge_halves(grid_half(west, cfg), grid_half(east, cfg), cfg)
