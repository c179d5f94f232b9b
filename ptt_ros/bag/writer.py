"""rosbag2 writing with `rosbags` (MCAP or sqlite3) that never leaves a half-written bag behind.

The bag is written into a hidden staging folder beside the target and renamed into place only when it closes
cleanly; on any error the staging folder is removed.
"""
import os
import shutil
import tempfile
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ptt_ros.errors import UserError

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
BAG_VERSION = 9  # rosbag2 metadata version read by ROS 2 Jazzy


def ros2_typestore():
    """The ROS 2 Jazzy message definitions (sensor_msgs, nav_msgs, geometry_msgs, ...)."""
    return get_typestore(Stores.ROS2_JAZZY)


def check_output_path(path, what='output', overwrite=False):
    """Validate a path to create: not empty, parent folder present, not already there unless `overwrite`."""
    if path is None or str(path).strip() == '':
        raise UserError(f'the {what} path is empty')
    path = Path(path)
    if not path.parent.is_dir():
        raise UserError(f'the folder {path.parent} for the {what} {path.name} does not exist')
    if path.exists() and not overwrite:
        raise UserError(f'{path} exists already (pass --overwrite to replace it)')
    return path


class BagWriter:
    """Context manager writing a rosbag2 bag at `path` (a folder with metadata.yaml and one storage file).

    >>> with BagWriter(out, storage='mcap') as bag:
    ...     bag.add_topic('/velodyne_points', 'sensor_msgs/msg/PointCloud2')
    ...     bag.write('/velodyne_points', stamp_ns, msg)
    """

    def __init__(self, path, storage='mcap', overwrite=False, typestore=None):
        if storage not in STORAGES:
            raise UserError(f'unknown storage {storage!r} (choose from {", ".join(STORAGES)})')
        self.path = check_output_path(path, 'bag', overwrite)
        self.storage = storage
        self.overwrite = overwrite
        self.typestore = typestore or ros2_typestore()
        self._staging = None
        self._writer = None
        self._connections = {}
        self.counts = {}

    def __enter__(self):
        self._staging = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.partial-', dir=self.path.parent))
        self._writer = Writer(self._staging / self.path.name, version=BAG_VERSION,
                              storage_plugin=STORAGES[self.storage])
        self._writer.open()
        return self

    def add_topic(self, topic, msgtype):
        """Declare a topic with its ROS 2 message type name (e.g. 'nav_msgs/msg/Odometry')."""
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self.counts[topic] = 0

    def write(self, topic, stamp_ns, msg):
        """Serialize `msg` (a rosbags message of the topic's type) to CDR and record it at `stamp_ns`."""
        connection = self._connections[topic]
        data = self.typestore.serialize_cdr(msg, connection.msgtype)
        self._writer.write(connection, int(stamp_ns), data)
        self.counts[topic] += 1

    def __exit__(self, exc_type, exc, tb):
        try:
            self._writer.close()
        except Exception:
            if exc_type is None:
                shutil.rmtree(self._staging, ignore_errors=True)
                raise
        if exc_type is None:
            if self.path.exists():  # only reachable with overwrite=True
                shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
            os.replace(self._staging / self.path.name, self.path)
        shutil.rmtree(self._staging, ignore_errors=True)
        return False
