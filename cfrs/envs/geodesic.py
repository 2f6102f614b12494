"""How much farther the way round is: a geodesic distance field for the TCP, for the reward.

The staged potential of phase goals measures the straight distance to the active goal. On a
route blind to the obstacles that distance points through a box, so the reward pays a policy
to press against it. `GeodesicField` gives the reward what the simulator knows: the length of
the shortest way from a point to the goal that keeps the TCP (and what it carries) clear of
every solid, found by fast marching (scikit-fmm) on a grid of the workspace. The reward uses
its *excess* over the straight distance (`excess`), so where nothing is in the way the
potential is the straight one, exact to the millimetre the align leg needs, and where a box
is in the way the potential rises along the way round it. A navigation reward that pays
progress along a geodesic the agent cannot see (Habitat's PointNav) is the precedent.

The field is a function of the point and the layout alone, with no memory of the episode:
unlike a route latched corner by corner, it has no corner a policy can miss and be pulled
back to, and no corner it can be paid for without going near (benchmarks/RESULTS.md, the
cluttered reach). The policy never reads it.

The grid sees solids as the scripted planner's slabs do, grown by the claw's (or the carried
spool's) reach: obstacles, the beam and its posts stand on the floor (nothing passes under
them: the TCP alone could pass under the beam, the arm cannot), the table top and the
platform are solid to their tops.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from cfrs.envs import kinematics as kin
from cfrs.envs.layout import Box, Layout, fixture_boxes, obstacle_boxes

RESOLUTION = 0.04
"""Grid spacing (m): 36 ms a field on one core, and the excess is interpolated between nodes."""
SIDE_MARGIN = 0.05
"""Clearance (m) the bare claw keeps from a solid sideways and below."""
TOP_MARGIN = 0.05
"""Clearance (m) above a solid's top for the bare claw (its fingertips end at the TCP)."""
GRID_LO = np.array([-1.2, -1.3, 0.6])
GRID_HI = np.array([1.2, 1.3, 1.7])
"""The box (m) the field covers: the phase goals' workspace with room above the stacks."""
ARM_MARGIN = 0.03
"""Clearance (m) the arm's links keep from the beam and the humanoid in `arm_blocked_nodes`."""
ARM_FIXTURES = ("beam", "humanoid")
"""The fixtures the arm's links (not only the TCP) can reach: the beam overhead and the
humanoid beside the cell. The table and platform are below the claw; the TCP's own grid
keeps clear of them."""


