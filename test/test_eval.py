"""`ptt eval` end to end: simulated MCAP / sqlite3 / ROS 1 bags and KITTI folders, real and simulated."""
import csv
import json
import numpy as np
import pytest
from conftest import shared_data
from evo.core import metrics as evo_metrics
from evo.tools import file_interface
from rosbags.convert import convert
from rosbags.typesys import Stores, get_typestore

from ptt_ros.bag.from_kitti import sequence_to_bag
from ptt_ros.cli import main
from ptt_ros.data.sim.simulator import Simulator

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

METHOD_KEYS = {'pairs', 'RR', 'RRE_deg', 'RTE_m', 'RRE_deg_median', 'RTE_m_median', 'latency_ms_median',
               'failures_flagged', 't_rel_pct', 'r_rel_deg_per_100m', 'ate_rmse_m', 'accepted_right',
               'accepted_wrong', 'rejected'}
FRAMES = 12


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    """A 12-scan simulated HDL-64E drive as an MCAP bag, with its in-memory simulator."""
    sim = Simulator(seed=1, sensor='hdl64', frames=FRAMES)
    out = tmp_path_factory.mktemp('sim') / 'drive'
    sequence_to_bag(sim, out, poses=sim.poses, progress=False)
    return out, sim


def _eval(tmp_path, *args):
    out = tmp_path / 'eval'
    assert main(['eval', *map(str, args), '--out', str(out), '--quiet']) == 0
    return json.loads((out / 'metrics.json').read_text()), out


def test_eval_simulated_mcap(sim_bag, tmp_path, capsys):
    bag, sim = sim_bag
    metrics, out = _eval(tmp_path, bag, '--method', 'gicp,kiss-icp')
    printed = capsys.readouterr().out
    assert '| RR (%) |' in printed and str(out / 'report.md') in printed
    assert metrics['pairs'] == 'consecutive' and metrics['frames'] == FRAMES
    assert set(metrics['methods']) == {'gicp', 'kiss-icp'}
    for name, entry in metrics['methods'].items():
        assert METHOD_KEYS <= set(entry), name
        assert entry['pairs'] == FRAMES - 1
        assert entry['RR'] >= 0.9, (name, entry)        # easy consecutive pairs of a clean simulation
        assert entry['RTE_m'] < 0.3 and entry['RRE_deg'] < 1.0
        assert entry['latency_ms_median'] > 0
        assert entry['accepted_right'] + entry['accepted_wrong'] + entry['rejected'] == entry['pairs']
        assert entry['rejected'] == entry['failures_flagged']
        assert entry['accepted_right'] <= round(entry['RR'] * entry['pairs'])
        assert entry['t_rel_pct'] is None and entry['r_rel_deg_per_100m'] is None  # ~10 m drive
    assert any('null' in note for note in metrics['notes'])
    expected = {'metrics.json', 'pairs.csv', 'report.md', 'trajectories.png', 'errors.png', 'gt_kitti.txt',
                'gt_tum.txt', 'gicp_kitti.txt', 'gicp_tum.txt', 'kiss-icp_kitti.txt', 'kiss-icp_tum.txt'}
    assert {p.name for p in out.iterdir()} == expected
    assert (out / 'trajectories.png').read_bytes()[:4] == b'\x89PNG'
    report = (out / 'report.md').read_text()
    assert '| metric | gicp | kiss-icp |' in report and '![trajectories](trajectories.png)' in report

    # pairs.csv agrees with metrics.json
    rows = list(csv.DictReader(open(out / 'pairs.csv')))
    assert len(rows) == 2 * (FRAMES - 1)
    gicp = [r for r in rows if r['method'] == 'gicp']
    ok = [float(r['rte_m']) for r in gicp if r['success'] == '1']
    assert np.mean(ok) == pytest.approx(metrics['methods']['gicp']['RTE_m'], abs=1e-6)  # CSV: 6 decimals
    assert [int(r['source_index']) for r in gicp] == list(range(1, FRAMES))

    # evo reads the written trajectories and finds the same ATE; ground truth equals the simulator's poses
    gt = file_interface.read_kitti_poses_file(str(out / 'gt_kitti.txt'))
    np.testing.assert_allclose(np.stack(gt.poses_se3), sim.poses, atol=1e-6)
    for name in ('gicp', 'kiss-icp'):
        est = file_interface.read_tum_trajectory_file(str(out / f'{name}_tum.txt'))
        np.testing.assert_allclose(est.timestamps, sim.times, atol=1e-6)
        est.align(gt, correct_scale=False)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((gt, est))
        assert ape.get_statistic(evo_metrics.StatisticsType.rmse) == \
            pytest.approx(metrics['methods'][name]['ate_rmse_m'], abs=1e-5)


