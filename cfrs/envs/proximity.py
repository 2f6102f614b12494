"""The NumPy side of `Simulation`'s distance and contact queries (no MuJoCo here).

`cfrs.envs.simulation` reads the model and the state from MuJoCo and asks MuJoCo for exact
distances and contacts; what it decides with plain arrays lives here: the result types, the
bounding volumes that order the distance pairs, which contacts count, and the nearest pair's
report.

Distances (``Simulation.min_distance``)
    From arm + claw (+ the spool's contact hull while attached) to the active obstacles and
    the static cell. Left out: the free spool (the grasp target, not an obstacle), the mount,
    and the shoulder link (a cylinder about the pan axis, at a fixed distance from
    everything). Exact distances come from ``mj_geomDistance``. A NumPy lower bound per pair
    (the arm geom's bounding sphere against the other geom's oriented bounding box, one
    matrix product for all pairs: `sphere_box_lower_bounds`) orders the pairs, which are
    evaluated in that order until the bound exceeds the best distance so far (branch and
    bound: the result is the exact minimum over all pairs, capped at ``cutoff``); typically
    2-6 exact evaluations.

Contacts (``Simulation.collisions``, `ContactRules`)
    A contact counts when it involves an arm or claw geom (or the attached spool) and
    penetrates (``dist < 0``). Adjacent links and the fingers among themselves are excluded in
    the MJCF; contacts between the claw and the attached spool are not counted. Self-contacts
    between non-adjacent links count.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = [
    "CollisionReport",
    "ContactRules",
    "OrientedBoxes",
    "Proximity",
    "bounding_box_half_sizes",
    "nearest_pair",
    "nothing_near",
    "oriented_boxes",
    "sphere_box_lower_bounds",
]


class Proximity(NamedTuple):
    """Nearest approach of the arm (+ claw, + carried spool) to the rest of the cell."""

    distance: float
    """Signed distance (m; negative when penetrating), capped at the cutoff."""
    object: str
    """What is nearest: 'obstacle_3', 'beam', 'table', 'platform', 'humanoid', 'floor';
    '' when nothing is within the cutoff."""
    arm_geom: str
    """Name of the arm-side geom of the nearest pair ('' when none)."""
    env_geom: str
    """Name of the other geom of the nearest pair ('' when none)."""
    direction: np.ndarray
    """Unit vector from the arm point towards the object point: moving the arm point along
    it decreases the signed distance fastest (when penetrating, the opposite of the way
    out). Zeros when nothing is within the cutoff or the two points coincide."""
    arm_point: np.ndarray
    """Nearest point on the arm side (nan when none)."""
    object_point: np.ndarray
    """Nearest point on the object (nan when none)."""


class CollisionReport(NamedTuple):
    """Penetrating contacts of the arm, claw or carried spool."""

    in_collision: bool
    pairs: tuple[tuple[str, str], ...]
    """Geom-name pairs, the arm-side geom first."""


# ---- distances ------------------------------------------------------------------------------


def bounding_box_half_sizes(
    shapes: Sequence[str], size: np.ndarray, rbound: np.ndarray
) -> np.ndarray:
    """Half sizes (ngeom, 3) of each geom's bounding box in its own frame.

    Args:
        shapes: each geom's shape, "box", "capsule", "cylinder", "plane" or another.
        size: (ngeom, 3) MuJoCo geom sizes.
        rbound: (ngeom,) bounding-sphere radii (what other shapes are bounded by).

    Planes are a slab 1 m thick under the surface, 2 km wide.
    """
    half = np.empty((len(shapes), 3))
    for g, shape in enumerate(shapes):
        a, b, c = size[g]
        if shape == "box":
            half[g] = (a, b, c)
        elif shape == "capsule":
            half[g] = (a, a, b + a)
        elif shape == "cylinder":
            half[g] = (a, a, b)
        elif shape == "plane":
            half[g] = (1e3, 1e3, 0.5)
        else:
            r = rbound[g]
            half[g] = (r, r, r)
    return half


class OrientedBoxes(NamedTuple):
    """World boxes arranged so that one matrix product takes points into every box frame."""

    RT: np.ndarray
    """(3, 3 n): the rows of every box's R^T, side by side."""
    offset: np.ndarray
    """(3 n,): R^T c of every box."""
    half: np.ndarray
    """(3 n,): every box's half sizes."""
    n: int
    """How many boxes."""


