"""register_node end to end over Fast DDS on loopback: sequence odometry, pair transforms, ~/reset, fuzzed input."""
import array
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import PointCloud2, PointField
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from node_harness import (NodeProcess, Probe, random_weights, shipped_or_untrained, shipped_weights, start_player,
                          write_playlist)
from ptt_ros.data.sim import Simulator
from ptt_ros.ros.pointcloud import to_pointcloud2
from ptt_ros.ros.qos import input_qos

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

RATE_HZ = 10.0
T0 = 1000.0  # stamp of the first scan


def pose_of(msg):
    """(4, 4) from a geometry_msgs Pose or Transform."""
    position = getattr(msg, 'position', None) or msg.translation
    orientation = getattr(msg, 'orientation', None) or msg.rotation
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat([orientation.x, orientation.y, orientation.z, orientation.w]).as_matrix()
    matrix[:3, 3] = [position.x, position.y, position.z]
    return matrix


def seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def run_player(env, tmp_path, clouds, schedule, name, reliability='best_effort'):
    playlist = tmp_path / f'{name}.npz'
    write_playlist(playlist, clouds, schedule)
    log = tmp_path / f'{name}.log'
    player = start_player(env, playlist, log, reliability)
    assert player.wait(120) == 0, log.read_text()
    assert f'sent {len(schedule)}' in log.read_text()


def play_in_order(env, tmp_path, clouds, order, name):
    """clouds[order[k]] published as scan k of a 10 Hz drive (stamps T0 + 0.1 k), reliable."""
    run_player(env, tmp_path, clouds, [dict(cloud=c, topic='/points', stamp=T0 + 0.1 * k, frame='velodyne',
                                            at=k / RATE_HZ) for k, c in enumerate(order)], name, 'reliable')


@pytest.mark.parametrize('pipeline, prepare_process', [(True, True), (True, False), (False, False)])
def test_sequence_mode_follows_a_simulated_drive_and_resets(ros_domain_env, tmp_path, pipeline, prepare_process):
    frames = 12
    sim = Simulator(seed=1, sensor='hdl32', frames=frames)
    clouds = [scan[:, :3] for scan, _ in sim.scans()]
    stamps = T0 + sim.times
    weights = shipped_or_untrained(tmp_path)
    # the child process runs the backbone only where it is not deferred: prior first off there
    prior_first = not prepare_process
    probe = Probe(ros_domain_env)
    for msg_type, topic in ((Odometry, '/register_node/odometry'), (TransformStamped, '/register_node/transform'),
                            (DiagnosticArray, '/diagnostics')):
        probe.subscribe(msg_type, topic)
    # Every scan must get its odometry: reliable QoS (best effort is the reception test's), and queue_size 100 so
    # that each scan is registered even when the node is slower than 10 Hz on a busy machine.
    node = NodeProcess(ros_domain_env, {'network.weights': str(weights), 'network.device': 'cpu', 'qos_reliability': 'reliable',
                                        'queue_size': 100, 'diagnostics_period': 0.5, 'pipeline': pipeline,
                                        'prepare_process': prepare_process, 'search.prior_first': prior_first},
                       tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        run_player(ros_domain_env, tmp_path, clouds,
                   [dict(cloud=i, topic='/points', stamp=stamps[i], frame='velodyne', at=i / RATE_HZ)
                    for i in range(frames)], 'drive', 'reliable')
        # the transform of a scan is published right after its odometry: wait for both
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) >= frames
                       and len(probe.messages('/register_node/transform')) >= frames, 90, 'all odometry')
        odometry = probe.messages('/register_node/odometry')
        assert [seconds(m.header.stamp) for m in odometry] == pytest.approx(list(stamps), abs=1e-6)
        assert {(m.header.frame_id, m.child_frame_id) for m in odometry} == {('odom', 'velodyne')}
        poses = [pose_of(m.pose.pose) for m in odometry]
        np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
        path = np.linalg.norm(np.diff(sim.poses[:, :3, 3], axis=0), axis=1).sum()
        error = np.linalg.norm(poses[-1][:3, 3] - sim.poses[-1][:3, 3])
        assert error < 0.01 * path, f'final position error {error:.3f} m on a {path:.1f} m path'
        transforms = probe.messages('/register_node/transform')
        assert len(transforms) == frames
        np.testing.assert_allclose(pose_of(transforms[-1].transform), poses[-1], atol=1e-6)
        probe.wait_for(lambda: probe.latest_diagnostics().get('processed') == str(frames), 5, 'diagnostics')
        values = probe.latest_diagnostics()
        assert values['received'] == str(frames) and values['dropped'] == '0' and values['rejected'] == '0'
        # the early GICP (preparation process only) is used at most once a registered scan, and only there
        assert 0 <= int(values['early_gicp_used']) <= (frames - 1 if prepare_process else 0), values
        if prior_first and weights == shipped_weights():   # at 10 Hz GICP from the prior settles most scans
            assert int(values['prior_first']) >= frames // 2, values
        else:
            assert values['prior_first'] == '0', values
        assert values['degenerate'] == '0'   # a street

        response = probe.call(Trigger, '/register_node/reset')
        assert response.success and 'reset' in response.message
        # After the reset the next scan starts a new odom frame, even with an earlier stamp.
        run_player(ros_domain_env, tmp_path, clouds[4:6],
                   [dict(cloud=i, topic='/points', stamp=stamps[4 + i], frame='velodyne', at=i / RATE_HZ)
                    for i in range(2)], 'after_reset', 'reliable')
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) >= frames + 2, 60, 'odometry')
        first, second = (pose_of(m.pose.pose) for m in probe.messages('/register_node/odometry')[frames:])
        np.testing.assert_allclose(first, np.eye(4), atol=1e-9)
        truth = sim.relative_pose(4, 5)
        assert np.linalg.norm(second[:3, 3] - truth[:3, 3]) < 0.1
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()


