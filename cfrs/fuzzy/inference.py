"""Batched evaluation of a `FuzzySystem`: three named inference forms.

- ``"centroid"`` (default, Section 3.2): Mamdani with min AND (Eq. 6), max aggregation of the
  clipped output sets, centroid defuzzification computed EXACTLY. On each cell [p_j, p_j+1] of
  the output partition only sets j and j + 1 are non-zero, so the aggregate there is
  f(t) = max(min(h_j, 1 - t), min(h_j+1, t)) in the cell coordinate t; the two pieces cross at
  one known point, and the area and first moment of each piece have closed forms. No universe
  is discretised.
- ``"centroid_discrete"``: the same aggregate sampled on an N-point universe, centroid of its
  piecewise-linear interpolant (what scikit-fuzzy computes). Its error against the exact form
  shrinks as N grows; it exists for checking and comparison.
- ``"weighted"`` (Eq. 7): product AND, output = sum_i C_i w_i / sum_i w_i with C_i the peak of
  rule i's output set. With fully overlapping partitions this is a bilinear interpolation of
  the peak table: monotone in every input, spanning [0, 1].

Only about 4 of a layer's 25 rules fire for any input (two adjacent sets per input); the fast
paths use exactly those.

Objective weights (`weights`: the paper's C1, C2, C3 for r_aff, r_lim, r_pos; one per system
input, each in [0, 1], default 1) are importance weights on the rule conjunction: an input of
importance C counts with membership max(1 - C, mu) in the Mamdani forms (Yager's weighted min)
and C * mu + (1 - C) in the weighted form (its product analogue, which keeps Eq. 7 monotone and
moves its output on a straight line towards the "don't care" value as C falls). Weight 1 is the
paper's plain conjunction; weight 0 makes the system ignore that input. Weights below 1 let
every rule fire, so they take the general (slower) path.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cfrs.fuzzy.membership import TriangularPartition
from cfrs.fuzzy.system import FuzzySystem, RuleLayer

Form = Literal["centroid", "centroid_discrete", "weighted"]
FORMS: tuple[str, ...] = ("centroid", "centroid_discrete", "weighted")
OutOfRange = Literal["clip", "raise"]

_CHUNK = 8192  # rows per chunk for the discretised universe (bounds memory at ~N * 8192 floats)


class SystemOutput(NamedTuple):
    """Result of evaluating a system: the final output and every variable's value."""

    output: NDArray[np.float64]
    values: dict[str, NDArray[np.float64]]


def check_inputs(
    names: tuple[str, ...],
    inputs: Mapping[str, ArrayLike],
    out_of_range: OutOfRange = "clip",
) -> tuple[dict[str, NDArray[np.float64]], tuple[int, ...]]:
    """Validate named inputs: all present, finite, broadcastable; clipped to [0, 1] or rejected.

    Returns the inputs flattened to one common length, and their broadcast shape.

    Errors name the offending input. Clipping is the default because the cost terms are
    normalised by construction and only rounding can push them a hair outside [0, 1].
    """
    if out_of_range not in ("clip", "raise"):
        raise ValueError(f"out_of_range must be 'clip' or 'raise', got {out_of_range!r}")
    missing = [n for n in names if n not in inputs]
    if missing:
        raise ValueError(f"missing inputs {missing}; the system takes {list(names)}")
    extra = sorted(set(inputs) - set(names))
    if extra:
        raise ValueError(f"unknown inputs {extra}; the system takes {list(names)}")
    arrays = {}
    for n in names:
        try:
            a = np.asarray(inputs[n], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"input {n!r} is not numeric: {exc}") from None
        if not np.isfinite(a).all():
            raise ValueError(f"input {n!r} contains NaN or inf")
        if out_of_range == "raise" and ((a < 0.0) | (a > 1.0)).any():
            bad = a[(a < 0.0) | (a > 1.0)].ravel()[0]
            raise ValueError(f"input {n!r} has value {float(bad)} outside [0, 1]")
        arrays[n] = np.clip(a, 0.0, 1.0)
    try:
        shape = np.broadcast_shapes(*(a.shape for a in arrays.values()))
    except ValueError:
        shapes = {n: a.shape for n, a in arrays.items()}
        raise ValueError(f"input shapes do not broadcast: {shapes}") from None
    return {n: np.broadcast_to(a, shape).ravel() for n, a in arrays.items()}, shape


def check_weights(system: FuzzySystem, weights: Mapping[str, float] | None) -> dict[str, float]:
    """Objective weights per system input, defaulting to 1; each must lie in [0, 1]."""
    out = dict.fromkeys(system.inputs, 1.0)
    if weights is None:
        return out
    for name, w in weights.items():
        if name not in out:
            raise ValueError(
                f"weight given for {name!r}, which is not an input of rule base "
                f"{system.name!r} (inputs: {list(system.inputs)})"
            )
        w = float(w)
        if not (np.isfinite(w) and 0.0 <= w <= 1.0):
            raise ValueError(f"weight for {name!r} must be in [0, 1], got {w}")
        out[name] = w
    return out


