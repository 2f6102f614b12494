"""Pure-NumPy kinematics of the UR5 arm of the work cell: forward, Jacobian, inverse.

This module imports nothing from MuJoCo: it is the independent reference that the MJCF model
(``assets/``) is tested against, and what the scripted planner and the reward terms use.

Conventions
-----------
Robot model
    Standard Denavit-Hartenberg parameters of the UR5 (``DH_A``, ``DH_ALPHA``, ``DH_D``) with
    ``theta_i = q_i`` and ``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``. Joint ``i`` turns
    about the z axis of frame ``i - 1``. At ``q = 0`` the arm lies along the base's -x axis:
    flange at ``(a2 + a3, -(d4 + d6), d1 - d5) = (-0.81725, -0.19145, -0.005491)`` in the base
    frame, flange z axis along base -y.
Frames
    The base frame sits at ``ARM_BASE`` in the world with identity rotation. The tool centre
    point (TCP) frame is the flange frame (frame 6) translated by ``TOOL_LENGTH`` along its own
    +z axis. Every pose this module takes or returns is the TCP pose in the world frame, with
    rotations as 3x3 matrices whose columns are the tool axes.
Batching
    Functions accept leading batch dimensions: ``q`` of shape ``(..., 6)``, positions
    ``(..., 3)``, rotations ``(..., 3, 3)``. Angles are radians unless a name ends in ``_deg``.
IK branches
    ``ik_all`` returns 8 candidates ordered by ``IK_BRANCHES``: index ``4 i_s + 2 i_w + i_e``
    where ``i = 0`` is the ``+1`` sign and ``i = 1`` the ``-1`` sign of
      * shoulder ``s``: ``+1`` when the wrist centre lies on the ``-x1`` side of the shoulder
        (the side the arm points to at ``q = 0``, the UR "shoulder left" with its negative
        ``a`` lengths), ``-1`` on the ``+x1`` side; q1 = phi + pi/2 + s acos(d4 / r);
      * wrist ``w``: the sign of ``sin q5`` (q5 = w acos(z6 . z1));
      * elbow ``e``: the sign of ``sin q3`` (q3 = e acos(...)).
    ``ik_branch(q)`` gives the branch index of a configuration.
Unreachable poses
    ``ik_all`` marks candidates invalid in its ``valid`` mask (and fills them with NaN);
    ``ik_nearest`` returns ``None`` when no valid (and free) candidate exists. Callers that
    need an exception raise ``UnreachableError`` (the planner does).
Rotations
    Axis rotations, Euler angles, the rotation vector, the orientation error measures
    (``max_euler_error_deg``, ``geodesic_angle_deg``), quaternions and ``tool_down_rotation``
    live in `cfrs.envs.rotations`; this module re-exports them, so ``kin.rotation_log`` and
    the like work as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from typing import NamedTuple

import numpy as np

from cfrs.envs import rotations
from cfrs.envs.rotations import *  # noqa: F403  (re-exported, see the module docstring)
from cfrs.envs.rotations import rotation_log

__all__ = [
    "ARM_BASE",
    "DH_A",
    "DH_ALPHA",
    "DH_D",
    "IK_BRANCHES",
    "JOINT_LIMITS_HIGH",
    "JOINT_LIMITS_LOW",
    "JOINT_NAMES",
    "TOOL_LENGTH",
    "IKSolutions",
    "RefineResult",
    "UnreachableError",
    "forward",
    "ik_all",
    "ik_branch",
    "ik_nearest",
    "nearest_solution",
    "ik_refine",
    "jacobian",
    "link_frames",
    "wrap_to_limits",
    *rotations.__all__,  # re-exported: kin.rotation_log and the like
]


def _frozen(values: list[float]) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


#: Standard DH link lengths a_i (m).
DH_A = _frozen([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
#: Standard DH link twists alpha_i (rad).
DH_ALPHA = _frozen([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])
#: Standard DH link offsets d_i (m).
DH_D = _frozen([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
#: Distance of the TCP from the flange along the flange +z axis (m).
TOOL_LENGTH = 0.15
#: Position of the arm's base frame in the world (m); its rotation is the identity.
ARM_BASE = _frozen([0.0, 0.0, 0.80])
#: Joint names, base to flange (also the MJCF joint names).
JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)
#: Lower joint limits (rad): -2 pi, except the elbow at -pi.
JOINT_LIMITS_LOW = _frozen(
    [-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi]
)
#: Upper joint limits (rad): +2 pi, except the elbow at +pi.
JOINT_LIMITS_HIGH = _frozen(
    [2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi]
)
#: (shoulder, wrist, elbow) signs of the 8 candidates of `ik_all`, in order.
IK_BRANCHES: tuple[tuple[int, int, int], ...] = tuple(
    (s, w, e) for s in (1, -1) for w in (1, -1) for e in (1, -1)
)

_D1, _D4, _D5, _D6 = (float(DH_D[i]) for i in (0, 3, 4, 5))
_A2, _A3 = float(DH_A[1]), float(DH_A[2])
_WRIST_TO_TCP = _D6 + TOOL_LENGTH
_BASE_Z = float(ARM_BASE[2])
_TWO_PI = 2 * math.pi

# Reach tolerances: arguments of acos this far outside [-1, 1] are clamped (boundary poses),
# further out the candidate is unreachable. Candidates whose forward kinematics miss the pose
# by more than the residual tolerances are marked invalid (a guard against degenerate cases).
_REACH_TOL = 1e-9
_RESIDUAL_POS_TOL = 1e-7
_RESIDUAL_ROT_TOL = 1e-7
# |sin q5| below this is the wrist singularity: q6 is free and taken from the hint.
_WRIST_SINGULAR = 1e-10


class UnreachableError(ValueError):
    """A pose (or a waypoint of a plan) has no valid, collision-free IK solution."""


class IKSolutions(NamedTuple):
    """The 8 analytic IK candidates of one or more poses."""

    q: np.ndarray
    """(..., 8, 6) joint angles wrapped to (-pi, pi]; NaN where invalid."""
    valid: np.ndarray
    """(..., 8) bool: the candidate exists and reproduces the pose."""
    singular: np.ndarray
    """(..., 8) bool: the candidate is at the wrist singularity, so its q6 is the hint's."""


