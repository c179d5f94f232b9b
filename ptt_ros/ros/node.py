"""register_node: LiDAR registration with the Point Tree Transformer as a ROS 2 node.

Modes: `sequence` (odometry from one PointCloud2 topic) and `pair` (each source cloud registered to the target cloud
with the nearest stamp). Publishes ~/transform, ~/odometry (sequence), ~/overlap, /diagnostics and, when tf2_msgs
imports and publish_tf is true, /tf. Callbacks only check and queue; a worker thread converts, registers and
publishes, the newest scan winning when scans arrive faster than they are processed.
"""
import argparse
import os
import sys
import threading
import time
import traceback

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger

from ptt_ros.errors import UserError
from ptt_ros.odometry import ScanOdometry
from ptt_ros.preparation import PreparationError, PreparationProcess
from ptt_ros.ros import params, qos
from ptt_ros.ros.diagnostics import GapCounter, NodeStats, diagnostic_status
from ptt_ros.ros.pairing import PairMatcher
from ptt_ros.ros.pointcloud import MalformedCloud, from_pointcloud2, to_pointcloud2
from ptt_ros.ros.worker import DropOldestQueue

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # not on PyPI: /tf stays off
    TFMessage = None

NODE_NAME = 'register_node'


def stamp_seconds(stamp):
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def declare_parameters(node):
    """Declare every parameter of `params.PARAMETERS` on `node` (read-only, described) and validate the values."""
    values = {}
    for spec in params.PARAMETERS:
        descriptor = ParameterDescriptor(description=spec.description, read_only=True, dynamic_typing=True)
        if spec.choices:
            descriptor.additional_constraints = 'one of ' + ', '.join(spec.choices)
        values[spec.name] = node.declare_parameter(spec.name, spec.default, descriptor).value
    return params.validate(values)


DEGENERATE_SIGMA = 2.0   # m: standard deviation of a step along the weak direction of a degenerate target


def covariance(confidence, fallback, scale=1.0, weak=None):
    """Row-major 6x6 (x, y, z, rot x, rot y, rot z) covariance of one registration step.

    Standard deviations grow from 1 cm / 0.06 deg at confidence 1 to 0.5 m / 3 deg at confidence 0; a fallback
    step counts as confidence 0. weak, optional (3,) unit vector in the covariance's frame: the registration could
    not observe a shift along it (RegistrationResult.degenerate), which adds DEGENERATE_SIGMA along it, so that a
    fusing filter takes that axis from its other sources. `scale` multiplies the variances (1 / dt^2 for twists).
    """
    c = 0.0 if fallback else float(np.clip(confidence, 0.0, 1.0))
    sigma_t, sigma_r = 0.01 + 0.49 * (1.0 - c), 0.001 + 0.05 * (1.0 - c)
    matrix = np.diag(np.array([sigma_t] * 3 + [sigma_r] * 3) ** 2)
    if weak is not None:
        u = np.asarray(weak, dtype=np.float64)
        matrix[:3, :3] += DEGENERATE_SIGMA ** 2 * np.outer(u, u) / max(float(u @ u), 1e-12)
    return (matrix * scale).reshape(-1).tolist()


def set_pose(position, orientation, transform):
    """Write a (4, 4) rigid transform into a geometry_msgs Point/Vector3 and Quaternion."""
    position.x, position.y, position.z = (float(v) for v in transform[:3, 3])
    orientation.x, orientation.y, orientation.z, orientation.w = (
        float(v) for v in Rotation.from_matrix(transform[:3, :3]).as_quat())