@pytest.mark.parametrize('container', ['sqlite3', 'ros1'])
def test_eval_other_containers_match_mcap(sim_bag, tmp_path, container):
    """The same drive stored as sqlite3 rosbag2 or as a ROS 1 bag gives the same frames and ground truth."""
    bag, _ = sim_bag
    if container == 'ros1':
        other = tmp_path / 'drive.bag'
        convert([bag], other, 'sqlite3', 8, None, 'file', get_typestore(Stores.ROS2_JAZZY), None, [], [], [], [])
    else:
        other = tmp_path / 'drive_sqlite'
        convert([bag], other, 'sqlite3', 9, None, 'file', get_typestore(Stores.ROS2_JAZZY), None, [], [], [], [])
    reference, ref_out = _eval(tmp_path / 'a', bag, '--method', 'kiss-icp')
    metrics, out = _eval(tmp_path / 'b', other, '--method', 'kiss-icp')
    assert (out / 'gt_tum.txt').read_text() == (ref_out / 'gt_tum.txt').read_text()
    for key in ('RR', 'RRE_deg', 'RTE_m', 'ate_rmse_m'):
        assert metrics['methods']['kiss-icp'][key] == pytest.approx(reference['methods']['kiss-icp'][key],
                                                                    rel=1e-6)


def test_eval_real_kitti_folder_and_bag(tmp_path):
    """Real KITTI scans: the folder and its bag give the same ground truth and kiss-icp results."""
    folder = shared_data('kitti07_first4')
    metrics, out = _eval(tmp_path / 'dir', folder, '--method', 'kiss-icp,gicp')
    assert metrics['frames'] == 4 and 'KITTI folder' in metrics['input']
    for entry in metrics['methods'].values():
        assert entry['RR'] == 1.0 and entry['RTE_m'] < 0.1   # ~9 cm steps straight ahead
    bag = tmp_path / 'bag'
    assert main(['bag', 'from-kitti', str(folder), '--out', str(bag), '--quiet']) == 0
    from_bag, bag_out = _eval(tmp_path / 'bag_eval', bag, '--method', 'kiss-icp')
    np.testing.assert_allclose(np.loadtxt(bag_out / 'gt_kitti.txt'), np.loadtxt(out / 'gt_kitti.txt'), atol=1e-6)
    assert from_bag['methods']['kiss-icp']['RTE_m'] == pytest.approx(metrics['methods']['kiss-icp']['RTE_m'],
                                                                     rel=1e-6)


def test_eval_simulated_kitti_folder_with_times(tmp_path):
    from ptt_ros.data.sim.simulator import simulate_sequence
    folder = simulate_sequence(tmp_path / 'seq', sensor='vlp16', frames=6, seed=3)
    metrics, out = _eval(tmp_path, folder, '--method', 'gicp', '--pairs', '2')
    assert metrics['frames'] == 3 and metrics['methods']['gicp']['pairs'] == 2
    stamps = np.loadtxt(out / 'gt_tum.txt')[:, 0]
    np.testing.assert_allclose(stamps, np.loadtxt(folder / 'times.txt')[[0, 2, 4]], atol=1e-6)


def test_eval_distance_pairs_and_thresholds(sim_bag, tmp_path):
    bag, sim = sim_bag
    step = float(np.linalg.norm(sim.poses[-1][:3, 3])) / 3  # about three chain pairs over the drive
    metrics, out = _eval(tmp_path, bag, '--method', 'gicp', '--pairs', f'{step:.2f}m', '--rre-max', '0.0001',
                         '--rte-max', '0.0001')
    rows = list(csv.DictReader(open(out / 'pairs.csv')))
    for row in rows:
        i, j = int(row['target_index']), int(row['source_index'])
        gap = np.linalg.norm(sim.poses[j][:3, 3] - sim.poses[i][:3, 3])
        previous = np.linalg.norm(sim.poses[j - 1][:3, 3] - sim.poses[i][:3, 3])
        assert gap >= step - 1e-6 > previous  # the first frame at least `step` away
    assert 2 <= len(rows) <= 4
    assert metrics['methods']['gicp']['RR'] == 0.0 and metrics['methods']['gicp']['RRE_deg'] is None
    assert metrics['thresholds'] == {'rre_max_deg': 0.0001, 'rte_max_m': 0.0001}


