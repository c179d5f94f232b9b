"""The preparation process (ptt_ros/ros/preparation.py): a child interpreter runs Registrar.prepare."""
from pathlib import Path

import numpy as np
import pytest
import torch

from ptt_ros import Registrar
from ptt_ros.data.sim import Simulator
from ptt_ros.odometry import ScanOdometry
from ptt_ros.registrar.config import RegistrarConfig
from ptt_ros.ros.preparation import OtherScale, PreparationError, PreparationProcess

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out


@pytest.fixture(scope='module')
def scans():
    return [scan[:, :3] for scan, _ in Simulator(seed=3, sensor='hdl32', frames=4).scans()]


@pytest.fixture(scope='module')
def child():
    process = PreparationProcess(RegistrarConfig().with_values(dict(device='cpu', refine='gicp')))
    yield process
    process.close()


def test_the_child_prepares_what_the_registrar_would(child, scans):
    registrar = Registrar.from_pretrained(device='cpu', refine='gicp')
    here, there = registrar.prepare(scans[0]), child.prepare(scans[0])
    np.testing.assert_array_equal(here.points, there.points)
    torch.testing.assert_close(here.feats, there.feats, rtol=0, atol=0)
    for a, b in zip(here.scan.tree.coords + [here.scan.tree.order, here.scan.dense_of_first, here.scan.first_points],
                    there.scan.tree.coords + [there.scan.tree.order, there.scan.dense_of_first,
                                              there.scan.first_points]):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert set(there.timings_ms) == {'preprocess', 'pyramid', 'backbone'}
    # odometry on the child's scans gives the poses odometry on this process's scans gives
    poses = []
    for prepare in (registrar.prepare, child.prepare):
        odometry = ScanOdometry(registrar, keyframe_distance=0.0, keyframe_angle=0.0)
        poses.append([odometry.add(prepare(scan), stamp=0.1 * i).pose for i, scan in enumerate(scans)])
    np.testing.assert_allclose(poses[0], poses[1], atol=1e-9)


def test_scans_from_the_child_feed_the_fine_matcher(scans):
    """Without GICP the Registrar runs the weights' fine matcher, which needs the target's first-stage
    neighbourhoods: the child sends only its points, so they are rebuilt here, the same as a local preparation's."""
    registrar = Registrar.from_pretrained(device='cpu', refine='none')
    assert registrar.fine_iterations > 0
    process = PreparationProcess(RegistrarConfig().with_values(dict(device='cpu', refine='none')))
    try:
        there = [process.prepare(scan) for scan in scans[:2]]
    finally:
        process.close()
    here = [registrar.prepare(scan) for scan in scans[:2]]
    (stage, feats), (own, own_feats) = there[0].first_stage(registrar.model), here[0].first_stage(registrar.model)
    torch.testing.assert_close(stage.conv_nbr, own.conv_nbr, rtol=0, atol=0)
    torch.testing.assert_close(stage.conv_w, own.conv_w)
    torch.testing.assert_close(feats, own_feats)
    remote, local = registrar.register_prepared(there[1], there[0]), registrar.register_prepared(here[1], here[0])
    assert remote.fine and local.fine
    np.testing.assert_allclose(remote.transform, local.transform, atol=1e-4)


def test_the_child_hands_over_the_preprocessed_points_first(child, scans):
    """on_points gets the points the PreparedScan will hold, before the reply; a failing callback loses no reply."""
    seen = []
    prepared = child.prepare(scans[2], on_points=seen.append)
    assert len(seen) == 1
    np.testing.assert_array_equal(seen[0], prepared.points)

    def broken(points):
        raise RuntimeError('callback bug')
    with pytest.raises(RuntimeError, match='callback bug'):
        child.prepare(scans[2], on_points=broken)
    np.testing.assert_array_equal(child.prepare(scans[3]).points, Registrar.from_pretrained(
        device='cpu').prepare(scans[3]).points)   # the protocol is still in step


def test_the_childs_errors_reach_the_caller_and_it_keeps_working(child, scans):
    sparse = np.random.default_rng(0).uniform(-40, 40, (50, 3)).astype(np.float32)   # street-wide: scale 1
    with pytest.raises(ValueError, match='too few points'):
        child.prepare(sparse)
    with pytest.raises(ValueError, match='expected an'):
        child.prepare(np.zeros(10, dtype=np.float32))
    assert len(child.prepare(scans[1]).points) > 100


def test_a_room_is_handed_back_for_the_caller_to_grid_finer(child, scans):
    room = Simulator(seed=8, sensor='os0-128', frames=1, scene='office').scan(0)
    registrar = Registrar.from_pretrained(device='cpu', refine='gicp')
    with pytest.raises(OtherScale) as raised:
        child.prepare(room)
    assert raised.value.scale == registrar.prepare(room).scale < 1.0
    assert child.prepare(scans[2]).scale == 1.0   # and the child goes on
    fixed = PreparationProcess(RegistrarConfig().with_values({'device': 'cpu', 'preprocess.scale': 0.5}))
    try:   # a fixed scale: the child grids at it and says so
        here, there = Registrar.from_pretrained(**{'preprocess.scale': 0.5}).prepare(room), fixed.prepare(room)
        assert there.scale == 0.5 and np.array_equal(here.points, there.points)
    finally:
        fixed.close()


def child_processes():
    """PIDs of this process's live (unreaped) children."""
    return {int(pid) for task in Path('/proc/self/task').iterdir() for pid in (task / 'children').read_text().split()}


def test_a_child_that_cannot_start_is_a_clear_error_and_exits(tmp_path):
    before = child_processes()
    with pytest.raises(PreparationError, match='preparation process'):
        PreparationProcess(RegistrarConfig().with_values(dict(weights=str(tmp_path / 'missing.pt'))))
    assert child_processes() <= before   # closed and reaped, not left waiting for work


def test_a_child_that_dies_is_a_clear_error(scans):
    process = PreparationProcess(RegistrarConfig().with_values(dict(device='cpu')))
    try:
        process._process.kill()
        process._process.wait()
        with pytest.raises(PreparationError, match='gone'):
            process.prepare(scans[0])
    finally:
        process.close()
