"""`cfrs fuzzy eval`: evaluate a shipped or user-given rule base on a CSV file."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from cfrs.atomic import atomic_open
from cfrs.fuzzy import PHASES, FuzzySystem, evaluate, load, load_phase


@dataclass(frozen=True)
class FuzzyEvalConfig:
    """Evaluate a rule base row by row on a CSV of inputs; write the inputs plus every output."""

    input: Path
    """CSV with a header row and one column per system input (r_aff, r_lim, r_pos)."""
    output: Path
    """CSV to write: the input columns, then every layer's output (r_t, reward)."""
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


def system_of(config: FuzzyEvalConfig) -> FuzzySystem:
    if (config.phase is None) == (config.rules is None):
        raise ValueError(f"give exactly one of --phase ({'|'.join(PHASES)}) or --rules FILE")
    return load_phase(config.phase) if config.phase else load(config.rules)


def read_inputs(path: Path, names: tuple[str, ...]) -> tuple[list[str], list[list[str]], dict]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read input CSV: {exc.strerror or exc}") from None
    if not rows:
        raise ValueError(f"{path}: empty file, expected a header with columns {', '.join(names)}")
    header = [h.strip() for h in rows[0]]
    missing = [n for n in names if n not in header]
    if missing:
        raise ValueError(
            f"{path}: missing columns {missing}; the rule base takes {list(names)}, "
            f"the file has {header}"
        )
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    columns = {}
    for name in names:
        j = header.index(name)
        values = np.empty(len(body))
        for i, row in enumerate(body):
            try:
                values[i] = float(row[j])
            except (IndexError, ValueError):
                cell = row[j] if j < len(row) else ""
                raise ValueError(
                    f"{path}: line {i + 2}, column {name!r}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(values[i]):
                raise ValueError(f"{path}: line {i + 2}, column {name!r}: {row[j]!r} is not finite")
        columns[name] = values
    return header, body, columns


def run(config: FuzzyEvalConfig) -> int:
    system = system_of(config)
    header, body, columns = read_inputs(config.input, system.inputs)
    out = evaluate(
        system, columns, config.form, resolution=config.resolution, out_of_range=config.out_of_range
    )
    added = [ly.output for ly in system.layers if ly.output not in header]
    with atomic_open(config.output, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header + added)
        for i, row in enumerate(body):
            writer.writerow(list(row) + [repr(float(out.values[n][i])) for n in added])
    return len(body)
