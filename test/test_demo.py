"""`ptt demo` end to end on a tiny drive (the default 40-scan HDL-64E drive is what `make demo` runs)."""
import json

from ptt_ros.bag.reader import BagReader
from ptt_ros.cli import main
import pytest

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out


def _demo(tmp_path, capsys, *args):
    out = tmp_path / 'demo'
    assert main(['demo', '--out', str(out), '--frames', '3', '--sensor', 'vlp16', '--quiet', *map(str, args)]) == 0
    return out, capsys.readouterr().out


def test_demo_with_ptt(tmp_path, capsys):
    """ptt+gicp and ptt-odometry against kiss-icp, here with an untrained network (wiring, not accuracy)."""
    import torch

    from ptt_ros.model import PointTreeTransformer, PTTConfig
    from ptt_ros.weights import save_weights
    torch.manual_seed(0)
    weights = tmp_path / 'untrained.pt'
    save_weights(PointTreeTransformer(PTTConfig.cpu()), weights)
    out, printed = _demo(tmp_path, capsys, '--weights', weights, '--device', 'cpu')
    assert '| metric | ptt+gicp | ptt-odometry | kiss-icp |' in printed
    assert str(out / 'eval' / 'report.md') in printed and str(out / 'eval' / 'trajectories.png') in printed
    metrics = json.loads((out / 'eval' / 'metrics.json').read_text())
    assert set(metrics['methods']) == {'ptt+gicp', 'ptt-odometry', 'kiss-icp'} and metrics['frames'] == 3
    with BagReader(out / 'drive') as bag:
        assert bag.topics['/velodyne_points'].count == 3 and bag.topics['/ground_truth'].count == 3
    assert (out / 'drive' / 'drive.mcap').is_file()


def test_demo_falls_back_without_weights_and_reruns(tmp_path, capsys):
    missing = tmp_path / 'none.pt'
    out, printed = _demo(tmp_path, capsys, '--weights', missing)
    assert f'no weights file {missing}; evaluating gicp,kiss-icp instead' in printed
    assert '| metric | gicp | kiss-icp |' in printed
    first = json.loads((out / 'eval' / 'metrics.json').read_text())
    out, printed = _demo(tmp_path, capsys, '--weights', missing, '--seed', '5')  # same folder again
    second = json.loads((out / 'eval' / 'metrics.json').read_text())
    assert first['frames'] == second['frames'] == 3
    assert first['methods']['kiss-icp'] != second['methods']['kiss-icp']  # a new drive was simulated
    assert sorted(p.name for p in out.iterdir()) == ['drive', 'eval']


def test_demo_bad_arguments(tmp_path, capsys):
    assert main(['demo', '--out', '', '--quiet']) == 2
    assert 'empty' in capsys.readouterr().err
    assert main(['demo', '--out', str(tmp_path / 'd'), '--frames', '1', '--quiet']) == 2
    assert '--frames must be at least 2' in capsys.readouterr().err
    assert not (tmp_path / 'd').exists()
