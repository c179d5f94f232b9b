"""LiDAR simulator: determinism, ground-truth poses, sensor beam layouts, the solid-state rosette, indoor scenes,
KITTI round trip, the `ptt sim` CLI."""
import numpy as np
import open3d as o3d
import pytest
import small_gicp

from ptt_ros.cli import main
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.sim import SENSORS, Simulator, simulate_sequence
from ptt_ros.data.sim.route import STYLE_NAMES, Terrain, make_route
from ptt_ros.data.sim.trajectory import drive
from ptt_ros.errors import UserError
from ptt_ros.evaluation.pairwise import rre_deg, rte_m


@pytest.fixture(scope='module')
def sim():
    return Simulator(seed=11, sensor='hdl64', frames=8, styles=['urban', 'suburban'])


def _transform(points, T):
    return points[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]


def _mesh_distance(sim, world_points):
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(sim.mesh[0]), o3d.core.Tensor(sim.mesh[1]))
    return scene.compute_distance(o3d.core.Tensor(world_points.astype(np.float32))).numpy()


def _point_to_plane(src_in_tgt, tgt):
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt[:, :3].astype(np.float64)))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    tree = o3d.geometry.KDTreeFlann(cloud)
    pts, normals = np.asarray(cloud.points), np.asarray(cloud.normals)
    sample = src_in_tgt[::20]
    nearest = np.array([tree.search_knn_vector_3d(p, 1)[1][0] for p in sample])
    return np.abs(np.einsum('ij,ij->i', sample - pts[nearest], normals[nearest]))


@pytest.mark.slow
def test_same_seed_bit_identical_and_other_seed_differs(sim):
    again = Simulator(seed=11, sensor='hdl64', frames=8, styles=['urban', 'suburban'])
    for i in (0, 7):
        a, b = sim.scan(i), again.scan(i)
        assert a.dtype == np.float32 and a.shape[1] == 4
        assert a.tobytes() == b.tobytes()
    assert np.array_equal(sim.poses, again.poses)
    other = Simulator(seed=12, sensor='hdl64', frames=8, styles=['urban', 'suburban'])
    assert not np.array_equal(other.mesh[0][:1000], sim.mesh[0][:1000])
    assert not np.allclose(other.poses[-1], sim.poses[-1])
    assert len(other.scan(0)) != len(sim.scan(0))


def test_scan_looks_like_an_hdl64_scan(sim):
    points = sim.scan(3)
    r = np.linalg.norm(points[:, :3], axis=1)
    assert 90_000 < len(points) < 133_300          # KITTI HDL-64E scans hold ~120k points
    assert r.max() <= SENSORS['hdl64'].max_range + 0.5 and np.median(r) < 20.0
    assert 0.0 <= points[:, 3].min() and points[:, 3].max() < 1.0
    assert 0.15 < np.median(points[:, 3]) < 0.5      # KITTI: median intensity ~0.3
    assert 0.3 < np.mean(points[:, 2] < -1.4) < 0.85  # ground share (KITTI seq 07: 0.48)


@pytest.mark.slow
def test_scans_lie_on_the_scene_at_their_world_pose(sim):
    for i in (0, 6):
        world = _transform(sim.scan(i), sim.world_poses[i])
        dist = _mesh_distance(sim, world)
        assert np.median(dist) < SENSORS['hdl64'].range_sigma + 0.01
        assert np.mean(dist < 0.1) > 0.9


@pytest.mark.slow
def test_ground_truth_relative_pose_aligns_static_surfaces(sim):
    tgt, src = sim.scan(1), sim.scan(7)
    T = sim.relative_pose(1, 7)
    assert np.linalg.norm(T[:3, 3]) > 0.2, 'the vehicle should move between the scans'
    sigma = SENSORS['hdl64'].range_sigma
    assert np.median(_point_to_plane(_transform(src, T), tgt)) <= sigma + 0.02
    wrong = T.copy()
    wrong[:3, 3] += [0.0, 0.15, 0.1]
    assert np.median(_point_to_plane(_transform(src, wrong), tgt)) > sigma + 0.02
    est = small_gicp.align(tgt[:, :3].astype(np.float64), src[:, :3].astype(np.float64), T,
                           downsampling_resolution=0.25, num_threads=2).T_target_source
    dt, dr = rte_m(est, T), rre_deg(est, T)
    assert dt < 0.02 and dr < 0.1, (dt, dr)