def evaluate(
    system: FuzzySystem,
    inputs: Mapping[str, ArrayLike],
    form: Form = "centroid",
    *,
    weights: Mapping[str, float] | None = None,
    resolution: int = 1001,
    out_of_range: OutOfRange = "clip",
) -> SystemOutput:
    """Evaluate `system` on inputs of any (broadcastable) shape; returns arrays of that shape."""
    if form not in FORMS:
        raise ValueError(f"unknown inference form {form!r}; choose one of {list(FORMS)}")
    if form == "centroid_discrete" and int(resolution) < 2:
        raise ValueError(f"resolution must be at least 2, got {resolution}")
    values, shape = check_inputs(system.inputs, inputs, out_of_range)
    w = check_weights(system, weights)
    for layer in system.layers:
        # Weights apply to system inputs only; intermediate variables always weigh 1.
        values[layer.output] = _evaluate_layer(
            _LayerPlan(system, layer),
            values[layer.rows],
            values[layer.columns],
            form,
            w.get(layer.rows, 1.0),
            w.get(layer.columns, 1.0),
            int(resolution),
        )
    shaped = {n: v.reshape(shape) for n, v in values.items()}
    return SystemOutput(shaped[system.output], shaped)


class _LayerPlan:
    """A layer compiled to flat NumPy tables once, so evaluation is gathers and arithmetic."""

    def __init__(self, system: FuzzySystem, layer: RuleLayer):
        v = system.variables
        self.layer = layer
        self.rows = v[layer.rows].partition
        self.cols = v[layer.columns].partition
        self.out_peaks = np.asarray(v[layer.output].partition.peaks)
        self.sets = layer.output_sets(v)
        self.m_c = self.cols.size
        self.sets_flat = self.sets.ravel()
        self.peak_table_flat = self.out_peaks[self.sets].ravel()
        self.corner_offsets = (0, 1, self.m_c, self.m_c + 1)
        self.centroid_weights = _PeakPlan(self.out_peaks)


def _locate(part: TriangularPartition, x: NDArray[np.float64]):
    """(k, u): cell index and position in the cell; comparisons beat searchsorted for m <= 8."""
    peaks = part.peaks
    if part.size <= 8:
        k = np.zeros(x.shape, dtype=np.intp)
        for p in peaks[1:-1]:
            k += x >= p
    else:
        k = np.clip(np.searchsorted(np.asarray(peaks), x, side="right") - 1, 0, part.size - 2)
    arr = np.asarray(peaks)
    left = arr.take(k)
    return k, (x - left) * (1.0 / np.diff(arr)).take(k)


def _evaluate_layer(
    plan: _LayerPlan,
    x_rows: NDArray[np.float64],
    x_cols: NDArray[np.float64],
    form: Form,
    w_rows: float,
    w_cols: float,
    resolution: int,
) -> NDArray[np.float64]:
    unweighted = w_rows == 1.0 and w_cols == 1.0
    if unweighted:
        k_r, u_r = _locate(plan.rows, x_rows)
        k_c, u_c = _locate(plan.cols, x_cols)
        base = k_r * plan.m_c + k_c
        v_r, v_c = 1.0 - u_r, 1.0 - u_c
        corner_mu = ((v_r, v_c), (v_r, u_c), (u_r, v_c), (u_r, u_c))
    if form == "weighted":
        if unweighted:
            t = plan.peak_table_flat
            o = plan.corner_offsets
            return v_r * (v_c * t.take(base + o[0]) + u_c * t.take(base + o[1])) + u_r * (
                v_c * t.take(base + o[2]) + u_c * t.take(base + o[3])
            )  # the four products sum to one: no division needed
        mu_r = w_rows * plan.rows.memberships(x_rows) + (1.0 - w_rows)
        mu_c = w_cols * plan.cols.memberships(x_cols) + (1.0 - w_cols)
        strength = mu_r[:, :, None] * mu_c[:, None, :]
        total = strength.sum(axis=(1, 2))
        return np.einsum("nij,ij->n", strength, plan.out_peaks[plan.sets]) / total
    m_out = len(plan.out_peaks)
    if unweighted:
        # Aggregated height of each output set, laid out (m, n): max over the <= 4 firing rules.
        n = base.shape[0]
        flat = np.zeros(m_out * n)
        column = np.arange(n)
        for offset, (mu_a, mu_b) in zip(plan.corner_offsets, corner_mu, strict=True):
            idx = plan.sets_flat.take(base + offset) * n + column
            strength = np.minimum(mu_a, mu_b)
            np.maximum(flat.take(idx), strength, out=strength)
            flat[idx] = strength
        heights = flat.reshape(m_out, n)
    else:
        mu_r = np.maximum(plan.rows.memberships(x_rows), 1.0 - w_rows)
        mu_c = np.maximum(plan.cols.memberships(x_cols), 1.0 - w_cols)
        strength = np.minimum(mu_r[:, :, None], mu_c[:, None, :])
        heights = np.stack(
            [np.where(plan.sets == k, strength, 0.0).max(axis=(1, 2)) for k in range(m_out)]
        )
    if form == "centroid":
        return _centroid_planned(heights, plan.centroid_weights)
    return centroid_discrete(heights.T, plan.out_peaks, resolution)


