"""Publish a bag's messages over DDS (rclpy) with their recorded timing, like `ros2 bag play`.

Messages go out as the recorded CDR bytes (ROS 1 bags are converted to ROS 2 first) with the bag's own message
types, so header stamps and contents are exactly those recorded. PointCloud2 topics use best-effort sensor QoS by
default (what LiDAR drivers offer), other topics reliable. rclpy is imported only when playing.
"""
import importlib
import os
import time

from ptt_ros.bag.reader import POINTCLOUD2, BagReader
from ptt_ros.errors import UserError
from ptt_ros.paths import config_dir

LARGE_DATA_PROFILE = 'fastdds_large_data.xml'


def use_large_data_profile():
    """Point Fast DDS at the shipped large-message profile unless the user chose one; returns the profile path."""
    for var in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        if os.environ.get(var):
            return os.environ[var]
    profile = config_dir() / LARGE_DATA_PROFILE
    if profile.is_file():
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
        return str(profile)
    return None


def message_class(msgtype):
    """'sensor_msgs/msg/PointCloud2' -> the rclpy message class (None when its Python package is missing)."""
    package, _, name = msgtype.rpartition('/')
    try:
        return getattr(importlib.import_module(package.replace('/', '.')), name)
    except (ImportError, AttributeError):
        return None


def _qos(msgtype, reliable):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    best_effort = msgtype == POINTCLOUD2 and not reliable
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5 if best_effort else 10,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def play(path, rate=1.0, loop=False, reliable=False, delay_s=1.0, topics=None, wait_subscribers=0, log=print):
    """Publish the bag at `path`; returns the number of messages published. Ctrl-C stops it (KeyboardInterrupt).

    delay_s: pause after creating the publishers (discovery); wait_subscribers: first wait until every PointCloud2
    publisher has that many matched subscriptions. Reliable publishers wait (up to 5 s) for the last
    acknowledgements before the player exits.
    """
    if not rate > 0:
        raise UserError(f'--rate must be positive, got {rate}')
    with BagReader(path) as bag:
        wanted = list(bag.topics) if not topics else topics
        for topic in wanted:
            if topic not in bag.topics:
                raise UserError(f'topic {topic} is not in {bag.path}; topics: {bag.describe_topics()}')
        classes = {t: message_class(bag.topics[t].msgtype) for t in wanted}
        for topic in [t for t, cls in classes.items() if cls is None]:
            log(f'skipping {topic}: no Python message package for {bag.topics[topic].msgtype}')
        playable = [t for t, cls in classes.items() if cls is not None]
        if not playable:
            raise UserError(f'nothing to play in {bag.path}: no topic has an installed message type')
        profile = use_large_data_profile()
        import rclpy
        context = rclpy.Context()
        rclpy.init(context=context)
        node = rclpy.create_node('ptt_play', context=context)
        try:
            publishers = {t: node.create_publisher(classes[t], t, _qos(bag.topics[t].msgtype, reliable))
                          for t in playable}
            log(f'playing {bag.path}: ' + ', '.join(f'{t} ({bag.topics[t].count})' for t in playable) +
                f' at rate {rate:g}' + (' in a loop' if loop else '') + (f'; DDS profile {profile}' if profile else ''))
            _wait_for_subscribers(node, [p for t, p in publishers.items()
                                         if bag.topics[t].msgtype == POINTCLOUD2], wait_subscribers, log)
            time.sleep(max(delay_s, 0.0))  # let subscribers discover the publishers
            published = 0
            while True:
                published += _play_once(bag, playable, publishers, rate)
                if not loop:
                    break
            from rclpy.duration import Duration
            for publisher in publishers.values():
                publisher.wait_for_all_acked(Duration(seconds=5))
            return published
        finally:
            node.destroy_node()
            rclpy.shutdown(context=context)


def _wait_for_subscribers(node, publishers, count, log):
    if count <= 0 or not publishers:
        return
    log(f'waiting for {count} subscriber(s) on ' + ', '.join(p.topic_name for p in publishers))
    while min(p.get_subscription_count() for p in publishers) < count:
        time.sleep(0.05)


def _play_once(bag, topics, publishers, rate):
    start_wall, first_log, count = time.monotonic(), None, 0
    for conn, log_ns, data in bag.cdr_messages(topics):
        first_log = log_ns if first_log is None else first_log
        wait = start_wall + (log_ns - first_log) / 1e9 / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        publishers[conn.topic].publish(data)
        count += 1
    return count