def test_the_scans_arriving_during_a_jump_recovery_are_held_and_answered(ros_domain_env, tmp_path):
    """With the default queues (queue_size 1, recovery_queue_size 10): the drive jumps 10 scans ahead, the scan
    after the jump takes the network's path (seconds on 2 cores), and the five scans published at 10 Hz meanwhile
    are held and answered in order, none dropped, the last on the drive."""
    sim = Simulator(seed=1, sensor='hdl32', frames=20)
    clouds = [scan[:, :3] for scan, _ in sim.scans()]
    order = [0, 1, 2, 3, 14, 15, 16, 17, 18, 19]
    probe = Probe(ros_domain_env)
    for msg_type, topic in ((Odometry, '/register_node/odometry'), (DiagnosticArray, '/diagnostics')):
        probe.subscribe(msg_type, topic)
    node = NodeProcess(ros_domain_env, {'network.device': 'cpu', 'qos_reliability': 'reliable',
                                        'diagnostics_period': 0.5}, tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        play_in_order(ros_domain_env, tmp_path, clouds, order, 'jump')
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) >= len(order), 120, 'odometry')
        odometry = probe.messages('/register_node/odometry')
        assert [seconds(m.header.stamp) for m in odometry] == pytest.approx([T0 + 0.1 * k for k in range(len(order))])
        last = pose_of(odometry[-1].pose.pose)
        assert np.linalg.norm(last[:3, 3] - sim.poses[order[-1]][:3, 3]) < 0.3
        probe.wait_for(lambda: probe.latest_diagnostics().get('processed') == str(len(order)), 10, 'diagnostics')
        values = probe.latest_diagnostics()
        assert values['dropped'] == '0' and values['received'] == str(len(order)), values
        assert int(values['prior_first']) <= len(order) - 2, values   # the jump did not settle from the prior
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()


