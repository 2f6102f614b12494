"""The cluttered cell: feasible, deterministic layouts whose obstacles stand in the way, the
blind route, the obstacle observation and scene files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfrs.envs import tasks
from cfrs.envs.cell_env import (
    MAX_OBSTACLES,
    OBSTACLE_FEATURES,
    STATE_DIM,
    TextileCellEnv,
    state_layout,
)
from cfrs.envs.clutter import ClutterSampler, LayoutRejected, check_feasible
from cfrs.envs.layout import CELL, CLUTTERED, points_in_obstacles
from cfrs.envs.scene_file import SceneError, load_scene, scene_text, write_scene
from cfrs.envs.scripted import RouteFollower, SceneChecker, plan_stage
from cfrs.envs.simulation import Simulation


@pytest.fixture(scope="module")
def sampler() -> ClutterSampler:
    return ClutterSampler(CLUTTERED)


@pytest.fixture(scope="module")
def layouts(sampler) -> list:
    rng = np.random.default_rng(7)
    return [sampler.sample(rng, n) for n in (3, 5, 7, 7, 10)]


def test_every_layout_is_feasible_for_every_segment(sampler, layouts):
    # an independent check: a fresh simulation, every segment planned by the scripted
    # planner that sees the obstacles, and each plan's rows free of contact
    sim = Simulation(CLUTTERED)
    checker = SceneChecker(sim)
    for layout in layouts:
        check_feasible(layout, sim, checker)
        for stage in tasks.STAGES:
            tasks.start_state(sim, layout, stage)
            plan = plan_stage(sim, layout, tasks.goal_pose(layout, stage), 0.05, checker)
            assert not checker.check_path(plan.path).collision


def test_the_same_seed_gives_the_same_layout(sampler):
    a = sampler.sample(np.random.default_rng(123), 6)
    b = ClutterSampler(CLUTTERED).sample(np.random.default_rng(123), 6)
    for field in ("spool_xy", "place_xy", "start_tcp", "obstacles", "obstacle_sizes"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    c = sampler.sample(np.random.default_rng(124), 6)
    assert not np.array_equal(a.obstacles, c.obstacles)


def test_stacks_are_whole_boxes_or_posts(layouts):
    for layout in layouts:
        for size, bottom in zip(layout.obstacle_sizes, layout.obstacle_bottoms, strict=True):
            assert bottom in (CLUTTERED.table_z, CLUTTERED.platform_z)
            if size[0] == pytest.approx(0.08):  # a creel post
                assert 0.0 < size[2] <= 0.7
            else:
                assert tuple(size[:2]) == pytest.approx(CLUTTERED.obstacle_size[:2])
                boxes = size[2] / CLUTTERED.obstacle_size[2]
                assert boxes == pytest.approx(round(boxes)) and 1 <= round(boxes) <= 4


def on_the_table(pose, size):
    """A layout of the cluttered cell with one box of full extents ``size`` on the table."""
    from dataclasses import replace

    base = ClutterSampler(CLUTTERED).sample(np.random.default_rng(0), 0)
    return replace(
        base,
        obstacles=np.array([pose], dtype=float),
        obstacle_sizes=np.array([size], dtype=float),
        obstacle_bottoms=np.array([CLUTTERED.table_z]),
    )


def test_a_blocked_route_is_rejected():
    # a wall across the table between the beam and the spool leaves the reach no way
    sim = Simulation(CLUTTERED)
    wall = on_the_table([0.25, -0.30, 0.0], [1.40, 0.08, 0.70])
    with pytest.raises(LayoutRejected, match="reach"):
        check_feasible(wall, sim, SceneChecker(sim))


def test_targets_without_a_blind_plan_are_drawn_again(monkeypatch):
    """A start, B and C that the scripted planner cannot serve even with no obstacle are a
    rejected draw, not an error out of an env's reset (a training run died of one)."""
    from cfrs.envs.scripted import PlanningError

    fresh = ClutterSampler(CLUTTERED)
    plain = fresh.blind_plans
    calls = []

    def fails_first(layout):
        calls.append(layout.spool_xy.copy())
        if len(calls) == 1:
            raise PlanningError("no collision-free route: contact upper_arm_tube-beam")
        return plain(layout)

    monkeypatch.setattr(fresh, "blind_plans", fails_first)
    layout = fresh.sample(np.random.default_rng(3), 4)
    assert fresh.stats["blind route has no plan"] == 1 and fresh.stats["accepted"] == 1
    assert len(calls) >= 2 and not np.array_equal(calls[0], calls[1])  # new targets drawn
    assert np.array_equal(layout.spool_xy, calls[-1])