def oriented_boxes(
    R: np.ndarray, centres: np.ndarray, half: np.ndarray, plane: np.ndarray
) -> OrientedBoxes:
    """`OrientedBoxes` of geoms with world rotations ``R`` (n, 3, 3), centres (n, 3) and
    bounding-box half sizes (n, 3); ``plane`` (n,) marks planes, whose slab's centre lies
    under the surface."""
    c = centres.copy()
    c[plane] -= 0.5 * R[plane, :, 2]
    # local = R^T (p - c): rows of RT stacked, offsets R^T c.
    RT = np.ascontiguousarray(R.transpose(0, 2, 1).reshape(-1, 3).T)
    offset = np.einsum("bji,bj->bi", R, c).ravel()
    return OrientedBoxes(RT, offset, half.ravel(), len(R))


def sphere_box_lower_bounds(
    centres: np.ndarray, radii: np.ndarray, boxes: OrientedBoxes
) -> np.ndarray:
    """Lower bounds (n_spheres, n_boxes) of the distance of every sphere (centres (k, 3),
    radii (k,)) to every box (exact for boxes, conservative for what a box bounds)."""
    local = centres @ boxes.RT
    local -= boxes.offset
    np.abs(local, out=local)
    local -= boxes.half
    np.maximum(local, 0.0, out=local)
    local *= local
    out = local.reshape(len(centres), boxes.n, 3).sum(axis=2)
    np.sqrt(out, out=out)
    out -= radii[:, None]
    return out


def nearest_pair(
    best: float, fromto: np.ndarray, label: str, arm_geom: str, env_geom: str
) -> Proximity:
    """The `Proximity` of the nearest pair: signed distance ``best`` and ``fromto`` (6,),
    the arm point then the object point, as ``mj_geomDistance`` gives them."""
    a, b = fromto[:3], fromto[3:]
    v = b - a
    norm = math.sqrt(float(v @ v))
    direction = v / norm if norm > 1e-12 else np.zeros(3)
    if best < 0.0:
        direction = -direction  # penetrating: the arm point lies inside the object
    return Proximity(float(best), label, arm_geom, env_geom, direction, a, b)


def nothing_near(cutoff: float) -> Proximity:
    """The `Proximity` when no pair is within ``cutoff``."""
    nan = np.full(3, np.nan)
    return Proximity(float(cutoff), "", "", "", np.zeros(3), nan, nan)


# ---- contacts -------------------------------------------------------------------------------


class ContactRules:
    """Which contacts count (module docstring), as (ngeom, ngeom) symmetric tables.

    Args:
        ngeom: geoms in the model.
        robot: the arm and claw geoms.
        claw: the claw geoms.
        spool: the spool geoms.
        support: the geoms a carried spool rests on (table, platform).
        rest_tolerance: penetration (m) of a carried spool into a support that is resting
            in MuJoCo's soft contact, not a collision.
        names: every geom's name, for the report.
    """

    def __init__(
        self,
        ngeom: int,
        robot: np.ndarray,
        claw: np.ndarray,
        spool: np.ndarray,
        support: np.ndarray,
        rest_tolerance: float,
        names: Sequence[str],
    ) -> None:
        is_robot = np.zeros(ngeom, bool)
        is_robot[robot] = True
        free = np.zeros((ngeom, ngeom), bool)
        free[is_robot, :] = True
        free[:, is_robot] = True
        attached = free.copy()
        attached[spool, :] = True
        attached[:, spool] = True
        attached[np.ix_(claw, spool)] = False
        attached[np.ix_(spool, claw)] = False
        attached[np.ix_(spool, spool)] = False
        self.counts_free, self.counts_attached = free, attached
        self.robot = is_robot
        self.spool = spool
        # Penetration (m) a contact must exceed to count. A carried spool resting on the
        # surface it is lifted from or set down on sits in MuJoCo's soft contact (~0.1 mm):
        # that is not a collision; pressing it 1 mm into the table or platform is.
        self.depth_tolerance = np.zeros((ngeom, ngeom))
        self.depth_tolerance[np.ix_(spool, support)] = rest_tolerance
        self.depth_tolerance[np.ix_(support, spool)] = rest_tolerance
        self.names = tuple(names)

    def report(self, geom: np.ndarray, dist: np.ndarray, attached: bool) -> CollisionReport:
        """The counted contacts among those of geom pairs (n, 2) at signed distances (n,),
        with or without an attached spool."""
        if len(geom) == 0:
            return CollisionReport(False, ())
        counts = self.counts_attached if attached else self.counts_free
        hit = counts[geom[:, 0], geom[:, 1]] & (
            dist < -self.depth_tolerance[geom[:, 0], geom[:, 1]]
        )
        if not hit.any():
            return CollisionReport(False, ())
        carried = self.robot.copy()
        if attached:
            carried[self.spool] = True
        pairs = []
        for g1, g2 in geom[hit]:
            if not carried[g1]:
                g1, g2 = g2, g1
            pairs.append((self.names[g1], self.names[g2]))
        return CollisionReport(True, tuple(pairs))
