"""`ptt register` through its command line: every input format, --json, --out, --plot, map tiles, the errors; and
the launch file of register_node."""
import ast
import json
import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_data
from ptt_ros.cli import main
from ptt_ros.data.clouds import read_cloud

ROOT = Path(__file__).resolve().parents[1]
PTT = Path(sys.executable).parent / 'ptt'
REGISTER = ['--refine', 'gicp', '--device', 'cpu']
SOURCE, TARGET = 40, 65             # hdl64_city scans 10.8 m apart that the shipped weights register
CLOSE, CLOSE_TARGET = 40, 48        # 3 m apart: the format tests' pair, cropped to 40 m to stay quick


def city_scan(index, reach=None):
    """(N, 4) float32 scan of ../shared/data/real/hdl64_city, within `reach` m of the sensor when given."""
    points = read_cloud(shared_data('real/hdl64_city') / 'velodyne' / f'{index:06d}.bin')
    return points if reach is None else points[np.linalg.norm(points[:, :2], axis=1) <= reach]


def numbers(values):
    return ' '.join(repr(float(v)) for v in np.ravel(values))


def city_pose(index):
    from ptt_ros.data.kitti import KittiSequence
    return KittiSequence(shared_data('real/hdl64_city')).poses[index]


def register(capsys, *args):
    """Runs `ptt register ARGS` in this process; (exit code, stdout, stderr)."""
    capsys.readouterr()
    code = main(['register', *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def register_json(capsys, tmp_path, *args):
    path = tmp_path / 'result.json'
    code, out, err = register(capsys, *args, *REGISTER, '--json', path)
    assert code == 0, err
    return json.loads(path.read_text()), out


def fails(capsys, *args):
    """Runs `ptt register ARGS` expecting exit 2 with one error line; returns that line."""
    code, out, err = register(capsys, *args)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ptt register: error: '), err
    assert 'Traceback' not in err
    return lines[0]


# ---- writers independent of ptt_ros.data.clouds, so that the reader is checked against other programs ------------
def write_open3d(path, points, ascii_data):
    import open3d as o3d
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[:, :3].astype(np.float64)))
    assert o3d.io.write_point_cloud(str(path), cloud, write_ascii=ascii_data)


def write_pcd_with_intensity(path, points):
    header = ('VERSION .7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n'
              f'WIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(points)}\nDATA binary\n')
    path.write_bytes(header.encode() + points.astype('<f4').tobytes())


WRITERS = {
    'pcd-ascii': ('.pcd', lambda p, x: write_open3d(p, x, True)),
    'pcd-binary': ('.pcd', lambda p, x: write_open3d(p, x, False)),
    'pcd-intensity': ('.pcd', write_pcd_with_intensity),
    'ply-ascii': ('.ply', lambda p, x: write_open3d(p, x, True)),
    'ply-binary': ('.ply', lambda p, x: write_open3d(p, x, False)),
    'bin': ('.bin', lambda p, x: x.astype(np.float32).tofile(p)),
    'npy': ('.npy', lambda p, x: np.save(p, x[:, :3])),
    'npz': ('.npz', lambda p, x: np.savez(p, points=x)),
}


@pytest.fixture(scope='module')
def close_pair():
    return city_scan(CLOSE, reach=40), city_scan(CLOSE_TARGET, reach=40)


@pytest.fixture(scope='module')
def close_reference(close_pair, tmp_path_factory):
    """The close pair's transform from .npy files (exact float32 points)."""
    folder = tmp_path_factory.mktemp('reference')
    np.save(folder / 's.npy', close_pair[0])
    np.save(folder / 't.npy', close_pair[1])
    main(['register', str(folder / 's.npy'), str(folder / 't.npy'), *REGISTER, '--json', str(folder / 'r.json')])
    return np.array(json.loads((folder / 'r.json').read_text())['T_target_source'])


