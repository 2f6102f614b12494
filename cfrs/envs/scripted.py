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

How `ScriptedPolicy` plans a stage (`plan_stage`)
    1. Start at the measured configuration; the goal configuration is `tasks.configuration` (IK
       on `tasks.REFERENCE_BRANCH`, nearest the start), so no path ever flips an IK branch.
    2. Candidate TCP via-point routes, each ending `approach_height` above the goal:
       * ``direct``: joint-space interpolation straight to the approach point (tried first
         only when the start-goal segment does not cross the beam's y slab);
       * ``over``: lift vertically, cross the beam at one height, descend vertically (for a
         range of crossing heights); the crossing height is measured from the beam's top to
         the lowest point of what the arm carries: the fingertips (= TCP) or the bottom of
         the carried spool;
       * ``bridge``: lift as far as the start allows, move in joint space to via points just
         before and just after the beam's y slab at the crossing height (nearer the base,
         where a tool-down TCP can reach that high), then above the goal and down (for
         starts too far out to lift to the crossing height, e.g. B with a spool).
       Vertical legs are straight TCP lines (`planner.cartesian_path`); the other legs are
       joint-space interpolations between IK solutions of the via points (`plan_via_points`,
       branch kept). Every row moves no joint more than ``speed * max_joint_step``
       (``carry_speed`` while the spool is carried, gentler on the grasp weld).
    3. Every candidate's rows are checked on the scratch simulation: no penetrating contact
       anywhere (the jump from the approach point to the goal included), and the transit rows
       (all but the first lift and the last descent, which start or end next to the spool or
       the platform by design) keep `Simulation.min_distance` >= `clearance`. The first
       candidate that passes is taken; when none does, the collision-free one with the largest
       transit clearance (``plan.clearance`` < ``clearance`` then says so); when no candidate
       is even collision-free, `PlanningError` is raised.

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
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs import planner, tasks
from cfrs.envs.action_modes import TCP_STEP_MODES
from cfrs.envs.layout import Layout, Pose
from cfrs.envs.simulation import Simulation

__all__ = [
    "Plan",
    "PlannedRoute",
    "PlanningError",
    "RouteFollower",
    "SceneChecker",
    "ScriptedParams",
    "ScriptedPolicy",
    "ScriptedRoute",
    "StraightLinePolicy",
    "TrackingPolicy",
    "crosses_beam",
    "plan_stage",
]


class PlanningError(RuntimeError):
    """No collision-free route for a stage was found."""


@dataclass(frozen=True)
class ScriptedParams:
    """Tuning of `ScriptedPolicy` (lengths in m, angles in rad unless named _deg)."""

    clearance: float = 0.03
    """Least distance from the arm (claw, carried spool) to everything else on the transit
    legs that a candidate route must keep to be taken at once."""
    crossing_margins: tuple[float, ...] = (0.06, 0.08, 0.05, 0.10, 0.04, 0.12, 0.03)
    """Heights of the lowest carried point above the beam's top tried for the crossing, in
    order of preference."""
    slab_margin: float = 0.06
    """How far before and after the beam's y slab the ``bridge`` via points lie (plus the
    spool radius when carrying)."""
    bridge_radius: float = 0.45
    """Largest horizontal distance of the ``bridge`` via points from the arm's base axis."""
    approach_height: float = 0.015
    """The path ends this far above the goal; the last step is a servo jump down to it."""
    step_m: float = 0.01
    """TCP sample spacing of the Cartesian (vertical) legs."""
    speed: float = 1.0
    """Fraction of the env's ``max_joint_step`` a path row may move a joint (free arm)."""
    carry_speed: float = 0.6
    """The same while carrying the spool (gentler on the weld)."""
    track_tol: float = 0.05
    """The target waits for the measured arm when it lags by more than this (rad, max norm)."""
    settle_tol: float = 0.0015
    """TCP position error at the approach point (m) below which the servo jumps to the goal."""
    settle_rot_deg: float = 0.3
    """... and largest Euler-angle error (deg)."""
    servo_gain: float = 1.0
    """Fraction of the Jacobian correction applied per step."""
    max_servo_steps: int = 60
    """Servo steps at the approach point before the jump to the goal is made anyway."""


