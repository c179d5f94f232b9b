"""The numpy rotation helpers (ptt_ros/geometry.py) against scipy's Rotation, at every angle including 0 and 180 deg."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ptt_ros.geometry import from_rotvec, pose_from_xyz_rpy, quaternion, rotvec, scale_motion, xyz_rpy


def rotations():
    """Random rotations plus the edge cases: identity, tiny angles, half turns about each axis and a diagonal."""
    edge = [np.zeros(3), [1e-9, 0, 0], [0, 0, 1e-7], [np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi],
            np.pi * np.ones(3) / np.sqrt(3), [0, 0, np.pi - 1e-9], [2.0, -1.0, 0.5]]
    return [Rotation.from_rotvec(v) for v in edge] + list(Rotation.random(200, random_state=3))


def test_quaternion_rotvec_and_back_match_scipy():
    for rot in rotations():
        R = rot.as_matrix()
        expected, got = rot.as_quat(), quaternion(R)
        assert np.linalg.norm(got) == pytest.approx(1.0) and got[3] >= 0
        assert min(np.abs(got - expected).max(), np.abs(got + expected).max()) < 1e-9   # q and -q: one rotation
        np.testing.assert_allclose(from_rotvec(rotvec(R)), R, atol=1e-9)
        angle = np.linalg.norm(rotvec(R))
        assert angle <= np.pi + 1e-9 and angle == pytest.approx(rot.magnitude(), abs=1e-9)
        if angle < np.pi - 1e-6:   # at a half turn v and -v are the same rotation
            np.testing.assert_allclose(rotvec(R), rot.as_rotvec(), atol=1e-9)
        np.testing.assert_allclose(from_rotvec(rot.as_rotvec()), R, atol=1e-9)


def test_scale_motion_halves_a_turn_and_its_shift():
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0, 0, 0.8]).as_matrix()
    T[:3, 3] = [2.0, -1.0, 0.4]
    half = scale_motion(T, 0.5)
    np.testing.assert_allclose(half[:3, :3], Rotation.from_rotvec([0, 0, 0.4]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(half[:3, 3], [1.0, -0.5, 0.2])
    np.testing.assert_allclose(scale_motion(half, 2.0), T, atol=1e-12)


@pytest.mark.parametrize('rpy', [(0.1, -0.2, 2.5), (-3.0, 0.5, -1.0), (0.0, 0.0, np.pi), (0.3, np.pi / 2, 0.7),
                                 (0.3, -np.pi / 2, 0.7), (0.2, np.pi / 2 - 3e-9, -1.0)])
def test_xyz_rpy_inverts_pose_from_xyz_rpy(rpy):
    T = pose_from_xyz_rpy(1.0, 2.0, 3.0, *rpy)
    x, y, z, roll, pitch, yaw = xyz_rpy(T)
    assert (x, y, z) == pytest.approx((1.0, 2.0, 3.0))
    np.testing.assert_allclose(pose_from_xyz_rpy(x, y, z, roll, pitch, yaw), T, atol=1e-9)
    if abs(rpy[1]) < 1.5:   # away from the gimbal lock the angles themselves come back
        yaw_s, pitch_s, roll_s = Rotation.from_matrix(T[:3, :3]).as_euler('ZYX')
        assert (roll, pitch, yaw) == pytest.approx((roll_s, pitch_s, yaw_s), abs=1e-9)
