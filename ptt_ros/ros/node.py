"""register_node: LiDAR registration with the Point Tree Transformer as a ROS 2 node.

Modes: `sequence` (odometry from one PointCloud2 topic) and `pair` (each source cloud registered to the target cloud
with the nearest stamp). Publishes ~/transform, ~/odometry (sequence), ~/overlap, /diagnostics and, when tf2_msgs
imports and publish_tf is true, /tf. Callbacks only check and queue; a worker thread converts, registers and
publishes, the newest scan winning when scans arrive faster than they are processed.
"""
import sys
import threading
import time
import traceback

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger

from ptt_ros.errors import UserError
from ptt_ros.odometry import ScanOdometry
from ptt_ros.ros import params, qos
from ptt_ros.ros.diagnostics import GapCounter, NodeStats, diagnostic_status
from ptt_ros.ros.messages import stamp_seconds
from ptt_ros.ros.pairing import PairMatcher
from ptt_ros.ros.pointcloud import MalformedCloud, from_pointcloud2, to_pointcloud2
from ptt_ros.ros.preparation import PreparationError, PreparationProcess
from ptt_ros.ros.pair_mode import PairStages
from ptt_ros.ros.sequence import TFMessage, SequenceStages
from ptt_ros.ros.worker import DropOldestQueue

NODE_NAME = 'register_node'


def declare_parameters(node):
    """Declare every parameter of `params.PARAMETERS` on `node` (read-only, described) and validate the values."""
    values = {}
    for spec in params.PARAMETERS:
        descriptor = ParameterDescriptor(description=spec.description, read_only=True, dynamic_typing=True)
        if spec.choices:
            descriptor.additional_constraints = 'one of ' + ', '.join(spec.choices)
        values[spec.name] = node.declare_parameter(spec.name, spec.default, descriptor).value
    return params.validate(values)


class RegisterNode(SequenceStages, PairStages, Node):
    """See the module docstring; parameters in ptt_ros.ros.params."""

    def __init__(self):
        super().__init__(NODE_NAME)
        self.config = declare_parameters(self)
        self._warn_unknown_parameters()
        import torch
        from ptt_ros import Registrar
        cfg = self.config.node
        torch.set_num_threads(cfg.threads)
        self.registrar = Registrar.from_config(self.config.registrar)
        self.stats = NodeStats()
        self._previous_snapshot = None
        self._queue = DropOldestQueue(cfg.queue_size, cfg.recovery_queue_size)
        self._generation = 0              # bumped by ~/reset; the worker drops work of older generations
        self._last_stamp = {}             # topic -> last accepted stamp (s)
        self._gaps = {}                   # topic -> GapCounter
        self._matcher = PairMatcher(cfg.max_time_diff)
        self._odometry = ScanOdometry(self.registrar, cfg.keyframe_distance, cfg.keyframe_angle,
                                      recovery_keyframes=cfg.recovery_keyframes,
                                      recovery_headings=cfg.recovery_headings)
        self._odometry_lock = threading.Lock()   # held by the second stage while it registers
        self._odometry_generation = 0
        self._previous_step_stamp = None

        self._create_publishers()
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/relocalize', self._on_relocalize)
        self.create_timer(cfg.diagnostics_period, self._publish_diagnostics)

        self._start_workers()
        topics = self._subscribe()
        self.get_logger().info(
            f'ready: mode {cfg.mode} on {", ".join(self.resolve_topic_name(t) for t in topics)}, device '
            f'{self.registrar.device}, refine {self.config.registrar.refine.method}, qos {cfg.qos_reliability}')

    def _create_publishers(self):
        cfg = self.config.node
        out = qos.output_qos()
        self.pub_transform = self.create_publisher(TransformStamped, '~/transform', out)
        self.pub_overlap = self.create_publisher(PointCloud2, '~/overlap', qos.output_qos(depth=2))
        self.pub_odometry = self.create_publisher(Odometry, '~/odometry', out) if cfg.mode == 'sequence' else None
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', out)
        self.pub_step = self.create_publisher(DiagnosticArray, '~/step_status', out) \
            if cfg.mode == 'sequence' else None
        self.pub_tf = None
        if cfg.mode == 'sequence' and cfg.publish_tf:
            if TFMessage is None:
                self.get_logger().info('tf2_msgs is not importable: /tf is not published')
            else:
                self.pub_tf = self.create_publisher(TFMessage, '/tf', qos.output_qos(depth=100))

    def _start_workers(self):
        """The worker threads: pair mode one; sequence mode two stages (while one scan is registered, the next is
        being prepared, so a scan costs the slower stage, not both) or, without the pipeline, one."""
        cfg = self.config.node
        self._prepared = DropOldestQueue(cfg.queue_size, cfg.recovery_queue_size)
        self._preparer = None
        self._stopping = False
        # a scan whose backbone waits for its first use (prior first) is prepared in a few ms: no child needed
        if cfg.mode == 'sequence' and cfg.pipeline and cfg.prepare_process and self.registrar.device.type == 'cpu' \
                and not self.registrar.defers_network():
            try:
                self._preparer = PreparationProcess(self.config.registrar, cfg.threads)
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

    def _subscribe(self):
        """Subscribes to the input topics; returns their names."""
        cfg = self.config.node
        topics = [cfg.input_topic] if cfg.mode == 'sequence' else [cfg.source_topic, cfg.target_topic]
        in_qos = qos.input_qos(cfg.qos_reliability, cfg.qos_depth)
        self._subscriptions_by_topic = {}
        for side, topic in zip(('input',) if cfg.mode == 'sequence' else PairMatcher.SIDES, topics):
            self._gaps[topic] = GapCounter()
            events = SubscriptionEventCallbacks(message_lost=self._on_message_lost)
            self._subscriptions_by_topic[topic] = self.create_subscription(
                PointCloud2, topic, lambda msg, s=side, t=topic: self._on_cloud(msg, s, t), in_qos,
                event_callbacks=events)
        return topics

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
        if self.config.node.mode == 'pair':
            pair, unmatched = self._matcher.add(side, stamp, item)
            self.stats.count('unmatched', unmatched)
            if pair is None:
                return
            item = (pair, received, self._generation)
        self.stats.count('dropped', self._queue.put(item, hold=self._holding()))

    def _holding(self) -> bool:
        """Whether the scans arriving now are held (DropOldestQueue's hold): the odometry is recovering."""
        return self.config.node.mode == 'sequence' and self._odometry.recovering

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
        extra = [('mode', self.config.node.mode), ('device', device), ('refine', self.config.registrar.refine.method),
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
        if len(cloud.xyz) < self.config.node.min_points:
            self._reject('too_few_points', f'{len(cloud.xyz)} finite points of {cloud.total}, fewer than '
                                           f'min_points {self.config.node.min_points}')
            return None
        return cloud.xyz

    def _failed(self, result):
        self.stats.failure(result.rejection)
        what = ('pose from the constant-velocity prediction refined by GICP' if self.config.node.mode == 'sequence'
                else 'no transform published')
        reason = result.reason or f'confidence {result.confidence:.2f}'
        self.get_logger().warning(f'registration rejected by the quality gates ({reason}): {what}',
                                  throttle_duration_sec=5.0)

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


def main(argv=None):
    """Console script `register_node`; returns the exit status (2 for a bad parameter or weights file)."""
    argv = list(sys.argv if argv is None else argv)
    if '--ros-args' in argv:
        plain = argv[1:argv.index('--ros-args')]
    else:
        plain = argv[1:]
    params.command_line_parser(NODE_NAME).parse_args(plain)  # --help exits here, before ROS starts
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