def test_the_obstacles_stand_in_the_blind_route():
    # the route follower on the blind route collides in some layouts at 7 obstacles, and
    # where it does, the blind route's TCP rows pass through an obstacle
    env = TextileCellEnv("reach", cell="cluttered", n_obstacles=7, phase_goals=True)
    hits = 0
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        policy = RouteFollower(env)
        for _ in range(300):
            obs, _, term, trunc, info = env.step(policy(obs))
            if term or trunc:
                break
        if info["collision"]:
            hits += 1
            assert any("obstacle" in b for pair in info["collision_pairs"] for b in pair)
    assert hits >= 2
    env.close()


def test_the_route_cannot_see_the_obstacles():
    env = TextileCellEnv("reach", cell="cluttered", n_obstacles=7, phase_goals=True)
    aided = TextileCellEnv(
        "reach", cell="cluttered", n_obstacles=7, phase_goals=True, planned_route=True
    )
    differ = 0
    for seed in range(6):
        env.reset(seed=seed)
        aided.reset(seed=seed)
        bare = TextileCellEnv("reach", cell="cluttered", n_obstacles=7, phase_goals=True)
        bare.reset(seed=seed, options={"layout": env.layout.without_obstacles()})
        blind = [g.pos for g in env.tracker.route]
        assert blind == [g.pos for g in bare.tracker.route]  # the obstacles change nothing
        differ += blind != [g.pos for g in aided.tracker.route]
        bare.close()
    assert differ >= 1
    env.close()
    aided.close()


def test_obstacle_observation_matches_the_mjcf_geometry():
    env = TextileCellEnv("reach", cell="cluttered", n_obstacles=6, obstacles="all")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (STATE_DIM + MAX_OBSTACLES * OBSTACLE_FEATURES,)
    rows = obs[state_layout("all")["obstacle_set"]].reshape(MAX_OBSTACLES, OBSTACLE_FEATURES)
    sim, m = env.sim, env.sim.model
    tcp = sim.tcp_pose()[0]
    n = env.layout.n_obstacles
    assert rows[:n, 0].tolist() == [1.0] * n and not rows[n:].any()
    geoms = [int(g) for g in sim.obstacle_geoms[:n]]
    centres = sim.data.geom_xpos[geoms]
    for row in rows[:n]:
        k = int(np.argmin(np.linalg.norm(centres - (tcp + row[1:4]), axis=1)))
        g = geoms[k]
        np.testing.assert_allclose(tcp + row[1:4], sim.data.geom_xpos[g], atol=1e-5)
        np.testing.assert_allclose(row[4:7], m.geom_size[g], atol=1e-6)
        x_axis = sim.data.geom_xmat[g].reshape(3, 3)[:, 0]
        yaw = math.atan2(x_axis[1], x_axis[0])
        assert row[7] == pytest.approx(math.cos(2 * yaw), abs=1e-5)
        assert row[8] == pytest.approx(math.sin(2 * yaw), abs=1e-5)
    # nearest first: the distance from the TCP to each box rises down the list
    gaps = []
    for row in rows[:n]:
        c, s = row[7], row[8]  # cos, sin of 2 yaw: yaw up to pi, enough for a box
        yaw = 0.5 * math.atan2(s, c)
        rel = row[1:4]
        local = [
            math.cos(yaw) * rel[0] + math.sin(yaw) * rel[1],
            -math.sin(yaw) * rel[0] + math.cos(yaw) * rel[1],
            rel[2],
        ]
        gaps.append(np.linalg.norm(np.maximum(np.abs(local) - row[4:7], 0.0)))
    assert gaps == sorted(gaps)
    # the TCP lies in no box, by the same geometry as the layout's point test
    assert not points_in_obstacles(env.layout, tcp[None]).any()
    env.close()


