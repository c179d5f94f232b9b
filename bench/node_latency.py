"""register_node end to end (PointCloud2 published -> Odometry received) on a real recording or a simulated drive.

Runs the installed node in a subprocess (PTT alone, then PTT + GICP; --gicp-only: the second) with the shipped
Fast DDS large-data profile and the node's queue_size (--queue-size; 1: the newest scan wins), publishing the scans at
their recorded rate; then KISS-ICP on the same scans in this process. Reports per method: scans answered, latency
median and p95, peak RSS (the node and its preparation process), steps registered against the reference (RRE < 5
deg, RTE < 2 m into each answered scan from the last one not flagged), flagged (~/step_status: fallback or
unanchored), silent wrong ones (neither) and re-anchors after fallback scans not marked 'recovered', ATE after
rigid alignment and end-point drift (% of the path).

Real recordings (--input: a KITTI folder or a bag from `ptt bag from-kitti`; the reference is its poses):
  --keep-every K    every K-th scan only (a driver dropping frames, keyframe-only recordings)
  --drop-bursts     random bursts of 1-20 consecutive scans lost
  --jump N          N seeded runs: 10 scans, then 10 from a point 20-50 m further along (a relocation, a stall);
                    reports after how many scans the pose is right again (relative to the last scan before),
                    against the reference across the jump refined by GICP where forward and backward agree
                    (a chain drifts over tens of metres: lidar128_drive's is about 8 % short)
Without --input: a simulated drive (--sensor, --frames, --seed) against the simulator's poses.
Targets on 2 CPU threads: PTT + GICP median <= 100 ms, p95 <= 150 ms, >= 99 % of scans answered, RSS <= 2 GB.

    .venv/bin/python bench/node_latency.py --input ../shared/data/real/hdl64_city --gicp-only --keep-every 5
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
from ptt_ros.ros.params import NodeSettings  # noqa: E402
from ptt_ros.ros.pointcloud import to_pointcloud2  # noqa: E402
from ptt_ros.ros.qos import input_qos, output_qos  # noqa: E402
from bench_args import run_bench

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


def run_node(label, parameters, messages, offsets, log_dir, on_started=None):
    """Publish `messages`, message k at offsets[k] s after the start, to a fresh register_node. Returns its
    figures (with `latency_ms`: per message, None when unanswered) and, per message, the published pose (4, 4) or
    None and its ~/step_status message ('' where none). on_started(pid), optional: called once the node is ready."""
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
    status = {}

    def on_step(array):
        status[array.header.stamp.sec * 10**9 + array.header.stamp.nanosec] = array.status[0].message
    node.create_subscription(DiagnosticArray, '/register_node/step_status', on_step, output_qos())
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
        if on_started is not None:
            on_started(proc.pid)
        start = time.monotonic()
        for i, msg in enumerate(messages):
            time.sleep(max(0.0, start + offsets[i] - time.monotonic()))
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
    return dict(method=label, scans=len(keys), answered=len(latencies), drops=len(keys) - len(latencies),
                median_ms=float(np.median(latencies)) if len(latencies) else float('nan'),
                p95_ms=float(np.percentile(latencies, 95)) if len(latencies) else float('nan'),
                peak_rss_mb=rss, node_received=int(diagnostics.get('received', -1)),
                node_dropped=int(diagnostics.get('dropped', -1)),
                node_internal_median_ms=float(diagnostics.get('latency_ms_median') or 'nan'),
                stages_ms={k[len('stage_ms_'):]: float(v) for k, v in diagnostics.items() if k.startswith('stage_ms_')},
                counters={k: int(v) for k, v in diagnostics.items() if v.isdigit()}, log=str(log_path),
                exit_code=proc.returncode,
                latency_ms=[1e3 * (answered[k][0] - published[k]) if k in answered else None for k in keys]), \
        [pose_of(answered[k][1].pose.pose) if k in answered else None for k in keys], \
        [status.get(k, '') for k in keys]


def run_kiss_icp(scans, max_range):
    """KISS-ICP on the same scans in this process: its figures and poses (it never flags a step)."""
    import resource

    from ptt_ros.evaluation.methods import KissIcpMethod

    method = KissIcpMethod(max_range=max_range)
    pose, poses, times = np.eye(4), [], []
    for scan in scans:
        step = method.step(scan)
        pose = pose @ step.relative
        poses.append(pose.copy())
        times.append(step.latency_ms)
    times = np.array(times[1:])  # the first scan only fills the map
    return dict(method='KISS-ICP (in process)', scans=len(scans), answered=len(scans), drops=0,
                median_ms=float(np.median(times)), p95_ms=float(np.percentile(times, 95)),
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024), poses, [''] * len(scans)


def to_messages(scans, stamps):
    messages = []
    for scan, stamp in zip(scans, stamps):
        msg = to_pointcloud2(scan[:, :3], frame_id='velodyne', intensity=scan[:, 3] if scan.shape[1] > 3 else None)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + int(stamp), int(round((stamp % 1) * 1e9))
        messages.append(msg)
    return messages


def selections(args, stamps, reference):
    """[(name, indices into the recording, jump position or None)] of the cases asked for."""
    import recording_replay as rr
    from ptt_ros.evaluation.odometry import path_distances
    n = len(stamps)
    if args.jump:
        distances = path_distances(reference)
        return [(f'jump seed {s}', *j) for s, j in enumerate(rr.seeded_jumps(distances, args.jump))]
    if args.drop_bursts:
        return [(f'drop bursts seed {args.seed}', rr.drop_bursts(n, np.random.default_rng(args.seed)), None)]
    return [(f'keep every {args.keep_every}', rr.keep_every(n, args.keep_every), None)]


def recording_rows(args, common, log_dir):
    """The cases of a real recording (--input): each through the node and KISS-ICP, scored against its reference."""
    import recording_replay as rr
    scans, stamps, reference = rr.load_recording(args.input, args.reference)
    max_range = float(max(np.linalg.norm(s[:, :3], axis=1).max() for s in scans[:5]))
    cases = []
    for name, indices, at in selections(args, stamps, reference):
        picked, ref = [scans[i] for i in indices], reference[indices]
        offsets = (stamps[indices] - stamps[indices[0]]) / args.speed
        jump_reference = None
        if at is not None:                # a jump: the recording goes on right away, as after a relocation
            offsets[at:] -= offsets[at] - offsets[at - 1] - (offsets[1] - offsets[0])
            ref, jump_reference = rr.refined_jump(picked, ref, at)
            print(f'{name}: the reference across the jump ' + (
                f'refined by GICP, {jump_reference["chain_rte_m"]:.2f} m from the chain' if jump_reference['refined']
                else 'chained: its GICP refinement disagreed with itself'), flush=True)
        runs = [run_node(label, {**common, 'refine.method': refine}, to_messages(picked, stamps[indices]), offsets,
                         log_dir) for label, refine in args.methods]
        runs.append(run_kiss_icp(picked, max_range))
        for row, poses, status in runs:
            row.pop('latency_ms', None)
            row.update(case=name, steps=rr.step_scores(poses, ref, status), trajectory=rr.trajectory_scores(poses, ref))
            if at is not None:
                row['jump'] = rr.jump_recovery(poses, ref, status, at)
                row['jump_reference'] = jump_reference
            cases.append(row)
            print_row(row)
    return cases


def print_row(r):
    steps, traj = r.get('steps', {}), r.get('trajectory', {})
    f = lambda v, p=2: '-' if v is None else f'{v:.{p}f}'  # noqa: E731
    print(f'{r.get("case", ""):<20} {r["method"]:24} {r["scans"]:5d} {r["answered"]:8d} {r["median_ms"]:9.1f} '
          f'{r["p95_ms"]:8.1f} {r["peak_rss_mb"]:8.0f} {steps.get("registered", 0):>4}/{steps.get("steps", 0):<4} '
          f'{steps.get("flagged", 0):>4} {steps.get("silent_wrong", 0):>5} {f(traj.get("ate_m"), 3):>7} '
          f'{f(traj.get("end_drift_pct")):>7} {r.get("jump", {}).get("recovered_after", "")!s:>5}', flush=True)
    if steps.get('unmarked_reanchors'):
        print(f"  re-anchored after fallback scans without 'recovered': scans {steps['unmarked_reanchors']}", flush=True)


HEADER = (f'{"case":<20} {"method":24} {"scans":>5} {"answered":>8} {"median ms":>9} {"p95 ms":>8} {"RSS MB":>8} '
          f'{"reg/steps":>9} {"flag":>4} {"wrong":>5} {"ATE m":>7} {"drift%":>7} {"jump":>5}')


def sim_rows(args, common, log_dir):
    """The simulated drive: the node and KISS-ICP, scored against the simulator's poses."""
    import recording_replay as rr
    sim = Simulator(seed=args.seed, sensor=args.sensor, frames=args.frames)
    scans = [scan for scan, _ in sim.scans()]
    rate = args.rate or sim.sensor.rate_hz
    offsets = np.arange(len(scans)) / rate
    runs = [run_node(label, {**common, 'refine.method': refine}, to_messages(scans, sim.times), offsets, log_dir)
            for label, refine in args.methods]
    runs.append(run_kiss_icp(scans, sim.sensor.max_range))
    rows = []
    for row, poses, status in runs:
        row.pop('latency_ms', None)
        row.update(case=f'sim {args.sensor}', steps=rr.step_scores(poses, sim.poses, status),
                   trajectory=rr.trajectory_scores(poses, sim.poses))
        rows.append(row)
        print_row(row)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--input', default=None, help='a real recording (KITTI folder or bag) instead of the sim')
    parser.add_argument('--reference', default=None, help='its reference poses (trajectory file; default: its own)')
    parser.add_argument('--keep-every', type=int, default=1, help='--input: publish every K-th scan only')
    parser.add_argument('--drop-bursts', action='store_true', help='--input: lose random bursts of 1-20 scans')
    parser.add_argument('--jump', type=int, default=0, metavar='N',
                        help='--input: N runs, each 10 scans, then 10 from a point 20-50 m further along')
    parser.add_argument('--speed', type=float, default=1.0, help='--input: replay speed (1: the recorded rate)')
    parser.add_argument('--frames', type=int, default=100)
    parser.add_argument('--sensor', default='hdl64')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--gicp-only', action='store_true', help='only PTT + GICP (not PTT alone)')
    parser.add_argument('--weights', default='', help="weights file ('' = the shipped default)")
    parser.add_argument('--device', default='cpu')
    parser.add_argument('--no-pipeline', dest='pipeline', action='store_false',
                        help="the node's pipeline parameter off (both stages on one thread)")
    parser.add_argument('--no-prepare-process', dest='prepare_process', action='store_false',
                        help="the node's prepare_process parameter off (the pipeline's first stage on a thread)")
    parser.add_argument('--threads', type=int, default=1, help="the node's threads parameter (torch)")
    parser.add_argument('--gicp-threads', type=int, default=2,
                        help="the node's network.threads and refine.threads parameters")
    parser.add_argument('--rate', type=float, default=0.0,
                        help="simulated drive: publishing rate (Hz); 0: the sensor's (10 Hz)")
    parser.add_argument('--json', default=None, help='write the results to this JSON file')
    parser.add_argument('--queue-size', type=int, default=NodeSettings().queue_size,
                        help="the node's queue_size parameter (default: the node's)")
    parser.add_argument('--log-dir', default='/tmp/node_latency', help='where the node logs go')
    parser.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                        help="another node parameter (a registrar setting by its nested name), repeatable")
    args = parser.parse_args()
    args.methods = [('PTT + GICP', 'gicp')] if args.gicp_only else [('PTT', 'none'), ('PTT + GICP', 'gicp')]
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    common = {'network.weights': args.weights or '""', 'network.device': args.device,
              'queue_size': args.queue_size,
              'input_topic': '/points', 'diagnostics_period': 0.2, 'threads': args.threads,
              'network.threads': args.gicp_threads, 'refine.threads': args.gicp_threads,
              'pipeline': 'true' if args.pipeline else 'false',
              'prepare_process': 'true' if args.prepare_process else 'false'}
    for item in args.param:
        name, equals, value = item.partition('=')
        if not (name and equals):
            parser.error(f'--param {item!r}: expected NAME=VALUE')
        common[name] = value
    print(HEADER)
    rows = recording_rows(args, common, log_dir) if args.input else sim_rows(args, common, log_dir)
    gicp = [r for r in rows if r['method'] == 'PTT + GICP']
    checks = {f'PTT + GICP median <= {TARGET_MEDIAN_MS:.0f} ms': all(r['median_ms'] <= TARGET_MEDIAN_MS for r in gicp),
              'PTT + GICP p95 <= 150 ms': all(r['p95_ms'] <= 150.0 for r in gicp),
              'PTT + GICP answers >= 99 % of scans': all(r['answered'] >= 0.99 * r['scans'] for r in gicp),
              f'peak RSS <= {TARGET_RSS_MB:.0f} MB': all(r['peak_rss_mb'] <= TARGET_RSS_MB for r in gicp)}
    for name, ok in checks.items():
        print(f'target {name}: {"met" if ok else "NOT met"}')
    print(f'load average after the run: {os.getloadavg()[0]:.2f} (2 cores shared with other work inflate times)')
    if args.json:
        Path(args.json).write_text(json.dumps(dict(args={k: v for k, v in vars(args).items()}, rows=rows,
                                                   targets=checks, load_average=os.getloadavg()[0]), indent=2))
        print(f'wrote {args.json}')


if __name__ == '__main__':
    run_bench(main)
