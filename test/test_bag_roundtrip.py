"""KITTI -> rosbag2 (MCAP, sqlite3) -> back: identical points, stamps and poses, read by rosbags and by mcap_ros2."""
import numpy as np
import pytest
from conftest import shared_data
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from ptt_ros.bag.reader import BagReader
from ptt_ros.cli import main


def _kitti_truth(folder):
    """Scans, LiDAR-frame poses and 10 Hz stamps read straight from the files, independently of ptt_ros."""
    scans = [np.fromfile(p, dtype=np.float32).reshape(-1, 4) for p in sorted((folder / 'velodyne').glob('*.bin'))]
    rows = np.loadtxt(folder / 'poses.txt').reshape(-1, 3, 4)
    cam = np.tile(np.eye(4), (len(rows), 1, 1))
    cam[:, :3] = rows
    tr = np.eye(4)
    tr[:3] = np.array(open(folder / 'calib.txt').read().split(':')[1].split(), dtype=float).reshape(3, 4)
    poses = np.linalg.inv(tr) @ cam @ tr
    stamps = np.arange(len(scans), dtype=np.int64) * 100_000_000  # the folder has no times.txt
    return scans, poses, stamps


@pytest.fixture(scope='module')
def kitti():
    folder = shared_data('kitti07_first4')
    return folder, _kitti_truth(folder)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_rosbags(kitti, tmp_path, storage):
    folder, (scans, poses, stamps) = kitti
    out = tmp_path / f'seq07_{storage}'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(out), '--storage', storage, '--quiet']) == 0
    assert (out / 'metadata.yaml').is_file()
    assert (out / f'{out.name}.{"mcap" if storage == "mcap" else "db3"}').is_file()
    with BagReader(out) as bag:
        assert bag.topics['/velodyne_points'].count == len(scans)
        assert bag.topics['/ground_truth'].msgtype == 'nav_msgs/msg/Odometry'
        clouds = list(bag.clouds('/velodyne_points'))
        gt_stamps, gt_poses = bag.poses('/ground_truth')
    assert [s for s, _ in clouds] == stamps.tolist()
    for (_, points), scan in zip(clouds, scans):
        assert points.dtype == np.float32 and np.array_equal(points, scan)
    assert gt_stamps.tolist() == stamps.tolist()
    np.testing.assert_allclose(gt_poses, poses, atol=1e-6)


def test_round_trip_mcap_independent_reader(kitti, tmp_path):
    """The MCAP file decoded by the mcap + mcap_ros2 packages (no rosbags, no ptt_ros code)."""
    folder, (scans, poses, stamps) = kitti
    out = tmp_path / 'seq07'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(out), '--frame', 'velo', '--quiet']) == 0
    clouds, odoms = [], []
    with open(out / 'seq07.mcap', 'rb') as handle:
        for schema, channel, message, msg in make_reader(handle, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert message.log_time == stamp
            if channel.topic == '/velodyne_points':
                assert schema.name == 'sensor_msgs/msg/PointCloud2' and msg.header.frame_id == 'velo'
                assert [(f.name, f.offset, f.datatype) for f in msg.fields] == \
                    [('x', 0, 7), ('y', 4, 7), ('z', 8, 7), ('intensity', 12, 7)]
                assert msg.point_step == 16 and msg.height == 1 and not msg.is_bigendian
                clouds.append((stamp, np.frombuffer(msg.data, dtype='<f4').reshape(msg.width, 4)))
            else:
                assert channel.topic == '/ground_truth' and msg.child_frame_id == 'velo'
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                pose = np.eye(4)
                pose[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
                pose[:3, 3] = [p.x, p.y, p.z]
                odoms.append((stamp, pose))
    assert [s for s, _ in clouds] == stamps.tolist() and [s for s, _ in odoms] == stamps.tolist()
    for (_, points), scan in zip(clouds, scans):
        assert np.array_equal(points, scan)
    np.testing.assert_allclose(np.stack([p for _, p in odoms]), poses, atol=1e-6)


def test_stamps_from_times_txt(tmp_path):
    """times.txt seconds become header stamps and log times (rounded to ns)."""
    folder = tmp_path / 'seq'
    (folder / 'velodyne').mkdir(parents=True)
    rng = np.random.default_rng(0)
    times = np.array([0.0, 0.103781, 0.207562])
    for i in range(3):
        rng.normal(size=(50, 4)).astype(np.float32).tofile(folder / 'velodyne' / f'{i:06d}.bin')
    np.savetxt(folder / 'times.txt', times)
    np.savetxt(folder / 'poses.txt', np.tile(np.eye(4)[:3].reshape(1, 12), (3, 1)))
    out = tmp_path / 'bag'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(out), '--storage', 'sqlite3', '--quiet']) == 0
    with BagReader(out) as bag:
        stamps = [s for s, _ in bag.clouds('/velodyne_points')]
        logs = [t for t, _ in bag.messages('/ground_truth')]
    assert stamps == [0, 103_781_000, 207_562_000] and logs == stamps


def test_bag_info(kitti, tmp_path, capsys):
    folder, (scans, _, _) = kitti
    out = tmp_path / 'b'
    main(['bag', 'from-kitti', str(folder), '--out', str(out), '--quiet'])
    capsys.readouterr()
    assert main(['bag', 'info', str(out / 'b.mcap')]) == 0
    text = capsys.readouterr().out
    assert f'/velodyne_points        {len(scans)}  sensor_msgs/msg/PointCloud2' in text
    assert '0.300 s' in text