@pytest.mark.slow
@pytest.mark.parametrize('kind', WRITERS)
def test_every_file_format_registers(kind, close_pair, close_reference, tmp_path, capsys):
    suffix, write = WRITERS[kind]
    source, target = tmp_path / f'source{suffix}', tmp_path / f'target{suffix}'
    write(source, close_pair[0])
    write(target, close_pair[1])
    assert np.allclose(read_cloud(source)[:, :3], close_pair[0][:, :3], atol=1e-4)
    report, out = register_json(capsys, tmp_path, source, target)
    assert report['success'], report['reason']
    # ASCII files round the coordinates: the transform may move by a hair
    assert np.allclose(report['T_target_source'], close_reference, atol=5e-3)
    assert 'T_target_source:' in out and 'confidence:' in out and 'timings (ms):' in out


def test_readers_keep_intensity_and_drop_non_finite_points(tmp_path):
    points = np.random.default_rng(0).uniform(-20, 20, (500, 4)).astype(np.float32)
    points[7, 1] = np.nan
    write_pcd_with_intensity(tmp_path / 'c.pcd', points)
    read = read_cloud(tmp_path / 'c.pcd')
    assert read.shape == (499, 4)
    assert np.array_equal(read, np.delete(points, 7, axis=0))


@pytest.fixture(scope='module')
def city_bag(tmp_path_factory):
    """A bag with two hdl64_city scans (close pair) on /velodyne_points."""
    from ptt_ros.bag.from_kitti import sequence_to_bag

    class TwoScans:
        times = np.array([0.0, 0.8])

        def __len__(self):
            return 2

        def scan(self, i):
            return city_scan((CLOSE, CLOSE_TARGET)[i], reach=40)

    path = tmp_path_factory.mktemp('bag') / 'city'
    sequence_to_bag(TwoScans(), path, progress=False)
    return path


@pytest.mark.slow
def test_bag_messages_register_and_the_moved_source_is_npy(city_bag, close_reference, tmp_path, capsys):
    out = tmp_path / 'moved.npy'
    report, _ = register_json(capsys, tmp_path, f'{city_bag}:/velodyne_points:0', f'{city_bag}::-1', '--out', out)
    assert report['success'], report['reason']
    assert np.allclose(report['T_target_source'], close_reference, atol=1e-6)
    moved = np.load(out)
    T = np.array(report['T_target_source'])
    source = city_scan(CLOSE, reach=40)
    assert np.allclose(moved[:, :3], source[:, :3] @ T[:3, :3].T + T[:3, 3], atol=1e-3)
    assert 'a bag message' in fails(capsys, f'{city_bag}:/velodyne_points:0', f'{city_bag}::1', '--out',
                                    tmp_path / 'moved.pcd')


def test_bag_message_errors(city_bag, capsys):
    assert 'out of range' in fails(capsys, f'{city_bag}:/velodyne_points:2', f'{city_bag}::0')
    assert 'topic /nothing is not in' in fails(capsys, f'{city_bag}:/nothing:0', f'{city_bag}::0')
    assert 'whole-number INDEX' in fails(capsys, f'{city_bag}:/velodyne_points:first', f'{city_bag}::0')


@pytest.mark.slow
def test_the_command_gives_the_python_registrars_transform(tmp_path, capsys):
    """Two real scans 10 m apart: `ptt register` and Registrar.register with the same settings agree."""
    from ptt_ros import Registrar
    source, target = city_scan(SOURCE), city_scan(TARGET)
    folder = shared_data('real/hdl64_city') / 'velodyne'
    report, _ = register_json(capsys, tmp_path, folder / f'{SOURCE:06d}.bin', folder / f'{TARGET:06d}.bin')
    expected = Registrar.from_pretrained(device='cpu', refine='gicp').register(source, target)
    assert report['success'] and expected.success
    assert np.abs(np.array(report['T_target_source']) - expected.transform).max() < 1e-6
    assert report['confidence'] == pytest.approx(expected.confidence, abs=1e-6)
    assert report['target_mode'] == 'scan'
    reference = np.linalg.inv(city_pose(TARGET)) @ city_pose(SOURCE)
    assert np.linalg.norm(expected.transform[:3, 3] - reference[:3, 3]) < 0.3


