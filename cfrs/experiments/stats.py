"""Outcome statistics of episodes: Wilson intervals, success / collision rates, summaries.

Plain arithmetic on episode records, so `cfrs eval`, `cfrs protocol` and the training loop
report the same numbers the same way, and none of them needs the others to do it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Z_95 = 1.959963984540054
"""Standard normal quantile of 0.975."""

RATE_WINDOW = 100
"""Episodes in the rolling success / collision rates of charts/."""


def wilson_interval(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (default: 95 %).

    ``(p + z^2 / 2n -/+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)`` with
    ``p = k / n``; unlike the normal approximation it stays inside [0, 1] and is not
    degenerate at k = 0 or k = n.
    """
    if isinstance(k, bool) or isinstance(n, bool) or int(k) != k or int(n) != n:
        raise ValueError(f"k and n must be integers, got k={k!r}, n={n!r}")
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    if not 0 <= k <= n:
        raise ValueError(f"k must be in 0..n={n}, got {k}")
    if not z > 0.0:
        raise ValueError(f"z must be positive, got {z}")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n)) / denom
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def outcome_rates(episodes: Any) -> dict[str, Any]:
    """Success and collision counts, rates and 95 % Wilson intervals of episode records (any
    mappings with boolean ``success`` and ``collision``); rates are NaN for no episodes."""
    n = len(episodes)
    successes = sum(bool(e["success"]) for e in episodes)
    collisions = sum(bool(e["collision"]) for e in episodes)
    return {
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n if n else float("nan"),
        "success_ci95": list(wilson_interval(successes, n)) if n else [0.0, 1.0],
        "collisions": collisions,
        "collision_rate": collisions / n if n else float("nan"),
        "collision_ci95": list(wilson_interval(collisions, n)) if n else [0.0, 1.0],
    }


def summarise(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Rates with 95 % Wilson intervals (`outcome_rates`), timeouts, mean return and length."""
    n = len(records)
    return {
        **outcome_rates(records),
        "timeouts": sum(r["truncated"] for r in records),
        "mean_return": float(np.mean([r["return"] for r in records])) if n else float("nan"),
        "mean_length": float(np.mean([r["length"] for r in records])) if n else float("nan"),
    }
