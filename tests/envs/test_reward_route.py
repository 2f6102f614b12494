"""The geodesic reward (reward_route="geodesic"): the reward measures the way to the active
phase goal round the obstacles, while the policy keeps observing the blind route."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfrs.envs import kinematics as kin
from cfrs.envs import phase_goals as pg
from cfrs.envs.cell_env import TextileCellEnv
from cfrs.envs.geodesic import (
    ARM_MARGIN,
    GRID_LO,
    RESOLUTION,
    SIDE_MARGIN,
    Clearance,
    GeodesicField,
    blocked_nodes,
    fields_towards,
    grid_nodes,
)
from cfrs.envs.layout import CLUTTERED, Layout
from cfrs.envs.scripted import RouteFollower
from cfrs.envs.simulation import HOME_Q


def test_segment_distance_golden_values():
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    assert pg.segment_distance(np.array([0.5, 0.3, 0.0]), a, b) == pytest.approx(0.3)
    assert pg.segment_distance(np.array([-0.4, 0.3, 0.0]), a, b) == pytest.approx(0.5)
    assert pg.segment_distance(np.array([1.3, 0.0, 0.4]), a, b) == pytest.approx(0.5)
    assert pg.segment_distance(np.array([0.0, 0.0, 2.0]), a, a) == pytest.approx(2.0)


def test_a_tracker_with_a_start_latches_by_the_nearer_leg():
    route = [
        pg.PhaseGoal("start", (0.0, 0.0, 0.1)),
        pg.PhaseGoal("avoid", (0.5, 0.0, 0.1)),
        pg.PhaseGoal("align", (0.5, 0.0, 0.0), 0.01),
    ]
    by_tolerance = pg.RouteTracker(route)
    by_leg = pg.RouteTracker(route, start=np.zeros(3))
    wide = np.array([0.1, 0.0, 0.14])  # 4 cm above the second leg, 10 cm from the corner
    assert by_tolerance.update(wide) == 0 and by_tolerance.index == 0
    far = np.array([0.3, 0.0, 0.3])  # nearer the second leg, but 20 cm off it: no latch
    assert by_leg.update(far) == 0 and by_leg.index == 0
    assert by_leg.update(wide) == 1 and by_leg.index == 1
    # never back, and never past the last goal
    assert by_leg.update(np.zeros(3)) == 0 and by_leg.index == 1
    assert by_leg.update(np.array([0.5, 0.0, 0.0])) == 1 and by_leg.is_last
    assert by_leg.update(np.array([0.5, 0.0, 0.0])) == 0


def test_a_predicate_passes_its_goal_wherever_it_holds():
    route = [
        pg.PhaseGoal("start", (0.0, 0.0, 0.1)),
        pg.PhaseGoal("avoid", (0.5, 0.0, 0.1)),
        pg.PhaseGoal("align", (0.5, 0.0, 0.0), 0.01),
    ]
    beyond_x = [lambda p: p[0] > 0.3, None, None]
    tracker = pg.RouteTracker(route, start=np.zeros(3), passed_by=beyond_x)
    assert tracker.update(np.array([0.2, 0.3, 0.5])) == 0  # not past, far from every leg
    assert tracker.update(np.array([0.35, 0.3, 0.5])) == 1 and tracker.index == 1
    assert tracker.update(np.array([0.45, 0.3, 0.5])) == 0  # the next goal has no predicate
    with pytest.raises(ValueError, match="2 predicates for 3 goals"):
        pg.RouteTracker(route, passed_by=beyond_x[:2])


def test_a_walled_in_corner_is_passed_by_progress_the_way_round():
    """arm_geodesic: a corner inside a grown solid latches once the TCP is as near the next
    goal, the way round, as the corner's stand-in, not only within 3 cm of the stand-in."""
    env = cluttered("arm_geodesic", "return")
    for seed in range(20_005_000, 20_005_020):
        env.reset(seed=seed)
        walled = [i for i, f in enumerate(env._fields[:-1]) if f.walled_in]
        if walled:
            break
    i = walled[0]
    passed = env.tracker._passed_by[i]
    stand_in, nxt = env._fields[i].target, env.tracker.route[i + 1].position
    assert passed(stand_in)
    assert passed(stand_in + 0.5 * (nxt - stand_in))  # half way on to the next goal
    assert not passed(stand_in + 0.1 * (stand_in - nxt) / np.linalg.norm(stand_in - nxt))
    assert [p is None for p in env.tracker._passed_by] == [
        not f.walled_in for f in env._fields[:-1]
    ] + [True]
    env.close()


