"""The cascade (Section 3.3): one rule base per task phase, blended smoothly.

The paper switches rule bases "when the robotic arm approaches the goal of the current phase or
the present safety distance becomes too short", moving to "the fuzzy logic of the initial phase
or the placement phase", and asks for smooth transitions, without giving a formula. We read it
as three signals and three smooth steps:

- ``progress`` in [0, 1], the fraction of the segment already covered (e.g. 1 - e_pos / e_pos
  at the segment's start). Below ``start_progress`` the *start* rules apply.
- ``goal_distance`` (any unit; metres in the env), the distance to the phase's goal. Below
  ``align_distance`` the *alignment/placement* rules apply; this has priority over the rest.
- ``safety`` in [0, 1], the safety-distance cost r_aff itself. Above ``safety_cost`` (r_aff =
  0.5 is exactly d_min = d_safe in Eq. 4) the *start* rules, the strictest about proximity in
  the paper's tables, take over from the obstacle-avoidance rules.
- Otherwise the mid-course *avoid* rules apply.

Each step is a cubic smoothstep s(x) = 3x^2 - 2x^3 across a band of the given width centred on
the threshold, and the phase weights are

    w_align = s_align
    w_start = (1 - s_align) * (s_start + (1 - s_start) * s_safety)
    w_avoid = (1 - s_align) * (1 - s_start) * (1 - s_safety)

which are non-negative, sum to one and are C^1 in every signal. The reward is
sum_p w_p R_p(costs). Because the weights sum to one and every R_p lies in [0, 1], moving one
signal by dx changes the reward by at most (max_p R_p - min_p R_p) * 1.5 * |dx| / width
<= 1.5 |dx| / width, where 1.5 / width is the largest slope of that signal's smoothstep: this is
the documented continuity bound (`PhaseSchedule.max_slope`). ``switching="hard"`` reproduces a
literal switch (one-hot weights, width 0) for ablations; it jumps by up to the full spread.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cfrs.fuzzy.inference import Form, OutOfRange, evaluate
from cfrs.fuzzy.rulebase import PHASES, load_phase
from cfrs.fuzzy.system import FuzzySystem

Switching = Literal["smooth", "hard"]


def smoothstep(x: ArrayLike, edge0: float, edge1: float) -> NDArray[np.float64]:
    """0 below edge0, 1 above edge1, cubic 3t^2 - 2t^3 between (slope at most 1.5/(edge1-edge0))."""
    t = np.clip((np.asarray(x, dtype=np.float64) - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _smoothstep_scalar(x: float, edge0: float, edge1: float) -> float:
    t = (x - edge0) / (edge1 - edge0)
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    return t * t * (3.0 - 2.0 * t)


@dataclass(frozen=True)
class PhaseSchedule:
    """Where each phase's rule base applies, and how wide the blends between them are."""

    start_progress: float = 0.15
    """Progress (fraction of the segment covered) below which the start phase applies."""
    start_width: float = 0.10
    """Width of the start/avoid blend, in progress units."""
    align_distance: float = 0.10
    """Goal distance below which the alignment/placement phase applies (m in the env)."""
    align_width: float = 0.06
    """Width of the avoid/align blend, in goal-distance units."""
    safety_cost: float = 0.5
    """Safety cost r_aff above which the start (safety-first) rules take over; 0.5 = d_safe."""
    safety_width: float = 0.3
    """Width of the safety blend, in r_aff units."""
    switching: Switching = "smooth"
    """"smooth" (blend as documented above) or "hard" (one-hot, the literal switch)."""

    def __post_init__(self) -> None:
        for name in ("start_width", "align_width", "safety_width"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"PhaseSchedule.{name} must be > 0, got {getattr(self, name)}")
        if self.switching not in ("smooth", "hard"):
            raise ValueError(f"switching must be 'smooth' or 'hard', got {self.switching!r}")
        if self.align_distance - self.align_width / 2 < 0.0:
            raise ValueError("PhaseSchedule.align_distance - align_width/2 must be >= 0")

    def max_slope(self) -> dict[str, float]:
        """Bound on |d reward / d signal| per signal (reward spread <= 1), smooth switching."""
        return {
            "progress": 1.5 / self.start_width,
            "goal_distance": 1.5 / self.align_width,
            "safety": 1.5 / self.safety_width,
        }

    def _bands(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """(edge0, edge1) of the start, align and safety smoothsteps."""
        return (
            (
                self.start_progress - self.start_width / 2,
                self.start_progress + self.start_width / 2,
            ),
            (
                self.align_distance - self.align_width / 2,
                self.align_distance + self.align_width / 2,
            ),
            (self.safety_cost - self.safety_width / 2, self.safety_cost + self.safety_width / 2),
        )

    @staticmethod
    def _blend(s_start, s_align, s_safety):
        """The three phase weights from the three steps (floats or arrays alike)."""
        rest = 1.0 - s_align
        return (
            rest * (s_start + (1.0 - s_start) * s_safety),
            rest * (1.0 - s_start) * (1.0 - s_safety),
            s_align,
        )

    def weights_scalar(
        self, progress: float, goal_distance: float, safety: float
    ) -> tuple[float, float, float]:
        """`weights` for one set of signals, in float arithmetic (the per-step path)."""
        for name, v in (
            ("progress", progress),
            ("goal_distance", goal_distance),
            ("safety", safety),
        ):
            if not math.isfinite(v):
                raise ValueError(f"phase signal {name!r} is {v}")
        if self.switching == "hard":
            s_start = float(progress < self.start_progress)
            s_align = float(goal_distance < self.align_distance)
            s_safety = float(safety > self.safety_cost)
        else:
            start, align, safe = self._bands()
            s_start = 1.0 - _smoothstep_scalar(progress, *start)
            s_align = 1.0 - _smoothstep_scalar(goal_distance, *align)
            s_safety = _smoothstep_scalar(safety, *safe)
        return self._blend(s_start, s_align, s_safety)

    def latched_weights(self, phase: str, safety: float) -> tuple[float, float, float]:
        """Phase weights when a route tracker has latched `phase` (phase goals): that phase's
        rule base, except that mid-course a too-short safety distance still hands over to the
        start rules (the paper's other switch), blended as in `weights_scalar`. The goal does
        not move with the blend; only the rule base does. `safety` needs no clipping: the
        smoothstep clips, and the hard switch only compares."""
        if phase not in PHASES:
            raise ValueError(f"unknown phase {phase!r}; one of {list(PHASES)}")
        if not math.isfinite(safety):
            raise ValueError(f"phase signal 'safety' is {safety}")
        if phase == "align":
            return (0.0, 0.0, 1.0)
        if phase == "start":
            return (1.0, 0.0, 0.0)
        if self.switching == "hard":
            s_safety = float(safety > self.safety_cost)
        else:
            s_safety = _smoothstep_scalar(safety, *self._bands()[2])
        return (s_safety, 1.0 - s_safety, 0.0)

    def weights(
        self, progress: ArrayLike, goal_distance: ArrayLike, safety: ArrayLike
    ) -> NDArray[np.float64]:
        """Phase weights (..., 3) in `PHASES` order (start, avoid, align), summing to one."""
        progress = _finite("progress", progress)
        goal_distance = _finite("goal_distance", goal_distance)
        safety = _finite("safety", safety)
        if self.switching == "hard":
            s_start = (progress < self.start_progress).astype(float)
            s_align = (goal_distance < self.align_distance).astype(float)
            s_safety = (safety > self.safety_cost).astype(float)
        else:
            start, align, safe = self._bands()
            s_start = 1.0 - smoothstep(progress, *start)
            s_align = 1.0 - smoothstep(goal_distance, *align)
            s_safety = smoothstep(safety, *safe)
        steps = np.broadcast_arrays(s_start, s_align, s_safety)
        return np.stack(self._blend(*steps), axis=-1)


def _finite(name: str, x: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"phase signal {name!r} contains NaN or inf")
    return a


class CascadeOutput(NamedTuple):
    """Blended reward, phase weights (..., 3), dominant phase index, and per-phase values.

    ``per_phase[var]`` has shape (..., 3): every variable of every phase's system (inputs
    clipped, r_t, reward), in `PHASES` order. ``blended[var]`` is its weighted mean.
    """

    reward: NDArray[np.float64]
    weights: NDArray[np.float64]
    phase: NDArray[np.intp]
    per_phase: dict[str, NDArray[np.float64]]
    blended: dict[str, NDArray[np.float64]]


@dataclass(frozen=True)
class CascadedSystem:
    """Three rule bases (start, avoid, align) sharing inputs and output, and their schedule."""

    systems: Mapping[str, FuzzySystem]
    schedule: PhaseSchedule = PhaseSchedule()

    def __post_init__(self) -> None:
        if tuple(self.systems) != PHASES:
            raise ValueError(
                f"a cascade needs rule bases for {list(PHASES)} in that order, "
                f"got {list(self.systems)}"
            )
        first = self.systems[PHASES[0]]
        for phase, system in self.systems.items():
            if system.inputs != first.inputs or system.output != first.output:
                raise ValueError(
                    f"rule base {phase!r} has inputs {system.inputs} -> {system.output}, "
                    f"but {PHASES[0]!r} has {first.inputs} -> {first.output}"
                )

    @classmethod
    def paper(cls, schedule: PhaseSchedule | None = None) -> CascadedSystem:
        """The paper's Tables 2-4 with the default schedule."""
        return cls({p: load_phase(p) for p in PHASES}, schedule or PhaseSchedule())

    @property
    def inputs(self) -> tuple[str, ...]:
        return self.systems[PHASES[0]].inputs

    def evaluate(
        self,
        inputs: Mapping[str, ArrayLike],
        progress: ArrayLike,
        goal_distance: ArrayLike,
        safety: ArrayLike | None = None,
        form: Form = "centroid",
        *,
        weights: Mapping[str, float] | None = None,
        out_of_range: OutOfRange = "clip",
    ) -> CascadeOutput:
        """Batched cascade; `safety` defaults to the (clipped) r_aff input when there is one."""
        outs = [
            evaluate(self.systems[p], inputs, form, weights=weights, out_of_range=out_of_range)
            for p in PHASES
        ]
        if safety is None:
            if "r_aff" not in outs[0].values:
                raise ValueError("safety signal not given and the system has no r_aff input")
            safety = outs[0].values["r_aff"]
        w = self.schedule.weights(progress, goal_distance, safety)
        shape = np.broadcast_shapes(w.shape[:-1], outs[0].output.shape)
        w = np.broadcast_to(w, (*shape, len(PHASES)))
        per_phase = {
            name: np.stack([np.broadcast_to(o.values[name], shape) for o in outs], axis=-1)
            for name in outs[0].values
        }
        blended = {name: (v * w).sum(axis=-1) for name, v in per_phase.items()}
        output = self.systems[PHASES[0]].output
        return CascadeOutput(blended[output], w, w.argmax(axis=-1), per_phase, blended)


class ScalarCascade:
    """Per-step cascade in plain Python: ``(reward, (w_start, w_avoid, w_align), per_phase)``.

    ``per_phase`` is a tuple of each phase's layer outputs (e.g. (r_t, reward)), `PHASES`
    order, None for a phase of weight 0 (not evaluated). Agrees with `CascadedSystem.evaluate`
    to rounding (tested).
    """

    def __init__(
        self,
        cascade: CascadedSystem,
        form: Form = "centroid",
        weights: Mapping[str, float] | None = None,
    ):
        from cfrs.fuzzy.scalar import ScalarEvaluator

        self.cascade = cascade
        self.schedule = cascade.schedule
        self.inputs = cascade.inputs
        self._evaluators = [ScalarEvaluator(cascade.systems[p], form, weights) for p in PHASES]
        self._safety_slot = self.inputs.index("r_aff") if "r_aff" in self.inputs else None

    def weights(self, progress: float, goal_distance: float, safety: float) -> tuple[float, ...]:
        return self.schedule.weights_scalar(progress, goal_distance, safety)

    def blend(
        self, values: tuple[float, ...], w: tuple[float, ...]
    ) -> tuple[float, tuple[float, ...], tuple[tuple[float, ...], ...]]:
        """The cascade's output for given phase weights `w` (e.g. `latched_weights`)."""
        # Only phases with weight evaluate (usually one, two inside a blend).
        per_phase = tuple(
            ev(*values) if wp > 0.0 else None for wp, ev in zip(w, self._evaluators, strict=True)
        )
        reward = sum(wp * out[-1] for wp, out in zip(w, per_phase, strict=True) if out is not None)
        return reward, w, per_phase

    def __call__(
        self, *values: float, progress: float, goal_distance: float, safety: float | None = None
    ) -> tuple[float, tuple[float, ...], tuple[tuple[float, ...], ...]]:
        if safety is None:
            if self._safety_slot is None:
                raise ValueError("safety signal not given and the system has no r_aff input")
            x = float(values[self._safety_slot])
            if not math.isfinite(x):
                raise ValueError(f"input {self.inputs[self._safety_slot]!r} is {x}")
            safety = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
        w = self.weights(float(progress), float(goal_distance), float(safety))
        return self.blend(values, w)
