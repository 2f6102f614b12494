"""`cfrs.fuzzy`: a small, exact, fast Mamdani engine for hierarchical fuzzy rewards.

Pure NumPy; it imports nothing from the rest of cfrs, gymnasium, mujoco or torch and could be
published on its own. The model is data (`FuzzySystem`, read from TOML rule-base files); evaluating
it is a function over batches (`evaluate`) or a compiled scalar path (`ScalarEvaluator`).

    >>> from cfrs.fuzzy import load_phase, evaluate
    >>> start = load_phase("start")
    >>> round(float(evaluate(start, {"r_aff": 0.0, "r_lim": 0.0, "r_pos": 0.0}).output), 4)
    0.9097
"""

from cfrs.fuzzy.cascade import (
    CascadedSystem,
    CascadeOutput,
    PhaseSchedule,
    ScalarCascade,
    smoothstep,
)
from cfrs.fuzzy.inference import (
    FORMS,
    SystemOutput,
    aggregate,
    centroid_discrete,
    centroid_exact,
    evaluate,
)
from cfrs.fuzzy.membership import DEFAULT_INTERIOR_PEAKS, TriangularPartition, triangular
from cfrs.fuzzy.rulebase import PHASES, RuleBaseError, dumps, load, load_phase, loads
from cfrs.fuzzy.scalar import ScalarEvaluator
from cfrs.fuzzy.system import DEFAULT_LABELS, FuzzySystem, LinguisticVariable, RuleLayer

__all__ = [
    "DEFAULT_INTERIOR_PEAKS",
    "DEFAULT_LABELS",
    "FORMS",
    "PHASES",
    "CascadeOutput",
    "CascadedSystem",
    "FuzzySystem",
    "LinguisticVariable",
    "PhaseSchedule",
    "RuleBaseError",
    "RuleLayer",
    "ScalarCascade",
    "ScalarEvaluator",
    "SystemOutput",
    "TriangularPartition",
    "aggregate",
    "centroid_discrete",
    "centroid_exact",
    "dumps",
    "evaluate",
    "load",
    "load_phase",
    "loads",
    "smoothstep",
    "triangular",
]
