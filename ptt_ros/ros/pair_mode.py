"""register_node's pair mode: each matched (source, target) pair registered and its transform published. A mixin of
RegisterNode (ptt_ros/ros/node.py), whose state it shares."""
import time

from geometry_msgs.msg import TransformStamped

from ptt_ros.ros.messages import set_pose


class PairStages:
    def _process(self, payload, received, generation):
        """Pair mode: one matched (source, target) pair."""
        if generation != self._generation:
            return
        self._process_pair(*payload, received)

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