@pytest.mark.slow
def test_json_out_and_plot(tmp_path, capsys):
    import matplotlib.image
    from ptt_ros.evaluation.plots import REGISTRATION_DPI, REGISTRATION_FIGSIZE
    source = tmp_path / 'source.pcd'
    write_open3d(source, city_scan(SOURCE), ascii_data=True)
    target = shared_data('real/hdl64_city') / 'velodyne' / f'{TARGET:06d}.bin'
    out, plot = tmp_path / 'moved.pcd', tmp_path / 'view.png'
    report, printed = register_json(capsys, tmp_path, source, target, '--out', out, '--plot', plot)
    assert {'T_target_source', 'translation_m', 'rotation_deg', 'success', 'reason', 'confidence',
            'overlap_share', 'timings_ms'} <= set(report)
    assert 0 < report['overlap_share'] <= 1 and report['timings_ms']['total'] > 0
    t = report['translation_m']
    assert f"x y z: {t['x']:.3f} {t['y']:.3f} {t['z']:.3f} m" in printed
    # the moved source keeps the source's format, ASCII PCD included
    assert b'DATA ascii' in out.read_bytes()[:400]
    T = np.array(report['T_target_source'])
    original = read_cloud(source)
    assert np.allclose(read_cloud(out), original @ T[:3, :3].T + T[:3, 3], atol=1e-3)
    image = matplotlib.image.imread(plot)
    width, height = (np.array(REGISTRATION_FIGSIZE) * REGISTRATION_DPI).astype(int)
    assert image.shape[:2] == (height, width)
    assert image[..., :3].std() > 0.05                              # not one colour
    blue = (image[..., 2] > image[..., 0] + 0.2).mean()                 # the target's points
    orange = (image[..., 0] > image[..., 2] + 0.2).mean()               # the source's
    assert blue > 0.005 and orange > 0.005, (blue, orange)


@pytest.mark.slow
def test_initial_guess_forms_agree(tmp_path, capsys):
    folder = shared_data('real/hdl64_city') / 'velodyne'
    source, target = folder / f'{SOURCE:06d}.bin', folder / f'{TARGET:06d}.bin'
    from ptt_ros.geometry import xyz_rpy
    guess = np.linalg.inv(city_pose(TARGET)) @ city_pose(SOURCE)
    x, y, z, *angles = xyz_rpy(guess)
    (tmp_path / 'guess.txt').write_text('\n'.join(numbers(row) for row in guess))
    matrix, _ = register_json(capsys, tmp_path, source, target, '--initial', tmp_path / 'guess.txt')
    six = numbers([x, y, z, *np.degrees(angles)])
    from_six, _ = register_json(capsys, tmp_path, source, target, '--initial', six)
    assert matrix['success']
    assert np.allclose(matrix['T_target_source'], from_six['T_target_source'], atol=1e-6)


@pytest.mark.slow
def test_a_map_tile_target_is_cropped_around_the_guess(tmp_path, capsys):
    """A tile of five scans in a frame 2 km away (the Registrar's range crop alone would keep nothing of it)."""
    from ptt_ros.geometry import planar_offset, transform_points
    shift = planar_offset(2000.0, -1500.0, 30.0)
    parts = [transform_points(city_scan(k), shift @ city_pose(k)) for k in (0, 20, 80, 90, 101)]
    np.save(tmp_path / 'tile.npy', np.concatenate(parts).astype(np.float32))
    truth = shift @ city_pose(SOURCE)
    guess = truth @ planar_offset(2.0, 1.0, 4.0)
    (tmp_path / 'guess.txt').write_text(numbers(guess))
    folder = shared_data('real/hdl64_city') / 'velodyne'
    report, printed = register_json(capsys, tmp_path, folder / f'{SOURCE:06d}.bin', tmp_path / 'tile.npy',
                                    '--initial', tmp_path / 'guess.txt', '--crop-margin', '0')
    assert report['target_mode'] == 'crop' and 'map target:' in printed
    assert report['success'], report['reason']
    T = np.array(report['T_target_source'])
    assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.3


