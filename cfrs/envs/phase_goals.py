"""Phase goals: each segment as a short route of goals, one leg per cascade phase.

The paper (Section 3.3) splits a path into "initiation, mid-course obstacle avoidance, and
alignment for placement", each phase with "its specific optimization goals", and switches
rule bases "when the robotic arm approaches the goal of the current phase". Here a segment's
route is a list of `PhaseGoal`s:

- ``start``: the lift-off point, clear of the start's surroundings;
- ``avoid``: one or more via points past the obstacles (for the reach: over the beam, at the
  scripted planner's crossing height, which also clears a carried spool on the transfer);
- ``align``: the segment goal itself (its tolerance is the env's success test, not this one).

`RouteTracker` latches the active goal: it advances when the TCP comes within the goal's
tolerance and never goes back. The env pays the staged potential Phi = index * G_max + G of
the active goal (`cfrs.rewards.RewardSystem.potential`), so a switch never lowers Phi.

Sources of a route (`RouteSource`):
- ``"scripted"`` (default): the scripted planner's collision-checked plan
  (`cfrs.envs.scripted.plan_stage`), reduced to its corners by `route_from_path`;
- a mapping ``{stage: [PhaseGoal, ...]}`` given by the user (a TOML file: `load_routes`);
- any callable ``(env) -> [PhaseGoal, ...]``, e.g. a wrapper of another planner that calls
  `route_from_path` on its path.
Every route is checked by `validate_route` before it is used: bad goals are an error, never a
silent wrong reward.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cfrs.envs.layout import Layout, points_in_solids

PHASES: tuple[str, ...] = ("start", "avoid", "align")
DEFAULT_TOLERANCE = 0.03
"""Position tolerance (m) within which an intermediate phase goal counts as reached."""
CORNER_TOLERANCE = 0.02
"""Largest distance (m) of the planned TCP path from the route's straight legs."""
LIFTOFF_DISTANCE = 0.10
"""Path length (m) from the start to the lift-off goal when the plan has no corner there."""
ALIGN_DISTANCE = 0.10
"""Path length (m) before the goal at which the align leg begins when the plan has no
corner there (the cascade's `PhaseSchedule.align_distance`)."""
APPROACH_TOLERANCE = 0.08
"""Tolerance (m) of the approach point `ALIGN_DISTANCE` before the goal, which opens the
align leg. It is a gate, not a target: the align leg that follows is what must end within
10 mm. At 3 cm, TD3 on the transfer drifted 4-8 cm sideways over the 0.42 m descent above C,
never entered the gate, and hovered there in every evaluation (benchmarks/RESULTS.md)."""
LEG_CORRIDOR = 0.05
"""Distance (m) from the next leg within which a tracker with a start latches onto it."""
WORKSPACE_LO = np.array([-1.2, -1.3, 0.6])
WORKSPACE_HI = np.array([1.2, 1.3, 1.6])
"""Box (m) every phase goal must lie in: the arm's reach above the table and platform."""


class PhaseGoalError(ValueError):
    """A route of phase goals is unusable (names the goal and why)."""


@dataclass(frozen=True)
class PhaseGoal:
    """One leg's goal: the TCP position to reach, and when it counts as reached."""

    phase: str
    """start, avoid or align: which rule base rates the leg."""
    pos: tuple[float, float, float]
    """TCP position (m, world frame)."""
    tolerance: float = DEFAULT_TOLERANCE
    """Distance (m) at which the tracker moves on to the next goal."""

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.pos, dtype=float)


RouteSource = str | Mapping[str, Sequence[PhaseGoal]] | Callable[[Any], Sequence[PhaseGoal]]


def point_is_free(layout: Layout, p: np.ndarray, margin: float = 0.01) -> bool:
    """Whether TCP point `p` lies outside every solid of the cell (grown by `margin`): the
    beam and its posts, the table top, the platform and the obstacle boxes (stacks too);
    `cfrs.envs.layout.points_in_solids` of one point."""
    return not points_in_solids(layout, np.asarray(p, dtype=float)[None], margin)[0]


