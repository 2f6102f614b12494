"""report.md and its figures: the paper's Section 5 beside ours, from the trials' results.

A function of the plan and the trials' result.json contents alone (no model, no env), so a
report can be redrawn at any time and tested on synthetic results. Per run, rates carry 95 %
Wilson intervals (`stats.wilson_interval`); over seeds, the interquartile mean of the runs'
rates with a 95 % percentile-bootstrap interval (`stats.iqm`, `stats.bootstrap_interval`).
BS0 is derived per seed from BS1-BS3 as the paper does (`protocol.derive_bs0`), Table 6 pools
episodes by obstacle count (`protocol.obstacle_table`).

Written atomically into the output folder: report.md, results.json (per trial, the numbers
the report is made of), fig9.png, table6.png, fig10_convergence.png, fig11_collisions.png.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from cfrs.atomic import atomic_savefig, atomic_write_text
from cfrs.evaluation.protocol import (
    PAPER_ETE0,
    PAPER_TABLE5,
    PAPER_TABLE6,
    Entry,
    Training,
    derive_bs0,
    entry_row,
    obstacle_table,
)
from cfrs.evaluation.stats import bootstrap_interval, iqm
from cfrs.sweeps.trials import ARMS, LABELS, SCALES, Trial

ROW_ORDER = ("BS1", "BS2", "BS3", "BS0", "ETE1", "ETE2", "ETE3", "ETE0")
PAPER_ARM = "cfrs"
"""The arm the paper's numbers belong to: the cascade, without phase goals."""
FIGURES = ("fig9.png", "table6.png", "fig10_convergence.png", "fig11_collisions.png")


def arm_name(arm: str) -> str:
    return arm.upper().replace("_PG", " + phase goals")


def _entry(result: dict[str, Any]) -> Entry:
    """A trial's result as a `protocol.Entry`, so the protocol's tables apply to it."""
    t = result["training"]
    return Entry(
        label=result["label"],
        source=Path(result["run"]),
        env_id="",
        obs_mode=result["obs_mode"],
        policy="trained",
        algorithm=result["algorithm"],
        reward=result["arm"],
        finisher=None,
        learning_aids=result["learning_aids"],
        episodes=result["episodes"],
        training=Training(t["seconds"], t["env_steps"], t.get("note", "")),
    )


def _over_seeds(values: list[float | None]) -> dict[str, Any] | None:
    """IQM of per-seed values with its bootstrap interval (None when any is unknown)."""
    if not values or any(v is None for v in values):
        return None
    return {"iqm": iqm(values), "ci95": list(bootstrap_interval(values)), "seeds": len(values)}


def recipe_rows(plan: list[Trial]) -> list[dict[str, Any]]:
    """Per label, where its learner departs from Table 5: {field: [ours, Table 5's]}. The arms
    of a label differ only in reward and phase goals (`trials.arm_config`), so its first trial
    speaks for all; a reader comparing with the paper sees every changed value."""
    rows = []
    for label in ROW_ORDER:
        first = next((t for t in plan if t.label == label), None)
        if first is None:
            continue
        ours = {k: getattr(first.config, k) for k in PAPER_TABLE5}
        differs = {k: [ours[k], paper] for k, paper in PAPER_TABLE5.items() if ours[k] != paper}
        rows.append({"label": label, "segment": first.segment, "differs": differs})
    return rows