@functools.lru_cache(maxsize=4)
def grid_nodes(resolution: float = RESOLUTION) -> np.ndarray:
    """The field's grid (nx, ny, nz, 3) of node positions (m); read-only, built once."""
    shape = tuple(np.ceil((GRID_HI - GRID_LO) / resolution).astype(int) + 1)
    axes = [GRID_LO[k] + resolution * np.arange(shape[k]) for k in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    nodes.flags.writeable = False
    return nodes


def arm_blocked_nodes(sim, q_branch: np.ndarray, resolution: float = RESOLUTION) -> np.ndarray:
    """Mask of the grid's nodes the arm cannot hold the TCP at, tool down, on the IK branch
    of `q_branch`: out of reach, or a link or the claw within `ARM_MARGIN` of the beam or the
    humanoid (a carried spool is left out: the TCP's grid keeps it clear).

    The TCP's grid alone leads the way over a tall stack near B, and the upper arm then
    passes through the beam (benchmarks/geodesic_reward.py, the transfer). The fixtures do
    not move, so this mask holds for every layout of a cell; `sim`'s arm is put back after.
    """
    nodes = grid_nodes(resolution)
    flat = nodes.reshape(-1, 3)
    rotation = np.broadcast_to(kin.tool_down_rotation(0.0), (len(flat), 3, 3))
    solutions = kin.ik_all(flat, rotation)
    branch = kin.ik_branch(q_branch)
    q = kin.wrap_to_limits(solutions.q[:, branch], q_branch)
    reachable = solutions.valid[:, branch] & np.isfinite(q).all(-1)
    others = tuple(sorted(set(sim.static_labels()) - set(ARM_FIXTURES)))
    saved = sim.qpos_arm()
    blocked = ~reachable
    for i in np.flatnonzero(reachable):
        sim.set_arm(q[i])
        blocked[i] = sim.min_distance(ARM_MARGIN, others, carried=False).distance < ARM_MARGIN
    sim.set_arm(saved)
    return blocked.reshape(nodes.shape[:-1])


@dataclass(frozen=True)
class Clearance:
    """How far from a solid's faces the TCP must stay (m)."""

    side: float = SIDE_MARGIN
    top: float = TOP_MARGIN

    @classmethod
    def carrying(cls, layout: Layout) -> Clearance:
        """The carried spool hangs below the TCP and reaches out by its radius."""
        s = layout.spec
        return cls(SIDE_MARGIN + s.spool_radius, TOP_MARGIN + s.spool_height - s.grasp_depth)


def _floor_to(box: Box) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.array(box.lo, float), np.array(box.hi, float)
    lo[2] = -1.0
    return lo, hi


def blocked_nodes(nodes: np.ndarray, layout: Layout, clearance: Clearance) -> np.ndarray:
    """Mask of the grid `nodes` (..., 3) inside a solid of `layout` grown by `clearance`."""
    s = layout.spec
    side, top = clearance.side, clearance.top
    blocked = np.zeros(nodes.shape[:-1], bool)
    boxes = [_floor_to(b) for b in fixture_boxes(s)]
    for lo, hi in boxes:
        inside = (nodes > lo - side) & (nodes < hi + np.array([side, side, top]))
        blocked |= inside.all(-1)
    if layout.n_obstacles:
        centres, half, yaw = obstacle_boxes(layout)
        for c, h, a in zip(centres, half, yaw, strict=True):
            d = nodes - c
            cs, sn = np.cos(a), np.sin(a)
            u, v = cs * d[..., 0] + sn * d[..., 1], -sn * d[..., 0] + cs * d[..., 1]
            under = nodes[..., 2] < c[2] + h[2] + top
            blocked |= (np.abs(u) < h[0] + side) & (np.abs(v) < h[1] + side) & under
    return blocked


def solid_mask(
    layout: Layout,
    clearance: Clearance | None = None,
    resolution: float = RESOLUTION,
    arm_blocked: np.ndarray | None = None,
) -> np.ndarray:
    """The grid's nodes a field of ``layout`` may not pass: inside a solid grown by
    ``clearance``, or where the arm cannot hold the TCP (``arm_blocked``)."""
    blocked = blocked_nodes(grid_nodes(resolution), layout, clearance or Clearance())
    if arm_blocked is not None:
        blocked |= arm_blocked
    return blocked


def fields_towards(
    layout: Layout,
    goals: Sequence[np.ndarray],
    clearance: Clearance | None = None,
    arm_blocked: np.ndarray | None = None,
) -> list[GeodesicField]:
    """One field per goal on one layout; the solids are found once for all of them (they
    were half of a cluttered reset's fields)."""
    blocked = solid_mask(layout, clearance, RESOLUTION, arm_blocked)
    holes = HoleFill()
    return [GeodesicField(layout, goal, clearance, blocked=blocked, holes=holes) for goal in goals]


class HoleFill:
    """The way out of the nodes a field's front does not reach (solids, closed pockets): to
    the nearest reached node, found by one Euclidean distance transform per distinct mask.
    The fields of one layout almost always share the mask (the solids, and the same pockets
    whatever the goal), so their transform is found once."""

    def __init__(self) -> None:
        self._found: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def __call__(self, unknown: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        """(gap, index): `ndimage.distance_transform_edt` of `unknown`, with its indices."""
        for mask, gap, index in self._found:
            if np.array_equal(mask, unknown):
                return gap, index
        gap, index = ndimage.distance_transform_edt(
            unknown, sampling=resolution, return_indices=True
        )
        self._found.append((unknown.copy(), gap, index))
        return gap, index


class GeodesicField:
    """The way-round excess (m) of every point of the workspace towards one goal."""

    def __init__(
        self,
        layout: Layout,
        goal: np.ndarray,
        clearance: Clearance | None = None,
        resolution: float = RESOLUTION,
        arm_blocked: np.ndarray | None = None,
        *,
        blocked: np.ndarray | None = None,
        holes: HoleFill | None = None,
    ):
        """``blocked``: the grid's mask of solids for this layout and clearance, arm
        included, when the caller has it already (`fields_towards`); else it is found here.
        ``holes``: a `HoleFill` shared with the layout's other fields."""
        import skfmm

        self.goal = np.asarray(goal, dtype=float)
        self.resolution = float(resolution)
        nodes = grid_nodes(resolution)
        shape = nodes.shape[:-1]
        straight = np.linalg.norm(nodes - self.goal, axis=-1)
        if blocked is None:
            blocked = solid_mask(layout, clearance, resolution, arm_blocked)
        goal_node = tuple(
            np.clip(np.rint((self.goal - GRID_LO) / resolution), 0, np.array(shape) - 1).astype(int)
        )
        # A goal inside a solid (a corner of a route blind to the obstacles) is reached, the
        # way round, at the nearest free node: the field never leads into the solid.
        self.walled_in = bool(blocked[goal_node])
        """The goal lies inside a grown solid; `target` is the nearest free node beside it."""
        if self.walled_in:
            free = np.argwhere(~blocked)
            if free.size == 0:
                raise ValueError("every node of the workspace is inside a solid")
            nearest = free[np.argmin(np.linalg.norm(nodes[tuple(free.T)] - self.goal, axis=-1))]
            self.target = nodes[tuple(nearest)].copy()
        else:
            self.target = self.goal.copy()
        to_target = np.linalg.norm(nodes - self.target, axis=-1)
        seed = 1.5 * resolution
        try:
            travel = skfmm.distance(np.ma.MaskedArray(to_target - seed, blocked), dx=resolution)
        except ValueError:  # a free pocket too small to march from: the straight distance
            travel = np.ma.MaskedArray(to_target - seed, blocked)
        around = (
            np.ma.filled(travel, np.nan) + seed + float(np.linalg.norm(self.target - self.goal))
        )
        unknown = ~np.isfinite(around)  # solids, and free pockets the front cannot reach
        if unknown.any():  # their way out: to the nearest known node, then on from there
            gap, index = (holes or HoleFill())(unknown, resolution)
            around = around[tuple(index)] + gap
        self._excess = np.maximum(around - straight, 0.0)

    def excess(self, point: np.ndarray) -> float:
        """Way round minus straight distance (m) from `point` to the goal, >= 0; trilinear
        between the grid's nodes, the nearest face's value outside the grid."""
        index = (np.asarray(point, dtype=float) - GRID_LO) / self.resolution
        value = ndimage.map_coordinates(self._excess, index[:, None], order=1, mode="nearest")
        return float(value[0])

    def distance(self, point: np.ndarray) -> float:
        """The way round (m): the straight distance plus `excess`."""
        point = np.asarray(point, dtype=float)
        return float(np.linalg.norm(point - self.goal)) + self.excess(point)
