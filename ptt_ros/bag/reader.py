"""Reading rosbag2 (MCAP, sqlite3) and ROS 1 bags through `rosbags.highlevel.AnyReader`, one message at a time.

Every failure of the underlying readers (a missing, unreadable or truncated bag) becomes a one-line `UserError`.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from ptt_ros.bag.pointcloud import cloud_to_xyzi, stamp_to_ns
from ptt_ros.bag.posemsg import POSE_TYPES, msg_to_pose
from ptt_ros.bag.ros1 import to_ros2
from ptt_ros.bag.writer import ros2_typestore
from ptt_ros.errors import UserError

POINTCLOUD2 = 'sensor_msgs/msg/PointCloud2'


@dataclass
class TopicInfo:
    msgtype: str
    count: int


def resolve_bag_path(path):
    """The path AnyReader wants: a rosbag2 folder (also given as its .mcap/.db3 file) or a ROS 1 .bag file."""
    if path is None or str(path).strip() == '':
        raise UserError('the bag path is empty')
    path = Path(path)
    if not path.exists():
        raise UserError(f'{path} does not exist')
    if path.is_file() and path.suffix in ('.mcap', '.db3') and (path.parent / 'metadata.yaml').is_file():
        return path.parent
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        raise UserError(f'{path} is a folder without metadata.yaml, not a rosbag2 bag')
    return path


def is_bag(path):
    """True for what `BagReader` may open: a rosbag2 folder or storage file, or a ROS 1 .bag file."""
    path = Path(path)
    return (path.is_dir() and (path / 'metadata.yaml').is_file()) or path.suffix in ('.bag', '.mcap', '.db3')


class BagReader:
    """An open bag. Use as a context manager; `topics` maps topic -> TopicInfo(msgtype, count)."""

    def __init__(self, path):
        self.path = resolve_bag_path(path)
        try:
            self._reader = AnyReader([self.path], default_typestore=ros2_typestore())
            self._reader.open()
        except Exception as err:  # rosbags raises several types (ReaderError, sqlite3, struct, ...)
            raise UserError(f'cannot read bag {self.path}: {_one_line(err)}') from err
        self.topics = {}
        for conn in self._reader.connections:
            info = self.topics.setdefault(conn.topic, TopicInfo(conn.msgtype, 0))
            info.count += conn.msgcount

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def duration_ns(self):
        return int(self._reader.duration) if self._reader.connections else 0

    def describe_topics(self):
        """'topic (type, count), ...' for error messages."""
        if not self.topics:
            return 'the bag has no topics'
        return ', '.join(f'{t} ({i.msgtype}, {i.count})' for t, i in sorted(self.topics.items()))

    def require_topic(self, topic, msgtypes):
        """Check that `topic` exists with one of `msgtypes`; the error lists the topics that do exist."""
        if topic not in self.topics:
            raise UserError(f'topic {topic} is not in {self.path}; topics: {self.describe_topics()}')
        if self.topics[topic].msgtype not in msgtypes:
            raise UserError(f'topic {topic} carries {self.topics[topic].msgtype}, expected '
                            f'{" or ".join(msgtypes)}')
        return self.topics[topic]

    def default_cloud_topic(self):
        """The bag's only PointCloud2 topic; an error when there are none or several."""
        clouds = sorted(t for t, i in self.topics.items() if i.msgtype == POINTCLOUD2)
        if len(clouds) != 1:
            what = 'no PointCloud2 topic' if not clouds else f'several PointCloud2 topics ({", ".join(clouds)})'
            raise UserError(f'{self.path} has {what}: pass --topic; topics: {self.describe_topics()}')
        return clouds[0]

    def raw_messages(self, topics=None):
        """Yield (connection, log_time_ns, raw bytes) in log-time order, for all topics or the given ones."""
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        try:
            yield from self._reader.messages(connections=conns)
        except UserError:
            raise
        except Exception as err:
            raise UserError(f'cannot read bag {self.path} (truncated or corrupt?): {_one_line(err)}') from err

    def cdr_messages(self, topics=None):
        """Yield (connection, log_time_ns, ROS 2 CDR bytes): rosbag2 data as stored, ROS 1 data converted."""
        ros2 = None
        for conn, log_ns, raw in self.raw_messages(topics):
            if self._reader.is2:
                yield conn, log_ns, bytes(raw)
                continue
            ros2 = ros2 or ros2_typestore()
            msg = to_ros2(self._reader.deserialize(raw, conn.msgtype), conn.msgtype, ros2)
            yield conn, log_ns, bytes(ros2.serialize_cdr(msg, conn.msgtype))

    def messages(self, topic):
        """Yield (log_time_ns, deserialized message) of one topic."""
        for conn, log_ns, raw in self.raw_messages([topic]):
            try:
                msg = self._reader.deserialize(raw, conn.msgtype)
            except Exception as err:
                raise UserError(f'cannot decode a {conn.msgtype} message on {topic} in {self.path}: '
                                f'{_one_line(err)}') from err
            yield log_ns, msg

    def clouds(self, topic):
        """Yield (header stamp ns, (N, 4) float32 xyzi) of a PointCloud2 topic."""
        self.require_topic(topic, (POINTCLOUD2,))
        for _, msg in self.messages(topic):
            yield stamp_to_ns(msg.header.stamp), cloud_to_xyzi(msg)

    def poses(self, topic):
        """All poses of a pose topic: (stamps_ns (M,) int64, poses (M, 4, 4) float64), in bag order."""
        msgtype = self.require_topic(topic, POSE_TYPES).msgtype
        stamps, poses = [], []
        for _, msg in self.messages(topic):
            stamp, pose = msg_to_pose(msg, msgtype)
            stamps.append(stamp)
            poses.append(pose)
        return np.asarray(stamps, dtype=np.int64), np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)


def _one_line(err):
    text = ' '.join(str(err).split()) or type(err).__name__
    return text if len(text) < 300 else text[:297] + '...'
