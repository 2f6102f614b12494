"""Fully overlapping triangular partitions of the unit interval (paper Section 2.1, Eq. 5).

A partition of m sets is defined by its m peaks 0 = p_0 < p_1 < ... < p_{m-1} = 1. Set j rises
linearly from p_{j-1} to its peak p_j and falls to zero at p_{j+1}; the end sets are half
triangles. Every point therefore has at most two non-zero memberships, adjacent ones, and they
sum to one. Only the m - 2 interior peaks are free, which is what the paper means by "m - 2
parameters" (0 < a < b < c < 1 for five sets).

Eq. 5 of the paper prints the falling edge as (c - a)/(c - b); the triangle is (c - x)/(c - b).
`triangular` implements the corrected form.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEFAULT_INTERIOR_PEAKS: tuple[float, float, float] = (0.25, 0.5, 0.75)


def triangular(x: ArrayLike, a: float, b: float, c: float) -> NDArray[np.float64]:
    """Triangular membership with feet `a`, `c` and peak `b` (Eq. 5, falling edge corrected).

    `a == b` gives a left shoulder (membership 1 at x = a), `b == c` a right shoulder.
    """
    if not a <= b <= c:
        raise ValueError(f"triangular needs a <= b <= c, got a={a}, b={b}, c={c}")
    x = np.asarray(x, dtype=np.float64)
    rising = np.ones_like(x) if b == a else (x - a) / (b - a)
    falling = np.ones_like(x) if c == b else (c - x) / (c - b)
    out = np.minimum(rising, falling)
    out = np.where((x < a) | (x > c), 0.0, out)
    return np.clip(out, 0.0, 1.0)


@dataclass(frozen=True)
class TriangularPartition:
    """m fully overlapping triangles on [0, 1], given by all m peaks in increasing order."""

    peaks: tuple[float, ...]

    def __post_init__(self) -> None:
        peaks = tuple(float(p) for p in self.peaks)
        object.__setattr__(self, "peaks", peaks)
        if len(peaks) < 2:
            raise ValueError(f"a partition needs at least 2 sets, got {len(peaks)}")
        if peaks[0] != 0.0 or peaks[-1] != 1.0:
            raise ValueError(f"partition peaks must start at 0 and end at 1, got {peaks}")
        if any(not np.isfinite(p) for p in peaks) or any(b <= a for a, b in pairwise(peaks)):
            raise ValueError(f"partition peaks must be strictly increasing, got {peaks}")

    @classmethod
    def from_interior(
        cls, interior: Sequence[float], name: str = "variable"
    ) -> TriangularPartition:
        """Build from the m - 2 free peaks; errors name the variable they belong to."""
        interior = tuple(float(p) for p in interior)
        full = (0.0, *interior, 1.0)
        if not all(np.isfinite(full)) or any(b <= a for a, b in pairwise(full)):
            bound = " < ".join(["0", *(f"p{i + 1}" for i in range(len(interior))), "1"])
            raise ValueError(
                f"variable {name!r}: interior peaks {list(interior)} must satisfy {bound}"
            )
        return cls(full)

    @property
    def size(self) -> int:
        return len(self.peaks)

    @property
    def interior(self) -> tuple[float, ...]:
        return self.peaks[1:-1]

    def locate(self, x: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """Cell index k in [0, m - 2] and position u in [0, 1] of each x inside [p_k, p_k+1].

        Memberships are then 1 - u for set k, u for set k + 1 and 0 elsewhere. `x` must already
        lie in [0, 1].
        """
        peaks = np.asarray(self.peaks)
        k = np.clip(np.searchsorted(peaks, x, side="right") - 1, 0, self.size - 2)
        left = peaks[k]
        u = (x - left) / (peaks[k + 1] - left)
        return k, u

    def memberships(self, x: ArrayLike) -> NDArray[np.float64]:
        """Membership of each x in every set, shape (..., m), sets in peak order."""
        x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        k, u = self.locate(x)
        out = np.zeros((*x.shape, self.size))
        np.put_along_axis(out, k[..., None], (1.0 - u)[..., None], axis=-1)
        np.put_along_axis(out, (k + 1)[..., None], u[..., None], axis=-1)
        return out

    def set_function(self, j: int) -> tuple[float, float, float]:
        """Feet and peak (a, b, c) of set j, for use with `triangular`."""
        p = self.peaks
        return (p[max(j - 1, 0)], p[j], p[min(j + 1, self.size - 1)])