def test_frame_target_modes():
    from ptt_ros.map_target import frame_target
    rng = np.random.default_rng(0)
    scan = rng.uniform(-50, 50, (2000, 3)).astype(np.float32)
    tile = rng.uniform(-250, 250, (20000, 3)).astype(np.float32)
    assert frame_target(scan, scan, None, 100.0).mode == 'scan'
    # a 120 m sensor's scan, 3 % of it beyond the 100 m range crop (a real 128-beam scan here: 1 %)
    ranges = np.concatenate([rng.uniform(2, 100, 1940), rng.uniform(100, 120, 60)])
    angles = rng.uniform(0, 2 * np.pi, len(ranges))
    far_reaching = np.stack([ranges * np.cos(angles), ranges * np.sin(angles), np.zeros_like(ranges)], axis=1)
    assert frame_target(scan, far_reaching, None, 100.0).mode == 'scan'
    assert frame_target(scan, scan, np.eye(4), 100.0).mode == 'scan'
    guess = np.eye(4)
    guess[:3, 3] = 100, -80, 0
    crop = frame_target(scan, tile, guess, 100.0, margin=10.0)
    assert crop.mode == 'crop' and crop.radius == pytest.approx(np.linalg.norm(scan[:, :2], axis=1).max() + 10)
    assert np.linalg.norm(crop.points[:, :2], axis=1).max() <= crop.radius
    assert np.allclose(crop.offset[:3, 3], [-100, 80, 0])
    whole = frame_target(scan, tile, None, 100.0)
    assert whole.mode == 'tile' and len(whole.points) == len(tile) and whole.radius > 300


# ---- bad input: one line, exit 2 ------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def good_scan(tmp_path_factory):
    path = tmp_path_factory.mktemp('good') / 'scan.npy'
    np.save(path, np.random.default_rng(1).uniform(-30, 30, (3000, 3)).astype(np.float32))
    return path


def test_unreadable_clouds_are_one_line_errors(tmp_path, good_scan, capsys):
    assert 'no such file' in fails(capsys, tmp_path / 'missing.pcd', good_scan)
    assert 'no such file' in fails(capsys, good_scan, tmp_path / 'missing.bin')
    (tmp_path / 'notes.txt').write_text('1 2 3\n')
    assert "unknown point cloud format '.txt'" in fails(capsys, tmp_path / 'notes.txt', good_scan)
    (tmp_path / 'junk.pcd').write_text('hello\n')
    assert 'not a PCD file' in fails(capsys, tmp_path / 'junk.pcd', good_scan)
    (tmp_path / 'junk.ply').write_text('hello\n')
    assert 'not a PLY file' in fails(capsys, tmp_path / 'junk.ply', good_scan)
    (tmp_path / 'junk.npy').write_bytes(b'\x93NUMPY garbage')
    assert 'unreadable .npy file' in fails(capsys, tmp_path / 'junk.npy', good_scan)
    (tmp_path / 'junk.npz').write_bytes(b'PK not a zip')
    assert 'unreadable .npz file' in fails(capsys, tmp_path / 'junk.npz', good_scan)
    (tmp_path / 'cut.bin').write_bytes(np.zeros(10, np.float32).tobytes()[:-2])
    assert 'whole number' in fails(capsys, tmp_path / 'cut.bin', good_scan)
    write_pcd_with_intensity(tmp_path / 'cut.pcd', np.zeros((100, 4), np.float32))
    (tmp_path / 'cut.pcd').write_bytes((tmp_path / 'cut.pcd').read_bytes()[:-100])
    assert 'truncated' in fails(capsys, tmp_path / 'cut.pcd', good_scan)
    np.save(tmp_path / 'flat.npy', np.zeros((10, 2)))
    assert 'expected an (N, 3+)' in fails(capsys, tmp_path / 'flat.npy', good_scan)


def test_empty_and_too_small_clouds(tmp_path, good_scan, capsys):
    np.save(tmp_path / 'empty.npy', np.zeros((0, 3), np.float32))
    assert 'no finite points' in fails(capsys, tmp_path / 'empty.npy', good_scan)
    np.save(tmp_path / 'nan.npy', np.full((500, 4), np.nan, np.float32))
    assert 'no finite points' in fails(capsys, good_scan, tmp_path / 'nan.npy')
    np.save(tmp_path / 'few.npy', np.random.default_rng(0).uniform(-10, 10, (60, 3)).astype(np.float32))
    line = fails(capsys, good_scan, tmp_path / 'few.npy', '--device', 'cpu')
    assert 'target' in line and '60 points after preprocessing' in line and 'needs at least 100' in line


