"""Pair datasets: consecutive and 10 m protocol pairs, augmentation keeps T right, overlap labels, GICP refinement."""
import numpy as np
import pytest
import small_gicp
from conftest import shared_data
from scipy.spatial.transform import Rotation

from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.pairs import Augment, PairDataset, distance_pairs, overlap_labels
from ptt_ros.data.sim import Simulator
from ptt_ros.errors import UserError
from ptt_ros.evaluation.pairwise import rre_deg, rte_m


@pytest.fixture(scope='module')
def sim():
    return Simulator(seed=21, sensor='hdl64', frames=60, styles=['urban', 'suburban'])


@pytest.mark.slow
def test_consecutive_pairs_and_ground_truth(sim):
    ds = PairDataset([sim], offsets=(1, 3))
    assert len(ds) == (60 - 1) + (60 - 3)
    item = ds[len(ds) - 1]
    assert (item['i'], item['j']) == (56, 59) and item['seq'] == sim.name
    assert np.allclose(item['T'], np.linalg.inv(sim.poses[56]) @ sim.poses[59])
    assert item['src'].dtype == np.float32 and item['T'].dtype == np.float64
    item['src'][:] = 0.0                                            # the scan cache must not see caller edits
    again = ds[len(ds) - 1]
    uncached = PairDataset([sim], offsets=(1, 3), cache=0)[len(ds) - 1]
    assert again['src'].tobytes() == uncached['src'].tobytes() == sim.scan(59).tobytes()


def test_distance_protocol_pairs_are_at_least_10m_apart(sim):
    pairs = distance_pairs(sim, 10.0)
    travelled = np.linalg.norm(sim.poses[-1, :3, 3] - sim.poses[0, :3, 3])
    assert len(pairs) >= 1 and travelled > 10.0
    positions = sim.poses[:, :3, 3]
    for (i, j), nxt in zip(pairs, pairs[1:] + [None]):
        assert np.linalg.norm(positions[j] - positions[i]) >= 10.0
        assert np.linalg.norm(positions[j - 1] - positions[i]) < 10.0 or j - 1 == i   # the first such frame
        if nxt is not None:
            assert nxt[0] >= j
    assert len(PairDataset([sim], min_distance=10.0)) == len(pairs)


@pytest.mark.slow
def test_augmented_pairs_keep_the_transform_right(sim):
    ds = PairDataset([sim], offsets=(2,), augment=Augment(yaw_deg=180.0, tilt_deg=3.0), seed=3)
    item = ds[10]
    plain = PairDataset([sim], offsets=(2,))[10]
    assert len(item['src']) < len(plain['src'])                    # point dropout
    assert rre_deg(item['T'], plain['T']) > 1.0                     # the rotation changed T
    src_ok, tgt_ok = overlap_labels(item['src'][:, :3], item['tgt'][:, :3], item['T'], 0.3)
    assert src_ok.mean() > 0.7 and tgt_ok.mean() > 0.7
    wrong, _ = overlap_labels(item['src'][:, :3], item['tgt'][:, :3], np.eye(4), 0.3)
    assert wrong.mean() < 0.5
    est = small_gicp.align(item['tgt'][:, :3].astype(np.float64), item['src'][:, :3].astype(np.float64), item['T'],
                           downsampling_resolution=0.25, num_threads=2).T_target_source
    dt, dr = rte_m(est, item['T']), rre_deg(est, item['T'])
    assert dt < 0.03 and dr < 0.15, (dt, dr)


def test_augmentation_is_seeded_and_changes_with_epoch(sim):
    ds = PairDataset([sim], offsets=(1,), augment=Augment(), seed=5)
    a, b = ds[4], ds[4]
    assert np.array_equal(a['T'], b['T']) and a['src'].tobytes() == b['src'].tobytes()
    ds.set_epoch(1)
    assert not np.allclose(ds[4]['T'], a['T'])
    yaws = []
    for k in range(20):
        R = Augment(yaw_deg=180.0, tilt_deg=0.0).rotation(np.random.default_rng(k))
        assert abs(R[2, 2] - 1.0) < 1e-12                             # about z only
        yaws.append(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
    assert max(yaws) > 90 and min(yaws) < -90
    full = Augment(full_rotation=True).rotation(np.random.default_rng(0))
    assert np.allclose(full @ full.T, np.eye(3)) and abs(full[2, 2]) < 0.999


def test_overlap_labels_on_a_known_motion():
    rng = np.random.default_rng(0)
    tgt = rng.uniform(-10, 10, (2000, 3))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler('z', 30, degrees=True).as_matrix()
    T[:3, 3] = [1.0, 2.0, 0.0]
    src = (tgt - T[:3, 3]) @ T[:3, :3]                               # so that T @ src == tgt
    src[:500] += 5.0                                                 # a quarter of the source moved away
    src_ok, tgt_ok = overlap_labels(src, tgt, T, 0.05)
    assert src_ok[500:].all() and src_ok[:500].mean() < 0.1
    assert tgt_ok.sum() >= 1500


@pytest.mark.slow
def test_real_and_simulated_mixed_with_gicp_refined_ground_truth(sim):
    kitti = KittiSequence(shared_data('kitti07_first4'))
    ds = PairDataset([kitti, sim], offsets=(3,), refine='gicp')
    assert len(ds) == 1 + 57
    first = ds[0]
    assert first['seq'] == 'kitti07_first4' and (first['i'], first['j']) == (0, 3)
    truth = kitti.relative_pose(0, 3)
    dt, dr = rte_m(first['T'], truth), rre_deg(first['T'], truth)
    assert dt < 0.02 and dr < 0.1
    assert ds[len(ds) - 1]['seq'] == sim.name


def test_bad_arguments():
    with pytest.raises(UserError):
        PairDataset([])
    with pytest.raises(UserError):
        PairDataset([Simulator(seed=1, frames=2)], refine='icp')


def test_benchmark_recipe_keeps_scenes_apart(tmp_path):
    from ptt_ros.data.splits import load_splits, pair_protocol
    splits = load_splits()
    assert set(splits) == {'train', 'val', 'test'} and all(splits.values())
    seeds = {name: {spec.seed for spec in specs} for name, specs in splits.items()}
    assert not seeds['train'] & seeds['val'] and not seeds['train'] & seeds['test'] and not seeds['val'] & seeds['test']
    assert {'hdl64', 'hdl32'} <= {spec.sensor for spec in splits['train']}
    assert pair_protocol('test') == {'min_distance': 10.0}
    bad = tmp_path / 'splits.yaml'
    bad.write_text('splits:\n  train:\n    - {sensor: hdl64, seeds: [1, 5]}\n  test:\n    - {sensor: vlp16, seeds: [5, 6]}\n')
    with pytest.raises(UserError, match='seed 5 is in both train and test'):
        load_splits(bad)
    bad.write_text('splits:\n  train:\n    - {sensor: hdl99, seeds: [1, 2]}\n')
    with pytest.raises(UserError, match='unknown sensor'):
        load_splits(bad)
