"""Dimensions of the textile work cell and seeded sampling of task layouts (pure NumPy).

This module is the single source of truth for the numbers of the cell (Zhao et al. 2024,
Section 4 and Fig. 8). The MJCF files under ``assets/`` repeat them, and
``tests/envs/test_simulation.py`` checks that the compiled model matches this module.

World frame
    Floor at z = 0, +z up. The UR5 base (DH frame 0) sits at ``ARM_BASE`` on a pedestal,
    with identity rotation. The table with the spool and the box obstacles is on the arm's
    right (-y), the placement platform on its left (+y), the beam between pedestal and table.

Final numbers (m)
    =====================  ==================================================================
    arm base               (0, 0, 0.80) on a pedestal of radius 0.10
    table                  x [-0.50, 1.00], y [-1.20, -0.25], top z = 0.75 (0.04 thick)
    Region 1 (spool)       x [0.15, 0.45], y [-0.60, -0.42] (spool centre)
    spool                  diameter 0.20, height 0.20, core diameter 0.06, 1 kg
    obstacles              boxes 0.32 x 0.22 x 0.12 on the table, up to 10
    platform               x [-0.10, 0.50], y [0.35, 0.85], top z = 0.60
    Region 2 (placement)   x [0.10, 0.35], y [0.48, 0.66] (spool centre)
    beam                   x [-0.68, 1.18], y [-0.23, -0.17], z [0.97, 1.07], between the
                           pedestal and the table; posts at the ends, x [-0.68, -0.60] and
                           [1.10, 1.18], from the floor
    humanoid               1.75 m tall, standing at (-0.85, -0.75), facing +x
    start A                TCP (0.40, 0.20, 1.05), tool down; sampled within +-0.03 m in x
                           and y, +-0.02 m in z
    =====================  ==================================================================

    The table is larger than a first sketch of 1.1 x 0.8 m: ten 0.32 x 0.22 m boxes, the
    spool's keep-out and the margins do not fit on that (random placement jams at about
    four boxes there; on 1.5 x 0.95 m scattering places seven and packing ten).

Grasp geometry
    The tool points down at A, B and C: tool z = world -z, tool x = world +x (``TOOL_DOWN``).
    The claw's fingertips end at the TCP. Grasped, the claws reach ``grasp_depth`` = 0.10 m
    into the core, i.e. the TCP sits on the spool axis 0.10 m below the spool top: at the
    spool's centre. Hence
      * B (pre-grasp): TCP on the spool axis, ``pregrasp_height`` = 0.10 m above the spool
        top: z = 0.75 + 0.20 + 0.10 = 1.05;
      * grasp: TCP at the spool centre, z = 0.85 (a vertical descent of 0.20 m from B);
      * C (pre-placement): TCP where a carried spool's centre is when the spool hovers
        ``place_clearance`` = 0.03 m above the platform: z = 0.60 + 0.10 + 0.03 = 0.73.
        Like B, C is a pose above the contact, not at it: the success ball (10 mm) and a
        full 2 cm TCP step past it stay clear of the platform. At 0.01 m (sessions 1-5) the
        ball touched the collision: learners descending onto C collided in a quarter of
        their held-out episodes, 10-20 mm from C (benchmarks/RESULTS.md); the placement
        skill now lowers the spool the extra 2 cm.

Why the beam is where it is
    The straight TCP line A -> B must hit the beam, yet B and the whole vertical descent
    from B to the grasp must leave every link clear of it. At the grasp the wrist is only
    0.23 m above the TCP (z = 1.08), about the height of the A -> B line (1.05), so the beam
    cannot sit where the wrist goes down. It sits instead between the pedestal and the table
    (y [-0.23, -0.17]), under the arch that the upper arm and forearm form when the arm
    reaches over it; there the line A -> B, with A and B both near z = 1.05, crosses the
    beam's y slab at z in [1.03, 1.07], inside the beam. An IK sweep over Region 1 leaves
    the links >= 0.02 m from the beam at B and along the descent, most of Region 1 by
    0.04-0.08 m (the tests check B, the grasp and C on sampled layouts). Region 1 was trimmed
    from y [-0.62, -0.40] to [-0.60, -0.42] for this clearance. The detour lifts the TCP
    over the beam (z > 1.07), crosses, and descends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "ARM_BASE",
    "BEAM",
    "BEAM_POSTS",
    "CELL",
    "CELLS",
    "CLUTTERED",
    "MAX_OBSTACLES",
    "OBSTACLE_SIZE",
    "PLATFORM",
    "REGION_1",
    "REGION_2",
    "TABLE_TOP",
    "TOOL_DOWN",
    "TOOL_LENGTH",
    "Box",
    "CellSpec",
    "Layout",
    "Pose",
    "Rect",
    "draw_targets",
    "fixture_boxes",
    "obstacle_boxes",
    "obstacle_corners",
    "points_in_obstacles",
    "points_in_solids",
    "rectangles_overlap",
    "sample_layout",
]

#: Most box obstacles the MJCF allocates (bodies ``obstacle_0`` ... ``obstacle_9``).
MAX_OBSTACLES = 10
#: Position of the arm's base frame (UR5 DH frame 0) in the world (m); identity rotation.
ARM_BASE = (0.0, 0.0, 0.80)
#: Distance of the TCP from the flange along the flange's +z axis (m).
TOOL_LENGTH = 0.15
#: Tool-down TCP rotation (columns: tool x = world +x, tool y = world -y, tool z = world -z).
TOOL_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
TOOL_DOWN.setflags(write=False)
#: Full extents of one box obstacle (m): length (local x), width (local y), height.
OBSTACLE_SIZE = (0.32, 0.22, 0.12)


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in the world frame, given by its lower and upper corners (m)."""

    lo: tuple[float, float, float]
    """Lower corner (x, y, z)."""
    hi: tuple[float, float, float]
    """Upper corner (x, y, z)."""

    @property
    def center(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.lo) + np.asarray(self.hi))

    @property
    def half_size(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.hi) - np.asarray(self.lo))


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle in the world's x-y plane (m)."""

    lo: tuple[float, float]
    """Lower corner (x, y)."""
    hi: tuple[float, float]
    """Upper corner (x, y)."""

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One point drawn uniformly from the rectangle, shape (2,)."""
        return rng.uniform(self.lo, self.hi)

    def contains(self, xy: np.ndarray) -> np.ndarray | bool:
        xy = np.asarray(xy)
        return np.all((xy >= self.lo) & (xy <= self.hi), axis=-1)


#: The table top slab (m); the legs stand under its corners.
TABLE_TOP = Box((-0.50, -1.20, 0.71), (1.00, -0.25, 0.75))
#: Region 1, where the spool centre is sampled (on the table).
REGION_1 = Rect((0.15, -0.60), (0.45, -0.42))
#: The placement platform, a solid block standing on the floor.
PLATFORM = Box((-0.10, 0.35, 0.0), (0.50, 0.85, 0.60))
#: Region 2, where the placement spool centre (C) is sampled (on the platform).
REGION_2 = Rect((0.10, 0.48), (0.35, 0.66))
#: The horizontal beam above the table's inner edge.
BEAM = Box((-0.68, -0.23, 0.97), (1.18, -0.17, 1.07))
#: The two posts holding the beam, outside the table's x range.
BEAM_POSTS = (
    Box((-0.68, -0.23, 0.0), (-0.60, -0.17, 0.97)),
    Box((1.10, -0.23, 0.0), (1.18, -0.17, 0.97)),
)


@dataclass(frozen=True)
class CellSpec:
    """Every dimension of the work cell and every parameter of layout sampling (m, rad)."""

    arm_base: tuple[float, float, float] = ARM_BASE
    """UR5 base (DH frame 0) position in the world."""
    pedestal_radius: float = 0.10
    """Radius of the cylindrical pedestal under the arm (floor to ``arm_base`` z)."""
    tool_length: float = TOOL_LENGTH
    """TCP offset from the flange along the flange +z axis."""
    table_top: Box = TABLE_TOP
    """Table top slab."""
    region_1: Rect = REGION_1
    """Spool-centre sampling area on the table."""
    spool_radius: float = 0.10
    """Outer radius of the yarn spool."""
    spool_height: float = 0.20
    """Height of the yarn spool."""
    spool_core_radius: float = 0.03
    """Inner radius of the spool's hollow core (the claws go in here)."""
    spool_mass: float = 1.0
    """Mass of the yarn spool (kg)."""
    grasp_depth: float = 0.10
    """How far the claws reach into the core when grasped: TCP this far below the spool top."""
    pregrasp_height: float = 0.10
    """Height of the TCP above the spool top at the pre-grasp pose B."""
    obstacle_size: tuple[float, float, float] = OBSTACLE_SIZE
    """Full extents of a box obstacle (length, width, height)."""
    platform: Box = PLATFORM
    """Placement platform (Region 2 lies on its top)."""
    region_2: Rect = REGION_2
    """Placement-centre sampling area on the platform."""
    place_clearance: float = 0.03
    """Gap between a carried spool's bottom and the platform top at the placement pose C
    (larger than the 10 mm success radius plus one TCP step: C is a pre-placement pose)."""
    beam: Box = BEAM
    """Horizontal beam that blocks the straight path from A to B."""
    beam_posts: tuple[Box, Box] = BEAM_POSTS
    """Posts at the ends of the beam."""
    humanoid_xy: tuple[float, float] = (-0.85, -0.75)
    """Where the humanoid figure stands (it faces +x, towards the table's end)."""
    humanoid_height: float = 1.75
    """Height of the humanoid figure."""
    start_tcp: tuple[float, float, float] = (0.40, 0.20, 1.05)
    """Nominal start point A of the TCP (tool down)."""
    start_jitter: tuple[float, float, float] = (0.03, 0.03, 0.02)
    """Half-widths (x, y, z) of the uniform box from which the start TCP is drawn around A
    (z is kept within 0.02 m so that the straight line A -> B stays inside the beam's z
    range)."""
    table_margin: float = 0.02
    """Least distance of an obstacle's footprint from the table's edges."""
    obstacle_clearance: float = 0.02
    """Least gap between two obstacle footprints (along a separating axis)."""
    spool_keepout: float = 0.13
    """No obstacle footprint comes closer than this to the spool axis (0.03 m of free
    table around the spool; the obstacles' tops, z = 0.87, are 0.13 m below the flange at
    the grasp, so the descent needs no more)."""
    pedestal_keepout: float = 0.30
    """No obstacle footprint comes closer than this to the pedestal's axis."""
    candidates_per_obstacle: int = 1000
    """Random poses tried (in one batch) for one obstacle before the attempt is abandoned."""
    scatter_attempts: int = 8
    """Attempts at scattered placement (uniform position and yaw) before packing."""
    packed_attempts: int = 8
    """Attempts at packed placement (near-axis-aligned boxes pushed towards a corner)
    before the layout counts as impossible."""
    packed_yaw_jitter: float = 0.1
    """Half-width of the uniform yaw jitter of packed boxes (rad)."""
    name: str = "paper"
    """Which cell this is: "paper" (the boxes lie below every path) or "cluttered"
    (`cfrs.envs.clutter`: stacks that stand in the way)."""

    @property
    def table_z(self) -> float:
        """Height of the table top."""
        return float(self.table_top.hi[2])

    @property
    def platform_z(self) -> float:
        """Height of the platform top."""
        return float(self.platform.hi[2])


