"""report.md and its figures for `cfrs reproduce --cell cluttered`: Table 6 and the reward
ablation in the cluttered cell, from the trials' results.

A function of the plan and the trials' result.json contents alone (no model, no env), as
`cfrs.sweeps.reproduce_report` is for the paper cell, so a report can be redrawn at any time
and tested on synthetic results. Rates carry 95 % Wilson intervals (`stats.outcome_rates`),
per seed and pooled over seeds.

- Table 6 in the cluttered cell: success and collision rate by obstacle count for CFRS with
  the whole obstacle set in the state, CFRS on the localized state (the paper's BS row), the
  RGB-D student and its RL fine-tuning (end to end), the full task as the chain of each
  seed's CFRS runs, the blind route follower (the floor) and OMPL (the ceiling); whether end
  to end degrades less with the count than the localized baseline, and whether RL improves
  the student (paired on the same layouts, McNemar's exact test).
- The reward ablation per segment (URS, UFRS, CFRS, each with phase goals and the recipe's
  reward route; `cfrs.sweeps.clutter_ablation`): env steps to 80 % and to 95 % validation
  success, the training episodes' collision rate per block of env steps (Fig. 11), held-out
  success and collisions, and the verdict generated from those numbers: which of the
  paper's orderings CFRS > UFRS > URS hold, on how many seeds, with which intervals.

Written atomically into the output folder: report.md, results.json (per trial, the numbers
the report is made of) and `FIGURES`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cfrs.atomic import atomic_savefig
from cfrs.evaluation.protocol import PAPER_TABLE6
from cfrs.evaluation.stats import (
    difference_interval,
    mcnemar_exact,
    outcome_rates,
    paired_outcomes,
)
from cfrs.sweeps.clutter_ablation import (
    ARM_NAMES,
    SEGMENT_LABELS,
    THRESHOLDS,
    Plan,
    Results,
    ablation,
    ci,
    kilo,
    pct,
    steps_text,
    steps_to,
    summary,
    verdict,
)
from cfrs.sweeps.clutter_trials import (
    ABLATION_ARMS,
    ALL_OBSTACLES_ARM,
    BUILTIN_ARMS,
    CHAIN_ARM,
    CLUTTER_SCALES,
    FINETUNE_ARM,
    LOCALIZED_ARM,
    STUDENT_ARM,
)
from cfrs.sweeps.reproduce_report import (
    plot_curves,
    pyplot,
    trial_numbers,
    trial_status,
    write_results,
)
from cfrs.sweeps.trials import CLUTTER_LABELS, EVAL_OBSTACLES, Trial

FIGURES = ("clutter_table6.png", "clutter_convergence.png", "clutter_collisions.png")
TABLE6_ROWS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("CFRS, obstacles all", ALL_OBSTACLES_ARM, ("CL1", "CL2", "CL3")),
    ("CFRS, localized (the paper's BS row)", LOCALIZED_ARM, ("CL1", "CL2", "CL3")),
    ("end to end: RGB-D student of the obstacle-set reach", STUDENT_ARM, ("CE1",)),
    ("end to end, RL fine-tuned: the student trained on by TD3 with CFRS", FINETUNE_ARM, ("CE1",)),
    ("full task: chain of the CFRS runs", CHAIN_ARM, ("CL0",)),
    ("blind route follower (floor)", "route", ("CL1", "CL2", "CL3")),
    ("OMPL RRT-Connect (ceiling)", "ompl", ("CL1", "CL2", "CL3")),
)
"""Table 6's rows: name, arm, the labels whose episodes it pools."""
PAPER_ROWS = {LOCALIZED_ARM: "baseline", STUDENT_ARM: "end-to-end"}
"""The paper cell's Table 6 row printed beneath a row of ours, for reference."""
COLUMNS = tuple(str(n) for n in EVAL_OBSTACLES)


# ---- numbers --------------------------------------------------------------------------------


