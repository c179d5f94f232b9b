"""Single point-cloud files: PLY and PCD (Open3D), KITTI .bin (float32 x, y, z, intensity), .npy (N, >=3)."""
from pathlib import Path

import numpy as np

from ptt_ros.errors import UserError


def read_cloud(path) -> np.ndarray:
    """Reads a cloud -> (N, 3) float32 (or (N, 4) for .bin / .npy with intensity), non-finite points dropped."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f'{path}: no such file')
    suffix = path.suffix.lower()
    if suffix == '.bin':
        raw = np.fromfile(path, dtype=np.float32)
        if raw.size % 4:
            raise UserError(f'{path}: size is not a whole number of x,y,z,intensity float32 points')
        points = raw.reshape(-1, 4)
    elif suffix == '.npy':
        points = np.load(path, allow_pickle=False)
        if points.ndim != 2 or points.shape[1] < 3:
            raise UserError(f'{path}: expected an (N, 3+) array, got {points.shape}')
        points = points.astype(np.float32)
    elif suffix in ('.ply', '.pcd'):
        import open3d as o3d
        cloud = o3d.io.read_point_cloud(str(path))
        points = np.asarray(cloud.points, dtype=np.float32)
        if len(points) == 0:
            raise UserError(f'{path}: no points could be read')
    else:
        raise UserError(f'{path}: unknown point cloud format {suffix!r} (.ply, .pcd, .bin, .npy)')
    return points[np.isfinite(points[:, :3]).all(axis=1)]


def read_balm_poses(path) -> np.ndarray:
    """BALM's alidarPose.csv: 4 rows a pose, [R | t] then `0,0,0,<timestamp>` -> (K, 4, 4) float64, (K,) stamps."""
    rows = np.loadtxt(path, delimiter=',', usecols=range(4), dtype=np.float64)
    if rows.ndim != 2 or len(rows) % 4:
        raise UserError(f'{path}: expected 4 rows of 4 numbers per pose')
    poses = rows.reshape(-1, 4, 4).copy()
    stamps = poses[:, 3, 3].copy()
    poses[:, 3, :] = [0, 0, 0, 1]
    return poses, stamps
