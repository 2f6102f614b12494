"""Segments and scripted skills: start states, grasp and placement in the physics, failures."""

from pathlib import Path

import numpy as np
import pytest

from cfrs.envs import tasks
from cfrs.envs.layout import sample_layout
from cfrs.envs.simulation import CLAW_OPEN, Simulation


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    s.model.opt.timestep = 0.004
    return s


def test_start_states(sim):
    layout = sample_layout(np.random.default_rng(0), 5)
    for stage, pose in (
        ("reach", layout.start_pose()),
        ("transfer", layout.pregrasp_pose()),
        ("return", tasks.retreat_pose(layout)),
    ):
        tasks.start_state(sim, layout, stage)
        pos, _ = sim.tcp_pose()
        np.testing.assert_allclose(pos, pose.pos, atol=1e-6)
        assert not sim.collisions().in_collision
        assert sim.spool_attached == (stage == "transfer")
    spool, _ = sim.spool_pose()  # return: the spool stands on the platform at C
    np.testing.assert_allclose(spool[:2], layout.place_xy, atol=1e-9)


def test_grasp_then_place_move_the_spool(sim):
    layout = sample_layout(np.random.default_rng(3), 4)
    tasks.start_state(sim, layout, "reach")
    sim.set_arm(tasks.configuration(layout.pregrasp_pose()))  # at B
    result = tasks.grasp(sim, layout, 10)
    assert result.ok, result.reason
    assert sim.spool_attached
    spool, _ = sim.spool_pose()
    tcp, _ = sim.tcp_pose()
    np.testing.assert_allclose(tcp, layout.pregrasp_pose().pos, atol=3e-3)
    assert np.linalg.norm(spool - tcp) < 3e-3  # the spool's centre rides on the TCP
    c = layout.place_pose()
    above = type(c)(c.pos + np.array([0.0, 0.0, 0.1]), c.rot)
    q_above = tasks.configuration(above)
    sim.set_arm(q_above)  # teleport 10 cm above C: the weld pulls the spool along
    for _ in range(30):
        sim.step(q_above, 10, claw=CLAW_OPEN)
    assert tasks._follow(sim, tasks._vertical(sim, -0.1), 10, CLAW_OPEN).ok  # down to C
    assert sim.min_distance().distance == pytest.approx(layout.spec.place_clearance, abs=2e-3)
    result = tasks.place(sim, layout, 10)
    assert result.ok, result.reason
    assert not sim.spool_attached
    spool, _ = sim.spool_pose()
    np.testing.assert_allclose(spool[:2], layout.place_xy, atol=5e-3)
    assert spool[2] == pytest.approx(layout.spec.platform_z + 0.1, abs=2e-3)  # standing on it


def test_grasp_fails_with_a_reason_when_misaligned(sim):
    layout = sample_layout(np.random.default_rng(4), 3)
    tasks.start_state(sim, layout, "reach")
    b = layout.pregrasp_pose()
    off = type(b)(b.pos + np.array([0.05, 0.0, 0.0]), b.rot)  # 5 cm off the spool axis
    sim.set_arm(tasks.configuration(off))
    result = tasks.grasp(sim, layout, 10)
    assert not result.ok
    assert "spool" in result.reason


def test_claw_ramp_does_not_overshoot(sim):
    layout = sample_layout(np.random.default_rng(5), 3)
    tasks.start_state(sim, layout, "reach")
    q = sim.qpos_arm()
    peak = 0.0
    for c in np.linspace(0.0, CLAW_OPEN, tasks.CLAW_STEPS + 1)[1:]:
        for _ in range(10):  # every physics substep
            sim.step(q, 1, claw=float(c))
            peak = max(peak, float(sim.data.qpos[sim.claw_qpos_adr].max()))
    for _ in range(100):
        sim.step(q, 1, claw=CLAW_OPEN)
        peak = max(peak, float(sim.data.qpos[sim.claw_qpos_adr].max()))
    assert peak <= CLAW_OPEN + 2e-4
    np.testing.assert_allclose(sim.data.qpos[sim.claw_qpos_adr], CLAW_OPEN, atol=2e-4)


@pytest.mark.parametrize("key", ["state_10000013_6", "state_10000020_3"])
def test_a_grasp_handed_over_by_a_moving_arm_waits_for_rest(monkeypatch, key):
    """Two hand-overs recorded from the cluttered full task (a trained reach policy arriving
    at B at up to 0.19 rad/s; `tests/data/moving_handover_states.npz`, MuJoCo integration
    states): aligned at once, the claws meet the spool wall as they open; held to rest first,
    both grasp."""
    import mujoco

    from cfrs.envs.cell_env import TextileCellEnv

    seed, n = (int(x) for x in key.split("_")[1:])
    states = np.load(Path(__file__).parents[1] / "data" / "moving_handover_states.npz")
    outcomes, rest_steps = {}, tasks.MAX_REST_STEPS
    for wait in (0, rest_steps):
        env = TextileCellEnv("full", cell="cluttered", n_obstacles=n, phase_goals=True)
        env.reset(seed=seed)
        sim = env.sim
        mujoco.mj_setState(sim.model, sim.data, states[key], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(sim.model, sim.data)
        assert np.abs(sim.data.qvel[sim.arm_dof_adr]).max() > 0.1  # still moving
        monkeypatch.setattr(tasks, "MAX_REST_STEPS", wait)
        outcomes[wait] = tasks.grasp(sim, env.layout, env.frame_skip)
        env.close()
    assert not outcomes[0].ok and "spool_wall" in outcomes[0].reason
    assert outcomes[rest_steps].ok