#: The cell as built in ``assets/cell.xml``.
CELL = CellSpec()
#: The cluttered cell (`cfrs.envs.clutter`): the same fixtures and regions, with the
#: placement platform grown towards the arm and along x so that stacks fit beside C and
#: under the paths to and from it (`Simulation` resizes the platform geom to it).
CLUTTERED = CellSpec(name="cluttered", platform=Box((-0.20, 0.30, 0.0), (0.75, 0.95, 0.60)))
#: The cells by name (`TextileCellEnv(cell=...)`).
CELLS: dict[str, CellSpec] = {"paper": CELL, "cluttered": CLUTTERED}


class Pose(NamedTuple):
    """A TCP pose in the world frame."""

    pos: np.ndarray
    """Position (3,), m."""
    rot: np.ndarray
    """Rotation matrix (3, 3) whose columns are the tool axes."""

    def matrix(self) -> np.ndarray:
        """The pose as a 4 x 4 homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = self.rot
        T[:3, 3] = self.pos
        return T


@dataclass(frozen=True, eq=False)
class Layout:
    """One sampled task layout. Arrays are read-only."""

    spool_xy: np.ndarray
    """Spool centre on the table, in Region 1, shape (2,)."""
    place_xy: np.ndarray
    """Placement spool centre on the platform, in Region 2, shape (2,)."""
    start_tcp: np.ndarray
    """Start TCP position near A, shape (3,)."""
    obstacles: np.ndarray
    """Box obstacle poses, rows (x, y, yaw) of the footprint's centre, shape (n_obstacles, 3)."""
    spec: CellSpec = CELL
    """The cell these positions belong to."""
    obstacle_sizes: np.ndarray | None = None
    """Full extents (length, width, height) of each obstacle, shape (n_obstacles, 3); None:
    every one is the paper's box (`CellSpec.obstacle_size`). A stack of k boxes is one box k
    times as high."""
    obstacle_bottoms: np.ndarray | None = None
    """Height of each obstacle's underside (what it stands on), shape (n_obstacles,); None:
    the table top."""

    def __post_init__(self) -> None:
        n = self.n_obstacles
        sizes, bottoms = self.obstacle_sizes, self.obstacle_bottoms
        if sizes is None:
            sizes = np.tile(self.spec.obstacle_size, (n, 1))
        if bottoms is None:
            bottoms = np.full(n, self.spec.table_z)
        object.__setattr__(self, "obstacle_sizes", _frozen(np.reshape(sizes, (-1, 3))))
        object.__setattr__(self, "obstacle_bottoms", _frozen(np.ravel(bottoms)))
        if self.obstacle_sizes.shape != (n, 3) or self.obstacle_bottoms.shape != (n,):
            raise ValueError(
                f"a layout of {n} obstacles needs sizes of shape ({n}, 3) and bottoms of shape "
                f"({n},), got {self.obstacle_sizes.shape} and {self.obstacle_bottoms.shape}"
            )

    @property
    def n_obstacles(self) -> int:
        return int(self.obstacles.shape[0])

    def as_dict(self) -> dict[str, list]:
        """Its arrays as (nested) lists of floats, for a JSON record: JSON writes a float by
        repr, which reads back to the same float64. The spec is the reader's to supply."""
        return {
            "spool_xy": self.spool_xy.tolist(),
            "place_xy": self.place_xy.tolist(),
            "start_tcp": self.start_tcp.tolist(),
            "obstacles": self.obstacles.tolist(),
            "obstacle_sizes": self.obstacle_sizes.tolist(),
            "obstacle_bottoms": self.obstacle_bottoms.tolist(),
        }

    def without_obstacles(self) -> Layout:
        """The same targets and start with no obstacles: what a controller knows of the
        scene without sensing (the fixtures, A, B and C)."""
        empty = np.zeros((0, 3))
        return Layout(self.spool_xy, self.place_xy, self.start_tcp, _frozen(empty), self.spec)

    def with_obstacles(self, keep: np.ndarray) -> Layout:
        """The same targets and start with only the obstacles where the boolean mask
        `keep` (one per obstacle) is true."""
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (self.n_obstacles,):
            raise ValueError(f"keep: one flag per obstacle ({self.n_obstacles}), got {keep.shape}")
        return Layout(
            self.spool_xy,
            self.place_xy,
            self.start_tcp,
            _frozen(self.obstacles[keep]),
            self.spec,
            _frozen(self.obstacle_sizes[keep]),
            _frozen(self.obstacle_bottoms[keep]),
        )

    def obstacle_centers(self) -> np.ndarray:
        """World centre of each obstacle box, shape (n_obstacles, 3)."""
        z = self.obstacle_bottoms + 0.5 * self.obstacle_sizes[:, 2]
        return np.column_stack([self.obstacles[:, :2], z])

    @property
    def spool_center(self) -> np.ndarray:
        """Centre of the spool standing on the table, shape (3,)."""
        return np.array([*self.spool_xy, self.spec.table_z + 0.5 * self.spec.spool_height])

    def start_pose(self) -> Pose:
        """A: the start TCP pose, tool down."""
        return Pose(self.start_tcp.copy(), TOOL_DOWN.copy())

    def pregrasp_pose(self) -> Pose:
        """B: TCP on the spool axis, ``pregrasp_height`` above the spool top, tool down."""
        s = self.spec
        z = s.table_z + s.spool_height + s.pregrasp_height
        return Pose(np.array([*self.spool_xy, z]), TOOL_DOWN.copy())

    def grasp_pose(self) -> Pose:
        """The grasp: TCP ``grasp_depth`` below the spool top on its axis, tool down."""
        s = self.spec
        z = s.table_z + s.spool_height - s.grasp_depth
        return Pose(np.array([*self.spool_xy, z]), TOOL_DOWN.copy())

    def place_pose(self) -> Pose:
        """C: where the TCP is when the carried spool hovers ``place_clearance`` above the
        platform, centred on ``place_xy``, tool down."""
        s = self.spec
        z = s.platform_z + s.place_clearance + s.spool_height - s.grasp_depth
        return Pose(np.array([*self.place_xy, z]), TOOL_DOWN.copy())


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def obstacle_boxes(layout: Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres (n, 3), half extents (n, 3), yaws (n,)) of the layout's obstacle boxes: the
    geometry the MJCF is given at reset, for the observation and for point tests."""
    return layout.obstacle_centers(), 0.5 * layout.obstacle_sizes, layout.obstacles[:, 2].copy()


def points_in_obstacles(layout: Layout, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Mask (k, n) of which points (k, 3) lie inside which obstacle box grown by ``margin``."""
    centres, half, yaw = obstacle_boxes(layout)
    d = np.asarray(points, dtype=float)[:, None, :] - centres[None]
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], -1)
    return np.all(np.abs(local) < half[None] + margin, axis=-1)


