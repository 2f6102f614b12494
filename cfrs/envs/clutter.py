"""The cluttered cell: stacks of the paper's boxes that stand in the way, every layout feasible.

In the paper cell (`layout.sample_layout`) the 0.12 m boxes lie below every path the beam
forces, so a route planned without them is the route planned with them (RESULTS.md). Here
obstacles are stacks of one to `ClutterParams.max_stack` boxes on the table and on the
(larger, `layout.CLUTTERED`) platform, and some of them are put where a controller that
cannot see them would go.

How a layout is drawn (`ClutterSampler.sample`)
    1. The spool, C and the start as in the paper cell (Regions 1 and 2, A's jitter).
    2. The blind routes: the scripted planner's plan of every segment in the cell without
       obstacles (what `ScriptedRoute(sees_obstacles=False)` gives the policy). Their TCP
       rows, with the lowest point of what the arm carries there (the fingertips, or the
       bottom of the carried spool on the transfer), are the places a blind policy goes.
    3. Each obstacle is, with probability `blocking_fraction`, a blocker (the IR-DRL pattern
       of a plate on the start-goal line, here on the blind route itself): its footprint
       covers a row of one segment's blind route picked at random, and it is stacked just
       high enough that its top is `block_margin` above that row's lowest point. The others
       are scattered over the table and the platform, 1 to `max_stack` boxes high (after
       `obstacle_attempts` / 2 jams, packed towards a corner as the paper cell packs). Every
       footprint keeps the paper cell's rules (on its support, clear of the spool, C, the
       pedestal and the other footprints); a blocker whose stack finds no admissible pose
       becomes a creel post (8 x 8 cm, as high as it must be), and one that finds no room
       even so is scattered instead.
    4. Feasibility: every segment's start configuration and the grasp are free of contact,
       and the scripted planner that sees the obstacles (`scripted.plan_stage`) finds a
       collision-free plan of every segment. Otherwise the whole layout is drawn again, from
       the same generator, so a seed always gives the same layout. `stats` counts draws and
       rejections by reason.

The scripted planner is used for the check, not OMPL: `cfrs.envs` does not import
`cfrs.planning`, and the scripted planner is deterministic, so acceptance never depends on a
planner's time limit or random stream. A layout it solves is feasible; OMPL's success on the
accepted layouts is measured beside it (benchmarks/clutter_difficulty.py).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from cfrs.envs import kinematics as kin
from cfrs.envs import tasks
from cfrs.envs.layout import (
    MAX_OBSTACLES,
    CellSpec,
    Layout,
    Rect,
    _frozen,
    _rect_point_distance,
    draw_targets,
    obstacle_corners,
    rectangles_overlap,
)
from cfrs.envs.scripted import PlanningError, SceneChecker, plan_stage
from cfrs.envs.simulation import Simulation

__all__ = ["ClutterParams", "ClutterSampler", "LayoutRejected", "check_feasible"]


class LayoutRejected(ValueError):
    """A layout is infeasible; the message names the segment and what fails."""


@dataclass(frozen=True)
class ClutterParams:
    """How the cluttered cell's obstacles are drawn (m)."""

    blocking_fraction: float = 0.35
    """Chance that an obstacle is placed on a blind route (a blocker)."""
    max_stack: int = 4
    """Most boxes in one stack (the paper's 0.12 m boxes: a stack of 4 is 0.48 m high)."""
    block_margin: float = 0.03
    """A blocker's top rises this far above the lowest point of the arm at its route row."""
    post_width: float = 0.08
    """Side of a creel post's square footprint: a blocker where no stack of boxes fits."""
    post_height: float = 0.70
    """Tallest creel post."""
    platform_share: float = 0.3
    """Chance that a scattered obstacle stands on the platform rather than the table."""
    candidates: int = 300
    """Poses tried (in one batch) for one obstacle."""
    obstacle_attempts: int = 8
    """Attempts at placing every obstacle for the same targets before they are drawn anew."""
    max_draws: int = 200
    """Layouts drawn before the sampler gives up (an impossible request)."""
    clearance: float = 0.0
    """Least transit clearance of the feasibility plans (0: collision-free is enough)."""