def test_the_paper_cell_state_is_unchanged_by_default():
    env = TextileCellEnv("reach", n_obstacles=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (STATE_DIM,) and env.layout.spec is CELL
    env.close()


def test_rgbd_never_holds_obstacle_poses():
    with pytest.raises(ValueError, match="never holds"):
        TextileCellEnv("reach", obs_mode="rgbd", obstacles="all")


def test_scene_file_round_trip(tmp_path, layouts):
    layout = layouts[2]
    path = write_scene(layout, tmp_path / "scene.toml")
    back = load_scene(path)
    for field in ("spool_xy", "place_xy", "start_tcp", "obstacle_sizes", "obstacle_bottoms"):
        np.testing.assert_allclose(getattr(back, field), getattr(layout, field), atol=1e-12)
    np.testing.assert_allclose(back.obstacles, layout.obstacles, atol=1e-12)
    again = load_scene(write_scene(back, tmp_path / "again.toml"))
    assert scene_text(again) == scene_text(back)  # yaw in degrees: equal after one trip
    env = TextileCellEnv("reach", cell="cluttered", scene=path)
    env.reset(seed=99)
    np.testing.assert_allclose(env.layout.obstacles, layout.obstacles, atol=1e-12)
    assert env.n_obstacles == layout.n_obstacles
    env.close()


BASE = 'cell = "cluttered"\nspool = [0.3, -0.5]\nplace = [0.2, 0.57]\nstart = [0.4, 0.2, 1.05]\n'


def box(center, size, bottom, yaw=0.0) -> str:
    return (
        f"[[obstacle]]\ncenter = {list(center)}\nyaw_deg = {yaw}\nsize = {list(size)}\n"
        f"bottom = {bottom}\n"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (BASE + box([0.6, -0.8], [0.32, 0.22, 0.24], 0.70), "through the table top"),
        (BASE + box([0.5, 0.8], [0.32, 0.22, 0.24], 0.50), "through the platform"),
        (BASE + box([0.4, 0.2], [0.2, 0.2, 0.2], 0.9), "inside the arm at the start A"),
        (BASE + box([0.35, -0.5], [0.2, 0.2, 0.2], 0.75), "obstacle 0 overlaps the spool"),
        (BASE + "[[obstacle]]\ncenter = [nan, 0.0]\nyaw_deg = 0\nsize = [0.1, 0.1, 0.1]\n"
         "bottom = 0.75\n", "obstacle 0: center is not finite"),
        (BASE + box([0.25, -0.30], [1.40, 0.08, 0.70], 0.75), "no path: reach"),
        (BASE.replace("[0.3, -0.5]", "[0.9, -0.5]"), "spool .* is outside Region 1"),
        (BASE + "colour = 1\n", "unknown key"),
    ],
)  # fmt: skip
def test_a_bad_scene_names_the_bad_item(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=message) as err:
        load_scene(path)
    assert "\n" not in str(err.value)


def test_a_cached_reset_is_the_reset_it_replaces():
    from cfrs.envs.layout_draws import LAYOUT_CACHE

    env = TextileCellEnv("reach", cell="cluttered", n_obstacles=4, camera_jitter=(0.0, 0.0))
    LAYOUT_CACHE.clear()
    first, _ = env.reset(seed=77)
    after_first = env.np_random.random()
    assert (("cluttered", 4, 77)) in LAYOUT_CACHE
    again, _ = env.reset(seed=77)  # from the cache
    assert env.np_random.random() == after_first
    np.testing.assert_array_equal(first, again)
    env.close()


def test_contacts_reach_the_whole_of_a_resized_obstacle():
    # The MJCF's boxes are 0.12 m high; a stack of four is the same geom grown at reset.
    # A spool placed in its top layer, 0.4 m above the compiled box, must touch it (a stale
    # bounding-volume hierarchy drops such contacts).
    import mujoco

    sim = Simulation(CLUTTERED)
    sim.reset(on_the_table([0.6, -0.9, 0.0], [0.32, 0.22, 0.48]))
    sim.set_spool_pose(np.array([0.6, -0.9, CLUTTERED.table_z + 0.48 + 0.05]))
    m, d = sim.model, sim.data
    box, hull = int(sim.obstacle_geoms[0]), m.geom("spool_hull").id
    pairs = {frozenset((int(c.geom1), int(c.geom2))) for c in d.contact[: d.ncon]}
    assert frozenset((box, hull)) in pairs
    # and the platform, grown at construction, touches where the MJCF's did not reach
    sim.set_spool_pose(np.array([0.65, 0.9, CLUTTERED.platform_z + 0.05]))
    plat = m.geom("platform").id
    pairs = {frozenset((int(c.geom1), int(c.geom2))) for c in d.contact[: d.ncon]}
    assert frozenset((plat, hull)) in pairs or any(
        plat in p and m.geom(int(next(iter(p - {plat})))).name.startswith("spool") for p in pairs
    )
    assert mujoco.mj_geomDistance(m, d, plat, hull, 0.5, None) < 0