def test_eval_gt_poses_files(sim_bag, tmp_path):
    """Ground truth from a KITTI file (one pose a scan) or a TUM file (by stamp) instead of the bag topic."""
    bag, sim = sim_bag
    reference, ref_out = _eval(tmp_path / 'topic', bag, '--method', 'kiss-icp')
    for name in ('gt_kitti.txt', 'gt_tum.txt'):
        metrics, out = _eval(tmp_path / name, bag, '--method', 'kiss-icp', '--gt-poses', ref_out / name)
        assert 'ground truth ' + str(ref_out / name) in metrics['input']
        assert metrics['methods']['kiss-icp']['RTE_m'] == \
            pytest.approx(reference['methods']['kiss-icp']['RTE_m'], rel=1e-5)


def test_output_into_existing_folder_keeps_other_files(sim_bag, tmp_path):
    bag, _ = sim_bag
    out = tmp_path / 'eval'
    out.mkdir()
    (out / 'notes.txt').write_text('mine')
    _eval(tmp_path, bag, '--method', 'kiss-icp')
    assert (out / 'notes.txt').read_text() == 'mine' and (out / 'metrics.json').is_file()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.')] == []


def test_ptt_methods_are_wired(tmp_path):
    """ptt / ptt+gicp run through the Registrar (an untrained CPU-profile network: wiring, not accuracy)."""
    torch = pytest.importorskip('torch')
    from ptt_ros.data.sim.simulator import simulate_sequence
    from ptt_ros.model import PointTreeTransformer, PTTConfig
    from ptt_ros.weights import save_weights
    torch.manual_seed(0)
    weights = tmp_path / 'untrained.pt'
    save_weights(PointTreeTransformer(PTTConfig.cpu()), weights)
    folder = simulate_sequence(tmp_path / 'seq', sensor='vlp16', frames=3, seed=2)
    metrics, out = _eval(tmp_path, folder, '--method', 'ptt,ptt+gicp', '--device', 'cpu', '--weights', weights)
    for name in ('ptt', 'ptt+gicp'):
        entry = metrics['methods'][name]
        assert entry['pairs'] == 2 and entry['latency_ms_median'] > 0
        assert 0 <= entry['failures_flagged'] <= 2
        assert len(np.loadtxt(out / f'{name}_kitti.txt')) == 3


def test_ptt_method_flags_a_scan_too_sparse_to_register(tmp_path):
    """A scan with too few points is flagged (identity) and the last good scan stays the next target."""
    torch = pytest.importorskip('torch')
    from ptt_ros.evaluation.methods import PttMethod
    from ptt_ros.model import PointTreeTransformer, PTTConfig
    from ptt_ros.weights import save_weights
    torch.manual_seed(0)
    save_weights(PointTreeTransformer(PTTConfig.cpu()), tmp_path / 'w.pt')
    method = PttMethod(refine='none', weights=tmp_path / 'w.pt', device='cpu')
    cloud = np.random.default_rng(0).normal(scale=10, size=(4000, 4)).astype(np.float32)
    assert not method.step(cloud).flagged
    kept = method._previous
    sparse = method.step(cloud[:20])
    assert sparse.flagged and np.array_equal(sparse.relative, np.eye(4)) and method._previous is kept
    assert method.step(cloud).relative.shape == (4, 4)


def test_eval_global_baselines_on_real_scans_without_an_initial_guess(tmp_path):
    """fpfh and kiss-matcher register real KITTI scans to the previous one, from no guess at all."""
    metrics, _ = _eval(tmp_path, shared_data('kitti07_first4'), '--method', 'fpfh,kiss-matcher', '--pairs', '3')
    for name in ('fpfh', 'kiss-matcher'):
        entry = metrics['methods'][name]
        assert entry['pairs'] == 1 and entry['RR'] == 1.0, (name, entry)
        assert entry['RTE_m'] < 0.3 and entry['failures_flagged'] == 0


