"""Phase goals: route reduction, validation, latching, the staged potential in the env."""

import itertools

import gymnasium as gym
import numpy as np
import pytest

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs.envs import phase_goals as pg
from cfrs.envs.cell_env import STATE_DIM, state_layout
from cfrs.envs.layout import (
    CELL,
    CLUTTERED,
    fixture_boxes,
    obstacle_boxes,
    points_in_solids,
    sample_layout,
)
from cfrs.envs.scripted import RouteFollower

SEGMENT_IDS = {
    "reach": "cfrs/TextileReach-v0",
    "transfer": "cfrs/TextileTransfer-v0",
    "return": "cfrs/TextileReturn-v0",
}


def make(segment="reach", **kwargs):
    kwargs.setdefault("phase_goals", True)
    kwargs.setdefault("action_mode", "tcp")
    return gym.make(SEGMENT_IDS.get(segment, "cfrs/TextileFull-v0"), **kwargs)


# ---- route_from_path --------------------------------------------------------------------------


def test_route_from_an_up_over_down_path_keeps_its_corners():
    up = np.linspace([0, 0, 1.0], [0, 0, 1.2], 11)
    over = np.linspace([0, 0, 1.2], [0.5, 0, 1.2], 26)
    down = np.linspace([0.5, 0, 1.2], [0.5, 0, 1.0], 11)
    path = np.vstack([up, over[1:], down[1:]])
    route = pg.route_from_path(path, [0.5, 0, 1.0])
    assert [g.phase for g in route] == ["start", "avoid", "align"]
    np.testing.assert_allclose(route[0].pos, [0, 0, 1.2], atol=1e-12)
    np.testing.assert_allclose(route[1].pos, [0.5, 0, 1.2], atol=1e-12)
    np.testing.assert_allclose(route[2].pos, [0.5, 0, 1.0], atol=1e-12)
    assert route[0].tolerance == pg.DEFAULT_TOLERANCE and route[2].tolerance == 0.01


