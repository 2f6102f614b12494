"""The scripted reference controller and the straight-line baseline, on seeded scenes."""

import gymnasium as gym
import numpy as np
import pytest

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs.envs import kinematics as kin
from cfrs.envs import tasks
from cfrs.envs.scripted import (
    ScriptedPolicy,
    StraightLinePolicy,
    crosses_beam,
)

SEGMENT_IDS = {
    "reach": "cfrs/TextileReach-v0",
    "transfer": "cfrs/TextileTransfer-v0",
    "return": "cfrs/TextileReturn-v0",
    "full": "cfrs/TextileFull-v0",
}


def run(env, policy, seed):
    env.reset(seed=seed)
    policy.reset()
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs=None))
        steps += 1
        assert info["collision"] is False or isinstance(policy, StraightLinePolicy)
        if terminated or truncated:
            return info, steps


@pytest.mark.parametrize("segment", ["reach", "transfer", "return", "full"])
def test_scripted_policy_solves_seeded_scenes(segment):
    seeds = (0, 1) if segment == "full" else (0, 1, 2)
    for seed, n_obstacles in zip(seeds, (3, 5, 7), strict=False):
        env = gym.make(SEGMENT_IDS[segment], n_obstacles=n_obstacles)
        policy = ScriptedPolicy(env)
        info, steps = run(env, policy, seed)
        assert info["is_success"], (segment, seed, info.get("failure"), info["e_pos"])
        assert info["e_pos"] < 0.010 and info["e_rot"] < 3.0
        assert steps < 600
        stages = [p.route for p in policy.plans]
        assert len(stages) == (3 if segment == "full" else 1)


def test_plan_is_smooth_on_the_reference_branch_and_clears_the_beam():
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=5)
    env.reset(seed=3)
    policy = ScriptedPolicy(env)
    policy.reset()
    plan = policy.plan
    u = env.unwrapped
    assert plan.route.startswith("over")  # A -> B crosses the beam: a detour was needed
    assert plan.clearance >= policy.params.clearance
    steps = np.abs(np.diff(plan.path, axis=0)).max(axis=1)
    assert steps.max() <= u.max_joint_step + 1e-9
    assert np.all(kin.ik_branch(plan.path) == tasks.REFERENCE_BRANCH)
    np.testing.assert_allclose(plan.path[0], u.sim.qpos_arm())
    pos, _ = kin.forward(plan.path[-1])
    above = u.goal.pos + np.array([0.0, 0.0, policy.params.approach_height])
    np.testing.assert_allclose(pos, above, atol=1e-6)
    # The TCP passes the beam's y slab above the beam's top.
    tcp = kin.forward(plan.path)[0]
    beam = u.layout.spec.beam
    over_slab = (tcp[:, 1] > beam.lo[1] - 0.02) & (tcp[:, 1] < beam.hi[1] + 0.02)
    assert over_slab.any() and tcp[over_slab, 2].min() > beam.hi[2] + 0.03


def test_planning_leaves_the_env_untouched():
    env = gym.make("cfrs/TextileTransfer-v0", n_obstacles=6)
    env.reset(seed=5)
    u = env.unwrapped
    before = (
        u.sim.data.qpos.copy(),
        u.sim.data.qvel.copy(),
        u.sim.data.ctrl.copy(),
        u.sim.time,
        u._target.copy(),
        u.np_random.bit_generator.state,
    )
    ScriptedPolicy(env).reset()
    after = (
        u.sim.data.qpos,
        u.sim.data.qvel,
        u.sim.data.ctrl,
        u.sim.time,
        u._target,
        u.np_random.bit_generator.state,
    )
    for a, b in zip(before[:3], after[:3], strict=True):
        np.testing.assert_array_equal(a, b)
    assert before[3] == after[3] and before[5] == after[5]
    np.testing.assert_array_equal(before[4], after[4])


def test_same_seed_same_actions_and_replanning_on_a_new_episode():
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=4)
    policy = ScriptedPolicy(env)
    first = []
    for _ in range(2):
        env.reset(seed=11)
        policy.reset()
        first.append([policy() for _ in range(10)])
        for a in first[-1]:
            assert a.dtype == np.float32 and a.shape == (6,) and np.abs(a).max() <= 1.0
    np.testing.assert_array_equal(first[0], first[1])
    # Without reset(), a new episode is noticed (layout and clock change) and re-planned.
    env.reset(seed=11)
    policy.reset()
    for _ in range(5):
        env.step(policy())
    env.reset(seed=12)
    goal = env.unwrapped.goal.pos.copy()
    policy()
    np.testing.assert_allclose(policy.plan.goal.pos, goal)


def test_crosses_beam():
    env = gym.make("cfrs/TextileFull-v0", n_obstacles=3)
    env.reset(seed=0)
    layout = env.unwrapped.layout
    a, b, c = (p.pos for p in (layout.start_pose(), layout.pregrasp_pose(), layout.place_pose()))
    assert crosses_beam(a, b, layout)
    assert crosses_beam(b, c, layout)
    assert not crosses_beam(c, a, layout)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_straight_line_hits_the_beam(seed):
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=3 + seed)
    policy = StraightLinePolicy(env)
    info, _ = run(env, policy, seed)
    assert policy.plan.route == "line"
    assert info["collision"] and not info["is_success"]
    assert any("beam" in pair for pair in info["collision_pairs"]) or info["nearest"] == "beam"


@pytest.mark.slow
@pytest.mark.parametrize("segment", ["reach", "transfer", "return", "full"])
def test_scripted_success_rate_over_100_scenes(segment):
    envs = {n: gym.make(SEGMENT_IDS[segment], n_obstacles=n) for n in range(3, 8)}
    policies = {n: ScriptedPolicy(env) for n, env in envs.items()}
    outcomes = []
    for k in range(100):
        n = 3 + k % 5
        info, _ = run(envs[n], policies[n], 10_000 + k)
        outcomes.append((info["is_success"], info.get("failure")))
    rate = np.mean([ok for ok, _ in outcomes])
    failures = [why for ok, why in outcomes if not ok]
    assert rate >= 0.95, (segment, rate, failures[:5])


@pytest.mark.slow
def test_straight_line_collision_rate_over_100_reach_scenes():
    envs = {n: gym.make("cfrs/TextileReach-v0", n_obstacles=n) for n in range(3, 8)}
    hits = 0
    for k in range(100):
        n = 3 + k % 5
        info, _ = run(envs[n], StraightLinePolicy(envs[n]), 20_000 + k)
        pairs = info.get("collision_pairs", ())
        hits += info["collision"] and (any("beam" in p for p in pairs) or info["nearest"] == "beam")
    assert hits >= 90
