"""Bad input to the bag tools: one-line error, exit 2, nothing half-written left behind."""
import os
import shutil

import numpy as np
import pytest

from ptt_ros.bag.reader import BagReader
from ptt_ros.bag.writer import BagWriter
from ptt_ros.cli import main
from ptt_ros.errors import UserError


def _kitti_folder(path, scans=3, points=200, seed=0):
    rng = np.random.default_rng(seed)
    (path / 'velodyne').mkdir(parents=True)
    for i in range(scans):
        rng.normal(size=(points, 4)).astype(np.float32).tofile(path / 'velodyne' / f'{i:06d}.bin')
    np.savetxt(path / 'poses.txt', np.tile(np.eye(4)[:3].reshape(1, 12), (scans, 1)))
    return path


@pytest.fixture
def small_bag(tmp_path):
    folder = _kitti_folder(tmp_path / 'seq')
    out = tmp_path / 'bag'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(out), '--quiet']) == 0
    return out


def _one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert err.startswith('ptt ') and '\n' not in err and 'Traceback' not in err
    return err


def test_failed_conversion_leaves_nothing(tmp_path, capsys):
    """A truncated scan half-way: exit 2, no bag and no staging folder."""
    folder = _kitti_folder(tmp_path / 'seq', scans=4)
    with open(folder / 'velodyne' / '000002.bin', 'r+b') as handle:
        handle.truncate(100 * 16 + 7)
    out = tmp_path / 'bag'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(out), '--quiet']) == 2
    assert 'truncated' in _one_line_error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['seq']


def test_writer_exception_removes_staging(tmp_path):
    with pytest.raises(RuntimeError):
        with BagWriter(tmp_path / 'b') as bag:
            bag.add_topic('/x', 'std_msgs/msg/Header')
            raise RuntimeError('boom')
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('out, message', [('', 'path is empty'), ('missing/dir/bag', 'does not exist')])
def test_bad_output_path(tmp_path, capsys, monkeypatch, out, message):
    folder = _kitti_folder(tmp_path / 'seq')
    monkeypatch.chdir(tmp_path)
    assert main(['bag', 'from-kitti', str(folder), '--out', out, '--quiet']) == 2
    assert message in _one_line_error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['seq']


def test_existing_output_needs_overwrite(small_bag, tmp_path, capsys):
    folder = tmp_path / 'seq'
    before = (small_bag / 'metadata.yaml').read_text()
    assert main(['bag', 'from-kitti', str(folder), '--out', str(small_bag), '--quiet']) == 2
    assert 'exists already' in _one_line_error(capsys)
    assert (small_bag / 'metadata.yaml').read_text() == before
    assert main(['bag', 'from-kitti', str(folder), '--out', str(small_bag), '--storage', 'sqlite3',
                 '--overwrite', '--quiet']) == 0
    assert sorted(p.name for p in small_bag.iterdir()) == ['bag.db3', 'metadata.yaml']


def test_not_a_kitti_folder(tmp_path, capsys):
    assert main(['bag', 'from-kitti', str(tmp_path), '--out', str(tmp_path / 'b'), '--quiet']) == 2
    assert 'velodyne' in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


def test_missing_topic_lists_topics(small_bag):
    with BagReader(small_bag) as bag:
        with pytest.raises(UserError) as err:
            list(bag.clouds('/points'))
    assert '/velodyne_points (sensor_msgs/msg/PointCloud2, 3)' in str(err.value)
    assert '/ground_truth (nav_msgs/msg/Odometry, 3)' in str(err.value)


def test_wrong_topic_type(small_bag):
    with BagReader(small_bag) as bag:
        with pytest.raises(UserError, match='carries nav_msgs/msg/Odometry'):
            list(bag.clouds('/ground_truth'))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_bag(tmp_path, capsys, storage):
    folder = _kitti_folder(tmp_path / 'seq', points=5000)
    out = tmp_path / 'bag'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(out), '--storage', storage, '--quiet']) == 0
    data = out / ('bag.mcap' if storage == 'mcap' else 'bag.db3')
    os.truncate(data, data.stat().st_size // 2)
    assert main(['bag', 'info', str(out)]) == 2
    assert 'cannot read bag' in _one_line_error(capsys)


@pytest.mark.parametrize('kind', ['garbage_metadata', 'garbage_ros1', 'plain_folder', 'missing'])
def test_unreadable_bag(tmp_path, capsys, kind):
    if kind == 'garbage_metadata':
        path = tmp_path / 'bag'
        path.mkdir()
        (path / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not, a, bag\n')
    elif kind == 'garbage_ros1':
        path = tmp_path / 'x.bag'
        path.write_bytes(np.random.default_rng(1).bytes(4096))
    elif kind == 'plain_folder':
        path = tmp_path
    else:
        path = tmp_path / 'nothing'
    assert main(['bag', 'info', str(path)]) == 2
    err = _one_line_error(capsys)
    assert str(path) in err


def test_copy_of_bag_keeps_working(small_bag, tmp_path):
    """A bag is a self-contained folder: renamed, it still reads (metadata names its file relatively)."""
    moved = tmp_path / 'renamed'
    shutil.copytree(small_bag, moved)
    with BagReader(moved) as bag:
        assert [len(p) for _, p in bag.clouds('/velodyne_points')] == [200, 200, 200]
