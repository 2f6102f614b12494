"""`cfrs fuzzy eval`: evaluate a shipped or user-given rule base on a CSV file."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from cfrs.atomic import atomic_open
from cfrs.configuration import ConfigError, UsageError
from cfrs.fuzzy import PHASES, FuzzySystem, evaluate, load, load_phase


@dataclass(frozen=True)
class FuzzyEvalConfig:
    """Evaluate a rule base row by row on a CSV of inputs; write the inputs plus every output."""

    input: Path
    """CSV with a header row and one column per system input (r_aff, r_lim, r_pos)."""
    output: Path
    """CSV to write: the input columns, then every layer's output (r_t, reward); an input
    column already named like an output is overwritten with the computed values."""
    phase: Literal["start", "avoid", "align"] | None = None
    """A shipped rule base (the paper's Tables 2-4). Give this or --rules."""
    rules: Path | None = None
    """A rule-base TOML file of your own (format: cfrs/fuzzy/rulebase.py)."""
    form: Literal["centroid", "weighted", "centroid_discrete"] = "centroid"
    """Inference form: exact Mamdani centroid, the Eq. 7 weighted average, or a sampled centroid."""
    resolution: int = 1001
    """Universe points for the centroid_discrete form."""
    out_of_range: Literal["clip", "raise"] = "clip"
    """What to do with inputs outside [0, 1]: clip them, or stop with an error."""


class FuzzyEvalResult(NamedTuple):
    rows: int
    """Data rows evaluated (blank rows are skipped)."""
    replaced: tuple[str, ...]
    """Input columns named like an output of the rule base (e.g. r_t from an earlier run):
    their values were replaced by the computed ones."""


def system_of(config: FuzzyEvalConfig) -> FuzzySystem:
    if (config.phase is None) == (config.rules is None):
        raise ConfigError(f"give exactly one of --phase ({'|'.join(PHASES)}) or --rules FILE")
    return load_phase(config.phase) if config.phase else load(config.rules)


def read_inputs(
    path: Path, names: tuple[str, ...], out_of_range: str = "clip"
) -> tuple[list[str], list[list[str]], dict]:
    """(header, data rows, input columns) of a CSV; errors name the file's own line numbers."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, row) for row in reader]  # line where the row ends
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise UsageError(f"{path}: cannot read input CSV: {why}") from None
    if not rows:
        raise UsageError(f"{path}: empty file, expected a header with columns {', '.join(names)}")
    header = [h.strip() for h in rows[0][1]]
    missing = [n for n in names if n not in header]
    if missing:
        raise UsageError(
            f"{path}: missing columns {missing}; the rule base takes {list(names)}, "
            f"the file has {header}"
        )
    data = [(line, r) for line, r in rows[1:] if any(c.strip() for c in r)]
    body = [r for _, r in data]
    columns = {}
    for name in names:
        j = header.index(name)
        values = np.empty(len(body))
        for i, (line, row) in enumerate(data):
            cell = row[j] if j < len(row) else ""
            try:
                values[i] = float(cell)
            except ValueError:
                raise UsageError(
                    f"{path}: line {line}, column {name!r}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(values[i]):
                raise UsageError(f"{path}: line {line}, column {name!r}: {cell!r} is not finite")
            if out_of_range == "raise" and not 0.0 <= values[i] <= 1.0:
                raise UsageError(
                    f"{path}: line {line}, column {name!r}: {name!r} has value {values[i]} "
                    "outside [0, 1] (--out-of-range clip clips it)"
                )
        columns[name] = values
    return header, body, columns


def run(config: FuzzyEvalConfig) -> FuzzyEvalResult:
    """Evaluate the rule base on every data row and write the output CSV (atomically).

    An input column that is named like one of the rule base's outputs (say r_t, in a file
    written by an earlier run) is not copied through beside the new values: its cells are
    overwritten with the computed ones, and the result names it (`FuzzyEvalResult.replaced`).
    """
    system = system_of(config)
    header, body, columns = read_inputs(config.input, system.inputs, config.out_of_range)
    out = evaluate(
        system, columns, config.form, resolution=config.resolution, out_of_range=config.out_of_range
    )
    outputs = [ly.output for ly in system.layers]
    replaced = tuple(n for n in outputs if n in header)
    added = [n for n in outputs if n not in header]
    at = {n: header.index(n) for n in replaced}
    with atomic_open(config.output, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header + added)
        for i, row in enumerate(body):
            cells = list(row) + [""] * (len(header) - len(row))
            for n, j in at.items():
                cells[j] = repr(float(out.values[n][i]))
            writer.writerow(cells + [repr(float(out.values[n][i])) for n in added])
    return FuzzyEvalResult(len(body), replaced)