def fixture_boxes(spec: CellSpec) -> tuple[Box, ...]:
    """The cell's fixed solids: the beam, its posts, the table top and the platform."""
    return (spec.beam, *spec.beam_posts, spec.table_top, spec.platform)


def points_in_solids(layout: Layout, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Mask (k,) of which points (k, 3) lie inside a solid of the cell grown by ``margin``:
    a fixture (`fixture_boxes`) or an obstacle box (`points_in_obstacles`)."""
    points = np.asarray(points, dtype=float)
    inside = np.zeros(len(points), dtype=bool)
    for box in fixture_boxes(layout.spec):
        lo, hi = np.asarray(box.lo) - margin, np.asarray(box.hi) + margin
        inside |= np.all((points > lo) & (points < hi), axis=-1)
    if layout.n_obstacles:
        inside |= points_in_obstacles(layout, points, margin).any(axis=-1)
    return inside


# ---------------------------------------------------------------------------------------------
# Planar geometry of the obstacle footprints
# ---------------------------------------------------------------------------------------------


def _axes(yaw: np.ndarray) -> np.ndarray:
    """Unit x and y axes of rectangles with the given yaws, shape (..., 2, 2) (axis, xy)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


def obstacle_corners(poses: np.ndarray, half: tuple[float, float]) -> np.ndarray:
    """Corners of rectangles (x, y, yaw) with half extents ``half``, shape (..., 4, 2)."""
    poses = np.asarray(poses, dtype=float)
    ax = _axes(poses[..., 2])
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * np.asarray(half)
    return poses[..., None, :2] + signs @ ax


def rectangles_overlap(
    a: np.ndarray,
    b: np.ndarray,
    half: tuple[float, float] | np.ndarray,
    gap: float = 0.0,
    half_b: tuple[float, float] | np.ndarray | None = None,
) -> np.ndarray:
    """Whether rectangles ``a`` and ``b`` (rows (x, y, yaw), broadcast against each other)
    come closer than ``gap``: True unless some separating axis (an edge normal of either,
    the separating-axis theorem) shows a gap of at least ``gap`` between their projections.
    ``half`` are the half extents of ``a`` (shape (2,) or broadcast with its rows), ``half_b``
    those of ``b`` (default: ``half``). A True for ``gap > 0`` is conservative: two
    rectangles nearly ``gap`` apart corner to corner can count as too close."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ax_a, ax_b = np.broadcast_arrays(_axes(a[..., 2]), _axes(b[..., 2]))
    axes = np.concatenate([ax_a, ax_b], axis=-2)  # (..., 4, 2)
    h_a = np.asarray(half, dtype=float)
    h_b = h_a if half_b is None else np.asarray(half_b, dtype=float)
    d = b[..., None, :2] - a[..., None, :2]
    dist = np.abs(np.sum(axes * d, -1))
    r_a = np.einsum("...kj,...j->...k", np.abs(axes @ np.swapaxes(ax_a, -1, -2)), h_a)
    r_b = np.einsum("...kj,...j->...k", np.abs(axes @ np.swapaxes(ax_b, -1, -2)), h_b)
    return ~np.any(dist - r_a - r_b >= gap, axis=-1)


def _rect_point_distance(poses: np.ndarray, half: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance from the point ``xy`` to each rectangle (0 inside), shape (...)."""
    ax = _axes(poses[..., 2])
    local = np.einsum("...ij,...j->...i", ax, np.asarray(xy) - poses[..., :2])
    return np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=-1)