@pytest.mark.parametrize('initial, message', [
    (['1', '2', '3'], '3 numbers'),
    (['a', 'b', 'c', 'd', 'e', 'f'], 'expected numbers'),
    ([' '.join(['2'] * 16)], 'last row'),
    ([' '.join(['1', '1', '0', '0', '0', '1', '0', '0', '0', '0', '1', '0'])], 'not a rotation'),
    (['1', '2', 'inf', '0', '0', '0'], 'finite'),
])
def test_bad_initial_guesses(initial, message, good_scan, capsys):
    assert message in fails(capsys, good_scan, good_scan, '--initial', *initial)


def test_bad_options(tmp_path, good_scan, capsys):
    assert 'give a .npy path' in fails(capsys, good_scan, good_scan, '--out', tmp_path / 'moved.ply')
    assert 'does not exist' in fails(capsys, good_scan, good_scan, '--json', tmp_path / 'no' / 'r.json')
    assert 'write a .png' in fails(capsys, good_scan, good_scan, '--plot', tmp_path / 'view.jpg')
    assert '--headings must be 0 or more' in fails(capsys, good_scan, good_scan, '--headings', '-1')
    assert 'does not exist' in fails(capsys, good_scan, good_scan, '--weights', tmp_path / 'none.pt')


def test_the_installed_command_exits_2_without_a_traceback(tmp_path):
    result = subprocess.run([str(PTT), 'register', str(tmp_path / 'missing.pcd'), str(tmp_path / 'b.pcd')],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip() == f'ptt register: error: {tmp_path / "missing.pcd"}: no such file'


def test_the_installed_command_writes_everything_before_it_ends(tmp_path):
    """The installed `ptt register` ends its process at once after a registration: its printout through a pipe
    and its --json and --out files are whole, and the exit code is 0."""
    src, tgt = tmp_path / 's.npy', tmp_path / 't.npy'
    np.save(src, city_scan(CLOSE, reach=40.0))
    np.save(tgt, city_scan(CLOSE_TARGET, reach=40.0))
    result = subprocess.run([str(PTT), 'register', str(src), str(tgt), *REGISTER, '--json', str(tmp_path / 'r.json'),
                             '--out', str(tmp_path / 'moved.npy')], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('T_target_source:') and 'timings (ms):' in result.stdout.splitlines()[-1]
    report = json.loads((tmp_path / 'r.json').read_text())
    assert report['success'] is True
    assert np.load(tmp_path / 'moved.npy').shape[1] >= 3


# ---- launch file ----------------------------------------------------------------------------------------------------
LAUNCH = ROOT / 'launch' / 'register_node.launch.py'


def _declared_arguments():
    tree = ast.parse(LAUNCH.read_text())
    names = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == 'PARAMETER_ARGUMENTS'
                                                for t in node.targets):
            names['parameters'] = set(ast.literal_eval(node.value))
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'DeclareLaunchArgument':
            first = node.args[0]
            if isinstance(first, ast.Constant):
                names.setdefault('literal', set()).add(first.value)
    return tree, names


def test_launch_file_arguments_are_node_parameters():
    from ptt_ros.ros.params import SPECS
    tree, names = _declared_arguments()
    assert names['parameters'] <= set(SPECS), names['parameters'] - set(SPECS)
    assert {'input_topic', 'source_topic', 'target_topic'} <= names['parameters']
    assert names['literal'] == {'params_file'}     # every other argument is declared from PARAMETER_ARGUMENTS
    functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    text = LAUNCH.read_text()
    assert "executable='register_node'" in text and "name='register_node'" in text   # the YAML's node name
    assert "'config'" in text and "'register_node.yaml'" in text and (ROOT / 'config' / 'register_node.yaml').is_file()


def test_setup_installs_the_launch_file(monkeypatch):
    import setuptools
    captured = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / 'setup.py'))
    installed = dict(captured['data_files'])
    assert 'launch/register_node.launch.py' in installed['share/ptt_ros/launch']
    assert all(os.path.isfile(ROOT / f) for files in installed.values() for f in files)