class RefineResult(NamedTuple):
    """Outcome of `ik_refine`."""

    q: np.ndarray
    """(6,) refined joint angles (within the joint limits)."""
    pos_err: float
    """Final TCP position error (m)."""
    rot_err: float
    """Final orientation error, geodesic angle (rad)."""
    iterations: int
    """Number of accepted iterations."""
    converged: bool
    """Both errors are under their tolerances."""


# --------------------------------------------------------------------------------------------
# Forward kinematics and Jacobian
# --------------------------------------------------------------------------------------------


def _fk_closed_form(c1, s1, c2, s2, c23, s23, c234, s234, c5, s5, c6, s6):
    """Closed-form TCP pose in the base frame from the joint sines and cosines.

    Written with arithmetic only, so the same code serves Python floats (single pose, fast)
    and arrays (batches). Returns (px, py, pz, R00, R01, ..., R22), row-major.
    Derivation (frame axes in the base frame, c234 = cos(q2 + q3 + q4)):
      x1 = (c1, s1, 0), z1 = z2 = z3 = y4 = (s1, -c1, 0)
      x4 = (c1 c234, s1 c234, s234), z4 = (c1 s234, s1 s234, -c234)
      x5 = c5 x4 + s5 z1, y5 = -z4, z5 = z6 = -s5 x4 + c5 z1
      x6 = c6 x5 + s6 y5, y6 = -s6 x5 + c6 y5
      o4 = (a2 c2 + a3 c23) x1 + d4 z1 + (0, 0, d1 + a2 s2 + a3 s23), o5 = o4 + d5 z4
      tcp = o5 + (d6 + tool) z6
    """
    u = _A2 * c2 + _A3 * c23
    w = _A2 * s2 + _A3 * s23
    x4x, x4y, x4z = c1 * c234, s1 * c234, s234
    x5x = c5 * x4x + s5 * s1
    x5y = c5 * x4y - s5 * c1
    x5z = c5 * x4z
    y5x, y5y, y5z = -c1 * s234, -s1 * s234, c234
    zx = c5 * s1 - s5 * x4x
    zy = -c5 * c1 - s5 * x4y
    zz = -s5 * x4z
    px = c1 * u + _D4 * s1 + _D5 * c1 * s234 + _WRIST_TO_TCP * zx
    py = s1 * u - _D4 * c1 + _D5 * s1 * s234 + _WRIST_TO_TCP * zy
    pz = _D1 + w - _D5 * c234 + _WRIST_TO_TCP * zz
    x6x, x6y, x6z = c6 * x5x + s6 * y5x, c6 * x5y + s6 * y5y, c6 * x5z + s6 * y5z
    y6x, y6y, y6z = c6 * y5x - s6 * x5x, c6 * y5y - s6 * x5y, c6 * y5z - s6 * x5z
    return (px, py, pz, x6x, y6x, zx, x6y, y6y, zy, x6z, y6z, zz)


