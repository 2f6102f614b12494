"""The paper's cost terms (Section 3.1, Eqs. 2-4) and their normalisation to [0, 1].

Raw quantities come from the environment (metres, radians, degrees); this module turns them into
the three fuzzy inputs. Each normalisation is smooth and monotone, as Section 3.1 asks of a cost:

- ``r_pos`` = min(1, log(1 + e / pos_scale) / log(1 + pos_range / pos_scale)), with
  e = e_pos + rotation_weight * e_rot (rad). Eq. 2 is the bare position error; it has no
  orientation term although the success test (Section 5) demands < 3 degrees, so we fold the
  orientation error in with a documented weight (0 reproduces Eq. 2 literally). The log scale
  keeps a gradient at every distance and resolves the last millimetres. It matters because the
  paper's layer-2 tables give VG for (r_pos <= G, r_t = VG): the reward is flat for r_pos below
  the G peak (0.25), so that peak must sit inside the 10 mm success radius. With the defaults
  (2 mm, 1.5 m) r_pos = 0.25 at 8.5 mm, 0.5 at 5.3 cm, 0.75 at 32 cm, 1 at 1.5 m.
- ``r_lim`` = 1 - exp(-sum_i exp(-(hi_i - q_i)(q_i - lo_i) / sigma^2)), Eq. 3 inside a smooth
  saturation: Eq. 3's sum lies in (0, 6] and one joint at its limit already gives 1, so the sum
  saturates at 1 - 1/e = 0.63 for one joint at a limit, 0.86 for two. Outside [lo, hi] the
  product is negative and the cost rises past that, towards 1.
- ``r_aff`` = 1 / (1 + exp((d_min - d_safe) / delta)), Eq. 4 unchanged: already in (0, 1),
  0.5 at d_min = d_safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class CostParams:
    """Parameters of the three cost terms."""

    pos_scale: float = 0.002
    """Pose error (m) below which r_pos grows linearly (the log scale's knee)."""
    pos_range: float = 1.5
    """Pose error (m) at which r_pos reaches 1."""
    rotation_weight: float = 0.1
    """Metres of position error one radian of orientation error counts as (0: Eq. 2 as printed)."""
    sigma: float = 0.5
    """Eq. 3 growth parameter (rad): the joint-range cost's boundary layer."""
    d_safe: float = 0.05
    """Eq. 4 safe distance (m)."""
    delta: float = 0.01
    """Eq. 4 growth parameter (m)."""

    def __post_init__(self) -> None:
        for name in ("pos_scale", "pos_range", "sigma", "delta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"CostParams.{name} must be a positive number, got {value}")
        for name in ("rotation_weight", "d_safe"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"CostParams.{name} must be >= 0, got {value}")

    @property
    def log_range(self) -> float:
        return math.log1p(self.pos_range / self.pos_scale)


class CostTerms(NamedTuple):
    """Raw errors and the normalised fuzzy inputs of one step (all floats)."""

    e_pos: float
    """TCP position error (m), Eq. 2."""
    e_rot: float
    """Largest absolute Euler-angle error (deg)."""
    r_pos: float
    r_lim: float
    r_aff: float
    d_min: float
    """True distance (m) from the arm (and carried spool) to the nearest other object."""
    e_pose: float
    """Pose error (m): e_pos + rotation_weight * e_rot (rad); what r_pos and URS see."""


def position_cost(e_pos: ArrayLike, e_rot_deg: ArrayLike, params: CostParams) -> np.ndarray:
    e = np.asarray(e_pos, dtype=float) + params.rotation_weight * np.deg2rad(e_rot_deg)
    return np.minimum(np.log1p(e / params.pos_scale) / params.log_range, 1.0)


def joint_range_cost(
    q: ArrayLike, low: ArrayLike, high: ArrayLike, params: CostParams
) -> np.ndarray:
    """Eq. 3 over the last axis (the joints), saturated smoothly into [0, 1)."""
    q = np.asarray(q, dtype=float)
    exponent = -(np.asarray(high) - q) * (q - np.asarray(low)) / params.sigma**2
    inner = np.exp(np.minimum(exponent, 700.0))  # far outside the range: saturate, no overflow
    return 1.0 - np.exp(-inner.sum(axis=-1))


def safety_cost(d_min: ArrayLike, params: CostParams) -> np.ndarray:
    """Eq. 4; the exponent is clipped so that far-away objects do not overflow."""
    z = np.clip((np.asarray(d_min, dtype=float) - params.d_safe) / params.delta, -700.0, 700.0)
    return 1.0 / (1.0 + np.exp(z))


def leg_position_scale(length: float, tolerance: float) -> tuple[float, float]:
    """(knee, log range) of r_pos on one leg of a phase-goal route.

    r_pos = log(1 + e / knee) / log(1 + length / knee) is 1 at the leg's start (e = length),
    0.5 at the goal's tolerance and 0 at the goal: each phase rates its own leg over the
    whole fuzzy universe. With the segment-wide scale a 10 cm leg uses only r_pos 0.27-0.59,
    and the alignment table is flat (VG) for r_pos <= 0.5, i.e. within 5 cm of B; here the
    flat part ends at the tolerance (the success radius on the last leg). From
    (1 + tol/knee)^2 = 1 + length/knee: knee = tol^2 / (length - 2 tol); legs shorter than
    2.5 tolerances are rated as 2.5 tolerances long.
    """
    if not (tolerance > 0.0 and math.isfinite(length)):
        raise ValueError(f"leg scale needs tolerance > 0 and a finite length, got {tolerance}")
    length = max(length, 2.5 * tolerance)
    knee = tolerance**2 / (length - 2.0 * tolerance)
    return knee, math.log1p(length / knee)


class CostModel:
    """Per-step cost terms in plain Python (the env's hot path); agrees with the array forms."""

    def __init__(self, params: CostParams, joint_low: ArrayLike, joint_high: ArrayLike):
        self.params = params
        self.low = [float(v) for v in np.asarray(joint_low)]
        self.high = [float(v) for v in np.asarray(joint_high)]
        if len(self.low) != len(self.high) or any(
            lo >= hi for lo, hi in zip(self.low, self.high, strict=True)
        ):
            raise ValueError("joint safe range: every low must be below its high")
        self._inv_sigma2 = 1.0 / params.sigma**2

    def __call__(
        self,
        e_pos: float,
        e_rot_deg: float,
        q,
        d_min: float,
        position_scale: tuple[float, float] | None = None,
    ) -> CostTerms:
        """The terms of one state; `position_scale` = (knee, log range) replaces the
        params' r_pos scale (a leg of a phase-goal route, `leg_position_scale`)."""
        p = self.params
        e = e_pos + p.rotation_weight * math.radians(e_rot_deg)
        knee, log_range = position_scale or (p.pos_scale, p.log_range)
        r_pos = min(math.log1p(e / knee) / log_range, 1.0)
        total = 0.0
        for qi, lo, hi in zip(q, self.low, self.high, strict=True):
            total += math.exp(min(-(hi - qi) * (qi - lo) * self._inv_sigma2, 700.0))
        r_lim = 1.0 - math.exp(-total)
        z = (d_min - p.d_safe) / p.delta
        r_aff = 1.0 / (1.0 + math.exp(min(max(z, -700.0), 700.0)))
        return CostTerms(
            float(e_pos), float(e_rot_deg), r_pos, r_lim, r_aff, float(d_min), float(e)
        )