@pytest.mark.parametrize('name', sorted(n for n, s in SENSORS.items() if s.pattern == 'spinning'))
def test_sensor_beam_layout_and_range(name):
    sensor = SENSORS[name]
    sim = Simulator(seed=5, sensor=name, frames=1)
    points = sim.scan(0)
    assert 0.3 * sensor.beams * sensor.columns < len(points) <= sensor.beams * sensor.columns
    elevation = np.degrees(np.arctan2(points[:, 2], np.linalg.norm(points[:, :2], axis=1)))
    table = np.asarray(sensor.elevations_deg)
    ring = np.abs(elevation[:, None] - table[None]).argmin(1)
    assert np.abs(elevation - table[ring]).max() < 0.01
    assert len(np.unique(ring)) >= 0.75 * sensor.beams
    assert np.linalg.norm(points[:, :3], axis=1).max() <= sensor.max_range + 0.5


def test_motion_distortion_points_stay_on_the_scene():
    raw = Simulator(seed=11, sensor='vlp16', frames=4, distortion=True)
    deskewed = Simulator(seed=11, sensor='vlp16', frames=4)
    assert not np.array_equal(raw.scan(3), deskewed.scan(3))
    dist = _mesh_distance(raw, _transform(raw.scan(3), raw.world_poses[3]))
    assert np.median(dist) < SENSORS['vlp16'].range_sigma + 0.01


