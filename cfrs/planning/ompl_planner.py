"""Joint-space motion planning with OMPL on the work cell's scenes.

One query (`OmplPlanner.plan`) plans the current stage of an env, as the scripted planner
(`cfrs.envs.scripted.plan_stage`) does, but with a sampling-based planner of the Open Motion
Planning Library instead of candidate via-point routes:

1. Start at the measured configuration; the goal is a pose's configuration on the reference
   IK branch nearest the start (`tasks.configuration`, the scripted planner's goal logic):
   for `OmplPolicy` the segment goal raised by `ScriptedParams.approach_height` (15 mm), the
   last 15 mm being the tracking servo's straight move down (checked with the path).
2. The state space is R^6 (joint angles, rad), bounded by the safe range of Eq. 3
   (`tasks.SAFE_LOW` .. `SAFE_HIGH`, which keeps the elbow and wrist on their branches),
   narrowed to `OmplParams.joint_margin` around the start and the goal.
3. A state is valid (`StateChecker`) when it is on the reference IK branch, has no
   penetrating contact by the env's rules (`SceneChecker`: a scratch copy of the env's
   MuJoCo scene, the carried spool moved with the claw, self-collisions counted) and keeps
   `OmplParams.clearance` from everything `Simulation.min_distance` measures. Within
   `OmplParams.endpoint_radius` (rad) of the start or the goal configuration only the contact
   test applies: C holds the carried spool just above the platform (`place_clearance`) by
   design. Motions are checked every `OmplParams.resolution` rad (OMPL's discrete motion validator).
4. The planner (`OmplParams.planner`: RRT-Connect, RRT*, BIT* or PRM) runs within
   `OmplParams.time_limit` seconds; RRT-Connect stops at its first solution, the others use
   the budget to shorten the path. The solution is simplified (OMPL's `PathSimplifier`:
   vertex reduction and shortcuts, each new motion validity-checked), then
   interpolated in joint space with at most the env's joint step per row
   (`planner.joint_path`), and every row is checked again; a path whose rows fail is
   planned again (`OmplParams.attempts`).
5. A query that finds no path raises `PlanningFailed` (a `scripted.PlanningError`), which
   `cfrs eval` counts as the episode outcome ``planning``.

Every query returns a `Query`: planning time, path length in joint space and of the TCP, the
least clearance on the transit rows and the least distance on all rows, and the number of
validity checks. `OmplPolicy` follows the plan through ``env.step`` like the scripted
controller (`scripted.TrackingPolicy`: one row per step, then a servo onto the goal), and
re-plans whenever the stage changes, so the full task runs the env's grasp and placement
between its queries. `OmplRoute` is a phase-goal source (`phase_route` of the env): the plan
reduced to its corners by `phase_goals.route_from_path`.

OMPL's random sampling is seeded once per process (`seed_ompl`), not per query: one
process's queries are reproducible in order, but a query's path depends on the queries
before it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs import phase_goals, planner, tasks
from cfrs.envs.layout import Layout, Pose
from cfrs.envs.scripted import (
    Plan,
    PlannedRoute,
    PlanningError,
    SceneChecker,
    ScriptedParams,
    TrackingPolicy,
)
from cfrs.envs.simulation import Simulation
from cfrs.planning import PLANNERS

__all__ = [
    "OmplParams",
    "OmplPlanner",
    "OmplPolicy",
    "OmplRoute",
    "PlanningFailed",
    "Query",
    "StateChecker",
    "on_reference_branch",
    "phase_goals_of_plan",
    "seed_ompl",
]


@dataclass(frozen=True)
class OmplParams:
    """Settings of one OMPL query (lengths in m, angles in rad, times in s)."""

    planner: str = "rrtconnect"
    """rrtconnect (RRT-Connect, stops at its first solution), rrtstar (RRT*), bitstar (BIT*)
    or prm (PRM); the last three use the whole time budget to shorten the path."""
    time_limit: float = 1.0
    """Planning-time budget per query (s of wall time)."""
    clearance: float = 0.02
    """Least distance from the arm, claw and carried spool to everything else that a valid
    state keeps (outside the endpoint balls)."""
    endpoint_radius: float = 0.15
    """Joint-space distance from the start or goal configuration within which only the
    contact test applies (the segment's ends lie next to the spool or the platform)."""
    resolution: float = 0.02
    """Largest joint-space step between the states OMPL checks along a motion."""
    joint_margin: float | None = 1.0
    """The joint box extends this far beyond the start and goal on each joint (inside the
    safe range); None: the whole safe range."""
    simplify: bool = True
    """Simplify the solution (OMPL's vertex reduction and shortcuts)."""
    attempts: int = 2
    """Queries tried before a failure is reported (a fresh planner each time)."""

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {self.planner!r}")
        for name in ("time_limit", "resolution"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds/rad, got {value!r}")
        for name in ("clearance", "endpoint_radius"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if self.joint_margin is not None and not self.joint_margin > 0:
            raise ValueError(f"joint_margin must be positive or None, got {self.joint_margin!r}")
        if not (isinstance(self.attempts, int) and self.attempts >= 1):
            raise ValueError(f"attempts must be a positive integer, got {self.attempts!r}")


class Query(NamedTuple):
    """What one planning query did."""

    stage: str
    """The stage planned (reach, transfer, return)."""
    planner: str
    """The OMPL planner."""
    solved: bool
    """An exact, checked path was found."""
    status: str
    """OMPL's status of the last attempt (e.g. 'Exact solution', 'Timeout'), or why the
    query failed before or after OMPL ran."""
    planning_time_s: float
    """Wall time of OMPL's solve, summed over the attempts (s)."""
    planning_cpu_s: float
    """CPU time of this process during those solves (s): the one-core cost, what the wall
    time would be on an idle core."""
    query_time_s: float
    """Wall time of the whole query: planning, simplification, interpolation, checks (s)."""
    attempts: int
    """OMPL runs made."""
    checks: int
    """State validity checks made (all attempts)."""
    waypoints: int
    """States of the simplified OMPL path."""
    rows: int
    """Rows of the interpolated path (one env step each at full speed)."""
    joint_length_rad: float
    """Euclidean joint-space length of the interpolated path."""
    tcp_length_m: float
    """Length of the TCP's path (forward kinematics of every row)."""
    clearance_m: float
    """Least distance to anything on the rows outside the endpoint balls (capped at 0.5)."""
    min_distance_m: float
    """Least distance on all rows (at C: the carried spool over the platform)."""
    nearest: str
    """What was nearest on the transit rows."""

    def as_dict(self) -> dict[str, Any]:
        return self._asdict()


class PlanningFailed(PlanningError):
    """No checked path was found; ``query`` says what was tried."""

    def __init__(self, message: str, query: Query) -> None:
        super().__init__(message)
        self.query = query


_SEEDED: list[int] = []


def seed_ompl(seed: int = 0) -> None:
    """Seed OMPL's random numbers once per process (later calls are ignored: OMPL warns and
    keeps its generators once sampling has begun)."""
    from ompl import util as ou

    if not _SEEDED:
        ou.setLogLevel(ou.LogLevel.LOG_ERROR)
        ou.RNG.setSeed(int(seed))
        _SEEDED.append(int(seed))


class StateChecker:
    """Validity of arm configurations for one query (module docstring, step 3).

    Args:
        checker: a `SceneChecker` already synced to the env's scene.
        clearance: least distance a valid state keeps (m).
        endpoints: configurations (start, goal) around which only contacts count.
        radius: joint-space radius of those balls (rad).
    """

    def __init__(
        self, checker: SceneChecker, clearance: float, endpoints: np.ndarray, radius: float
    ) -> None:
        self.checker = checker
        self.clearance = float(clearance)
        self.endpoints = np.atleast_2d(np.asarray(endpoints, dtype=float))
        self.radius = float(radius)
        self._ends = [[float(v) for v in e] for e in self.endpoints]
        self.calls = 0

    def near_endpoint(self, q: np.ndarray) -> bool:
        """Whether ``q`` is within `radius` of an endpoint (plain floats: a hot path)."""
        r2 = self.radius * self.radius
        q = [float(v) for v in q]
        return any(sum((a - b) ** 2 for a, b in zip(q, e, strict=True)) <= r2 for e in self._ends)

    def distance(self, q: np.ndarray) -> tuple[bool, float, str]:
        """(in contact, least distance (m, capped at 0.5), nearest object) of ``q``."""
        hit, pairs = self.checker.collides(q)
        if hit:
            return True, -1.0, f"{pairs[0][0]}-{pairs[0][1]}"
        prox = self.checker.sim.min_distance()
        return False, prox.distance, prox.object

    def __call__(self, q: np.ndarray) -> bool:
        """Whether ``q`` (6,) is a valid state."""
        self.calls += 1
        q = np.asarray(q, dtype=float)
        if not on_reference_branch(q):
            return False
        hit, _ = self.checker.collides(q)
        if hit:
            return False
        if self.clearance <= 0.0 or self.near_endpoint(q):
            return True
        # Capped at the clearance, the branch and bound stops at the first pair closer than it
        # and skips every pair whose bound already clears it.
        return self.checker.sim.min_distance(cutoff=self.clearance).distance >= self.clearance


_A2, _A3, _D5 = float(kin.DH_A[1]), float(kin.DH_A[2]), float(kin.DH_D[4])


def on_reference_branch(q: np.ndarray) -> bool:
    """``kinematics.ik_branch(q) == tasks.REFERENCE_BRANCH`` in plain floats (a hot path:
    ~1 us instead of ~20 us; a test compares the two on sampled configurations)."""
    lift, elbow, wrist_1, wrist_2 = float(q[1]), float(q[2]), float(q[3]), float(q[4])
    centre = _A2 * math.cos(lift) + _A3 * math.cos(lift + elbow)
    centre += _D5 * math.sin(lift + elbow + wrist_1)
    index = 4 * (centre > 0.0) + 2 * (math.sin(wrist_2) < 0.0) + (math.sin(elbow) < 0.0)
    return index == tasks.REFERENCE_BRANCH


def _planner(name: str, si: Any) -> Any:
    from ompl import geometric as og

    return {
        "rrtconnect": og.RRTConnect,
        "rrtstar": og.RRTstar,
        "bitstar": og.BITstar,
        "prm": og.PRM,
    }[name](si)


def _lengths(path: np.ndarray) -> tuple[float, float]:
    """Joint-space (rad) and TCP (m) length of a joint path."""
    joint = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    tcp = np.array([kin.forward(q)[0] for q in path])
    return joint, float(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1)))


class OmplPlanner:
    """Plans stages of the cell with OMPL on a scratch copy of the env's scene.

    Args:
        sim: the env's simulation (only its spec is used here; `plan` syncs the copy).
        params: query settings (`OmplParams`).
    """

    def __init__(self, sim: Simulation, params: OmplParams | None = None) -> None:
        self.params = params or OmplParams()
        self.checker = SceneChecker(sim)
        seed_ompl()

    def bounds(self, q_start: np.ndarray, q_goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint box of a query: the safe range, narrowed to `joint_margin` around the
        start and the goal, always containing both."""
        low, high = np.array(tasks.SAFE_LOW), np.array(tasks.SAFE_HIGH)
        m = self.params.joint_margin
        if m is not None:
            low = np.maximum(low, np.minimum(q_start, q_goal) - m)
            high = np.minimum(high, np.maximum(q_start, q_goal) + m)
        return np.minimum(low, np.minimum(q_start, q_goal)), np.maximum(
            high, np.maximum(q_start, q_goal)
        )

    def plan(
        self,
        sim: Simulation,
        layout: Layout,
        goal: Pose,
        max_step: float,
        stage: str = "",
        finish: Pose | None = None,
    ) -> tuple[np.ndarray, Query]:
        """A checked joint path ``(T, 6)`` from the measured arm of ``sim`` to ``goal``'s
        configuration, no joint moving more than ``max_step`` between rows, and its `Query`.

        ``finish``: a pose the arm moves to from ``goal`` in a straight joint move after the
        path (the tracking servo's last step, e.g. 15 mm down onto the segment goal); those
        rows are checked too (the contact test, as an endpoint) and counted in the lengths,
        but not returned. Raises `PlanningFailed` (with the `Query`) when no path is found."""
        p = self.params
        t0 = time.perf_counter()
        self.checker.sync(sim, layout)
        q0 = sim.qpos_arm()
        stats = {"planning": 0.0, "cpu": 0.0, "attempts": 0, "checks": 0, "waypoints": 0}

        def failed(status: str) -> PlanningFailed:
            query = Query(
                stage, p.planner, False, status, stats["planning"], stats["cpu"],
                time.perf_counter() - t0,
                stats["attempts"], stats["checks"], stats["waypoints"], 0,
                math.nan, math.nan, math.nan, math.nan, "",
            )  # fmt: skip
            return PlanningFailed(f"{p.planner}: {status}", query)

        try:
            q_goal = tasks.configuration(goal, q0)
            q_end = q_goal if finish is None else tasks.configuration(finish, q_goal)
        except kin.UnreachableError as exc:
            raise failed(f"goal unreachable: {exc}") from None
        ends = np.stack([q0, q_goal, q_end])
        valid = StateChecker(self.checker, p.clearance, ends, p.endpoint_radius)
        for name, q in (("start", q0), ("goal", q_goal), ("finish", q_end)):
            if not valid(q):
                hit, d, what = valid.distance(q)
                why = f"contact {what}" if hit else f"{d:.3f} m from {what}"
                raise failed(f"{name} configuration is invalid ({why})")
        status = ""
        for _ in range(p.attempts):
            stats["attempts"] += 1
            calls = valid.calls
            states, status, seconds, cpu = self._solve(valid, q0, q_goal)
            stats["planning"] += seconds
            stats["cpu"] += cpu
            stats["checks"] += valid.calls - calls
            if states is None:
                continue
            stats["waypoints"] = len(states)
            path = planner.joint_path(states, max_step)
            checked = np.vstack([path, planner.joint_path([q_goal, q_end], max_step)[1:]])
            verdict = self._check_rows(valid, checked)
            if verdict is None:
                status = "interpolated path failed the row check"
                continue
            clearance, least, nearest = verdict
            joint, tcp = _lengths(checked)
            query = Query(
                stage, p.planner, True, status, stats["planning"], stats["cpu"],
                time.perf_counter() - t0,
                stats["attempts"], stats["checks"], len(states), len(path),
                joint, tcp, clearance, least, nearest,
            )  # fmt: skip
            return path, query
        raise failed(status or "no solution")

    def _solve(
        self, valid: StateChecker, q0: np.ndarray, q_goal: np.ndarray
    ) -> tuple[np.ndarray | None, str, float, float]:
        """One OMPL run: (simplified states or None, OMPL's status, planning wall and CPU
        seconds)."""
        from ompl import base as ob
        from ompl import geometric as og

        p = self.params
        low, high = self.bounds(q0, q_goal)
        space = ob.RealVectorStateSpace(6)
        box = ob.RealVectorBounds(6)
        for i in range(6):
            box.setLow(i, float(low[i]))
            box.setHigh(i, float(high[i]))
        space.setBounds(box)
        ss = og.SimpleSetup(space)
        si = ss.getSpaceInformation()

        def is_valid(state: Any) -> bool:
            return valid(np.array([state[i] for i in range(6)]))

        ss.setStateValidityChecker(is_valid)
        si.setStateValidityCheckingResolution(p.resolution / space.getMaximumExtent())
        start, target = space.allocState(), space.allocState()
        for i in range(6):
            start[i], target[i] = float(q0[i]), float(q_goal[i])
        ss.setStartAndGoalStates(start, target)
        ss.setPlanner(_planner(p.planner, si))
        t, cpu = time.perf_counter(), time.process_time()
        result = ss.solve(p.time_limit)
        seconds, cpu = time.perf_counter() - t, time.process_time() - cpu
        status = str(result)
        states = None
        if ss.haveExactSolutionPath():
            path = ss.getSolutionPath()
            if p.simplify:
                # Vertex reduction, partial shortcuts, reduction again: every new motion is
                # validity-checked. (OMPL's full `simplify` adds B-spline smoothing: paths
                # 10 % shorter in joint space for 3x the checks on the transfer.)
                ps = og.PathSimplifier(si)
                ps.reduceVertices(path)
                ps.partialShortcutPath(path)
                ps.reduceVertices(path)
            states = np.array(
                [[path.getState(k)[i] for i in range(6)] for k in range(path.getStateCount())]
            )
            states[0], states[-1] = q0, q_goal  # exact ends (OMPL copies them as doubles)
        ss.clear()
        ss.setStateValidityChecker(lambda state: True)  # break the callback's reference cycle
        return states, status, seconds, cpu

    @staticmethod
    def _check_rows(valid: StateChecker, path: np.ndarray) -> tuple[float, float, str] | None:
        """(transit clearance, least distance, nearest) of every row, or None when a row is
        invalid (`StateChecker`'s test, with the exact distance of every row kept)."""
        clearance, least, nearest = 0.5, 0.5, ""
        for q in path:
            if not on_reference_branch(q):
                return None
            hit, d, what = valid.distance(q)
            if hit:
                return None
            least = min(least, d)
            if not valid.near_endpoint(q):
                if d < valid.clearance:
                    return None
                if d < clearance:
                    clearance, nearest = d, what
        return clearance, least, nearest


def phase_goals_of_plan(
    path: np.ndarray, goal_pos: np.ndarray, **kwargs: Any
) -> list[phase_goals.PhaseGoal]:
    """The cascade's phase goals (lift-off, via points, goal) of a planned joint path: its
    TCP path reduced to corners by `phase_goals.route_from_path` (``kwargs`` go there)."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 6 or len(path) == 0:
        raise ValueError(f"path must be a (T, 6) joint path, got shape {path.shape}")
    tcp = np.array([kin.forward(q)[0] for q in path])
    return phase_goals.route_from_path(tcp, goal_pos, **kwargs)


class OmplPolicy(TrackingPolicy):
    """Plans every stage with OMPL and follows the plan through ``env.step``.

    The execution is the scripted controller's (`scripted.TrackingPolicy`): the plan ends
    `ScriptedParams.approach_height` (15 mm) above the goal, servo targets advance one row
    per step (``carry_speed`` of the joint step while carrying), then the measured TCP is
    servoed onto that approach point and down onto the goal. ``queries`` lists the `Query`
    of every plan since the last `reset`; a failed query raises `PlanningFailed` (counted as
    ``planning``).

    Args:
        env: a `TextileCellEnv` or a wrapper of one.
        params: OMPL settings (`OmplParams`).
        tracking: execution speeds and servo settings (`ScriptedParams`).
    """

    def __init__(
        self, env: Any, params: OmplParams | None = None, tracking: ScriptedParams | None = None
    ) -> None:
        super().__init__(env, tracking)
        self.ompl = params or OmplParams()
        self._planner: OmplPlanner | None = None
        self.queries: list[Query] = []

    def reset(self, seed: int | None = None) -> None:
        self.queries = []
        super().reset(seed)

    def _make_plan(self) -> Plan:
        e, p = self.env, self.params
        if self._planner is None:
            self._planner = OmplPlanner(e.sim, self.ompl)
        step = (p.carry_speed if e.sim.spool_attached else p.speed) * e.max_joint_step
        # As the scripted controller: the path ends approach_height above the goal and the
        # servo comes down from there, slowly and without lateral error, which is what
        # puts the claws into the spool's core (arriving at path speed, they hit its wall).
        goal = e.goal
        approach = Pose(goal.pos + np.array([0.0, 0.0, p.approach_height]), goal.rot)
        try:
            path, query = self._planner.plan(e.sim, e.layout, approach, step, e.stage, goal)
        except PlanningFailed as exc:
            self.queries.append(exc.query)
            raise
        self.queries.append(query)
        route = f"ompl:{self.ompl.planner}"
        return Plan(path, approach, goal, route, query.clearance_m, query.nearest, ())


class OmplRoute(PlannedRoute):
    """A phase-goal source (the env's ``phase_route``): the OMPL plan of the env's current
    stage reduced to its corners, as `phase_goals_of_plan` does; the straight line where no
    plan is found (`scripted.PlannedRoute`). Every query is kept in `queries`.
    """

    def __init__(self, params: OmplParams | None = None, tolerance: float | None = None):
        super().__init__(tolerance)
        self.params = params or OmplParams()
        self._planner: OmplPlanner | None = None
        self.queries: list[Query] = []

    def plan_path(self, e: Any) -> tuple[np.ndarray, np.ndarray]:
        if self._planner is None:
            self._planner = OmplPlanner(e.sim, self.params)
        try:
            path, query = self._planner.plan(e.sim, e.layout, e.goal, e.max_joint_step, e.stage)
        except PlanningFailed as exc:
            self.queries.append(exc.query)
            raise
        self.queries.append(query)
        return path, e.goal.pos
