"""Rule-base files: a small documented TOML format, and the paper's three shipped phases.

Format (``format = "cfrs-rulebase-1"``)::

    format = "cfrs-rulebase-1"
    name = "start"
    description = "free text"

    [variables.r_aff]            # one table per variable
    polarity = "cost"            # "cost": best label at 0; "goodness": best label at 1
    peaks = [0.25, 0.5, 0.75]    # optional: the m - 2 interior peaks, strictly in (0, 1)
    labels = ["VG", "G", "M", "B", "VB"]   # optional: best first; the default is these five
    description = "free text"    # optional

    [[layers]]                   # evaluated in file order; later layers may read earlier outputs
    name = "layer1"
    rows = "r_lim"
    columns = "r_aff"
    output = "r_t"
    table = [                    # one row per `rows` label, one entry per `columns` label
      ["VG", "VG", "G", "M", "B"],
      ...
    ]

Every problem in a file is reported with the file, the layer, the row and column (with their
labels) and the offending value, so a hand-edited rule base fails where it is wrong.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from cfrs.fuzzy.membership import DEFAULT_INTERIOR_PEAKS, TriangularPartition
from cfrs.fuzzy.system import DEFAULT_LABELS, FuzzySystem, LinguisticVariable, RuleLayer

FORMAT = "cfrs-rulebase-1"
PHASES: tuple[str, ...] = ("start", "avoid", "align")
"""The paper's phases (Tables 2, 3, 4): start, mid-course obstacle avoidance, alignment."""


class RuleBaseError(ValueError):
    """A rule-base file or mapping that does not describe a valid system."""


def load_phase(phase: str) -> FuzzySystem:
    """One of the shipped rule bases: ``start`` (Table 2), ``avoid`` (3) or ``align`` (4)."""
    if phase not in PHASES:
        raise ValueError(f"unknown phase {phase!r}; choose one of {list(PHASES)}")
    text = resources.files("cfrs.fuzzy").joinpath("data", f"{phase}.toml").read_text("utf-8")
    return loads(text, source=f"<shipped {phase}.toml>")


