"""The OMPL planner: its validity checker against the env's own collision test, checked
plans, planning failures as an episode outcome, the policy through `cfrs eval`, phase goals
from a plan."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("ompl")

import cfrs.envs  # noqa: F401
from cfrs.envs import kinematics as kin
from cfrs.envs import tasks
from cfrs.envs.scripted import SceneChecker
from cfrs.evaluation import evaluate as ev
from cfrs.evaluation.episodes import failure_kind, run_episode
from cfrs.planning.ompl_planner import (
    OmplParams,
    OmplPlanner,
    OmplPolicy,
    OmplRoute,
    PlanningFailed,
    StateChecker,
    on_reference_branch,
    phase_goals_of_plan,
)
from cfrs.policies import make_policy

SEED = ev.TRAINED_SEED_BASE


def test_reference_branch_test_equals_ik_branch():
    rng = np.random.default_rng(0)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (5000, 6))
    fast = np.array([on_reference_branch(row) for row in q])
    assert np.array_equal(fast, kin.ik_branch(q) == tasks.REFERENCE_BRANCH)
    assert 0.05 < fast.mean() < 0.3  # both answers occur


def _samples(env, n, rng):
    """Configurations on the reference branch scattered around the segment's start and goal
    (many in contact with the beam, the table or the obstacles, many free)."""
    e = env.unwrapped
    q0 = e.sim.qpos_arm()
    qg = tasks.configuration(e.goal, q0)
    out = []
    while len(out) < n:
        t = rng.uniform()
        q = (1 - t) * q0 + t * qg + rng.normal(0.0, 0.35, 6)
        if on_reference_branch(q):
            out.append(q)
    return out


@pytest.mark.parametrize("segment", ["reach", "transfer"])
def test_validity_checker_agrees_with_the_env_collision_test(segment):
    """On the env's own simulation: the arm teleported (and a carried spool moved rigidly
    with the TCP via `Simulation.set_spool_pose`), then `Simulation.collisions` and
    `min_distance`; the planner's checker works on its scratch copy."""
    env = gym.make(f"cfrs/Textile{segment.capitalize()}-v0", n_obstacles=7)
    env.reset(seed=SEED + 2)
    e = env.unwrapped
    checker = SceneChecker(e.sim)
    checker.sync(e.sim, e.layout)
    p, R = e.sim.tcp_pose()
    ps, Rs = e.sim.spool_pose()
    rel_p, rel_R = R.T @ (ps - p), R.T @ Rs
    plain = StateChecker(checker, 0.0, np.zeros((1, 6)) + 99, 0.0)
    clear = StateChecker(checker, 0.02, np.zeros((1, 6)) + 99, 0.0)
    rng = np.random.default_rng(1)
    verdicts = []
    for q in _samples(env, 250, rng):  # enough that every class occurs
        e.sim.set_arm(q)
        if e.sim.spool_attached:
            tp, tR = kin.forward(q)
            e.sim.set_spool_pose(tp + tR @ rel_p, tR @ rel_R)
        hit = e.sim.collisions().in_collision
        distance = e.sim.min_distance().distance
        assert plain(q) == (not hit)
        assert clear(q) == (not hit and distance >= 0.02)
        verdicts.append((hit, distance))
    hits = sum(h for h, _ in verdicts)
    near = sum(not h and d < 0.02 for h, d in verdicts)
    assert 10 <= hits <= 240 and near >= 3  # every class occurs
    env.close()


def test_reach_plan_is_checked_and_measured():
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=7)
    env.reset(seed=SEED)
    e = env.unwrapped
    planner = OmplPlanner(e.sim)
    path, query = planner.plan(e.sim, e.layout, e.goal, e.max_joint_step, "reach")
    assert query.solved and query.stage == "reach" and query.planner == "rrtconnect"
    assert np.array_equal(path[0], e.sim.qpos_arm())
    np.testing.assert_allclose(kin.forward(path[-1])[0], e.goal.pos, atol=1e-9)
    assert np.max(np.abs(np.diff(path, axis=0))) <= e.max_joint_step + 1e-12
    # Every row again, on a fresh checker: contact-free, clearance outside the end balls.
    checker = SceneChecker(e.sim)
    checker.sync(e.sim, e.layout)
    least = np.inf
    for q in path:
        hit, _ = checker.collides(q)
        assert not hit
        ends = np.min(np.linalg.norm(np.stack([path[0], path[-1]]) - q, axis=1))
        if ends > OmplParams().endpoint_radius:
            least = min(least, checker.sim.min_distance().distance)
    assert least >= 0.02 and query.clearance_m == pytest.approx(least)
    tcp = np.array([kin.forward(q)[0] for q in path])
    assert query.tcp_length_m == pytest.approx(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1)))
    assert query.tcp_length_m > np.linalg.norm(tcp[-1] - tcp[0])  # the detour over the beam
    assert 0 < query.planning_time_s < query.query_time_s and query.checks > 0
    env.close()


def test_planner_failure_is_the_outcome_planning():
    """An impossible clearance (0.3 m over the beam): the query times out, the episode ends
    with failure 'planning: ...', nothing crashes, and the failed query is reported."""
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=3)
    policy = OmplPolicy(env, OmplParams(clearance=0.3, time_limit=0.2, attempts=1))
    record = run_episode(env, policy, 0, SEED, 3)
    assert not record.success and not record.collision and record.steps == 0
    assert record.failure.startswith("planning: rrtconnect")
    assert failure_kind(record.failure) == "planning"
    (query,) = policy.queries
    assert not query.solved and query.planning_time_s >= 0.15
    with pytest.raises(PlanningFailed, match="rrtconnect"):
        policy.reset()
    env.close()


def test_eval_ompl_runs_the_full_task_and_reports_queries():
    result = ev.evaluate(ev.EvalConfig(env="full", policy="ompl", episodes=1, seed=SEED + 1))
    assert result["successes"] == 1 and result["collisions"] == 0
    assert [q["stage"] for q in result["queries"]] == ["reach", "transfer", "return"]
    summary = result["planning"]
    assert summary["queries"] == summary["solved"] == 3
    assert summary["min_clearance_m"] >= 0.02
    assert summary["median_planning_ms"] > 0


@pytest.mark.parametrize(
    ("kwargs", "bad"),
    [
        ({"planner": "rrt"}, "planner"),
        ({"time_limit": 0}, "time_limit"),
        ({"clearance": -1}, "clearance"),
    ],
)
def test_bad_params_name_the_field(kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        OmplParams(**kwargs)


def test_eval_rejects_a_bad_planner_in_one_line(capsys):
    from cfrs.cli import main

    assert main(["eval", "--policy", "ompl", "--planner", "rrt", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "planner must be one of rrtconnect" in err[0]


def test_phase_goals_from_an_ompl_plan():
    """`OmplRoute` as the env's phase-goal source: a valid route ending at the goal, with a
    lift-off and via points; the route follower reaches the goal along it."""
    route = OmplRoute()
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=5, phase_goals=True, phase_route=route)
    env.reset(seed=SEED + 3)
    e = env.unwrapped
    goals = e.tracker.route
    assert goals[0].phase == "start" and goals[-1].phase == "align" and len(goals) >= 3
    np.testing.assert_allclose(goals[-1].position, e.goal.pos)
    assert route.fallbacks == 0 and route.queries[0].solved
    record = run_episode(env, make_policy("route", env), 0, SEED + 3, 5)
    assert record.success and not record.collision
    with pytest.raises(ValueError, match="shape"):
        phase_goals_of_plan(np.zeros((3, 5)), e.goal.pos)
    env.close()
