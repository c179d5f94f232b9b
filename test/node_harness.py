"""Test harness for register_node: the node and a cloud player as subprocesses, a probe node in the test process.

Large clouds travel between the player and the node, both started with the shipped Fast DDS profile; the probe only
exchanges small messages (odometry, transforms, diagnostics, services), so it works with whatever transports the
pytest process already has.

`python test/node_harness.py play FILE.npz` publishes the messages of a file written by `write_playlist`.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / 'config' / 'fastdds_large_data.xml'
INSTALLED = Path(sys.executable).parent / 'register_node'


def node_command():
    """The installed console script (pip/colcon), else the module."""
    return [str(INSTALLED)] if INSTALLED.exists() else [sys.executable, '-m', 'ptt_ros.ros.node']


def random_weights(folder, seed=0):
    """An untrained CPU-profile network saved as a weights file (with its card) in `folder`: real inference whose
    results the quality gates reject, which exercises the fallback paths."""
    import torch

    from ptt_ros.model import PointTreeTransformer, PTTConfig
    from ptt_ros.weights import save_weights

    path = Path(folder) / 'untrained_cpu.pt'
    if not path.exists():
        torch.manual_seed(seed)
        save_weights(PointTreeTransformer(PTTConfig.cpu()), path)
    return path


def shipped_weights():
    """The default weights file, or skip the test while none is shipped."""
    import pytest

    from ptt_ros.weights import default_weights_path

    path = default_weights_path()
    if not path.is_file():
        if os.environ.get('CI'):
            pytest.fail(f'no shipped weights ({path}) in CI')
        pytest.skip(f'no shipped weights yet ({path})')
    return path


def shipped_or_untrained(folder):
    """The default weights file when shipped, else an untrained network (`random_weights`): the node's pipeline is
    then carried by the constant-velocity prior and GICP, which the Registrar weighs against the network."""
    from ptt_ros.weights import default_weights_path

    path = default_weights_path()
    return path if path.is_file() else random_weights(folder)


def large_data_env(env):
    env = dict(env)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def ros_args(parameters):
    args = ['--ros-args']
    for name, value in parameters.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        args += ['-p', f'{name}:={text}']
    return args


class NodeProcess:
    """register_node in a subprocess; output goes to a log file read by `wait_for_line` and `output`."""

    def __init__(self, env, parameters, log_path):
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(node_command() + ros_args(parameters), env=large_data_env(env),
                                     stdout=self._log, stderr=subprocess.STDOUT, cwd=ROOT)

    def output(self):
        return self.log_path.read_text(errors='replace')

    def wait_for_line(self, text, timeout=90.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.proc.poll() is not None:
                raise AssertionError(f'register_node exited with {self.proc.returncode}:\n{self.output()[-3000:]}')
            time.sleep(0.1)
        raise AssertionError(f'no {text!r} from register_node within {timeout} s:\n{self.output()[-3000:]}')

    def stop(self, timeout=20.0):
        """SIGINT, then the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


def write_playlist(path, clouds, schedule):
    """Write what `play` publishes. clouds: list of (N, 3) arrays; schedule: list of dicts with keys cloud (index),
    topic, stamp (s), frame, at (s after the start)."""
    offsets = np.cumsum([0] + [len(c) for c in clouds])
    np.savez(path, points=np.concatenate(clouds).astype(np.float32), offsets=offsets,
             cloud=np.array([s['cloud'] for s in schedule]), topic=np.array([s['topic'] for s in schedule]),
             stamp=np.array([s['stamp'] for s in schedule], dtype=np.float64),
             frame=np.array([s['frame'] for s in schedule]), at=np.array([s['at'] for s in schedule]))


def start_player(env, playlist, log_path, reliability='best_effort'):
    """`play` in a subprocess with the large-data profile; returns the Popen (stdout in log_path)."""
    log = open(log_path, 'wb')
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), 'play', str(playlist), reliability],
                            env=large_data_env(env), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)


def play(playlist, reliability):
    """Publish every scheduled cloud on time once each topic has a subscriber (the player process)."""
    import rclpy
    from rclpy.node import Node

    from ptt_ros.ros.pointcloud import to_pointcloud2
    from ptt_ros.ros.qos import input_qos
    from sensor_msgs.msg import PointCloud2

    data = np.load(playlist)
    points, offsets = data['points'], data['offsets']
    rclpy.init()
    node = Node('cloud_player')
    publishers = {str(t): node.create_publisher(PointCloud2, str(t), input_qos(reliability, depth=10))
                  for t in sorted(set(data['topic']))}
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() == 0 for p in publishers.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    messages = {}
    start = time.monotonic()
    for index, topic, stamp, frame, at in zip(data['cloud'], data['topic'], data['stamp'], data['frame'], data['at']):
        key = (int(index), str(frame))
        if key not in messages:
            messages[key] = to_pointcloud2(points[offsets[index]:offsets[index + 1]], frame_id=str(frame))
        msg = messages[key]
        msg.header.stamp.sec = int(np.floor(stamp))
        msg.header.stamp.nanosec = int(round((stamp - np.floor(stamp)) * 1e9)) % 1_000_000_000
        time.sleep(max(0.0, start + float(at) - time.monotonic()))
        publishers[str(topic)].publish(msg)
    print(f'sent {len(data["cloud"])} in {time.monotonic() - start:.2f} s', flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()


class Probe:
    """A node in the test process, in its own context on the test's domain, spinning in a thread."""

    def __init__(self, env, name='probe'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received = {}
        self.subscriptions = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us
                if self.context.ok():
                    raise
                return

    def subscribe(self, msg_type, topic, qos=10):
        self.received[topic] = []

        def keep(msg, topic=topic):
            with self._lock:
                self.received[topic].append((time.monotonic(), msg))
        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, keep, qos)

    def wait_connected(self, timeout=60.0):
        """Until every subscribed topic has matched a publisher: messages sent before discovery completes are
        lost (volatile durability), and discovery between processes took several seconds on a busy machine."""
        self.wait_for(lambda: all(sub.get_publisher_count() > 0 for sub in self.subscriptions.values()),
                      timeout, 'publishers of every subscribed topic')

    def messages(self, topic):
        with self._lock:
            return [m for _, m in self.received[topic]]

    def wait_for(self, predicate, timeout, what='condition'):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        diagnostics = self.latest_diagnostics() if '/diagnostics' in self.received else 'not subscribed'
        counts = {topic: len(messages) for topic, messages in self.received.items()}
        raise AssertionError(f'timed out after {timeout} s waiting for {what}; messages {counts}; last register_node '
                             f'diagnostics {diagnostics}')

    def latest_diagnostics(self):
        """{key: value} of the newest register_node status on /diagnostics, or {}."""
        for array in reversed(self.messages('/diagnostics')):
            for status in array.status:
                if status.name.startswith('register_node'):
                    return {kv.key: kv.value for kv in status.values}
        return {}

    def call(self, srv_type, name, timeout=10.0):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f'no service {name}'
        future = client.call_async(srv_type.Request())
        self.wait_for(future.done, timeout, f'{name} response')
        return future.result()

    def close(self):
        self.context.try_shutdown()
        self._thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()


if __name__ == '__main__':
    if len(sys.argv) != 4 or sys.argv[1] != 'play':
        sys.exit('usage: node_harness.py play PLAYLIST.npz best_effort|reliable')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    play(sys.argv[2], sys.argv[3])
