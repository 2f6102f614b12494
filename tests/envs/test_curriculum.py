"""TCP-space actions and the scripted start-state curriculum."""

import gymnasium as gym
import numpy as np
import pytest

import cfrs.envs  # noqa: F401
from cfrs.envs import kinematics as kin
from cfrs.envs.curriculum import ScriptedStarts


def make(**kwargs):
    return gym.make("cfrs/TextileReach-v0", max_episode_steps=200, **kwargs)


def test_tcp_action_moves_the_tcp_along_the_commanded_axis():
    env = make(action_mode="tcp")
    env.reset(seed=4)
    u = env.unwrapped
    p0, r0 = u.sim.tcp_pose()
    for _ in range(5):
        env.step(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    for _ in range(15):
        env.step(np.zeros(6))
    p1, r1 = u.sim.tcp_pose()
    moved = p1 - p0
    # five steps of 2 cm up, open loop: linearisation and servo sag leave ~7 mm short
    assert moved[2] == pytest.approx(5 * 0.02, abs=0.01)
    assert np.abs(moved[:2]).max() < 0.004
    assert kin.max_euler_error_deg(r0, r1) < 0.5


def test_tcp_rotation_action_turns_about_the_world_axis():
    env = make(action_mode="tcp")
    env.reset(seed=4)
    u = env.unwrapped
    p0, r0 = u.sim.tcp_pose()
    for _ in range(4):
        env.step(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))
    for _ in range(15):
        env.step(np.zeros(6))
    p1, r1 = u.sim.tcp_pose()
    turn = kin.rotation_log(r1 @ r0.T)
    np.testing.assert_allclose(turn, [0.0, 0.0, 4 * 0.05], atol=0.01)
    assert np.linalg.norm(p1 - p0) < 0.003


def test_tcp_mode_is_deterministic_and_bounded_per_joint():
    actions = np.random.default_rng(1).uniform(-1, 1, (30, 6))
    runs = []
    for _ in range(2):
        env = make(action_mode="tcp", n_obstacles=4)
        obs, _ = env.reset(seed=9)
        out, u = [obs], env.unwrapped
        for a in actions:
            before = u._target.copy()
            obs, *_, term, trunc, _ = env.step(a)
            assert np.abs(u._target - before).max() <= u.max_joint_step + 1e-12
            out.append(obs)
            if term or trunc:
                break
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_mode": "cartesian"}, "action_mode must be one of"),
        ({"max_tcp_step": 0.0}, "max_tcp_step"),
        ({"max_tcp_rotation": 1.0}, "max_tcp_rotation"),
    ],
)
def test_bad_action_arguments_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_scripted_starts_begin_along_the_path_and_nearer_the_goal():
    env = ScriptedStarts(make(), fraction=1.0)
    plain = make()
    skipped = []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        _, start = plain.reset(seed=seed)
        k = info["scripted_start_steps"]
        skipped.append(k)
        assert 1 <= k < env.plan_rows
        assert env.unwrapped.stage == "reach"
        if k >= 35:  # far along the scripted path: past the beam, near the goal
            assert info["e_pos"] < 0.5 * start["e_pos"]
    assert len(set(skipped)) > 1


def test_scripted_starts_reproduce_and_fraction_zero_is_the_plain_env():
    a = ScriptedStarts(make(action_mode="tcp"), fraction=0.5)
    b = ScriptedStarts(make(action_mode="tcp"), fraction=0.5)
    for seed in (3, 4, 5):
        oa, ia = a.reset(seed=seed)
        ob, ib = b.reset(seed=seed)
        np.testing.assert_array_equal(oa, ob)
        assert ia["scripted_start_steps"] == ib["scripted_start_steps"]
    off = ScriptedStarts(make(), fraction=0.0)
    o1, info = off.reset(seed=7)
    o2, _ = make().reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    assert info["scripted_start_steps"] == 0


def test_hand_overs_cover_the_path_and_stop_short_of_the_goal():
    env = ScriptedStarts(make(n_obstacles=5), fraction=1.0)
    fractions = []
    for seed in range(12):
        _, info = env.reset(seed=seed)
        assert env.unwrapped.stage == "reach" and info["e_pos"] > 0.01
        fractions.append(info["scripted_start_steps"] / env.plan_rows)
    assert min(fractions) < 0.3 and max(fractions) > 0.7


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"fraction": 1.5}, "fraction"), ({"fraction": -0.1}, "fraction")],
)
def test_bad_curriculum_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ScriptedStarts(make(), **kwargs)