def figure9_rows(plan: list[Trial], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Figure 9's rows, one per (label, arm) with at least one finished seed: per-seed rows
    (`protocol.entry_row`, Wilson intervals) and their IQM over seeds; BS0 derived per seed."""
    per_seed: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for trial in plan:
        result = results.get(trial.trial_id)
        if result is not None:
            row = entry_row(_entry(result))
            row["scale"] = trial.scale
            per_seed.setdefault((trial.label, trial.arm), {})[trial.seed] = row
    for arm in ARMS:
        parts = [per_seed.get((label, arm), {}) for label in ("BS1", "BS2", "BS3")]
        for seed in sorted(set.intersection(*(set(p) for p in parts))):
            rows = {label: p[seed] for label, p in zip(("BS1", "BS2", "BS3"), parts, strict=True)}
            bs0 = derive_bs0(rows)
            bs0.update(scale=rows["BS1"]["scale"], learning_aids=rows["BS1"]["learning_aids"])
            per_seed.setdefault(("BS0", arm), {})[seed] = bs0
    out = []
    for label in ROW_ORDER:
        for arm in ARMS:
            seeds = per_seed.get((label, arm))
            if not seeds:
                continue
            rows = [seeds[s] for s in sorted(seeds)]
            out.append(
                {
                    "label": label,
                    "arm": arm,
                    "scale": rows[0]["scale"],
                    "learning_aids": rows[0]["learning_aids"],
                    "derived": label == "BS0",
                    "seeds": sorted(seeds),
                    "runs": rows,
                    "success": _over_seeds([r["success_rate"] for r in rows]),
                    "collision": _over_seeds([r["collision_rate"] for r in rows]),
                    "training_time_s": _over_seeds([r["training_time_s"] for r in rows]),
                    "env_steps": rows[0]["env_steps_trained"],
                    "paper": PAPER_ETE0 if (label, arm) == ("ETE0", PAPER_ARM) else None,
                }
            )
    return out


def table6_rows(plan: list[Trial], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Table 6 per arm: success by obstacle count, episodes pooled over seeds (Wilson
    interval of the pool) and the IQM over seeds of the per-seed cell rates."""
    out = []
    for arm in ARMS:
        by_seed: dict[int, dict[str, Entry]] = {}
        for trial in plan:
            result = results.get(trial.trial_id)
            if trial.arm == arm and result is not None:
                by_seed.setdefault(trial.seed, {})[trial.label] = _entry(result)
        if not by_seed:
            continue
        pooled: dict[str, Entry] = {}
        for entries in by_seed.values():
            for label, e in entries.items():
                if label in pooled:
                    merged = [*pooled[label].episodes, *e.episodes]
                    pooled[label] = dataclasses.replace(pooled[label], episodes=merged)
                else:
                    pooled[label] = e
        table = obstacle_table(pooled)
        seed_tables = [obstacle_table(entries) for entries in by_seed.values()]
        scale = next(t.scale for t in plan if t.arm == arm)
        for name, row in table["rows"].items():
            cells = {}
            for n, cell in row["cells"].items():
                rates = [
                    t["rows"][name]["cells"][n]["success_rate"]
                    for t in seed_tables
                    if name in t["rows"] and n in t["rows"][name]["cells"]
                ]
                cells[n] = {**cell, "over_seeds": _over_seeds(rates)}
            out.append(
                {"arm": arm, "scale": scale, "kind": name, "from": row["from"], "cells": cells}
            )
    return out


def curves(plan: list[Trial], results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Figs. 10-11: per label and arm, the training curves of its seeds."""
    out: dict[str, dict[str, list[list[dict[str, Any]]]]] = {}
    for trial in plan:
        result = results.get(trial.trial_id)
        if result is not None and result.get("curve"):
            out.setdefault(trial.label, {}).setdefault(trial.arm, []).append(result["curve"])
    return out


# ---- markdown -------------------------------------------------------------------------------


def _pct(rate: float | None) -> str:
    return "–" if rate is None else f"{100 * rate:.1f} %"


def _ci(ci: list[float] | None) -> str:
    return "" if ci is None else f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _seeds_cell(stat: dict[str, Any] | None, percent: bool = True) -> str:
    if stat is None:
        return "–"
    if not percent:
        lo, hi = stat["ci95"]
        return f"{stat['iqm']:,.0f} [{lo:,.0f}, {hi:,.0f}]"
    return f"{_pct(stat['iqm'])}{_ci(stat['ci95'])}"


def _value(v: Any) -> str:
    """A config value as the report prints it: 400000 as 400 k, the rest as written."""
    if isinstance(v, int) and not isinstance(v, bool) and v >= 10_000 and v % 1000 == 0:
        return f"{v // 1000} k"
    return "none" if v is None else str(v)


def _aids(aids: list[str] | None) -> str:
    return "unknown" if aids is None else (" ".join(aids) if aids else "none")


def _runs_cell(runs: list[dict[str, Any]], key: str) -> str:
    """Per seed: rate [Wilson] (measured) or the derived rate (BS0)."""
    return "; ".join(_pct(r[f"{key}_rate"]) + _ci(r.get(f"{key}_ci95")) for r in runs)


def _recipe_lines(plan: list[Trial]) -> list[str]:
    lines = [
        "## The learners against Table 5",
        "",
        "Table 5's DDPG: "
        + ", ".join(f"{k} {_value(v)}" for k, v in PAPER_TABLE5.items())
        + ". Where each label's recipe departs from it (the shipped configs say why):",
        "",
        "| run | segment | ours (Table 5's) |",
        "|---|---|---|",
    ]
    for row in recipe_rows(plan):
        changed = "; ".join(
            f"{k} {_value(ours)} ({_value(paper)})" for k, (ours, paper) in row["differs"].items()
        )
        lines.append(f"| {row['label']} | {row['segment']} | {changed or 'as Table 5'} |")
    return [*lines, ""]


def to_markdown(
    plan: list[Trial],
    results: dict[str, dict[str, Any]],
    failures: dict[str, str],
    elapsed_s: float | None = None,
    partial: dict[str, int] | None = None,
) -> str:
    """The report: header, the learners against Table 5, Figure 9, Table 6, Figs. 10-11, the
    trials and what failed. `partial`: env steps trained so far of unfinished trials."""
    partial = partial or {}
    scale = SCALES[plan[0].scale] if plan else None
    done = sum(t.trial_id in results for t in plan)
    failed = [t for t in plan if t.trial_id not in results and t.trial_id in failures]
    missing = [t for t in plan if t.trial_id not in results and t.trial_id not in failures]
    started = sum(t.trial_id in partial for t in missing)
    lines = [
        "# `cfrs reproduce`: Zhao et al. 2024, Section 5",
        "",
        f"Scale **{scale.name if scale else '?'}**. {scale.meaning if scale else ''}",
        "",
        f"Trials: {len(plan)} planned, {done} done, {len(failed)} failed, "
        f"{len(missing)} not run"
        + (f" ({started} of them partial)." if started else ".")
        + ("" if elapsed_s is None else f" Wall time of this invocation: {elapsed_s:.0f} s."),
        "",
        "Every row names its scale and its learning aids (`none`: pure RL, the paper's method). "
        "Phase goals (arms `+ phase goals`) are part of the reward, not an aid. The paper's "
        f"numbers belong to the {arm_name(PAPER_ARM)} arm and sit beside it.",
        "",
        *_recipe_lines(plan),
        "## Figure 9: baseline (state) vs end-to-end (RGB-D)",
        "",
        "Per seed: rate [95 % Wilson interval] on held-out layouts at 3-7 obstacles. Over seeds: "
        "interquartile mean [95 % bootstrap interval] (zero width with one seed). BS0 is "
        "derived per seed from BS1-BS3 (rates averaged, times summed), as in the paper.",
        "",
        "| run | arm | scale | aids | seeds | success per seed | success over seeds "
        "| collision per seed | collision over seeds | training time (s) over seeds "
        "| env steps | paper success | paper collision |",
        "|---|---|---|---|---:|---|---|---|---|---|---:|---:|---:|",
    ]
    for row in figure9_rows(plan, results):
        paper = row["paper"]
        name = f"{row['label']} (derived)" if row["derived"] else row["label"]
        lines.append(
            f"| {name} | {arm_name(row['arm'])} | {row['scale']} | {_aids(row['learning_aids'])} "
            f"| {len(row['seeds'])} | {_runs_cell(row['runs'], 'success')} "
            f"| {_seeds_cell(row['success'])} | {_runs_cell(row['runs'], 'collision')} "
            f"| {_seeds_cell(row['collision'])} "
            f"| {_seeds_cell(row['training_time_s'], percent=False)} "
            f"| {row['env_steps'] if row['env_steps'] is not None else '–'} "
            f"| {_pct(paper['success_rate']) if paper else '–'} "
            f"| {_pct(paper['collision_rate']) if paper else '–'} |"
        )
    lines += [
        "",
        "The paper reports BS1-BS3, BS0 and ETE1-ETE3 as bars without printed values, and "
        f"ETE0 as {_pct(PAPER_ETE0['success_rate'])} success and "
        f"{_pct(PAPER_ETE0['collision_rate'])} collisions over {PAPER_ETE0['episodes']} "
        "episodes; '–' marks a value the paper does not print. Training time is the wall time "
        "model.zip records; '–' for a run resumed after a kill (it times its last session "
        "only).",
        "",
        "## Table 6: success rate by obstacle count",
        "",
        "Cells: pooled success rate over seeds (successes/episodes) [95 % Wilson]; below it, "
        "IQM over seeds [95 % bootstrap]. Baseline pools BS1-BS3, end-to-end is ETE0 (else "
        "ETE1-ETE3 pooled).",
        "",
        "| arm | scale | aids | row | 3 | 4 | 5 | 6 | 7 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    aids_of = {t.arm: t.describe()["learning_aids"] for t in plan}
    for row in table6_rows(plan, results):
        cells = []
        for n in ("3", "4", "5", "6", "7"):
            c = row["cells"].get(n)
            if c is None:
                cells.append("–")
                continue
            text = (
                f"{_pct(c['success_rate'])} ({c['successes']}/{c['episodes']})"
                f"{_ci(c['success_ci95'])}"
            )
            if c["over_seeds"] is not None and c["over_seeds"]["seeds"] > 1:
                text += f"<br>IQM {_seeds_cell(c['over_seeds'])}"
            cells.append(text)
        lines.append(
            f"| {arm_name(row['arm'])} | {row['scale']} | {_aids(aids_of.get(row['arm']))} "
            f"| {row['kind']} ({', '.join(row['from'])}) | " + " | ".join(cells) + " |"
        )
        if row["arm"] == PAPER_ARM:
            paper = PAPER_TABLE6[row["kind"]]
            ref = [_pct(paper[n]) for n in (3, 4, 5, 6, 7)]
            lines.append(f"| {arm_name(PAPER_ARM)} | paper | none | {row['kind']} (paper) | ")
            lines[-1] += " | ".join(ref) + " |"
    lines += [
        "",
        "![Figure 9](fig9.png)",
        "",
        "![Table 6](table6.png)",
        "",
        "## Figures 10-11: convergence and collisions per reward arm",
        "",
        "Training episodes binned by env step: mean return (Fig. 10) and collision rate "
        "(Fig. 11), mean over seeds with the min-max band. The paper shows these as curves "
        "only (CFRS converging fastest with the fewest collisions); no values are transcribed.",
        "",
        "![Figure 10](fig10_convergence.png)",
        "",
        "![Figure 11](fig11_collisions.png)",
        "",
        "## Trials",
        "",
        "| trial | run | arm | seed | scale | aids | status | env steps | success | collisions "
        "| attempts |",
        "|---|---|---|---:|---|---|---|---:|---:|---:|---:|",
    ]
    for t in plan:
        r = results.get(t.trial_id)
        aids = _aids(t.describe()["learning_aids"])
        if r is not None:
            e = r["evaluation"]
            status = trial_status(r)
            lines.append(
                f"| `{t.trial_id}` | {t.label} | {arm_name(t.arm)} | {t.seed} | {t.scale} "
                f"| {aids} | {status} | {r['training']['env_steps']} "
                f"| {e['successes']}/{e['episodes']} | {e['collisions']}/{e['episodes']} "
                f"| {r['attempts']} |"
            )
        else:
            if t.trial_id in failures:
                status = "failed"
            elif t.trial_id in partial:
                status = f"partial (step {partial[t.trial_id]} of {t.config.total_steps})"
            else:
                status = "not run"
            lines.append(
                f"| `{t.trial_id}` | {t.label} | {arm_name(t.arm)} | {t.seed} | {t.scale} "
                f"| {aids} | {status} | – | – | – | – |"
            )
    if failed:
        lines += ["", "## Failed trials", ""]
        lines += [f"- `{t.folder_name}`: {failures[t.trial_id]}" for t in failed]
    return "\n".join(lines) + "\n"


# ---- figures --------------------------------------------------------------------------------


def arm_color(arm: str) -> str:
    """One colour per reward arm in every figure: a panel showing only some arms (the
    end-to-end labels train two) must not give them the colours of others."""
    return f"C{ARMS.index(arm) % 10}"


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_figure9(rows: list[dict[str, Any]], path: Path, scale: str) -> None:
    """Bars per run label and arm: success, collision (IQM over seeds, bootstrap interval)
    and training time; the paper's ETE0 as a star."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    labels = [label for label in ROW_ORDER if any(r["label"] == label for r in rows)]
    width = 0.8 / len(ARMS)
    for ax, key, title in (
        (axes[0], "success", "success rate"),
        (axes[1], "collision", "collision rate"),
        (axes[2], "training_time_s", "training time (s)"),
    ):
        for k, arm in enumerate(ARMS):
            xs, ys, err = [], [], []
            for i, label in enumerate(labels):
                row = next((r for r in rows if (r["label"], r["arm"]) == (label, arm)), None)
                if row is None or row[key] is None:
                    continue
                stat = row[key]
                xs.append(i + (k - (len(ARMS) - 1) / 2) * width)
                ys.append(stat["iqm"])
                err.append([stat["iqm"] - stat["ci95"][0], stat["ci95"][1] - stat["iqm"]])
            if xs:
                yerr = np.array(err).T
                ax.bar(
                    xs, ys, width, yerr=yerr, capsize=2, label=arm_name(arm), color=arm_color(arm)
                )
        if key != "training_time_s" and "ETE0" in labels:
            paper = PAPER_ETE0[f"{key}_rate"]
            ax.plot([labels.index("ETE0")], [paper], "k*", ms=12, label="paper ETE0")
        if key != "training_time_s":
            ax.set_ylim(0, 1.05)
        ax.set_xticks(range(len(labels)), labels)
        ax.set_title(title)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Figure 9 (scale {scale}): IQM over seeds, 95 % bootstrap interval")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def plot_table6(rows: list[dict[str, Any]], path: Path, scale: str) -> None:
    """Success against obstacle count per arm (pooled, Wilson bars) and the paper's rows."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, kind in zip(axes, ("baseline", "end-to-end"), strict=True):
        for row in (r for r in rows if r["kind"] == kind):
            ns = sorted(int(n) for n in row["cells"])
            rate = np.array([row["cells"][str(n)]["success_rate"] for n in ns])
            ci = np.array([row["cells"][str(n)]["success_ci95"] for n in ns]).reshape(-1, 2)
            ax.errorbar(
                ns, rate, yerr=[rate - ci[:, 0], ci[:, 1] - rate], capsize=3, marker="o",
                label=arm_name(row["arm"]), color=arm_color(row["arm"]),
            )  # fmt: skip
        paper = PAPER_TABLE6[kind]
        ax.plot(list(paper), list(paper.values()), "k--", marker="s", label="paper (CFRS)")
        ax.set_title(kind)
        ax.set_xlabel("obstacles")
        ax.set_xticks([3, 4, 5, 6, 7])
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("success rate")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Table 6 (scale {scale}): success by obstacle count, 95 % Wilson intervals")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def plot_curves(
    data: dict[str, Any],
    key: str,
    path: Path,
    title: str,
    order: tuple[str, ...] = tuple(LABELS),
    names: dict[str, str] | None = None,
) -> None:
    """One panel per run label (in `order`, titled by `names`), one line per arm (mean over
    seeds, min-max band)."""
    plt = pyplot()
    names = names or {}
    labels = [label for label in order if label in data] or ["(none)"]
    fig, axes = plt.subplots(1, len(labels), figsize=(3.2 * len(labels), 3.4), squeeze=False)
    for ax, label in zip(axes[0], labels, strict=True):
        for arm in ARMS:
            runs = data.get(label, {}).get(arm)
            if not runs:
                continue
            by_step: dict[int, list[float]] = {}
            for curve in runs:  # seeds may lack a span without finished episodes
                for point in curve:
                    by_step.setdefault(point["step"], []).append(point[key])
            steps = sorted(by_step)
            values = [np.array(by_step[s]) for s in steps]
            color = arm_color(arm)
            ax.plot(steps, [v.mean() for v in values], label=arm_name(arm), color=color)
            lo, hi = [v.min() for v in values], [v.max() for v in values]
            ax.fill_between(steps, lo, hi, alpha=0.2, color=color)
        ax.set_title(names.get(label, label))
        ax.set_xlabel("env steps")
    axes[0][0].set_ylabel(key)
    axes[0][0].legend(fontsize=6)
    fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def trial_status(result: dict[str, Any]) -> str:
    """A done trial's status in the report's trial table: adopted (a run trained elsewhere,
    `cfrs.sweeps.adopt`) or restored (trained again here for a trial that needed its run;
    the numbers of the earlier draw beside it)."""
    restored = result.get("restored")
    if restored:
        earlier = restored.get("earlier", {})
        was = f"{earlier.get('successes', '?')}/{earlier.get('episodes', '?')}"
        return f"done (trained again here; the earlier run held {was})"
    return "done (adopted)" if result.get("adopted_from") else "done"


def trial_numbers(plan: list[Trial], results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per trial, the machine-independent numbers (outcomes per episode, env steps): two
    sweeps of the same plan that trained the same way agree on these exactly."""
    out = {}
    for t in plan:
        r = results.get(t.trial_id)
        out[t.trial_id] = None if r is None else {
            "name": t.folder_name,
            "env_steps": r["training"]["env_steps"],
            "successes": r["evaluation"]["successes"],
            "collisions": r["evaluation"]["collisions"],
            "outcomes": [
                [e["seed"], e["n_obstacles"], e["success"], e["collision"], e["steps"]]
                for e in r["episodes"]
            ],
        }  # fmt: skip
    return out


def write_report(
    out: Path,
    plan: list[Trial],
    results: dict[str, dict[str, Any]],
    failures: dict[str, str],
    elapsed_s: float | None = None,
    partial: dict[str, int] | None = None,
) -> Path:
    """report.md, results.json and the four figures into `out`; returns report.md's path."""
    out = Path(out)
    scale = plan[0].scale if plan else "?"
    plot_figure9(figure9_rows(plan, results), out / "fig9.png", scale)
    plot_table6(table6_rows(plan, results), out / "table6.png", scale)
    data = curves(plan, results)
    plot_curves(data, "return", out / "fig10_convergence.png", f"Fig. 10 (scale {scale})")
    plot_curves(data, "collision", out / "fig11_collisions.png", f"Fig. 11 (scale {scale})")
    numbers = {"scale": scale, "trials": trial_numbers(plan, results), "failures": failures}
    return write_results(out, numbers, to_markdown(plan, results, failures, elapsed_s, partial))


def write_results(out: Path, numbers: dict[str, Any], markdown: str) -> Path:
    """results.json and report.md into `out`, each written atomically; report.md's path."""
    atomic_write_text(out / "results.json", json.dumps(numbers, indent=1) + "\n")
    path = out / "report.md"
    atomic_write_text(path, markdown)
    return path