def one_post(x: float, y: float, width: float, height: float) -> Layout:
    """The cluttered cell with one square post standing on the table."""
    return Layout(
        spool_xy=np.array([0.3, -0.5]),
        place_xy=np.array([0.2, 0.57]),
        start_tcp=np.array([0.4, 0.2, 1.05]),
        obstacles=np.array([[x, y, 0.0]]),
        spec=CLUTTERED,
        obstacle_sizes=np.array([[width, width, height]]),
        obstacle_bottoms=np.array([CLUTTERED.table_z]),
    )


def test_the_excess_is_zero_in_the_open_and_the_way_round_a_post():
    """Golden values: nothing between point and goal, no excess (to within the grid's error);
    a tall post midway, the shortest way round its grown side in the horizontal plane."""
    width, gap = 0.08, 0.40
    layout = one_post(0.3, -0.6, width, 0.70)  # top at 1.45 m: nothing goes over it
    goal = np.array([0.3 - gap / 2, -0.6, 1.0])
    field = GeodesicField(layout, goal)
    assert field.excess(np.array([0.0, -0.6, 1.0])) < 0.01  # on the goal's open side
    assert field.excess(np.array([0.1, -0.45, 1.0])) < 0.01
    behind = np.array([0.3 + gap / 2, -0.6, 1.0])

    def way_round(half: float) -> float:  # two straight pieces past the grown corner
        return 2 * math.hypot(gap / 2, half) - gap

    half = width / 2 + SIDE_MARGIN  # the post's face grown by the claw's clearance
    # the grid's first free node beside the face lies up to one spacing further out
    assert way_round(half) - 0.005 < field.excess(behind) < way_round(half + RESOLUTION) + 0.01
    assert field.distance(behind) > gap + 0.04


def test_fields_on_one_mask_are_the_fields_each_finds_its_own():
    """A reset builds its legs' fields on one mask of the solids: the same numbers as fields
    that each find the mask themselves, and the arm's mask is not changed by it."""
    layout = one_post(0.3, -0.6, 0.08, 0.45)
    goals = [np.array([0.0, -0.6, 1.0]), np.array([0.5, -0.5, 1.1]), np.array([0.3, -0.6, 1.3])]
    arm = np.zeros(grid_nodes().shape[:-1], bool)
    arm[:3] = True
    arm_before = arm.copy()
    for clearance in (None, Clearance.carrying(layout)):
        shared = fields_towards(layout, goals, clearance, arm_blocked=arm)
        for goal, field in zip(goals, shared, strict=True):
            alone = GeodesicField(layout, goal, clearance, arm_blocked=arm)
            np.testing.assert_array_equal(field._excess, alone._excess)
            np.testing.assert_array_equal(field.target, alone.target)
    np.testing.assert_array_equal(arm, arm_before)
    assert not grid_nodes().flags.writeable


def test_a_shared_hole_fill_is_the_transform_of_each_mask():
    """Fields of one layout share the way out of their unknown nodes only where their masks
    are equal; a different mask (a goal in a closed pocket) gets its own transform."""
    from scipy import ndimage

    from cfrs.envs.geodesic import HoleFill

    rng = np.random.default_rng(0)
    masks = [rng.random((9, 8, 7)) < 0.3 for _ in range(2)]
    holes = HoleFill()
    for mask in (masks[0], masks[1], masks[0].copy()):
        gap, index = holes(mask, 0.04)
        want_gap, want_index = ndimage.distance_transform_edt(
            mask, sampling=0.04, return_indices=True
        )
        np.testing.assert_array_equal(gap, want_gap)
        np.testing.assert_array_equal(index, want_index)
    assert len(holes._found) == 2  # the third mask equals the first: found once
    masks[0][0, 0, 0] ^= True  # the caller's array changing later changes nothing kept
    assert holes(masks[0], 0.04)[0] is not holes._found[0][1]