def test_eval_config_file_reaches_the_ptt_methods(sim_bag, tmp_path, capsys):
    from ptt_ros.evaluation.methods import make_method
    from ptt_ros.registrar.config import RegistrarConfig
    config = RegistrarConfig().with_values({'search.headings': 2, 'gates.min_confidence': 0.3})
    assert make_method('ptt', config=config).registrar.config.search.headings == 2
    assert make_method('ptt+gicp', config=config).registrar.config.gates.min_confidence == 0.3
    path = tmp_path / 'registrar.yaml'
    path.write_text('search: {headings: two}\n')
    bag, _ = sim_bag
    assert main(['eval', str(bag), '--method', 'ptt', '--config', str(path), '--out', str(tmp_path / 'e')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('ptt eval: error: search.headings') and '\n' not in err


def test_eval_negatives_scores_scans_far_apart_and_needs_them(tmp_path, capsys):
    """--negatives N registers N pairs of evaluated scans more than 100 m apart; ptt rejects them, the table shows
    the counts; a drive without such scans is a one-line error."""
    from ptt_ros.data.sim.simulator import simulate_sequence
    folder = simulate_sequence(tmp_path / 'seq', sensor='vlp16', frames=150, seed=4)
    metrics, out = _eval(tmp_path, folder, '--method', 'ptt,kiss-icp', '--pairs', '30', '--negatives', '4')
    for name in ('ptt', 'kiss-icp'):
        assert metrics['methods'][name]['negatives'] == 4
    assert metrics['methods']['ptt']['negatives_rejected'] == 4
    assert metrics['methods']['kiss-icp']['negatives_rejected'] == 0      # it never flags a step
    assert '| negatives rejected | 4 | 0 |' in (out / 'report.md').read_text()
    short = simulate_sequence(tmp_path / 'short_seq', sensor='vlp16', frames=8, seed=4)
    capsys.readouterr()
    assert main(['eval', str(short), '--method', 'gicp', '--negatives', '3', '--quiet',
                 '--out', str(tmp_path / 'e')]) == 2
    err = capsys.readouterr().err.strip()
    assert 'no two evaluated scans lie more than 100 m apart' in err and '\n' not in err


def test_ptt_odometry_tracks_a_real_drive_as_the_node_does(tmp_path):
    """ptt-odometry (ScanOdometry at the node's defaults, the shipped weights) on real city scans: every step
    registered and none flagged; a scan too sparse to register is flagged and the next step goes on from the last
    good frame."""
    from ptt_ros.evaluation.methods import PttOdometryMethod
    from ptt_ros.data.kitti import KittiSequence
    folder = shared_data('real/hdl64_city')
    sub = tmp_path / 'city'
    (sub / 'velodyne').mkdir(parents=True)
    seq = KittiSequence(folder)
    for k in range(6):   # a 2.4 m stretch; every scan of it
        seq.scan(k).astype(np.float32).tofile(sub / 'velodyne' / f'{k:06d}.bin')
    np.savetxt(sub / 'poses.txt', np.stack([p[:3].reshape(-1) for p in seq.poses[:6]]))
    metrics, out = _eval(tmp_path, sub, '--method', 'ptt-odometry')
    entry = metrics['methods']['ptt-odometry']
    assert entry['pairs'] == 5 and entry['RR'] == 1.0 and entry['failures_flagged'] == 0
    assert entry['RTE_m'] < 0.1 and len(np.loadtxt(out / 'ptt-odometry_kitti.txt')) == 6
    method = PttOdometryMethod()
    first, second = seq.scan(0), seq.scan(2)
    assert not method.step(first, 0.0).flagged
    sparse = method.step(first[:20], 0.1)
    assert sparse.flagged and np.array_equal(sparse.relative, np.eye(4))
    step = method.step(second, 0.2)       # from scan 0, where the sparse frame stayed: about 0.8 m ahead
    reference = np.linalg.inv(seq.poses[0]) @ seq.poses[2]
    assert not step.flagged and np.linalg.norm(step.relative[:3, 3] - reference[:3, 3]) < 0.2