def by_count(episodes: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Outcome rates with Wilson intervals per obstacle count ("3" ... "7") and of all ("all")."""
    cells = {n: outcome_rates([e for e in episodes if str(e["n_obstacles"]) == n]) for n in COLUMNS}
    cells = {n: c for n, c in cells.items() if c["episodes"]}
    if episodes:
        cells["all"] = outcome_rates(episodes)
    return cells


def table6_rows(plan: Plan, results: Results) -> list[dict[str, Any]]:
    """Table 6's rows: per row its cells per seed (episodes of its labels pooled per seed)
    and pooled over seeds; a built-in policy has no seed, only the pool."""
    out = []
    for name, arm, labels in TABLE6_ROWS:
        per_seed: dict[int | None, list[dict[str, Any]]] = {}
        used: dict[int | None, list[str]] = {}
        aids: list[list[str] | None] = []
        for t in plan:
            if t.arm != arm or t.label not in labels:
                continue
            aids.append(t.describe()["learning_aids"])
            r = results.get(t.trial_id)
            if r is not None:
                per_seed.setdefault(t.seed, []).extend(r["episodes"])
                used.setdefault(t.seed, []).append(t.label)
        pooled = [e for episodes in per_seed.values() for e in episodes]
        seeds = sorted(s for s in per_seed if s is not None)
        out.append(
            {
                "name": name,
                "arm": arm,
                "labels": sorted({label for ls in used.values() for label in ls}),
                "learning_aids": None if None in aids else sorted({a for x in aids for a in x}),
                "trained": arm not in BUILTIN_ARMS,
                "seeds": {
                    s: {"from": sorted(used[s]), "cells": by_count(per_seed[s])} for s in seeds
                },
                "pooled": by_count(pooled),
            }
        )
    return out


# ---- markdown -------------------------------------------------------------------------------


def _aids(aids: list[str] | None, trained: bool = True) -> str:
    if not trained:
        return "n/a (not learned)"
    return "unknown" if aids is None else (" ".join(aids) if aids else "none")


def _cell(c: dict[str, Any] | None) -> str:
    if c is None:
        return "–"
    return (
        f"{pct(c['success_rate'])} ({c['successes']}/{c['episodes']}){ci(c['success_ci95'])}"
        f"<br>coll. {pct(c['collision_rate'])}{ci(c['collision_ci95'])}"
    )


def _count(c: dict[str, Any] | None, key: str = "collisions") -> str:
    if c is None or not c["episodes"]:
        return "–"
    return f"{pct(c[key] / c['episodes'])} ({c[key]}/{c['episodes']})"


def degradation(row: dict[str, Any], fewest: str = COLUMNS[0], most: str = COLUMNS[-1]):
    """A Table 6 row's drop in pooled success from `fewest` to `most` obstacles: ``(drop,
    lo, hi)`` with Newcombe's 95 % interval (`stats.difference_interval`); None without
    episodes at both counts."""
    a, b = row["pooled"].get(fewest), row["pooled"].get(most)
    if a is None or b is None:
        return None
    return difference_interval(a["successes"], a["episodes"], b["successes"], b["episodes"])


DEGRADATION_ROWS: tuple[tuple[str, str, str], ...] = (
    ("end to end: the RGB-D student (CE1)", STUDENT_ARM, "CE1"),
    ("end to end, RL fine-tuned (CE1)", FINETUNE_ARM, "CE1"),
    ("CFRS, localized, on the reach (CL1)", LOCALIZED_ARM, "CL1"),
    ("CFRS, obstacles all, on the reach (CL1)", ALL_OBSTACLES_ARM, "CL1"),
)
"""The rows the end-to-end claim is judged on: all on the reach, the student's segment."""


def reach_rows(plan: Plan, results: Results) -> list[dict[str, Any]]:
    """`DEGRADATION_ROWS` as Table 6 rows (name, arm, pooled cells), seeds pooled."""
    rows = []
    for name, arm, label in DEGRADATION_ROWS:
        episodes = [
            e
            for t in plan
            if (t.arm, t.label) == (arm, label) and t.trial_id in results
            for e in results[t.trial_id]["episodes"]
        ]
        rows.append({"name": name, "arm": arm, "pooled": by_count(episodes)})
    return rows


