"""Bad input to `ptt eval`: one-line error, exit 2, no output folder and no staging left behind."""
import os

import numpy as np
import pytest

from ptt_ros.bag.from_kitti import sequence_to_bag
from ptt_ros.cli import main
from ptt_ros.data.sim.simulator import Simulator, simulate_sequence
from ptt_ros.evaluation.trajectory import write_kitti, write_tum

FRAMES = 4


@pytest.fixture(scope='module')
def sim(tmp_path_factory):
    """A 4-scan VLP-16 drive: bag with ground truth, bag without, and the KITTI folder."""
    root = tmp_path_factory.mktemp('sim')
    simulator = Simulator(seed=4, sensor='vlp16', frames=FRAMES)
    sequence_to_bag(simulator, root / 'with_gt', poses=simulator.poses, progress=False)
    sequence_to_bag(simulator, root / 'no_gt', poses=None, topic='/points', progress=False)
    simulate_sequence(root / 'kitti', sensor='vlp16', frames=FRAMES, seed=4)
    return root, simulator


def _fails(tmp_path, capsys, *args, out=None):
    """Run `ptt eval` expecting exit 2; returns the one-line error. Checks nothing was left in tmp_path."""
    before = set(tmp_path.iterdir())
    out = str(tmp_path / 'eval') if out is None else out
    assert main(['eval', *map(str, args), '--out', out, '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('ptt eval: error: ') and '\n' not in err
    assert set(tmp_path.iterdir()) == before, 'something was left behind'
    return err


@pytest.mark.slow
def test_missing_topic_lists_topics(sim, tmp_path, capsys):
    root, _ = sim
    err = _fails(tmp_path, capsys, root / 'with_gt', '--method', 'kiss-icp', '--topic', '/points')
    assert 'topic /points is not in' in err
    assert '/velodyne_points (sensor_msgs/msg/PointCloud2, 4)' in err and '/ground_truth' in err


def test_missing_ground_truth_topic(sim, tmp_path, capsys):
    root, _ = sim
    err = _fails(tmp_path, capsys, root / 'no_gt', '--method', 'kiss-icp')
    assert 'no ground truth' in err and '--gt-poses' in err and '/points (sensor_msgs/msg/PointCloud2, 4)' in err
    err = _fails(tmp_path, capsys, root / 'with_gt', '--method', 'kiss-icp', '--gt-topic', '/velodyne_points')
    assert 'carries sensor_msgs/msg/PointCloud2' in err


def test_truncated_bag(sim, tmp_path, capsys):
    root, _ = sim
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text((root / 'with_gt' / 'metadata.yaml').read_text()
                                          .replace('with_gt.mcap', 'broken.mcap'))
    data = (root / 'with_gt' / 'with_gt.mcap').read_bytes()
    (broken / 'broken.mcap').write_bytes(data[:len(data) * 2 // 3])
    err = _fails(tmp_path, capsys, broken, '--method', 'kiss-icp')
    assert 'cannot read bag' in err


def test_ground_truth_of_wrong_length(sim, tmp_path, capsys):
    root, simulator = sim
    short = tmp_path / 'short_kitti.txt'
    write_kitti(short, simulator.poses[:-1])
    err = _fails(tmp_path, capsys, root / 'with_gt', '--method', 'kiss-icp', '--gt-poses', short)
    assert f'has {FRAMES - 1} poses for {FRAMES} scans' in err
    err = _fails(tmp_path, capsys, root / 'kitti', '--method', 'kiss-icp', '--gt-poses', short)
    assert f'has {FRAMES - 1} poses for {FRAMES} scans' in err


def test_stamped_ground_truth_not_covering_the_scans(sim, tmp_path, capsys):
    """A TUM file ending half-way: the run fails after some frames, and still writes nothing."""
    root, simulator = sim
    half = tmp_path / 'half_tum.txt'
    write_tum(half, simulator.times[:2], simulator.poses[:2])
    err = _fails(tmp_path, capsys, root / 'with_gt', '--method', 'kiss-icp', '--gt-poses', half)
    assert 'no ground truth for the scan at 0.200000 s' in err and '2 poses' in err


def test_bad_output_paths(sim, tmp_path, capsys):
    root, _ = sim
    assert 'path (--out) is empty' in _fails(tmp_path, capsys, root / 'with_gt', '--method', 'kiss-icp', out='')
    afile = tmp_path / 'afile'
    afile.write_text('x')
    assert 'is not a folder' in _fails(tmp_path, capsys, root / 'with_gt', '--method', 'kiss-icp',
                                       out=str(afile))
    assert afile.read_text() == 'x'


@pytest.mark.parametrize('args, message', [
    (['--method', 'icp'], 'unknown method icp'),
    (['--method', 'gicp,gicp'], 'repeats'),
    (['--pairs', 'often'], '--pairs'),
    (['--pairs', '10'], 'selects 1 frame(s) of 4'),
    (['--rre-max', '0'], 'must be positive'),
    (['--gt-calib', 'calib.txt'], '--gt-calib needs --gt-poses'),
])
def test_bad_options(sim, tmp_path, capsys, args, message):
    root, _ = sim
    assert message in _fails(tmp_path, capsys, root / 'with_gt', *(['--method', 'kiss-icp'] + args))


@pytest.mark.parametrize('kind', ['missing', 'empty', 'plain_folder', 'not_a_bag_file'])
def test_bad_inputs(tmp_path, capsys, monkeypatch, kind):
    monkeypatch.chdir(tmp_path)
    inputs = {'missing': 'nothing_here', 'empty': '', 'plain_folder': str(tmp_path), 'not_a_bag_file': 'x.txt'}
    (tmp_path / 'x.txt').write_text('hello')
    err = _fails(tmp_path, capsys, inputs[kind], '--method', 'kiss-icp')
    assert {'missing': 'does not exist', 'empty': 'input path is empty', 'plain_folder': 'neither a bag',
            'not_a_bag_file': 'neither a bag'}[kind] in err


def test_kitti_folder_rejects_bag_options(sim, tmp_path, capsys):
    root, _ = sim
    assert 'apply to bags' in _fails(tmp_path, capsys, root / 'kitti', '--topic', '/x', '--method', 'kiss-icp')


@pytest.mark.slow
def test_no_staging_left_after_success(sim, tmp_path):
    root, _ = sim
    out = tmp_path / 'deep' / 'er' / 'eval'
    assert main(['eval', str(root / 'with_gt'), '--method', 'kiss-icp', '--out', str(out), '--quiet']) == 0
    assert (out / 'metrics.json').is_file()
    hidden = [p for p, _, _ in os.walk(tmp_path) if os.path.basename(p).startswith('.')]
    assert hidden == [] and sorted(p.name for p in tmp_path.iterdir()) == ['deep']
    assert np.loadtxt(out / 'gt_kitti.txt').shape == (FRAMES, 12)