def _centroid_planned(heights: NDArray[np.float64], plan: _PeakPlan) -> NDArray[np.float64]:
    """Closed-form centroid of heights laid out (m, n); see `centroid_exact`."""
    n = heights.shape[1]
    area, moment = np.zeros(n), np.zeros(n)
    sq, tmp = np.empty(n), np.empty(n)
    for k in range(heights.shape[0]):
        h = heights[k]
        np.multiply(h, h, out=sq)
        area += plan.area_h[k] * h
        area += plan.area_h2[k] * sq
        moment += plan.moment_h[k] * h
        moment += plan.moment_h2[k] * sq
        np.multiply(sq, h, out=tmp)
        moment += plan.moment_h3[k] * tmp
    for j in range(heights.shape[0] - 1):
        np.minimum(heights[j], heights[j + 1], out=tmp)
        np.minimum(tmp, 0.5, out=tmp)
        np.multiply(tmp, tmp, out=sq)
        tmp -= sq  # overlap area in cell coordinates: c - c^2
        area -= plan.overlap_area[j] * tmp
        moment -= plan.overlap_moment[j] * tmp
    return np.divide(moment, area, out=np.full_like(area, 0.5), where=area > 0.0)


def centroid_exact(heights: NDArray[np.float64], peaks: NDArray[np.float64]) -> NDArray[np.float64]:
    """Exact centroid of the aggregate max_k min(h_k, T_k(y)) of a fully overlapping partition.

    `heights` (n, m) are the output sets' clipping heights in peak order. Pointwise,
    max(f, g) = f + g - min(f, g); on cell j only sets j and j + 1 are non-zero, so the
    aggregate's area (and moment) is the sum of the clipped triangles' areas minus, per cell,
    the area under min(h_j, h_j+1, t, 1 - t), a symmetric trapezoid. In cell coordinates a
    clipped half triangle has area h - h^2/2 and first moment (1 - (1 - h)^3)/6 about its foot
    for the falling side; the overlap has area c - c^2 with c = min(h_j, h_j+1, 1/2) and its
    centroid at the cell's midpoint. Everything is closed form: no universe is discretised.
    """
    heights = np.asarray(heights, dtype=np.float64)
    plan = _PeakPlan(np.asarray(peaks, dtype=np.float64))
    return _centroid_planned(np.ascontiguousarray(heights.T), plan)


class _PeakPlan:
    """Per-set polynomial coefficients of the closed-form area and moment for a peak vector.

    Set k contributes area w_k * a(h) and moment m_k * a(h) + n_k * b(h), with
    a(h) = h - h^2/2 and b(h) = (1 - (1 - h)^3)/6 = h/2 - h^2/2 + h^3/6, expanded in powers of h.
    """

    def __init__(self, p: NDArray[np.float64]):
        w = np.diff(p)
        w_left, w_right = np.r_[0.0, w], np.r_[w, 0.0]
        p_left = np.r_[0.0, p[:-1]]
        area_a = w_left + w_right
        moment_a = w_right * p + w_left * p_left + w_left**2
        moment_b = w_right**2 - w_left**2
        self.area_h, self.area_h2 = area_a, -0.5 * area_a
        self.moment_h = moment_a + 0.5 * moment_b
        self.moment_h2 = -0.5 * (moment_a + moment_b)
        self.moment_h3 = moment_b / 6.0
        self.overlap_area = w
        self.overlap_moment = w * (p[:-1] + w / 2.0)


def aggregate(
    heights: NDArray[np.float64], peaks: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The aggregated output membership sampled at points y: shape (n, len(y))."""
    out = np.zeros((heights.shape[0], len(y)))
    for k in range(len(peaks)):
        a, b, c = peaks[max(k - 1, 0)], peaks[k], peaks[min(k + 1, len(peaks) - 1)]
        rise = np.ones_like(y) if a == b else (y - a) / (b - a)
        fall = np.ones_like(y) if b == c else (c - y) / (c - b)
        tri = np.clip(np.minimum(rise, fall), 0.0, 1.0)
        np.maximum(out, np.minimum(heights[:, k : k + 1], tri[None, :]), out=out)
    return out


def centroid_discrete(
    heights: NDArray[np.float64], peaks: NDArray[np.float64], resolution: int = 1001
) -> NDArray[np.float64]:
    """Centroid of the aggregate sampled on `resolution` points, linear between samples."""
    y = np.linspace(0.0, 1.0, resolution)
    y0, y1 = y[:-1], y[1:]
    dy = y1 - y0
    out = np.empty(heights.shape[0])
    for start in range(0, heights.shape[0], _CHUNK):
        mu = aggregate(heights[start : start + _CHUNK], peaks, y)
        f0, f1 = mu[:, :-1], mu[:, 1:]
        area = ((f0 + f1) * dy / 2.0).sum(axis=1)
        moment = (dy / 6.0 * (f0 * (2 * y0 + y1) + f1 * (y0 + 2 * y1))).sum(axis=1)
        out[start : start + _CHUNK] = np.divide(
            moment, area, out=np.full_like(area, 0.5), where=area > 0.0
        )
    return out
