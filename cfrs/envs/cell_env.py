"""`TextileCellEnv`: the paper's textile work cell as a Gymnasium environment."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cfrs.envs import observations, tasks, tcp_actions
from cfrs.envs import phase_goals as pg
from cfrs.envs.action_modes import ACTION_MODES as ACTION_MODES  # re-exported
from cfrs.envs.action_modes import TCP_STEP_MODES
from cfrs.envs.arguments import *  # noqa: F403  (re-exported: REWARD_ROUTES, check_camera_jitter)
from cfrs.envs.arguments import check_arguments
from cfrs.envs.cameras import jittered_poses
from cfrs.envs.layout import CELLS, Layout
from cfrs.envs.layout import MAX_OBSTACLES as MAX_OBSTACLES  # re-exported
from cfrs.envs.layout_draws import LayoutDraws
from cfrs.envs.lighting import varied_lighting
from cfrs.envs.measurements import measure, support_of_goal
from cfrs.envs.observations import *  # noqa: F403  (re-exported: STATE_FIELDS, state_fields ...)
from cfrs.envs.simulation import HOME_Q, Simulation
from cfrs.envs.tcp_actions import TASK_TILT, leg_frame
from cfrs.fuzzy import PhaseSchedule
from cfrs.rewards import (
    CostModel,
    CostParams,
    Leg,
    RewardConfig,
    RewardSystem,
    leg_position_scale,
)

ObsMode = Literal["state", "rgbd"]
SUCCESS_DISTANCE = 0.010
"""Success: TCP within 10 mm of the target ..."""
SUCCESS_ANGLE_DEG = 3.0
"""... and largest Euler-angle error under 3 degrees (Section 5)."""

_ARM_BLOCKED_CACHE: dict[tuple, np.ndarray] = {}
"""`TextileCellEnv._arm_blocked_grid` per cell: it depends on the fixtures alone."""


class TextileCellEnv(gym.Env):
    """Path planning of a UR5 with a spool claw in a textile work cell (Zhao et al. 2024).

    ## Description
    A table on the arm's right holds a red yarn spool (20 cm x 20 cm, hollow core) and
    `n_obstacles` boxes (32 x 22 x 12 cm); a platform on the left is where the spool goes; a
    horizontal beam above the table's inner edge blocks the straight path from the start A to
    the pre-grasp pose B; a humanoid stands nearby; three Kinect-like cameras watch. The policy
    commands the arm's joints; grasp and placement are scripted skills run in the physics
    (`cfrs.envs.tasks`). `segment` picks the paper's segment: 1 reach (A -> B), 2 transfer
    (B -> C, carrying the spool), 3 return (C -> A), or 0 the full task chaining all three.

    ## Action space
    `Box(-1, 1, (6,), float32)`: per joint (shoulder_pan, shoulder_lift, elbow, wrist_1,
    wrist_2, wrist_3) a change of the position-servo target of `action * max_joint_step` rad
    (default 0.05 rad). Targets accumulate (a zero action holds the target) and are clipped to
    the joint limits. One env step is `frame_skip` physics steps of `physics_dt` (default
    10 x 4 ms = 40 ms, 25 Hz). Actions outside [-1, 1] are clipped; NaN or a wrong shape
    raises ValueError. `action_mode="tcp"` (not the paper's) reads the same box as a TCP
    twist in the world frame: (dx, dy, dz) times `max_tcp_step` (default 2 cm) and a rotation
    vector times `max_tcp_rotation` (default 0.05 rad), turned into joint deltas by damped
    least squares at the commanded pose and scaled down as a whole to stay within
    `max_joint_step` per joint. `action_mode="tcp_task"`: the same step, and a tool tilt
    about the goal orientation bounded by `max_task_tilt`. `action_mode="tcp_leg"`: tcp_task
    with the step in the active leg's frame (`leg_frame`: x from the leg's start to its goal;
    without phase goals the one leg runs from the start to the segment goal), so "forward"
    is one action on every leg; the route vectors and nearest_dir of the observation are
    then in that frame too. `leg_frame_stages` (with tcp_task) names the stages that step in
    the leg's frame while the others keep the world frame: one policy on the full task can
    then use the frame each segment learns best in (benchmarks/RESULTS.md). `action_mode`
    is always the current stage's. `step_joints` takes a joint-space action in any mode.

    ## Observation space
    `obs_mode="state"`: `Box(-inf, inf, (63,), float32)`, the baseline's hand-crafted state,
    fields in order (`STATE_FIELDS`, index ranges from `state_layout()`): q (6, rad), dq (6,
    rad/s), tcp_pos (3, m), tcp_rot6 (6), goal_pos (3, m), goal_rot6 (6), goal_delta (3, m),
    e_pos (1, m), e_rot (1, deg/180), d_min (1, m), nearest_dir (3), stage one-hot (3),
    phase weights (3), carrying (1), progress (1), then the route: the latched phase one-hot
    (3), the fraction of its goals passed (1), the vector to the active phase goal (3, m),
    that vector over (its length + 5 cm) (3) and over (its length + 1 cm) (3), and the
    orientation error as a world-frame rotation vector (3, rad); 63 in all. With
    `action_mode="tcp_leg"` nearest_dir and the three route vectors are in the active leg's
    frame (the frame the action is in); everything else stays in the world frame. Without phase
    goals the route is the segment goal alone (phase align), so both arms of the ablation
    see the same fields.
    `obs_mode="rgbd"`: `Dict` with `rgb` uint8 (3, H, W, 3), `depth` uint16 (3, H, W) in mm
    (0 = invalid; range 0.5-4.5 m), `joints` float32 (6,) rad and `stage` float32 (3,)
    one-hot, `route` float32 (7,): the latched phase one-hot, the fraction of goals passed
    and the vector to the active phase goal (what a controller knows of its own route).
    With `renderer="raycast"` (no OpenGL) there is no `rgb`. With `critic_state=True` the
    Dict also holds `critic_state` float32 (63,): the state observation above, for an
    asymmetric critic that trains on it while the actor acts on the images (a learning aid;
    `cfrs.agents.asymmetric`). It is an env setting rather than a wrapper so that every env
    built from a run's settings (training, its evaluations, `cfrs eval`) has the same space,
    and the vector comes from the step's own measurements. In either mode
    `state_observation()` returns the state vector of the current state (a privileged
    teacher's input when an image student is distilled from it).

    With `obstacles="all"` (state only) the vector ends with `obstacle_set` (90): every
    movable obstacle as a row of 9, nearest first (distance from the TCP to its box): mask,
    centre - TCP (m, in the action's frame like nearest_dir), half extents (m), cos and sin
    of twice its yaw; padded to 10 rows of zeros (`OBSTACLE_FEATURES`, `state_fields`).
    `obstacles="nearest"` (the default) is the paper's "localized state": d_min and
    nearest_dir only. An rgbd observation never holds obstacle poses.

    ## The cells
    `cell="paper"`: the paper's cell, boxes of one layer on the table, below every path the
    beam forces (in it, routes planned with and without them are the same). `cell="cluttered"`
    (ids `cfrs/Cluttered*-v0`, `cfrs.envs.clutter`): stacks of 1-4 boxes and creel posts on
    the table and on a larger platform, some of them placed on the blind route of a segment,
    every layout checked feasible for every segment; the spool, C and A as in the paper cell.

    ## Phase goals
    `phase_goals=True` gives each segment a route of phase goals (`cfrs.envs.phase_goals`):
    a lift-off point (start), via points past the beam (avoid) and the goal (align), from
    `phase_route` ("scripted": the scripted planner's plan in the cell without its movable
    obstacles, from what a controller knows without sensing: A, the beam and the fixtures,
    B and C; a mapping stage -> goals; or a callable env -> goals). `planned_route=True`
    plans it around the obstacles too: a learning aid, named as such in run folders and
    results. The active goal latches forward within its tolerance (info["route_index"],
    info["route_phase"]); the reward's potential is staged (`cfrs.rewards.systems`). Success
    is still the segment goal's 10 mm / 3 deg.

    Off the leg: the route may run through an obstacle, so a policy must leave it and come
    back. Nothing in the reward ties the TCP to the straight leg: the potential depends only
    on the distance to the active goal (and the CFRS blend on d_min), so a detour costs the
    potential it gives up while moving sideways or away (repaid when it comes back: potential
    shaping never changes which policy is best) and a collision ends the episode with the
    collision penalty. The latch advances only within the goal's tolerance, so a detour that
    passes a goal must still come within it.

    `reward_route="geodesic"` measures the way to the active goal round the obstacles
    instead (`cfrs.envs.geodesic`: the straight distance plus a fast-marching field's excess,
    a function of the TCP position and the layout alone), so the potential rises along the
    way round a box rather than into it: the reward uses what the simulator knows, as a
    navigation reward pays progress along a geodesic the agent cannot see. The observed route
    is the same blind one; it then also latches past a corner once the TCP is within 5 cm of
    the next leg and nearer it than the active one (`phase_goals.RouteTracker` with a start):
    a blind corner may stand in a box, or a detour pass wide of it.
    `reward_route="arm_geodesic"` is the same way round for the whole arm: grid nodes where
    the arm cannot hold the TCP tool down on the home IK branch, or holds it with a link
    within 3 cm of the beam or the humanoid, are solid too (`geodesic.arm_blocked_nodes`).
    The TCP-only field leads a carried spool over a tall stack near B while the upper arm
    passes through the beam.

    ## Rewards
    `reward="urs"` (Eq. 2), `"ufrs"` (one rule base) or `"cfrs"` (the cascade), from
    `cfrs.rewards` (`reward_config` for everything else). Per-step info: e_pos (m), e_rot
    (deg), r_pos, r_lim, d_min (m), r_aff, collision, is_success, phase (dominant CFRS phase),
    stage, reward_terms (dict).

    ## Starting state
    `reset(seed)` samples a layout (`cfrs.envs.layout.sample_layout`): spool in Region 1,
    placement in Region 2, start within 3 cm of A per axis, `n_obstacles` boxes, and puts the
    arm at rest where the segment begins.

    ## Episode end
    Terminated on success of the (last) stage, on any collision of the arm, claw or carried
    spool (self-collisions included), on a failed skill, or when the physics becomes unstable
    (info["physics_unstable"]). Truncated after 2000 steps (`max_episode_steps`), and when
    a stage has run `stage_step_limits[stage]` steps without completing (info["failure"]
    names the stage): on the full task a policy stuck in one stage then starts again from A
    instead of spending the rest of a 700-step episode there.

    ## Arguments
    segment, obs_mode, reward, n_obstacles (0-10; the paper uses 3-7), camera_width,
    camera_height (Kinect: 640 x 480), renderer ("egl" or "raycast"), depth_noise,
    camera_jitter ((m, deg): every reset moves each camera up to that far along each axis
    and turns it up to that much about each of its axes; rgbd only), blank_cameras (every
    pixel zero, nothing rendered: does an rgbd policy look? rgbd only), lighting (0-0.9:
    every reset changes each light's brightness and colour and turns the directional ones
    about the vertical, by up to that strength, `lighting.varied_lighting`; RGB only, so
    rgbd with the egl renderer),
    max_joint_step, action_mode ("joint" or "tcp"), max_tcp_step, max_tcp_rotation,
    max_task_tilt, leg_frame_stages, align_step_scale (TCP step in the align phase, as a
    fraction; tcp modes), align_step_clamp (tcp_task / tcp_leg: an align-phase step never
    passes the goal, `_clamp_at_goal`), stage_step_limits (stage -> steps),
    frame_skip, physics_dt, reward_config, cost_params, phase_goals, phase_route,
    critic_state (rgbd only), render_mode, cell ("paper" or "cluttered"), obstacles
    ("nearest" or "all", state only), planned_route (a learning aid: the route sees the
    movable obstacles), reward_route ("straight", "geodesic" or "arm_geodesic": how the
    reward measures a leg; not observed, not an aid; or a mapping stage -> one of them,
    which a chain of segment runs uses), scene (a `Layout` or a scene file,
    `cfrs.envs.scene_file`: every reset uses it; n_obstacles is then the scene's).

    ## Version history
    v0: first version.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        segment: Literal["full", "reach", "transfer", "return"] = "reach",
        obs_mode: ObsMode = "state",
        reward: Literal["urs", "ufrs", "cfrs"] = "cfrs",
        n_obstacles: int = 3,
        camera_width: int = 640,
        camera_height: int = 480,
        renderer: Literal["egl", "raycast"] = "egl",
        depth_noise: bool = False,
        camera_jitter: tuple[float, float] = (0.0, 0.0),
        blank_cameras: bool = False,
        lighting: float = 0.0,
        max_joint_step: float = 0.05,
        action_mode: Literal["joint", "tcp", "tcp_task", "tcp_leg"] = "joint",
        max_tcp_step: float = 0.02,
        max_tcp_rotation: float = 0.05,
        max_task_tilt: float = TASK_TILT,
        leg_frame_stages: Sequence[str] = (),
        align_step_scale: float = 1.0,
        align_step_clamp: bool = False,
        stage_step_limits: Mapping[str, int] | None = None,
        frame_skip: int = 10,
        physics_dt: float = 0.004,
        reward_config: RewardConfig | None = None,
        cost_params: CostParams | None = None,
        phase_goals: bool = False,
        phase_route: pg.RouteSource = "scripted",
        critic_state: bool = False,
        render_mode: str | None = None,
        cell: Literal["paper", "cluttered"] = "paper",
        obstacles: Literal["nearest", "all"] = "nearest",
        planned_route: bool = False,
        reward_route: str | Mapping[str, str] = "straight",
        scene: Any = None,
    ):
        arguments = dict(locals())  # first: the arguments as passed, nothing else
        del arguments["self"]
        checked = check_arguments(**arguments)
        reward_config = checked.reward_config

        self.segment = segment
        self.cell = cell
        self.cell_spec = CELLS[cell]
        self.obstacles = obstacles
        self.planned_route = bool(planned_route)
        """The route is planned around the movable obstacles: a learning aid (the default
        route knows only the fixtures, A, B and C)."""
        self.reward_route = reward_route
        """How the reward measures the way to the active phase goal: straight, or the way
        round the obstacles (`cfrs.envs.geodesic`; the simulator's knowledge, not observed),
        as given: one name, or a mapping stage -> name."""
        self.stage_reward_routes = checked.stage_reward_routes
        self._fields: list[Any] = []
        self._layouts = LayoutDraws(self.cell_spec)
        self.scene: Layout | None = checked.scene
        """A fixed layout (`scene_file`) every reset uses instead of drawing one."""
        self.obs_mode = obs_mode
        self.n_obstacles = int(checked.n_obstacles)
        self.camera_width, self.camera_height = int(camera_width), int(camera_height)
        self.renderer = renderer
        self.critic_state = bool(critic_state)
        self.depth_noise = depth_noise
        self.blank_cameras = bool(blank_cameras)
        """Every pixel of every camera (depth and RGB) is zero; nothing is rendered: a probe
        of whether an rgbd policy looks (`cfrs eval --blank-cameras`)."""
        self.camera_jitter = checked.camera_jitter
        """(m, deg): how far each reset moves and turns every camera (`cameras.jittered_poses`)."""
        self.lighting = checked.lighting
        """Strength of each reset's lighting change (`lighting.varied_lighting`); 0: none."""
        self.max_joint_step = float(max_joint_step)
        self.action_mode = action_mode
        self.leg_frame_stages = checked.leg_frame_stages
        self.max_task_tilt = float(max_task_tilt)
        self.align_step_scale = float(align_step_scale)
        self.align_step_clamp = bool(align_step_clamp)
        self.stage_step_limits = {k: int(v) for k, v in checked.stage_step_limits.items()}
        self._stage_steps = 0
        """Env steps taken in the current stage (reset by `_begin_stage`)."""
        self.twist_scale = np.array([max_tcp_step] * 3 + [max_tcp_rotation] * 3, dtype=float)
        """Metres (x, y, z) and radians (rotation vector) of a full TCP action (tcp mode)."""
        self.frame_skip = int(frame_skip)
        self.render_mode = render_mode
        self.reward_config = reward_config
        self.cost_params = cost_params or CostParams()
        self.stages = checked.stages
        self.phase_goals = bool(phase_goals)
        self._route_source = checked.phase_route
        self.tracker = pg.RouteTracker([pg.PhaseGoal("align", (0.0, 0.0, 0.0))])
        """The latched active goal of the current stage's route (`phase_goals.RouteTracker`)."""
        self._leg_scales: list[tuple[float, float]] = []
        self._leg_frames: list[np.ndarray] = []
        self._align_scale = np.array([self.align_step_scale] * 3 + [1.0] * 3)

        self.sim = Simulation(self.cell_spec)
        self.sim.model.opt.timestep = physics_dt
        self.costs = CostModel(self.cost_params, tasks.SAFE_LOW, tasks.SAFE_HIGH)
        self.rewards = RewardSystem(reward_config)
        self.schedule: PhaseSchedule = reward_config.schedule
        self._low, self._high = self.sim.joint_low.copy(), self.sim.joint_high.copy()

        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.state_dim = sum(n for _, n, _ in observations.state_fields(obstacles))
        w, h, critic = self.camera_width, self.camera_height, self.critic_state
        self.observation_space = observations.observation_space(
            obs_mode, self.state_dim, renderer, w, h, critic
        )

        self.layout: Layout | None = None
        self._stage_index = 0
        self._target = np.zeros(6)
        self.goal = None
        """The current stage's target TCP pose (`layout.Pose`)."""
        self._last: dict[str, Any] = {}

    # ---- episode --------------------------------------------------------------------------

    @property
    def stage(self) -> str:
        return self.stages[self._stage_index]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        layout = options.get("layout")
        if layout is None:
            layout = self.scene  # else drawn (`layout_draws`: cached by seed when cluttered)
            if layout is None:
                layout = self._layouts.draw(self.np_random, self.n_obstacles, seed)
        elif layout.spec.name != self.cell_spec.name:
            raise ValueError(
                f"options['layout'] is a layout of the {layout.spec.name!r} cell; this env is "
                f"the {self.cell_spec.name!r} cell"
            )
        self.layout = layout
        if any(self.camera_jitter):  # drawn after the layout: the same seed, the same layout
            sim = self.sim
            poses = jittered_poses(
                self.np_random, sim.nominal_camera_pos, sim.nominal_camera_quat, *self.camera_jitter
            )
            sim.set_camera_poses(*poses)
        if self.lighting:  # drawn last: the same seed, the same layout and camera poses
            self.sim.set_lighting(
                varied_lighting(self.np_random, self.sim.nominal_lighting, self.lighting)
            )
        self._stage_index = 0
        tasks.start_state(self.sim, layout, self.stage)
        self._begin_stage()
        obs, info = self._observe(reward_terms={}, collision=False, success=False)
        info["layout_seed"] = seed
        return obs, info

    def _begin_stage(self) -> None:
        self.goal = tasks.goal_pose(self.layout, self.stage)
        self._stage_steps = 0
        if self.leg_frame_stages:
            self.action_mode = "tcp_leg" if self.stage in self.leg_frame_stages else "tcp_task"
        self._target = self.sim.qpos_arm()
        route = self._route()
        start = self.sim.tcp_pose()[0]
        previous = [start] + [g.position for g in route[:-1]]
        self._fields = []
        reward_route = self.stage_reward_routes[self.stage]
        if reward_route != "straight":
            from cfrs.envs.geodesic import Clearance, fields_towards

            clearance = Clearance.carrying(self.layout) if self.sim.spool_attached else None
            arm = self._arm_blocked_grid() if reward_route == "arm_geodesic" else None
            # The last leg stays straight: its goal is what success is measured at, and its
            # column is clear (the layout is feasible); the rest are measured the way round.
            fields = fields_towards(
                self.layout, [g.position for g in route[:-1]], clearance, arm_blocked=arm
            )
            self._fields = [*fields, None]
            # a corner of the blind route may stand in a box, or a detour pass wide of it
            stand_ins = [f.target for f in fields] + [route[-1].position]
            passed_by = None
            if reward_route == "arm_geodesic":
                passed_by = [
                    self._past_stand_in(route, i, f.target) if f.walled_in else None
                    for i, f in enumerate(fields)
                ] + [None]
            self.tracker = pg.RouteTracker(route, start, stand_ins=stand_ins, passed_by=passed_by)
        else:
            self.tracker = pg.RouteTracker(route)
        # Each leg's r_pos runs from its goal to its start (the way round, with a geodesic
        # reward) plus the largest orientation error (pi rad): a tilted tool then always
        # costs more, never saturates r_pos.
        turn = self.cost_params.rotation_weight * math.pi
        self._leg_scales = [
            leg_position_scale(self._leg_error(i, p) + turn, g.tolerance)
            for i, (g, p) in enumerate(zip(route, previous, strict=True))
        ]
        self._leg_frames = [leg_frame(g.position - p) for g, p in zip(route, previous, strict=True)]
        self._measure()
        self._advance_route()
        self.rewards.reset(self._last["terms"], self._leg())

    def _arm_blocked_grid(self) -> np.ndarray:
        """`geodesic.arm_blocked_nodes` of this cell, computed once (about 4 s): the fixtures
        it depends on are the same in every layout."""
        key = (self.cell, self.cell_spec)
        if key not in _ARM_BLOCKED_CACHE:
            from cfrs.envs.geodesic import arm_blocked_nodes

            _ARM_BLOCKED_CACHE[key] = arm_blocked_nodes(self.sim, HOME_Q)
        return _ARM_BLOCKED_CACHE[key]

    def _route(self) -> tuple[pg.PhaseGoal, ...]:
        """The current stage's phase goals, checked (`phase_goals.stage_route`); without
        phase goals the segment goal alone."""
        if not self.phase_goals:
            return (pg.PhaseGoal("align", tuple(map(float, self.goal.pos)), SUCCESS_DISTANCE),)
        return pg.stage_route(self._route_source, self, self.stage, self.goal.pos, self.layout)

    def _leg_error(self, index: int, pos: np.ndarray, route=None) -> float:
        """Distance (m) from `pos` to the route's goal `index`: straight, plus the way round's
        excess with a geodesic reward."""
        route = self.tracker.route if route is None else route
        straight = float(np.linalg.norm(route[index].position - pos))
        field = self._fields[index] if self._fields else None
        return straight + (0.0 if field is None else field.excess(pos))

    def _past_stand_in(self, route, index: int, stand_in: np.ndarray) -> Callable:
        """The arm_geodesic latch of a corner inside a solid: passed once the TCP is as near
        the next goal, the way round, as the corner's free stand-in (plus its tolerance).

        The policy sees the blind corner, not its stand-in: a 3 cm ball round a point it
        cannot see is a latch it finds by chance (35 % of the return's corners at 5
        obstacles stand in a solid; its TD3 hovered beside them). Progress the way round
        needs no point: any way past the box towards the next goal passes it."""
        bound = self._leg_error(index + 1, stand_in, route) + route[index].tolerance
        return lambda p: self._leg_error(index + 1, p, route) <= bound

    def _support_of_goal(self) -> tuple[str, ...]:
        """`measurements.support_of_goal` now: what d_min leaves out."""
        return support_of_goal(self.stage, self.tracker.is_last)

    def _leg(self) -> Leg | None:
        """The active leg for the staged potential (None without phase goals)."""
        if not self.phase_goals:
            return None
        return Leg(self.tracker.index, self.tracker.phase, self._last["leg_terms"])

    def _measure(self) -> None:
        """Everything the observation, the reward and info need, computed once per step
        (`measurements.measure`, then the active leg's part)."""
        self._last = measure(self.sim, self.goal, self.costs, self._support_of_goal())
        self._measure_leg()

    def _measure_leg(self) -> None:
        """The active leg's part of `_measure`: the vector to its goal and its cost terms."""
        last = self._last
        last["leg_delta"] = self.tracker.goal.position - last["pos"]
        if self.phase_goals:
            t = last["terms"]
            e_leg = self._leg_error(self.tracker.index, last["pos"])
            scale = self._leg_scales[self.tracker.index]
            last["leg_terms"] = self.costs(e_leg, t.e_rot, last["q"], t.d_min, scale)
        else:
            last["leg_terms"] = last["terms"]

    def _advance_route(self) -> None:
        """Latch past every goal reached and re-measure what that changes: the leg, and the
        distances too when the last leg changes what d_min leaves out."""
        if not self.tracker.update(self._last["pos"]):
            return
        if self._support_of_goal() != self._last["ignored"]:
            self._measure()
        else:
            self._measure_leg()

    def step(self, action):
        if self.layout is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (6,):
            raise ValueError(f"action must have shape (6,), got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"action contains NaN or inf: {action.tolist()}")
        action = np.clip(action, -1.0, 1.0)
        if self.action_mode != "joint" and self.tracker.phase == "align":
            action = action * self._align_scale
        if self.action_mode == "tcp":
            action = self._joint_action_of_twist(action)
        elif self.action_mode in TCP_STEP_MODES:
            action = self._joint_action_of_twist(self._twist_of_task_action(action))
        return self.step_joints(action)

    def switch_action_mode(self, mode: str):
        """Change between the two TCP frames (tcp_task <-> tcp_leg) mid-episode and return
        the current observation in the new one. The chained evaluation drives each stage with
        the run trained on it, and the runs may have been trained in different frames."""
        if mode not in TCP_STEP_MODES or self.action_mode not in TCP_STEP_MODES:
            raise ValueError(
                f"switch_action_mode changes between {list(TCP_STEP_MODES)}, not from "
                f"{self.action_mode!r} to {mode!r}"
            )
        self.action_mode = mode
        return self._observe(reward_terms={}, collision=False, success=False)[0]

    @property
    def active_leg_frame(self) -> np.ndarray:
        """The active leg's frame (`leg_frame`; the world frame before the first reset)."""
        if not self._leg_frames:
            return np.eye(3)
        return self._leg_frames[self.tracker.index]

    def task_action(self, step: np.ndarray) -> np.ndarray:
        """The tcp_task / tcp_leg action that steps the TCP by `step` (world frame, in units
        of `max_tcp_step`, scaled as a whole into [-1, 1]) and holds the goal orientation:
        what a controller that plans in the world (the route follower, the servo) sends."""
        if self.action_mode not in TCP_STEP_MODES:
            raise ValueError(
                f"task_action needs a tcp_task or tcp_leg env, not {self.action_mode!r}"
            )
        return tcp_actions.task_action(step, self._policy_frame())

    def _clamp_at_goal(self, action: np.ndarray) -> np.ndarray:
        """`tcp_actions.clamp_at_goal` at the commanded pose: the align phase's step ends
        no farther than the goal (what align_step_clamp does in `_twist_of_task_action`)."""
        return tcp_actions.clamp_at_goal(action, self._target, self.goal.pos, self.twist_scale)

    def _twist_of_task_action(self, action: np.ndarray) -> np.ndarray:
        """`tcp_actions.twist_of_step_action` from the commanded pose: in the active leg's
        frame (tcp_leg), clamped at the goal in the align phase (align_step_clamp), the tilt
        about the goal orientation."""
        clamp = self.align_step_clamp and self.tracker.phase == "align"
        goal, frame = self.goal, self._policy_frame()
        return tcp_actions.twist_of_step_action(
            action, frame, clamp, self._target, goal, self.max_task_tilt, self.twist_scale
        )

    def _joint_action_of_twist(self, action: np.ndarray) -> np.ndarray:
        """`tcp_actions.joint_action_of_twist` at the servo target (the commanded pose)."""
        return tcp_actions.joint_action_of_twist(
            action, self._target, self.twist_scale, self.max_joint_step
        )

    def step_joints(self, action):
        """`step` with a joint-space action in [-1, 1]^6 whatever `action_mode` is.

        The scripted controllers (`cfrs.envs.scripted`) command joint targets and call this
        through `ScriptedStarts`; a call bypasses the wrappers (time limit, statistics).
        """
        if self.layout is None:
            raise RuntimeError("call reset() before step()")
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._stage_steps += 1
        self._target = np.clip(self._target + action * self.max_joint_step, self._low, self._high)
        status = self.sim.step(self._target, self.frame_skip)
        extra: dict[str, Any] = {}
        if status.unstable:
            extra.update(physics_unstable=True, failure=f"physics: {status.reason}")
            tasks.start_state(self.sim, self.layout, self.stage)  # keep the state finite
        self._measure()
        self._advance_route()
        terms = self._last["terms"]
        report = self.sim.collisions()
        collision = report.in_collision and not status.unstable
        if collision:
            extra["collision_pairs"] = report.pairs
        reached = terms.e_pos < SUCCESS_DISTANCE and terms.e_rot < SUCCESS_ANGLE_DEG
        reached = reached and not collision and not status.unstable
        last_stage = self._stage_index == len(self.stages) - 1
        reward, parts = self.rewards(
            terms, success=reached, collision=collision or status.unstable, leg=self._leg()
        )
        terminated = collision or status.unstable
        success = False
        if reached:
            extra["stage_completed"] = self.stage
            if last_stage:
                success = terminated = True
            else:
                ok = tasks.hand_over(self.sim, self.layout, self.stage, self.frame_skip, extra)
                if ok:
                    self._stage_index += 1
                    self._begin_stage()
                else:
                    terminated = True
        limit = self.stage_step_limits.get(self.stage)
        truncated = not terminated and limit is not None and self._stage_steps >= limit
        if truncated:
            extra["failure"] = f"stage time limit: {limit} steps in the {self.stage}"
        obs, info = self._observe(parts, collision, success)
        info.update(extra)
        return obs, float(reward), bool(terminated), bool(truncated), info

    # ---- observations ---------------------------------------------------------------------

    def _phase_weights(self) -> tuple[float, float, float]:
        t = self._last["terms"]
        if self.phase_goals:
            return self.schedule.latched_weights(self.tracker.phase, t.r_aff)
        return self.schedule.weights_scalar(self.rewards.progress(t), t.e_pos, t.r_aff)

    def _observe(self, reward_terms: dict, collision: bool, success: bool):
        last, t = self._last, self._last["terms"]
        weights = self._phase_weights()
        stage_hot = observations.stage_one_hot(self.stage)
        info = observations.step_info(
            t, weights, collision, success, self.stage, last, reward_terms, self.tracker
        )
        if self.obs_mode == "state":
            return self._state_vector(stage_hot, weights), info
        obs = self._images(stage_hot, self.np_random if self.depth_noise else None)
        if self.critic_state:
            obs[observations.CRITIC_STATE_KEY] = self._state_vector(stage_hot, weights)
        return obs, info

    def _images(self, stage_hot: np.ndarray, rng: np.random.Generator | None) -> dict:
        """The rgbd observation's cameras, joints, stage and route now (depth noise from
        `rng`; None: nominal)."""
        q, route = self._last["q"], self._route_features()
        if self.blank_cameras:
            return observations.blank_images(self.observation_space, q, stage_hot, route)
        w, h = self.camera_width, self.camera_height
        return observations.images(self.sim, self.renderer, w, h, rng, q, stage_hot, route)

    def image_observation(self, rng: np.random.Generator | None = None) -> dict:
        """The rgbd observation of the current state as `step` returns it, the cameras
        rendered now; Kinect depth noise drawn from `rng` where given (else nominal), so the
        env's own random stream is not touched. For labels of states the env did not step
        into (`obstacles_replaced`)."""
        if self.obs_mode != "rgbd":
            raise RuntimeError(f"image_observation: the env's obs_mode is {self.obs_mode!r}")
        stage_hot = observations.stage_one_hot(self.stage)
        obs = self._images(stage_hot, rng)
        if self.critic_state:
            weights = self._phase_weights()
            obs[observations.CRITIC_STATE_KEY] = self._state_vector(stage_hot, weights)
        return obs

    @contextmanager
    def obstacles_replaced(self, layout: Layout) -> Iterator[None]:
        """Within: the same arm, spool, route and stage among `layout`'s obstacles instead of
        its own (`layout` has the same targets and start), measured anew, so the state, the
        images and d_min read as in that clutter. After: the env as it was, to the bit. For
        counterfactual labels (`DistillConfig.counterfactual_boxes`); nothing steps inside."""
        own, measured = self.layout, self._last
        if own is None:
            raise RuntimeError("call reset() before obstacles_replaced()")
        for name in ("spool_xy", "place_xy", "start_tcp"):
            if not np.array_equal(getattr(layout, name), getattr(own, name)):
                raise ValueError(f"obstacles_replaced: the layout's {name} is not the env's")
        self.sim.place_obstacles(layout)
        self.layout = layout
        try:
            self._measure()
            yield
        finally:
            self.sim.place_obstacles(own)
            self.layout, self._last = own, measured

    def state_observation(self, obstacles: str | None = None) -> np.ndarray:
        """The `obs_mode="state"` observation (`state_fields(obstacles)`) of the current
        state, whatever `obs_mode` is: what a privileged teacher trained on the state reads
        while an image student acts (`cfrs.distillation.distill`). In the frame of the
        current `action_mode`, as the state observation itself. ``obstacles``: the view of
        the obstacles in it (nearest or all); unset, the env's own. An image env is always
        "nearest" (its observation holds no obstacle pose), so a teacher trained on the
        whole obstacle set asks for "all" here: privileged, never the student's input."""
        if self.layout is None:
            raise RuntimeError("call reset() before state_observation()")
        view = observations.check_obstacle_view(self.obstacles if obstacles is None else obstacles)
        stage_hot = observations.stage_one_hot(self.stage)
        return self._state_vector(stage_hot, self._phase_weights(), view)

    def state_without_obstacles(self, obstacles: str | None = None) -> np.ndarray:
        """`state_observation` as it would read with the movable boxes off the table: d_min,
        nearest_dir and the CFRS phase weights measured to the fixed cell alone (table,
        beam, posts, platform), the obstacle set empty, the rest unchanged. A teacher's
        action on it, against its action on the true state, is the part that only the boxes
        explain (`DistillConfig.look_weight`). Nothing of the env changes."""
        if self.layout is None:
            raise RuntimeError("call reset() before state_without_obstacles()")
        with self.obstacles_replaced(self.layout.without_obstacles()):
            return self.state_observation(obstacles)

    def _state_vector(
        self, stage_hot: np.ndarray, weights: np.ndarray, view: str | None = None
    ) -> np.ndarray:
        """`observations.state_vector` of the last measurements, in the action's frame, with
        the obstacles as `view` (default: the env's `obstacles`)."""
        last, frame = self._last, self._policy_frame()
        obstacles = None
        if (view or self.obstacles) == "all":
            obstacles = observations.obstacle_set(
                self.layout, last["pos"], np.eye(3) if frame is None else frame
            )
        return observations.state_vector(
            last,
            self.sim.qvel_arm(),
            self.goal,
            observations.in_frame(last["prox"].direction, frame),
            stage_hot,
            weights,
            self.sim.spool_attached,
            self.rewards.progress(last["terms"]),
            self._route_features(),
            obstacles,
        )

    def _route_features(self) -> np.ndarray:
        """`observations.route_features`, the vector to the active goal in the action's frame."""
        return observations.route_features(
            self.tracker, observations.in_frame(self._last["leg_delta"], self._policy_frame())
        )

    def _policy_frame(self) -> np.ndarray | None:
        """The frame the policy sees vectors in: the active leg's (tcp_leg), else None (world)."""
        return self.active_leg_frame if self.action_mode == "tcp_leg" else None

    # ---- rendering ------------------------------------------------------------------------

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        rgb, _ = self.sim.render_rgbd(640, 480, None, kinect=False)
        return rgb[0]

    def close(self) -> None:
        self.sim.close()
