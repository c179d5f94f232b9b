"""Reader for the KITTI odometry layout, real or simulated.

A sequence folder holds `velodyne/%06d.bin` (float32 x, y, z, intensity), `poses.txt` (one 3x4 row-major cam0 pose a
line), `calib.txt` (a `Tr:` line, velodyne -> cam0) and optionally `times.txt` (seconds, one a line). A folder without
`calib.txt` holds LiDAR-frame poses. The official tree (`sequences/07/velodyne`, poses in `poses/07.txt`) also works.
"""
from pathlib import Path

import numpy as np

from ptt_ros.errors import UserError

# Tr (velodyne -> cam0) of KITTI odometry sequences 04-10 (2011_09_30 drives), used by the simulator's calib.txt.
KITTI_TR_04_10 = np.array([
    [7.027555e-03, -9.999753e-01, 2.599616e-05, -7.137748e-03],
    [-2.254837e-03, -4.184312e-05, -9.999975e-01, -7.482656e-02],
    [9.999728e-01, 7.027479e-03, -2.255075e-03, -3.336324e-01],
    [0.0, 0.0, 0.0, 1.0]])


def read_matrix_rows(path, what='pose'):
    """Rows of 12 numbers (3x4 row-major) in a text file -> (M, 4, 4) float64."""
    rows = []
    with open(path) as handle:
        for number, line in enumerate(handle, 1):
            if not line.strip():
                continue
            try:
                values = [float(v) for v in line.split()]
            except ValueError:
                raise UserError(f'{path}:{number}: {what} line is not numbers') from None
            if len(values) != 12:
                raise UserError(f'{path}:{number}: a {what} needs 12 numbers (3x4 row-major), found {len(values)}')
            rows.append(values)
    matrices = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        matrices[:, :3, :] = np.asarray(rows, dtype=np.float64).reshape(-1, 3, 4)
    return matrices


def read_calib_tr(path):
    """The `Tr:` line of a KITTI calib.txt -> (4, 4) float64 velodyne -> cam0."""
    with open(path) as handle:
        for number, line in enumerate(handle, 1):
            key, _, rest = line.partition(':')
            if key.strip() != 'Tr':
                continue
            try:
                values = [float(v) for v in rest.split()]
            except ValueError:
                raise UserError(f'{path}:{number}: Tr is not numbers') from None
            if len(values) != 12:
                raise UserError(f'{path}:{number}: Tr needs 12 numbers, found {len(values)}')
            tr = np.eye(4)
            tr[:3, :] = np.asarray(values).reshape(3, 4)
            return tr
    raise UserError(f'{path}: no "Tr:" line (velodyne -> cam0 calibration)')


def cam0_to_lidar(poses_cam0, tr):
    """(M, 4, 4) cam0-frame poses -> LiDAR-frame poses: inv(Tr) @ P @ Tr."""
    return np.linalg.inv(tr) @ poses_cam0 @ tr


def lidar_to_cam0(poses_lidar, tr):
    """(M, 4, 4) LiDAR-frame poses -> cam0-frame poses: Tr @ P @ inv(Tr)."""
    return tr @ poses_lidar @ np.linalg.inv(tr)


def write_poses(path, poses):
    """(M, 4, 4) poses -> KITTI text (12 numbers a line)."""
    with open(path, 'w') as handle:
        for pose in poses:
            handle.write(' '.join(f'{v:.9e}' for v in pose[:3, :].reshape(-1)) + '\n')


def write_calib(path, tr):
    with open(path, 'w') as handle:
        handle.write('Tr: ' + ' '.join(f'{v:.9e}' for v in tr[:3, :].reshape(-1)) + '\n')


def write_times(path, times):
    with open(path, 'w') as handle:
        handle.writelines(f'{t:.6e}\n' for t in times)


def write_scan(path, points):
    """(N, 4) x, y, z, intensity -> a KITTI .bin (float32)."""
    np.ascontiguousarray(points, dtype=np.float32).tofile(path)


class KittiSequence:
    """One KITTI-layout sequence: `scan(i)` (N, 4) float32, `poses` (M, 4, 4) float64 LiDAR frame, `times` (M,) or None.

    require_poses=False accepts a folder without poses (then `poses` raises UserError when used).
    """

    def __init__(self, path, require_poses=True):
        self.path = Path(path)
        if not self.path.is_dir():
            raise UserError(f'{self.path}: not a folder')
        velodyne = self.path / 'velodyne'
        if not velodyne.is_dir():
            raise UserError(f'{self.path}: no velodyne/ folder (KITTI layout: velodyne/%06d.bin, poses.txt, calib.txt)')
        self.files = sorted(velodyne.glob('*.bin'))
        if not self.files:
            raise UserError(f'{velodyne}: no .bin scans')
        self.name = self.path.name
        self._poses = None
        self._poses_path = self._find_poses()
        if self._poses_path is None and require_poses:
            raise UserError(f'{self.path}: no poses.txt (nor ../../poses/{self.name}.txt)')
        if self._poses_path is not None:
            self._load_poses()
        self.times = self._load_times()

    def _find_poses(self):
        for candidate in (self.path / 'poses.txt', self.path.parent.parent / 'poses' / f'{self.name}.txt'):
            if candidate.is_file():
                return candidate
        return None

    def _load_poses(self):
        poses = read_matrix_rows(self._poses_path)
        if len(poses) != len(self.files):
            raise UserError(f'{self._poses_path}: {len(poses)} poses for {len(self.files)} scans in '
                            f'{self.path / "velodyne"}')
        calib = self.path / 'calib.txt'
        self._poses = cam0_to_lidar(poses, read_calib_tr(calib)) if calib.is_file() else poses

    def _load_times(self):
        path = self.path / 'times.txt'
        if not path.is_file():
            return None
        try:
            times = np.loadtxt(path, dtype=np.float64, ndmin=1)
        except ValueError as err:
            raise UserError(f'{path}: not one number a line ({err})') from None
        if times.ndim != 1 or len(times) != len(self.files):
            raise UserError(f'{path}: {times.size} times for {len(self.files)} scans')
        return times

    def __len__(self):
        return len(self.files)

    @property
    def poses(self):
        """(M, 4, 4) float64 LiDAR-frame poses (world <- LiDAR)."""
        if self._poses is None:
            raise UserError(f'{self.path}: no poses.txt')
        return self._poses

    def scan(self, i):
        """Scan i -> (N, 4) float32 x, y, z, intensity."""
        path = self.files[i]
        size = path.stat().st_size
        if size % 16:
            raise UserError(f'{path}: {size} bytes is not a whole number of float32 x,y,z,i points (truncated?)')
        return np.fromfile(path, dtype=np.float32).reshape(-1, 4)

    def relative_pose(self, i, j):
        """T_i_j (4, 4): maps scan j's points into scan i's frame, inv(pose_i) @ pose_j."""
        return np.linalg.inv(self.poses[i]) @ self.poses[j]

    def __repr__(self):
        return f'KittiSequence({str(self.path)!r}, {len(self)} scans)'
