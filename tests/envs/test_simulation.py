"""The MJCF work cell and its simulator wrapper: geometry, kinematics, distances, contacts,
grasp, IK, stepping, cameras."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cfrs.envs import cameras
from cfrs.envs.layout import CELL, MAX_OBSTACLES, TOOL_DOWN, sample_layout
from cfrs.envs.simulation import (
    CLAW_OPEN,
    HOME_Q,
    JOINT_NAMES,
    Simulation,
)
from tests.envs.mujoco_ik import scratch, solve_ik

DH_A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
DH_ALPHA = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]
DH_D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]


def dh_frames(q):
    """World frames 0..6 of the standard DH chain, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    T = np.eye(4)
    T[:3, 3] = CELL.arm_base
    frames = [T]
    for i in range(6):
        c, s = math.cos(q[i]), math.sin(q[i])
        ca, sa = math.cos(DH_ALPHA[i]), math.sin(DH_ALPHA[i])
        Ti = np.array(
            [
                [c, -s * ca, s * sa, DH_A[i] * c],
                [s, c * ca, -c * sa, DH_A[i] * s],
                [0, sa, ca, DH_D[i]],
                [0, 0, 0, 1],
            ]
        )
        T = T @ Ti
        frames.append(T)
    return frames


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    yield s
    s.close()


@pytest.fixture
def layout():
    return sample_layout(np.random.default_rng(11), 5)


def ik(sim, pose, q0=HOME_Q):
    r = solve_ik(sim, pose.pos, pose.rot, q0)
    assert r.converged, r
    return r.q


def geom_world_aabb(sim, name):
    """World AABB of a box or cylinder geom (from the compiled model)."""
    m, d = sim.model, sim.data
    g = m.geom(name).id
    R = d.geom_xmat[g].reshape(3, 3)
    size = m.geom_size[g]
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
        half = np.abs(R) @ size
    else:
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        r, h = size[0], size[1]
        half = np.abs(R) @ np.array([r, r, h])
    return d.geom_xpos[g] - half, d.geom_xpos[g] + half


# ---------------------------------------------------------------------------------------------
# The model matches the DH table and the layout numbers
# ---------------------------------------------------------------------------------------------


def test_joints_actuators_and_names(sim):
    m = sim.model
    for i, name in enumerate(JOINT_NAMES):
        j = m.joint(name).id
        assert m.jnt_limited[j]
        limit = math.pi if name == "elbow" else 2 * math.pi
        np.testing.assert_allclose(m.jnt_range[j], [-limit, limit])
        a = m.actuator(name).id
        assert m.actuator_trnid[a, 0] == j
        np.testing.assert_allclose(m.actuator_ctrlrange[a], [-limit, limit])
        assert sim.arm_qpos_adr[i] == m.jnt_qposadr[j]
    for name in ("tcp", "spool_center"):
        m.site(name)
    for i in range(MAX_OBSTACLES):
        assert m.body_mocapid[m.body(f"obstacle_{i}").id] >= 0
    arm_mass = m.body_subtreemass[m.body("shoulder_link").id]
    assert 17.0 < arm_mass < 19.0  # UR5: 18.4 kg with the base
    assert m.body_subtreemass[m.body("spool").id] == pytest.approx(CELL.spool_mass, rel=1e-6)
    assert m.opt.timestep == 0.002