# ---- geometry -------------------------------------------------------------------------------


def crosses_beam(start: np.ndarray, goal: np.ndarray, layout: Layout, margin: float = 0.0) -> bool:
    """Whether the horizontal projection of the segment start -> goal meets the beam's
    footprint (grown by ``margin``): the straight path would pass over, through or under it."""
    lo, hi = np.asarray(layout.spec.beam.lo), np.asarray(layout.spec.beam.hi)
    a, b = np.asarray(start, float)[:2], np.asarray(goal, float)[:2]
    # Liang-Barsky clipping of the segment against the grown rectangle.
    t0, t1 = 0.0, 1.0
    d = b - a
    for k in range(2):
        for p, q in ((-d[k], a[k] - (lo[k] - margin)), (d[k], (hi[k] + margin) - a[k])):
            if abs(p) < 1e-15:
                if q < 0.0:
                    return False
                continue
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return False
    return True


class CheckResult(NamedTuple):
    """Verdict of `SceneChecker.check_path`."""

    collision: bool
    """Some row penetrates something."""
    clearance: float
    """Least `Simulation.min_distance` over the checked transit rows (m, capped at 0.5)."""
    nearest: str
    """What that nearest thing is (or the first contact pair when ``collision``)."""


class SceneChecker:
    """Collision and clearance checks of arm configurations on a scratch `Simulation`.

    `sync` copies the env's scene (layout, spool, claw, whether the spool is carried and in
    which pose relative to the TCP) into its own simulation; `check` then teleports the arm
    of that copy (the carried spool moved with the TCP by forward kinematics) and queries
    contacts and distances. The env's simulation is only read.
    """

    def __init__(self, sim: Simulation) -> None:
        self.sim = Simulation(sim.spec)
        self._carry: tuple[np.ndarray, np.ndarray] | None = None

    def sync(self, source: Simulation, layout: Layout) -> None:
        """Mirror ``source``'s current scene (arm, spool, claw, grasp) for ``layout``."""
        s = self.sim
        q = source.qpos_arm()
        claw = float(source.data.ctrl[source.claw_actuator[0]])
        s.reset(layout, q, claw=claw)
        s.data.qpos[:] = source.data.qpos
        s.data.qvel[:] = 0.0
        s.set_arm(q)
        self._carry = None
        if source.spool_attached:
            attached = s.attach_spool()
            if not attached.ok:
                raise PlanningError(f"scratch copy could not carry the spool: {attached.reason}")
            p, R = source.tcp_pose()
            ps, Rs = source.spool_pose()
            self._carry = (R.T @ (ps - p), R.T @ Rs)

    @property
    def carrying(self) -> bool:
        return self._carry is not None

    def carried_drop(self) -> float:
        """How far below the TCP the lowest point of what the arm carries is, tool down (m):
        0 for the bare claw (the fingertips end at the TCP), the spool's bottom otherwise."""
        if self._carry is None:
            return 0.0
        rel_p, rel_R = self._carry
        spec = self.sim.spec
        # Tool down, the TCP frame's z is world -z: the spool centre is rel_p[2] below the TCP.
        axis = rel_R[:, 2]
        half = 0.5 * spec.spool_height * abs(axis[2]) + spec.spool_radius * math.sqrt(
            max(0.0, 1.0 - axis[2] ** 2)
        )
        return float(rel_p[2] + half)

    def _place(self, q: np.ndarray) -> None:
        if self._carry is not None:
            p, R = kin.forward(q)
            rel_p, rel_R = self._carry
            adr = self.sim.spool_qpos_adr
            self.sim.data.qpos[adr : adr + 3] = p + R @ rel_p
            self.sim.data.qpos[adr + 3 : adr + 7] = kin.quat_from_matrix(R @ rel_R)
        self.sim.set_arm(q)

    def collides(self, q: np.ndarray) -> tuple[bool, tuple]:
        """Whether configuration ``q`` penetrates anything, and the contact pairs."""
        self._place(q)
        report = self.sim.collisions()
        return report.in_collision, report.pairs

    def check_path(self, path: np.ndarray, transit: slice | None = None) -> CheckResult:
        """Contacts on every row of ``path``, clearance on the rows in ``transit``."""
        transit_rows = np.zeros(len(path), bool)
        transit_rows[transit if transit is not None else slice(None)] = True
        best, nearest = math.inf, ""
        for k, q in enumerate(path):
            hit, pairs = self.collides(q)
            if hit:
                return CheckResult(True, -1.0, f"{pairs[0][0]}-{pairs[0][1]}")
            if transit_rows[k]:
                prox = self.sim.min_distance()
                if prox.distance < best:
                    best, nearest = prox.distance, prox.object
        return CheckResult(False, 0.5 if best == math.inf else float(best), nearest)


