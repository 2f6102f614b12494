"""Numbers of the UR5 kinematics: hand-derived golden poses, IK round trips, Jacobian by finite
differences, Euler-error conventions (against SciPy), and the MJCF model against the DH table."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cfrs.envs import kinematics as kin

D1, D4, D5, D6 = 0.089159, 0.10915, 0.09465, 0.0823
A2, A3 = -0.425, -0.39225
L = kin.TOOL_LENGTH
BASE_Z = 0.80
HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])
CELL_XML = Path(kin.__file__).parent / "assets" / "cell.xml"


def random_q(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.JOINT_LIMITS_LOW, kin.JOINT_LIMITS_HIGH, size=(n, 6))


def angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)


# ---------------------------------------------------------------------------------------------
# Constants and forward kinematics
# ---------------------------------------------------------------------------------------------


def test_kinematics_and_planner_do_not_import_mujoco():
    # Only the simulator wrapper imports mujoco; checked on the source, since importing the
    # package may pull in the simulator through cfrs.envs.__init__.
    for name in ("kinematics.py", "rotations.py", "planner.py"):
        tree = ast.parse((Path(kin.__file__).parent / name).read_text())
        imported = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        imported += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not [m for m in imported if m.split(".")[0] == "mujoco"], name


def test_constants():
    assert kin.JOINT_NAMES == (
        "shoulder_pan",
        "shoulder_lift",
        "elbow",
        "wrist_1",
        "wrist_2",
        "wrist_3",
    )
    np.testing.assert_array_equal(kin.ARM_BASE, [0.0, 0.0, 0.80])
    np.testing.assert_allclose(kin.JOINT_LIMITS_HIGH, [2 * np.pi] * 2 + [np.pi] + [2 * np.pi] * 3)
    np.testing.assert_array_equal(kin.JOINT_LIMITS_LOW, -kin.JOINT_LIMITS_HIGH)
    assert len(kin.IK_BRANCHES) == 8 and len(set(kin.IK_BRANCHES)) == 8
    with pytest.raises(ValueError):
        kin.DH_A[0] = 1.0  # read-only


# Hand derivations (base frame; world = base + (0, 0, 0.8)), with T_i = Rz Tz Tx Rx:
# q = 0: x1 = x2 = x3 = +x, z1 = z3 = -y (Rx(+90) maps z to -y), z4 = -z, z5 = z6 = -y.
#   o3 = (a2 + a3, 0, d1); o4 = o3 + d4 z3; o5 = o4 + d5 z4; o6 = o5 + d6 z5
#   flange = (a2 + a3, -(d4 + d6), d1 - d5) = (-0.81725, -0.19145, -0.005491);
#   tool axes x6 = +x, y6 = +z, z6 = -y; TCP = flange + 0.15 z6.
# q1 = +90 deg: the q = 0 pose turned about +z: (x, y) -> (-y, x).
# q2 = -90 deg (arm upright): x2 = x3 = -z, z4 = -x, z5 = -y:
#   flange = (-d5, -(d4 + d6), d1 - a2 - a3); x6 = -z, y6 = +x, z6 = -y.
# home (0, -90, 90, -90, -90, 0): o5 = (a3 - d5, -d4, d1 - a2), z6 = -z, x6 = +y, y6 = +x.
# q5 = +90 deg: z6 = -s5 x4 + c5 z1 = -x4 = -x, x6 = x5 = z1 = -y, y6 = -z4 = +z:
#   TCP = o5 + (d6 + 0.15) z6.
GOLDEN = [
    (
        [0, 0, 0, 0, 0, 0],
        [A2 + A3, -(D4 + D6) - L, D1 - D5 + BASE_Z],
        [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
    ),
    (
        [math.pi / 2, 0, 0, 0, 0, 0],
        [(D4 + D6) + L, A2 + A3, D1 - D5 + BASE_Z],
        [[0, 0, 1], [1, 0, 0], [0, 1, 0]],
    ),
    (
        [0, -math.pi / 2, 0, 0, 0, 0],
        [-D5, -(D4 + D6) - L, D1 - A2 - A3 + BASE_Z],
        [[0, 1, 0], [0, 0, -1], [-1, 0, 0]],
    ),
    (
        [0, 0, 0, 0, math.pi / 2, 0],
        [A2 + A3 - D6 - L, -D4, D1 - D5 + BASE_Z],
        [[0, 0, -1], [-1, 0, 0], [0, 1, 0]],
    ),
    (  # UR home, tool pointing down with its x axis along world +y
        HOME,
        [A3 - D5, -D4, D1 - A2 - D6 - L + BASE_Z],
        [[0, 1, 0], [1, 0, 0], [0, 0, -1]],
    ),
]


@pytest.mark.parametrize(("q", "pos", "R"), GOLDEN)
def test_forward_golden(q, pos, R):
    p, Rq = kin.forward(np.array(q, dtype=float))
    np.testing.assert_allclose(p, pos, atol=1e-12)
    np.testing.assert_allclose(Rq, R, atol=1e-12)


def test_flange_at_zero_in_base_frame():
    frames = kin.link_frames(np.zeros(6))
    np.testing.assert_allclose(
        frames[6, :3, 3] - kin.ARM_BASE, [-0.81725, -0.19145, -0.005491], atol=1e-12
    )
    np.testing.assert_allclose(frames[6, :3, 2], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(
        frames[0], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.8], [0, 0, 0, 1]]
    )


def test_forward_closed_form_matches_dh_chain():
    q = random_q(500, seed=1)
    pos, R = kin.forward(q)
    frames = kin.link_frames(q)
    np.testing.assert_allclose(R, frames[:, 6, :3, :3], atol=1e-13)
    np.testing.assert_allclose(pos, frames[:, 6, :3, 3] + L * frames[:, 6, :3, 2], atol=1e-13)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-13)


def test_forward_batched_equals_scalar_loop():
    q = random_q(24, seed=2).reshape(2, 3, 4, 6)
    pos, R = kin.forward(q)
    assert pos.shape == (2, 3, 4, 3) and R.shape == (2, 3, 4, 3, 3)
    for idx in np.ndindex(2, 3, 4):
        p1, R1 = kin.forward(q[idx])
        np.testing.assert_allclose(pos[idx], p1, atol=1e-15)
        np.testing.assert_allclose(R[idx], R1, atol=1e-15)
    with pytest.raises(ValueError):
        kin.forward(np.zeros(5))


def test_jacobian_matches_finite_differences():
    h = 1e-6
    for q in random_q(50, seed=3):
        J = kin.jacobian(q)
        J_fd = np.zeros((6, 6))
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            p_plus, R_plus = kin.forward(q + dq)
            p_minus, R_minus = kin.forward(q - dq)
            J_fd[:3, i] = (p_plus - p_minus) / (2 * h)
            J_fd[3:, i] = kin.rotation_log(R_plus @ R_minus.T) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-6)
    assert kin.jacobian(random_q(7)).shape == (7, 6, 6)


# ---------------------------------------------------------------------------------------------
# Inverse kinematics
# ---------------------------------------------------------------------------------------------


def test_ik_round_trip_2000():
    q = random_q(2000, seed=4)
    pos, R = kin.forward(q)
    sol = kin.ik_all(pos, R)
    assert sol.q.shape == (2000, 8, 6) and sol.valid.shape == (2000, 8)
    assert sol.valid.sum(axis=1).min() >= 1
    # Every valid candidate reproduces the pose and lies in (-pi, pi].
    p_sol, R_sol = kin.forward(np.where(sol.valid[..., None], sol.q, 0.0))
    v = sol.valid
    assert np.max(np.linalg.norm(p_sol - pos[:, None], axis=-1)[v]) < 1e-8
    assert np.max(np.abs(R_sol - R[:, None])[v]) < 1e-8
    assert np.all(np.abs(sol.q[v]) <= np.pi + 1e-12)
    assert np.all(np.isnan(sol.q[~v]))
    # The original configuration is among them (mod 2 pi), on the branch ik_branch names.
    diff = np.where(v[..., None], angle_diff(sol.q, q[:, None]), np.inf).max(axis=-1)
    assert np.max(diff.min(axis=1)) < 1e-8
    np.testing.assert_array_equal(np.argmin(diff, axis=1), kin.ik_branch(q))


def test_ik_batched_equals_single():
    q = random_q(10, seed=5)
    pos, R = kin.forward(q)
    sol = kin.ik_all(pos, R)
    for i in range(10):
        single = kin.ik_all(pos[i], R[i])
        np.testing.assert_array_equal(single.valid, sol.valid[i])
        np.testing.assert_allclose(single.q, sol.q[i], atol=1e-14)


def test_ik_eight_distinct_solutions_in_the_middle_of_the_workspace():
    sol = kin.ik_all(np.array([-0.5, -0.2, 0.9]), kin.tool_down_rotation(0.3))
    assert sol.valid.all()
    q = sol.q
    gaps = angle_diff(q[:, None], q[None]).max(axis=-1) + np.eye(8)
    assert gaps.min() > 0.1
    np.testing.assert_array_equal(kin.ik_branch(q), np.arange(8))
    signs = np.array(kin.IK_BRANCHES)
    np.testing.assert_array_equal(np.sign(np.sin(q[:, 4])), signs[:, 1])
    np.testing.assert_array_equal(np.sign(np.sin(q[:, 2])), signs[:, 2])


def test_ik_nearest_returns_original_for_small_perturbations():
    rng = np.random.default_rng(6)
    q = random_q(300, seed=6)
    pos, R = kin.forward(q)
    sol = kin.ik_all(pos, R)
    for qi, pi, Ri, cand in zip(q, pos, R, sol.q, strict=True):
        # Perturb by less than half the gap to the nearest other solution (near a singularity
        # a mirror solution can be closer than 0.05 rad, and then it is rightly preferred).
        gaps = np.linalg.norm(kin.wrap_to_limits(cand, qi) - qi, axis=-1)
        gaps = np.sort(gaps[np.isfinite(gaps)])
        scale = min(0.05, gaps[1] / 5) if len(gaps) > 1 else 0.05
        q_ref = qi + rng.uniform(-scale, scale, 6) / np.sqrt(6)
        q_found = kin.ik_nearest(pi, Ri, q_ref)
        assert q_found is not None
        np.testing.assert_allclose(q_found, qi, atol=1e-8)  # same 2 pi representative too


def test_ik_nearest_respects_predicate_and_branches():
    pos, R = np.array([-0.5, -0.2, 0.9]), kin.tool_down_rotation(0.3)
    q_near = kin.ik_nearest(pos, R, HOME)
    assert kin.ik_branch(q_near) == kin.ik_branch(HOME)
    blocked = kin.ik_nearest(pos, R, HOME, is_free=lambda q: not np.allclose(q, q_near))
    assert blocked is not None and not np.allclose(blocked, q_near)
    assert kin.ik_nearest(pos, R, HOME, is_free=lambda q: False) is None
    other = kin.ik_nearest(pos, R, HOME, branches={5})
    assert kin.ik_branch(other) == 5
    p, Rq = kin.forward(other)
    np.testing.assert_allclose(p, pos, atol=1e-10)
    np.testing.assert_allclose(Rq, R, atol=1e-10)


def test_ik_nearest_uses_the_two_pi_representative_nearest_the_reference():
    q = HOME.copy()
    q[0] = 1.9 * np.pi  # beyond pi, inside the 2 pi limit
    pos, R = kin.forward(q)
    np.testing.assert_allclose(kin.ik_nearest(pos, R, q), q, atol=1e-9)
    found = kin.ik_nearest(pos, R, HOME)
    np.testing.assert_allclose(found[0], -0.1 * np.pi, atol=1e-9)


@pytest.mark.parametrize(
    "pos",
    [
        [2.0, 0.0, 0.8],  # beyond the reach of the arm
        [0.0, 0.0, 3.0],  # straight above, too far
        [0.0, 0.05, 1.0 + D6 + L],  # wrist centre inside the shoulder cylinder (r < d4)
    ],
)
def test_ik_unreachable(pos):
    R = kin.tool_down_rotation(0.0)
    sol = kin.ik_all(np.array(pos), R)
    assert not sol.valid.any()
    assert kin.ik_nearest(np.array(pos), R, HOME) is None


def test_ik_wrist_singularity_keeps_q6_from_reference():
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.0, 0.7])  # sin q5 = 0: only q4 + q6 is fixed
    pos, R = kin.forward(q)
    found = kin.ik_nearest(pos, R, q)
    np.testing.assert_allclose(found, q, atol=1e-9)
    sol = kin.ik_all(pos, R, q6_hint=0.0)
    singular = sol.valid & (np.abs(np.sin(sol.q[:, 4])) < 1e-9)
    assert singular.sum() == 4  # one shoulder: both elbows, the two wrist branches coincide
    np.testing.assert_allclose(sol.q[singular][:, 5], 0.0, atol=1e-12)
    p, Rq = kin.forward(sol.q[singular])
    np.testing.assert_allclose(p, np.broadcast_to(pos, (4, 3)), atol=1e-12)
    np.testing.assert_allclose(Rq, np.broadcast_to(R, (4, 3, 3)), atol=1e-12)


def test_ik_at_the_workspace_boundary():
    q = np.array([0.4, -0.7, 0.0, -0.9, 1.1, 0.2])  # elbow straight: c3 = 1
    pos, R = kin.forward(q)
    found = kin.ik_nearest(pos, R, q)
    assert found is not None
    p, Rq = kin.forward(found)
    assert np.linalg.norm(p - pos) < 1e-7
    assert kin.geodesic_angle_deg(Rq, R) < 1e-5


def test_ik_refine_polishes_near_singular_cases():
    rng = np.random.default_rng(7)
    cases = [
        np.array([0.4, -0.7, 1e-6, -0.9, 1.1, 0.2]),  # elbow nearly straight
        np.array([0.3, -1.0, 1.2, -0.4, 1e-6, 0.7]),  # wrist nearly singular
        HOME,
    ]
    for q in cases:
        pos, R = kin.forward(q)
        q0 = q + rng.normal(0, 2e-3, 6)
        result = kin.ik_refine(q0, pos, R)
        p, Rq = kin.forward(result.q)
        assert result.converged
        assert np.linalg.norm(p - pos) < 1e-9
        assert kin.geodesic_angle_deg(Rq, R) < 1e-7
    # An unreachable target: refinement stops, reporting the residual, without diverging.
    result = kin.ik_refine(HOME, np.array([2.0, 0.0, 0.8]), kin.tool_down_rotation(0.0))
    assert not result.converged and result.pos_err > 0.5
    assert np.all(np.isfinite(result.q))


# ---------------------------------------------------------------------------------------------
# Orientation error helpers
# ---------------------------------------------------------------------------------------------


def test_euler_xyz_matches_scipy():
    R = Rotation.random(500, random_state=8)
    np.testing.assert_allclose(kin.euler_xyz(R.as_matrix()), R.as_euler("xyz"), atol=1e-10)
    angles = np.radians([10.0, -20.0, 30.0])
    np.testing.assert_allclose(kin.euler_xyz(kin.matrix_from_euler_xyz(angles)), angles, atol=1e-14)
    np.testing.assert_allclose(
        kin.matrix_from_euler_xyz(angles),
        Rotation.from_euler("xyz", angles).as_matrix(),
        atol=1e-14,
    )


@pytest.mark.parametrize(
    ("R_rel", "expected"),
    [
        (kin.rot_z(np.radians(2.0)), 2.0),
        (kin.rot_x(np.radians(-2.5)), 2.5),
        # About y by 179 deg the principal angles are (180, 1, 180): pitch stays in [-90, 90].
        (kin.rot_y(np.radians(179.0)), 180.0),
        (kin.matrix_from_euler_xyz(np.radians([1.0, -2.0, 0.5])), 2.0),
        (kin.matrix_from_euler_xyz(np.radians([0.0, 90.0, 0.0])), 90.0),
        (np.eye(3), 0.0),
    ],
)
def test_max_euler_error_known_rotations(R_rel, expected):
    R_current = kin.tool_down_rotation(0.7)
    err = kin.max_euler_error_deg(R_current, R_current @ R_rel)
    assert err == pytest.approx(expected, abs=1e-9)


def test_max_euler_error_symmetry_and_invariance():
    rng = np.random.default_rng(9)
    # About one axis the error is exactly symmetric.
    for angle in (0.5, 2.0, 45.0):
        R = kin.rot_y(np.radians(angle))
        assert kin.max_euler_error_deg(np.eye(3), R) == pytest.approx(angle, abs=1e-10)
        assert kin.max_euler_error_deg(R, np.eye(3)) == pytest.approx(angle, abs=1e-10)
    R_a = Rotation.random(200, random_state=10).as_matrix()
    small = kin.rotation_exp(rng.uniform(-1, 1, (200, 3)) * np.radians(3.0))
    R_b = R_a @ small
    e_ab = kin.max_euler_error_deg(R_a, R_b)
    e_ba = kin.max_euler_error_deg(R_b, R_a)
    geo = kin.geodesic_angle_deg(R_a, R_b)
    second_order = np.degrees(np.radians(geo) ** 2)  # about 0.5 deg at 5 deg
    # The asymmetry is second order in the error.
    assert np.all(np.abs(e_ab - e_ba) <= second_order)
    assert np.max(np.abs(e_ab - e_ba)) > 1e-3  # ... but real: the definition is one-sided
    # Invariant under a common rotation of both frames.
    Q = Rotation.random(200, random_state=11).as_matrix()
    np.testing.assert_allclose(kin.max_euler_error_deg(Q @ R_a, Q @ R_b), e_ab, atol=1e-9)
    # To first order: the largest rotation-vector component.
    comp = np.degrees(np.max(np.abs(kin.rotation_log(small)), axis=-1))
    assert np.all(np.abs(e_ab - comp) <= second_order)


def test_euler_gimbal_lock():
    for pitch in (90.0, -90.0):
        R = kin.matrix_from_euler_xyz(np.radians([30.0, pitch, 10.0]))
        angles = kin.euler_xyz(R)
        np.testing.assert_allclose(kin.matrix_from_euler_xyz(angles), R, atol=1e-12)
        # Only roll -/+ yaw is defined; it is split equally.
        combined = 20.0 if pitch > 0 else 40.0
        np.testing.assert_allclose(np.degrees(np.abs(angles[[0, 2]])), combined / 2, atol=1e-9)
        assert kin.max_euler_error_deg(np.eye(3), R) == pytest.approx(90.0, abs=1e-9)
    # Near (not at) gimbal lock the principal angles are used and still reconstruct R.
    R = kin.matrix_from_euler_xyz(np.radians([30.0, 89.9, 10.0]))
    np.testing.assert_allclose(np.degrees(kin.euler_xyz(R)), [30.0, 89.9, 10.0], atol=1e-7)


def test_geodesic_angle():
    R = kin.rotation_exp(np.array([0.3, -0.2, 0.1]))
    assert kin.geodesic_angle_deg(np.eye(3), R) == pytest.approx(
        math.degrees(math.sqrt(0.14)), abs=1e-12
    )
    assert kin.geodesic_angle_deg(R, np.eye(3)) == pytest.approx(math.degrees(math.sqrt(0.14)))
    assert kin.geodesic_angle_deg(np.eye(3), kin.rot_x(np.pi)) == pytest.approx(180.0)


def test_rotation_log_exp_round_trip_including_near_pi():
    rng = np.random.default_rng(12)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.concatenate(
        [rng.uniform(0, np.pi, 200), np.pi - np.logspace(-12, -1, 50), np.logspace(-12, -4, 50)]
    )
    rotvec = axes * angles[:, None]
    R = kin.rotation_exp(rotvec)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(kin.rotation_exp(kin.rotation_log(R)), R, atol=1e-9)
    np.testing.assert_allclose(kin.rotation_log(R)[:250], rotvec[:250], atol=1e-6)


def test_quat_from_matrix_matches_scipy_including_half_turns():
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 150), np.pi - np.logspace(-9, -1, 50)])
    rotvecs = np.concatenate([axes * angles[:, None], np.pi * np.eye(3), np.zeros((1, 3))])
    for rotvec in rotvecs:  # the trace <= 0 branch: every angle past 120 deg, half turns
        R = Rotation.from_rotvec(rotvec)
        expected = np.roll(R.as_quat(), 1)  # SciPy puts the scalar last
        q = kin.quat_from_matrix(R.as_matrix())
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
        assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-9


def test_tool_down_rotation():
    for yaw in (0.0, 0.4, -2.0):
        R = kin.tool_down_rotation(yaw)
        np.testing.assert_allclose(R[:, 2], [0, 0, -1])
        np.testing.assert_allclose(R[:, 0], [math.cos(yaw), math.sin(yaw), 0])
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(kin.forward(HOME)[1], kin.tool_down_rotation(np.pi / 2), atol=1e-12)
    assert kin.tool_down_rotation(np.zeros(4)).shape == (4, 3, 3)


# ---------------------------------------------------------------------------------------------
# The MJCF model built from the same DH table
# ---------------------------------------------------------------------------------------------


def dh_chain_mjcf() -> str:
    """A bare MJCF of the DH table, independent of `kin.forward`.

    Body ``link{i}`` is DH frame i (at its joint's zero) and carries joint i + 1 about its z
    axis; the next body sits at ``Tz(d) Tx(a) Rx(alpha)`` of the current link in it; the TCP
    site is that fixed transform of the last link followed by ``TOOL_LENGTH`` along z
    (alpha6 = a6 = 0).
    """

    def offset(i: int) -> tuple[str, str]:
        a, d, alpha = (float(x[i]) for x in (kin.DH_A, kin.DH_D, kin.DH_ALPHA))
        return f"{a!r} 0 {d!r}", f"{math.cos(alpha / 2)!r} {math.sin(alpha / 2)!r} 0 0"

    pos, quat = offset(5)
    assert quat == "1.0 0.0 0 0" and pos.startswith("0.0 0 ")
    inner = f'<site name="tcp" pos="0 0 {float(kin.DH_D[5]) + kin.TOOL_LENGTH!r}"/>'
    for i in reversed(range(6)):
        pos, quat = offset(i - 1) if i > 0 else ("0 0 0", "1 0 0 0")
        inner = (
            f'<body name="link{i}" pos="{pos}" quat="{quat}">'
            f'<joint name="{kin.JOINT_NAMES[i]}" axis="0 0 1"/>'
            f'<geom type="sphere" size="0.01" mass="1"/>{inner}</body>'
        )
    base = " ".join(repr(float(x)) for x in kin.ARM_BASE)
    return f'<mujoco><worldbody><body pos="{base}">{inner}</body></worldbody></mujoco>'


def check_tcp_site_against_forward(model, seed: int) -> None:
    data = mujoco.MjData(model)
    qpos_adr = [model.jnt_qposadr[model.joint(name).id] for name in kin.JOINT_NAMES]
    site = model.site("tcp").id
    for q in random_q(50, seed=seed):
        mujoco.mj_resetData(model, data)
        data.qpos[qpos_adr] = q
        mujoco.mj_forward(model, data)
        pos, R = kin.forward(q)
        np.testing.assert_allclose(data.site_xpos[site], pos, atol=1e-9)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), R, atol=1e-9)


def test_forward_matches_mujoco_on_the_bare_dh_chain():
    check_tcp_site_against_forward(mujoco.MjModel.from_xml_string(dh_chain_mjcf()), seed=14)


def test_forward_matches_mujoco():
    """The work cell's arm (assets/cell.xml, joints `JOINT_NAMES`, site `tcp`) against the DH
    table: position and rotation of the TCP to 1e-9 at random joint angles."""
    check_tcp_site_against_forward(mujoco.MjModel.from_xml_path(str(CELL_XML)), seed=13)


def test_rotation_log_of_one_rotation_equals_the_batched_path():
    rng = np.random.default_rng(21)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate(
        [rng.uniform(0, np.pi, 380), [0.0, 1e-10, 1e-7, 2.0, 2.1], np.full(15, np.pi - 1e-6)]
    )
    R = kin.rotation_exp(axes * angles[:, None])
    batched = kin.rotation_log(R)
    single = np.array([kin.rotation_log(r) for r in R])
    np.testing.assert_allclose(single, batched, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(single, axis=1), angles, atol=1e-6)