def test_forward_kinematics_equals_dh_chain(sim):
    m, d = sim.model, sim.data
    rng = np.random.default_rng(0)
    bodies = ["ur5_base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link"]
    bodies += ["wrist_2_link", "wrist_3_link", "flange"]
    try:
        for q in rng.uniform(-math.pi, math.pi, size=(30, 6)):
            d.qpos[sim.arm_qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            frames = dh_frames(q)
            # Body i (1..6) is DH frame i-1 turned by q_i about its z: same origin, same z.
            for i, name in enumerate(bodies):
                b = m.body(name).id
                if name == "flange":
                    F = frames[6]
                    np.testing.assert_allclose(d.xmat[b].reshape(3, 3), F[:3, :3], atol=1e-9)
                else:
                    F = frames[max(i - 1, 0)]
                    np.testing.assert_allclose(d.xmat[b].reshape(3, 3)[:, 2], F[:3, 2], atol=1e-9)
                np.testing.assert_allclose(d.xpos[b], F[:3, 3], atol=1e-9)
            tcp = frames[6][:3, 3] + CELL.tool_length * frames[6][:3, 2]
            np.testing.assert_allclose(d.site_xpos[sim.tcp_site], tcp, atol=1e-9)
            np.testing.assert_allclose(
                d.site_xmat[sim.tcp_site].reshape(3, 3), frames[6][:3, :3], atol=1e-9
            )
    finally:
        sim.reset_to_qpos0()


def test_home_pose_is_start_a_tool_down(sim, layout):
    sim.reset(layout, HOME_Q)
    pos, R = sim.tcp_pose()
    np.testing.assert_allclose(pos, CELL.start_tcp, atol=1e-9)
    np.testing.assert_allclose(R, TOOL_DOWN, atol=1e-9)
    assert not sim.collisions().in_collision
    assert sim.min_distance().distance > 0.1


def test_static_cell_matches_layout_numbers(sim):
    sim.reset_to_qpos0()
    s = CELL

    def check(name, box):
        lo, hi = geom_world_aabb(sim, name)
        np.testing.assert_allclose(lo, box.lo, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(hi, box.hi, atol=1e-9, err_msg=name)

    check("table_top", s.table_top)
    check("platform", s.platform)
    check("beam", s.beam)
    check("beam_post_0", s.beam_posts[0])
    check("beam_post_1", s.beam_posts[1])
    lo, hi = geom_world_aabb(sim, "pedestal")
    np.testing.assert_allclose(hi[2], s.arm_base[2])
    assert sim.model.geom_size[sim.model.geom("pedestal").id][0] == s.pedestal_radius
    np.testing.assert_allclose(sim.data.xpos[sim.model.body("ur5_base").id], s.arm_base)
    # Humanoid: standing at humanoid_xy, humanoid_height tall.
    m, d = sim.model, sim.data
    hb = m.body("humanoid").id
    np.testing.assert_allclose(d.xpos[hb][:2], s.humanoid_xy)
    tops = [
        d.geom_xpos[g][2] + m.geom_rbound[g]
        for g in range(m.ngeom)
        if m.geom_bodyid[g] == hb and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    ]
    assert max(tops) == pytest.approx(s.humanoid_height)
    # Obstacles: 0.32 x 0.22 x 0.12.
    for i in range(MAX_OBSTACLES):
        np.testing.assert_allclose(2 * m.geom_size[m.geom(f"obstacle_{i}").id], s.obstacle_size)


def test_spool_geometry_leaves_the_core_free(sim):
    """Sample points: nothing within the core radius is inside a wall box; everything in the
    annulus between the core's 12-gon corners (0.03 / cos 15 deg) and 0.0999 is; nothing
    beyond the outer 12-gon's corners (0.1 / cos 15 deg) is."""
    m = sim.model
    walls = [g for g in sim.spool_geoms if m.geom_contype[g] == 8]
    assert len(walls) == 12
    rng = np.random.default_rng(1)
    pts = rng.uniform([-0.11, -0.11, -0.099], [0.11, 0.11, 0.099], size=(20000, 3))
    r = np.linalg.norm(pts[:, :2], axis=1)
    covered = np.zeros(len(pts), bool)
    for g in walls:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        local = (pts - m.geom_pos[g]) @ R.reshape(3, 3)
        covered |= np.all(np.abs(local) <= m.geom_size[g], axis=1)
    assert not covered[r < CELL.spool_core_radius].any()
    corner = 1 / math.cos(math.pi / 12)
    assert covered[(r > CELL.spool_core_radius * corner + 1e-9) & (r < 0.0999)].all()
    assert not covered[r > CELL.spool_radius * corner + 1e-9].any()
    hull = m.geom("spool_hull").id
    assert m.geom_size[hull][0] == CELL.spool_radius


def test_claw_fits_the_core(sim):
    """Closed claw: the finger bundle's radius is below the core radius, the fingertips end
    at the TCP, and the palm clears the spool top when the claws are grasp_depth deep."""
    m = sim.model
    flange = m.body("flange").id
    for k in range(3):
        b = m.body(f"claw_finger_{k}").id
        g = m.geom(f"claw_finger_{k}").id
        assert m.body_parentid[b] == flange
        radial = np.linalg.norm(m.body_pos[b][:2]) + m.geom_size[g][0]
        assert radial < CELL.spool_core_radius - 0.01
        open_radial = radial + m.jnt_range[m.joint(f"claw_finger_{k}").id][1]
        assert open_radial < CELL.spool_core_radius
        tip = m.body_pos[b][2] + m.geom_pos[g][2] + m.geom_size[g][1] + m.geom_size[g][0]
        assert tip == pytest.approx(CELL.tool_length)
    palm = m.geom("claw_palm").id
    palm_bottom = m.geom_pos[palm][2] + m.geom_size[palm][1]
    assert CELL.tool_length - palm_bottom > CELL.grasp_depth + 0.01
    np.testing.assert_allclose(m.site_pos[sim.tcp_site], [0, 0, CELL.tool_length])


def test_cameras_match_specs(sim):
    sim.reset_to_qpos0()
    m, d = sim.model, sim.data
    for spec in cameras.CAMERAS:
        c = m.camera(spec.name).id
        assert m.cam_fovy[c] == spec.fovy == pytest.approx(43.0)
        np.testing.assert_allclose(d.cam_xpos[c], spec.pos)
        forward = -d.cam_xmat[c].reshape(3, 3)[:, 2]
        want = np.subtract(spec.target, spec.pos)
        np.testing.assert_allclose(forward, want / np.linalg.norm(want), atol=1e-5)
        np.testing.assert_allclose(
            d.cam_xmat[c].reshape(3, 3)[:, :2].T.ravel(),
            cameras.look_at_xyaxes(spec.pos, spec.target),
            atol=1e-5,
        )
        # The whole Kinect range sees the cell: the target is well inside it.
        assert 0.5 < np.linalg.norm(want) < 4.5


# ---------------------------------------------------------------------------------------------
# Distances
# ---------------------------------------------------------------------------------------------


def test_min_distance_hand_computed_fingers_over_the_beam(sim):
    """TCP straight above the beam's top face, tool down: the fingertips (whose lowest points
    are at the TCP) are nearest, at exactly TCP height minus the beam top."""
    lay = sample_layout(np.random.default_rng(3), 0)
    sim.reset(lay)
    for gap in (0.02, 0.035):
        target = np.array([0.30, 0.5 * (CELL.beam.lo[1] + CELL.beam.hi[1]), CELL.beam.hi[2] + gap])
        r = solve_ik(sim, target, TOOL_DOWN, HOME_Q, pos_tol=1e-10, rot_tol=1e-9)
        assert r.converged
        sim.set_arm(r.q)
        p = sim.min_distance()
        assert p.object == "beam" and p.env_geom == "beam"
        assert p.arm_geom.startswith("claw_finger_")
        assert p.distance == pytest.approx(gap, abs=1e-7)
        np.testing.assert_allclose(p.direction, [0, 0, -1], atol=1e-6)
        assert p.object_point[2] == pytest.approx(CELL.beam.hi[2], abs=1e-7)
        assert p.arm_point[2] - p.object_point[2] == pytest.approx(gap, abs=1e-7)


def test_min_distance_equals_brute_force(sim):
    rng = np.random.default_rng(4)
    checked = 0
    for seed in range(12):
        lay = sample_layout(np.random.default_rng(seed), int(rng.integers(0, 8)))
        sim.reset(lay)
        for _ in range(6):
            q = HOME_Q + rng.normal(0.0, 0.5, 6)
            sim.set_arm(q)
            for cutoff in (0.5, 0.15):
                fast = sim.min_distance(cutoff)
                slow, _, _ = sim.brute_force_min_distance(cutoff)
                assert fast.distance == pytest.approx(slow, abs=1e-9)
                checked += fast.distance < cutoff
                if fast.distance >= cutoff:
                    assert fast.object == "" and fast.distance == cutoff
                elif fast.distance > 1e-6:
                    gap = fast.object_point - fast.arm_point
                    assert np.linalg.norm(gap) == pytest.approx(fast.distance, abs=1e-6)
                    np.testing.assert_allclose(fast.direction, gap / np.linalg.norm(gap))
    assert checked > 50  # most configurations had something within the cutoff


def test_min_distance_counts_the_carried_spool(sim):
    lay = sample_layout(np.random.default_rng(5), 0)
    q = ik(sim, lay.place_pose())
    sim.reset(lay, q, grasped=True)
    p = sim.min_distance()
    # The carried spool's feet hover place_clearance above the platform at C.
    assert p.object == "platform" and p.arm_geom.startswith("spool_")
    assert p.distance == pytest.approx(CELL.place_clearance, abs=1e-6)
    assert p.distance == pytest.approx(sim.brute_force_min_distance()[0], abs=1e-12)
    sim.release_spool()
    assert sim.min_distance().arm_geom.startswith("claw_")


def test_inactive_obstacles_do_not_count(sim):
    lay = sample_layout(np.random.default_rng(6), 2)
    sim.reset(lay)
    assert sim.n_obstacles == 2
    names = {sim._geom_names[g] for g in sim._env_active}
    assert {"obstacle_0", "obstacle_1"} <= names and "obstacle_2" not in names
    parked = sim.data.mocap_pos[sim.obstacle_mocap[2:]]
    assert np.all(np.linalg.norm(parked[:, :2], axis=1) > 10)


# ---------------------------------------------------------------------------------------------
# Contacts and grasp
# ---------------------------------------------------------------------------------------------


def test_collision_with_the_table(sim):
    lay = sample_layout(np.random.default_rng(7), 0)
    sim.reset(lay)
    assert not sim.collisions().in_collision
    # TCP 3 cm into the table top, well away from the spool.
    r = solve_ik(sim, np.array([0.65, -0.45, CELL.table_z - 0.03]), TOOL_DOWN, HOME_Q)
    assert r.converged
    sim.set_arm(r.q)
    report = sim.collisions()
    assert report.in_collision
    assert any(a.startswith("claw_finger_") and b == "table_top" for a, b in report.pairs)
    assert sim.min_distance().distance < -0.02


def test_self_collision_of_non_adjacent_links(sim):
    lay = sample_layout(np.random.default_rng(7), 0)
    sim.reset(lay)
    q = np.array([0.0, -1.2, 3.1, 0.0, 0.0, 0.0])  # elbow folded: wrist onto the upper arm
    sim.set_arm(q)
    report = sim.collisions()
    assert report.in_collision
    links = {
        sim.model.body(int(sim.model.geom_bodyid[sim.model.geom(a).id])).name
        for a, _ in report.pairs
    }
    links |= {
        sim.model.body(int(sim.model.geom_bodyid[sim.model.geom(b).id])).name
        for _, b in report.pairs
    }
    assert "upper_arm_link" in links


def test_grasp_attach_release(sim):
    lay = sample_layout(np.random.default_rng(8), 4)
    q_b = ik(sim, lay.pregrasp_pose())
    q_g = ik(sim, lay.grasp_pose(), q_b)
    sim.reset(lay, q_b)
    ok, reason = sim.attach_spool()
    assert not ok and "above the spool top" in reason
    assert not sim.spool_attached
    assert sim.release_spool() == (False, "no spool attached")
    # Beside the core, at grasp height.
    off = lay.grasp_pose().pos + np.array([0.05, 0.0, 0.0])
    sim.set_arm(solve_ik(sim, off, TOOL_DOWN, q_g).q)
    ok, reason = sim.attach_spool()
    assert not ok and "from the spool axis" in reason
    # In the core: attach, the spool keeps its pose, and lifting carries it.
    sim.reset(lay, q_g, claw=CLAW_OPEN)
    assert not sim.collisions().in_collision
    spool0, _ = sim.spool_pose()
    assert sim.attach_spool() == (True, "")
    assert sim.attach_spool() == (False, "spool already attached")
    assert sim.spool_attached
    sim.step(q_g, 20)
    np.testing.assert_allclose(sim.spool_pose()[0], spool0, atol=1e-4)
    tcp0, _ = sim.tcp_pose()
    lifted = lay.grasp_pose().pos + np.array([0.0, 0.0, 0.15])
    q = sim.qpos_arm()
    for k in range(1, 11):
        q = solve_ik(
            sim, lay.grasp_pose().pos + (lifted - lay.grasp_pose().pos) * k / 10, TOOL_DOWN, q
        ).q
        assert not sim.step(q, 20).unstable
    for _ in range(5):
        sim.step(q, 20)
    tcp, _ = sim.tcp_pose()
    spool, _ = sim.spool_pose()
    assert tcp[2] - tcp0[2] == pytest.approx(0.15, abs=2e-3)
    np.testing.assert_allclose(spool - tcp, spool0 - tcp0, atol=3e-3)
    assert not sim.collisions().in_collision
    # Release: the spool falls back (1.5 cm lower after a while).
    assert sim.release_spool() == (True, "")
    for _ in range(10):
        sim.step(q, 20)
    assert sim.spool_pose()[0][2] < spool[2] - 0.1


def test_claw_contact_with_spool_counts_only_when_not_grasped(sim):
    lay = sample_layout(np.random.default_rng(9), 0)
    sim.reset(lay)
    # TCP in the core but 14 mm off the axis: a closed finger (outer radius 18 mm) presses
    # 2 mm into the core wall.
    g = lay.grasp_pose()
    q = solve_ik(
        sim, g.pos + np.array([0.014, 0.0, 0.0]), TOOL_DOWN, ik(sim, lay.pregrasp_pose())
    ).q
    sim.set_arm(q)
    report = sim.collisions()
    assert report.in_collision
    assert all(a.startswith("claw_") and b.startswith("spool_wall_") for a, b in report.pairs)
    assert sim.attach_spool().ok
    assert not sim.collisions().in_collision


def test_reachability_of_b_grasp_and_c(sim):
    """For 50 layouts, B, the grasp and C are reachable tool down on the home branch, with no
    contact and a clearance margin; C also with the spool in the claw."""
    rng = np.random.default_rng(10)
    worst = np.inf
    for seed in range(50):
        lay = sample_layout(np.random.default_rng(1000 + seed), int(rng.integers(3, 8)))
        sim.reset(lay)
        q_b = ik(sim, lay.pregrasp_pose())
        q_g = ik(sim, lay.grasp_pose(), q_b)
        q_c = ik(sim, lay.place_pose())
        for q in (q_b, q_g):
            sim.set_arm(q)
            assert not sim.collisions().in_collision, (seed, sim.collisions())
            worst = min(worst, sim.min_distance().distance)
        sim.reset(lay, q_c, grasped=True)
        assert not sim.collisions().in_collision, (seed, sim.collisions())
        assert sim.min_distance().distance == pytest.approx(CELL.place_clearance, abs=1e-6)
        pos, R = sim.tcp_pose()
        np.testing.assert_allclose(pos, lay.place_pose().pos, atol=1e-5)
        np.testing.assert_allclose(R, TOOL_DOWN, atol=1e-5)
    assert worst > 0.015


def test_solve_ik_recovers_random_poses(sim):
    sim.reset_to_qpos0()
    rng = np.random.default_rng(12)
    d = scratch(sim)
    for _ in range(20):
        q_true = HOME_Q + rng.uniform(-0.6, 0.6, 6)
        d.qpos[sim.arm_qpos_adr] = q_true
        mujoco.mj_kinematics(sim.model, d)
        pos = d.site_xpos[sim.tcp_site].copy()
        rot = d.site_xmat[sim.tcp_site].reshape(3, 3).copy()
        r = solve_ik(sim, pos, rot, q_true + rng.normal(0, 0.1, 6))
        assert r.converged and r.pos_error < 1e-6 and r.rot_error < 1e-5
        d.qpos[sim.arm_qpos_adr] = r.q
        mujoco.mj_kinematics(sim.model, d)
        np.testing.assert_allclose(d.site_xpos[sim.tcp_site], pos, atol=1e-6)
        np.testing.assert_allclose(d.site_xmat[sim.tcp_site].reshape(3, 3), rot, atol=1e-5)
    # The simulation's own state is untouched.
    np.testing.assert_array_equal(sim.qpos_arm(), np.zeros(6))


# ---------------------------------------------------------------------------------------------
# Stepping
# ---------------------------------------------------------------------------------------------


def test_claw_opens_all_three_fingers(sim, layout):
    """The three finger servos move together: within 1 mm of the target in 40 ms,
    within 0.2 mm in 80 ms, never past the limit that keeps them off the core wall."""
    sim.reset(layout)
    fingers = sim.claw_qpos_adr
    limit = sim.model.jnt_range[sim.model.joint("claw_finger_0").id, 1]
    for target in (CLAW_OPEN, 0.0):
        widest = 0.0
        for k in range(8):
            sim.step(HOME_Q, 5, claw=target)
            widest = max(widest, sim.data.qpos[fingers].max())
            if k == 3:
                np.testing.assert_allclose(sim.data.qpos[fingers], target, atol=1e-3)
        np.testing.assert_allclose(sim.data.qpos[fingers], target, atol=2e-4)
        assert widest < limit + 1e-4


def test_servo_tracking_and_gravity_hold(sim, layout):
    sim.reset(layout)
    assert not sim.step(HOME_Q, 50).unstable
    np.testing.assert_allclose(sim.qpos_arm(), HOME_Q, atol=1e-6)
    # A 0.05 rad step on every joint (1.25 rad/s at 25 Hz) is followed within 3 mrad in 40 ms.
    target = HOME_Q + 0.05 * np.array([1, -1, 1, 1, -1, 1])
    sim.step(target, 20)
    assert np.abs(sim.qpos_arm() - target).max() < 3e-3
    sim.step(target, 20)
    assert np.abs(sim.qpos_arm() - target).max() < 2e-4
    # Targets beyond the limits are clipped.
    sim.step(np.full(6, 10.0), 1)
    assert np.all(sim.data.ctrl[sim.arm_actuators] <= sim.joint_high)


def test_same_inputs_same_trajectory(sim, layout):
    rng = np.random.default_rng(0)
    targets = HOME_Q + np.cumsum(rng.normal(0, 0.02, (15, 6)), axis=0)
    runs = []
    for _ in range(2):
        sim.reset(layout)
        for t in targets:
            sim.step(t, 10)
        runs.append(sim.data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_instability_is_reported_not_raised(sim, layout):
    sim.reset(layout)
    sim.data.qvel[sim.arm_dof_adr[0]] = np.nan
    messages: list[str] = []
    mujoco.set_mju_user_warning(messages.append)  # instead of writing MUJOCO_LOG.TXT
    try:
        info = sim.step(HOME_Q, 5)
    finally:
        mujoco.set_mju_user_warning(None)
    assert info.unstable and info.reason.startswith("MuJoCo warning")
    assert messages
    sim.reset(layout)
    assert not sim.step(HOME_Q, 5).unstable


# ---------------------------------------------------------------------------------------------
# Cameras
# ---------------------------------------------------------------------------------------------


def test_intrinsics():
    k = cameras.intrinsics(640, 480)
    assert k.fx == k.fy == pytest.approx(240 / math.tan(math.radians(21.5)))
    assert (k.cx, k.cy) == (319.5, 239.5)
    assert math.degrees(2 * math.atan(320 / k.fx)) == pytest.approx(55.4, abs=0.1)
    K = k.matrix()
    assert K.shape == (3, 3) and K[2, 2] == 1


def test_raycast_depth_matches_the_pinhole_model(sim):
    """Kinect_1 looks at the table. Where a pixel ray (from cameras.py, not from the model)
    meets the free table top, the GL-free depth equals that intersection's z-depth."""
    lay = sample_layout(np.random.default_rng(2), 0)
    sim.reset(lay)
    W, H = 40, 30
    depth = sim.raycast_depth(W, H, kinect=False)
    assert depth.shape == (3, H, W) and depth.dtype == np.float32
    spec = cameras.CAMERAS[1]
    xy = cameras.look_at_xyaxes(spec.pos, spec.target)
    R = np.column_stack([xy[:3], xy[3:], np.cross(xy[:3], xy[3:])])
    rays = cameras.pixel_rays(W, H) @ R.T  # world directions, z-depth 1 per unit
    t = (CELL.table_z - spec.pos[2]) / rays[..., 2]
    hit = np.asarray(spec.pos) + t[..., None] * rays
    table = (
        (hit[..., 0] > CELL.table_top.lo[0] + 0.05)
        & (hit[..., 0] < CELL.table_top.hi[0] - 0.05)
        & (hit[..., 1] > CELL.table_top.lo[1] + 0.05)
        & (hit[..., 1] < CELL.table_top.hi[1] - 0.05)
        & (np.linalg.norm(hit[..., :2] - lay.spool_xy, axis=-1) > 0.25)
    )
    err = np.abs(depth[1] - t)[table]
    assert table.sum() > 100
    assert np.mean(err < 1e-4) > 0.9  # a few pixels see the beam, arm or humanoid in front


def test_kinect_depth_model():
    z = np.full((200, 200), 2.0)
    z[0, :10] = 0.3
    z[1, :10] = 5.0
    clean = cameras.kinect_depth(z)
    assert clean.dtype == np.float32
    assert np.all(clean[0, :10] == 0) and np.all(clean[1, :10] == 0)
    assert np.all(clean[2:] == 2.0)
    a = cameras.kinect_depth(z, np.random.default_rng(0))
    b = cameras.kinect_depth(z, np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    valid = a[2:] > 0
    assert np.mean(~valid) == pytest.approx(0.02, abs=0.005)
    assert np.std(a[2:][valid] - 2.0) == pytest.approx(1.5e-3 * 4.0, rel=0.05)


@pytest.mark.render
def test_render_shapes_and_depth_modes_agree(sim):
    lay = sample_layout(np.random.default_rng(3), 6)
    sim.reset(lay)
    W, H = 32, 24
    rgb, depth = sim.render_rgbd(W, H, kinect=False)
    assert rgb.shape == (3, H, W, 3) and rgb.dtype == np.uint8
    assert depth.shape == (3, H, W) and depth.dtype == np.float32
    assert rgb.std() > 10  # not blank
    ray = sim.raycast_depth(W, H, kinect=False)
    far = 0.99 * sim.model.vis.map.zfar * sim.model.stat.extent
    both = (depth < far) & (ray < far)
    assert both.mean() > 0.5
    assert np.median(np.abs(depth - ray)[both]) < 0.01
    assert np.mean(np.abs(depth - ray)[both] < 0.01) > 0.95
    # Kinect processing: valid range, seeded noise, invalid pixels are 0.
    _, k1 = sim.render_rgbd(W, H, np.random.default_rng(1))
    _, k2 = sim.render_rgbd(W, H, np.random.default_rng(1))
    np.testing.assert_array_equal(k1, k2)
    valid = k1 > 0
    assert np.all((k1[valid] >= 0.5) & (k1[valid] <= 4.5))
    _, k3 = sim.render_rgbd(2 * W, 2 * H)
    assert k3.shape == (3, 2 * H, 2 * W)


def test_after_each_step_calls_back_once_per_step_and_only_inside_the_block(sim, layout):
    sim.reset(layout)
    seen: list[tuple[str, float]] = []
    q = sim.qpos_arm()
    with sim.after_each_step(lambda: seen.append(("outer", sim.time))):
        sim.step(q, 5)
        with sim.after_each_step(lambda: seen.append(("inner", sim.time))):
            sim.step(q, 5)
        sim.step(q, 5)
    sim.step(q, 5)
    dt = 5 * sim.model.opt.timestep
    start = sim.time - 4 * dt
    assert [name for name, _ in seen] == ["outer", "outer", "inner", "outer"]
    # each callback sees the state after its step: the clock has advanced by that step
    np.testing.assert_allclose([t - start for _, t in seen], [dt, 2 * dt, 2 * dt, 3 * dt])
    with pytest.raises(RuntimeError), sim.after_each_step(lambda: seen.append(("x", 0.0))):
        raise RuntimeError("the block fails")
    sim.step(q, 5)
    assert len(seen) == 4  # the hook left with the failed block
