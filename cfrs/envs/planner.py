"""Building blocks of the scripted reference controller (pure NumPy, no simulator).

The pieces, in the order a scripted episode uses them:

* `plan_via_points`: one IK configuration per TCP via point, all on the IK branch of the
  start configuration, each nearest its predecessor, so consecutive configurations never jump
  between shoulder, wrist or elbow branches.
* `joint_path`: joint-space linear interpolation of configurations with at most ``max_step``
  rad per joint between rows; `cartesian_path`: a straight TCP line (vertical descents into
  the spool core, or showing that the straight path A -> B hits the beam), IK-tracked.

Unreachable via points raise `cfrs.envs.kinematics.UnreachableError`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from cfrs.envs.kinematics import (
    IKSolutions,
    UnreachableError,
    forward,
    ik_all,
    ik_branch,
    ik_nearest,
    nearest_solution,
    rotation_exp,
    rotation_log,
)

__all__ = [
    "cartesian_path",
    "joint_path",
    "plan_via_points",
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
    solved as `ik_nearest` would solve it from the previous solution (on the branch of
    ``q_start`` when ``keep_branch``). With ``max_step`` the rows are further interpolated
    by `joint_path`; the TCP then leaves the line only by the (second-order) sag of joint
    interpolation over one ``step_m``.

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
    # One batched IK for the whole line (most of a layout's feasibility check is here); a
    # sample at the wrist singularity is solved again with the previous row's q6 as its hint,
    # so each row is exactly `ik_nearest`'s from the row before.
    solved = ik_all(positions, rotations, q6_hint=float(q_start[5]))
    for i in range(n):
        if solved.singular[i].any():
            sample = ik_all(positions[i], rotations[i], q6_hint=float(rows[-1][5]))
        else:
            sample = IKSolutions(solved.q[i], solved.valid[i], solved.singular[i])
        q = nearest_solution(sample, rows[-1], is_free=is_free, branches=branches)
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
