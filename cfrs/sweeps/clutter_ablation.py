"""The cluttered cell's reward ablation in numbers and in words, for `cfrs.sweeps.clutter_report`.

Per segment, arm (URS, UFRS, CFRS, each with phase goals) and seed, from the trials'
result.json: env steps to 80 % and to 95 % validation success (the first periodic
validation, eval_history.jsonl, at or above it; None when none is: "never" within the
budget), the training episodes' collisions in all and per block of env steps (metrics.jsonl's
spans, `trial_runner.training_curve`), the held-out outcome rates; pooled over seeds the
collisions and outcome rates, with 95 % Wilson intervals. `verdict` turns them into words:
which of the paper's orderings CFRS > UFRS > URS hold, on how many seeds, with which pooled
intervals. Smaller is better in every criterion, a run that never converges is slower than
any that does, and a tie counts against an ordering.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cfrs.evaluation.stats import outcome_rates, wilson_interval
from cfrs.sweeps.clutter_trials import (
    ABLATION_ARMS,
    ALL_OBSTACLES_ARM,
    CHAIN_ARM,
    FINETUNE_ARM,
    STUDENT_ARM,
)
from cfrs.sweeps.trials import Planned

THRESHOLDS = (0.8, 0.95)
"""Validation success rates whose first crossing measures convergence."""
BLOCKS = 5
"""Blocks of env steps of the training-collision table (each a fifth of the budget)."""
SEGMENT_LABELS = {"reach": "CL1", "transfer": "CL2", "return": "CL3"}
ARM_NAMES = {
    "urs_pg": "URS",
    "ufrs_pg": "UFRS",
    "cfrs_pg": "CFRS",
    ALL_OBSTACLES_ARM: "CFRS, obstacles all",
    STUDENT_ARM: "RGB-D student (distilled)",
    FINETUNE_ARM: "RGB-D student, RL fine-tuned",
    CHAIN_ARM: "chain of the CFRS runs",
    "route": "blind route follower",
    "ompl": "OMPL RRT-Connect",
}
ORDER = ("cfrs_pg", "ufrs_pg", "urs_pg")
"""The paper's ranking, best first: CFRS > UFRS > URS."""
PAIRS = (("cfrs_pg", "ufrs_pg"), ("ufrs_pg", "urs_pg"), ("cfrs_pg", "urs_pg"))

Plan = list[Planned]
Results = dict[str, dict[str, Any]]


def pct(rate: float | None) -> str:
    return "–" if rate is None or rate != rate else f"{100 * rate:.1f} %"


def ci(interval: list[float] | None) -> str:
    return "" if interval is None else f" [{100 * interval[0]:.1f}, {100 * interval[1]:.1f}]"


def kilo(step: int) -> str:
    """Env steps as the report prints them: 15000 as 15 k."""
    return f"{step / 1000:g} k" if step >= 1000 else str(step)


def steps_to(validation: list[dict[str, Any]], threshold: float) -> int | None:
    """Env step of the first validation whose success rate is at or above `threshold`; None
    when none is (never, within the run's budget)."""
    return next((int(v["step"]) for v in validation if v["success_rate"] >= threshold), None)


def curve_counts(curve: list[dict[str, Any]]) -> tuple[int, int]:
    """(episodes, collisions) of a training curve's spans (`trial_runner.training_curve`)."""
    episodes = sum(int(p["episodes"]) for p in curve)
    return episodes, sum(round(p["collision"] * p["episodes"]) for p in curve)


