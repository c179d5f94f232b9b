"""SE(3) helpers on numpy arrays, torch-free: (4, 4) float64 rigid motions, (N, 3) points."""
import numpy as np


def transform_points(xyz, T):
    """(N, >=3) points -> (N, 3) float64 T @ p. (einsum: numpy's BLAS call for this shape is slow beside open3d.)"""
    return np.einsum('ij,kj->ik', np.asarray(xyz, np.float64)[:, :3], T[:3, :3]) + T[:3, 3]


def rotation(yaw, pitch=0.0, roll=0.0) -> np.ndarray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll) as (3, 3)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def planar_offset(x, y, yaw_deg) -> np.ndarray:
    """(4, 4) motion: a turn of yaw_deg about the up axis, then a shift of (x, y, 0) m."""
    M = np.eye(4)
    M[:3, :3] = rotation(np.radians(yaw_deg))
    M[:2, 3] = x, y
    return M


def motion_size(transform):
    """(translation metres, rotation angle radians) of a rigid motion (4, 4)."""
    R = np.asarray(transform, dtype=np.float64)[:3, :3]
    # atan2(|sin|, cos) of the rotation angle: exact near 0 and near pi, unlike arccos of the trace; numpy, not
    # scipy's Rotation, whose import costs the command line about half a second
    sin2 = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = float(np.arctan2(sin2, np.trace(R) - 1.0))
    return float(np.linalg.norm(transform[:3, 3])), angle


def within(A, B, metres, degrees) -> bool:
    """Whether rigid motions A and B (4, 4) differ by less than `metres` and `degrees`."""
    distance, angle = motion_size(np.linalg.inv(A) @ B)
    return distance < metres and np.degrees(angle) < degrees


def scale_motion(transform, factor):
    """The rigid motion `transform` (4, 4) stretched to `factor` times its size (rotation vector and translation)."""
    from scipy.spatial.transform import Rotation
    scaled = np.eye(4)
    scaled[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(transform[:3, :3]).as_rotvec() * factor).as_matrix()
    scaled[:3, 3] = transform[:3, 3] * factor
    return scaled


def shift_along_from(transform, reference, direction):
    """A copy of `transform` (4, 4) whose translation along the unit `direction` (3,) is that of `reference` (4, 4):
    what a degenerate target cannot tell comes from elsewhere."""
    out = np.array(transform, dtype=np.float64)
    out[:3, 3] += direction * float(direction @ (reference[:3, 3] - out[:3, 3]))
    return out


def invert(transforms):
    """Inverse of rigid transforms (..., 4, 4) without a general matrix inverse."""
    transforms = np.asarray(transforms, dtype=np.float64)
    out = np.zeros_like(transforms)
    rot_t = np.swapaxes(transforms[..., :3, :3], -1, -2)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum('...ij,...j->...i', rot_t, transforms[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def pose_from_xyz_rpy(x, y, z, roll, pitch, yaw) -> np.ndarray:
    """(4, 4) motion from a translation (m) and roll, pitch, yaw (rad), rotation Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    T = np.eye(4)
    T[:3, :3] = rotation(yaw, pitch, roll)
    T[:3, 3] = x, y, z
    return T


def xyz_rpy(T) -> tuple:
    """(x, y, z, roll, pitch, yaw) in m and rad of a rigid motion (4, 4): the inverse of pose_from_xyz_rpy."""
    from scipy.spatial.transform import Rotation
    yaw, pitch, roll = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_euler('ZYX')
    return (*(float(v) for v in np.asarray(T)[:3, 3]), float(roll), float(pitch), float(yaw))