def forward(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose in the world: ``pos (..., 3)`` and rotation ``R (..., 3, 3)`` of ``q (..., 6)``."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (6,):
        raise ValueError(f"q must have shape (..., 6), got {q.shape}")
    if q.ndim == 1:
        q1, q2, q3, q4, q5, q6 = q.tolist()
        q23 = q2 + q3
        q234 = q23 + q4
        angles = (q1, q2, q23, q234, q5, q6)
        cs = []
        for angle in angles:
            cs.append(math.cos(angle))
            cs.append(math.sin(angle))
        t = _fk_closed_form(*cs)
        pos = np.array((t[0], t[1], t[2] + _BASE_Z))
        R = np.array(t[3:]).reshape(3, 3)
        return pos, R
    q23 = q[..., 1] + q[..., 2]
    angles = np.stack([q[..., 0], q[..., 1], q23, q23 + q[..., 3], q[..., 4], q[..., 5]], -1)
    c, s = np.cos(angles), np.sin(angles)
    args = [x for i in range(6) for x in (c[..., i], s[..., i])]
    t = _fk_closed_form(*args)
    pos = np.stack(t[:3], axis=-1) + ARM_BASE
    R = np.stack(t[3:], axis=-1).reshape(*q.shape[:-1], 3, 3)
    return pos, R


def _dh_transforms(q: np.ndarray) -> np.ndarray:
    """The six DH link transforms ``T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``: (..., 6, 4, 4)."""
    ct, st = np.cos(q), np.sin(q)
    ca, sa = np.cos(DH_ALPHA), np.sin(DH_ALPHA)
    T = np.zeros((*q.shape, 4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = ct, -st * ca, st * sa, DH_A * ct
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st, ct * ca, -ct * sa, DH_A * st
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, DH_D
    T[..., 3, 3] = 1.0
    return T


def link_frames(q: np.ndarray) -> np.ndarray:
    """World transforms of DH frames 0 (base) to 6 (flange): ``(..., 7, 4, 4)``.

    Computed by chaining the DH table directly (independently of `forward`'s closed form).
    The TCP is frame 6 translated by ``TOOL_LENGTH`` along its z axis (column 2).
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (6,):
        raise ValueError(f"q must have shape (..., 6), got {q.shape}")
    T = _dh_transforms(q)
    frames = np.empty((*q.shape[:-1], 7, 4, 4))
    base = np.eye(4)
    base[:3, 3] = ARM_BASE
    frames[..., 0, :, :] = base
    for i in range(6):
        frames[..., i + 1, :, :] = frames[..., i, :, :] @ T[..., i, :, :]
    return frames


def jacobian(q: np.ndarray) -> np.ndarray:
    """Geometric Jacobian of the TCP in the world frame: ``(..., 6, 6)``.

    Rows 0-2: linear velocity of the TCP (m/rad); rows 3-5: angular velocity (rad/rad), so
    that ``[v; omega] = J(q) dq``. Column i: ``[z_{i-1} x (p_tcp - o_{i-1}); z_{i-1}]``.
    """
    frames = link_frames(q)
    z = frames[..., :6, :3, 2]
    o = frames[..., :6, :3, 3]
    tcp = frames[..., 6, :3, 3] + TOOL_LENGTH * frames[..., 6, :3, 2]
    linear = np.cross(z, tcp[..., None, :] - o)
    return np.concatenate([np.swapaxes(linear, -1, -2), np.swapaxes(z, -1, -2)], axis=-2)


# --------------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------------


def _wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, _TWO_PI)


def wrap_to_limits(q: np.ndarray, q_ref: np.ndarray | None = None) -> np.ndarray:
    """Shift each angle by multiples of 2 pi into the joint limits, nearest to ``q_ref``.

    Without ``q_ref`` the representative nearest 0 is taken. Angles with no representative
    inside the limits become NaN. Shapes broadcast: ``q (..., 6)``, ``q_ref (..., 6)``.
    """
    q = np.asarray(q, dtype=float)
    ref = np.zeros(6) if q_ref is None else np.asarray(q_ref, dtype=float)
    shifts = _TWO_PI * np.arange(-2, 3)
    candidates = q[..., None] + shifts
    inside = (candidates >= JOINT_LIMITS_LOW[:, None] - 1e-12) & (
        candidates <= JOINT_LIMITS_HIGH[:, None] + 1e-12
    )
    distance = np.where(inside, np.abs(candidates - ref[..., None]), np.inf)
    best = np.argmin(distance, axis=-1)
    out = np.take_along_axis(candidates, best[..., None], axis=-1)[..., 0]
    ok = np.take_along_axis(inside, best[..., None], axis=-1)[..., 0]
    return np.where(ok, np.clip(out, JOINT_LIMITS_LOW, JOINT_LIMITS_HIGH), np.nan)


def ik_all(pos: np.ndarray, R: np.ndarray, *, q6_hint: float = 0.0) -> IKSolutions:
    """All analytic IK solutions of a TCP pose (world frame); batched over leading dims.

    Args:
        pos: (..., 3) TCP position in the world.
        R: (..., 3, 3) TCP rotation in the world.
        q6_hint: q6 used at the wrist singularity (sin q5 = 0), where only q4 + q6 is fixed.

    Returns:
        `IKSolutions` with ``q (..., 8, 6)`` ordered by `IK_BRANCHES`, each angle wrapped to
        (-pi, pi] (inside the limits; see `wrap_to_limits` for other representatives), and
        ``valid (..., 8)`` and ``singular (..., 8)``. Invalid candidates are NaN.
    """
    pos = np.asarray(pos, dtype=float)
    R = np.asarray(R, dtype=float)
    p = pos - ARM_BASE
    x6, y6, z6 = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    p5 = p - _WRIST_TO_TCP * z6  # wrist centre o5
    batch = p5.shape[:-1]

    # q1 from the wrist centre's distance d4 from the shoulder plane: p5 . z1 = d4.
    r = np.hypot(p5[..., 0], p5[..., 1])
    phi = np.arctan2(p5[..., 1], p5[..., 0])
    ratio = _D4 / np.where(r > 0.0, r, np.inf)
    reach_shoulder = (r > 0.0) & (ratio <= 1.0 + _REACH_TOL)
    spread = np.arccos(np.clip(ratio, -1.0, 1.0))
    shoulder = np.array([1.0, -1.0])
    q1 = phi[..., None] + np.pi / 2 + shoulder * spread[..., None]  # (..., 2)
    c1, s1 = np.cos(q1), np.sin(q1)

    # q5 from z6 . z1 = cos q5, with z1 = (s1, -c1, 0).
    def along_z1(v: np.ndarray) -> np.ndarray:
        return v[..., None, 0] * s1 - v[..., None, 1] * c1

    c5_abs = np.clip(along_z1(z6), -1.0, 1.0)  # (..., 2)
    wrist = np.array([1.0, -1.0])
    q5 = wrist * np.arccos(c5_abs)[..., None]  # (..., 2 shoulder, 2 wrist)
    c5, s5 = np.cos(q5), np.sin(q5)

    # q6 from z1 in flange coordinates: (s5 c6, -s5 s6, c5).
    zx, zy = along_z1(x6)[..., None], along_z1(y6)[..., None]
    singular = np.abs(s5) < _WRIST_SINGULAR
    sign5 = np.where(s5 >= 0.0, 1.0, -1.0)
    q6 = np.where(singular, q6_hint, np.arctan2(-zy * sign5, zx * sign5))
    c6, s6 = np.cos(q6), np.sin(q6)

    # Frame 4 axes: x5 = c6 x6 - s6 y6, z4 = -y5 = -(s6 x6 + c6 y6), x4 = c5 x5 - s5 z6.
    X6, Y6, Z6 = x6[..., None, None, :], y6[..., None, None, :], z6[..., None, None, :]
    c6v, s6v, c5v, s5v = c6[..., None], s6[..., None], c5[..., None], s5[..., None]
    x5 = c6v * X6 - s6v * Y6
    z4 = -(s6v * X6 + c6v * Y6)
    x4 = c5v * x5 - s5v * Z6
    c1b, s1b = c1[..., :, None], s1[..., :, None]
    q234 = np.arctan2(x4[..., 2], c1b * x4[..., 0] + s1b * x4[..., 1])
    o4 = p5[..., None, None, :] - _D5 * z4
    u = c1b * o4[..., 0] + s1b * o4[..., 1]  # o4 . x1
    w = o4[..., 2] - _D1

    # Planar two-link chain (a2, a3) for q2, q3.
    c3 = (u**2 + w**2 - _A2**2 - _A3**2) / (2.0 * _A2 * _A3)  # (..., 2, 2)
    reach_elbow = np.abs(c3) <= 1.0 + _REACH_TOL
    elbow = np.array([1.0, -1.0])
    q3 = elbow * np.arccos(np.clip(c3, -1.0, 1.0))[..., None]  # (..., 2, 2, 2)
    s3, c3c = np.sin(q3), np.cos(q3)
    q2 = np.arctan2(w, u)[..., None] - np.arctan2(_A3 * s3, _A2 + _A3 * c3c)
    q4 = q234[..., None] - q2 - q3

    def full(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (*batch, 2, 2, 2))

    q = np.stack(
        [
            full(q1[..., :, None, None]),
            q2,
            q3,
            q4,
            full(q5[..., None]),
            full(q6[..., None]),
        ],
        axis=-1,
    ).reshape(*batch, 8, 6)
    q = _wrap_pi(q)
    reach = (reach_shoulder[..., None, None] & reach_elbow)[..., None]
    valid = np.broadcast_to(reach, (*batch, 2, 2, 2)).reshape(*batch, 8) & np.all(
        np.isfinite(q), axis=-1
    )
    # Guard: every valid candidate must reproduce the pose.
    q_check = np.where(valid[..., None], q, 0.0)
    pos_fk, R_fk = forward(q_check.reshape(-1, 6))
    pos_fk = pos_fk.reshape(*batch, 8, 3)
    R_fk = R_fk.reshape(*batch, 8, 3, 3)
    pos_residual = np.linalg.norm(pos_fk - pos[..., None, :], axis=-1)
    rot_residual = np.max(np.abs(R_fk - R[..., None, :, :]), axis=(-2, -1))
    valid = valid & (pos_residual < _RESIDUAL_POS_TOL) & (rot_residual < _RESIDUAL_ROT_TOL)
    q = np.where(valid[..., None], q, np.nan)
    at_singularity = np.broadcast_to(singular[..., None], (*batch, 2, 2, 2)).reshape(*batch, 8)
    return IKSolutions(q, valid, at_singularity)


def ik_branch(q: np.ndarray) -> np.ndarray | int:
    """Index into `IK_BRANCHES` of configurations ``q (..., 6)`` (ties count as ``+1``)."""
    q = np.asarray(q, dtype=float)
    q23 = q[..., 1] + q[..., 2]
    u = _A2 * np.cos(q[..., 1]) + _A3 * np.cos(q23)
    wrist_centre_along_x1 = u + _D5 * np.sin(q23 + q[..., 3])
    index = (
        4 * (wrist_centre_along_x1 > 0.0)
        + 2 * (np.sin(q[..., 4]) < 0.0)
        + (np.sin(q[..., 2]) < 0.0)
    )
    return int(index) if index.ndim == 0 else index.astype(int)


def ik_nearest(
    pos: np.ndarray,
    R: np.ndarray,
    q_ref: np.ndarray,
    *,
    is_free: Callable[[np.ndarray], bool] | None = None,
    branches: Collection[int] | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray | None:
    """The valid IK solution of one TCP pose closest to ``q_ref`` in joint space.

    Each candidate is first shifted by multiples of 2 pi to the representative inside the
    joint limits nearest ``q_ref`` (`wrap_to_limits`); candidates are then tried in order of
    (weighted) Euclidean joint distance to ``q_ref``.

    Args:
        pos, R: TCP pose in the world, shapes (3,), (3, 3).
        q_ref: (6,) reference configuration (e.g. the current one).
        is_free: optional predicate (e.g. a collision check); candidates for which it is
            false are skipped.
        branches: optional allowed `IK_BRANCHES` indices (e.g. ``{ik_branch(q_ref)}``).
        weights: optional (6,) per-joint weights of the distance.

    Returns:
        The (6,) solution, or ``None`` when the pose is unreachable or no candidate passes
        ``branches`` and ``is_free``.
    """
    q_ref = np.asarray(q_ref, dtype=float)
    solutions = ik_all(pos, R, q6_hint=float(q_ref[5]))
    return nearest_solution(solutions, q_ref, is_free=is_free, branches=branches, weights=weights)


def nearest_solution(
    solutions: IKSolutions,
    q_ref: np.ndarray,
    *,
    is_free: Callable[[np.ndarray], bool] | None = None,
    branches: Collection[int] | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray | None:
    """`ik_nearest`'s choice among the candidates of one pose (``solutions.q (8, 6)``), so
    that a caller that solves many poses in one batched `ik_all` chooses exactly as it does."""
    q_ref = np.asarray(q_ref, dtype=float)
    index = np.flatnonzero(solutions.valid)
    if branches is not None:
        index = np.array([i for i in index if i in branches], dtype=int)
    if index.size == 0:
        return None
    candidates = wrap_to_limits(solutions.q[index], q_ref)
    weight = np.ones(6) if weights is None else np.asarray(weights, dtype=float)
    distance = np.sqrt(np.sum(weight * (candidates - q_ref) ** 2, axis=-1))
    distance = np.where(np.isnan(distance), np.inf, distance)
    for k in np.argsort(distance, kind="stable"):
        if not np.isfinite(distance[k]):
            break
        if is_free is None or is_free(candidates[k]):
            return candidates[k].copy()
    return None


def ik_refine(
    q0: np.ndarray,
    pos: np.ndarray,
    R: np.ndarray,
    *,
    pos_tol: float = 1e-10,
    rot_tol: float = 1e-10,
    max_iter: int = 100,
    damping: float = 1e-3,
) -> RefineResult:
    """Polish a configuration towards a TCP pose with damped least squares (Levenberg-Marquardt).

    Step ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``e = [p_target - p; log(R_target R^T)]``
    (world frame, matching `jacobian`). ``lambda`` starts at ``damping`` and adapts: halved
    after an accepted step, quadrupled (step retried) when the error grows, so the iteration
    is Gauss-Newton near a regular solution and stays bounded near singularities. Joint
    angles are clipped to the limits.
    """
    q = np.clip(np.asarray(q0, dtype=float).copy(), JOINT_LIMITS_LOW, JOINT_LIMITS_HIGH)
    pos = np.asarray(pos, dtype=float)
    R = np.asarray(R, dtype=float)

    def error(qq: np.ndarray) -> np.ndarray:
        p, Rq = forward(qq)
        return np.concatenate([pos - p, rotation_log(R @ Rq.T)])

    e = error(q)
    cost = float(e @ e)
    lam = damping
    iterations = 0
    for _ in range(max_iter):
        if np.linalg.norm(e[:3]) < pos_tol and np.linalg.norm(e[3:]) < rot_tol:
            break
        J = jacobian(q)
        JJt = J @ J.T
        for _attempt in range(30):
            dq = J.T @ np.linalg.solve(JJt + lam**2 * np.eye(6), e)
            q_new = np.clip(q + dq, JOINT_LIMITS_LOW, JOINT_LIMITS_HIGH)
            e_new = error(q_new)
            cost_new = float(e_new @ e_new)
            if cost_new < cost:
                q, e, cost = q_new, e_new, cost_new
                lam = max(lam / 2.0, 1e-12)
                iterations += 1
                break
            lam *= 4.0
        else:
            break  # no descent direction found: stuck (unreachable or at a singular point)
    pos_err = float(np.linalg.norm(e[:3]))
    rot_err = float(np.linalg.norm(e[3:]))
    return RefineResult(q, pos_err, rot_err, iterations, pos_err < pos_tol and rot_err < rot_tol)
