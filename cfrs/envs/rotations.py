"""Rotations of the work cell's poses (pure NumPy): axis rotations, XYZ Euler angles, the
rotation vector (log and exp), the geodesic angle, quaternions, the tool-down rotation.

`cfrs.envs.kinematics` re-exports every public name here (``kin.rotation_log`` etc.).

Conventions
-----------
Batching
    Functions accept leading batch dimensions: rotations ``(..., 3, 3)``, rotation vectors and
    Euler angles ``(..., 3)``. Angles are radians unless a name ends in ``_deg``. Rotations are
    3x3 matrices whose columns are the rotated frame's axes.
Orientation error
    ``max_euler_error_deg(R_current, R_target)`` is the paper's success measure ("maximum Euler
    angle of the target relative to the end effector"): the largest absolute value of the XYZ
    roll-pitch-yaw angles of ``R_current^T R_target``, in degrees, where
    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (extrinsic x-y-z; SciPy's ``as_euler("xyz")``) and
    pitch lies in [-90, 90] deg. At gimbal lock (|pitch| = 90 deg) only roll -/+ yaw is
    defined; it is split equally between the two, which gives the representation with the
    smallest largest angle. Any rotation that far off is >= 90 deg, so the 3 deg success test
    is unaffected. The measure is invariant under a common rotation of both frames and, to
    first order in the error, symmetric in its arguments and equal to the largest component of
    the rotation vector. ``geodesic_angle_deg`` is the rotation angle of the same relative
    rotation (exactly symmetric).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "euler_xyz",
    "geodesic_angle_deg",
    "matrix_from_euler_xyz",
    "max_euler_error_deg",
    "quat_from_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_exp",
    "rotation_log",
    "tool_down_rotation",
]

# cos(pitch) below this is gimbal lock for the XYZ Euler angles.
_GIMBAL_TOL = 1e-7


def _axis_rotation(angle: np.ndarray | float, i: int, j: int) -> np.ndarray:
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((*angle.shape, 3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle: np.ndarray | float) -> np.ndarray:
    """Rotation matrices about x, shape ``(*angle.shape, 3, 3)``."""
    return _axis_rotation(angle, 1, 2)


def rot_y(angle: np.ndarray | float) -> np.ndarray:
    """Rotation matrices about y, shape ``(*angle.shape, 3, 3)``."""
    return _axis_rotation(angle, 2, 0)


def rot_z(angle: np.ndarray | float) -> np.ndarray:
    """Rotation matrices about z, shape ``(*angle.shape, 3, 3)``."""
    return _axis_rotation(angle, 0, 1)


def matrix_from_euler_xyz(angles: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` from ``(..., 3)`` angles (roll, pitch, yaw) in rad."""
    angles = np.asarray(angles, dtype=float)
    return rot_z(angles[..., 2]) @ rot_y(angles[..., 1]) @ rot_x(angles[..., 0])


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """XYZ roll-pitch-yaw angles (rad) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Returns ``(..., 3)`` with pitch in [-pi/2, pi/2] and roll, yaw in (-pi, pi]. At gimbal
    lock only roll - yaw (pitch = +90 deg) or roll + yaw (pitch = -90 deg) is defined; it is
    split equally between roll and yaw (see the module docstring).
    """
    R = np.asarray(R, dtype=float)
    cos_pitch = np.hypot(R[..., 0, 0], R[..., 1, 0])
    pitch = np.arctan2(-R[..., 2, 0], cos_pitch)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    locked = cos_pitch < _GIMBAL_TOL
    if np.any(locked):
        sign = np.where(R[..., 2, 0] <= 0.0, 1.0, -1.0)  # sin(pitch)
        # pitch = +90: R01 = sin(roll - yaw), R11 = cos(roll - yaw);
        # pitch = -90: R01 = -sin(roll + yaw), R11 = cos(roll + yaw).
        combined = np.arctan2(sign * R[..., 0, 1], R[..., 1, 1])
        roll = np.where(locked, combined / 2, roll)
        yaw = np.where(locked, -sign * combined / 2, yaw)
    return np.stack([roll, pitch, yaw], axis=-1)


