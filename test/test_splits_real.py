"""The real sequences' training / validation parts (config/splits.yaml `real:`) keep the validation rule."""
import numpy as np

from conftest import shared_data
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.splits import REAL_GAP_M, real_splits, split_by_path


def test_real_parts_are_the_last_third_with_a_gap_of_path_before_it():
    splits = real_splits()
    assert set(splits) == {'hdl64_city', 'lidar128_drive', 'hdl32_campus'}
    for name, split in splits.items():
        seq = KittiSequence(shared_data('real') / name)
        assert split.val[1] == len(seq) - 1 and split.val[0] == len(seq) - len(seq) // 3
        positions = np.asarray(seq.poses)[:, :3, 3]
        path = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
        assert path[split.val[0]] - path[split.train[1]] >= REAL_GAP_M
        assert (split.train, split.val) == split_by_path(seq.poses)
