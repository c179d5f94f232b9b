"""Evaluation inputs: a rosbag2 / ROS 1 bag or a KITTI-layout folder, as a stream of frames with ground truth.

Each `Frame` carries its index, header stamp, LiDAR-frame ground-truth pose and a `load()` that decodes the
points only when the frame is evaluated, so a sequence never sits in memory. Ground truth comes from the bag (a
pose topic, matched to scan stamps with interpolation), a trajectory file (KITTI: one pose a scan; TUM: matched by
stamp), or the KITTI folder's poses.txt.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ptt_ros.bag.from_kitti import kitti_stamps_ns
from ptt_ros.bag.reader import POINTCLOUD2, BagReader, is_bag
from ptt_ros.data.kitti import KittiSequence, cam0_to_lidar, read_calib_tr
from ptt_ros.errors import UserError
from ptt_ros.evaluation.trajectory import read_trajectory

DEFAULT_GT_TOPIC = '/ground_truth'
MAX_GT_GAP_NS = 500_000_000   # interpolate ground truth only between poses at most 0.5 s apart
STAMP_TOLERANCE_NS = 1_000_000  # a scan up to 1 ms outside the ground truth's time span takes the end pose


@dataclass
class Frame:
    index: int
    stamp_ns: int
    gt_pose: np.ndarray  # (4, 4) float64, LiDAR frame
    load: Callable[[], np.ndarray]  # -> (N, 4) float32 x, y, z, intensity


class PoseTimeline:
    """Stamped poses (M,) ns, (M, 4, 4), queried at scan stamps: exact, interpolated (slerp) or an error."""

    def __init__(self, stamps_ns, poses, what):
        order = np.argsort(stamps_ns, kind='stable')
        self.stamps = np.asarray(stamps_ns, dtype=np.int64)[order]
        self.poses = np.asarray(poses, dtype=np.float64)[order]
        self.what = what
        if not len(self.stamps):
            raise UserError(f'{what} holds no poses')

    def at(self, stamp_ns):
        stamps = self.stamps
        k = int(np.searchsorted(stamps, stamp_ns))
        if k < len(stamps) and stamps[k] == stamp_ns:
            return self.poses[k]
        if k == 0 or k == len(stamps):
            end = 0 if k == 0 else len(stamps) - 1
            if abs(int(stamps[end]) - stamp_ns) <= STAMP_TOLERANCE_NS:
                return self.poses[end]
            raise UserError(f'no ground truth for the scan at {stamp_ns / 1e9:.6f} s: {self.what} has {len(stamps)} '
                            f'poses from {stamps[0] / 1e9:.6f} to {stamps[-1] / 1e9:.6f} s')
        t0, t1 = int(stamps[k - 1]), int(stamps[k])
        if t1 - t0 > MAX_GT_GAP_NS:
            raise UserError(f'no ground truth near the scan at {stamp_ns / 1e9:.6f} s: {self.what} has a '
                            f'{(t1 - t0) / 1e9:.3f} s gap there')
        w = (stamp_ns - t0) / (t1 - t0)
        pose = np.eye(4)
        pose[:3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix(self.poses[k - 1:k + 1, :3, :3]))(w).as_matrix()
        pose[:3, 3] = (1 - w) * self.poses[k - 1, :3, 3] + w * self.poses[k, :3, 3]
        return pose


def _read_gt_file(path, calib):
    stamps, poses = read_trajectory(path)
    if calib is not None:
        poses = cam0_to_lidar(poses, read_calib_tr(calib))
    return stamps, poses


class KittiSource:
    """A KITTI-layout folder; ground truth from its poses.txt or from `gt_poses` (a trajectory file)."""

    def __init__(self, path, gt_poses=None, gt_calib=None):
        self.sequence = KittiSequence(path, require_poses=gt_poses is None)
        self.description = f'KITTI folder {self.sequence.path} ({len(self.sequence)} scans)'
        self.stamps = kitti_stamps_ns(self.sequence.times, len(self.sequence))
        if gt_poses is None:
            self.poses = self.sequence.poses
        else:
            _, self.poses = _read_gt_file(gt_poses, gt_calib)
            if len(self.poses) != len(self.sequence):
                raise UserError(f'ground truth {gt_poses} has {len(self.poses)} poses for {len(self.sequence)} '
                                f'scans in {self.sequence.path}')
        self.count = len(self.sequence)

    def frames(self):
        for i in range(len(self.sequence)):
            yield Frame(i, int(self.stamps[i]), self.poses[i], lambda i=i: self.sequence.scan(i))

    def close(self):
        pass


class BagSource:
    """PointCloud2 scans of a bag with ground truth from a pose topic or a trajectory file."""

    def __init__(self, path, topic=None, gt_topic=None, gt_poses=None, gt_calib=None):
        self.bag = BagReader(path)
        try:
            self.topic = topic or self.bag.default_cloud_topic()
            self.count = self.bag.require_topic(self.topic, (POINTCLOUD2,)).count
            if self.count == 0:
                raise UserError(f'topic {self.topic} in {self.bag.path} has no messages')
            self._by_index, self._timeline = None, None
            if gt_poses is not None:
                stamps, poses = _read_gt_file(gt_poses, gt_calib)
                if stamps is None:
                    if len(poses) != self.count:
                        raise UserError(f'ground truth {gt_poses} has {len(poses)} poses for {self.count} scans on '
                                        f'{self.topic}')
                    self._by_index = poses
                else:
                    self._timeline = PoseTimeline(np.round(stamps * 1e9).astype(np.int64), poses, str(gt_poses))
                gt_text = str(gt_poses)
            else:
                gt_topic = gt_topic or DEFAULT_GT_TOPIC
                if gt_topic not in self.bag.topics:
                    raise UserError(f'no ground truth: {self.bag.path} has no topic {gt_topic} (pass --gt-topic or '
                                    f'--gt-poses); topics: {self.bag.describe_topics()}')
                stamps, poses = self.bag.poses(gt_topic)
                self._timeline = PoseTimeline(stamps, poses, f'topic {gt_topic}')
                gt_text = gt_topic
        except BaseException:
            self.bag.close()
            raise
        self.description = f'bag {self.bag.path}, {self.topic} ({self.count} scans), ground truth {gt_text}'

    def frames(self):
        from ptt_ros.bag.pointcloud import cloud_to_xyzi, stamp_to_ns
        for i, (_, msg) in enumerate(self.bag.messages(self.topic)):
            stamp = stamp_to_ns(msg.header.stamp)
            if self._by_index is not None:
                if i >= len(self._by_index):
                    raise UserError(f'{self.topic} holds more scans than the {len(self._by_index)} ground-truth poses')
                pose = self._by_index[i]
            else:
                pose = self._timeline.at(stamp)
            yield Frame(i, stamp, pose, lambda msg=msg: cloud_to_xyzi(msg))

    def close(self):
        self.bag.close()


def open_source(path, topic=None, gt_topic=None, gt_poses=None, gt_calib=None):
    """A KittiSource for a folder with velodyne/, else a BagSource."""
    if path is None or str(path).strip() == '':
        raise UserError('the input path is empty')
    path = Path(path)
    if not path.exists():
        raise UserError(f'{path} does not exist')
    if path.is_dir() and (path / 'velodyne').is_dir():
        if topic or gt_topic:
            raise UserError('--topic and --gt-topic apply to bags; the input is a KITTI folder')
        return KittiSource(path, gt_poses, gt_calib)
    if not is_bag(path):
        raise UserError(f'{path} is neither a bag (rosbag2 folder, .mcap, .db3, .bag) nor a KITTI folder (velodyne/)')
    return BagSource(path, topic, gt_topic, gt_poses, gt_calib)