def test_a_straight_path_still_gets_all_three_phases():
    path = np.linspace([0, 0, 1.0], [0.6, 0, 1.0], 61)
    route = pg.route_from_path(path, [0.6, 0, 1.0])
    assert [g.phase for g in route] == ["start", "avoid", "align"]
    np.testing.assert_allclose(route[0].pos, [pg.LIFTOFF_DISTANCE, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(route[1].pos, [0.6 - pg.ALIGN_DISTANCE, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose([g.tolerance for g in route], [pg.DEFAULT_TOLERANCE, 0.08, 0.01])


def test_corners_near_the_goal_or_each_other_are_dropped():
    # A 1 cm kink 2 cm before the goal is within 2 tolerances of it: no extra goal.
    path = np.array([[0, 0, 1.0], [0.3, 0, 1.0], [0.3, 0.01, 1.02], [0.3, 0, 1.04]])
    route = pg.route_from_path(path, [0.3, 0, 1.04], corner_tolerance=0.005)
    corners = [g for g in route[:-1] if g.tolerance == pg.DEFAULT_TOLERANCE]
    assert corners and all(
        np.linalg.norm(g.position - [0.3, 0, 1.04]) > 2 * g.tolerance for g in corners
    )
    # the approach gate ALIGN_DISTANCE (path length) before the goal is 6.8 cm from it in a
    # straight line: its tolerance shrinks to 80 % of that, so it does not hold the goal
    gate = route[-2]
    assert gate.tolerance == pytest.approx(0.8 * np.linalg.norm(gate.position - [0.3, 0, 1.04]))
    assert all(np.linalg.norm(g.position - [0.3, 0, 1.04]) > g.tolerance for g in route[:-1])


def test_rdp_keeps_the_polyline_within_its_tolerance():
    t = np.linspace(0, np.pi, 200)
    arc = np.stack([0.5 * np.cos(t), 0.5 * np.sin(t), np.full_like(t, 1.1)], axis=1)
    keep = pg._corners(arc, 0.02)
    for a, b in itertools.pairwise(keep):
        seg = arc[b] - arc[a]
        rel = arc[a : b + 1] - arc[a]
        dist = np.linalg.norm(np.cross(rel, seg / np.linalg.norm(seg)), axis=1)
        assert dist.max() <= 0.02 + 1e-12
    assert 4 <= len(keep) <= 12


# ---- validation -------------------------------------------------------------------------------


GOAL = np.array([0.3, -0.5, 1.05])


@pytest.mark.parametrize(
    ("route", "message"),
    [
        ([], "at least one"),
        ([pg.PhaseGoal("start", (np.nan, 0, 1.1)), pg.PhaseGoal("align", tuple(GOAL))], "finite"),
        ([pg.PhaseGoal("lift", (0.3, 0, 1.1)), pg.PhaseGoal("align", tuple(GOAL))], "phase"),
        (
            [pg.PhaseGoal("avoid", (0.3, 0, 1.1)), pg.PhaseGoal("start", (0.3, 0.1, 1.1))],
            "in order",
        ),
        ([pg.PhaseGoal("start", (0.3, 0, 1.1))], "last phase goal must be 'align'"),
        ([pg.PhaseGoal("align", (0.3, -0.4, 1.05))], "not the segment goal"),
        ([pg.PhaseGoal("start", (0.3, 0, 3.0)), pg.PhaseGoal("align", tuple(GOAL))], "workspace"),
        (
            [pg.PhaseGoal("avoid", (0.3, -0.2, 1.02)), pg.PhaseGoal("align", tuple(GOAL))],
            "inside an obstacle",
        ),  # inside the beam
        (
            [pg.PhaseGoal("start", (0.3, 0, 1.1), 0.0), pg.PhaseGoal("align", tuple(GOAL))],
            "tolerance",
        ),
    ],
)
def test_bad_routes_are_refused_by_name(route, message):
    layout = sample_layout(np.random.default_rng(0), 3, CELL)
    with pytest.raises(pg.PhaseGoalError, match=message):
        pg.validate_route(route, GOAL, lambda p: pg.point_is_free(layout, p))


def test_point_is_free_sees_the_obstacles():
    layout = sample_layout(np.random.default_rng(1), 5, CELL)
    x, y, _ = layout.obstacles[0]
    assert not pg.point_is_free(layout, [x, y, CELL.table_z + 0.06])
    assert pg.point_is_free(layout, [x, y, CELL.table_z + 0.20])
    assert not pg.point_is_free(layout, [0.3, -0.2, 1.0])  # the beam
    assert pg.point_is_free(layout, [0.3, -0.2, 1.12])  # above it


@pytest.mark.parametrize("spec", [CELL, CLUTTERED], ids=["paper", "cluttered"])
def test_point_is_free_agrees_with_the_solids_point_test(spec):
    # The route check and the cell's one point test of its solids give the same verdict.
    rng = np.random.default_rng(7)
    layout = sample_layout(rng, 5, spec)
    points = rng.uniform([-0.8, -1.3, 0.55], [1.3, 1.0, 1.2], size=(4000, 3))
    # Points just inside and just outside the faces of the fixtures and obstacles.
    centres, half, _ = obstacle_boxes(layout)
    solids = [(b.center, b.half_size) for b in fixture_boxes(spec)] + list(
        zip(centres, half, strict=True)
    )
    for centre, h in solids:
        for scale in (0.999, 1.001):
            points = np.vstack([points, centre + scale * h * rng.choice([-1.0, 1.0], (40, 3))])
    for margin in (0.0, 0.01, 0.05):
        inside = points_in_solids(layout, points, margin)
        free = np.array([pg.point_is_free(layout, p, margin) for p in points])
        np.testing.assert_array_equal(free, ~inside)
        assert 0 < inside.sum() < len(points)


def test_routes_from_toml_round_trip_and_errors(tmp_path):
    path = tmp_path / "routes.toml"
    path.write_text(
        '[[reach]]\nphase = "start"\npos = [0.4, 0.2, 1.15]\ntolerance = 0.04\n'
        '[[reach]]\nphase = "align"\npos = [0.3, -0.5, 1.05]\n'
    )
    routes = pg.load_routes(path)
    assert routes["reach"] == [
        pg.PhaseGoal("start", (0.4, 0.2, 1.15), 0.04),
        pg.PhaseGoal("align", (0.3, -0.5, 1.05), pg.DEFAULT_TOLERANCE),
    ]
    path.write_text('[[reach]]\nphase = "start"\n')
    with pytest.raises(pg.PhaseGoalError, match="needs phase and pos"):
        pg.load_routes(path)
    path.write_text('[[lift]]\nphase = "start"\npos = [0, 0, 1]\n')
    with pytest.raises(pg.PhaseGoalError, match="unknown stage 'lift'"):
        pg.load_routes(path)


def test_a_user_route_that_misses_the_goal_fails_at_reset():
    env = make(phase_route={"reach": [pg.PhaseGoal("align", (0.3, -0.5, 1.05))]})
    with pytest.raises(pg.PhaseGoalError, match="not the segment goal"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="phase_goals must be True or False"):
        make(phase_goals="yes")


# ---- latching ---------------------------------------------------------------------------------


def test_tracker_latches_forward_and_never_back():
    route = [
        pg.PhaseGoal("start", (0, 0, 1.2), 0.03),
        pg.PhaseGoal("avoid", (0.5, 0, 1.2), 0.03),
        pg.PhaseGoal("align", (0.5, 0, 1.0), 0.01),
    ]
    tr = pg.RouteTracker(route)
    assert tr.update(np.array([0, 0, 1.1])) == 0 and tr.index == 0
    assert tr.update(np.array([0, 0.02, 1.19])) == 1 and tr.phase == "avoid"
    assert tr.update(np.array([0, 0, 1.2])) == 0 and tr.index == 1  # back at goal 0: stays
    assert tr.update(np.array([0.5, 0, 1.0])) == 0 and tr.index == 1  # skipping a goal: no
    assert tr.update(np.array([0.5, 0, 1.19])) == 1 and tr.is_last
    assert tr.update(np.array([0.5, 0, 1.0])) == 0 and tr.index == 2  # the last goal ends


# ---- the env ----------------------------------------------------------------------------------


def follow(env, seed, max_steps=400):
    """Roll out the route follower; per step (potential before, after, route index, reward)."""
    obs, info = env.reset(seed=seed)
    policy = RouteFollower(env)
    rows = []
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rows.append((info["route_index"], reward, info["reward_terms"], info))
        if terminated or truncated:
            break
    return rows, info


@pytest.mark.parametrize("segment", ["reach", "transfer", "return"])
def test_staged_potential_rises_along_the_route_and_never_drops_at_a_switch(segment):
    env = make(segment, n_obstacles=5)
    rows, info = follow(env, seed=3)
    assert info["is_success"] and not info["collision"]
    route = env.unwrapped.tracker.route
    assert len(route) >= 3 and route[0].phase == "start"
    index = np.array([r[0] for r in rows])
    assert np.all(np.diff(index) >= 0) and index[-1] == len(route) - 1
    potential = np.array([r[2]["goodness"] for r in rows])
    switches = np.flatnonzero(np.diff(index) > 0) + 1
    for k in switches:
        goal = route[index[k - 1]]
        leg = (
            np.linalg.norm(goal.position - route[index[k - 1] - 1].position) if index[k - 1] else 1
        )
        assert potential[k] - potential[k - 1] >= -goal.tolerance / leg
    # The staged potential ends above every goal passed, and the episode's shaping sums
    # to k (Phi_end - Phi_start) plus the success bonus (gamma = 1).
    assert potential[-1] > len(route) - 1
    steps = sum(r[2]["step"] for r in rows)
    total = sum(r[1] for r in rows)
    assert total == pytest.approx(steps + 10.0)


def test_standing_still_earns_nothing_with_phase_goals():
    env = make("reach", reward="cfrs")
    env.reset(seed=0)
    rewards = [env.step(np.zeros(6, np.float32))[1] for _ in range(60)]
    assert abs(sum(rewards)) < 0.05
    assert max(abs(r) for r in rewards[-20:]) < 1e-6


def test_switching_is_deterministic_for_a_seed():
    def trace():
        env = make("reach")
        env.reset(seed=7)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(40):
            _, r, term, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            out.append((info["route_index"], r))
            if term or trunc:
                break
        return out

    assert trace() == trace()


def test_route_features_in_the_observation():
    env = make("reach")
    obs, info = env.reset(seed=2)
    idx = state_layout()
    assert obs.shape == (STATE_DIM,) == (63,)
    u = env.unwrapped
    np.testing.assert_allclose(obs[idx["route_phase"]], [1, 0, 0])
    np.testing.assert_allclose(
        obs[idx["leg_delta"]], u.tracker.goal.position - u.sim.tcp_pose()[0], atol=1e-6
    )
    d = obs[idx["leg_delta"]]
    np.testing.assert_allclose(obs[idx["leg_dir"]], d / (np.linalg.norm(d) + 0.05), atol=1e-6)
    np.testing.assert_allclose(obs[idx["leg_fine"]], d / (np.linalg.norm(d) + 0.01), atol=1e-6)
    assert obs[idx["route_done"]][0] == 0.0
    # Without phase goals the route is the goal alone: align, delta = goal_delta.
    plain = make("reach", phase_goals=False)
    obs, _ = plain.reset(seed=2)
    np.testing.assert_allclose(obs[idx["route_phase"]], [0, 0, 1])
    np.testing.assert_allclose(obs[idx["leg_delta"]], obs[idx["goal_delta"]], atol=1e-6)


@pytest.mark.parametrize("reward", ["urs", "ufrs", "cfrs"])
def test_every_reward_pays_the_route_follower_more_than_standing_still(reward):
    env = make("reach", reward=reward, n_obstacles=3)
    rows, info = follow(env, seed=5)
    assert info["is_success"]
    assert sum(r[1] for r in rows) > 10.0 + 10.0 * (len(env.unwrapped.tracker.route) - 1) * 0.5


def test_full_task_with_a_route_per_stage_and_grasp_after_an_offset():
    env = make("full", n_obstacles=7)
    rows, info = follow(env, seed=2, max_steps=700)
    assert info["is_success"], info.get("failure")
    stages = [r[3]["stage"] for r in rows]
    assert stages[0] == "reach" and stages[-1] == "return" and "transfer" in stages


# ---- tcp_task actions and the align step ----------------------------------------------------


def test_tcp_task_holds_the_goal_orientation_and_bounds_the_tilt():
    env = make("reach", action_mode="tcp_task")
    env.reset(seed=4)
    for _ in range(25):  # full tilt about every axis, while climbing
        _, _, terminated, _, info = env.step(np.array([0, 0, 1, 1, 1, 1], np.float32))
        assert not terminated
    bound = np.degrees(env.unwrapped.max_task_tilt * np.sqrt(3))
    assert 0.5 * bound < info["e_rot"] < bound + 0.5  # reached, and no further
    for _ in range(25):  # zero tilt: back to the goal's orientation
        _, _, _, _, info = env.step(np.zeros(6, np.float32))
    assert info["e_rot"] < 0.3
    with pytest.raises(ValueError, match="max_task_tilt"):
        make("reach", max_task_tilt=0.0)


def test_the_align_step_scale_shrinks_the_tcp_step_on_the_align_leg_only():
    def one_step(scale, route):
        env = make("reach", action_mode="tcp_task", align_step_scale=scale, phase_route=route)
        env.reset(seed=1)
        p0 = env.unwrapped.sim.tcp_pose()[0]
        for _ in range(3):
            env.step(np.array([0, 0, 1, 0, 0, 0], np.float32))
        return env.unwrapped.sim.tcp_pose()[0][2] - p0[2]

    def goal_only(env):
        return [pg.PhaseGoal("align", tuple(map(float, env.goal.pos)))]

    full, half = one_step(1.0, goal_only), one_step(0.5, goal_only)
    assert half == pytest.approx(0.5 * full, rel=0.1) and full > 0.03
    # On the start leg of the default route the scale does not apply.
    assert one_step(0.5, "scripted") == pytest.approx(full, rel=0.05)
    with pytest.raises(ValueError, match="align_step_scale"):
        make("reach", align_step_scale=1.5)


def _to_15_mm_from_the_goal_then_one_full_step(clamp):
    """Follow the route to the align leg, stop 15 mm short of the goal, then step at the
    goal with a full-length action: (commanded TCP's distance to the goal after it, info)."""
    from cfrs.envs import kinematics as kin

    env = make("reach", action_mode="tcp_task", align_step_clamp=clamp)
    env.reset(seed=2)
    u = env.unwrapped
    follower = RouteFollower(env)
    while u.tracker.phase != "align":
        env.step(follower())

    def to_goal():
        return u.goal.pos - kin.forward(u._target)[0]

    for _ in range(20):
        d = to_goal()
        if np.linalg.norm(d) < 0.0151:
            break
        step = d * (1 - 0.015 / np.linalg.norm(d)) / u.twist_scale[:3]
        env.step(u.task_action(step))
    assert np.linalg.norm(to_goal()) == pytest.approx(0.015, abs=5e-4)
    d = to_goal()
    _, _, _, _, info = env.step(np.concatenate([d / np.max(np.abs(d)), np.zeros(3)]))
    return float(np.linalg.norm(to_goal())), info


def test_the_align_step_clamp_ends_a_full_step_on_the_goal_instead_of_past_it():
    clamped, info = _to_15_mm_from_the_goal_then_one_full_step(True)
    assert clamped < 0.001 and info["is_success"]
    unclamped, info = _to_15_mm_from_the_goal_then_one_full_step(False)
    assert unclamped > 0.004  # a 2-3.5 cm step from 15 mm: 5-20 mm past the goal


def test_the_align_step_clamp_leaves_the_other_legs_alone():
    targets = []
    for clamp in (False, True):
        env = make("reach", action_mode="tcp_task", align_step_clamp=clamp)
        env.reset(seed=3)
        assert env.unwrapped.tracker.phase != "align"
        env.step(np.array([1, -1, 1, 0, 0, 0], np.float32))
        targets.append(env.unwrapped._target.copy())
    np.testing.assert_array_equal(targets[0], targets[1])
    with pytest.raises(ValueError, match="align_step_clamp"):
        make("reach", action_mode="joint", align_step_clamp=True)


def test_a_long_last_leg_gets_an_align_leg_of_align_distance():
    down = np.linspace([0.5, 0, 1.2], [0.5, 0, 0.7], 51)
    over = np.linspace([0, 0, 1.2], [0.5, 0, 1.2], 26)
    route = pg.route_from_path(np.vstack([over, down[1:]]), [0.5, 0, 0.7])
    assert [g.phase for g in route][-2:] == ["avoid", "align"]
    np.testing.assert_allclose(route[-2].pos, [0.5, 0, 0.7 + pg.ALIGN_DISTANCE], atol=1e-12)
    # the approach point is a wide gate into the align leg; the corners keep their tolerance
    assert route[-2].tolerance == pytest.approx(pg.APPROACH_TOLERANCE) == 0.08
    assert {g.tolerance for g in route[:-2]} == {pg.DEFAULT_TOLERANCE}
    narrow = pg.route_from_path(np.vstack([over, down[1:]]), [0.5, 0, 0.7], approach_tolerance=0.03)
    assert narrow[-2].tolerance == 0.03


def test_a_failed_plan_falls_back_to_the_straight_route(monkeypatch):
    from cfrs.envs import scripted

    def no_plan(*args, **kwargs):
        raise scripted.PlanningError("no collision-free route: test")

    monkeypatch.setattr(scripted, "plan_stage", no_plan)
    env = make("reach")
    env.reset(seed=0)
    u = env.unwrapped
    assert u._route_source.fallbacks == 1
    assert [g.phase for g in u.tracker.route] == ["start", "avoid", "align"]
    np.testing.assert_allclose(u.tracker.route[-1].pos, u.goal.pos)


@pytest.mark.parametrize("segment", ["reach", "transfer"])
def test_the_route_is_planned_without_the_obstacles_and_is_the_same_in_this_cell(
    segment, monkeypatch
):
    """A policy reads its route, never the obstacles' true poses: every observation mode
    plans in the cell without them; planned_route (a learning aid) plans around them. The
    paper cell's obstacles (0.12 m boxes on the table) never change the scripted plan, so
    the three routes agree here (300 layouts in RESULTS.md)."""
    from cfrs.envs import scripted

    planned_with = []
    plan = scripted.plan_stage
    monkeypatch.setattr(
        scripted,
        "plan_stage",
        lambda sim, layout, *a: planned_with.append(layout.n_obstacles) or plan(sim, layout, *a),
    )
    state = make(segment, n_obstacles=7).unwrapped
    aided = make(segment, n_obstacles=7, planned_route=True).unwrapped
    rgbd = make(segment, n_obstacles=7, obs_mode="rgbd", renderer="raycast",
                camera_width=16, camera_height=16).unwrapped  # fmt: skip
    assert not state._route_source.sees_obstacles and not rgbd._route_source.sees_obstacles
    assert aided._route_source.sees_obstacles
    for seed in (10_000_000, 10_000_001):
        for env in (state, aided, rgbd):
            env.reset(seed=seed)
        assert rgbd.layout.n_obstacles == 7  # the scene keeps its obstacles
        for a, b, c in zip(
            state.tracker.route, aided.tracker.route, rgbd.tracker.route, strict=True
        ):
            assert a.phase == b.phase == c.phase and a.tolerance == b.tolerance
            np.testing.assert_allclose(a.pos, b.pos, atol=1e-9)
            np.testing.assert_allclose(a.pos, c.pos, atol=1e-9)
    assert planned_with == [0, 7, 0, 0, 7, 0]


# ---- tcp_leg: the step in the active leg's frame --------------------------------------------


@pytest.mark.parametrize(
    "direction", [[1, 0, 0], [0.3, -0.8, 0.1], [0, 0, -0.42], [0.01, 0, 1], [0, 0, 0]]
)
def test_leg_frame_is_a_right_handed_rotation_whose_x_is_the_leg(direction):
    from cfrs.envs.cell_env import leg_frame

    frame = leg_frame(np.array(direction, float))
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame) == pytest.approx(1.0)
    n = np.linalg.norm(direction)
    if n > 0:
        np.testing.assert_allclose(frame[:, 0], np.array(direction) / n, atol=1e-12)
    if abs(direction[2]) < 0.95 * max(n, 1e-12):
        assert frame[2, 1] == pytest.approx(0.0, abs=1e-12)  # y horizontal
        assert frame[2, 2] > 0  # a horizontal leg keeps z up


def test_tcp_leg_is_tcp_task_with_the_step_rotated_into_the_leg_frame():
    """Same seed, same commanded motion: the tcp_leg action a and the tcp_task action
    (R a[:3], a[3:]) give the same trajectory; the route vectors are R^T of the world ones."""
    layout = state_layout()
    leg, task = make("transfer", action_mode="tcp_leg"), make("transfer", action_mode="tcp_task")
    obs_l, _ = leg.reset(seed=3)
    obs_t, _ = task.reset(seed=3)
    rng, follower, legs = np.random.default_rng(0), RouteFollower(leg), set()
    for _ in range(120):
        frame = leg.unwrapped.active_leg_frame
        legs.add(leg.unwrapped.tracker.index)
        for name in ("leg_delta", "leg_dir", "leg_fine", "nearest_dir"):
            np.testing.assert_allclose(
                obs_l[layout[name]], frame.T @ obs_t[layout[name]], atol=1e-5
            )
        # along the route with noise; |a[:3]| <= 1, so the world action is not clipped
        a = (0.5 * follower(obs_l) + rng.uniform(-0.07, 0.07, 6)).astype(np.float32)
        world = np.concatenate([frame @ a[:3], a[3:]]).astype(np.float32)
        obs_l, r_l, term_l, _, _ = leg.step(a)
        obs_t, r_t, term_t, _, _ = task.step(world)
        assert r_l == pytest.approx(r_t, abs=1e-6) and term_l == term_t  # float32 actions
        if term_l:
            break
    assert len(legs) >= 4  # several leg frames were checked
    np.testing.assert_allclose(obs_l[layout["tcp_pos"]], obs_t[layout["tcp_pos"]], atol=1e-6)


def test_tcp_leg_forward_moves_along_the_leg_and_the_route_follower_succeeds():
    env = make("transfer", action_mode="tcp_leg")
    obs, _ = env.reset(seed=5)
    e = env.unwrapped
    start = e.sim.tcp_pose()[0]
    for _ in range(3):
        env.step(np.array([1, 0, 0, 0, 0, 0], np.float32))
    moved = e.sim.tcp_pose()[0] - start
    cosine = moved @ e.active_leg_frame[:, 0] / np.linalg.norm(moved)
    assert e.tracker.index == 0 and cosine > 0.95 and np.linalg.norm(moved) > 0.03
    _, info = follow(make("transfer", action_mode="tcp_leg"), seed=6, max_steps=300)
    assert info["is_success"], info.get("failure")
    # Without phase goals the one leg runs from the start to the segment goal.
    plain = gym.make("cfrs/TextileReach-v0", action_mode="tcp_leg")
    plain.reset(seed=5)
    p = plain.unwrapped
    direction = p.goal.pos - p.sim.tcp_pose()[0]
    np.testing.assert_allclose(
        p.active_leg_frame[:, 0], direction / np.linalg.norm(direction), atol=1e-9
    )


def test_leg_frame_stages_switch_the_frame_per_stage_on_the_full_task():
    """tcp_task with leg_frame_stages=("transfer",): the reach and the return step in the
    world frame, the transfer in its legs' frames; the route follower (which plans in the
    world) still runs the whole task."""
    env = make("full", action_mode="tcp_task", leg_frame_stages=("transfer",))
    e, layout = env.unwrapped, state_layout()
    obs, _ = env.reset(seed=4)
    follower, modes, entries = RouteFollower(env), {}, {}
    for _ in range(700):
        modes.setdefault(e.stage, set()).add(e.action_mode)
        entries.setdefault(e.stage, obs[layout["leg_delta"]].copy())
        obs, _, terminated, truncated, info = env.step(follower(obs))
        if terminated or truncated:
            break
    assert info["is_success"], info.get("failure")
    assert modes == {"reach": {"tcp_task"}, "transfer": {"tcp_leg"}, "return": {"tcp_task"}}
    # At a leg's start the vector to its goal is the leg itself: (length, 0, 0) in its frame.
    delta = entries["transfer"]
    assert delta[0] > 0.05 and np.abs(delta[1:]).max() < 1e-4 * delta[0] + 1e-6
    world = entries["reach"]
    assert np.abs(world[1:]).max() > 0.01  # the reach's vector is in the world frame


def test_leg_frame_stages_are_checked():
    with pytest.raises(ValueError, match=r"leg_frame_stages.*'carry'"):
        make("full", action_mode="tcp_task", leg_frame_stages=("carry",))
    with pytest.raises(ValueError, match=r"leg_frame_stages.*must be 'tcp_task'"):
        make("full", action_mode="tcp_leg", leg_frame_stages=("transfer",))


def _follow(env, seed, steps=800):
    """Run the route follower; returns (steps per stage, last info, truncated)."""
    obs, _ = env.reset(seed=seed)
    follower, counts = RouteFollower(env), {}
    for _ in range(steps):
        stage = env.unwrapped.stage
        obs, _, terminated, truncated, info = env.step(follower(obs))
        counts[stage] = counts.get(stage, 0) + 1
        if terminated or truncated:
            return counts, info, truncated
    raise AssertionError("the episode did not end")


def test_stage_step_limits_truncate_the_stage_that_runs_past_its_limit():
    """The limit counts each stage's own steps: the counter starts again at a stage switch,
    and the episode is truncated (not terminated) where the stage's count reaches it."""
    free = make("full", action_mode="tcp_task")
    counts, info, truncated = _follow(free, seed=4)
    assert info["is_success"] and not truncated
    transfer = counts["transfer"]
    assert counts["reach"] > 20 and transfer > 60

    roomy = {"reach": counts["reach"], "transfer": transfer, "return": counts["return"]}
    counts2, info, truncated = _follow(
        make("full", action_mode="tcp_task", stage_step_limits=roomy), 4
    )
    assert info["is_success"] and not truncated and counts2 == counts  # limits met exactly

    tight = {"reach": counts["reach"] + 5, "transfer": transfer - 30}
    env = make("full", action_mode="tcp_task", stage_step_limits=tight)
    counts3, info, truncated = _follow(env, seed=4)
    assert truncated and not info["is_success"] and info["stage"] == "transfer"
    assert counts3 == {"reach": counts["reach"], "transfer": transfer - 30}
    assert info["failure"] == f"stage time limit: {transfer - 30} steps in the transfer"


def test_stage_step_limits_are_checked():
    with pytest.raises(ValueError, match=r"stage_step_limits: \['transfer'\] are not stages"):
        make("reach", stage_step_limits={"transfer": 100})
    with pytest.raises(ValueError, match=r"stage_step_limits: 'reach' must be a positive"):
        make("full", stage_step_limits={"reach": 0})
