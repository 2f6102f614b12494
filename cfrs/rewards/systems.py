"""The three reward systems of the ablation (Section 5.3): URS, UFRS and CFRS.

- ``urs``: the unique reward system, Eq. 2: r = -e per step, e the pose error in metres
  (e_pos plus `CostParams.rotation_weight` times the orientation error), with the terminal terms
  below.
- ``ufrs``: one fuzzy rule base for the whole path (default: Table 3, the mid-course rules).
- ``cfrs``: the cascade of Tables 2-4, blended by `PhaseSchedule` (cfrs.fuzzy.cascade).

From goodness to a per-step reward. Each system has a goodness G of a state: the fuzzy output
F in [0, 1] for UFRS and CFRS; for URS the potential 1.5 m - e, clipped at 0 (e the pose error
of Eq. 2). Paying F itself would pay an agent to stand still (2000 steps x F beats any finite
success bonus). Two documented shapings, applied alike to all three systems:

- ``potential`` (default): r = k (gamma G(s') - G(s)), potential-based shaping (Ng, Harada and
  Russell 1999) with G >= 0, scale k = `potential_scale` and shaping discount `gamma` = 1 by
  default: standing still earns exactly 0 anywhere, every step towards a better state earns
  k times the gain, and nothing pays for time. Episodes end on collision, so a per-step *cost*
  would make an early collision the cheapest way out ("suicide"); this form has no such
  incentive. Why gamma = 1 and not the learner's 0.99 (which keeps the optimal policy exactly
  invariant): with gamma < 1 standing still costs k (1 - gamma) G per step, and that cost is
  largest where G is, next to the goal. A learner that cannot yet hit the 10 mm / 3 degree
  target is then paid to back away from the goal, and it does: with 0.99, TD3 runs on every
  segment ended further from the goal than they started (benchmarks/RESULTS.md).
- ``offset``: r = F - 1 in [-1, 0] (UFRS, CFRS) and r = -e (URS, Eq. 2 as printed). Finishing
  sooner is always better, but unless `collision_penalty` exceeds the discounted cost of
  carrying on (about 1 / (1 - gamma) times the mean cost per step) a learner prefers to crash.

Phase goals (`cfrs.envs.phase_goals`). With a route of phase goals the potential is staged:
Phi = index * G_max + G_leg, where index counts the goals already passed, G_leg is the
goodness with r_pos measured to the active goal (`Leg.terms`), and G_max is the largest
goodness (1 for the fuzzy systems, `URS_RANGE` for URS). Since 0 <= G <= G_max, passing a goal
never lowers Phi. CFRS then rates each leg with its own phase's rule base
(`PhaseSchedule.latched_weights`: the safety switch still blends in the start rules);
UFRS keeps its single rule base and URS its distance, so "phase goals" and "rule tables" can
be ablated apart.

Terminal terms, identical for all three systems: + `success_bonus` when the segment succeeds,
- `collision_penalty` on a collision. The default inference form is ``weighted`` (Eq. 7):
the paper's min + centroid form is not monotone in the costs (zero cost earns less than some
worse states) and never leaves [0.083, 0.917]; ``form="centroid"`` keeps it available.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

from cfrs.fuzzy import (
    PHASES,
    CascadedSystem,
    PhaseSchedule,
    ScalarCascade,
    ScalarEvaluator,
    load_phase,
)
from cfrs.rewards.costs import CostTerms

RewardKind = Literal["urs", "ufrs", "cfrs"]
URS_RANGE = 1.5
"""URS potential: 1.5 m - e (m), clipped at 0; longer than any segment of the cell."""
REWARD_KINDS: tuple[str, ...] = ("urs", "ufrs", "cfrs")


@dataclass(frozen=True)
class RewardConfig:
    """How cost terms become the per-step reward."""

    kind: RewardKind = "cfrs"
    """urs (Eq. 2), ufrs (one rule base) or cfrs (the cascade of Tables 2-4)."""
    form: Literal["weighted", "centroid"] = "weighted"
    """Fuzzy inference form: weighted (Eq. 7, monotone) or centroid (min + centroid, Sec. 3.2)."""
    shaping: Literal["offset", "potential"] = "potential"
    """potential: r = k (gamma G(s') - G(s)); offset: r = F - 1 (URS: -e). Neither pays stalling."""
    potential_scale: float = 10.0
    """k of the potential shaping (the goodness changes by about 0.5 over a segment)."""
    gamma: float = 1.0
    """Discount of the potential shaping: 1 (default) makes standing still earn exactly 0;
    the learner's 0.99 keeps policy invariance but pays a stalled learner to back away from
    the goal (module docstring)."""
    success_bonus: float = 10.0
    """Added on the step a segment succeeds."""
    collision_penalty: float = 10.0
    """Subtracted on the step a collision ends the episode."""
    ufrs_phase: Literal["start", "avoid", "align"] = "avoid"
    """The single rule base UFRS uses for the whole path."""
    objective_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """The paper's C1, C2, C3 for r_aff, r_lim, r_pos (importance weights in [0, 1])."""
    schedule: PhaseSchedule = field(default_factory=PhaseSchedule)
    """CFRS phase schedule (thresholds and blend widths)."""

    def __post_init__(self) -> None:
        if self.kind not in REWARD_KINDS:
            raise ValueError(f"unknown reward {self.kind!r}; choose one of {list(REWARD_KINDS)}")
        if self.form not in ("weighted", "centroid"):
            raise ValueError(f"reward form must be 'weighted' or 'centroid', got {self.form!r}")
        if self.shaping not in ("offset", "potential"):
            raise ValueError(f"shaping must be 'offset' or 'potential', got {self.shaping!r}")
        if self.ufrs_phase not in PHASES:
            raise ValueError(f"ufrs_phase must be one of {list(PHASES)}, got {self.ufrs_phase!r}")
        if not self.potential_scale > 0.0:
            raise ValueError(f"potential_scale must be > 0, got {self.potential_scale}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.success_bonus < 0 or self.collision_penalty < 0:
            raise ValueError("success_bonus and collision_penalty must be >= 0")
        if len(self.objective_weights) != 3:
            raise ValueError("objective_weights takes three values (C1, C2, C3)")


class Leg(NamedTuple):
    """The active leg of a route of phase goals (what the staged potential needs)."""

    index: int
    """Goals already passed (0 on the first leg)."""
    phase: str
    """start, avoid or align: the latched phase."""
    terms: CostTerms
    """Cost terms with the position error measured to the leg's goal."""


class RewardSystem:
    """Stateful per-episode reward: ``reset`` at the segment's start, then one call per step.

    Each call returns the scalar reward and a dict of every term (logged by the env).
    """

    def __init__(self, config: RewardConfig):
        self.config = config
        c1, c2, c3 = config.objective_weights
        weights: Mapping[str, float] = {"r_aff": c1, "r_lim": c2, "r_pos": c3}
        if config.kind == "cfrs":
            self._cascade = ScalarCascade(
                CascadedSystem.paper(config.schedule), config.form, weights
            )
        elif config.kind == "ufrs":
            self._single = ScalarEvaluator(load_phase(config.ufrs_phase), config.form, weights)
        self._previous_goodness: float | None = None
        self._start_error = 1.0

    @property
    def max_goodness(self) -> float:
        """G_max: the largest goodness (the step of the staged potential per goal passed)."""
        return URS_RANGE if self.config.kind == "urs" else 1.0

    def reset(self, terms: CostTerms, leg: Leg | None = None) -> None:
        """Remember the segment's starting error (for progress) and the shaping potential."""
        self._start_error = max(terms.e_pos, 1e-6)
        self._previous_goodness = self.potential(terms, leg)[0]

    def potential(self, terms: CostTerms, leg: Leg | None = None) -> tuple[float, dict]:
        """Phi: the goodness of the segment (no route), or index * G_max + the goodness of
        the active leg (phase goals)."""
        if leg is None:
            return self.goodness(terms)
        g, parts = self.goodness(leg.terms, phase=leg.phase)
        parts["leg_goodness"] = g
        return leg.index * self.max_goodness + g, parts

    def progress(self, terms: CostTerms) -> float:
        return min(max(1.0 - terms.e_pos / self._start_error, 0.0), 1.0)

    def goodness(
        self, terms: CostTerms, phase: str | None = None
    ) -> tuple[float, dict[str, float]]:
        """Goodness G >= 0 of a state (fuzzy F in [0, 1]; URS: 1.5 m - e, >= 0) and its terms.

        `phase` (CFRS with phase goals): the latched phase picks the rule base instead of the
        progress and goal-distance signals."""
        kind = self.config.kind
        if kind == "urs":
            return max(URS_RANGE - terms.e_pose, 0.0), {}
        x = (terms.r_aff, terms.r_lim, terms.r_pos)
        if kind == "ufrs":
            r_t, f = self._single(*x)
            return f, {"r_t": r_t}
        if phase is None:
            f, w, per_phase = self._cascade(
                *x, progress=self.progress(terms), goal_distance=terms.e_pos
            )
        else:
            w = self._cascade.schedule.latched_weights(phase, terms.r_aff)
            f, w, per_phase = self._cascade.blend(x, w)
        out = {f"w_{p}": wp for p, wp in zip(PHASES, w, strict=True)}
        out["r_t"] = sum(wp * o[0] for wp, o in zip(w, per_phase, strict=True) if o is not None)
        return f, out

    def __call__(
        self, terms: CostTerms, success: bool, collision: bool, leg: Leg | None = None
    ) -> tuple[float, dict[str, float]]:
        """Reward of a step that ended in `terms` (and on `leg` of a route, if any)."""
        cfg = self.config
        f, parts = self.potential(terms, leg)
        if cfg.shaping == "potential":
            previous = f if self._previous_goodness is None else self._previous_goodness
            step = cfg.potential_scale * (cfg.gamma * f - previous)
        elif cfg.kind == "urs":
            pose_error = terms.e_pose if leg is None else leg.terms.e_pose
            step = -pose_error  # Eq. 2, with CostParams.rotation_weight's orientation term
        else:
            step = (f if leg is None else parts["leg_goodness"]) - 1.0
        self._previous_goodness = f
        terminal = (cfg.success_bonus if success else 0.0) - (
            cfg.collision_penalty if collision else 0.0
        )
        parts.update(
            {
                "goodness": f,
                "step": step,
                "terminal": terminal,
                "progress": self.progress(terms),
            }
        )
        return step + terminal, parts
