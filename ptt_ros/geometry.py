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
    scaled = np.eye(4)
    scaled[:3, :3] = from_rotvec(rotvec(transform[:3, :3]) * factor)
    scaled[:3, 3] = transform[:3, 3] * factor
    return scaled


# numpy, not scipy's Rotation: its import costs `ptt register` and the node's start about half a second
def quaternion(R) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion (x, y, z, w), w >= 0 (Shepperd's method: stable at every angle)."""
    m = np.asarray(R, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q) / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rotvec(R) -> np.ndarray:
    """(3, 3) rotation -> (3,) rotation vector (axis times angle in rad, angle <= pi)."""
    q = quaternion(R)
    sin_half = np.linalg.norm(q[:3])
    if sin_half < 1e-12:
        return 2.0 * q[:3]
    return q[:3] / sin_half * (2.0 * np.arctan2(sin_half, q[3]))


def from_rotvec(v) -> np.ndarray:
    """(3,) rotation vector -> (3, 3) rotation (Rodrigues)."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if angle < 1e-12:
        return np.eye(3) + K
    K /= angle
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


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
    """(x, y, z, roll, pitch, yaw) in m and rad of a rigid motion (4, 4): the inverse of pose_from_xyz_rpy (at
    pitch +-90 deg, where only yaw + roll or yaw - roll is defined, roll 0)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3]
    cos_pitch = np.hypot(R[0, 0], R[1, 0])
    pitch = float(np.arctan2(-R[2, 0], cos_pitch))   # arcsin loses digits near +-90 deg
    if cos_pitch < 1e-9:   # gimbal lock
        roll, yaw = 0.0, float(np.arctan2(-R[0, 1], R[1, 1]))
    else:
        roll, yaw = float(np.arctan2(R[2, 1], R[2, 2])), float(np.arctan2(R[1, 0], R[0, 0]))
    return (*(float(v) for v in T[:3, 3]), roll, pitch, yaw)


def umeyama_alignment(source, target):
    """The rigid (R, t), no scale, minimising sum |R @ source_k + t - target_k|^2 over points (K, 3) each.

    Umeyama (1991) with the reflection correction; returns a (4, 4) transform target <- source.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    covariance = (target - mu_t).T @ (source - mu_s) / len(source)
    u, _, vt = np.linalg.svd(covariance)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    out = np.eye(4)
    out[:3, :3] = u @ sign @ vt
    out[:3, 3] = mu_t - out[:3, :3] @ mu_s
    return out
