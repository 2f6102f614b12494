"""The scripted controller's stage planner: a collision-checked joint path around the beam
and the obstacles, from the measured configuration to just above the stage's goal.

`plan_stage` plans; `SceneChecker` checks configurations on a scratch `Simulation` of its
own (the env's simulation is only read); `ScriptedParams` tunes the planner and the
policies that follow its plans (`cfrs.envs.scripted`, which re-exports every name here).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs import planner, tasks
from cfrs.envs.layout import Layout, Pose
from cfrs.envs.simulation import Simulation

__all__ = [
    "CheckResult",
    "Plan",
    "PlanningError",
    "SceneChecker",
    "ScriptedParams",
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
