"""The package builds with colcon and installs what `ros2 run ptt_ros ...` finds."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / 'colcon'


@pytest.fixture(scope='module')
def colcon_workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    (ws / 'src').mkdir()
    dest = ws / 'src' / 'ptt_ros'
    shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info', '.pytest_cache', 'runs'))
    result = subprocess.run([str(COLCON), 'build', '--packages-select', 'ptt_ros'], cwd=ws,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws


def test_colcon_installs_executables_and_share(colcon_workspace):
    prefix = colcon_workspace / 'install' / 'ptt_ros'
    assert (prefix / 'share/ament_index/resource_index/packages/ptt_ros').is_file()
    assert (prefix / 'share/ptt_ros/package.xml').is_file()
    installed_configs = {p.name for p in (prefix / 'share/ptt_ros/config').iterdir()}
    assert {p.name for p in (ROOT / 'config').iterdir()} <= installed_configs
    assert (prefix / 'share/ptt_ros/launch/register_node.launch.py').is_file()   # for `ros2 launch ptt_ros ...`
    for exe in ('register_node', 'ptt'):
        path = prefix / 'lib/ptt_ros' / exe
        assert path.is_file(), path
        result = subprocess.run([sys.executable, str(path), '--help'], capture_output=True, text=True,
                                timeout=120, env=_env(colcon_workspace))
        assert result.returncode == 0, result.stderr[-2000:]
        assert 'usage' in result.stdout.lower()


def test_colcon_test_runs_pytest(colcon_workspace):
    ws = colcon_workspace
    result = subprocess.run(
        [str(COLCON), 'test', '--packages-select', 'ptt_ros', '--pytest-args', '-k', 'test_errors_module', '-p',
         'no:cacheprovider'],
        cwd=ws, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    xml = list((ws / 'build' / 'ptt_ros').glob('**/pytest.xml'))
    assert xml, 'colcon test wrote no pytest result'
    assert 'testcase' in xml[0].read_text()


def _env(ws):
    import os
    env = dict(os.environ)
    site = next((ws / 'install' / 'ptt_ros' / 'lib').glob('python3*/site-packages'))
    env['PYTHONPATH'] = f"{site}:{env.get('PYTHONPATH', '')}"
    return env


@pytest.mark.parametrize('user_setting, expected', [(None, 1), ('2', 2)])
def test_importing_ptt_ros_puts_numpy_blas_on_one_thread(user_setting, expected):
    """numpy loaded first (as torch does), then ptt_ros: numpy's OpenBLAS runs on one thread unless the user chose."""
    code = ('import numpy, ptt_ros; from threadpoolctl import threadpool_info; '
            'print(min(d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"))')
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    if user_setting:
        env['OPENBLAS_NUM_THREADS'] = user_setting
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) == min(expected, os.cpu_count())
