"""The scripted planner's building blocks: step bounds, straight TCP lines, IK branch
consistency, and the straight line that hits the beam."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cfrs.envs import kinematics as kin
from cfrs.envs import planner

HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])
DOWN = kin.tool_down_rotation(math.pi / 2)  # the home orientation
A = np.array([-0.55, -0.25, 0.90])
B = np.array([-0.25, -0.55, 0.90])
# A synthetic beam across the direct line A -> B: x - y = 0 +- 0.02, z in [0.85, 0.95].
BEAM_TOP = 0.95


def in_beam(p: np.ndarray) -> np.ndarray:
    across = np.abs(p[..., 0] - p[..., 1]) <= 0.02
    return across & (p[..., 2] >= 0.85) & (p[..., 2] <= BEAM_TOP)


def distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=-1)


@pytest.fixture
def q_a() -> np.ndarray:
    q = kin.ik_nearest(A, DOWN, HOME)
    assert q is not None
    return q


# ---------------------------------------------------------------------------------------------
# joint_path
# ---------------------------------------------------------------------------------------------


def test_joint_path_step_bound_and_exact_endpoints():
    rng = np.random.default_rng(0)
    q_list = rng.uniform(-2, 2, size=(5, 6))
    q_list[2] = q_list[1]  # a repeated configuration adds no rows
    max_step = 0.05
    path = planner.joint_path(q_list, max_step)
    steps = np.abs(np.diff(path, axis=0))
    assert steps.max() <= max_step + 1e-15
    # Every given configuration appears exactly, in order, and each segment uses the fewest steps.
    rows = [0]
    for k in range(1, 5):
        span = np.abs(q_list[k] - q_list[k - 1]).max()
        rows.append(rows[-1] + math.ceil(span / max_step))
    np.testing.assert_array_equal(path[rows], q_list)
    assert len(path) == rows[-1] + 1
    # Rows of one segment are equally spaced on the joint-space line.
    seg = path[rows[0] : rows[1] + 1]
    np.testing.assert_allclose(
        np.diff(seg, axis=0), np.diff(seg, axis=0)[:1].repeat(len(seg) - 1, 0)
    )


def test_joint_path_exact_multiple_and_single_configuration():
    q0 = np.zeros(6)
    q1 = np.full(6, 0.3)
    path = planner.joint_path([q0, q1], 0.1)
    assert len(path) == 4  # 0.3 / 0.1 = 3 steps, not 4 from rounding
    assert planner.joint_path([q0], 0.1).shape == (1, 6)
    with pytest.raises(ValueError):
        planner.joint_path([q0, q1], 0.0)


# ---------------------------------------------------------------------------------------------
# cartesian_path
# ---------------------------------------------------------------------------------------------


def test_cartesian_path_follows_the_straight_line(q_a):
    max_step = 0.02
    path = planner.cartesian_path(q_a, B, DOWN, step_m=0.01, max_step=max_step)
    np.testing.assert_array_equal(path[0], q_a)
    pos, R = kin.forward(path)
    assert distance_to_segment(pos, A, B).max() < 1e-3
    np.testing.assert_allclose(pos[-1], B, atol=1e-10)
    assert kin.max_euler_error_deg(R[-1], DOWN) < 1e-8
    assert np.max(kin.max_euler_error_deg(R, DOWN)) < 0.1  # orientation held along the way
    assert np.abs(np.diff(path, axis=0)).max() <= max_step + 1e-15
    # Without densifying, the rows are exact IK solutions of points on the line.
    rows = planner.cartesian_path(q_a, B, DOWN, step_m=0.01)
    assert len(rows) == math.ceil(np.linalg.norm(B - A) / 0.01) + 1
    assert distance_to_segment(kin.forward(rows)[0], A, B).max() < 1e-9
    assert len(set(kin.ik_branch(rows).tolist())) == 1


def test_cartesian_vertical_descent_and_orientation_slerp(q_a):
    goal = A - np.array([0.0, 0.0, 0.15])  # into the spool core
    R_goal = kin.tool_down_rotation(math.pi / 2 + 0.3)
    path = planner.cartesian_path(q_a, goal, R_goal, step_m=0.005, max_step=0.01)
    pos, R = kin.forward(path)
    assert np.abs(pos[:, :2] - A[:2]).max() < 1e-3
    assert np.all(np.diff(pos[:, 2]) <= 1e-9)  # monotone descent
    np.testing.assert_allclose(pos[-1], goal, atol=1e-10)
    np.testing.assert_allclose(R[-1], R_goal, atol=1e-10)
    # The yaw turns at a constant rate, the tool axis stays vertical.
    np.testing.assert_allclose(R[:, :, 2], np.broadcast_to([0, 0, -1], (len(R), 3)), atol=1e-4)


def _chain_of_ik_nearest(q_start, pos_goal, R_goal, step_m, is_free=None):
    """The line solved one sample at a time from the row before (what `cartesian_path`'s
    one batched IK must reproduce exactly)."""
    pos_start, R_start = kin.forward(q_start)
    rotvec = kin.rotation_log(R_start.T @ R_goal)
    n = max(
        math.ceil(np.linalg.norm(pos_goal - pos_start) / step_m),
        math.ceil(np.linalg.norm(rotvec) / math.radians(2.0)),
        1,
    )
    t = np.arange(1, n + 1)[:, None] / n
    positions = pos_start + t * (pos_goal - pos_start)
    rotations = R_start @ kin.rotation_exp(t * rotvec)
    positions[-1], rotations[-1] = pos_goal, R_goal
    rows = [q_start]
    for p, R in zip(positions, rotations, strict=True):
        rows.append(
            kin.ik_nearest(p, R, rows[-1], is_free=is_free, branches={kin.ik_branch(q_start)})
        )
    return np.stack(rows)


def test_cartesian_path_is_the_chain_of_ik_nearest_bit_for_bit(q_a):
    rng = np.random.default_rng(3)
    for _ in range(20):
        goal = A + rng.uniform([-0.3, -0.3, -0.3], [0.3, 0.3, 0.1])
        R_goal = kin.tool_down_rotation(rng.uniform(0.0, math.pi))
        try:
            path = planner.cartesian_path(q_a, goal, R_goal, step_m=0.01)
        except kin.UnreachableError:
            continue
        np.testing.assert_array_equal(path, _chain_of_ik_nearest(q_a, goal, R_goal, 0.01))
    # The predicate is asked about the same candidates in the same order.
    asked = {"batched": [], "chain": []}

    def recorder(key):
        def is_free(q):
            asked[key].append(q.copy())
            return q[3] < 10.0

        return is_free

    path = planner.cartesian_path(q_a, B, DOWN, step_m=0.01, is_free=recorder("batched"))
    chain = _chain_of_ik_nearest(q_a, B, DOWN, 0.01, is_free=recorder("chain"))
    np.testing.assert_array_equal(path, chain)
    np.testing.assert_array_equal(np.stack(asked["batched"]), np.stack(asked["chain"]))


def test_cartesian_path_into_the_wrist_singularity_takes_q6_from_the_row_before():
    q_start = np.array([0.3, -1.0, 1.2, -0.4, 0.3, 0.7])
    pos, R = kin.forward(np.array([0.3, -1.0, 1.2, -0.4, 0.0, 1.0]))  # sin q5 = 0 at the end
    assert kin.ik_all(pos, R).singular.any()
    path = planner.cartesian_path(q_start, pos, R, step_m=0.01)
    np.testing.assert_array_equal(path, _chain_of_ik_nearest(q_start, pos, R, 0.01))
    assert path[-1, 5] == path[-2, 5] != q_start[5]  # not the batch's hint


def test_cartesian_path_unreachable_raises(q_a):
    with pytest.raises(kin.UnreachableError):
        planner.cartesian_path(q_a, np.array([1.5, 0.0, 0.9]), DOWN, step_m=0.02)


# ---------------------------------------------------------------------------------------------
# plan_via_points and the beam
# ---------------------------------------------------------------------------------------------


def test_plan_via_points_keeps_the_start_branch(q_a):
    # Lift above A, cross above B, descend to B.
    points = [np.array([*A[:2], 1.05]), np.array([*B[:2], 1.05]), B]
    waypoints = [(p, DOWN) for p in points]
    plan = planner.plan_via_points(q_a, waypoints)
    assert len(plan) == len(waypoints) + 1
    np.testing.assert_array_equal(plan[0], q_a)
    assert {kin.ik_branch(q) for q in plan} == {kin.ik_branch(q_a)}
    for q, (p, R) in zip(plan[1:], waypoints, strict=True):
        pos, Rq = kin.forward(q)
        np.testing.assert_allclose(pos, p, atol=1e-10)
        np.testing.assert_allclose(Rq, R, atol=1e-10)
    # Consecutive configurations are close: no branch flips, no 2 pi wraps.
    assert max(np.abs(b - a).max() for a, b in itertools.pairwise(plan)) < 1.0
    same = planner.plan_via_points(q_a, waypoints, q_ref="start")
    for q1, q2 in zip(plan, same, strict=True):
        np.testing.assert_allclose(q1, q2, atol=1e-12)


def test_plan_via_points_other_branch_when_allowed(q_a):
    # Blocking the start branch: with keep_branch the plan fails, without it it switches.
    start_branch = kin.ik_branch(q_a)

    def is_free(q):
        return kin.ik_branch(q) != start_branch

    with pytest.raises(kin.UnreachableError, match="via point 0"):
        planner.plan_via_points(q_a, [(B, DOWN)], is_free=is_free)
    plan = planner.plan_via_points(q_a, [(B, DOWN)], is_free=is_free, keep_branch=False)
    assert kin.ik_branch(plan[1]) != start_branch
    with pytest.raises(kin.UnreachableError):
        planner.plan_via_points(q_a, [(B, DOWN), (np.array([2.0, 0, 0.8]), DOWN)])
    with pytest.raises(ValueError):
        planner.plan_via_points(q_a, [(B, DOWN)], q_ref="nearest")


def test_straight_path_hits_the_beam(q_a):
    straight = planner.cartesian_path(q_a, B, DOWN, step_m=0.01, max_step=0.02)
    assert in_beam(kin.forward(straight)[0]).any()
