"""`ptt play` drives a running register_node from a recorded MCAP bag (the offline replay users run)."""
import subprocess
import sys
from pathlib import Path

import numpy as np
from nav_msgs.msg import Odometry

from node_harness import NodeProcess, Probe, large_data_env, shipped_weights
from ptt_ros.bag.from_kitti import sequence_to_bag
from ptt_ros.data.sim import Simulator
from test_node import pose_of, seconds
import pytest

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

PTT = Path(sys.executable).parent / 'ptt'


def test_player_drives_register_node_from_a_bag(ros_domain_env, tmp_path):
    frames = 10
    sim = Simulator(seed=1, sensor='hdl32', frames=frames)
    bag = tmp_path / 'drive'
    sequence_to_bag(sim, bag, poses=sim.poses, storage='mcap', topic='/velodyne_points', progress=False)
    probe = Probe(ros_domain_env)
    probe.subscribe(Odometry, '/register_node/odometry')
    # reliable on both ends: this test is about the bag driving the node, and a best-effort 1 MB scan can be lost
    # on 2 busy cores (seen once in CI: 9 of 10 arrived); best-effort reception has its own test
    node = NodeProcess(ros_domain_env, {'network.weights': str(shipped_weights()), 'network.device': 'cpu',
                                        'input_topic': '/velodyne_points', 'queue_size': 100,
                                        'qos_reliability': 'reliable'},
                       tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        player = subprocess.run([str(PTT), 'play', str(bag), '--topics', '/velodyne_points',
                                 '--wait-subscribers', '1', '--reliable'],
                                env=large_data_env(ros_domain_env), capture_output=True, text=True, timeout=180)
        assert player.returncode == 0, player.stderr[-2000:]
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) >= frames, 150, 'odometry')
        odometry = probe.messages('/register_node/odometry')
        stamps = [seconds(m.header.stamp) for m in odometry]
        assert stamps == sorted(stamps) and len(stamps) == frames
        final = pose_of(odometry[-1].pose.pose)
        truth = np.linalg.inv(sim.poses[0]) @ sim.poses[-1]
        path = np.linalg.norm(np.diff(sim.poses[:, :3, 3], axis=0), axis=1).sum()
        error = np.linalg.norm(final[:3, 3] - truth[:3, 3])
        assert error < 0.02 * path + 0.05, f'final position error {error:.3f} m on a {path:.1f} m path'
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()
