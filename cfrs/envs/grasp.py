"""The claw and the spool's core: the claw's actuator targets and the grasp test.

Plain arithmetic on poses (no MuJoCo): `Simulation.grasp_check` passes the TCP and spool
poses it reads from the physics, and welds the spool only when `claws_in_core` says so.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cfrs.envs.layout import CellSpec

#: Claw actuator targets (radial finger travel, m).
CLAW_CLOSED = 0.0
CLAW_OPEN = 0.0115


class GraspResult(NamedTuple):
    """Outcome of ``attach_spool`` / ``release_spool``."""

    ok: bool
    reason: str
    """Why it failed ('' on success)."""


def claws_in_core(
    spec: CellSpec,
    tcp: np.ndarray,
    R: np.ndarray,
    c: np.ndarray,
    Rs: np.ndarray,
    max_tilt_deg: float = 10.0,
) -> GraspResult:
    """Whether the claws are inside the spool's core: the TCP (``tcp``, tool rotation ``R``)
    within the core radius of the spool axis (spool centre ``c``, rotation ``Rs``), between
    the spool's bottom and top, and the tool axis within ``max_tilt_deg`` of the spool axis
    (pointing into the spool from its top)."""
    s = spec
    axis = Rs[:, 2]
    rel = tcp - c
    h = float(rel @ axis)
    radial = float(np.linalg.norm(rel - h * axis))
    tilt = math.degrees(math.acos(np.clip(-R[:, 2] @ axis, -1.0, 1.0)))
    if radial > s.spool_core_radius:
        return GraspResult(
            False,
            f"TCP is {radial:.4f} m from the spool axis (core radius {s.spool_core_radius} m)",
        )
    if h > 0.5 * s.spool_height:
        return GraspResult(False, f"TCP is {h - 0.5 * s.spool_height:.4f} m above the spool top")
    if h < -0.5 * s.spool_height:
        return GraspResult(False, "TCP is below the spool bottom")
    if tilt > max_tilt_deg:
        return GraspResult(
            False, f"tool axis is {tilt:.1f} deg from the spool axis (max {max_tilt_deg})"
        )
    return GraspResult(True, "")
