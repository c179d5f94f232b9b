"""register_node end-to-end latency (PointCloud2 published -> Odometry received) on a simulated drive at 10 Hz.

Runs the installed node twice in a subprocess (PTT alone, then PTT + GICP) with the shipped Fast DDS large-data
profile and the real-time queue (queue_size 1: the newest scan wins), publishing a simulated HDL-64E drive (about
120k points a scan) at the sensor rate; then times KISS-ICP on the same scans in this process. Reports per-scan
median and p95, drops, the node's peak RSS, and the final position drift against the simulator's ground truth.
Targets on 2 CPU threads: PTT + GICP median <= 100 ms with no drops, peak RSS <= 2 GB.

Usage: .venv/bin/python bench/node_latency.py [--frames 100] [--sensor hdl64] [--seed 1] [--weights PATH]
       [--device cpu] [--threads 1] [--gicp-threads 2] [--no-pipeline] [--rate HZ] [--json PATH]
"""
import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / 'config' / 'fastdds_large_data.xml'
# Both sides of the large-cloud link need the profile; set it before rclpy starts in this process.
os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(10, 200)))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from ptt_ros.data.sim import Simulator  # noqa: E402
from ptt_ros.ros.pointcloud import to_pointcloud2  # noqa: E402
from ptt_ros.ros.qos import input_qos, output_qos  # noqa: E402

TARGET_MEDIAN_MS, TARGET_RSS_MB = 100.0, 2048.0


def node_command():
    """colcon install, else the venv's console script, else the module."""
    for candidate in (ROOT / 'install' / 'ptt_ros' / 'lib' / 'ptt_ros' / 'register_node',
                      Path(sys.executable).parent / 'register_node'):
        if candidate.exists():
            return [str(candidate)]
    return [sys.executable, '-m', 'ptt_ros.ros.node']


def peak_rss_mb(pid):
    """VmHWM of a live process plus those of its children (the node's preparation process), MB."""
    total = float('nan')
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            total = int(line.split()[1]) / 1024
    for task in Path(f'/proc/{pid}/task').iterdir():
        for child in (task / 'children').read_text().split():
            total += peak_rss_mb(int(child))
    return total


def drift_percent(final_pose, truth_final, truth_poses):
    path = np.linalg.norm(np.diff(truth_poses[:, :3, 3], axis=0), axis=1).sum()
    return 100.0 * np.linalg.norm(final_pose[:3, 3] - truth_final[:3, 3]) / max(path, 1e-9)