def test_drives_turn_stop_and_keep_speed_limits():
    yaw_changes, stopped = [], []
    for seed in range(6):
        rng = np.random.default_rng([seed, 0])
        route = make_route(rng, 1500.0)
        poses = drive(route, Terrain(np.random.default_rng(seed)), np.random.default_rng(seed), 600, 1.73)
        step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
        assert step.max() <= 2.05                       # <= 20 m/s at 10 Hz
        yaw = np.unwrap(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
        yaw_changes.append(np.degrees(np.abs(yaw[-1] - yaw[0])) if len(yaw) else 0)
        stopped.append(np.mean(step < 0.01))
        roll_pitch = np.degrees(np.arccos(np.clip(poses[:, 2, 2], -1, 1)))
        assert roll_pitch.max() < 6.0
    assert max(yaw_changes) > 60.0, yaw_changes
    assert max(stopped) > 0.0, stopped


def test_styles_vary_by_seed_and_can_be_restricted():
    seen = set()
    for seed in range(12):
        seen |= set(make_route(np.random.default_rng([seed, 0]), 2000.0).style.tolist())
    assert len(seen) == len(STYLE_NAMES)
    walls = make_route(np.random.default_rng(0), 800.0, styles=['walls'])
    assert set(walls.style.tolist()) == {STYLE_NAMES.index('walls')}
    with pytest.raises(UserError, match='unknown street style'):
        Simulator(seed=1, frames=1, styles=['mall'])


@pytest.mark.slow
def test_simulated_folder_round_trips_through_the_reader(tmp_path):
    out = simulate_sequence(tmp_path / 'seq', sensor='vlp16', frames=3, seed=4)
    seq = KittiSequence(out)
    sim = Simulator(seed=4, sensor='vlp16', frames=3)
    assert len(seq) == 3
    for i in range(3):
        assert seq.scan(i).tobytes() == sim.scan(i).tobytes()
    assert np.allclose(seq.poses, sim.poses, atol=1e-7)
    assert np.allclose(seq.times, [0.0, 0.1, 0.2])
    assert np.allclose(seq.relative_pose(0, 2), sim.relative_pose(0, 2), atol=1e-7)
    assert (out / 'calib.txt').read_text().startswith('Tr: ')


@pytest.mark.slow
def test_cli_writes_refuses_overwrite_and_reports_bad_args(tmp_path, capsys):
    out = tmp_path / 'drive'
    assert main(['sim', '--sensor', 'vlp16', '--frames', '2', '--seed', '3', '--out', str(out), '--quiet']) == 0
    assert sorted(p.name for p in (out / 'velodyne').iterdir()) == ['000000.bin', '000001.bin']
    first = (out / 'velodyne' / '000001.bin').read_bytes()
    capsys.readouterr()
    assert main(['sim', '--sensor', 'vlp16', '--frames', '2', '--seed', '3', '--out', str(out), '--quiet']) == 2
    err = capsys.readouterr().err
    assert 'not empty' in err and err.count('\n') == 1
    assert main(['sim', '--sensor', 'vlp16', '--frames', '2', '--seed', '3', '--out', str(out), '--quiet',
                 '--force']) == 0
    assert (out / 'velodyne' / '000001.bin').read_bytes() == first
    indoor = tmp_path / 'office'
    assert main(['sim', '--scene', 'office', '--sensor', 'mid70', '--frames', '2', '--out', str(indoor), '--quiet']) == 0
    assert KittiSequence(indoor).scan(1).shape[1] == 4
    for bad in (['--sensor', 'hdl65'], ['--frames', '0'], ['--styles', 'mall'], ['--scene', 'mall']):
        capsys.readouterr()
        assert main(['sim', '--out', str(tmp_path / 'other'), '--quiet'] + bad) == 2
        err = capsys.readouterr().err
        assert err.startswith('ptt sim: error:') and err.count('\n') == 1


def test_the_rosette_fills_its_field_of_view_and_never_repeats():
    sensor = SENSORS['mid70']
    sim = Simulator(seed=5, sensor='mid70', frames=2, scene='office')
    points = sim.scan(0)
    assert 0.5 * sensor.points < len(points) <= sensor.points
    off_axis = np.degrees(np.arccos(points[:, 0] / np.linalg.norm(points[:, :3], axis=1)))
    assert off_axis.max() <= sensor.fov_deg / 2 + 0.5 and np.percentile(off_axis, 90) > sensor.fov_deg / 4
    first, later = sensor.directions(0.0), sensor.directions(0.1)
    assert first.shape == (sensor.points, 3) and np.allclose(np.linalg.norm(first, axis=1), 1.0, atol=1e-5)
    assert not np.allclose(first, later, atol=1e-3)        # the next sweep draws another stretch of the rosette
    assert not np.array_equal(sim.scan(0), sim.scan(1))


@pytest.mark.parametrize('scene, sensor', [('office', 'os0-128'), ('warehouse', 'vlp16')])
def test_indoor_walks_stay_clear_and_scans_lie_on_the_scene(scene, sensor):
    sim = Simulator(seed=8, sensor=sensor, frames=60, scene=scene)
    assert sim.route is None and sim.name == f'sim-{sensor}-{scene}-seed8'
    step = np.linalg.norm(np.diff(sim.world_poses[:, :3, 3], axis=0), axis=1)
    assert 0.03 < np.median(step) <= 0.13                  # a walking pace at 10 Hz
    clearance = _mesh_distance(sim, sim.world_poses[:, :3, 3])
    assert clearance.min() > 0.2                           # never inside furniture, racks or walls
    points = sim.scan(30)
    dist = _mesh_distance(sim, _transform(points, sim.world_poses[30]))
    assert np.median(dist) < SENSORS[sensor].range_sigma + 0.01
    assert np.median(np.linalg.norm(points[:, :2], axis=1)) < 15.0
    assert (points[:, 2] > 1.0).mean() > 0.05              # a ceiling above
    with pytest.raises(UserError, match='unknown scene'):
        Simulator(seed=1, frames=1, scene='mall')
