"""Building blocks of the scripted reference controller (pure NumPy, no simulator).

The pieces, in the order a scripted episode uses them:

* `detour_waypoints`: TCP via points that lift, cross at a safe height and descend (the
  direct line from A to B crosses the beam above the table).
* `plan_via_points`: one IK configuration per TCP via point, all on the IK branch of the
  start configuration, each nearest its predecessor, so consecutive configurations never jump
  between shoulder, wrist or elbow branches.
* `joint_path`: joint-space linear interpolation of configurations with at most ``max_step``
  rad per joint between rows; `cartesian_path`: a straight TCP line (vertical descents into
  the spool core, or showing that the straight path A -> B hits the beam), IK-tracked.
  `waypoint_path` chains either kind through a list of via points.
* `PathFollower`: turns a precomputed joint path and the measured configuration into the
  normalised action of an env whose action is a joint delta of at most ``max_step`` rad.

Unreachable via points raise `cfrs.envs.kinematics.UnreachableError`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from cfrs.envs.kinematics import (
    UnreachableError,
    forward,
    ik_branch,
    ik_nearest,
    rotation_exp,
    rotation_log,
)

__all__ = [
    "PathFollower",
    "cartesian_path",
    "detour_waypoints",
    "joint_path",
    "plan_via_points",
    "waypoint_path",
]

Pose = tuple[np.ndarray, np.ndarray]
"""A TCP pose in the world: position (3,), rotation (3, 3)."""


def plan_via_points(
    q_start: np.ndarray,
    waypoints: Sequence[Pose],
    *,
    q_ref: Literal["previous", "start"] | np.ndarray = "previous",
    is_free: Callable[[np.ndarray], bool] | None = None,
    keep_branch: bool = True,
) -> list[np.ndarray]:
    """IK configurations for a sequence of TCP via points.

    Args:
        q_start: (6,) start configuration.
        waypoints: TCP poses (position, rotation) in the world, in order.
        q_ref: which configuration each solution is chosen nearest to: ``"previous"`` (the
            previous via point's solution, starting from ``q_start``), ``"start"``
            (``q_start`` for all), or a fixed (6,) configuration.
        is_free: optional collision predicate on configurations, passed to `ik_nearest`.
        keep_branch: only accept solutions on the IK branch of ``q_start`` (`ik_branch`);
            with False the nearest solution of any branch is taken.

    Returns:
        ``[q_start, q_1, ..., q_n]``, one configuration per via point after the start.

    Raises:
        UnreachableError: a via point has no acceptable solution.
    """
    q_start = np.asarray(q_start, dtype=float)
    branches = {ik_branch(q_start)} if keep_branch else None
    plan = [q_start.copy()]
    for i, (pos, R) in enumerate(waypoints):
        if isinstance(q_ref, str):
            if q_ref not in ("previous", "start"):
                raise ValueError(f"q_ref must be 'previous', 'start' or an array, got {q_ref!r}")
            ref = plan[-1] if q_ref == "previous" else q_start
        else:
            ref = np.asarray(q_ref, dtype=float)
        q = ik_nearest(pos, R, ref, is_free=is_free, branches=branches)
        if q is None:
            branch = f" on branch {next(iter(branches))}" if branches else ""
            raise UnreachableError(
                f"via point {i} at {np.asarray(pos)} has no free IK solution{branch}"
            )
        plan.append(q)
    return plan


def joint_path(q_list: Sequence[np.ndarray] | np.ndarray, max_step: float) -> np.ndarray:
    """Joint-space linear interpolation through configurations, ``(T, 6)``.

    Each segment is split into the fewest equal steps for which no joint moves more than
    ``max_step`` rad between consecutive rows. The rows include every given configuration
    exactly (consecutive duplicates collapse to one row).
    """
    if max_step <= 0.0:
        raise ValueError(f"max_step must be positive, got {max_step}")
    q_list = np.asarray(q_list, dtype=float)
    if q_list.ndim != 2 or q_list.shape[1] != 6 or len(q_list) == 0:
        raise ValueError(
            f"q_list must be a non-empty sequence of (6,) configurations, got {q_list.shape}"
        )
    rows = [q_list[:1]]
    for q_a, q_b in itertools.pairwise(q_list):
        span = float(np.max(np.abs(q_b - q_a)))
        n = math.ceil(span / max_step - 1e-9)
        if n == 0:
            continue
        t = np.arange(1, n + 1)[:, None] / n
        segment = q_a + t * (q_b - q_a)
        segment[-1] = q_b
        rows.append(segment)
    return np.concatenate(rows, axis=0)


def cartesian_path(
    q_start: np.ndarray,
    pos_goal: np.ndarray,
    R_goal: np.ndarray,
    step_m: float,
    *,
    rot_step: float = math.radians(2.0),
    max_step: float | None = None,
    is_free: Callable[[np.ndarray], bool] | None = None,
    keep_branch: bool = True,
    max_jump: float = 0.25,
) -> np.ndarray:
    """Joint path whose TCP follows the straight line from ``forward(q_start)`` to a goal pose.

    The TCP position moves linearly and the orientation along the geodesic (slerp) in
    ``n = max(ceil(distance / step_m), ceil(angle / rot_step), 1)`` equal steps; each sample is
    solved by `ik_nearest` from the previous solution (on the branch of ``q_start`` when
    ``keep_branch``). With ``max_step`` the rows are further interpolated by `joint_path`;
    the TCP then leaves the line only by the (second-order) sag of joint interpolation over
    one ``step_m``.

    Returns:
        ``(T, 6)`` configurations; the first row is ``q_start``.

    Raises:
        UnreachableError: a sample has no acceptable IK solution, or consecutive solutions
            differ by more than ``max_jump`` rad (the line crosses a singularity).
    """
    q_start = np.asarray(q_start, dtype=float)
    pos_goal = np.asarray(pos_goal, dtype=float)
    R_goal = np.asarray(R_goal, dtype=float)
    pos_start, R_start = forward(q_start)
    rotvec = rotation_log(R_start.T @ R_goal)
    distance = float(np.linalg.norm(pos_goal - pos_start))
    angle = float(np.linalg.norm(rotvec))
    n = max(math.ceil(distance / step_m), math.ceil(angle / rot_step), 1)
    t = np.arange(1, n + 1)[:, None] / n
    positions = pos_start + t * (pos_goal - pos_start)
    rotations = R_start @ rotation_exp(t * rotvec)
    positions[-1], rotations[-1] = pos_goal, R_goal
    branches = {ik_branch(q_start)} if keep_branch else None
    rows = [q_start.copy()]
    for i in range(n):
        q = ik_nearest(positions[i], rotations[i], rows[-1], is_free=is_free, branches=branches)
        if q is None:
            raise UnreachableError(
                f"cartesian path: sample {i + 1}/{n} at {positions[i]} has no free IK solution"
            )
        jump = float(np.max(np.abs(q - rows[-1])))
        if jump > max_jump:
            raise UnreachableError(
                f"cartesian path: joint jump of {jump:.3f} rad at sample {i + 1}/{n} "
                f"(near a singularity); lower step_m or plan in joint space"
            )
        rows.append(q)
    path = np.stack(rows)
    return path if max_step is None else joint_path(path, max_step)


def waypoint_path(
    q_start: np.ndarray,
    waypoints: Sequence[Pose],
    max_step: float,
    *,
    step_m: float | None = None,
    is_free: Callable[[np.ndarray], bool] | None = None,
    keep_branch: bool = True,
) -> np.ndarray:
    """A ``(T, 6)`` joint path from ``q_start`` through TCP via points.

    With ``step_m=None`` the via points are solved by `plan_via_points` and joined in joint
    space (the TCP curves between them); with ``step_m`` every leg is a straight TCP line
    (`cartesian_path`), which is what keeps a lift-cross-descend detour clear of the beam.
    Either way no joint moves more than ``max_step`` rad between rows.
    """
    if step_m is None:
        plan = plan_via_points(q_start, waypoints, is_free=is_free, keep_branch=keep_branch)
        return joint_path(plan, max_step)
    legs = [np.asarray(q_start, dtype=float)[None]]
    for pos, R in waypoints:
        leg = cartesian_path(
            legs[-1][-1],
            pos,
            R,
            step_m,
            max_step=max_step,
            is_free=is_free,
            keep_branch=keep_branch,
        )
        legs.append(leg[1:])
    return np.concatenate(legs, axis=0)


def detour_waypoints(
    start_pos: np.ndarray, goal_pos: np.ndarray, clearance_height: float
) -> np.ndarray:
    """TCP via points that lift to ``clearance_height``, cross there, and descend to the goal.

    Args:
        start_pos: (3,) TCP start position in the world (not part of the output).
        goal_pos: (3,) TCP goal position in the world.
        clearance_height: world z of the crossing; at least the start and goal heights.

    Returns:
        ``(k, 3)`` via points after the start: above the start, above the goal, the goal
        (k = 3; the lift or the descent is left out when the start or goal is already at
        ``clearance_height``).
    """
    start_pos = np.asarray(start_pos, dtype=float)
    goal_pos = np.asarray(goal_pos, dtype=float)
    if clearance_height < max(start_pos[2], goal_pos[2]) - 1e-12:
        raise ValueError(
            f"clearance_height {clearance_height} is below the start ({start_pos[2]}) "
            f"or goal ({goal_pos[2]}) height"
        )
    above_start = np.array([start_pos[0], start_pos[1], clearance_height])
    above_goal = np.array([goal_pos[0], goal_pos[1], clearance_height])
    points = []
    if not np.isclose(start_pos[2], clearance_height, rtol=0.0, atol=1e-12):
        points.append(above_start)
    points.append(above_goal)
    if not np.isclose(goal_pos[2], clearance_height, rtol=0.0, atol=1e-12):
        points.append(goal_pos)
    return np.stack(points)


class PathFollower:
    """Tracks a joint path with normalised joint-delta actions in [-1, 1]^6.

    The action is ``a = d / max(1, max|d|)`` with ``d = (q_target - q) / max_step``: equal to
    ``clip(d, -1, 1)`` whenever no joint is more than ``max_step`` from the target, and
    otherwise scaled uniformly so the commanded move stays on the path's direction. An env
    that moves each joint by ``a * max_step`` then follows the path one row per step. The
    target row advances while the measured ``q`` is within ``advance_tol`` rad (max norm) of
    it, so a lagging arm is waited for rather than cut across.

    Args:
        path: ``(T, 6)`` joint path, e.g. from `joint_path` with the same ``max_step``.
        max_step: the env's largest joint move per step (rad), the action scale.
        advance_tol: rad; default ``max_step / 2``.
    """

    def __init__(self, path: np.ndarray, max_step: float, *, advance_tol: float | None = None):
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 6 or len(path) == 0:
            raise ValueError(f"path must have shape (T, 6), got {path.shape}")
        if max_step <= 0.0:
            raise ValueError(f"max_step must be positive, got {max_step}")
        self.path = path
        self.max_step = float(max_step)
        self.advance_tol = self.max_step / 2 if advance_tol is None else float(advance_tol)
        self.index = 0

    def reset(self) -> None:
        """Restart from the first row."""
        self.index = 0

    @property
    def target(self) -> np.ndarray:
        """The row currently tracked."""
        return self.path[self.index]

    def done(self, q: np.ndarray, tol: float | None = None) -> bool:
        """Whether the last row is the target and ``q`` is within ``tol`` of it."""
        tol = self.advance_tol if tol is None else tol
        last = self.index == len(self.path) - 1
        return bool(last and np.max(np.abs(self.path[-1] - np.asarray(q))) <= tol)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Normalised action for the measured configuration ``q`` (6,)."""
        q = np.asarray(q, dtype=float)
        last = len(self.path) - 1
        while self.index < last and np.max(np.abs(self.path[self.index] - q)) <= self.advance_tol:
            self.index += 1
        delta = (self.path[self.index] - q) / self.max_step
        return delta / max(1.0, float(np.max(np.abs(delta))))
