"""KITTI-layout reader: real KITTI seq 07 (Tr-only calib.txt), calibration handling, malformed folders."""
import shutil

import numpy as np
import pytest
import small_gicp
from conftest import shared_data

from ptt_ros.data import kitti
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.errors import UserError
from ptt_ros.evaluation.pairwise import rre_deg, rte_m


def test_real_kitti_relative_poses_match_gicp():
    seq = KittiSequence(shared_data('kitti07_first4'))
    assert len(seq) == 4 and seq.times is None
    scan = seq.scan(0)
    assert scan.dtype == np.float32 and scan.shape[1] == 4 and len(scan) > 100_000
    assert np.allclose(seq.poses[0], np.eye(4), atol=1e-6)
    for i, j in [(0, 1), (0, 3), (1, 2)]:
        T = seq.relative_pose(i, j)
        # in the LiDAR frame the car drives forward along +x (in cam0 it is +z)
        assert T[0, 3] > 0.05 and abs(T[2, 3]) < 0.05
        est = small_gicp.align(seq.scan(i)[:, :3].astype(np.float64), seq.scan(j)[:, :3].astype(np.float64), T,
                               downsampling_resolution=0.25, num_threads=2).T_target_source
        dt, dr = rte_m(est, T), rre_deg(est, T)
        assert dt < 0.02 and dr < 0.1, (i, j, dt, dr)


def test_cam0_lidar_conversion_round_trips():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, :3] = Rotation.random(5, random_state=rng).as_matrix()
    poses[:, :3, 3] = rng.normal(size=(5, 3))
    back = kitti.cam0_to_lidar(kitti.lidar_to_cam0(poses, kitti.KITTI_TR_04_10), kitti.KITTI_TR_04_10)
    assert np.allclose(back, poses, atol=1e-12)


def _write_folder(path, n=3, calib=True, times=True):
    rng = np.random.default_rng(1)
    (path / 'velodyne').mkdir(parents=True)
    for i in range(n):
        kitti.write_scan(path / 'velodyne' / f'{i:06d}.bin', rng.normal(size=(50, 4)))
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.arange(n)
    kitti.write_poses(path / 'poses.txt', kitti.lidar_to_cam0(poses, kitti.KITTI_TR_04_10) if calib else poses)
    if calib:
        kitti.write_calib(path / 'calib.txt', kitti.KITTI_TR_04_10)
    if times:
        kitti.write_times(path / 'times.txt', 0.1 * np.arange(n))
    return poses


@pytest.mark.parametrize('calib', [True, False])
def test_written_folder_reads_back(tmp_path, calib):
    poses = _write_folder(tmp_path / 'seq', calib=calib)
    seq = KittiSequence(tmp_path / 'seq')
    assert np.allclose(seq.poses, poses, atol=1e-8)
    assert np.allclose(seq.times, [0.0, 0.1, 0.2])
    assert np.allclose(seq.relative_pose(0, 2)[:3, 3], [2, 0, 0], atol=1e-8)


def test_official_tree_finds_poses_beside_sequences(tmp_path):
    _write_folder(tmp_path / 'x')
    (tmp_path / 'dataset' / 'sequences').mkdir(parents=True)
    (tmp_path / 'dataset' / 'poses').mkdir()
    shutil.move(tmp_path / 'x' / 'poses.txt', tmp_path / 'dataset' / 'poses' / '07.txt')
    shutil.move(tmp_path / 'x', tmp_path / 'dataset' / 'sequences' / '07')
    assert len(KittiSequence(tmp_path / 'dataset' / 'sequences' / '07').poses) == 3


def _break(path, how):
    if how == 'truncated bin':
        with open(path / 'velodyne' / '000001.bin', 'ab') as handle:
            handle.write(b'\0' * 6)
    elif how == 'missing poses':
        (path / 'poses.txt').unlink()
    elif how == 'extra scan':
        kitti.write_scan(path / 'velodyne' / '000003.bin', np.zeros((4, 4)))
    elif how == 'short pose line':
        lines = (path / 'poses.txt').read_text().splitlines()
        lines[1] = ' '.join(lines[1].split()[:11])
        (path / 'poses.txt').write_text('\n'.join(lines) + '\n')
    elif how == 'calib without Tr':
        (path / 'calib.txt').write_text('P0: 1 0 0 0 0 1 0 0 0 0 1 0\n')
    elif how == 'times count':
        kitti.write_times(path / 'times.txt', [0.0, 0.1])
    elif how == 'no velodyne':
        shutil.rmtree(path / 'velodyne')


@pytest.mark.parametrize('how, words', [
    ('truncated bin', 'truncated'), ('missing poses', 'no poses.txt'), ('extra scan', '3 poses for 4 scans'),
    ('short pose line', 'poses.txt:2'), ('calib without Tr', 'no "Tr:"'), ('times count', '2 times for 3'),
    ('no velodyne', 'no velodyne/')])
def test_malformed_folder_gives_one_line_error(tmp_path, how, words):
    _write_folder(tmp_path / 'seq')
    _break(tmp_path / 'seq', how)
    with pytest.raises(UserError) as err:
        seq = KittiSequence(tmp_path / 'seq')
        for i in range(len(seq)):
            seq.scan(i)
    message = str(err.value)
    assert words in message and '\n' not in message

