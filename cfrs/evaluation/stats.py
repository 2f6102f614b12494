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


def difference_interval(
    k1: int, n1: int, k2: int, n2: int, z: float = Z_95
) -> tuple[float, float, float]:
    """``(d, lo, hi)``: the difference d = k1/n1 - k2/n2 of two independent proportions and
    Newcombe's hybrid score interval for it (1998, method 10), built from the two Wilson
    intervals: ``d - sqrt((p1 - l1)^2 + (u2 - p2)^2)`` to ``d + sqrt((u1 - p1)^2 +
    (p2 - l2)^2)``. It keeps the Wilson interval's good coverage near 0 and 1, where the
    normal approximation of a difference fails."""
    l1, u1 = wilson_interval(k1, n1, z)
    l2, u2 = wilson_interval(k2, n2, z)
    p1, p2 = k1 / n1, k2 / n2
    d = p1 - p2
    lo = d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    hi = d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return d, lo, hi


def mcnemar_exact(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar p-value of a paired comparison: of the pairs on which two
    policies disagree (the same layouts), `only_first` were solved by the first alone and
    `only_second` by the second alone. Under no difference each disagreement is a fair coin,
    so p is twice the smaller binomial tail (at most 1); 1.0 without disagreements."""
    for name, value in (("only_first", only_first), ("only_second", only_second)):
        if isinstance(value, bool) or int(value) != value or value < 0:
            raise ValueError(f"{name} must be a count (a non-negative integer), got {value!r}")
    n, k = int(only_first + only_second), int(min(only_first, only_second))
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired_outcomes(first: Sequence[dict], second: Sequence[dict], key: str = "success"):
    """``(both, only_first, only_second, neither)`` counts of `key` over the episodes two
    evaluations share, matched by their layout ``seed``; a ValueError names a seed either
    lacks, since unpaired episodes would bias the comparison."""
    a = {e["seed"]: bool(e[key]) for e in first}
    b = {e["seed"]: bool(e[key]) for e in second}
    if a.keys() != b.keys():
        missing = sorted(a.keys() ^ b.keys(), key=str)
        raise ValueError(f"paired episodes: layout seeds {missing[:5]} are in one evaluation only")
    both = sum(a[s] and b[s] for s in a)
    only_first = sum(a[s] and not b[s] for s in a)
    only_second = sum(b[s] and not a[s] for s in a)
    return both, only_first, only_second, len(a) - both - only_first - only_second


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


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean (Agarwal et al. 2021, rliable): the mean of the middle 50 % of
    `values`, the outer quarters weighted fractionally where n is not a multiple of 4, so
    it equals ``scipy.stats.trim_mean(values, 0.25)`` when 4 divides n and moves smoothly
    between; robust to one lucky or collapsed seed, yet uses more of them than a median."""
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    if n == 0:
        raise ValueError("iqm of no values")
    lo, hi = 0.25 * n, 0.75 * n
    edges = np.arange(n + 1)  # value k covers [k, k+1) of the n slots
    weight = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)
    return float(weight @ x / weight.sum())


def bootstrap_interval(
    values: Sequence[float],
    statistic=iqm,
    resamples: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` over `values` (runs, e.g. one success
    rate per seed), resampled with replacement `resamples` times from a fixed seed, so the
    same values always give the same interval. One value gives a zero-width interval: with
    a single seed there is no spread over seeds to show."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("bootstrap of no values")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    draws = x[rng.integers(0, x.size, size=(resamples, x.size))]
    stats = np.array([statistic(row) for row in draws])
    tail = 100 * (1.0 - level) / 2
    lo, hi = np.percentile(stats, [tail, 100 - tail])
    return float(lo), float(hi)


def rates_line(result: dict) -> str:
    """One line of an eval.json's success and collision rates with their intervals."""
    lo, hi = result["success_ci95"]
    clo, chi = result["collision_ci95"]
    return (
        f"success {result['success_rate']:.3f} [{lo:.3f}, {hi:.3f}]  collision "
        f"{result['collision_rate']:.3f} [{clo:.3f}, {chi:.3f}]  over {result['episodes']} "
        "episodes"
    )