def validate_route(
    route: Sequence[PhaseGoal], goal_pos: np.ndarray, is_free: Callable[[np.ndarray], bool] | None
) -> tuple[PhaseGoal, ...]:
    """`route` as a tuple, or `PhaseGoalError` naming the first bad goal.

    A route has at least one goal; phases never go backwards (start, avoid..., align); the
    last goal is the segment goal (within its tolerance); every position is finite, inside
    the workspace box, and (when `is_free` is given) not inside an obstacle.
    """
    route = tuple(route)
    if not route:
        raise PhaseGoalError("a route needs at least one phase goal (the segment goal)")
    last_rank = 0
    for i, g in enumerate(route):
        name = f"phase goal {i} ({g.phase!r} at {list(g.pos)})"
        if g.phase not in PHASES:
            raise PhaseGoalError(f"{name}: phase must be one of {list(PHASES)}")
        rank = PHASES.index(g.phase)
        if rank < last_rank:
            raise PhaseGoalError(f"{name}: phases must run start, avoid, align in order")
        last_rank = rank
        p = np.asarray(g.pos, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise PhaseGoalError(f"{name}: position must be three finite numbers")
        if not (math.isfinite(g.tolerance) and 0.0 < g.tolerance <= 0.2):
            raise PhaseGoalError(f"{name}: tolerance must be in (0, 0.2] m, got {g.tolerance}")
        if np.any(p < WORKSPACE_LO) or np.any(p > WORKSPACE_HI):
            raise PhaseGoalError(
                f"{name}: outside the reachable workspace {WORKSPACE_LO.tolist()} .. "
                f"{WORKSPACE_HI.tolist()}"
            )
        if is_free is not None and i < len(route) - 1 and not is_free(p):
            raise PhaseGoalError(f"{name}: inside an obstacle or unreachable")
    end = route[-1]
    if end.phase != "align":
        raise PhaseGoalError(f"the last phase goal must be 'align' (the goal), got {end.phase!r}")
    if np.linalg.norm(end.position - goal_pos) > end.tolerance:
        raise PhaseGoalError(
            f"the last phase goal {list(end.pos)} is not the segment goal "
            f"{np.round(goal_pos, 4).tolist()}"
        )
    return route


def stage_route(
    source: RouteSource, env: Any, stage: str, goal: np.ndarray, layout: Layout
) -> tuple[PhaseGoal, ...]:
    """The phase goals of ``stage`` from a route ``source`` (a mapping stage -> goals, or a
    callable of the env), validated towards the stage ``goal`` (`validate_route`)."""
    if callable(source):
        route = source(env)
    elif stage in source:
        route = source[stage]
    else:
        raise PhaseGoalError(f"phase_route has no phase goals for stage {stage!r}")
    # checked in the scene it was planned in (a route blind to the obstacles may cross one)
    planned_in = getattr(source, "planning_layout", lambda layout: layout)(layout)
    return validate_route(route, goal, lambda p: point_is_free(planned_in, p))


def _corners(points: np.ndarray, tol: float) -> list[int]:
    """Indices kept by Ramer-Douglas-Peucker: the polyline through them stays within `tol`."""
    keep = {0, len(points) - 1}
    stack = [(0, len(points) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        seg = points[b] - points[a]
        rel = points[a + 1 : b] - points[a]
        length = float(np.linalg.norm(seg))
        if length < 1e-12:
            dist = np.linalg.norm(rel, axis=1)
        else:
            dist = np.linalg.norm(np.cross(rel, seg / length), axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tol:
            keep.add(a + 1 + k)
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return sorted(keep)


def _point_at_length(points: np.ndarray, length: float) -> np.ndarray:
    """The point `length` metres along the polyline `points` (clamped to its ends)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(np.clip(length, 0.0, cum[-1]))
    k = int(np.clip(np.searchsorted(cum, length) - 1, 0, len(seg) - 1))
    t = 0.0 if seg[k] < 1e-12 else (length - cum[k]) / seg[k]
    return points[k] + t * (points[k + 1] - points[k])


def route_from_path(
    tcp_path: np.ndarray,
    goal_pos: np.ndarray,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    goal_tolerance: float = 0.01,
    corner_tolerance: float = CORNER_TOLERANCE,
    approach_tolerance: float = APPROACH_TOLERANCE,
) -> list[PhaseGoal]:
    """Reduce a planned TCP path (T, 3) to start / avoid / align phase goals.

    The path's corners (Ramer-Douglas-Peucker at `corner_tolerance`) become the goals: the
    first corner is the lift-off (start), the rest the via points (avoid), the goal the align
    goal. Corners within `tolerance` of the goal or of the previous goal are dropped. A path
    without a corner (a straight one) gets a lift-off `LIFTOFF_DISTANCE` along it and an avoid
    point `ALIGN_DISTANCE` before its end, so every route has all three phases; a last leg
    longer than twice `ALIGN_DISTANCE` gets an avoid point `ALIGN_DISTANCE` before the goal.
    Such an added approach point has `approach_tolerance`, at most 80 % of its distance to
    the goal (the gate never holds the goal); corners have `tolerance`.
    """
    points = np.vstack([np.asarray(tcp_path, dtype=float), np.asarray(goal_pos, float)[None]])
    if len(points) < 2 or not np.isfinite(points).all():
        raise PhaseGoalError("a planned path needs at least one finite point")
    goal_pos = points[-1]
    corners = [points[i] for i in _corners(points, corner_tolerance)[1:-1]]
    kept: list[np.ndarray] = []
    for c in corners:
        previous = kept[-1] if kept else points[0]
        if (
            np.linalg.norm(c - goal_pos) > 2 * tolerance
            and np.linalg.norm(c - previous) > tolerance
        ):
            kept.append(c)
    total = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))

    approach = False  # whether `kept` ends in an added approach point
    if not kept and total > LIFTOFF_DISTANCE + ALIGN_DISTANCE + 2 * tolerance:
        kept = [
            _point_at_length(points, LIFTOFF_DISTANCE),
            _point_at_length(points, total - ALIGN_DISTANCE),
        ]
        approach = True
    elif len(kept) == 1 and total > 2 * LIFTOFF_DISTANCE:
        kept.insert(0, _point_at_length(points, LIFTOFF_DISTANCE))
    last = kept[-1] if kept else points[0]
    if np.linalg.norm(goal_pos - last) > 2 * ALIGN_DISTANCE:
        # A long last leg (the transfer's 0.5 m descent onto the platform) ends in an align
        # leg of ALIGN_DISTANCE, where the alignment rules and the fine step apply.
        kept.append(_point_at_length(points, total - ALIGN_DISTANCE))
        approach = True
    tolerances = [tolerance] * len(kept)
    if approach:  # a wide gate, but never one that holds the goal
        tolerances[-1] = min(approach_tolerance, 0.8 * float(np.linalg.norm(goal_pos - kept[-1])))
    route = [
        PhaseGoal("start" if i == 0 else "avoid", tuple(map(float, p)), tol)
        for i, (p, tol) in enumerate(zip(kept, tolerances, strict=True))
    ]
    route.append(PhaseGoal("align", tuple(map(float, goal_pos)), goal_tolerance))
    return route


def load_routes(path: str | Path) -> dict[str, list[PhaseGoal]]:
    """User phase goals from TOML: one array of tables per stage, e.g.

    ```toml
    [[reach]]
    phase = "start"
    pos = [0.40, 0.20, 1.15]
    tolerance = 0.03
    [[reach]]
    phase = "align"
    pos = [0.30, -0.50, 1.05]
    ```

    A layout-independent list suits a fixed scene; a callable source suits sampled ones.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise PhaseGoalError(f"{path}: cannot read phase goals: {exc}") from None
    out: dict[str, list[PhaseGoal]] = {}
    for stage, rows in data.items():
        if stage not in ("reach", "transfer", "return"):
            raise PhaseGoalError(f"{path}: unknown stage {stage!r} (reach, transfer, return)")
        if not isinstance(rows, list):
            raise PhaseGoalError(f"{path}: {stage} must be an array of tables ([[{stage}]])")
        goals = []
        for k, row in enumerate(rows):
            extra = set(row) - {"phase", "pos", "tolerance"}
            if extra or "phase" not in row or "pos" not in row:
                raise PhaseGoalError(
                    f"{path}: {stage}[{k}] needs phase and pos (and optional tolerance)"
                    + (f"; unknown keys {sorted(extra)}" if extra else "")
                )
            try:
                pos = tuple(float(v) for v in row["pos"])
                tol = float(row.get("tolerance", DEFAULT_TOLERANCE))
            except (TypeError, ValueError):
                raise PhaseGoalError(
                    f"{path}: {stage}[{k}]: pos and tolerance are numbers"
                ) from None
            if len(pos) != 3:
                raise PhaseGoalError(f"{path}: {stage}[{k}]: pos takes three numbers")
            goals.append(PhaseGoal(str(row["phase"]), pos, tol))
        out[stage] = goals
    return out


class RouteTracker:
    """The latched active goal of a route: advances within tolerance, never goes back.

    With ``start`` (the TCP position the route begins at) it also advances past an
    intermediate goal once the TCP is nearer the next leg than the active one and within
    ``corridor`` of it: a corner the policy cannot see, or one a detour passes wide of,
    need not be hit within its tolerance. The corridor keeps the latch on the route: with
    none, TD3 found that a TCP wandering below the beam came nearer later legs than the
    active one and collected the staged potential of goals it never went near
    (benchmarks/RESULTS.md).

    ``stand_ins`` (one position per goal) also count as reaching their goal within its
    tolerance: a goal inside a solid is reached at the nearest free point beside it.
    ``passed_by`` (one predicate of the TCP position, or None, per goal) counts a goal as
    reached wherever its predicate holds (`TextileCellEnv`'s arm_geodesic reward: a corner
    inside a solid is passed once the TCP is as near the next goal, the way round, as the
    corner's free stand-in is)."""

    def __init__(
        self,
        route: Sequence[PhaseGoal],
        start: np.ndarray | None = None,
        corridor: float = LEG_CORRIDOR,
        stand_ins: Sequence[np.ndarray] | None = None,
        passed_by: Sequence[Callable[[np.ndarray], bool] | None] | None = None,
    ):
        self.route = tuple(route)
        self.index = 0
        self.corridor = float(corridor)
        self._stand_ins = None if stand_ins is None else [np.asarray(q, float) for q in stand_ins]
        if self._stand_ins is not None and len(self._stand_ins) != len(self.route):
            raise ValueError(f"{len(self._stand_ins)} stand-ins for {len(self.route)} goals")
        self._passed_by = None if passed_by is None else list(passed_by)
        if self._passed_by is not None and len(self._passed_by) != len(self.route):
            raise ValueError(f"{len(self._passed_by)} predicates for {len(self.route)} goals")
        self._corners = None
        if start is not None:
            self._corners = np.vstack([np.asarray(start, float)] + [g.position for g in self.route])

    @property
    def goal(self) -> PhaseGoal:
        return self.route[self.index]

    @property
    def phase(self) -> str:
        return self.goal.phase

    @property
    def is_last(self) -> bool:
        return self.index == len(self.route) - 1

    def update(self, tcp_pos: np.ndarray) -> int:
        """Advance past every goal the TCP is within tolerance of (not the last one, which
        the env's success test ends), or nearer the next leg of (with ``start``); returns
        how many goals were passed."""
        p = np.asarray(tcp_pos, dtype=float)
        passed = 0
        while not self.is_last:
            g = self.goal
            reached = np.linalg.norm(p - g.position) <= g.tolerance
            if self._stand_ins is not None:
                reached |= np.linalg.norm(p - self._stand_ins[self.index]) <= g.tolerance
            if not reached and self._passed_by is not None:
                passed_by = self._passed_by[self.index]
                reached = passed_by is not None and bool(passed_by(p))
            if not reached and not self._nearer_next_leg(p):
                break
            self.index += 1
            passed += 1
        return passed

    def _nearer_next_leg(self, p: np.ndarray) -> bool:
        if self._corners is None:
            return False
        c, i = self._corners, self.index
        to_next = segment_distance(p, c[i + 1], c[i + 2])
        return to_next <= self.corridor and to_next < segment_distance(p, c[i], c[i + 1])


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance (m) from point `p` to the segment from `a` to `b`."""
    ab = b - a
    length2 = float(ab @ ab)
    t = 0.0 if length2 == 0.0 else min(max(float((p - a) @ ab) / length2, 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))