def test_the_state_without_obstacles_is_the_state_of_the_same_arm_in_a_cell_without_them():
    """`state_without_obstacles`: the state of a twin env reset on the same layout with its
    boxes taken off and driven by the same actions (the route is blind, so it is the same
    route): d_min, nearest_dir, phase weights and the empty set agree, and where a box is
    the nearest thing the true state's d_min is shorter. Nothing of the env itself changes.
    Layout 4: the route follower passes its boxes closely and gets through."""
    env = TextileCellEnv("reach", cell="cluttered", n_obstacles=7, obstacles="all",
                         phase_goals=True, action_mode="tcp_leg")  # fmt: skip
    bare = TextileCellEnv("reach", cell="cluttered", n_obstacles=7, obstacles="all",
                          phase_goals=True, action_mode="tcp_leg")  # fmt: skip
    env.reset(seed=4)
    bare.reset(seed=4, options={"layout": env.layout.without_obstacles()})
    follower = RouteFollower(env)
    layout = state_layout("all")
    shorter = 0
    for _ in range(40):
        action = follower()
        for cell in (env, bare):
            *_, terminated, truncated, info = cell.step(action)
            assert not (terminated or truncated), info
        before = env.state_observation()
        for view in ("all", "nearest"):
            np.testing.assert_allclose(
                env.state_without_obstacles(view), bare.state_observation(view), atol=1e-6
            )
        np.testing.assert_array_equal(env.state_observation(), before)
        true_d, bare_d = before[layout["d_min"]][0], bare.state_observation()[layout["d_min"]][0]
        assert true_d <= bare_d + 1e-9
        shorter += true_d < bare_d - 1e-3
    assert shorter >= 10
    env.close()
    bare.close()


def test_obstacles_replaced_shows_another_clutter_and_restores_the_env_to_the_bit():
    """Within `obstacles_replaced`, a subset of the boxes: the state's set and the depth
    images are those of that clutter (d_min no shorter); after it, the episode goes on
    exactly as an episode that never swapped (observations, rewards, infos)."""
    kwargs = dict(cell="cluttered", n_obstacles=6, phase_goals=True, action_mode="tcp_task")
    kwargs |= dict(obs_mode="rgbd", renderer="raycast", camera_width=16, camera_height=16)
    env, twin = TextileCellEnv("reach", **kwargs), TextileCellEnv("reach", **kwargs)
    obs, _ = env.reset(seed=7)
    twin_obs, _ = twin.reset(seed=7)
    follower = RouteFollower(env)
    layout = state_layout("all")
    rng = np.random.default_rng(0)
    differ = 0
    for _ in range(30):
        keep = rng.random(6) < 0.5
        true_state = env.state_observation(obstacles="all")
        with env.obstacles_replaced(env.layout.with_obstacles(keep)):
            state = env.state_observation(obstacles="all")
            seen = env.image_observation()
            rows = state[layout["obstacle_set"]].reshape(MAX_OBSTACLES, OBSTACLE_FEATURES)
            assert rows[:, 0].sum() == keep.sum()
            assert state[layout["d_min"]][0] >= true_state[layout["d_min"]][0] - 1e-9
            np.testing.assert_array_equal(seen["joints"], obs["joints"])
            np.testing.assert_array_equal(seen["route"], obs["route"])
            differ += not np.array_equal(seen["depth"], obs["depth"])
        np.testing.assert_array_equal(env.state_observation(obstacles="all"), true_state)
        np.testing.assert_array_equal(env.image_observation()["depth"], obs["depth"])
        action = follower()
        obs, reward, terminated, truncated, info = env.step(action)
        twin_obs, twin_reward, *twin_end, twin_info = twin.step(action)
        for key in obs:
            np.testing.assert_array_equal(obs[key], twin_obs[key], key)
        assert reward == twin_reward and [terminated, truncated] == twin_end
        if terminated or truncated:
            break
    assert differ >= 10
    with pytest.raises(ValueError, match="the layout's spool_xy is not the env's"):
        other = TextileCellEnv("reach", cell="cluttered", n_obstacles=6)
        other.reset(seed=8)
        with env.obstacles_replaced(other.layout):
            pass
    with pytest.raises(ValueError, match=r"keep: one flag per obstacle \(6\)"):
        env.layout.with_obstacles(np.ones(3, bool))
    env.close()
    twin.close()
