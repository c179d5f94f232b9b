"""`ptt label`: KISS-ICP chain and GICP-checked pairs on the first real hdl64_city scans, from a folder and a bag;
the output folder and user errors."""
import json
import shutil

import numpy as np
import pytest
from conftest import shared_data

from ptt_ros.bag.posemsg import pose_to_odometry
from ptt_ros.bag.writer import BagWriter
from ptt_ros.cli import main
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.label import LabelConfig, check_pair, refine, select_pairs
from ptt_ros.data.labelled_pairs import PAIR_COLUMNS, read_pairs
from ptt_ros.data.recording import ScanInput
from ptt_ros.errors import UserError
from ptt_ros.evaluation.pairwise import rre_deg, rte_m
from ptt_ros.geometry import rotation
from ptt_ros.registrar.refine import gicp_cloud, refine_points

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

SCANS = 30  # 9.5 m of the drive
MAX_DISTANCE = '10'
PAIRS_PER_SCAN = '3'


@pytest.fixture(scope='module')
def city(tmp_path_factory):
    """The first SCANS scans of hdl64_city as a KITTI folder, with its reference poses and times."""
    source = shared_data('real/hdl64_city')
    folder = tmp_path_factory.mktemp('label') / 'city'
    (folder / 'velodyne').mkdir(parents=True)
    for i in range(SCANS):
        shutil.copyfile(source / 'velodyne' / f'{i:06d}.bin', folder / 'velodyne' / f'{i:06d}.bin')
    for name in ('poses.txt', 'times.txt'):
        lines = (source / name).read_text().splitlines()[:SCANS]
        (folder / name).write_text('\n'.join(lines) + '\n')
    return folder


@pytest.fixture(scope='module')
def city_bag(city):
    """The slice written by `ptt bag from-kitti` (MCAP, scans and /ground_truth)."""
    bag = city.parent / 'city_bag'
    assert main(['bag', 'from-kitti', str(city), '--out', str(bag), '--quiet']) == 0
    return bag


@pytest.fixture(scope='module')
def labelled(city):
    out = city.parent / 'labelled'
    assert main(['label', str(city), '--out', str(out), '--max-distance', MAX_DISTANCE,
                 '--pairs-per-scan', PAIRS_PER_SCAN, '--quiet']) == 0
    return out


