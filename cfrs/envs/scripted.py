"""Scripted reference controllers of the textile cell (privileged: they read the env's internals).

Two policies drive a `TextileCellEnv` (or a wrapper of one) through its normal `step`:

* `ScriptedPolicy`: the reference solution. It plans every stage of the task (reach, and after
  the env's grasp skill transfer, and after the placement return) around the beam and the
  obstacles, follows the plan, and servos the TCP onto the goal from the measured pose.
* `StraightLinePolicy`: the naive baseline. It moves the TCP along the straight Cartesian line
  from where it is to the goal (`planner.cartesian_path`); on the reach segment this line
  crosses the beam, which is what the cell was built to show.

Both read ``env.unwrapped``: the simulation (`sim`), the layout, the stage, its goal pose, the
servo targets (`_target`) and `max_joint_step`; the observation is ignored. Neither touches the
env's physics state or its random generator: candidate paths are checked on a scratch
`Simulation` of their own (`SceneChecker`).

How `ScriptedPolicy` plans a stage
    `plan_stage` in `cfrs.envs.scripted_plan` (its docstring): candidate routes over or past
    the beam, every row checked on a scratch simulation (`SceneChecker`), the first that
    keeps the clearance taken. This module re-exports the planner's names.

How it moves
    The action is a change of the servo target, so the policy commands the target directly:
    each step the target advances one row along the plan (``action = (row - target) /
    max_joint_step``), held back when the measured arm lags the target by more than
    `track_tol` (a contact or a heavy load). At the end of the path a Cartesian servo
    takes over: from the measured TCP pose (the servos sag under gravity, and the spool
    adds load) ``dq = J(q)^-1 [p_d - p; log(R_d R^T)]`` is added to the target (integral
    action, so steady-state sag is cancelled), first towards the approach point, and once
    the TCP is within `settle_tol` of it towards the goal itself: one step of
    `approach_height` straight down, which lands the TCP within about a millimetre of the
    goal (measured: 0.4-0.6 mm, 0.05 deg). The env then counts the stage as reached and
    runs the grasp or the placement from there, so arriving from above with almost no
    lateral error is what puts the claws into the core. The policy re-plans whenever the
    stage or the episode changes (``env.unwrapped.stage`` or the layout; a new episode is
    also noticed from the simulation clock going back).

Version history
    v0: first version.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs import planner, scripted_plan, tasks
from cfrs.envs.action_modes import TCP_STEP_MODES
from cfrs.envs.layout import Layout
from cfrs.envs.scripted_plan import *  # noqa: F403  (re-exported, see the module docstring)
from cfrs.envs.scripted_plan import Plan, PlanningError, SceneChecker, ScriptedParams, plan_stage

__all__ = [
    "PlannedRoute",
    "RouteFollower",
    "ScriptedPolicy",
    "ScriptedRoute",
    "StraightLinePolicy",
    "TrackingPolicy",
    *scripted_plan.__all__,  # re-exported: the stage planner
]


# ---- policies -------------------------------------------------------------------------------


class TrackingPolicy:
    """Shared machinery: follow a joint path of servo targets, then servo onto the goal.

    A subclass gives `_make_plan` (the current stage's `Plan`); `ScriptedPolicy`,
    `StraightLinePolicy` and `cfrs.planning.OmplPolicy` differ only in it."""

    def __init__(self, env: Any, params: ScriptedParams | None = None) -> None:
        self.env = env.unwrapped
        self.params = params or ScriptedParams()
        self.plan: Plan | None = None
        self._key: tuple | None = None
        self._time = -1.0
        self._index = 0
        self._phase = "path"
        self._servo_steps = 0
        self.plans: list[Plan] = []
        """Every plan made since the last `reset` (one per stage)."""

    def _make_plan(self) -> Plan:
        """The plan of the current stage (subclasses)."""
        raise NotImplementedError

    @property
    def phase(self) -> str:
        """'path' (following the plan), 'approach' (servoing onto the approach point) or
        'goal' (servoing onto the goal)."""
        return self._phase

    def reset(self, seed: int | None = None) -> None:
        """Plan the current stage; call after ``env.reset()``. ``seed`` is unused (the
        policies are deterministic); it is accepted for the evaluation protocol."""
        self.plans = []
        self._replan()
        self._time = self.env.sim.time

    def _episode_key(self) -> tuple:
        e = self.env
        return (id(e.layout), e.stage, getattr(e, "_stage_index", 0))

    def _replan(self) -> None:
        e = self.env
        if e.layout is None:
            raise RuntimeError("call env.reset() before the policy")
        self.plan = self._make_plan()
        self.plans.append(self.plan)
        self._key = self._episode_key()
        self._index = 0
        self._phase = "path"
        self._servo_steps = 0

    def _target_action(self, target: np.ndarray) -> np.ndarray:
        e = self.env
        delta = (np.asarray(target) - e._target) / e.max_joint_step
        delta /= max(1.0, float(np.max(np.abs(delta))))
        return delta.astype(np.float32)

    def __call__(self, obs: Any = None) -> np.ndarray:
        """The next action (6,) float32 in [-1, 1]; ``obs`` is ignored."""
        e = self.env
        time = e.sim.time
        if self.plan is None or self._episode_key() != self._key or time < self._time:
            if time < self._time or self.plan is None:
                self.plans = []
            self._replan()
        self._time = time
        path = self.plan.path
        q = e.sim.qpos_arm()
        if self._phase == "path":
            lag = float(np.max(np.abs(e._target - q)))
            if lag <= self.params.track_tol and self._index < len(path) - 1:
                self._index += 1
            if self._index == len(path) - 1:
                self._phase = "approach"
            return self._target_action(path[self._index])
        return self._servo(q)

    def _servo(self, q: np.ndarray) -> np.ndarray:
        e, p = self.env, self.params
        pos, rot = e.sim.tcp_pose()
        desired = self.plan.approach if self._phase == "approach" else self.plan.goal
        err = np.concatenate([desired.pos - pos, kin.rotation_log(desired.rot @ rot.T)])
        if self._phase == "approach":
            self._servo_steps += 1
            e_pos = float(np.linalg.norm(err[:3]))
            e_rot = float(kin.max_euler_error_deg(rot, desired.rot))
            if (e_pos < p.settle_tol and e_rot < p.settle_rot_deg) or (
                self._servo_steps >= p.max_servo_steps
            ):
                self._phase = "goal"
                desired = self.plan.goal
                err = np.concatenate([desired.pos - pos, kin.rotation_log(desired.rot @ rot.T)])
        J = kin.jacobian(q)
        dq = np.linalg.solve(J.T @ J + 1e-6 * np.eye(6), J.T @ err) * p.servo_gain
        return self._target_action(e._target + dq)


class ScriptedPolicy(TrackingPolicy):
    """Privileged scripted reference controller of every segment and the full task.

    Plans each stage around the beam and the obstacles on the reference IK branch, checks
    the plan on a scratch simulation, follows it with servo-target actions and servos the
    measured TCP onto the goal (module docstring). ``policy.reset()`` after ``env.reset()``;
    ``policy(obs)`` gives the action and re-plans by itself when the stage changes.

    Args:
        env: a `TextileCellEnv` or a wrapper of one.
        params: tuning (`ScriptedParams`).

    Raises (from ``reset`` or a call): `PlanningError` when no collision-free route exists.
    """

    def __init__(self, env: Any, params: ScriptedParams | None = None) -> None:
        super().__init__(env, params)
        self._checker: SceneChecker | None = None

    def _make_plan(self) -> Plan:
        e = self.env
        if self._checker is None:
            self._checker = SceneChecker(e.sim)
        return plan_stage(e.sim, e.layout, e.goal, e.max_joint_step, self._checker, self.params)


class StraightLinePolicy(TrackingPolicy):
    """Moves the TCP along the straight Cartesian line from its pose to the goal.

    The line (position linear, orientation slerped, `planner.cartesian_path` with
    `ScriptedParams.step_m` spacing, IK on the current branch) is followed as servo targets,
    then the TCP is servoed onto the goal like `ScriptedPolicy` does. Nothing is checked:
    on the reach segment the line runs into the beam. Where the line cannot be followed
    (an IK sample unreachable or a singularity on the way), the policy falls back to
    joint-space interpolation to the goal configuration (``plan.route == 'joint'``).
    """

    def _make_plan(self) -> Plan:
        e = self.env
        q0 = e.sim.qpos_arm()
        goal = e.goal
        step = self.params.speed * e.max_joint_step
        try:
            path = planner.cartesian_path(q0, goal.pos, goal.rot, self.params.step_m, max_step=step)
            route = "line"
        except kin.UnreachableError:
            path = planner.joint_path([q0, tasks.configuration(goal, q0)], step)
            route = "joint"
        return Plan(path, goal, goal, route, math.nan, "", ())


# ---- phase goals ------------------------------------------------------------------------------


class PlannedRoute:
    """A phase-goal source from a planner: the TCP path of the current stage's joint plan,
    reduced to its corners (`phase_goals.route_from_path`). Where the planner finds no plan
    (`PlanningError`) the route is the straight line, so that training goes on; the episode
    is then as hard as without phase goals, and `fallbacks` counts those stages. A subclass
    gives `plan_path`."""

    def __init__(self, tolerance: float | None = None) -> None:
        self.tolerance = tolerance
        self.fallbacks = 0
        """Stages whose plan failed and got the straight-line route instead."""

    def plan_path(self, e: Any) -> tuple[np.ndarray, np.ndarray]:
        """(joint path (T, 6), goal position) of the plan of env `e`'s current stage."""
        raise NotImplementedError

    def __call__(self, env: Any) -> list:
        from cfrs.envs import phase_goals

        e = env.unwrapped
        kwargs = {} if self.tolerance is None else {"tolerance": self.tolerance}
        try:
            path, goal_pos = self.plan_path(e)
        except PlanningError:
            self.fallbacks += 1
            return phase_goals.route_from_path(e.sim.tcp_pose()[0][None], e.goal.pos, **kwargs)
        tcp = np.array([kin.forward(q)[0] for q in path])
        return phase_goals.route_from_path(tcp, goal_pos, **kwargs)


class ScriptedRoute(PlannedRoute):
    """The default source of phase goals: the scripted plan of the env's current stage,
    reduced to its corners.

    The plan is the collision-checked one `ScriptedPolicy` follows (crossing heights, via
    points past the beam, the carried spool's drop), so the route's legs inherit its
    clearance. Only the route reaches the policy (as its phase and the vector to the active
    goal); the plan's joint path does not. Holds its own scratch simulation.

    ``sees_obstacles=False`` plans in the cell without its box obstacles: from the fixtures
    (beam, table, platform) and the goals alone, so the route tells a policy nothing about
    where the obstacles are. The RGB-D env uses it (an image policy must see the obstacles
    itself); in this cell it gives the very same route (benchmarks/RESULTS.md, issue 13).
    """

    def __init__(
        self,
        params: ScriptedParams | None = None,
        tolerance: float | None = None,
        sees_obstacles: bool = True,
    ):
        super().__init__(tolerance)
        self.params = params or ScriptedParams()
        self.sees_obstacles = bool(sees_obstacles)
        self._checker: SceneChecker | None = None

    def planning_layout(self, layout: Layout) -> Layout:
        """The layout the route is planned (and checked) in."""
        if self.sees_obstacles:
            return layout
        return layout.without_obstacles()

    def plan_path(self, e: Any) -> tuple[np.ndarray, np.ndarray]:
        if self._checker is None:
            self._checker = SceneChecker(e.sim)
        layout = self.planning_layout(e.layout)
        plan = plan_stage(e.sim, layout, e.goal, e.max_joint_step, self._checker, self.params)
        return plan.path, plan.goal.pos


class RouteFollower:
    """Proportional follower of the env's phase-goal route: the reference for what a policy
    on the route features can do (privileged only in that it reads the env's tracker).

    Each step it commands the TCP twist ``(delta / max_tcp_step, rot_error /
    max_tcp_rotation)`` towards the active phase goal, scaled as a whole into [-1, 1]; in
    joint action mode the twist goes through the env's own Jacobian map. It shows that the
    straight legs between the default phase goals are collision-free
    (benchmarks/RESULTS.md), which is what lets a learner solve the task leg by leg.
    """

    def __init__(self, env: Any) -> None:
        self.env = env.unwrapped
        if not self.env.phase_goals:
            raise ValueError("RouteFollower needs an env made with phase_goals=True")

    def reset(self, seed: int | None = None) -> None:
        """Nothing to plan: the env's route is the plan."""

    def __call__(self, obs: Any = None) -> np.ndarray:
        e = self.env
        pos, rot = e.sim.tcp_pose()
        delta = e.tracker.goal.position - pos
        if e.action_mode in TCP_STEP_MODES:  # hold the goal orientation: zero tilt
            return e.task_action(delta / e.twist_scale[:3])
        twist = np.concatenate([delta, kin.rotation_log(e.goal.rot @ rot.T)]) / e.twist_scale
        twist /= max(1.0, float(np.max(np.abs(twist))))
        if e.action_mode == "tcp":
            return twist.astype(np.float32)
        return e._joint_action_of_twist(twist).astype(np.float32)
