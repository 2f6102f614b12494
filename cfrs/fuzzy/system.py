"""The fuzzy system as data: linguistic variables, 2-input rule layers, hierarchical systems.

Nothing here evaluates anything (that is `inference`); these objects are what a rule-base file
describes, validated once on construction so that evaluation can trust them.

Labels are semantic and listed best first (VG, G, M, B, VB). A variable's polarity says where
"best" lies on [0, 1]: a *cost* has its best label at 0 (the inputs r_aff, r_lim, r_pos), a
*goodness* has it at 1 (the intermediate r_t and the reward).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

import numpy as np

from cfrs.fuzzy.membership import DEFAULT_INTERIOR_PEAKS, TriangularPartition

Polarity = Literal["cost", "goodness"]
DEFAULT_LABELS: tuple[str, ...] = ("VG", "G", "M", "B", "VB")


@dataclass(frozen=True)
class LinguisticVariable:
    """A variable on [0, 1] with labels (best first) mapped onto a triangular partition."""

    name: str
    polarity: Polarity
    partition: TriangularPartition = field(
        default_factory=lambda: TriangularPartition((0.0, *DEFAULT_INTERIOR_PEAKS, 1.0))
    )
    labels: tuple[str, ...] = DEFAULT_LABELS
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        if self.polarity not in ("cost", "goodness"):
            raise ValueError(
                f"variable {self.name!r}: polarity must be 'cost' or 'goodness', "
                f"got {self.polarity!r}"
            )
        if len(set(self.labels)) != len(self.labels):
            raise ValueError(f"variable {self.name!r}: duplicate labels in {self.labels}")
        if len(self.labels) != self.partition.size:
            raise ValueError(
                f"variable {self.name!r}: {len(self.labels)} labels but "
                f"{self.partition.size} membership functions"
            )

    def set_of_label(self, label_index: int) -> int:
        """Index (in peak order) of the membership function carrying a label."""
        m = self.partition.size
        return label_index if self.polarity == "cost" else m - 1 - label_index

    def label_index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise ValueError(
                f"variable {self.name!r}: unknown label {label!r}; expected one of "
                f"{', '.join(self.labels)}"
            ) from None

    def label_peak(self, label: str) -> float:
        return self.partition.peaks[self.set_of_label(self.label_index(label))]


@dataclass(frozen=True)
class RuleLayer:
    """One two-input Mamdani layer: a full table `rows x columns -> output` of label indices.

    `table[i][j]` is the output label index for the i-th label of `rows` and the j-th label of
    `columns` (labels best first, as the paper's tables are printed). One rule per cell.
    """

    name: str
    rows: str
    columns: str
    output: str
    table: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "table", tuple(tuple(int(v) for v in row) for row in self.table))
        if self.rows == self.columns:
            raise ValueError(f"layer {self.name!r}: rows and columns are the same variable")
        if self.output in (self.rows, self.columns):
            raise ValueError(f"layer {self.name!r}: output {self.output!r} is also an input")

    @property
    def n_rules(self) -> int:
        return sum(len(row) for row in self.table)

    def output_sets(self, variables: Mapping[str, LinguisticVariable]) -> np.ndarray:
        """The table re-indexed by membership-function (peak) order on all three variables."""
        row_var, col_var, out_var = (variables[n] for n in (self.rows, self.columns, self.output))
        m_r, m_c = row_var.partition.size, col_var.partition.size
        sets = np.empty((m_r, m_c), dtype=np.intp)
        for i in range(m_r):
            for j in range(m_c):
                sets[row_var.set_of_label(i), col_var.set_of_label(j)] = out_var.set_of_label(
                    self.table[i][j]
                )
        return sets


@dataclass(frozen=True)
class FuzzySystem:
    """A hierarchy of two-input layers; each layer reads system inputs or earlier outputs.

    The paper's system (Fig. 4) has two layers: (r_aff, r_lim) -> r_t, then (r_t, r_pos) ->
    reward, 25 + 25 = 50 rules instead of 5^3 = 125.
    """

    name: str
    variables: Mapping[str, LinguisticVariable]
    layers: tuple[RuleLayer, ...]
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "variables", MappingProxyType(dict(self.variables)))
        object.__setattr__(self, "layers", tuple(self.layers))
        where = f"rule base {self.name!r}"
        if not self.layers:
            raise ValueError(f"{where}: no layers")
        for key, var in self.variables.items():
            if key != var.name:
                raise ValueError(f"{where}: variable stored as {key!r} is named {var.name!r}")
        produced: set[str] = set()
        for layer in self.layers:
            for role in ("rows", "columns", "output"):
                if getattr(layer, role) not in self.variables:
                    raise ValueError(
                        f"{where}: layer {layer.name!r} {role} variable "
                        f"{getattr(layer, role)!r} is not declared"
                    )
            if layer.output in produced:
                raise ValueError(f"{where}: {layer.output!r} is produced by two layers")
            for inp in (layer.rows, layer.columns):
                later = [ly.name for ly in self.layers if ly.output == inp]
                if later and inp not in produced:
                    raise ValueError(
                        f"{where}: layer {layer.name!r} reads {inp!r} before layer "
                        f"{later[0]!r} computes it"
                    )
            produced.add(layer.output)
            rows, cols = self.variables[layer.rows], self.variables[layer.columns]
            out = self.variables[layer.output]
            if len(layer.table) != len(rows.labels) or any(
                len(r) != len(cols.labels) for r in layer.table
            ):
                raise ValueError(
                    f"{where}: layer {layer.name!r} table must be {len(rows.labels)} x "
                    f"{len(cols.labels)} ({layer.rows} x {layer.columns})"
                )
            if any(not 0 <= v < len(out.labels) for r in layer.table for v in r):
                raise ValueError(f"{where}: layer {layer.name!r} has an output label out of range")
        consumed = {n for ly in self.layers for n in (ly.rows, ly.columns)}
        dangling = [ly.output for ly in self.layers[:-1] if ly.output not in consumed]
        if dangling:
            raise ValueError(f"{where}: outputs {dangling} are computed but never used")

    @property
    def inputs(self) -> tuple[str, ...]:
        """System inputs in order of first use (layer by layer, columns before rows)."""
        produced = {ly.output for ly in self.layers}
        seen: list[str] = []
        for ly in self.layers:
            for n in (ly.columns, ly.rows):
                if n not in produced and n not in seen:
                    seen.append(n)
        return tuple(seen)

    @property
    def output(self) -> str:
        return self.layers[-1].output

    @property
    def n_rules(self) -> int:
        return sum(ly.n_rules for ly in self.layers)

    def with_peaks(self, peaks: Mapping[str, Sequence[float]]) -> FuzzySystem:
        """A copy with some variables' interior peaks replaced (e.g. for tuning a, b, c)."""
        unknown = set(peaks) - set(self.variables)
        if unknown:
            raise ValueError(f"rule base {self.name!r}: no variables {sorted(unknown)}")
        variables = {
            name: (
                LinguisticVariable(
                    name,
                    var.polarity,
                    TriangularPartition.from_interior(peaks[name], name),
                    var.labels,
                    var.description,
                )
                if name in peaks
                else var
            )
            for name, var in self.variables.items()
        }
        return FuzzySystem(self.name, variables, self.layers, self.description)
