"""KITTI odometry folder (real or simulated) -> rosbag2 bag, one scan in memory at a time.

Scans become sensor_msgs/PointCloud2 (x, y, z, intensity float32) on `topic`, stamped from times.txt (10 Hz from 0
when there is none); ground truth, when the folder has poses, becomes nav_msgs/Odometry on `gt_topic`: the LiDAR
pose in the LiDAR frame (`inv(Tr) @ P @ Tr`, as `KittiSequence.poses` gives it), header frame `world_frame`.
"""
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from ptt_ros.bag.pointcloud import xyzi_to_cloud
from ptt_ros.bag.posemsg import pose_to_odometry
from ptt_ros.bag.writer import BagWriter
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.errors import UserError

DEFAULT_PERIOD_NS = 100_000_000  # KITTI's Velodyne spins at 10 Hz


@dataclass
class ConversionSummary:
    path: object
    scans: int
    ground_truth: int
    duration_s: float


def kitti_stamps_ns(times, count):
    """times.txt seconds (M,) or None -> (count,) int64 nanosecond stamps (10 Hz from 0 without times)."""
    if times is None:
        return np.arange(count, dtype=np.int64) * DEFAULT_PERIOD_NS
    return np.round(np.asarray(times, dtype=np.float64) * 1e9).astype(np.int64)


def kitti_to_bag(kitti_dir, out, **options):
    """Convert a KITTI-layout folder to a bag at `out` (options: see sequence_to_bag); a ConversionSummary."""
    sequence = KittiSequence(kitti_dir, require_poses=False)
    try:
        poses = sequence.poses
    except UserError:  # a folder of scans without poses.txt: no ground truth topic
        poses = None
    return sequence_to_bag(sequence, out, poses=poses, **options)


def sequence_to_bag(sequence, out, poses=None, storage='mcap', topic='/velodyne_points', frame='velodyne',
                    gt_topic='/ground_truth', world_frame='world', overwrite=False, progress=True):
    """Write a sequence (`len`, `scan(i)` (N, 4) float32, `times` (M,) s or None) and its LiDAR-frame `poses`
    (M, 4, 4) or None to a bag at `out`, one scan at a time. Nothing is left at `out` when it fails."""
    stamps = kitti_stamps_ns(sequence.times, len(sequence))
    with BagWriter(out, storage=storage, overwrite=overwrite) as bag:
        bag.add_topic(topic, 'sensor_msgs/msg/PointCloud2')
        if poses is not None:
            bag.add_topic(gt_topic, 'nav_msgs/msg/Odometry')
        for i in tqdm(range(len(sequence)), desc='bag', unit='scan', disable=not progress):
            stamp = int(stamps[i])
            bag.write(topic, stamp, xyzi_to_cloud(sequence.scan(i), stamp, frame, bag.typestore))
            if poses is not None:
                bag.write(gt_topic, stamp, pose_to_odometry(poses[i], stamp, world_frame, frame, bag.typestore))
    duration = (stamps[-1] - stamps[0]) / 1e9 if len(stamps) else 0.0
    return ConversionSummary(path=bag.path, scans=len(sequence), ground_truth=0 if poses is None else len(poses),
                             duration_s=float(duration))