def test_a_corridor_opens_the_odometry_covariance_along_the_road(ros_domain_env, tmp_path):
    """Between plain walls the travel is not observable: the node counts the steps degenerate and publishes a
    covariance that is wide along the road and tight across it."""
    frames = 5
    sim = Simulator(seed=3003, sensor='hdl32', frames=frames, styles=('walls',))
    clouds = [scan[:, :3] for scan, _ in sim.scans()]
    probe = Probe(ros_domain_env)
    probe.subscribe(Odometry, '/register_node/odometry')
    probe.subscribe(DiagnosticArray, '/diagnostics')
    node = NodeProcess(ros_domain_env, {'network.weights': str(shipped_or_untrained(tmp_path)), 'network.device': 'cpu',
                                        'qos_reliability': 'reliable', 'queue_size': 100,
                                        'diagnostics_period': 0.5}, tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        run_player(ros_domain_env, tmp_path, clouds,
                   [dict(cloud=i, topic='/points', stamp=T0 + sim.times[i], frame='velodyne', at=i / RATE_HZ)
                    for i in range(frames)], 'corridor', 'reliable')
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) >= frames, 90, 'all odometry')
        probe.wait_for(lambda: probe.latest_diagnostics().get('processed') == str(frames), 5, 'diagnostics')
        values = probe.latest_diagnostics()
        # from the start in the corridor there is no speed to keep
        assert values['degenerate'] == str(frames - 1) and values['held'] == '0'
        last = probe.messages('/register_node/odometry')[-1]
        cov = np.reshape(last.pose.covariance, (6, 6))[:3, :3]
        road = sim.poses[-1][:3, 3] - sim.poses[-2][:3, 3]
        road /= np.linalg.norm(road)
        across = np.cross([0.0, 0.0, 1.0], road)
        across /= np.linalg.norm(across)
        assert road @ cov @ road > 1.0 > 0.1 > across @ cov @ across
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()


def test_stopping_in_the_middle_of_a_drive_is_clean(ros_domain_env, tmp_path):
    """Ctrl-C while scans are being prepared in the child process and registered: exit 0, no traceback, and the
    preparation process is gone with the node."""
    sim = Simulator(seed=2, sensor='hdl32', frames=4)
    clouds = [scan[:, :3] for scan, _ in sim.scans()]
    probe = Probe(ros_domain_env)
    probe.subscribe(Odometry, '/register_node/odometry')
    # prior first off: with it the backbone waits for its first use and the node starts no child
    node = NodeProcess(ros_domain_env, {'network.weights': str(shipped_or_untrained(tmp_path)), 'network.device': 'cpu',
                                        'qos_reliability': 'reliable', 'queue_size': 100, 'search.prior_first': False},
                       tmp_path / 'node.log')
    playlist = tmp_path / 'long.npz'
    write_playlist(playlist, clouds, [dict(cloud=i % 4, topic='/points', stamp=T0 + i / RATE_HZ, frame='velodyne',
                                           at=i / RATE_HZ) for i in range(100)])
    player = None
    try:
        node.wait_for_line('ready:')
        children = [int(c) for c in open(f'/proc/{node.proc.pid}/task/{node.proc.pid}/children').read().split()]
        assert children, 'no preparation process'
        probe.wait_connected()
        player = start_player(ros_domain_env, playlist, tmp_path / 'player.log', 'reliable')
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) >= 3, 60, 'the first odometry')
    finally:
        code = node.stop()
        if player is not None:
            player.kill()
            player.wait()
        probe.close()
    assert code == 0, node.output()[-3000:]
    assert 'Traceback' not in node.output() and 'preparation process' not in node.output(), node.output()[-3000:]
    for child in children:
        assert not Path(f'/proc/{child}').exists() or 'zombie' in Path(f'/proc/{child}/status').read_text()