def degradation_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The paper's claim that end to end degrades less with the obstacle count than the
    localized baseline (Table 6: 94.0 to 87.6 % against 89.2 to 51.3 %), tested on the
    pooled drops from 3 to 7 obstacles of `reach_rows`: it holds where the student's
    interval lies wholly below the baseline's, fails where wholly above, and is undecided
    where they overlap."""
    drops = {row["arm"]: (row["name"], degradation(row)) for row in rows}
    lines = [
        "### Does end to end degrade less with the obstacle count?",
        "",
        "Drop in pooled success from 3 to 7 obstacles on the reach (the student's segment), "
        "in points, with Newcombe's 95 % interval for a difference of two proportions. The "
        "paper (its own cell): end to end 6.4 points (94.0 to 87.6 %), the localized baseline "
        "37.9 (89.2 to 51.3 %).",
        "",
    ]
    for arm in (STUDENT_ARM, FINETUNE_ARM, LOCALIZED_ARM, ALL_OBSTACLES_ARM):
        name, drop = drops[arm]
        text = "not measured" if drop is None else _points(drop)
        lines.append(f"- {name}: {text}")
    base = drops[LOCALIZED_ARM][1]
    verdicts = [
        f"Verdict, {who}: {_claim(drops[arm][1], base, who)}"
        for arm, who in ((STUDENT_ARM, "the student"), (FINETUNE_ARM, "the fine-tuned student"))
    ]
    return [*lines, "", *verdicts, ""]


def _claim(drop, base, who: str) -> str:
    """Whether `drop` (end to end) is smaller than the localized baseline's `base`."""
    if drop is None or base is None:
        return "not yet measured (both rows need episodes at 3 and at 7)."
    if drop[2] < base[1]:
        return f"**holds**: {who}'s drop lies wholly below the baseline's."
    if drop[1] > base[2]:
        return f"**does not hold**: {who}'s drop lies wholly above the baseline's."
    return "**undecided**: the two intervals overlap at these sample sizes."


def fine_tune_pairs(plan: Plan, results: Results) -> list[dict[str, Any]]:
    """Per seed with both done, the student (CE1 student) against its RL fine-tuning (CE1
    student_rl) on the same held-out layouts: their outcome rates, the layouts each alone
    solved or collided on, and McNemar's exact p of each; then all seeds pooled."""

    def episodes(arm: str) -> dict[int, list[dict[str, Any]]]:
        return {
            t.seed: results[t.trial_id]["episodes"]
            for t in plan
            if (t.label, t.arm) == ("CE1", arm) and t.trial_id in results
        }

    before, after = episodes(STUDENT_ARM), episodes(FINETUNE_ARM)
    seeds = sorted(set(before) & set(after))
    groups = [(str(s), before[s], after[s]) for s in seeds]
    if len(seeds) > 1:
        pooled = [
            [e | {"seed": (s, e["seed"])} for s in seeds for e in d[s]] for d in (before, after)
        ]
        groups.append(("pooled", *pooled))
    rows = []
    for name, a, b in groups:
        _, student_only, tuned_only, _ = paired_outcomes(a, b)
        _, student_collided, tuned_collided, _ = paired_outcomes(a, b, key="collision")
        rows.append(
            {
                "seed": name,
                "before": outcome_rates(a),
                "after": outcome_rates(b),
                "success": {"student_only": student_only, "fine_tuned_only": tuned_only,
                            "p": mcnemar_exact(student_only, tuned_only)},
                "collision": {"student_only": student_collided,
                              "fine_tuned_only": tuned_collided,
                              "p": mcnemar_exact(student_collided, tuned_collided)},
            }
        )  # fmt: skip
    return rows


def fine_tune_lines(plan: Plan, results: Results) -> list[str]:
    """Issue 29's before and after: does RL with the cascaded fuzzy reward keep or improve
    the distilled student, and lower its collisions? Paired on the same layouts."""
    lines = [
        "### Does RL with the cascaded fuzzy reward improve the student?",
        "",
        "Each seed's student (CE1 student) against the same student trained on by TD3 in the "
        "image env with CFRS (CE1 student_rl), on the same held-out layouts. Solved / "
        "collided by one alone: the layouts on which the two differ; p: McNemar's exact "
        "two-sided test on them. The fine-tuned model is the one `keep_best` kept on "
        "validation (it can be the student itself, before any actor update).",
        "",
        "| seed | student | fine-tuned | solved by the student alone / the fine-tuned alone "
        "(p) | collided: the student alone / the fine-tuned alone (p) |",
        "|---|---|---|---|---|",
    ]
    rows = fine_tune_pairs(plan, results)
    for r in rows:
        s, c = r["success"], r["collision"]
        lines.append(
            f"| {r['seed']} | {_cell(r['before'])} | {_cell(r['after'])} "
            f"| {s['student_only']} / {s['fine_tuned_only']} ({_p(s['p'])}) "
            f"| {c['student_only']} / {c['fine_tuned_only']} ({_p(c['p'])}) |"
        )
    if not rows:
        lines.append("| – | not yet measured (a seed needs both trials done) | – | – | – |")
    return [*lines, ""]


