"""Covariances of registration steps and of the odometry pose they chain into, in ROS order (x, y, z, rot x, rot y,
rot z): position error in metres and small rotation angles in radians. Torch-free."""
import numpy as np

DEGENERATE_SIGMA = 2.0   # m: standard deviation of a step along the weak direction of a degenerate target


def step_covariance(confidence, fallback, weak=None) -> np.ndarray:
    """(6, 6) covariance of one registration step, in the frame of the registered scan.

    Standard deviations grow from 1 cm / 0.06 deg at confidence 1 to 0.5 m / 3 deg at confidence 0 (the confidence
    is the calibrated probability that the pose is right); a fallback step counts as confidence 0. weak, optional
    (3,): the registration could not observe a shift along it, which adds DEGENERATE_SIGMA along it, so that a
    fusing filter takes that axis from its other sources."""
    c = 0.0 if fallback else float(np.clip(confidence, 0.0, 1.0))
    sigma_t, sigma_r = 0.01 + 0.49 * (1.0 - c), 0.001 + 0.05 * (1.0 - c)
    matrix = np.diag(np.array([sigma_t] * 3 + [sigma_r] * 3) ** 2)
    if weak is not None:
        u = np.asarray(weak, dtype=np.float64)
        matrix[:3, :3] += DEGENERATE_SIGMA ** 2 * np.outer(u, u) / max(float(u @ u), 1e-12)
    return matrix


def skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def chain_covariance(base_covariance, base_pose, pose, step) -> np.ndarray:
    """(6, 6) covariance of `pose` (4, 4, world <- scan) = base_pose @ step_transform, in the world frame, from the
    base pose's (6, 6, world frame) and the step's `step` (6, 6, scan frame): a rotation error of the base swings
    the scan's position by the lever arm between them."""
    lever = np.eye(6)
    lever[:3, 3:] = -skew(pose[:3, 3] - base_pose[:3, 3])
    rotate = np.zeros((6, 6))
    rotate[:3, :3] = rotate[3:, 3:] = pose[:3, :3]
    return lever @ base_covariance @ lever.T + rotate @ step @ rotate.T