def _rects_ok(
    cand: np.ndarray,
    half: np.ndarray,
    placed: np.ndarray,
    placed_half: np.ndarray,
    support: Rect,
    keepouts: list[tuple[np.ndarray, float]],
    spec: CellSpec,
) -> np.ndarray:
    """Mask of candidate footprints (k, 3) of half extents ``half`` (2,) that keep the
    rules: on the support inside its margin, clear of the keep-outs and of the placed
    footprints (rows (m, 3), half extents (m, 2))."""
    corners = obstacle_corners(cand, tuple(half))
    lo = np.asarray(support.lo) + spec.table_margin
    hi = np.asarray(support.hi) - spec.table_margin
    ok = np.all((corners >= lo) & (corners <= hi), axis=(-1, -2))
    for centre, radius in keepouts:
        ok &= _rect_point_distance(cand, np.asarray(half), centre) >= radius
    if len(placed):
        clash = rectangles_overlap(
            cand[:, None], placed[None], half, spec.obstacle_clearance, placed_half[None]
        )
        ok &= ~np.any(clash, axis=1)
    return ok


class ClutterSampler:
    """Draws feasible cluttered layouts (module docstring). Holds a scratch simulation.

    Args:
        spec: the cell (`layout.CLUTTERED`).
        params: the drawing rules (`ClutterParams`).
    """

    def __init__(self, spec: CellSpec, params: ClutterParams | None = None) -> None:
        self.spec = spec
        self.params = params or ClutterParams()
        self.sim = Simulation(spec)
        self.checker = SceneChecker(self.sim)
        self.stats: Counter[str] = Counter()
        """Draws ("draws"), accepted layouts ("accepted") and rejections by reason."""
        table, platform = spec.table_top, spec.platform
        self._supports = (
            ("table", Rect(table.lo[:2], table.hi[:2]), float(table.hi[2])),
            ("platform", Rect(platform.lo[:2], platform.hi[:2]), float(platform.hi[2])),
        )

    # ---- the blind routes ---------------------------------------------------------------

    def blind_plans(self, layout: Layout) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per stage, the plan made without obstacles: (rows (x, y, lowest z), joint path).
        A row is the TCP's horizontal position and the lowest point of what the arm carries
        there; the path is what the feasibility check tries first."""
        empty = layout.without_obstacles()
        plans = {}
        for stage in tasks.STAGES:
            tasks.start_state(self.sim, empty, stage)
            goal = tasks.goal_pose(empty, stage)
            plan = plan_stage(self.sim, empty, goal, 0.05, self.checker)
            drop = self.checker.carried_drop()
            tcp = np.array([kin.forward(q)[0] for q in plan.path])
            plans[stage] = (np.column_stack([tcp[:, :2], tcp[:, 2] - drop]), plan.path)
        return plans

    # ---- drawing ------------------------------------------------------------------------

    def _keepouts(self, name: str, layout_xy: tuple[np.ndarray, np.ndarray]):
        spool_xy, place_xy = layout_xy
        s = self.spec
        pedestal = (np.asarray(s.arm_base[:2]), s.pedestal_keepout)
        if name == "table":
            return [(spool_xy, s.spool_keepout), pedestal]
        return [(place_xy, s.spool_keepout), pedestal]

    def _support_of(self, xy: np.ndarray) -> np.ndarray:
        """Index of the support under each point (k, 2): the first that contains it, or -1."""
        inside = np.stack([rect.contains(xy) for _, rect, _ in self._supports], axis=-1)
        return np.where(inside.any(-1), np.argmax(inside, axis=-1), -1)

    def _draw_obstacle(
        self,
        rng: np.random.Generator,
        blocker: bool,
        rows: dict[str, np.ndarray],
        placed: list[tuple[np.ndarray, np.ndarray, float]],
        targets: tuple[np.ndarray, np.ndarray],
        corner: np.ndarray | None = None,
        post: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """One obstacle: (pose (x, y, yaw), full size (3,), bottom z), or None.

        A blocker covers a random row of a random segment's blind route; ``post`` makes it a
        creel post (`ClutterParams.post_width` square, as high as needed) where a stack of
        boxes finds no room. With ``corner`` (a direction) a scattered box is packed:
        axis-aligned, the admissible pose furthest that way (as the paper cell packs ten).
        """
        p, s = self.params, self.spec
        k = p.candidates
        box = np.asarray(s.obstacle_size, dtype=float)
        foot = np.array([p.post_width, p.post_width]) if post else box[:2]
        if corner is not None and not blocker:
            yaw = rng.integers(0, 2, size=k) * (math.pi / 2)
        else:
            yaw = rng.uniform(0.0, math.pi, size=k)
        if blocker:
            stage = tasks.STAGES[int(rng.integers(len(tasks.STAGES)))]
            route = rows[stage]
            pick = route[rng.integers(len(route), size=k)]
            # the picked row lies inside the footprint, 1 cm in from its edges
            local = rng.uniform(-1.0, 1.0, size=(k, 2)) * (foot / 2 - 0.01)
            c, sn = np.cos(yaw), np.sin(yaw)
            offset = np.column_stack(
                [c * local[:, 0] - sn * local[:, 1], sn * local[:, 0] + c * local[:, 1]]
            )
            centres = pick[:, :2] - offset
            support = self._support_of(pick[:, :2])
            tops = np.array([top for _, _, top in self._supports])[support]
            need = pick[:, 2] + p.block_margin - tops  # height that reaches above the row
            if post:
                heights = np.where((need > 0.0) & (need <= p.post_height), need, 0.0)
            else:
                n_boxes = np.maximum(np.ceil(need / box[2]), 1.0)
                heights = np.where(n_boxes <= p.max_stack, n_boxes * box[2], 0.0)
            heights[support < 0] = 0.0  # a row over neither support gets no obstacle
        else:
            # each candidate on the platform with `platform_share`, else on the table, so a
            # full support leaves room on the other
            support = (rng.random(k) < p.platform_share).astype(int)
            lo = np.array([self._supports[i][1].lo for i in support], dtype=float)
            hi = np.array([self._supports[i][1].hi for i in support], dtype=float)
            centres = rng.uniform(lo, hi)
            heights = rng.integers(1, p.max_stack + 1, size=k) * box[2]
        cand = np.column_stack([centres, yaw])
        first: list[int] = []
        for index, (name, rect, base) in enumerate(self._supports):
            mine = np.flatnonzero((support == index) & (heights > 0))
            if mine.size == 0:
                continue
            on_it = [(q, z[:2] / 2) for q, z, bottom in placed if bottom == base]
            poses = np.array([q for q, _ in on_it]).reshape(-1, 3)
            halves = np.array([h for _, h in on_it]).reshape(-1, 2)
            keepouts = self._keepouts(name, targets)
            hits = mine[_rects_ok(cand[mine], foot / 2, poses, halves, rect, keepouts, s)]
            if hits.size and corner is not None and not blocker:
                hits = hits[np.argsort(cand[hits, :2] @ -corner, kind="stable")]
            if hits.size:
                first.append(int(hits[0]))
        if not first:
            return None
        # the first admissible candidate (packed: the furthest), whichever support it is on
        i = min(first) if corner is None or blocker else first[0]
        base = self._supports[support[i]][2]
        return cand[i], np.array([foot[0], foot[1], heights[i]]), base

    def _draw_obstacles(self, rng, n_obstacles, rows, targets, packed: bool):
        """The obstacles one after another; None when one finds no room."""
        placed: list[tuple[np.ndarray, np.ndarray, float]] = []
        corner = rng.choice([-1.0, 1.0], size=2) if packed else None
        for _ in range(n_obstacles):
            blocker = bool(rng.random() < self.params.blocking_fraction)
            got = self._draw_obstacle(rng, blocker, rows, placed, targets, corner)
            if got is None and blocker:
                got = self._draw_obstacle(rng, True, rows, placed, targets, corner, post=True)
            if got is None and blocker:
                got = self._draw_obstacle(rng, False, rows, placed, targets, corner)
            if got is None:
                return None
            placed.append(got)
        return placed

    def draw(
        self, rng: np.random.Generator, n_obstacles: int
    ) -> tuple[Layout, dict[str, np.ndarray]]:
        """One layout with ``n_obstacles`` obstacles, not yet checked for feasibility, and
        the joint paths of its blind plans (stage -> path; empty without obstacles)."""
        s = self.spec
        spool_xy, place_xy, start = draw_targets(rng, s)
        bare = Layout(
            _frozen(spool_xy), _frozen(place_xy), _frozen(start), _frozen(np.zeros((0, 3))), s
        )
        try:
            plans = self.blind_plans(bare) if n_obstacles else {}
        except PlanningError as why:  # a start, B or C the arm cannot serve even unhindered
            raise LayoutRejected(f"blind route has no plan: {why}") from None
        rows = {stage: r for stage, (r, _) in plans.items()}
        for attempt in range(self.params.obstacle_attempts):
            packed = attempt >= self.params.obstacle_attempts // 2
            placed = self._draw_obstacles(rng, n_obstacles, rows, (spool_xy, place_xy), packed)
            if placed is not None:
                break
            self.stats["no room"] += 1
        else:
            raise LayoutRejected(f"no room for {n_obstacles} obstacles")
        poses = np.array([q for q, _, _ in placed]).reshape(-1, 3)
        sizes = np.array([z for _, z, _ in placed]).reshape(-1, 3)
        bottoms = np.array([b for _, _, b in placed])
        layout = Layout(
            _frozen(spool_xy), _frozen(place_xy), _frozen(start), _frozen(poses), s, sizes, bottoms
        )
        return layout, {stage: path for stage, (_, path) in plans.items()}

    def sample(self, rng: np.random.Generator, n_obstacles: int) -> Layout:
        """A feasible layout drawn from ``rng`` (the same generator state, the same layout).

        Raises:
            ValueError: ``n_obstacles`` outside 0..MAX_OBSTACLES, or no feasible layout in
                `ClutterParams.max_draws` draws.
        """
        if not isinstance(n_obstacles, int | np.integer) or not 0 <= n_obstacles <= MAX_OBSTACLES:
            raise ValueError(
                f"n_obstacles must be an integer in 0..{MAX_OBSTACLES}, got {n_obstacles!r}"
            )
        for _ in range(self.params.max_draws):
            self.stats["draws"] += 1
            try:
                layout, blind_paths = self.draw(rng, int(n_obstacles))
                check_feasible(layout, self.sim, self.checker, self.params.clearance, blind_paths)
            except LayoutRejected as why:
                self.stats[str(why).split(":")[0]] += 1
                continue
            self.stats["accepted"] += 1
            return layout
        raise ValueError(
            f"no feasible cluttered layout with {n_obstacles} obstacles in "
            f"{self.params.max_draws} draws ({dict(self.stats)})"
        )


def check_feasible(
    layout: Layout,
    sim: Simulation,
    checker: SceneChecker,
    clearance: float = 0.0,
    known_paths: dict[str, np.ndarray] | None = None,
) -> None:
    """Raise `LayoutRejected` unless every segment of ``layout`` can be done: its start
    and the grasp free of contact and a collision-free scripted plan that sees the
    obstacles. ``sim`` and ``checker`` are scratch (their state is overwritten).

    ``known_paths`` (stage -> joint path, e.g. the blind plans the layout was drawn around)
    are tried first: one that no obstacle touches is a plan already and saves planning that
    stage (most stages of most layouts)."""
    for stage in tasks.STAGES:
        tasks.start_state(sim, layout, stage)
        report = sim.collisions()
        if report.in_collision:
            pair = report.pairs[0]
            raise LayoutRejected(f"{stage} start in contact: {pair[0]}-{pair[1]}")
        path = (known_paths or {}).get(stage)
        if path is not None and clearance <= 0.0:
            checker.sync(sim, layout)
            if not checker.check_path(path).collision:
                if stage == "reach":
                    _check_grasp(layout, checker, path[-1])
                continue
        goal = tasks.goal_pose(layout, stage)
        try:
            plan = plan_stage(sim, layout, goal, 0.05, checker)
        except PlanningError as why:
            raise LayoutRejected(f"{stage} has no plan: {why}") from None
        if plan.clearance < clearance:
            raise LayoutRejected(
                f"{stage} plan too close: {plan.clearance:.3f} m to {plan.nearest}"
            )
        if stage == "reach":
            _check_grasp(layout, checker, plan.path[-1])


def _check_grasp(layout: Layout, checker: SceneChecker, q_near: np.ndarray) -> None:
    """The grasp configuration (the claws in the spool's core, the checker synced to the
    reach) touches nothing."""
    q = tasks.configuration(layout.grasp_pose(), q_near)
    hit, pairs = checker.collides(q)
    if hit:
        raise LayoutRejected(f"reach grasp in contact: {pairs[0][0]}-{pairs[0][1]}")
