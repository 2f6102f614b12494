"""Scalar fast path: one input tuple at a time in plain Python, for per-step rewards.

NumPy's per-call overhead (~1 us per operation) dominates single evaluations, so this path
compiles a system into Python lists once and evaluates with float arithmetic only. It computes
the same forms as `inference.evaluate` (tested to agree to 1e-12); objective weights below 1
take a general 25-rule loop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from cfrs.fuzzy.inference import FORMS, Form, check_weights
from cfrs.fuzzy.system import FuzzySystem


class _Layer:
    __slots__ = (
        "centroid",
        "col_peaks",
        "col_src",
        "out_peaks",
        "row_peaks",
        "row_src",
        "sets",
        "w_c",
        "w_r",
    )

    def __init__(self, system: FuzzySystem, layer, slots: dict[str, int], w: dict[str, float]):
        v = system.variables
        self.row_src, self.col_src = slots[layer.rows], slots[layer.columns]
        self.row_peaks = list(v[layer.rows].partition.peaks)
        self.col_peaks = list(v[layer.columns].partition.peaks)
        self.out_peaks = list(v[layer.output].partition.peaks)
        self.centroid = _centroid_weights(self.out_peaks)
        self.sets = [list(map(int, row)) for row in layer.output_sets(v)]
        self.w_r, self.w_c = w.get(layer.rows, 1.0), w.get(layer.columns, 1.0)


def _locate(peaks: list[float], x: float) -> tuple[int, float]:
    k = 0
    last = len(peaks) - 2
    while k < last and x >= peaks[k + 1]:
        k += 1
    left = peaks[k]
    return k, (x - left) / (peaks[k + 1] - left)


def _memberships(peaks: list[float], x: float) -> list[float]:
    k, u = _locate(peaks, x)
    mu = [0.0] * len(peaks)
    mu[k], mu[k + 1] = 1.0 - u, u
    return mu


def _centroid_weights(peaks: list[float]) -> tuple[list[float], ...]:
    """Per-set and per-cell weights of the closed-form centroid (`inference.centroid_exact`)."""
    m = len(peaks)
    w = [peaks[j + 1] - peaks[j] for j in range(m - 1)]
    wl = [0.0, *w]
    wr = [*w, 0.0]
    pl = [0.0, *peaks[:-1]]
    area_a = [wl[k] + wr[k] for k in range(m)]
    moment_a = [wr[k] * peaks[k] + wl[k] * pl[k] + wl[k] ** 2 for k in range(m)]
    moment_b = [wr[k] ** 2 - wl[k] ** 2 for k in range(m)]
    overlap_moment = [w[j] * (peaks[j] + w[j] / 2.0) for j in range(m - 1)]
    return area_a, moment_a, moment_b, w, overlap_moment


def _centroid(h: list[float], weights: tuple[list[float], ...]) -> float:
    area_a, moment_a, moment_b, overlap_area, overlap_moment = weights
    area = moment = 0.0
    previous = 0.0
    for k, hk in enumerate(h):
        if hk > 0.0:
            a = hk - 0.5 * hk * hk
            g = 1.0 - hk
            area += a * area_a[k]
            moment += a * moment_a[k] + (1.0 - g * g * g) / 6.0 * moment_b[k]
            if previous > 0.0:
                c = previous if previous < hk else hk
                if c > 0.5:
                    c = 0.5
                overlap = c - c * c
                area -= overlap * overlap_area[k - 1]
                moment -= overlap * overlap_moment[k - 1]
        previous = hk
    return moment / area if area > 0.0 else 0.5


class ScalarEvaluator:
    """``ev(x_1, ..., x_n)`` -> tuple of every layer's output (the last is the system's).

    Inputs are positional in ``system.inputs`` order. Inputs outside [0, 1] are clipped and
    non-finite ones rejected, as in the batched path.
    """

    def __init__(
        self,
        system: FuzzySystem,
        form: Form = "centroid",
        weights: Mapping[str, float] | None = None,
    ):
        if form not in FORMS or form == "centroid_discrete":
            raise ValueError(f"scalar path supports 'centroid' and 'weighted', got {form!r}")
        self.system = system
        self.form = form
        self.inputs = system.inputs
        self.outputs = tuple(ly.output for ly in system.layers)
        w = check_weights(system, weights)
        slots = {name: i for i, name in enumerate(self.inputs + self.outputs)}
        self._layers = [_Layer(system, ly, slots, w) for ly in system.layers]
        self._weighted = form == "weighted"

    def __call__(self, *values: float) -> tuple[float, ...]:
        if len(values) != len(self.inputs):
            raise ValueError(f"expected {len(self.inputs)} inputs {self.inputs}, got {len(values)}")
        slots = []
        for name, x in zip(self.inputs, values, strict=True):
            x = float(x)
            if not math.isfinite(x):
                raise ValueError(f"input {name!r} is {x}")
            slots.append(0.0 if x < 0.0 else 1.0 if x > 1.0 else x)
        n_in = len(slots)
        for layer in self._layers:
            slots.append(self._layer(layer, slots[layer.row_src], slots[layer.col_src]))
        return tuple(slots[n_in:])

    def _layer(self, ly: _Layer, x_r: float, x_c: float) -> float:
        if ly.w_r == 1.0 and ly.w_c == 1.0:
            kr, ur = _locate(ly.row_peaks, x_r)
            kc, uc = _locate(ly.col_peaks, x_c)
            vr, vc = 1.0 - ur, 1.0 - uc
            s0, s1 = ly.sets[kr], ly.sets[kr + 1]
            if self._weighted:
                p = ly.out_peaks
                return vr * (vc * p[s0[kc]] + uc * p[s0[kc + 1]]) + ur * (
                    vc * p[s1[kc]] + uc * p[s1[kc + 1]]
                )
            h = [0.0] * len(ly.out_peaks)
            for target, w in (
                (s0[kc], vr if vr < vc else vc),
                (s0[kc + 1], vr if vr < uc else uc),
                (s1[kc], ur if ur < vc else vc),
                (s1[kc + 1], ur if ur < uc else uc),
            ):
                if w > h[target]:
                    h[target] = w
            return _centroid(h, ly.centroid)
        mu_r = _memberships(ly.row_peaks, x_r)
        mu_c = _memberships(ly.col_peaks, x_c)
        if self._weighted:
            num = den = 0.0
            for i, mr in enumerate(mu_r):
                mr = ly.w_r * mr + (1.0 - ly.w_r)
                for j, mc in enumerate(mu_c):
                    w = mr * (ly.w_c * mc + (1.0 - ly.w_c))
                    num += w * ly.out_peaks[ly.sets[i][j]]
                    den += w
            return num / den
        h = [0.0] * len(ly.out_peaks)
        for i, mr in enumerate(mu_r):
            mr = max(mr, 1.0 - ly.w_r)
            for j, mc in enumerate(mu_c):
                w = min(mr, max(mc, 1.0 - ly.w_c))
                t = ly.sets[i][j]
                if w > h[t]:
                    h[t] = w
        return _centroid(h, ly.centroid)
