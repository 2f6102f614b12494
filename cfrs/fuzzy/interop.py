"""Export to scikit-fuzzy, the independent reference implementation the tests compare against.

scikit-fuzzy is optional (a test dependency): it is imported only when these are called.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cfrs.fuzzy.system import FuzzySystem, RuleLayer


def layer_to_skfuzzy(system: FuzzySystem, layer: RuleLayer, resolution: int = 1001) -> Any:
    """One layer as a `skfuzzy.control.ControlSystem` (min AND, max aggregation, centroid)."""
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    universe = np.linspace(0.0, 1.0, resolution)
    terms = {}
    for role, name in (("rows", layer.rows), ("columns", layer.columns), ("output", layer.output)):
        var = system.variables[name]
        node = (
            ctrl.Consequent(universe, name) if role == "output" else ctrl.Antecedent(universe, name)
        )
        if role == "output":
            node.defuzzify_method = "centroid"
        for i, label in enumerate(var.labels):
            a, b, c = var.partition.set_function(var.set_of_label(i))
            node[label] = fuzz.trimf(universe, [a, b, c])
        terms[role] = (node, var)
    (rows, rvar), (cols, cvar), (out, ovar) = terms["rows"], terms["columns"], terms["output"]
    rules = [
        ctrl.Rule(rows[rvar.labels[i]] & cols[cvar.labels[j]], out[ovar.labels[layer.table[i][j]]])
        for i in range(len(rvar.labels))
        for j in range(len(cvar.labels))
    ]
    return ctrl.ControlSystem(rules)


class SkfuzzyHierarchy:
    """Evaluate a whole hierarchy through scikit-fuzzy simulations, layer by layer."""

    def __init__(self, system: FuzzySystem, resolution: int = 1001):
        self.system = system
        self._controls = [(ly, layer_to_skfuzzy(system, ly, resolution)) for ly in system.layers]
        # scikit-fuzzy resets a simulation (dropping an input) when it switches between scalar
        # and array inputs, so keep one set of simulations per mode.
        self._sims: dict[bool, list] = {}

    def __call__(self, **inputs: Any) -> dict[str, Any]:
        from skfuzzy import control as ctrl

        is_array = any(np.ndim(v) > 0 for v in inputs.values())
        if is_array not in self._sims:
            self._sims[is_array] = [
                (ly, ctrl.ControlSystemSimulation(cs)) for ly, cs in self._controls
            ]
        values = dict(inputs)
        for layer, sim in self._sims[is_array]:
            sim.input[layer.rows] = values[layer.rows]
            sim.input[layer.columns] = values[layer.columns]
            sim.compute()
            values[layer.output] = sim.output[layer.output]
        return values
