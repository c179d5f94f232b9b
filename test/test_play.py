"""`ptt play` in a subprocess, received by rclpy subscribers in the test process (loopback DDS, own domain id)."""
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rosbags.convert import convert
from rosbags.typesys import Stores, get_typestore

from ptt_ros.bag.from_kitti import sequence_to_bag
from ptt_ros.bag.reader import BagReader
from ptt_ros.cli import main

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

rclpy = pytest.importorskip('rclpy')
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from ptt_ros.ros.pointcloud import from_pointcloud2  # noqa: E402


class TinySequence:
    """`count` small random clouds at 10 Hz (a few kB each: fine for best-effort DDS with any transport)."""

    def __init__(self, count=5, points=500, seed=0):
        rng = np.random.default_rng(seed)
        self.clouds = [rng.normal(scale=10, size=(points, 4)).astype(np.float32) for _ in range(count)]
        self.times = 1000.0 + np.arange(count) * 0.1
        self.poses = np.tile(np.eye(4), (count, 1, 1))
        self.poses[:, 0, 3] = np.arange(count) * 0.5

    def __len__(self):
        return len(self.clouds)

    def scan(self, i):
        return self.clouds[i]


@pytest.fixture(scope='module')
def tiny_bag(tmp_path_factory):
    seq = TinySequence()
    out = tmp_path_factory.mktemp('play') / 'tiny'
    sequence_to_bag(seq, out, poses=seq.poses, progress=False)
    return out, seq


class Receiver:
    """Subscribers on /velodyne_points and /ground_truth, spun in a thread; `clouds`: [(arrival s, msg)]."""

    def __init__(self, cloud_reliability=ReliabilityPolicy.BEST_EFFORT, also_best_effort=False):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('play_probe', context=self.context)
        self.clouds, self.odometry = [], []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=cloud_reliability)
        self.node.create_subscription(PointCloud2, '/velodyne_points',
                                      lambda m: self.clouds.append((time.monotonic(), m)), qos)
        self.node.create_subscription(Odometry, '/ground_truth', lambda m: self.odometry.append(m), 50)
        self.best_effort_clouds = []
        if also_best_effort:
            self.node.create_subscription(PointCloud2, '/velodyne_points', self.best_effort_clouds.append,
                                          QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self._stop = True
        self._thread.join()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _play(bag, *args, timeout=60):
    """Run `ptt play` as its own process, in this test run's ROS domain; returns its stdout.

    Discovery between two processes took from under 1 s to over 3 s here, so the player waits for a subscriber.
    """
    cmd = [sys.executable, '-m', 'ptt_ros.cli', 'play', str(bag), '--wait-subscribers', '1', '--delay', '0.3', *args]
    done = subprocess.run(cmd, env=dict(os.environ), capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr
    return done.stdout


def _receive(bag, *args, reliability=ReliabilityPolicy.BEST_EFFORT, expect=None, receiver=None):
    receiver = receiver or Receiver(reliability)
    try:
        out = _play(bag, *args)
        deadline = time.monotonic() + 3.0
        while expect is not None and len(receiver.clouds) < expect and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        return out, list(receiver.clouds), list(receiver.odometry)
    finally:
        receiver.close()


def _stamp(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_play_best_effort_with_timing(tiny_bag):
    bag, seq = tiny_bag
    out, clouds, odometry = _receive(bag, '--rate', '0.5', expect=len(seq))
    assert f'published {2 * len(seq)} messages' in out
    assert len(clouds) == len(seq) and len(odometry) == len(seq)
    stamps = [_stamp(m) for _, m in clouds]
    assert stamps == [round(t * 1e9) for t in seq.times]
    for (_, msg), cloud in zip(clouds, seq.clouds):
        assert np.array_equal(from_pointcloud2(msg, with_intensity=True).stacked(), cloud)
    spread = clouds[-1][0] - clouds[0][0]
    assert 0.6 < spread < 1.6, spread  # 0.4 s of recording at half speed
    np.testing.assert_allclose([m.pose.pose.position.x for m in odometry], seq.poses[:, 0, 3])


def test_default_cloud_qos_is_best_effort(tiny_bag):
    """A reliable subscription does not match the default best-effort cloud publisher; --reliable does."""
    bag, seq = tiny_bag
    receiver = Receiver(ReliabilityPolicy.RELIABLE, also_best_effort=True)
    best_effort = receiver.best_effort_clouds
    _, clouds, odometry = _receive(bag, '--rate', '4', receiver=receiver, expect=None)
    assert clouds == [] and len(best_effort) == len(seq) and len(odometry) == len(seq)
    _, clouds, _ = _receive(bag, '--rate', '4', '--reliable', reliability=ReliabilityPolicy.RELIABLE,
                            expect=len(seq))
    assert len(clouds) == len(seq)


def test_play_simulated_scans_reliable_and_ros1(tiny_bag, tmp_path):
    """Full-size simulated scans (about 0.5 MB each), from the rosbag2 bag and from its ROS 1 copy."""
    from ptt_ros.data.sim.simulator import Simulator
    sim = Simulator(seed=2, sensor='vlp16', frames=3)
    bag = tmp_path / 'sim'
    sequence_to_bag(sim, bag, poses=sim.poses, progress=False)
    ros1 = tmp_path / 'sim.bag'
    convert([bag], ros1, 'sqlite3', 8, None, 'file', get_typestore(Stores.ROS2_JAZZY), None, [], [], [], [])
    with BagReader(bag) as reader:
        recorded = [points for _, points in reader.clouds('/velodyne_points')]
    for source in (bag, ros1):
        _, clouds, odometry = _receive(source, '--reliable', '--rate', '2', reliability=ReliabilityPolicy.RELIABLE,
                                       expect=3)
        assert len(clouds) == 3 and len(odometry) == 3, source
        for (_, msg), points in zip(clouds, recorded):
            assert msg.header.frame_id == 'velodyne'
            assert np.array_equal(from_pointcloud2(msg, with_intensity=True).stacked(), points)
        assert [_stamp(m) for _, m in clouds] == [0, 100_000_000, 200_000_000]


@pytest.mark.parametrize('args, message', [
    (['--rate', '0'], '--rate must be positive'),
    (['--topics', '/nope'], 'topic /nope is not in'),
])
def test_play_bad_input(tiny_bag, capsys, args, message):
    bag, _ = tiny_bag
    assert main(['play', str(bag), '--delay', '0', *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and '\n' not in err


def test_play_missing_bag(tmp_path, capsys):
    assert main(['play', str(tmp_path / 'missing')]) == 2
    assert 'does not exist' in capsys.readouterr().err