def collision_blocks(curve: list[dict[str, Any]], total: int) -> list[dict[str, int]]:
    """The training curve's episodes and collisions in `BLOCKS` equal blocks of env steps
    (each span counted in the block its end step falls in)."""
    width = total / BLOCKS
    blocks = [
        {"start": round(k * width), "end": round((k + 1) * width), "episodes": 0, "collisions": 0}
        for k in range(BLOCKS)
    ]
    for point in curve:
        k = min(max(int((point["step"] - 1) // width), 0), BLOCKS - 1)
        blocks[k]["episodes"] += int(point["episodes"])
        blocks[k]["collisions"] += round(point["collision"] * point["episodes"])
    return blocks


def _rate(collisions: int, episodes: int) -> dict[str, Any]:
    return {
        "episodes": episodes,
        "collisions": collisions,
        "rate": collisions / episodes if episodes else None,
        "ci95": list(wilson_interval(collisions, episodes)) if episodes else None,
    }


def ablation(plan: Plan, results: Results) -> dict[str, dict[str, Any]]:
    """The reward ablation per segment: per arm and seed, steps to each of `THRESHOLDS`
    (None: never; "unknown" without validations), training collisions (in all and per
    block), held-out outcome rates; pooled over seeds the collisions and outcome rates."""
    out: dict[str, dict[str, Any]] = {}
    for segment, label in SEGMENT_LABELS.items():
        arms: dict[str, Any] = {}
        total = next((t.total_steps for t in plan if t.label == label), 0)
        for arm in ABLATION_ARMS:
            seeds: dict[int, Any] = {}
            for t in plan:
                r = results.get(t.trial_id)
                if (t.label, t.arm) != (label, arm) or r is None:
                    continue
                validation = r.get("validation") or []
                episodes, collisions = curve_counts(r["curve"])
                held_out = outcome_rates(r["episodes"])
                seeds[t.seed] = {
                    "steps_to": {
                        str(x): steps_to(validation, x) if validation else "unknown"
                        for x in THRESHOLDS
                    },
                    "learning_aids": r.get("learning_aids"),
                    "training_collisions": _rate(collisions, episodes),
                    "blocks": collision_blocks(r["curve"], t.total_steps),
                    "held_out": held_out,
                    "held_out_collisions": _rate(held_out["collisions"], held_out["episodes"]),
                    "episodes": r["episodes"],
                }
            if not seeds:
                continue
            runs = list(seeds.values())
            blocks = [dict(b) for b in runs[0]["blocks"]]
            for k, block in enumerate(blocks):
                for key in ("episodes", "collisions"):
                    block[key] = sum(s["blocks"][k][key] for s in runs)
            held_out = outcome_rates([e for s in runs for e in s.pop("episodes")])
            arms[arm] = {
                "seeds": dict(sorted(seeds.items())),
                "training_collisions": _rate(
                    sum(s["training_collisions"]["collisions"] for s in runs),
                    sum(s["training_collisions"]["episodes"] for s in runs),
                ),
                "blocks": blocks,
                "held_out": held_out,
                "held_out_collisions": _rate(held_out["collisions"], held_out["episodes"]),
            }
        out[segment] = {"label": label, "total_steps": total, "arms": arms}
    return out


# ---- the verdict ----------------------------------------------------------------------------


def _better(a: float | None, b: float | None) -> bool:
    """Whether value `a` beats `b` (smaller; None: never, worse than any value)."""
    return (a if a is not None else np.inf) < (b if b is not None else np.inf)


def _agreement(values: dict[str, dict[int, float | None]]) -> tuple[int, int, dict]:
    """Over the seeds every arm of `ORDER` has: (seeds on which the whole ordering holds,
    seeds, per pair the seeds on which its first beats its second)."""
    seeds = sorted(set.intersection(*(set(values.get(arm, {})) for arm in ORDER)))
    pairs = {p: sum(_better(values[p[0]][s], values[p[1]][s]) for s in seeds) for p in PAIRS}
    whole = sum(
        _better(values["cfrs_pg"][s], values["ufrs_pg"][s])
        and _better(values["ufrs_pg"][s], values["urs_pg"][s])
        for s in seeds
    )
    return whole, len(seeds), pairs


def _holds(whole: int, n: int) -> str:
    if whole == n:
        return f"**holds** on every seed ({n} of {n})"
    if whole == 0:
        return f"**does not hold** on any seed (0 of {n})"
    return f"**holds on {whole} of {n} seeds** only"


def _pairs_text(pairs: dict, n: int, verb: str) -> str:
    return ", ".join(
        f"{ARM_NAMES[a]} {verb} {ARM_NAMES[b]} on {k} of {n}" for (a, b), k in pairs.items()
    )


def steps_text(v: int | str | None) -> str:
    if v == "unknown":
        return "–"
    return "never" if v is None else kilo(int(v))


def _criteria(arms: dict[str, Any]) -> list[tuple[str, str, dict, dict | None]]:
    """Per criterion of the paper's ordering: (name, verb, per arm of `ORDER` its value per
    seed, smaller being better, per arm its pooled rate and interval or None)."""
    seeds = {a: arms[a]["seeds"] for a in ORDER}
    out: list[tuple[str, str, dict, dict | None]] = [
        (
            f"env steps to {100 * x:.0f} % validation success",
            "before",
            {a: {s: v["steps_to"][str(x)] for s, v in seeds[a].items()} for a in ORDER},
            None,
        )
        for x in THRESHOLDS
    ]
    out.append(
        (
            "training collision rate",
            "below",
            {a: {s: v["training_collisions"]["rate"] for s, v in seeds[a].items()} for a in ORDER},
            {a: arms[a]["training_collisions"] for a in ORDER},
        )
    )
    out.append(
        (
            "held-out collision rate",
            "below",
            {a: {s: v["held_out_collisions"]["rate"] for s, v in seeds[a].items()} for a in ORDER},
            {a: arms[a]["held_out_collisions"] for a in ORDER},
        )
    )
    return out


def _pooled_text(pooled: dict[str, dict[str, Any]]) -> str:
    """The pooled rates of `ORDER` and whether they order, and their intervals separate them."""
    rates = [pooled[a]["rate"] for a in ORDER]
    cis = [pooled[a]["ci95"] for a in ORDER]
    values = ", ".join(
        f"{ARM_NAMES[a]} {pct(pooled[a]['rate'])}{ci(pooled[a]['ci95'])}" for a in ORDER
    )
    ordered = _better(rates[0], rates[1]) and _better(rates[1], rates[2])
    apart = all(cis[k] is not None and cis[k + 1] is not None and cis[k][1] < cis[k + 1][0]
                for k in (0, 1))  # fmt: skip
    if ordered and apart:
        return f"pooled {values}: the ordering holds, the intervals apart"
    if ordered:
        return f"pooled {values}: the ordering holds on the point estimates, the intervals overlap"
    return f"pooled {values}: the ordering does not hold"


def _value_text(v: Any, steps: bool) -> str:
    return steps_text(v) if steps else pct(v)


def verdict(numbers: dict[str, dict[str, Any]]) -> tuple[list[str], list[tuple[str, str, str]]]:
    """A paragraph per segment on the paper's orderings CFRS > UFRS > URS (fewer env steps to
    80 % and to 95 % validation success; lower training and held-out collision rates), and
    per (segment, criterion) whether the ordering holds on every seed, some or none."""
    lines, tally = [], []
    for segment, seg in numbers.items():
        if any(arm not in seg["arms"] for arm in ORDER):
            lines.append(f"- **{segment}**: not judged (an arm has no finished trial yet).")
            continue
        parts = []
        for name, verb, values, pooled in _criteria(seg["arms"]):
            if any(v == "unknown" for per_seed in values.values() for v in per_seed.values()):
                parts.append(f"{name}: not judged (no validation history)")
                tally.append((segment, name, "not judged"))
                continue
            whole, n, pairs = _agreement(values)
            if n == 0:
                parts.append(f"{name}: not judged (no seed has all three arms done)")
                tally.append((segment, name, "not judged"))
                continue
            shown = sorted(set.intersection(*(set(values[a]) for a in ORDER)))
            per_seed = "; ".join(
                f"seed {s} " + " / ".join(_value_text(values[a][s], pooled is None) for a in ORDER)
                for s in shown
            )
            text = (
                f"{name} (CFRS / UFRS / URS: {per_seed}): per seed the ordering "
                f"{_holds(whole, n)} ({_pairs_text(pairs, n, verb)})"
            )
            if pooled is not None:
                text += f"; {_pooled_text(pooled)}"
            parts.append(text)
            tally.append((segment, name, _tally(whole, n)))
        lines.append(f"- **{segment}** ({seg['label']}): " + "; ".join(parts) + ".")
    return lines, tally


def _tally(whole: int, n: int) -> str:
    return "every seed" if whole == n else ("no seed" if whole == 0 else "some seeds")


def summary(tally: list[tuple[str, str, str]]) -> str:
    """One sentence over `verdict`'s tally: in how many (segment, criterion) pairs the
    ordering holds on every seed, on some, on none (those named)."""
    judged = [t for t in tally if t[2] != "not judged"]
    if not judged:
        return "No ordering could be judged yet."
    named = {
        v: [f"{seg}: {crit}" for seg, crit, w in judged if w == v]
        for v in ("every seed", "some seeds", "no seed")
    }
    counts = "; ".join(
        f"on {v} in {len(pairs)}"
        + (f" ({', '.join(pairs)})" if pairs and v != "some seeds" else "")
        for v, pairs in named.items()
    )
    return (
        f"In all, of the {len(judged)} (segment, criterion) pairs judged, the paper's ordering "
        f"CFRS > UFRS > URS holds {counts}."
    )
