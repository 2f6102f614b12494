"""Two policies on the same layouts: which layouts each alone solves, and McNemar's exact test.

    .venv/bin/python benchmarks/paired_compare.py \
        benchmarks/reproduce_clutter_cpu/trials/CE1__student__0__f2a4d268f12f/result.json \
        benchmarks/reproduce_clutter_cpu/trials/CE1__student__0__fc1eef316c03/result.json \
        --json benchmarks/paired_ce1_s0.json

Each file is a `cfrs eval --json` output (its `records`) or a `cfrs reproduce` trial's
result.json (its `episodes`). Episodes are paired by layout seed, so the two must hold the
same layouts. Prints, overall and per obstacle count, the success and collision
counts of each, the layouts only one of them solves (or collides on) and the exact
two-sided McNemar p on those: a difference of two policies' rates on the same layouts is
judged by the layouts they disagree on, not by two independent intervals.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cfrs.atomic import atomic_write_text
from cfrs.evaluation.stats import mcnemar_exact, paired_outcomes


def episodes_of(path: Path) -> list[dict]:
    """The per-episode records of an eval JSON or a trial's result.json."""
    data = json.loads(path.read_text())
    records = data.get("records") or data.get("episodes")
    if not records:
        raise SystemExit(f"{path}: holds no episode records ('records' or 'episodes')")
    return records


def compare(first: list[dict], second: list[dict]) -> dict:
    """Success and collision of each and their paired disagreements (`paired_outcomes`
    matches the episodes by layout seed and refuses unpaired ones)."""
    out = {"episodes": len(first)}
    for what in ("success", "collision"):
        _, only_a, only_b, _ = paired_outcomes(first, second, key=what)
        out[what] = {
            "first": sum(bool(r[what]) for r in first),
            "second": sum(bool(r[what]) for r in second),
            "first_only": only_a,
            "second_only": only_b,
            "p": mcnemar_exact(only_a, only_b),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=Path)
    parser.add_argument("second", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    first, second = episodes_of(args.first), episodes_of(args.second)
    result = {"first": str(args.first), "second": str(args.second), "all": compare(first, second)}
    counts = sorted({int(r["n_obstacles"]) for r in first})
    for n in counts:
        at_n = [[r for r in rs if int(r["n_obstacles"]) == n] for rs in (first, second)]
        result[str(n)] = compare(*at_n)
    for name in ("all", *map(str, counts)):
        r = result[name]
        print(
            f"{name:>3} ({r['episodes']} episodes): "
            + "; ".join(
                f"{w} {r[w]['first']} vs {r[w]['second']}, only one: "
                f"{r[w]['first_only']} / {r[w]['second_only']} (p = {r[w]['p']:.3g})"
                for w in ("success", "collision")
            )
        )
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
