"""SE(3) helpers for evaluation (ptt_ros.geometry has the general ones): rotation angles, relative motions; rigid
alignment (Umeyama, no scale) re-exported from there."""
import numpy as np
from scipy.spatial.transform import Rotation

from ptt_ros.geometry import invert, umeyama_alignment  # noqa: F401  (re-exported: evaluation code takes them
#                                                                      from here)


def rotation_angle(rotation):
    """Angle (radians) of rotation matrices (..., 3, 3).

    The matrices are first projected onto SO(3) (scipy), so that slightly non-orthonormal input (poses stored in
    text with 6-7 digits) gives no bias at small angles, where arccos((trace - 1) / 2) is ill-conditioned.
    """
    rotation = np.asarray(rotation, dtype=np.float64)
    angles = Rotation.from_matrix(rotation.reshape(-1, 3, 3)).magnitude()
    return angles.reshape(rotation.shape[:-2]) if rotation.ndim > 2 else float(angles[0])


def relative(poses, i, j):
    """T_i_j = inv(pose_i) @ pose_j for index arrays i, j into poses (M, 4, 4): (K, 4, 4)."""
    poses = np.asarray(poses, dtype=np.float64)
    return invert(poses[i]) @ poses[j]


def chain(relatives):
    """Relative motions (K, 4, 4), T_{k-1}_k, -> poses (K + 1, 4, 4) in the first frame, starting at identity."""
    poses = [np.eye(4)]
    for step in np.asarray(relatives, dtype=np.float64).reshape(-1, 4, 4):
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def rebase(poses):
    """Poses (M, 4, 4) expressed in the frame of the first one: inv(pose_0) @ pose_i."""
    poses = np.asarray(poses, dtype=np.float64)
    return invert(poses[:1]) @ poses