def _label_fails(capsys, *args):
    """Run `ptt label` expecting exit 2; returns the one-line error."""
    assert main(['label', *map(str, args), '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('ptt label: error: ') and '\n' not in err and 'Traceback' not in err, err
    return err


def test_chained_poses_follow_the_reference(city, labelled):
    reference, result = KittiSequence(city), KittiSequence(labelled)
    assert len((labelled / 'poses.txt').read_text().splitlines()) == SCANS
    assert not (labelled / 'calib.txt').exists()
    assert np.allclose(result.poses[0], np.eye(4), atol=1e-9)
    # the reference is KISS-ICP with the same settings: a few cm at most over the 12 m
    assert np.abs(result.poses[:, :3, 3] - reference.poses[:, :3, 3]).max() < 0.05
    assert rre_deg(result.poses, reference.poses).max() < 0.1
    assert np.allclose(result.times, reference.times, atol=1e-9)
    for i in (0, SCANS - 1):
        assert np.array_equal(result.scan(i), reference.scan(i))


def test_pairs_agree_with_the_reference(city, labelled):
    reference = KittiSequence(city)
    pairs = read_pairs(labelled)
    summary = json.loads((labelled / 'label.json').read_text())
    assert summary['scans'] == SCANS and summary['pairs_kept'] == len(pairs) > 2 * SCANS
    assert summary['pairs_checked'] == len(pairs) + summary['pairs_dropped']
    assert summary['config']['max_distance'] == float(MAX_DISTANCE)
    assert (labelled / 'pairs.csv').read_text().splitlines()[0] == ','.join(PAIR_COLUMNS)
    keys = {(p.i, p.j) for p in pairs}
    assert all((i, i + 1) in keys for i in range(SCANS - 1))
    partners = np.bincount([p.i for p in pairs])
    assert partners.max() <= int(PAIRS_PER_SCAN)
    distances = np.array([p.distance for p in pairs])
    assert distances.max() <= float(MAX_DISTANCE) and distances.max() > 9.0
    for pair in pairs:
        assert pair.T.shape == (4, 4) and pair.quality['inlier_ratio'] >= LabelConfig().min_inlier_ratio
        truth = reference.relative_pose(pair.i, pair.j)
        assert rre_deg(pair.T, truth) < 0.5 and rte_m(pair.T, truth) < 0.2, (pair.i, pair.j)


def test_refinement_is_refine_points(city):
    """Clouds prepared once per scan give refine_points' result."""
    sequence, config = KittiSequence(city), LabelConfig()
    initial = sequence.relative_pose(0, 20)
    target, source = sequence.scan(0), sequence.scan(20)
    T, ratio = refine(gicp_cloud(target, config.gicp_resolution, config.threads),
                      gicp_cloud(source, config.gicp_resolution, config.threads), initial, config)
    T_ref, ratio_ref = refine_points(target[:, :3], source[:, :3], initial, config.gicp_resolution,
                                     config.gicp_max_distance, config.threads)
    assert np.allclose(T, T_ref, atol=1e-9) and ratio == pytest.approx(ratio_ref)


def test_a_wrong_chain_fails_the_chain_check(city):
    """A pair whose chained pose is 1 m and 5 deg off: GICP pulls back to the scans' pose, the chain check fires."""
    sequence = KittiSequence(city)
    poses = sequence.poses.copy()
    offset = np.eye(4)
    offset[:3, :3] = rotation(np.radians(5.0))
    offset[1, 3] = 1.0
    poses[5] = poses[5] @ offset
    config = LabelConfig()

    def clouds(i):
        return gicp_cloud(sequence.scan(i), config.gicp_resolution, config.threads)
    T, quality, failed = check_pair(clouds, poses, 0, 5, 2.0, config)
    assert 'chain' in failed and quality['chain_rre_deg'] > 4.0
    assert rre_deg(T, sequence.relative_pose(0, 5)) < 0.5 and rte_m(T, sequence.relative_pose(0, 5)) < 0.2


def test_select_pairs_spreads_partners_over_the_distance():
    line = np.zeros((100, 3))
    line[:, 0] = 0.5 * np.arange(100)
    pairs = select_pairs(line, 20.0, 8)
    for i in range(99):
        partners = [(j, d) for k, j, d in pairs if k == i]
        assert 1 <= len(partners) <= 8 and partners[0][0] == i + 1
        assert all(d <= 20.0 for _, d in partners)
        if i < 50:  # away from the end: 8 partners reaching out to 20 m, about 2.7 m apart
            gaps = np.diff([d for _, d in partners])
            assert len(partners) == 8 and partners[-1][1] == 20.0 and gaps.min() >= 2.0 and gaps.max() <= 3.5
    standing = select_pairs(np.zeros((30, 3)), 20.0, 8)  # a stop: every scan at 0 m, still 8 partners each
    assert len(standing) == sum(min(8, 29 - i) for i in range(29))
    assert all((i, i + 1) in {(a, b) for a, b, _ in standing} for i in range(29))
    assert select_pairs(np.array([[0.0, 0, 0], [30.0, 0, 0]]), 20.0, 8) == []


def test_corrupted_pairs_are_dropped_and_counted(city, tmp_path):
    """With no tolerance between chain and refinement every pair is dropped under 'chain'; --force replaces DIR."""
    out = tmp_path / 'strict'
    out.mkdir()
    (out / 'old.txt').write_text('replaced')
    assert main(['label', str(city), '--out', str(out), '--pairs-per-scan', '1', '--max-chain-m', '0.0001',
                 '--max-chain-drift', '0', '--force', '--quiet']) == 0
    summary = json.loads((out / 'label.json').read_text())
    assert not (out / 'old.txt').exists()
    assert summary['pairs_checked'] == SCANS - 1 and summary['pairs_kept'] == 0
    assert summary['dropped']['chain'] == SCANS - 1 and summary['pairs_dropped'] == SCANS - 1
    assert read_pairs(out) == []
    assert [p.name for p in tmp_path.iterdir()] == ['strict']  # no staging left beside it


def test_a_bag_labels_like_its_folder(city_bag, labelled, tmp_path):
    out = tmp_path / 'from_bag'
    assert main(['label', str(city_bag), '--out', str(out), '--pairs-per-scan', '1', '--quiet']) == 0
    from_bag, from_folder = KittiSequence(out), KittiSequence(labelled)
    assert np.abs(from_bag.poses[:, :3, 3] - from_folder.poses[:, :3, 3]).max() < 1e-3
    assert rre_deg(from_bag.poses, from_folder.poses).max() < 0.01
    assert np.allclose(from_bag.times, from_folder.times, atol=1e-6)
    assert np.array_equal(from_bag.scan(7), from_folder.scan(7))
    assert 'bag' in json.loads((out / 'label.json').read_text())['input']


def test_user_errors(city, labelled, tmp_path, capsys):
    before = set(tmp_path.iterdir())
    err = _label_fails(capsys, tmp_path / 'missing', '--out', tmp_path / 'out')
    assert 'does not exist' in err
    err = _label_fails(capsys, city, '--out', labelled)
    assert 'exists (use --force' in err and len(read_pairs(labelled)) > 0
    err = _label_fails(capsys, city, '--out', city, '--force')
    assert 'would replace the input' in err
    err = _label_fails(capsys, city, '--out', tmp_path / 'out', '--max-chain-m', '0')
    assert 'max_chain_m must be positive' in err
    one = tmp_path / 'one'
    (one / 'velodyne').mkdir(parents=True)
    shutil.copyfile(city / 'velodyne' / '000000.bin', one / 'velodyne' / '000000.bin')
    err = _label_fails(capsys, one, '--out', tmp_path / 'out')
    assert 'at least 2 scans' in err
    before.add(one)
    assert set(tmp_path.iterdir()) == before, 'an output folder was left behind'


def test_a_failure_midway_leaves_nothing(city, tmp_path, capsys):
    broken = tmp_path / 'broken'
    (broken / 'velodyne').mkdir(parents=True)
    for i in range(3):
        data = (city / 'velodyne' / f'{i:06d}.bin').read_bytes()
        (broken / 'velodyne' / f'{i:06d}.bin').write_bytes(data if i < 2 else data[:-5])
    err = _label_fails(capsys, broken, '--out', tmp_path / 'out')
    assert 'truncated' in err
    assert [p.name for p in tmp_path.iterdir()] == ['broken']


def test_bag_errors(city, city_bag, tmp_path, capsys):
    poses_only = tmp_path / 'poses_only'
    with BagWriter(poses_only) as bag:
        bag.add_topic('/ground_truth', 'nav_msgs/msg/Odometry')
        bag.write('/ground_truth', 0, pose_to_odometry(np.eye(4), 0, 'world', 'velodyne', bag.typestore))
    err = _label_fails(capsys, poses_only, '--out', tmp_path / 'out')
    assert 'has no PointCloud2 topic' in err
    err = _label_fails(capsys, city_bag, '--out', tmp_path / 'out', '--topic', '/ground_truth')
    assert 'carries nav_msgs/msg/Odometry' in err
    err = _label_fails(capsys, city_bag, '--out', tmp_path / 'out', '--topic', '/points')
    assert 'topic /points is not in' in err
    with pytest.raises(UserError, match='applies to bags'):
        ScanInput(city, topic='/points')
    with pytest.raises(UserError, match='pairs.csv does not exist'):
        read_pairs(tmp_path)
    assert not (tmp_path / 'out').exists()