def test_nothing_passes_under_the_beam_and_a_carried_spool_keeps_its_reach():
    layout = one_post(0.3, -0.6, 0.08, 0.2)
    nodes = np.array([[0.4, -0.2, 0.85], [0.4, 0.1, 0.85], [0.3, -0.6, 0.99], [0.3, -0.6, 1.05]])
    bare = blocked_nodes(nodes, layout, Clearance())
    carrying = blocked_nodes(nodes, layout, Clearance.carrying(layout))
    assert bare.tolist() == [True, False, True, False]  # under the beam; the post's top 0.95
    assert carrying.tolist() == [True, False, True, True]  # the spool hangs 10 cm below


def follow(env: TextileCellEnv, steps: int = 400) -> dict:
    """The blind route follower's episode; its last info."""
    policy, info = RouteFollower(env), {}
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(policy())
        if terminated or truncated:
            break
    return info


def cluttered(reward_route: str, segment: str = "reach") -> TextileCellEnv:
    return TextileCellEnv(
        segment,
        cell="cluttered",
        n_obstacles=7,
        phase_goals=True,
        action_mode="tcp_task",
        reward_route=reward_route,
    )


def test_the_geodesic_reward_knows_the_way_round_and_the_policy_does_not():
    geodesic, straight = cluttered("geodesic"), cluttered("straight")
    blocked = 0
    for seed in range(20_000_000, 20_000_008):
        a, _ = geodesic.reset(seed=seed)
        b, _ = straight.reset(seed=seed)
        np.testing.assert_array_equal(a, b)  # the observation holds the same blind route
        info = follow(straight)
        if info["is_success"]:
            continue
        blocked += 1  # the blind leg runs into a box: measured from where that leg begins,
        # the way round is longer than the straight leg
        i = straight.tracker.index
        leg_start = straight.tracker.route[i - 1].position
        assert geodesic._fields[i].excess(leg_start) > 0.02, seed
    assert blocked >= 1
    geodesic.close()
    straight.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"reward_route": "seeing"}, "reward_route must be one of"),
        ({"reward_route": "geodesic"}, "needs phase_goals=True"),
        ({"reward_route": {"reach": "geodesic"}}, "needs phase_goals=True"),
        ({"reward_route": {"reach": "seeing"}, "phase_goals": True}, "for stage 'reach'"),
        ({"reward_route": {"transfer": "geodesic"}, "phase_goals": True}, "names exactly"),
    ],
)
def test_a_bad_reward_route_is_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TextileCellEnv("reach", **kwargs)


def test_a_mapping_gives_each_stage_its_own_reward_route():
    """The full task with {stage: route} pays each stage as that route does: the reach
    stage of {reach: geodesic, ...} steps exactly as reward_route="geodesic", and not as
    straight (a chain of runs trained on different routes needs this)."""
    mapped = {"reach": "geodesic", "transfer": "straight", "return": "arm_geodesic"}
    kwargs = dict(cell="cluttered", n_obstacles=6, phase_goals=True, action_mode="tcp_task")
    envs = {
        name: TextileCellEnv("full", reward_route=route, **kwargs)
        for name, route in (("mapped", mapped), ("geodesic", "geodesic"), ("straight", "straight"))
    }
    assert envs["mapped"].stage_reward_routes == mapped
    assert envs["geodesic"].stage_reward_routes == dict.fromkeys(mapped, "geodesic")
    rewards = {}
    for name, env in envs.items():
        env.reset(seed=20_006_003)
        follower = RouteFollower(env)
        rewards[name] = [env.step(follower(None))[1] for _ in range(40)]
        assert env.stage == "reach"
        env.close()
    np.testing.assert_array_equal(rewards["mapped"], rewards["geodesic"])
    assert not np.allclose(rewards["mapped"], rewards["straight"])