# ---- planning -------------------------------------------------------------------------------


class Plan(NamedTuple):
    """A planned stage."""

    path: np.ndarray
    """(T, 6) servo targets, first row the start configuration, last row the approach
    configuration."""
    approach: Pose
    """TCP pose where the path ends (`ScriptedParams.approach_height` above the goal)."""
    goal: Pose
    """The stage's goal TCP pose."""
    route: str
    """Which candidate was taken, e.g. 'over@0.06' or 'direct'."""
    clearance: float
    """Least distance to anything on the transit legs (m)."""
    nearest: str
    """What was nearest there."""
    tried: tuple[tuple[str, str], ...]
    """Every candidate tried before it, with why it was passed over."""


_LOWERINGS = (0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.13, 0.16, 0.20)
"""How far below the wanted height a lift or above-goal via point may be put when the wanted
height is out of reach (m), tried in order."""


def _vertical(q: np.ndarray, z: float, rot: np.ndarray, step_m: float, max_step: float):
    p, _ = kin.forward(q)
    return planner.cartesian_path(q, [p[0], p[1], z], rot, step_m, max_step=max_step)


def _candidates(
    start_pos: np.ndarray, goal: Pose, layout: Layout, drop: float, params: ScriptedParams
) -> list[tuple[str, str, float]]:
    """(name, kind, crossing TCP height) of the candidate routes, in order of preference."""
    top = float(layout.spec.beam.hi[2]) + drop
    over = [(f"over@{m:.2f}", "over", top + m) for m in params.crossing_margins]
    if not crosses_beam(start_pos, goal.pos, layout, margin=0.05):
        return [("direct", "direct", math.nan), *over]
    bridge = [(f"bridge@{m:.2f}", "bridge", top + m) for m in params.crossing_margins]
    return [*over, *bridge]