def _p(p: float) -> str:
    return "p < 0.0001" if p < 1e-4 else f"p = {p:.2g}"


def _points(drop: tuple[float, float, float]) -> str:
    d, lo, hi = (100 * x for x in drop)
    return f"{d:.1f} points [{lo:.1f}, {hi:.1f}]"


def _table6_lines(plan: Plan, results: Results) -> list[str]:
    lines = [
        "## Table 6 in the cluttered cell",
        "",
        "Cells: success rate (successes/episodes) [95 % Wilson]; beneath it the collision "
        "rate [95 % Wilson]. Per seed, then pooled over seeds; a segment row pools CL1-CL3, "
        "the chain is the full task. The paper's rows (its own cell, success only) sit "
        "beneath the two rows they correspond to.",
        "",
        "| row | seed | aids | " + " | ".join(COLUMNS) + " | 3-7 |",
        "|---|---|---|" + "---|" * (len(COLUMNS) + 1),
    ]
    for row in table6_rows(plan, results):
        aids = _aids(row["learning_aids"], row["trained"])
        for seed, entry in row["seeds"].items():
            cells = " | ".join(_cell(entry["cells"].get(n)) for n in (*COLUMNS, "all"))
            lines.append(
                f"| {row['name']} ({', '.join(entry['from'])}) | {seed} | {aids} | {cells} |"
            )
        cells = " | ".join(_cell(row["pooled"].get(n)) for n in (*COLUMNS, "all"))
        name = f"**{row['name']}** ({', '.join(row['labels']) or 'not run'})"
        lines.append(f"| {name} | {'pooled' if row['seeds'] else '–'} | {aids} | {cells} |")
        if row["arm"] in PAPER_ROWS:
            kind = PAPER_ROWS[row["arm"]]
            ref = " | ".join(pct(PAPER_TABLE6[kind][int(n)]) for n in COLUMNS)
            lines.append(f"| the paper's {kind} row (paper cell) | – | none | {ref} | – |")
    return [
        *lines,
        "",
        "![Table 6 in the cluttered cell](clutter_table6.png)",
        "",
        *degradation_lines(reach_rows(plan, results)),
        *fine_tune_lines(plan, results),
    ]


