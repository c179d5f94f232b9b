"""A recording without ground truth: a KITTI-layout folder or a bag's PointCloud2 topic, read scan by scan."""
from pathlib import Path

from ptt_ros.errors import UserError


class ScanInput:
    """A KITTI-layout folder or a bag's PointCloud2 topic: `count`, `description`, `frames()` -> (stamp ns, (N, 4))."""

    def __init__(self, path, topic=None):
        from ptt_ros.bag.reader import POINTCLOUD2, BagReader, is_bag
        from ptt_ros.data.kitti import KittiSequence
        if path is None or str(path).strip() == '':
            raise UserError('the input path is empty')
        path = Path(path)
        if not path.exists():
            raise UserError(f'{path} does not exist')
        self.path, self.sequence, self.bag = path, None, None
        if path.is_dir() and (path / 'velodyne').is_dir():
            if topic:
                raise UserError('--topic applies to bags; the input is a KITTI folder')
            self.sequence = KittiSequence(path, require_poses=False)
            self.count = len(self.sequence)
            self.description = f'KITTI folder {path} ({self.count} scans)'
            return
        if not is_bag(path):
            raise UserError(f'{path} is neither a bag (rosbag2 folder, .mcap, .db3, .bag) nor a KITTI folder '
                            f'(velodyne/)')
        self.bag = BagReader(path)
        try:
            self.topic = topic or self.bag.default_cloud_topic()
            self.count = self.bag.require_topic(self.topic, (POINTCLOUD2,)).count
        except BaseException:
            self.bag.close()
            raise
        self.description = f'bag {self.bag.path}, {self.topic} ({self.count} scans)'

    def frames(self):
        if self.sequence is not None:
            from ptt_ros.bag.from_kitti import kitti_stamps_ns
            stamps = kitti_stamps_ns(self.sequence.times, self.count)
            for i in range(self.count):
                yield int(stamps[i]), self.sequence.scan(i)
        else:
            yield from self.bag.clouds(self.topic)

    def close(self):
        if self.bag is not None:
            self.bag.close()