# ---------------------------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------------------------


def _obstacle_candidates_ok(
    cand: np.ndarray, placed: np.ndarray, spool_xy: np.ndarray, spec: CellSpec
) -> np.ndarray:
    """Mask of the candidate poses (k, 3) that satisfy every placement rule."""
    half = np.asarray(spec.obstacle_size[:2]) / 2
    corners = obstacle_corners(cand, half)  # (k, 4, 2)
    lo = np.asarray(spec.table_top.lo[:2]) + spec.table_margin
    hi = np.asarray(spec.table_top.hi[:2]) - spec.table_margin
    ok = np.all((corners >= lo) & (corners <= hi), axis=(-1, -2))
    ok &= _rect_point_distance(cand, half, spool_xy) >= spec.spool_keepout
    ok &= _rect_point_distance(cand, half, np.asarray(spec.arm_base[:2])) >= spec.pedestal_keepout
    if len(placed):
        clash = rectangles_overlap(cand[:, None], placed[None], half, spec.obstacle_clearance)
        ok &= ~np.any(clash, axis=1)
    return ok


def _place_obstacles(
    rng: np.random.Generator, n: int, spool_xy: np.ndarray, spec: CellSpec, packed: bool
) -> np.ndarray | None:
    """One attempt at placing ``n`` obstacles one after another; None when one does not fit.

    ``packed=False`` (scattered): position uniform over the table, yaw uniform in [0, pi),
    the first pose that satisfies the rules is kept. ``packed=True``: yaw 0 or pi/2 (plus a
    little jitter), and of the admissible poses the one furthest towards a randomly chosen
    table corner is kept, which packs ten boxes where scattering jams at about seven.
    """
    lo, hi = np.asarray(spec.table_top.lo[:2]), np.asarray(spec.table_top.hi[:2])
    k = spec.candidates_per_obstacle
    if packed:
        corner = rng.choice([-1.0, 1.0], size=2)
        corner[0] *= rng.uniform(0.2, 1.0)  # pack mainly along y, tie-break along x
    placed = np.empty((0, 3))
    for _ in range(n):
        if packed:
            yaw = rng.integers(0, 2, size=k) * (math.pi / 2)
            yaw += rng.uniform(-spec.packed_yaw_jitter, spec.packed_yaw_jitter, size=k)
        else:
            yaw = rng.uniform(0.0, math.pi, size=k)
        cand = np.column_stack([rng.uniform(lo, hi, size=(k, 2)), yaw])
        ok = np.flatnonzero(_obstacle_candidates_ok(cand, placed, spool_xy, spec))
        if ok.size == 0:
            return None
        best = ok[np.argmin(cand[ok, :2] @ corner)] if packed else ok[0]
        placed = np.vstack([placed, cand[best]])
    return placed