def _relative(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    R_a = np.asarray(R_a, dtype=float)
    R_b = np.asarray(R_b, dtype=float)
    return np.swapaxes(R_a, -1, -2) @ R_b


def max_euler_error_deg(R_current: np.ndarray, R_target: np.ndarray) -> np.ndarray | float:
    """Largest absolute XYZ Euler angle of ``R_current^T R_target`` in degrees.

    The paper's orientation success test is ``max_euler_error_deg(...) < 3``. Batched over
    leading dimensions; returns a float for single rotations.
    """
    R_current = np.asarray(R_current, dtype=float)
    R_target = np.asarray(R_target, dtype=float)
    if R_current.shape == (3, 3) and R_target.shape == (3, 3):
        return _max_euler_error_single(R_current.T @ R_target)
    error = np.degrees(np.max(np.abs(euler_xyz(_relative(R_current, R_target))), axis=-1))
    return float(error) if error.ndim == 0 else error


def _max_euler_error_single(R: np.ndarray) -> float:
    """`max_euler_error_deg` of one relative rotation in float arithmetic (the per-step path)."""
    r = R.tolist()
    cos_pitch = math.hypot(r[0][0], r[1][0])
    if cos_pitch < _GIMBAL_TOL:
        return float(np.degrees(np.max(np.abs(euler_xyz(R)))))
    pitch = math.atan2(-r[2][0], cos_pitch)
    roll = math.atan2(r[2][1], r[2][2])
    yaw = math.atan2(r[1][0], r[0][0])
    return math.degrees(max(abs(roll), abs(pitch), abs(yaw)))


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, angle in [0, pi]) of ``(..., 3, 3)`` rotations."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        single = _rotation_log_single(R)
        if single is not None:
            return single
    v = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = np.clip((trace - 1.0) / 2.0, -1.0, 1.0)
    sin = np.linalg.norm(v, axis=-1) / 2.0
    angle = np.arctan2(sin, cos)
    # Small and medium angles: v = 2 sin(angle) axis; angle / sin -> 1 + angle^2 / 6.
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(sin > 1e-8, angle / np.where(sin > 0, sin, 1.0), 1.0 + angle**2 / 6.0)
    rotvec = v * (scale / 2.0)[..., None]
    # Near pi v vanishes; the symmetric part gives the axis: sym = cos I + (1 - cos) a a^T.
    near_pi = cos < -0.5
    if np.any(near_pi):
        sym = (R + np.swapaxes(R, -1, -2)) / 2.0
        outer = (sym - cos[..., None, None] * np.eye(3)) / np.maximum(1.0 - cos, 1e-12)[
            ..., None, None
        ]
        diag = np.diagonal(outer, axis1=-2, axis2=-1)
        k = np.argmax(diag, axis=-1)
        column = np.take_along_axis(outer, k[..., None, None], axis=-1)[..., 0]
        axis = column / np.sqrt(np.maximum(np.take_along_axis(diag, k[..., None], -1), 1e-300))
        flip = np.sum(axis * v, axis=-1) < 0.0
        axis = np.where(flip[..., None], -axis, axis)
        rotvec = np.where(near_pi[..., None], axis * angle[..., None], rotvec)
    return rotvec


def _rotation_log_single(R: np.ndarray) -> np.ndarray | None:
    """`rotation_log` of one rotation in float arithmetic (the per-step path: the env's
    observation and tcp_task actions, the scripted servo); None near pi, where the batched
    path's axis recovery applies."""
    r = R.tolist()
    cos = min(max((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0, -1.0), 1.0)
    if cos < -0.5:
        return None
    v = (r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1])
    sin = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / 2.0
    angle = math.atan2(sin, cos)
    scale = (angle / sin if sin > 1e-8 else 1.0 + angle * angle / 6.0) / 2.0
    return np.array([v[0] * scale, v[1] * scale, v[2] * scale])


def rotation_exp(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (Rodrigues)."""
    w = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(w, axis=-1)
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    K = np.zeros((*w.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def geodesic_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray | float:
    """Rotation angle of ``R_a^T R_b`` in degrees, in [0, 180]. Symmetric in its arguments."""
    angle = np.degrees(np.linalg.norm(rotation_log(_relative(R_a, R_b)), axis=-1))
    return float(angle) if angle.ndim == 0 else angle


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), MuJoCo's order, of one rotation matrix (its sign is
    not normalised: q and -q are the same rotation)."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def tool_down_rotation(yaw: np.ndarray | float) -> np.ndarray:
    """TCP rotation with the tool z axis along world -z and tool x at ``yaw`` in the xy plane.

    Columns: x = (cos yaw, sin yaw, 0), y = z cross x = (sin yaw, -cos yaw, 0), z = (0, 0, -1).
    """
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((*yaw.shape, 3, 3))
    R[..., 0, 0], R[..., 1, 0] = c, s
    R[..., 0, 1], R[..., 1, 1] = s, -c
    R[..., 2, 2] = -1.0
    return R