def load(path: str | Path) -> FuzzySystem:
    """Read a rule-base TOML file; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise RuleBaseError(f"{path}: cannot read rule base: {exc.strerror or exc}") from None
    return loads(text, source=str(path))


def loads(text: str, source: str = "<string>") -> FuzzySystem:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RuleBaseError(f"{source}: not valid TOML: {exc}") from None
    return from_mapping(data, source)


def from_mapping(data: Mapping[str, Any], source: str = "<mapping>") -> FuzzySystem:
    """Build and validate a system from parsed TOML."""
    if data.get("format") != FORMAT:
        raise RuleBaseError(f"{source}: 'format' must be {FORMAT!r}, got {data.get('format')!r}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise RuleBaseError(f"{source}: 'name' must be a non-empty string")
    raw_vars = data.get("variables")
    if not isinstance(raw_vars, Mapping) or not raw_vars:
        raise RuleBaseError(f"{source}: no [variables.*] tables")
    variables = {vname: _variable(vname, spec, source) for vname, spec in raw_vars.items()}
    raw_layers = data.get("layers")
    if not isinstance(raw_layers, list) or not raw_layers:
        raise RuleBaseError(f"{source}: no [[layers]] tables")
    layers = tuple(_layer(i, spec, variables, source) for i, spec in enumerate(raw_layers))
    try:
        return FuzzySystem(name, variables, layers, str(data.get("description", "")))
    except ValueError as exc:
        raise RuleBaseError(f"{source}: {exc}") from None


def _variable(name: str, spec: Any, source: str) -> LinguisticVariable:
    where = f"{source}: variable {name!r}"
    if not isinstance(spec, Mapping):
        raise RuleBaseError(f"{where}: must be a table")
    unknown = set(spec) - {"polarity", "peaks", "labels", "description"}
    if unknown:
        raise RuleBaseError(f"{where}: unknown keys {sorted(unknown)}")
    labels = tuple(spec.get("labels", DEFAULT_LABELS))
    if not all(isinstance(lb, str) and lb for lb in labels):
        raise RuleBaseError(f"{where}: labels must be non-empty strings")
    peaks = spec.get("peaks", DEFAULT_INTERIOR_PEAKS if len(labels) == 5 else None)
    if peaks is None:
        raise RuleBaseError(f"{where}: 'peaks' is required for {len(labels)} labels")
    if not isinstance(peaks, list | tuple) or not all(
        isinstance(p, int | float) and not isinstance(p, bool) for p in peaks
    ):
        raise RuleBaseError(f"{where}: 'peaks' must be a list of numbers")
    if len(peaks) != len(labels) - 2:
        raise RuleBaseError(
            f"{where}: {len(labels)} labels need {len(labels) - 2} interior peaks, got {len(peaks)}"
        )
    try:
        partition = TriangularPartition.from_interior(peaks, name)
        return LinguisticVariable(
            name, spec.get("polarity"), partition, labels, str(spec.get("description", ""))
        )
    except ValueError as exc:
        raise RuleBaseError(f"{source}: {exc}") from None


def _layer(
    index: int, spec: Any, variables: Mapping[str, LinguisticVariable], source: str
) -> RuleLayer:
    if not isinstance(spec, Mapping):
        raise RuleBaseError(f"{source}: layers[{index}] must be a table")
    lname = spec.get("name", f"layer{index + 1}")
    where = f"{source}: layer {lname!r}"
    unknown = set(spec) - {"name", "rows", "columns", "output", "table"}
    if unknown:
        raise RuleBaseError(f"{where}: unknown keys {sorted(unknown)}")
    roles = {}
    for role in ("rows", "columns", "output"):
        vname = spec.get(role)
        if vname not in variables:
            raise RuleBaseError(
                f"{where}: {role} = {vname!r} is not a declared variable "
                f"(declared: {', '.join(variables)})"
            )
        roles[role] = variables[vname]
    rows, cols, out = roles["rows"], roles["columns"], roles["output"]
    table = spec.get("table")
    if not isinstance(table, list) or len(table) != len(rows.labels):
        raise RuleBaseError(
            f"{where}: table must have {len(rows.labels)} rows (one per {rows.name} label "
            f"{', '.join(rows.labels)})"
        )
    indices = []
    for i, row in enumerate(table):
        row_at = f"{where}, table row {i + 1} ({rows.name} = {rows.labels[i]})"
        if not isinstance(row, list) or len(row) != len(cols.labels):
            raise RuleBaseError(
                f"{row_at}: must list {len(cols.labels)} labels (one per {cols.name} label "
                f"{', '.join(cols.labels)})"
            )
        out_row = []
        for j, label in enumerate(row):
            if label not in out.labels:
                raise RuleBaseError(
                    f"{row_at}, column {j + 1} ({cols.name} = {cols.labels[j]}): unknown "
                    f"output label {label!r}; {out.name} takes {', '.join(out.labels)}"
                )
            out_row.append(out.labels.index(label))
        indices.append(tuple(out_row))
    try:
        return RuleLayer(lname, rows.name, cols.name, out.name, tuple(indices))
    except ValueError as exc:
        raise RuleBaseError(f"{source}: {exc}") from None


def dumps(system: FuzzySystem) -> str:
    """Write a system in the file format (`loads(dumps(s)) == s`)."""

    def q(s: str) -> str:
        return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'

    lines = [f"format = {q(FORMAT)}", f"name = {q(system.name)}"]
    if system.description:
        lines.append(f"description = {q(system.description)}")
    for var in system.variables.values():
        lines += ["", f"[variables.{var.name}]", f"polarity = {q(var.polarity)}"]
        lines.append("peaks = [" + ", ".join(repr(p) for p in var.partition.interior) + "]")
        lines.append("labels = [" + ", ".join(q(lb) for lb in var.labels) + "]")
        if var.description:
            lines.append(f"description = {q(var.description)}")
    for layer in system.layers:
        out = system.variables[layer.output]
        rows = system.variables[layer.rows]
        lines += [
            "",
            "[[layers]]",
            f"name = {q(layer.name)}",
            f"rows = {q(layer.rows)}",
            f"columns = {q(layer.columns)}",
            f"output = {q(layer.output)}",
            "table = [",
        ]
        for i, row in enumerate(layer.table):
            cells = ", ".join(f"{q(out.labels[v]):<4}" for v in row)
            lines.append(f"  [{cells}],  # {layer.rows} = {rows.labels[i]}")
        lines.append("]")
    return "\n".join(lines) + "\n"
