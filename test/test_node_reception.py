"""Large clouds over DDS: 120k-point scans published best effort at 10 Hz for 30 s reach register_node (>= 99 %)."""
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from node_harness import NodeProcess, Probe, random_weights, start_player, write_playlist
import pytest

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

RATE_HZ, SECONDS, POINTS = 10.0, 30.0, 120_000


def test_120k_point_clouds_at_10_hz_arrive_under_the_shipped_profile(ros_domain_env, tmp_path):
    rng = np.random.default_rng(0)
    # 120k points (1.4 MB as PointCloud2, x y z float32) scattered on a ring around the sensor.
    azimuth = rng.uniform(0, 2 * np.pi, POINTS)
    radius = rng.uniform(8, 30, POINTS)
    cloud = np.stack([radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(-2, 3, POINTS)], axis=1)
    count = int(RATE_HZ * SECONDS)
    schedule = [dict(cloud=0, topic='/points', stamp=100.0 + i / RATE_HZ, frame='velodyne', at=i / RATE_HZ)
                for i in range(count)]
    playlist = tmp_path / 'playlist.npz'
    write_playlist(playlist, [cloud], schedule)

    # The node registers what it can meanwhile (queue_size 1: newest wins); untrained weights: reception does not
    # depend on them.
    weights = random_weights(tmp_path)
    probe = Probe(ros_domain_env)
    probe.subscribe(DiagnosticArray, '/diagnostics')
    node = NodeProcess(ros_domain_env, {'input_topic': '/points', 'diagnostics_period': 0.5, 'network.device': 'cpu',
                                        'network.weights': str(weights), 'queue_size': 1}, tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        player = start_player(ros_domain_env, playlist, tmp_path / 'player.log')
        assert player.wait(SECONDS + 60) == 0, (tmp_path / 'player.log').read_text()
        assert f'sent {count}' in (tmp_path / 'player.log').read_text()

        def settled():
            values = probe.latest_diagnostics()
            return values and int(values['received']) >= 0.99 * count
        try:
            probe.wait_for(settled, 10, 'the node to report >= 99 % received')
        except AssertionError as error:
            raise AssertionError(f'{error}; last diagnostics {probe.latest_diagnostics()}') from None
        values = probe.latest_diagnostics()
        received = int(values['received'])
        assert received <= count
        # Every received scan is processed or counted as dropped by the newest-wins queue once the queue is empty.
        probe.wait_for(lambda: int(probe.latest_diagnostics()['processed']) + int(probe.latest_diagnostics()['dropped'])
                       == received, 30, 'the worker to finish')
        values = probe.latest_diagnostics()
        print('register_node diagnostics after the run:', values)
        assert int(values['dropped']) > 0  # it cannot keep up with 120k points at 10 Hz on 2 cores, and says so
        assert int(values['rejected']) == 0
        # Scans seen missing from the stamps match what did not arrive.
        assert int(values['stamp_gaps']) <= count - received
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()