def descend(env: TextileCellEnv, steps: int = 300) -> dict:
    """Greedy descent of the reward's leg error (26 directions, 2 cm), straight down the last
    leg: a potential without a local minimum at a box leads this to the goal."""
    directions = np.array(
        [(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if x or y or z],
        dtype=float,
    )
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    info: dict = {}
    for _ in range(steps):
        pos = env.sim.tcp_pose()[0]
        move = env.tracker.goal.position - pos
        if not env.tracker.is_last:
            errors = [env._leg_error(env.tracker.index, pos + 0.02 * d) for d in directions]
            move = 0.02 * directions[int(np.argmin(errors))]
        _, _, terminated, truncated, info = env.step(env.task_action(move / env.twist_scale[:3]))
        if terminated or truncated:
            break
    return info


def test_descending_the_geodesic_reward_goes_round_the_boxes():
    """On layouts where the blind route runs into a box, descending the straight leg error
    collides and descending the geodesic one reaches B."""
    geodesic, straight = cluttered("geodesic"), cluttered("straight")
    blocked = 0
    for seed in range(20_000_000, 20_000_006):
        straight.reset(seed=seed)
        if descend(straight)["is_success"]:
            continue
        blocked += 1
        geodesic.reset(seed=seed)
        info = descend(geodesic)
        assert info["is_success"], (seed, info.get("failure"), info.get("collision_pairs"))
    assert blocked >= 2
    geodesic.close()
    straight.close()


def node_of(point) -> tuple[int, ...]:
    return tuple(np.rint((np.asarray(point) - GRID_LO) / RESOLUTION).astype(int))


def test_the_arm_blocks_where_its_links_meet_the_beam_or_it_cannot_reach():
    """Checked against the simulator itself: at a node the mask blocks for the beam, the home
    branch's tool-down IK puts a link within the margin of it; the route's corners, A and the
    far corner of the grid (out of reach) come out as they must."""
    env = cluttered("arm_geodesic", "transfer")
    env.reset(seed=20_007_000)
    mask = env._arm_blocked_grid()
    assert mask is env._arm_blocked_grid()  # computed once per cell
    for goal in env.tracker.route[:-2]:  # every corner above the table stays free
        assert not mask[node_of(goal.position)], goal
    assert not mask[node_of([0.4, 0.2, 1.05])]  # A
    assert mask[-1, -1, -1]  # (1.2, 1.3, 1.7): out of the UR5's reach
    # where the TCP-only field's descent drove the upper arm into the beam (RESULTS.md)
    point = np.array([0.16, -0.6, 1.28])
    assert mask[node_of(point)]
    q = kin.ik_nearest(
        GRID_LO + RESOLUTION * np.array(node_of(point)),
        kin.tool_down_rotation(0.0),
        HOME_Q,
        branches={kin.ik_branch(HOME_Q)},
    )
    env.sim.set_arm(q)
    others = tuple(label for label in env.sim.static_labels() if label != "beam")
    assert env.sim.min_distance(0.5, others, carried=False).distance < ARM_MARGIN
    env.close()


def test_descending_the_arm_geodesic_reward_keeps_the_arm_off_the_beam():
    """A cluttered transfer where descending the TCP-only field drives the upper arm into the
    beam, and descending the arm's field places the spool on C."""
    tcp_only, arm = cluttered("geodesic", "transfer"), cluttered("arm_geodesic", "transfer")
    seed = 20_007_000
    tcp_only.reset(seed=seed)
    info = descend(tcp_only)
    assert ("upper_arm_tube", "beam") in info["collision_pairs"], info.get("collision_pairs")
    arm.reset(seed=seed)
    info = descend(arm)
    assert info["is_success"], (info.get("failure"), info.get("collision_pairs"))
    tcp_only.close()
    arm.close()