def pose_of(pose):
    from scipy.spatial.transform import Rotation
    matrix = np.eye(4)
    q = pose.orientation
    matrix[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    matrix[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return matrix


def worker_idle(values, sent):
    """The node's diagnostics say every scan sent arrived and was processed, dropped or rejected."""
    try:
        done = int(values['processed']) + int(values['dropped']) + int(values['rejected'])
        return int(values['received']) == sent and done == sent and values['queue'] == '0'
    except KeyError:
        return False


def run_node(label, parameters, messages, rate, sim, log_dir):
    """Publish `messages` at `rate` to a fresh register_node; per-scan latencies and counters."""
    args = ['--ros-args'] + [a for name, value in parameters.items() for a in ('-p', f'{name}:={value}')]
    log_path = log_dir / f'node_{label.replace(" ", "").replace("+", "_")}.log'
    with open(log_path, 'wb') as log:
        proc = subprocess.Popen(node_command() + args, stdout=log, stderr=subprocess.STDOUT,
                                env=dict(os.environ, PYTHONUNBUFFERED='1'))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('node_latency_bench', context=context)
    published, answered, diagnostics = {}, {}, {}
    lock = threading.Lock()

    def on_diagnostics(array):
        for status in array.status:
            if status.name.startswith('register_node'):
                diagnostics.update({kv.key: kv.value for kv in status.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, output_qos())

    def on_odometry(msg):
        with lock:
            answered[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = (time.monotonic(), msg)
    node.create_subscription(Odometry, '/register_node/odometry', on_odometry, output_qos())
    publisher = node.create_publisher(PointCloud2, '/points', input_qos('best_effort', depth=5))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=lambda: executor.spin(), daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 180
        while 'ready:' not in log_path.read_text(errors='replace'):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f'register_node did not start:\n{log_path.read_text()[-2000:]}')
            time.sleep(0.2)
        while publisher.get_subscription_count() == 0 or node.count_publishers('/register_node/odometry') == 0:
            time.sleep(0.05)
        time.sleep(1.0)
        start = time.monotonic()
        for i, msg in enumerate(messages):
            time.sleep(max(0.0, start + i / rate - time.monotonic()))
            key = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            published[key] = time.monotonic()
            publisher.publish(msg)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not worker_idle(diagnostics, len(messages)):
            time.sleep(0.2)
        rss = peak_rss_mb(proc.pid)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        executor.shutdown()
        context.try_shutdown()
    keys = sorted(published)
    latencies = np.array([1e3 * (answered[k][0] - published[k]) for k in keys if k in answered])
    final = max(answered) if answered else None
    drift = float('nan')
    if final is not None:
        index = keys.index(final)
        drift = drift_percent(pose_of(answered[final][1].pose.pose), sim.poses[index], sim.poses[:index + 1])
    return dict(method=label, scans=len(keys), answered=len(latencies), drops=len(keys) - len(latencies),
                median_ms=float(np.median(latencies)) if len(latencies) else float('nan'),
                p95_ms=float(np.percentile(latencies, 95)) if len(latencies) else float('nan'),
                peak_rss_mb=rss, drift_percent=drift, node_received=int(diagnostics.get('received', -1)),
                node_dropped=int(diagnostics.get('dropped', -1)),
                node_internal_median_ms=float(diagnostics.get('latency_ms_median') or 'nan'),
                stages_ms={k[len('stage_ms_'):]: float(v) for k, v in diagnostics.items() if k.startswith('stage_ms_')},
                log=str(log_path))


def run_kiss_icp(scans, sim):
    import resource

    from ptt_ros.evaluation.methods import KissIcpMethod

    method = KissIcpMethod(max_range=sim.sensor.max_range)
    pose, times = np.eye(4), []
    for scan in scans:
        step = method.step(scan)
        pose = pose @ step.relative
        times.append(step.latency_ms)
    times = np.array(times[1:])  # the first scan only fills the map
    return dict(method='KISS-ICP (in process)', scans=len(scans), answered=len(scans), drops=0,
                median_ms=float(np.median(times)), p95_ms=float(np.percentile(times, 95)),
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                drift_percent=drift_percent(pose, sim.poses[len(scans) - 1], sim.poses[:len(scans)]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=100)
    parser.add_argument('--sensor', default='hdl64')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--weights', default='', help="weights file ('' = the shipped default)")
    parser.add_argument('--device', default='cpu')
    parser.add_argument('--no-pipeline', dest='pipeline', action='store_false',
                        help="the node's pipeline parameter off (both stages on one thread)")
    parser.add_argument('--no-prepare-process', dest='prepare_process', action='store_false',
                        help="the node's prepare_process parameter off (the pipeline's first stage on a thread)")
    parser.add_argument('--threads', type=int, default=1, help="the node's threads parameter (torch)")
    parser.add_argument('--gicp-threads', type=int, default=2, help="the node's network.threads and refine.threads parameters")
    parser.add_argument('--rate', type=float, default=0.0,
                        help="publishing rate (Hz); 0: the sensor's (10 Hz). Slower rates show the per-scan cost "
                             "without one scan's work overlapping the next's")
    parser.add_argument('--json', default=None, help='write the results to this JSON file')
    parser.add_argument('--log-dir', default='/tmp/node_latency', help='where the node logs go')
    args = parser.parse_args()
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    sim = Simulator(seed=args.seed, sensor=args.sensor, frames=args.frames)
    scans = [scan for scan, _ in sim.scans()]
    messages = []
    for scan, stamp in zip(scans, sim.times):
        msg = to_pointcloud2(scan[:, :3], frame_id='velodyne', intensity=scan[:, 3])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + int(stamp), int(round((stamp % 1) * 1e9))
        messages.append(msg)
    points = np.mean([len(s) for s in scans])
    print(f'simulated {args.frames} {args.sensor} scans ({points:.0f} points, {len(messages[0].data) / 1e6:.1f} MB '
          f'each) in {time.perf_counter() - t0:.1f} s; load average {os.getloadavg()[0]:.2f}', flush=True)

    rate = args.rate or sim.sensor.rate_hz
    common = {'network.weights': args.weights or '""', 'network.device': args.device, 'queue_size': 1,
              'input_topic': '/points', 'diagnostics_period': 0.2, 'threads': args.threads,
              'network.threads': args.gicp_threads, 'refine.threads': args.gicp_threads,
              'pipeline': 'true' if args.pipeline else 'false',
              'prepare_process': 'true' if args.prepare_process else 'false'}
    rows = [run_node(label, {**common, 'refine.method': refine}, messages, rate, sim, log_dir)
            for label, refine in (('PTT', 'none'), ('PTT + GICP', 'gicp'))]
    rows.append(run_kiss_icp(scans, sim))

    print(f'\n{"method":24} {"scans":>5} {"answered":>8} {"drops":>5} {"median ms":>9} {"p95 ms":>8} '
          f'{"peak RSS MB":>11} {"drift %":>7}')
    for r in rows:
        print(f'{r["method"]:24} {r["scans"]:5d} {r["answered"]:8d} {r["drops"]:5d} {r["median_ms"]:9.1f} '
              f'{r["p95_ms"]:8.1f} {r["peak_rss_mb"]:11.0f} {r["drift_percent"]:7.2f}')
    gicp = rows[1]
    checks = {f'PTT + GICP median <= {TARGET_MEDIAN_MS:.0f} ms': gicp['median_ms'] <= TARGET_MEDIAN_MS,
              'PTT + GICP no drops': gicp['drops'] == 0,
              f'peak RSS <= {TARGET_RSS_MB:.0f} MB': max(r['peak_rss_mb'] for r in rows[:2]) <= TARGET_RSS_MB}
    for r in rows[:2]:
        stages = ', '.join(f'{k} {v:.0f}' for k, v in r['stages_ms'].items() if not k.startswith('target_'))
        print(f'{r["method"]}: in-node median {r["node_internal_median_ms"]:.0f} ms (callback to publish); median '
              f'stages ms (last 100 scans): {stages}')
    for name, ok in checks.items():
        print(f'target {name}: {"met" if ok else "NOT met"}')
    print(f'load average after the run: {os.getloadavg()[0]:.2f} (2 cores shared with other work inflate times)')
    if args.json:
        Path(args.json).write_text(json.dumps(dict(sensor=args.sensor, frames=args.frames, seed=args.seed,
                                                   threads=args.threads, gicp_threads=args.gicp_threads,
                                                   pipeline=args.pipeline, prepare_process=args.prepare_process,
                                                   points_per_scan=float(points), rate_hz=rate, rows=rows,
                                                   targets=checks, load_average=os.getloadavg()[0]), indent=2))
        print(f'wrote {args.json}')


if __name__ == '__main__':
    main()
