"""Evaluation metrics against independent implementations (evo, KISS-ICP) on real KITTI seq 00 trajectories."""
import numpy as np
import pytest
from conftest import shared_data
from evo.core import metrics as evo_metrics
from evo.core import trajectory as evo_trajectory
from evo.tools import file_interface
from scipy.spatial.transform import Rotation

from ptt_ros.evaluation.odometry import ate_rmse, kitti_metrics, kitti_segment_errors, rpe
from ptt_ros.evaluation.pairwise import Thresholds, pair_errors, rre_deg, rte_m, summarize_pairs
from ptt_ros.evaluation.trajectory import read_trajectory, write_kitti, write_tum


def _read_kitti(path):
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3] = rows
    return poses


@pytest.fixture(scope='module', params=['ORB', 'SPTAM'])
def seq00(request):
    folder = shared_data('kitti_gt_poses')
    return _read_kitti(folder / 'KITTI_00_gt.txt'), _read_kitti(folder / f'KITTI_00_{request.param}.txt')


def _evo_paths(gt, est):
    return evo_trajectory.PosePath3D(poses_se3=list(gt)), evo_trajectory.PosePath3D(poses_se3=list(est))


def test_ate_matches_evo(seq00):
    gt, est = seq00
    ref, traj = _evo_paths(gt, est)
    traj.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    expected = ape.get_statistic(evo_metrics.StatisticsType.rmse)
    assert expected > 0.5  # a real estimate with metres of drift, not a trivial case
    assert ate_rmse(gt, est) == pytest.approx(expected, rel=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize('delta', [1, 10])
def test_rpe_matches_evo(seq00, delta):
    gt, est = seq00
    ours = rpe(gt, est, delta=delta)
    for relation, value in zip((evo_metrics.PoseRelation.translation_part,
                                evo_metrics.PoseRelation.rotation_angle_deg), ours):
        ref, traj = _evo_paths(gt, est)
        # every start frame i (evo's all_pairs=True; with all_pairs=False it steps by delta)
        metric = evo_metrics.RPE(relation, delta=delta, delta_unit=evo_metrics.Unit.frames, all_pairs=True)
        metric.process_data((ref, traj))
        assert value == pytest.approx(metric.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-9)


def test_kitti_segment_metrics_match_kiss_icp(seq00):
    kiss_metrics = pytest.importorskip('kiss_icp.metrics')
    gt, est = seq00
    t_rel, r_rel = kitti_metrics(gt, est)
    kiss_t, kiss_r_deg_per_m = kiss_metrics.sequence_error(gt, est)
    assert t_rel > 0.3
    assert t_rel == pytest.approx(kiss_t, rel=1e-5)
    # KISS-ICP evaluates the rotation angle in float with arccos; ours projects onto SO(3) first
    assert r_rel == pytest.approx(kiss_r_deg_per_m * 100.0, rel=2e-3)
    _, kiss_ate = kiss_metrics.absolute_trajectory_error(gt, est)
    assert ate_rmse(gt, est) == pytest.approx(kiss_ate, rel=1e-5)


def test_kitti_segments_known_drift():
    """A 1 % too long straight drive: t_rel = 1 %, r_rel = 0, and 800 m segments only where the drive allows."""
    gt = np.tile(np.eye(4), (1001, 1, 1))
    gt[:, 0, 3] = np.arange(1001) * 1.0  # 1 km straight, 1 m a frame
    est = gt.copy()
    est[:, 0, 3] *= 1.01
    # devkit: a segment of nominal length L ends at the first frame *beyond* L (here L + 1 m), error / L
    expected = [0.01 * (length + 1) / length for first in range(0, 1001, 10) for length in range(100, 801, 100)
                if first + length + 1 <= 1000]
    t_rel, r_rel = kitti_metrics(gt, est)
    assert t_rel == pytest.approx(100 * np.mean(expected), rel=1e-9) and r_rel == pytest.approx(0.0, abs=1e-9)
    segments = kitti_segment_errors(gt, est)
    assert set(segments[:, 3]) == {100.0 * k for k in range(1, 9)}
    assert segments[segments[:, 3] == 800.0, 0].max() < 200  # an 800 m segment must start in the first 200 m
    assert kitti_metrics(gt[:90], est[:90]) == (None, None)


def test_pairwise_errors_known_values():
    rng = np.random.default_rng(3)
    truth = np.tile(np.eye(4), (3, 1, 1))
    truth[:, :3, 3] = rng.normal(size=(3, 3))
    est = truth.copy()
    angles = np.array([1.0, 4.9, 7.0])
    axis = rng.normal(size=(3, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    est[:, :3, :3] = Rotation.from_rotvec(np.radians(angles)[:, None] * axis).as_matrix() @ truth[:, :3, :3]
    est[:, :3, 3] += np.array([[0.1, 0, 0], [0, 2.5, 0], [0, 0, 0.3]])
    np.testing.assert_allclose(rre_deg(est, truth), angles, atol=1e-9)
    np.testing.assert_allclose(rte_m(est, truth), [0.1, 2.5, 0.3], atol=1e-12)
    rre, rte, success = pair_errors(est, truth)
    assert success.tolist() == [True, False, False]
    assert pair_errors(est, truth, Thresholds(rre_max_deg=8, rte_max_m=3))[2].tolist() == [True, True, True]
    summary = summarize_pairs(rre, rte, success)
    assert summary['RR'] == pytest.approx(1 / 3) and summary['RTE_m'] == pytest.approx(0.1)
    assert summarize_pairs(rre, rte, np.zeros(3, bool))['RRE_deg'] is None


def test_trajectory_files_read_by_evo(seq00, tmp_path):
    gt, _ = seq00
    poses = gt[:200]
    stamps = np.arange(200) * 0.1 + 1.5
    write_kitti(tmp_path / 'a_kitti.txt', poses)
    write_tum(tmp_path / 'a_tum.txt', stamps, poses)
    kitti = file_interface.read_kitti_poses_file(str(tmp_path / 'a_kitti.txt'))
    tum = file_interface.read_tum_trajectory_file(str(tmp_path / 'a_tum.txt'))
    np.testing.assert_allclose(np.stack(kitti.poses_se3), poses, atol=1e-6)
    np.testing.assert_allclose(np.stack(tum.poses_se3), poses, atol=1e-6)
    np.testing.assert_allclose(tum.timestamps, stamps, atol=1e-9)
    assert read_trajectory(tmp_path / 'a_kitti.txt')[0] is None
    read_stamps, read_poses = read_trajectory(tmp_path / 'a_tum.txt')
    np.testing.assert_allclose(read_stamps, stamps) and np.testing.assert_allclose(read_poses, poses, atol=1e-6)
