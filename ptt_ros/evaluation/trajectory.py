"""Trajectory files that evo reads: KITTI (12 numbers a line, 3x4 row-major) and TUM (t x y z qx qy qz qw)."""
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ptt_ros.data.kitti import read_matrix_rows, write_poses
from ptt_ros.errors import UserError


def write_kitti(path, poses):
    """Poses (M, 4, 4) -> KITTI text."""
    write_poses(path, np.asarray(poses, dtype=np.float64))


def write_tum(path, stamps_s, poses):
    """Stamps (M,) seconds and poses (M, 4, 4) -> TUM text: `t x y z qx qy qz qw` a line."""
    poses = np.asarray(poses, dtype=np.float64)
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # x, y, z, w
    rows = np.concatenate([np.asarray(stamps_s, np.float64)[:, None], poses[:, :3, 3], quats], axis=1)
    np.savetxt(path, rows, fmt='%.9f')


def read_tum(path):
    """TUM text -> (stamps (M,) seconds, poses (M, 4, 4)); '#' lines are comments."""
    try:
        rows = np.loadtxt(path, comments='#', ndmin=2)
    except ValueError as err:
        raise UserError(f'{path}: not a TUM trajectory (t x y z qx qy qz qw a line): {err}') from None
    if rows.shape[1] != 8:
        raise UserError(f'{path}: a TUM line needs 8 numbers, found {rows.shape[1]}')
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(rows[:, 4:8]).as_matrix()
    poses[:, :3, 3] = rows[:, 1:4]
    return rows[:, 0], poses


def read_trajectory(path):
    """A KITTI (12 columns) or TUM (8 columns) file -> (stamps (M,) seconds or None, poses (M, 4, 4))."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f'{path}: no such trajectory file')
    first = next((line for line in path.read_text().splitlines() if line.strip() and not line.startswith('#')), '')
    columns = len(first.split())
    if columns == 12:
        return None, read_matrix_rows(path)
    if columns == 8:
        return read_tum(path)
    raise UserError(f'{path}: {columns} numbers a line; expected 12 (KITTI) or 8 (TUM)')