class RegisterNode(Node):
    """See the module docstring; parameters in ptt_ros.ros.params."""

    def __init__(self):
        super().__init__(NODE_NAME)
        self.config = declare_parameters(self)
        self._warn_unknown_parameters()
        import torch
        from ptt_ros import Registrar
        torch.set_num_threads(self.config.threads)
        self.registrar = Registrar.from_pretrained(**self.config.registrar_options())
        cfg = self.config
        self.stats = NodeStats()
        self._previous_snapshot = None
        self._queue = DropOldestQueue(cfg.queue_size)
        self._generation = 0              # bumped by ~/reset; the worker drops work of older generations
        self._last_stamp = {}             # topic -> last accepted stamp (s)
        self._gaps = {}                   # topic -> GapCounter
        self._matcher = PairMatcher(cfg.max_time_diff)
        self._odometry = ScanOdometry(self.registrar, cfg.keyframe_distance, cfg.keyframe_angle)
        self._odometry_lock = threading.Lock()   # held by the second stage while it registers
        self._odometry_generation = 0
        self._previous_step_stamp = None

        out = qos.output_qos()
        self.pub_transform = self.create_publisher(TransformStamped, '~/transform', out)
        self.pub_overlap = self.create_publisher(PointCloud2, '~/overlap', qos.output_qos(depth=2))
        self.pub_odometry = self.create_publisher(Odometry, '~/odometry', out) if cfg.mode == 'sequence' else None
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', out)
        self.pub_tf = None
        if cfg.mode == 'sequence' and cfg.publish_tf:
            if TFMessage is None:
                self.get_logger().info('tf2_msgs is not importable: /tf is not published')
            else:
                self.pub_tf = self.create_publisher(TFMessage, '/tf', qos.output_qos(depth=100))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(cfg.diagnostics_period, self._publish_diagnostics)

        # sequence mode runs two stages on two threads: while one scan is registered, the next is already being
        # prepared (preprocessing, pyramid, backbone), so a scan costs the slower stage, not both
        self._prepared = DropOldestQueue(cfg.queue_size)
        self._preparer = None
        self._stopping = False
        if cfg.mode == 'sequence' and cfg.pipeline and cfg.prepare_process and self.registrar.device.type == 'cpu':
            try:
                self._preparer = PreparationProcess(cfg.registrar_options(), cfg.threads)
            except PreparationError as error:
                self.get_logger().warning(f'{error}; the pipeline prepares scans on a second thread instead')
        stages = [(self._work, self._queue, self._process)]
        if cfg.mode == 'sequence' and cfg.pipeline:
            stages = [(self._work, self._queue, self._prepare_and_hand_on),
                      (self._work, self._prepared, self._process_scan)]
        elif cfg.mode == 'sequence':
            stages = [(self._work, self._queue, self._prepare_and_process_scan)]
        self._workers = [threading.Thread(target=work, args=(queue, handle), name=f'register_node-worker{i}',
                                          daemon=True) for i, (work, queue, handle) in enumerate(stages)]
        for worker in self._workers:
            worker.start()
        topics = [cfg.input_topic] if cfg.mode == 'sequence' else [cfg.source_topic, cfg.target_topic]
        in_qos = qos.input_qos(cfg.qos_reliability, cfg.qos_depth)
        self._subscriptions_by_topic = {}
        for side, topic in zip(('input',) if cfg.mode == 'sequence' else PairMatcher.SIDES, topics):
            self._gaps[topic] = GapCounter()
            events = SubscriptionEventCallbacks(message_lost=self._on_message_lost)
            self._subscriptions_by_topic[topic] = self.create_subscription(
                PointCloud2, topic, lambda msg, s=side, t=topic: self._on_cloud(msg, s, t), in_qos,
                event_callbacks=events)
        self.get_logger().info(
            f'ready: mode {cfg.mode} on {", ".join(self.resolve_topic_name(t) for t in topics)}, device '
            f'{self.registrar.device}, refine {cfg.refine}, qos {cfg.qos_reliability}')

    # ----- callbacks (never block) -----
    def _warn_unknown_parameters(self):
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unknown = sorted(name for name in overrides if not self.has_parameter(name))
        if unknown:
            self.get_logger().warning(f'ignoring unknown parameters: {", ".join(unknown)} '
                                      f'(see register_node --help)')

    def _reject(self, kind, detail):
        """Count a skipped message; log the first one of each kind."""
        if self.stats.reject(kind):
            self.get_logger().warning(f'skipping malformed message ({kind}): {detail}; further ones of this kind '
                                      f'are only counted in /diagnostics')

    def _on_message_lost(self, info):
        self.stats.count('dds_lost', int(info.total_count_change))

    def _on_cloud(self, msg, side, topic):
        received = time.monotonic()
        self.stats.count('received')
        stamp = stamp_seconds(msg.header.stamp)
        last = self._last_stamp.get(topic)
        if last is not None and stamp < last:
            self._reject('time_backwards', f'{topic} stamp {stamp:.6f} is before the previous {last:.6f} '
                                           f'(call ~/reset after a restart of the source)')
            return
        self._last_stamp[topic] = stamp
        self.stats.count('stamp_gaps', self._gaps[topic].add(stamp))
        item = (msg, received, self._generation)
        if self.config.mode == 'pair':
            pair, unmatched = self._matcher.add(side, stamp, item)
            self.stats.count('unmatched', unmatched)
            if pair is None:
                return
            item = (pair, received, self._generation)
        self.stats.count('dropped', self._queue.put(item))

    def _on_reset(self, request, response):
        self._generation += 1
        dropped = self._queue.clear() + self._prepared.clear()
        self._matcher.clear()
        self._last_stamp.clear()
        for gaps in self._gaps.values():
            gaps.reset()
        response.success = True
        response.message = f'reset: buffer, keyframes and pose cleared ({dropped} waiting scans dropped)'
        self.get_logger().info(response.message)
        return response

    def _publish_diagnostics(self):
        values = self.stats.snapshot()
        device = str(self.registrar.device)
        extra = [('mode', self.config.mode), ('device', device), ('refine', self.config.refine),
                 ('queue', str(len(self._queue) + len(self._prepared)))]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diagnostic_status(values, self._previous_snapshot, f'{self.get_name()}: registration',
                                  device, extra)]
        self._previous_snapshot = values
        self.pub_diagnostics.publish(array)

    # ----- worker thread -----
    def _work(self, queue, handle):
        while not queue.closed:
            item = queue.get(timeout=0.2)
            if item is None:
                continue
            try:
                handle(*item)
            except Exception:  # a bug must not stop the node: log it and go on
                if self._stopping or not self.context.ok():  # shutting down: publishers are gone
                    return
                self.stats.count('errors')
                self.get_logger().error('registration failed:\n' + traceback.format_exc())

    def _cloud(self, msg):
        """Finite xyz (N, 3) float32 of `msg`, or None after counting why it was skipped."""
        try:
            cloud = from_pointcloud2(msg)
        except MalformedCloud as error:
            self._reject(error.kind, str(error))
            return None
        if len(cloud.xyz) < self.config.min_points:
            self._reject('too_few_points', f'{len(cloud.xyz)} finite points of {cloud.total}, fewer than '
                                           f'min_points {self.config.min_points}')
            return None
        return cloud.xyz

    def _process(self, payload, received, generation):
        """Pair mode: one matched (source, target) pair."""
        if generation != self._generation:
            return
        self._process_pair(*payload, received)

    def _prepare_scan(self, msg, received, generation):
        """Sequence mode, first stage: the scan's preprocessing and backbone. Returns the second stage's
        arguments, or None when the scan was skipped."""
        if generation != self._generation:
            return None
        start = time.monotonic()
        points = self._cloud(msg)
        if points is None:
            return None
        # where a scan's time goes outside the registrar's own stages (diagnostics stage_ms_node_*)
        node_ms = dict(node_queued=(start - received) * 1e3, node_convert=(time.monotonic() - start) * 1e3)
        early = {}
        on_points = None
        if self._preparer is not None and self.config.refine == 'gicp':
            on_points = lambda xyz: self._early_gicp(xyz, stamp_seconds(msg.header.stamp), early)  # noqa: E731
        try:
            scan = self._prepare(points, on_points)
        except ValueError as error:  # too few points left after preprocessing
            self._reject('too_few_points', str(error))
            return None
        if 'cloud' in early and np.array_equal(early['points'], scan.points):
            scan._gicp = early['cloud']   # what PreparedScan.gicp_cloud would build from these points
        prepared = time.monotonic()
        # the first stage as this thread waited for it: the registrar's source_* stages plus any hand-over
        node_ms['node_prepare'] = (prepared - start) * 1e3 - node_ms['node_convert']
        return msg, scan, received, generation, node_ms, prepared, early.get('refined')

    def _early_gicp(self, points, stamp, early):
        """First stage, while the preparation process runs the backbone on `points` (the preprocessed scan): GICP
        from the odometry's constant-velocity prior to the keyframe, into `early`. The second stage uses it instead
        of refining again when the prior wins or the network's pose lies near it (registration.REUSE_RADIUS),
        which takes GICP off the scan's critical path. Skipped while the second stage is busy: the prior is not
        known until it is done. A failure here only costs the shortcut: the second stage refines as usual."""
        if not self._odometry_lock.acquire(blocking=False):
            return
        try:
            prior = self._odometry.prior(stamp)
        finally:
            self._odometry_lock.release()
        if prior is None:
            return
        keyframe, initial, version = prior
        begun = time.perf_counter()
        try:
            cloud = self.registrar.gicp_cloud(points)
            T, ratio = self.registrar.refine_cloud(cloud, keyframe, initial)
        except Exception:  # a bug must not cost the scan
            self.stats.count('errors')
            self.get_logger().error('early GICP failed:\n' + traceback.format_exc())
            return
        early.update(points=points, cloud=cloud, refined=(version, T, ratio, (time.perf_counter() - begun) * 1e3))

    def _prepare(self, points, on_points=None):
        """Registrar.prepare, in the preparation process when there is one; if that process fails, here from
        then on."""
        if self._preparer is not None:
            try:
                return self._preparer.prepare(points, on_points)
            except PreparationError as error:
                if self._stopping:   # stop() closed the process under this scan
                    raise
                self.stats.count('errors')
                self.get_logger().error(f'{error}; preparing scans in this process from now on')
                self._preparer = None
        return self.registrar.prepare(points)

    def _prepare_and_hand_on(self, msg, received, generation):
        """Sequence mode with the pipeline: the first stage, queued for the second stage's thread."""
        item = self._prepare_scan(msg, received, generation)
        if item is not None:
            self.stats.count('dropped', self._prepared.put(item))

    def _process_pair(self, source_item, target_item, received):
        source_msg, target_msg = source_item[0], target_item[0]
        source, target = self._cloud(source_msg), self._cloud(target_msg)
        if source is None or target is None:
            return
        try:
            result = self.registrar.register(source, target)
        except ValueError as error:  # too few points left after preprocessing
            self._reject('too_few_points', str(error))
            return
        self.stats.count('processed')
        self.stats.stages(result.timings_ms)
        if result.degenerate:
            self.stats.count('degenerate')
        if not result.success:
            self._failed(result)
            return
        transform = TransformStamped()
        transform.header.stamp = source_msg.header.stamp
        transform.header.frame_id = target_msg.header.frame_id
        transform.child_frame_id = source_msg.header.frame_id
        set_pose(transform.transform.translation, transform.transform.rotation, result.transform)
        self.pub_transform.publish(transform)
        self._publish_overlap(source_msg.header, result)
        self.stats.latency((time.monotonic() - received) * 1e3)

    def _failed(self, result):
        self.stats.count('failures')
        what = ('pose from the constant-velocity prediction refined by GICP' if self.config.mode == 'sequence'
                else 'no transform published')
        reason = result.reason or f'confidence {result.confidence:.2f}'
        self.get_logger().warning(f'registration rejected by the quality gates ({reason}): {what}',
                                  throttle_duration_sec=5.0)

    def _prepare_and_process_scan(self, msg, received, generation):
        """Sequence mode without the pipeline: both stages on one thread."""
        item = self._prepare_scan(msg, received, generation)
        if item is not None:
            self._process_scan(*item)

    def _process_scan(self, msg, scan, received, generation, node_ms, prepared, refined_prior=None):
        """Sequence mode, second stage: registration to the keyframe, then the outputs. refined_prior: the first
        stage's early GICP (see _early_gicp), or None."""
        if generation != self._generation:
            return
        node_ms['node_handoff'] = (time.monotonic() - prepared) * 1e3
        stamp = stamp_seconds(msg.header.stamp)
        begun = time.monotonic()
        with self._odometry_lock:
            if self._odometry_generation != generation:
                self._odometry.reset()
                self._odometry_generation = generation
                self._previous_step_stamp = None
            step = self._odometry.add(scan, stamp, refined_prior)
        node_ms['node_register'] = (time.monotonic() - begun) * 1e3
        if step.result is not None and step.result.reused_refinement:
            self.stats.count('early_gicp_used')
        if generation != self._generation:  # ~/reset came while this scan was registered
            return
        self.stats.count('processed')
        registered = time.monotonic()
        if step.keyframe:
            self.stats.count('keyframes')
        if step.fallback:
            self.stats.count('fallbacks')
            self._failed(step.result)
        elif step.result is not None and getattr(step.result, 'hypothesis', '') == 'prior':
            self.stats.count('prior_wins')
        cfg = self.config
        child = cfg.base_frame or msg.header.frame_id
        odometry = Odometry()
        odometry.header.stamp = msg.header.stamp
        odometry.header.frame_id = cfg.odom_frame
        odometry.child_frame_id = child
        set_pose(odometry.pose.pose.position, odometry.pose.pose.orientation, step.pose)
        confidence = 1.0 if step.result is None else step.result.confidence
        weak_odom = weak_child = None
        if step.held:
            self.stats.count('held')
        if step.result is not None and step.result.degenerate:
            self.stats.count('degenerate')
            # weak_direction is in the keyframe's frame: the pose covariance is the odom frame's, the twist's the
            # current scan's
            key_current = step.key_current[:3, :3]
            weak_odom = step.pose[:3, :3] @ key_current.T @ step.result.weak_direction
            weak_child = key_current.T @ step.result.weak_direction
        odometry.pose.covariance = covariance(confidence, step.fallback, weak=weak_odom)
        dt = None if self._previous_step_stamp is None else stamp - self._previous_step_stamp
        if dt and dt > 0:
            linear = step.relative[:3, 3] / dt
            angular = Rotation.from_matrix(step.relative[:3, :3]).as_rotvec() / dt
            twist = odometry.twist.twist
            twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in linear)
            twist.angular.x, twist.angular.y, twist.angular.z = (float(v) for v in angular)
            odometry.twist.covariance = covariance(confidence, step.fallback, scale=1.0 / dt ** 2, weak=weak_child)
        self._previous_step_stamp = stamp
        self.pub_odometry.publish(odometry)

        transform = TransformStamped()
        transform.header = odometry.header
        transform.child_frame_id = child
        set_pose(transform.transform.translation, transform.transform.rotation, step.pose)
        self.pub_transform.publish(transform)
        if self.pub_tf is not None:
            self.pub_tf.publish(TFMessage(transforms=[transform]))
        if step.result is not None:
            self._publish_overlap(msg.header, step.result)
        done = time.monotonic()
        if step.result is not None:
            node_ms['node_publish'] = (done - registered) * 1e3
            self.stats.stages({**step.result.timings_ms, **node_ms})
        self.stats.latency((done - received) * 1e3)

    def _publish_overlap(self, header, result):
        """The preprocessed source points the network saw, with their overlap scores (only when subscribed)."""
        points, overlap = result.points_source, result.overlap_source
        if overlap is None or points is None or self.pub_overlap.get_subscription_count() == 0:
            return
        self.pub_overlap.publish(to_pointcloud2(points, header=header, overlap=overlap))

    def stop(self):
        self._stopping = True
        self._queue.close()
        self._prepared.close()
        for worker in self._workers:
            worker.join(timeout=5.0)
        if self._preparer is not None:
            self._preparer.close()


