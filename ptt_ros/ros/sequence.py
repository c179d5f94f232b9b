"""register_node's sequence mode as two stages: the first prepares a scan (conversion, preprocessing, backbone; in
the preparation process when there is one, with GICP from the odometry's prior meanwhile), the second registers it
to the keyframe and publishes. A mixin of RegisterNode (ptt_ros/ros/node.py), whose state it shares."""
import time
import traceback

from geometry_msgs.msg import TransformStamped

from ptt_ros.ros.messages import RECOVERY_TEXT, odometry_message, set_pose, stamp_seconds, step_status
from ptt_ros.ros.preparation import OtherScale, PreparationError

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # not on PyPI: /tf stays off
    TFMessage = None


class SequenceStages:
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
        if self._preparer is not None and self.config.registrar.refine.method == 'gicp':
            on_points = lambda xyz: self._early_gicp(xyz, stamp_seconds(msg.header.stamp), early)  # noqa: E731
        try:
            scan = self._prepare(points, on_points)
        except ValueError as error:  # too few points left after preprocessing
            self._reject('too_few_points', str(error))
            return None
        if 'cloud' in early:
            scan.attach_gicp_cloud(early['points'], early['cloud'], self.registrar.gicp_resolution(prior=True))
        prepared = time.monotonic()
        # the first stage as this thread waited for it: the registrar's source_* stages plus any hand-over
        node_ms['node_prepare'] = (prepared - start) * 1e3 - node_ms['node_convert']
        return msg, scan, received, generation, node_ms, prepared, early.get('refined')

    def _early_gicp(self, points, stamp, early):
        """First stage, while the preparation process runs the backbone on `points` (the preprocessed scan): GICP
        from the odometry's constant-velocity prior to the keyframe, into `early`. The second stage uses it instead
        of refining again when the prior wins or the network's pose lies near it (RegistrarConfig refine.reuse_m / reuse_deg),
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
            cloud = self.registrar.gicp_cloud(points, prior=True)
            T, ratio = self.registrar.refine_cloud(cloud, keyframe, initial, prior=True)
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
            except OtherScale as other:   # a room: only the raw points grid finer
                return self.registrar.prepare(points, scale=other.scale)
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
            self.stats.count('dropped', self._prepared.put(item, hold=self._holding()))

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
        elif step.result is not None and 'prior_first' in step.result.timings_ms:
            self.stats.count('prior_first')
        elif step.result is not None and getattr(step.result, 'hypothesis', '') == 'prior':
            self.stats.count('prior_wins')
        if step.held:
            self.stats.count('held')
        if not step.anchored and not step.fallback:
            self.stats.count('unanchored')
        if step.recovered:
            self.stats.count(f'recovered_{step.recovered}')
            self.get_logger().info(f'recovered: the scan registered {RECOVERY_TEXT[step.recovered]}')
        if step.result is not None and step.result.degenerate:
            self.stats.count('degenerate')
        child = self.config.node.base_frame or msg.header.frame_id
        dt = None if self._previous_step_stamp is None else stamp - self._previous_step_stamp
        odometry = odometry_message(step, msg.header, self.config.node.odom_frame, child, dt)
        self._previous_step_stamp = stamp
        self.pub_odometry.publish(odometry)
        self.pub_step.publish(step_status(step, msg.header))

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
        if step.keyframe:   # the new keyframe's GICP cloud and trees, now rather than in the next scan's latency
            with self._odometry_lock:
                if self._odometry_generation == generation:
                    self._odometry.ready_keyframe()

    def _on_relocalize(self, request, response):
        if self.config.node.mode != 'sequence':
            response.success, response.message = False, 'relocalize: only in sequence mode'
            return response
        with self._odometry_lock:
            self._odometry.relocalize()
        self.stats.count('relocalize_requests')
        response.success = True
        response.message = 'relocalize: the next scan registers globally against the keyframes held'
        self.get_logger().info(response.message)
        return response