def plan_stage(
    sim: Simulation,
    layout: Layout,
    goal: Pose,
    max_joint_step: float,
    checker: SceneChecker,
    params: ScriptedParams = ScriptedParams(),
) -> Plan:
    """Plan the current stage from the measured arm of ``sim`` to ``goal`` (module docstring).

    ``checker`` is synced to ``sim`` here. Raises `PlanningError` when no candidate route is
    collision-free.
    """
    checker.sync(sim, layout)
    q0 = sim.qpos_arm()
    carrying = checker.carrying
    step = (params.carry_speed if carrying else params.speed) * max_joint_step
    drop = checker.carried_drop()
    rot = goal.rot
    approach = Pose(goal.pos + np.array([0.0, 0.0, params.approach_height]), goal.rot)
    try:
        q_goal = tasks.configuration(goal, q0)
        q_app = tasks.configuration(approach, q_goal)
    except kin.UnreachableError as exc:
        raise PlanningError(f"goal unreachable: {exc}") from None
    start_p, _ = kin.forward(q0)
    beam = layout.spec.beam
    slab = (float(beam.lo[1]), float(beam.hi[1]))
    tried: list[tuple[str, str]] = []
    best: tuple[float, Plan] | None = None

    def lift_to(z: float) -> np.ndarray:
        # Vertical lift at the start to the highest reachable height <= z.
        for dz in _LOWERINGS:
            z_lift = max(z - dz, float(start_p[2]))
            try:
                return _vertical(q0, z_lift, rot, params.step_m, step)
            except kin.UnreachableError:
                if z_lift <= start_p[2]:
                    raise
        raise kin.UnreachableError(f"cannot lift the TCP at the start towards z = {z:.3f}")

    def above_goal(z: float, q_ref: np.ndarray) -> np.ndarray:
        # Configuration above the goal at the highest reachable height <= z.
        for dz in _LOWERINGS:
            z_above = max(z - dz, float(approach.pos[2]))
            try:
                return tasks.configuration(Pose(np.array([*goal.pos[:2], z_above]), rot), q_ref)
            except kin.UnreachableError:
                if z_above <= approach.pos[2]:
                    raise
        raise kin.UnreachableError(f"nothing reachable above the goal up to z = {z:.3f}")

    def descend(q_above: np.ndarray) -> np.ndarray:
        return planner.cartesian_path(q_above, approach.pos, rot, params.step_m, max_step=step)

    def legs_over(z: float) -> tuple[np.ndarray, int, int]:
        lift = lift_to(z)
        q_above = above_goal(z, lift[-1])
        mid = planner.joint_path([lift[-1], q_above], step)
        return _join(lift, mid, descend(q_above))

    def legs_bridge(z: float) -> tuple[np.ndarray, int, int]:
        # Lift as high as the start allows (up to z), cross the slab between two via points
        # at z, nearer the base, then go above the goal as high as it allows and descend.
        lift = lift_to(z)
        side = 1.0 if goal.pos[1] > start_p[1] else -1.0
        margin = params.slab_margin + (layout.spec.spool_radius if carrying else 0.0)
        y_in = (slab[0] - margin) if side > 0 else (slab[1] + margin)
        y_out = (slab[1] + margin) if side > 0 else (slab[0] - margin)
        # x where the start-goal line crosses the slab's centre line ...
        t = (0.5 * sum(slab) - start_p[1]) / (goal.pos[1] - start_p[1])
        x = float(start_p[0] + np.clip(t, 0.0, 1.0) * (goal.pos[0] - start_p[0]))
        vias = []
        for y in (y_in, y_out):
            # ... brought in (y kept, outside the slab) to at most bridge_radius from the base.
            x_max = math.sqrt(max(params.bridge_radius**2 - y**2, 0.0))
            vias.append((np.array([float(np.clip(x, -x_max, x_max)), y, z]), rot))
        qs = planner.plan_via_points(lift[-1], vias)
        qs.append(above_goal(z, qs[-1]))
        mid = planner.joint_path(qs, step)
        return _join(lift, mid, descend(qs[-1]))

    def legs_direct() -> tuple[np.ndarray, int, int]:
        mid = planner.joint_path([q0, q_app], step)
        return mid, 1, len(mid) - 1

    for name, kind, z in _candidates(start_p, goal, layout, drop, params):
        try:
            if kind == "direct":
                path, a, b = legs_direct()
            elif kind == "over":
                path, a, b = legs_over(z)
            else:
                path, a, b = legs_bridge(z)
        except kin.UnreachableError as exc:
            tried.append((name, f"unreachable: {exc}"))
            continue
        full = np.vstack([path, planner.joint_path([path[-1], q_goal], max_joint_step)[1:]])
        result = checker.check_path(full, slice(a, b))
        if result.collision:
            tried.append((name, f"contact {result.nearest}"))
            continue
        plan = Plan(path, approach, goal, name, result.clearance, result.nearest, tuple(tried))
        if result.clearance >= params.clearance:
            return plan
        tried.append((name, f"clearance {result.clearance:.3f} m to {result.nearest}"))
        if best is None or result.clearance > best[0]:
            best = (result.clearance, plan)
    if best is not None:
        return best[1]._replace(tried=tuple(tried))
    raise PlanningError(
        "no collision-free route: " + "; ".join(f"{name}: {why}" for name, why in tried)
    )


def _join(lift: np.ndarray, mid: np.ndarray, down: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Concatenate three legs sharing end rows; the transit rows are those of ``mid``."""
    path = np.vstack([lift, mid[1:], down[1:]])
    a = len(lift) - 1
    b = a + len(mid)
    return path, a, b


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