def _ablation_lines(numbers: dict[str, dict[str, Any]], plan: Plan) -> list[str]:
    lines = [
        "## The reward ablation: URS, UFRS, CFRS (each with phase goals)",
        "",
        "Per segment, each arm is the segment's recipe with only its reward changed. Steps to "
        "80 % / 95 %: the env step of the first periodic validation (eval_history.jsonl) at or "
        "above it, 'never' within the budget, '–' without validations. Training collisions: "
        "the training episodes (metrics.jsonl) that ended in a collision. Held out: the "
        "trial's evaluation at 3-7 obstacles. Intervals: 95 % Wilson.",
        "",
    ]
    for segment, seg in numbers.items():
        recipe = next((t for t in plan if (t.label, t.arm) == (seg["label"], LOCALIZED_ARM)), None)
        route = recipe.config.reward_route if isinstance(recipe, Trial) else "?"
        steps = kilo(seg["total_steps"])
        lines += [
            f"### {segment} ({seg['label']}): reward route {route}, {steps} env steps",
            "",
            "| arm | seed | aids | steps to 80 % | steps to 95 % | training collisions "
            "| held-out success | held-out collisions |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for arm, a in seg["arms"].items():
            for seed, s in a["seeds"].items():
                h, tc = s["held_out"], s["training_collisions"]
                lines.append(
                    f"| {ARM_NAMES[arm]} | {seed} | {_aids(s['learning_aids'])} "
                    f"| {steps_text(s['steps_to']['0.8'])} | {steps_text(s['steps_to']['0.95'])} "
                    f"| {_count(tc)}{ci(tc['ci95'])} "
                    f"| {_count(h, 'successes')}{ci(h['success_ci95'])} "
                    f"| {_count(h)}{ci(h['collision_ci95'])} |"
                )
            h, tc = a["held_out"], a["training_collisions"]
            lines.append(
                f"| **{ARM_NAMES[arm]}** | pooled | | – | – | {_count(tc)}{ci(tc['ci95'])} "
                f"| {_count(h, 'successes')}{ci(h['success_ci95'])} "
                f"| {_count(h)}{ci(h['collision_ci95'])} |"
            )
        arms = list(seg["arms"].items())
        if arms:
            blocks = arms[0][1]["blocks"]
            lines += [
                "",
                "Training collision rate per block of env steps, seeds pooled (Fig. 11):",
                "",
                "| arm | "
                + " | ".join(f"{kilo(b['start'])}-{kilo(b['end'])}" for b in blocks)
                + " |",
                "|---|" + "---|" * len(blocks),
            ]
            for arm, a in arms:
                lines.append(
                    f"| {ARM_NAMES[arm]} | " + " | ".join(_count(b) for b in a["blocks"]) + " |"
                )
        lines.append("")
    return [
        *lines,
        "![Validation success against env steps](clutter_convergence.png)",
        "",
        "![Training collision rate against env steps (Fig. 11)](clutter_collisions.png)",
        "",
    ]


def _recipe_lines(plan: Plan) -> list[str]:
    lines = [
        "## The recipes",
        "",
        "| run | segment | env | reward route | obstacles | phase goals | learner | env steps "
        "| episode steps | aids |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, (segment, _) in CLUTTER_LABELS.items():
        for arm in (LOCALIZED_ARM, ALL_OBSTACLES_ARM):
            t = next((t for t in plan if (t.label, t.arm) == (label, arm)), None)
            if not isinstance(t, Trial):
                continue
            c, aids = t.config, _aids(t.describe()["learning_aids"])
            lines.append(
                f"| {label} {ARM_NAMES[arm]} | {segment} | `{c.env_id}` | {c.reward_route} "
                f"| {c.obstacles} | {c.phase_goals} | {c.algorithm} ({c.library}) "
                f"| {kilo(c.total_steps)} | {c.max_episode_steps} | {aids} |"
            )
    return [
        *lines,
        "",
        f"The ablation's URS and UFRS arms are the {ARM_NAMES[LOCALIZED_ARM]} recipe with "
        "`reward` changed; the chain drives the full task with each seed's three CFRS runs "
        "(`cfrs eval --policy chain:REACH,TRANSFER,RETURN`); the route follower and OMPL are "
        "built-in policies (`cfrs eval --policy route|ompl`), learning nothing.",
        "",
    ]


def _trial_lines(plan: Plan, results: Results, failures: dict[str, str], partial) -> list[str]:
    lines = [
        "## Trials",
        "",
        "| trial | run | arm | seed | scale | aids | status | env steps | success | collisions "
        "| steps to 80 % | steps to 95 % | attempts |",
        "|---|---|---|---|---|---|---|---:|---:|---:|---|---|---:|",
    ]
    for t in plan:
        r = results.get(t.trial_id)
        seed = "–" if t.seed is None else t.seed
        aids = _aids(t.describe()["learning_aids"], t.arm not in BUILTIN_ARMS)
        head = f"| `{t.trial_id}` | {t.label} | {ARM_NAMES[t.arm]} | {seed} | {t.scale} | {aids}"
        if r is None:
            if t.trial_id in failures:
                status = "failed"
            elif t.trial_id in partial:
                status = f"partial (step {partial[t.trial_id]} of {t.total_steps})"
            else:
                status = "not run"
            lines.append(f"{head} | {status} | – | – | – | – | – | – |")
            continue
        e, validation = r["evaluation"], r.get("validation") or []
        steps = [
            steps_text(steps_to(validation, x) if validation else "unknown") for x in THRESHOLDS
        ]
        status = trial_status(r)
        env_steps = r["training"]["env_steps"]
        lines.append(
            f"{head} | {status} | {'–' if env_steps is None else env_steps} "
            f"| {e['successes']}/{e['episodes']} | {e['collisions']}/{e['episodes']} "
            f"| {steps[0]} | {steps[1]} | {r['attempts']} |"
        )
    failed = [t for t in plan if t.trial_id not in results and t.trial_id in failures]
    if failed:
        lines += ["", "## Failed trials", ""]
        lines += [f"- `{t.folder_name}`: {failures[t.trial_id]}" for t in failed]
    return lines


def to_markdown(
    plan: Plan,
    results: Results,
    failures: dict[str, str],
    elapsed_s: float | None = None,
    partial: dict[str, int] | None = None,
) -> str:
    """The report: header, the recipes, Table 6, the ablation with its verdict, the trials
    and what failed. `partial`: env steps trained so far of unfinished trials."""
    partial = partial or {}
    scale = CLUTTER_SCALES.get(plan[0].scale) if plan else None
    done = sum(t.trial_id in results for t in plan)
    failed = sum(t.trial_id not in results and t.trial_id in failures for t in plan)
    missing = len(plan) - done - failed
    started = sum(t.trial_id in partial and t.trial_id not in results for t in plan)
    numbers = ablation(plan, results)
    verdict_lines, tally = verdict(numbers)
    lines = [
        "# `cfrs reproduce --cell cluttered`: the reward ablation and Table 6 in clutter",
        "",
        f"Scale **{plan[0].scale if plan else '?'}**. {scale.meaning if scale else ''}",
        "",
        f"Trials: {len(plan)} planned, {done} done, {failed} failed, {missing} not run"
        + (f" ({started} of them partial)." if started else ".")
        + ("" if elapsed_s is None else f" Wall time of this invocation: {elapsed_s:.0f} s."),
        "",
        "The cluttered cell's stacks stand in the way of the blind route every policy is shown "
        "(benchmarks/RESULTS.md, issue 27). Every row names its learning aids (`none`: pure "
        "RL); phase goals and the geodesic reward routes are part of the reward, not aids.",
        "",
        *_recipe_lines(plan),
        *_table6_lines(plan, results),
        *_ablation_lines(numbers, plan),
        "### Verdict",
        "",
        "Generated from the numbers above: does the paper's ordering CFRS > UFRS > URS (faster "
        "convergence, fewer collisions) hold here? A tie counts against it.",
        "",
        *verdict_lines,
        "",
        summary(tally),
        "",
        *_trial_lines(plan, results, failures, partial),
    ]
    return "\n".join(lines) + "\n"


# ---- figures --------------------------------------------------------------------------------


def plot_table6(rows: list[dict[str, Any]], path: Path, scale: str) -> None:
    """Success and collision rate against obstacle count per row (pooled, Wilson bars)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, key in zip(axes, ("success", "collision"), strict=True):
        for k, row in enumerate(rows):
            ns = [n for n in COLUMNS if n in row["pooled"]]
            if not ns:
                continue
            rate = np.array([row["pooled"][n][f"{key}_rate"] for n in ns])
            bounds = np.array([row["pooled"][n][f"{key}_ci95"] for n in ns]).reshape(-1, 2)
            ax.errorbar(
                [int(n) for n in ns], rate, yerr=[rate - bounds[:, 0], bounds[:, 1] - rate],
                capsize=3, marker="o", label=row["name"], color=f"C{k}",
            )  # fmt: skip
        ax.set_title(f"{key} rate")
        ax.set_xlabel("obstacles")
        ax.set_xticks([int(n) for n in COLUMNS])
        ax.set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Table 6, cluttered cell (scale {scale}): seeds pooled, 95 % Wilson intervals")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def _curve_data(plan: Plan, results: Results, key: str) -> dict[str, Any]:
    """Per segment label and ablation arm, its seeds' curves (`plot_curves`' data):
    validation records for "validation", training spans for "curve"."""
    data: dict[str, dict[str, list[Any]]] = {}
    for t in plan:
        r = results.get(t.trial_id)
        if t.arm in ABLATION_ARMS and r is not None and r.get(key):
            data.setdefault(t.label, {}).setdefault(t.arm, []).append(r[key])
    return data


def write_report(
    out: Path,
    plan: Plan,
    results: Results,
    failures: dict[str, str],
    elapsed_s: float | None = None,
    partial: dict[str, int] | None = None,
) -> Path:
    """report.md, results.json and `FIGURES` into `out`; returns report.md's path."""
    out = Path(out)
    scale = plan[0].scale if plan else "?"
    plot_table6(table6_rows(plan, results), out / FIGURES[0], scale)
    order = tuple(SEGMENT_LABELS.values())
    names = {label: f"{segment} ({label})" for segment, label in SEGMENT_LABELS.items()}
    plot_curves(
        _curve_data(plan, results, "validation"), "success_rate", out / FIGURES[1],
        f"Validation success, cluttered cell (scale {scale})", order, names,
    )  # fmt: skip
    plot_curves(
        _curve_data(plan, results, "curve"), "collision", out / FIGURES[2],
        f"Fig. 11, cluttered cell (scale {scale}): training collision rate", order, names,
    )  # fmt: skip
    numbers = {
        "scale": scale,
        "cell": "cluttered",
        "trials": trial_numbers(plan, results),
        "failures": failures,
    }
    return write_results(out, numbers, to_markdown(plan, results, failures, elapsed_s, partial))