def build_parser():
    parser = argparse.ArgumentParser(
        prog=NODE_NAME, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Register LiDAR scans with the Point Tree Transformer: odometry from one PointCloud2 topic '
                    '(mode sequence) or the transform between two (mode pair).',
        usage=f'{NODE_NAME} [-h] [--ros-args -p name:=value ... | --params-file FILE]',
        epilog=params.help_text() + '\n\npublishes: ~/transform, ~/odometry, ~/overlap, /diagnostics, /tf; '
               'service: ~/reset (std_srvs/Trigger)\nlarge clouds over DDS: export '
               'FASTRTPS_DEFAULT_PROFILES_FILE=<share>/ptt_ros/config/fastdds_large_data.xml')
    return parser


def main(argv=None):
    """Console script `register_node`; returns the exit status (2 for a bad parameter or weights file)."""
    argv = list(sys.argv if argv is None else argv)
    if '--ros-args' in argv:
        plain = argv[1:argv.index('--ros-args')]
    else:
        plain = argv[1:]
    build_parser().parse_args(plain)  # --help exits here, before ROS starts
    # OpenMP threads that spin while waiting starve everything else on a shared CPU: measured here on 2 busy cores,
    # one network pass took 2.6-3.3 s with the default policy and 73-114 ms with PASSIVE. It must be set before
    # torch loads (Registrar import); a value the user exported wins.
    os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

    rclpy.init(args=argv)
    node = None
    try:
        node = RegisterNode()
        rclpy.spin(node)
        return 0
    except UserError as error:
        print(f'{NODE_NAME}: error: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except RuntimeError:
        # Ctrl-C can land in an object's __del__, where Python swallows the KeyboardInterrupt; rclpy's signal
        # handler has shut the context down all the same, and spin then fails with RCLError: still a clean stop
        if not rclpy.ok():
            return 0
        raise
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