def draw_targets(
    rng: np.random.Generator, spec: CellSpec = CELL
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(spool centre, placement centre, start TCP) of a layout, drawn in that order: uniform
    in Region 1, Region 2 and within ``start_jitter`` of A (every cell draws them alike)."""
    spool_xy = spec.region_1.sample(rng)
    place_xy = spec.region_2.sample(rng)
    jitter = np.asarray(spec.start_jitter)
    return spool_xy, place_xy, np.asarray(spec.start_tcp) + rng.uniform(-jitter, jitter)


def sample_layout(rng: np.random.Generator, n_obstacles: int, spec: CellSpec = CELL) -> Layout:
    """Draw a task layout: spool centre (uniform in Region 1), placement centre (uniform in
    Region 2), start TCP (uniform within ``start_jitter`` of A per axis) and ``n_obstacles``
    box poses (x, y, yaw) on the table.

    Obstacles are placed one after another by rejection sampling: a pose is admissible when
    the footprint lies on the table ``table_margin`` inside its edges, stays
    ``spool_keepout`` from the spool axis and ``pedestal_keepout`` from the pedestal axis,
    and is separated from every placed footprint by ``obstacle_clearance`` (separating-axis
    test). Up to ``scatter_attempts`` attempts scatter the boxes (uniform position and yaw);
    if all of them jam (the rule for about seven boxes and more), up to ``packed_attempts``
    attempts pack near-axis-aligned boxes towards a random table corner. The same
    generator state gives the same layout.

    Raises:
        ValueError: ``n_obstacles`` is outside 0..``MAX_OBSTACLES``, or no layout was found
            within the tries allowed (an impossible layout).
    """
    if not isinstance(n_obstacles, int | np.integer) or not 0 <= n_obstacles <= MAX_OBSTACLES:
        raise ValueError(
            f"n_obstacles must be an integer in 0..{MAX_OBSTACLES}, got {n_obstacles!r}"
        )
    spool_xy, place_xy, start = draw_targets(rng, spec)
    for attempt in range(spec.scatter_attempts + spec.packed_attempts):
        packed = attempt >= spec.scatter_attempts
        obstacles = _place_obstacles(rng, int(n_obstacles), spool_xy, spec, packed)
        if obstacles is not None:
            return Layout(
                _frozen(spool_xy), _frozen(place_xy), _frozen(start), _frozen(obstacles), spec
            )
    raise ValueError(
        f"impossible layout: could not place n_obstacles={n_obstacles} boxes "
        f"{spec.obstacle_size[0]} x {spec.obstacle_size[1]} m on the table after "
        f"{spec.scatter_attempts} scattered and {spec.packed_attempts} packed attempts of "
        f"{spec.candidates_per_obstacle} poses per box "
        f"(clearance {spec.obstacle_clearance} m, spool keep-out {spec.spool_keepout} m)"
    )