def test_pair_mode_matches_jittered_stamps_to_the_ground_truth(ros_domain_env, tmp_path):
    sim = Simulator(seed=1, sensor='hdl32', frames=8)
    clouds = [scan[:, :3] for scan, _ in sim.scans()]
    rng = np.random.default_rng(5)
    pairs = [(0, 2), (3, 4), (5, 7), (6, 1)]  # (target scan, source scan)
    schedule, truth = [], {}
    for k, (target, source) in enumerate(pairs):
        stamp = T0 + (k if k < 3 else 11)
        jitter = rng.uniform(-0.04, 0.04)
        schedule.append(dict(cloud=target, topic='/target/points', stamp=stamp, frame='lidar_a', at=k * 0.5))
        schedule.append(dict(cloud=source, topic='/source/points', stamp=stamp + jitter, frame='lidar_b',
                             at=k * 0.5 + 0.05))
        truth[round(stamp + jitter, 6)] = sim.relative_pose(target, source)
    # Before the last pair: a target and a source with no partner within max_time_diff. The last pair's match
    # makes the stale target unpairable (counted as unmatched).
    schedule[6:6] = [dict(cloud=1, topic='/target/points', stamp=T0 + 10, frame='lidar_a', at=1.4),
                     dict(cloud=1, topic='/source/points', stamp=T0 + 10.5, frame='lidar_b', at=1.45)]
    weights = shipped_weights()  # an untrained network has no prior to fall back on in pair mode
    probe = Probe(ros_domain_env)
    probe.subscribe(TransformStamped, '/register_node/transform')
    probe.subscribe(DiagnosticArray, '/diagnostics')
    node = NodeProcess(ros_domain_env, {'mode': 'pair', 'network.weights': str(weights), 'network.device': 'cpu',
                                        'max_time_diff': 0.05, 'queue_size': 10, 'diagnostics_period': 0.5},
                       tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        run_player(ros_domain_env, tmp_path, clouds, schedule, 'pairs')
        probe.wait_for(lambda: probe.latest_diagnostics().get('processed') == str(len(pairs)), 90, 'pairs')
        values = probe.latest_diagnostics()
        assert values['failures'] == '0', values
        transforms = probe.messages('/register_node/transform')
        assert len(transforms) == len(pairs)
        for msg in transforms:
            assert (msg.header.frame_id, msg.child_frame_id) == ('lidar_a', 'lidar_b')
            expected = truth[round(seconds(msg.header.stamp), 6)]
            estimate = pose_of(msg.transform)
            assert np.linalg.norm(estimate[:3, 3] - expected[:3, 3]) < 0.1
            angle = Rotation.from_matrix(estimate[:3, :3].T @ expected[:3, :3]).magnitude()
            assert np.degrees(angle) < 0.5
        assert int(values['unmatched']) >= 1
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()


FIELD_NAMES = st.sampled_from(['x', 'y', 'z', 'intensity', 'rgb', ''])


@st.composite
def bad_clouds(draw):
    """Random PointCloud2 messages: arbitrary layouts, data and stamps, mostly nonsense."""
    names = draw(st.lists(FIELD_NAMES, max_size=3)) + (['x', 'y', 'z'] if draw(st.booleans()) else [])
    fields = [PointField(name=name, offset=draw(st.integers(0, 64)), datatype=draw(st.integers(0, 9)),
                         count=draw(st.integers(0, 3))) for name in draw(st.permutations(names))]
    msg = PointCloud2(height=draw(st.integers(0, 4)), width=draw(st.integers(0, 2 ** 32 - 1) | st.integers(0, 50)),
                      point_step=draw(st.integers(0, 64)), row_step=draw(st.integers(0, 2 ** 32 - 1)),
                      is_bigendian=draw(st.booleans()), is_dense=draw(st.booleans()), fields=fields)
    if draw(st.booleans()):  # a well-formed header of x, y, z with too few or non-finite points
        msg = to_pointcloud2(np.array(draw(st.lists(st.tuples(*[st.floats(allow_nan=True, width=32)] * 3),
                                                    max_size=20)), dtype=np.float32).reshape(-1, 3))
    else:
        msg.data = array.array('B', draw(st.binary(max_size=300)))
    msg.header.frame_id = draw(st.text(st.characters(blacklist_categories=('Cs',)), max_size=8))
    return msg


def test_fuzzed_messages_never_stop_the_node_and_good_scans_still_get_answers(ros_domain_env, tmp_path):
    weights = random_weights(tmp_path)
    probe = Probe(ros_domain_env)
    probe.subscribe(Odometry, '/register_node/odometry')
    probe.subscribe(DiagnosticArray, '/diagnostics')
    publisher = probe.node.create_publisher(PointCloud2, '/points', input_qos('reliable', depth=1000))
    node = NodeProcess(ros_domain_env, {'network.weights': str(weights), 'network.device': 'cpu',
                                        'qos_reliability': 'reliable', 'qos_depth': 1000, 'queue_size': 1000,
                                        'diagnostics_period': 0.5}, tmp_path / 'node.log')
    sent = []
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        probe.wait_for(lambda: publisher.get_subscription_count() > 0, 30, 'the node to subscribe')

        @settings(max_examples=1000, deadline=None, database=None, derandomize=True)
        @given(bad_clouds(), st.integers(0, 9))
        def publish(msg, backwards):
            msg.header.stamp.sec = 0 if backwards == 0 else 1 + len(sent) // 20  # now and then a step back
            publisher.publish(msg)
            sent.append(msg)
        publish()
        assert len(sent) >= 1000
        probe.wait_for(lambda: probe.latest_diagnostics().get('received') == str(len(sent)), 60, 'all received')
        probe.wait_for(lambda: probe.latest_diagnostics().get('queue') == '0', 30, 'the queue to empty')
        assert node.proc.poll() is None
        values = probe.latest_diagnostics()
        assert values['rejected'] == str(len(sent)) and values['processed'] == '0', values
        assert int(values['rejected_time_backwards']) > 0 and int(values['rejected_truncated']) > 0
        assert int(values['rejected_missing_field']) > 0 and int(values['rejected_too_few_points']) > 0
        # Each kind was logged once, not once per message.
        assert node.output().count('skipping malformed message (truncated)') == 1

        sim = Simulator(seed=1, sensor='vlp16', frames=2)
        for i, (scan, _) in enumerate(sim.scans()):
            good = to_pointcloud2(scan[:, :3], frame_id='velodyne')
            good.header.stamp.sec = 100 + i
            publisher.publish(good)
        probe.wait_for(lambda: len(probe.messages('/register_node/odometry')) == 2, 60, 'odometry of good scans')
        assert [m.header.stamp.sec for m in probe.messages('/register_node/odometry')] == [100, 101]
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()


def test_a_scan_from_elsewhere_is_flagged_per_scan_and_the_node_re_anchors(ros_domain_env, tmp_path):
    """A cloud of another place in the middle of a drive: its ~/step_status is ERROR (a fallback), the next scan's
    WARN (re-anchored globally on the keyframes) and its pose back on the drive, also on /tf; ~/relocalize makes the
    next scan register globally; /diagnostics counts both."""
    sim = Simulator(seed=5, sensor='hdl32', frames=6)
    clouds = [scan[:, :3] for scan, _ in sim.scans()] + [Simulator(seed=77, sensor='hdl32', frames=1).scan(0)[:, :3]]
    order = [0, 1, 2, 6, 3]            # scan 6 is the other place
    probe = Probe(ros_domain_env)
    for msg_type, topic in ((Odometry, '/register_node/odometry'), (DiagnosticArray, '/register_node/step_status'),
                            (DiagnosticArray, '/diagnostics'), (TFMessage, '/tf')):
        probe.subscribe(msg_type, topic)
    node = NodeProcess(ros_domain_env, {'network.device': 'cpu', 'qos_reliability': 'reliable', 'queue_size': 100,
                                        'diagnostics_period': 0.5}, tmp_path / 'node.log')
    try:
        node.wait_for_line('ready:')
        probe.wait_connected()
        play_in_order(ros_domain_env, tmp_path, clouds, order, 'glitch')
        probe.wait_for(lambda: len(probe.messages('/register_node/step_status')) >= 5, 120, 'step status')
        levels = [m.status[0].level for m in probe.messages('/register_node/step_status')]
        assert levels == [b'\x00', b'\x00', b'\x00', b'\x02', b'\x01'] or levels == [0, 0, 0, 2, 1], levels
        last = pose_of(probe.messages('/register_node/odometry')[4].pose.pose)
        assert np.linalg.norm(last[:3, 3] - sim.poses[3][:3, 3]) < 0.3
        # /tf carries odom -> the cloud's frame, the odometry's pose (tf2_msgs built by scripts/build_interfaces.sh)
        probe.wait_for(lambda: len(probe.messages('/tf')) >= 5, 10, '/tf')
        tf = probe.messages('/tf')[4].transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ('odom', 'velodyne')
        np.testing.assert_allclose(pose_of(tf.transform), last, atol=1e-6)
        assert probe.call(Trigger, '/register_node/relocalize').success
        run_player(ros_domain_env, tmp_path, clouds,
                   [dict(cloud=4, topic='/points', stamp=T0 + 0.5, frame='velodyne', at=0.0)], 'after', 'reliable')
        probe.wait_for(lambda: probe.latest_diagnostics().get('processed') == '6', 60, 'diagnostics')
        values = probe.latest_diagnostics()
        assert values['recovered_global'] == '2' and values['relocalize_requests'] == '1', values
        assert values['fallbacks'] == '1' and values['failures'] == '1'
    finally:
        assert node.stop() == 0, node.output()[-3000:]
        probe.close()
