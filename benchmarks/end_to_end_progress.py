"""Learning progress of short end-to-end (RGB-D) runs: return and collision rate over env steps.

Reads the `cfrs train` run folders given (or every run folder under ``--root``), one per seed,
and compares each run's first and last `--window` training episodes (return, collision rate,
success rate, final distance to the goal) and its periodic evaluations; draws the rolling
curves of all seeds in one PNG. Typical use, after three seeds of the CPU config:

    for s in 0 1 2; do .venv/bin/cfrs train --config configs/ete_reach_cpu.toml --seed $s; done
    .venv/bin/python benchmarks/end_to_end_progress.py --root runs/ete_cpu

prints the markdown table recorded in benchmarks/RESULTS.md and writes
``{root}/end_to_end_progress.png`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cfrs.saved_runs.folder import read_jsonl


def window_stats(episodes: list[dict]) -> dict[str, float]:
    e = [x["final_e_pos"] for x in episodes if x.get("final_e_pos") is not None]
    return {
        "episodes": len(episodes),
        "return": float(np.mean([x["return"] for x in episodes])),
        "collision": float(np.mean([x["collision"] for x in episodes])),
        "success": float(np.mean([x["success"] for x in episodes])),
        "median_final_e_pos_m": float(np.median(e)) if e else float("nan"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="*", type=Path, help="run folders (default: all under --root)")
    p.add_argument("--root", type=Path, default=Path("runs/ete_cpu"))
    p.add_argument("--window", type=int, default=20, help="episodes at each end compared")
    args = p.parse_args()
    runs = args.runs or sorted(d for d in args.root.iterdir() if (d / "metrics.jsonl").is_file())
    if not runs:
        raise SystemExit(f"no run folders with metrics.jsonl under {args.root}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    summary = {}
    print(
        "| run | episodes | return first / last | collision first / last "
        "| median final e_pos first / last (m) | evaluations (step: success, collision) |"
    )
    print("|---|---:|---|---|---|---|")
    for run in runs:
        episodes = read_jsonl(run / "metrics.jsonl")
        if len(episodes) < 2 * args.window:
            print(f"| {run.name} | {len(episodes)} | too few episodes | | | |")
            continue
        first = window_stats(episodes[: args.window])
        last = window_stats(episodes[-args.window :])
        evals = read_jsonl(run / "eval_history.jsonl")
        summary[run.name] = {"first": first, "last": last, "evaluations": evals}
        steps = np.array([x["step"] for x in episodes])
        returns = np.array([x["return"] for x in episodes])
        collisions = np.array([x["collision"] for x in episodes], dtype=float)
        kernel = np.ones(args.window) / args.window
        axes[0].plot(
            steps[args.window - 1 :], np.convolve(returns, kernel, "valid"), label=run.name
        )
        axes[1].plot(steps[args.window - 1 :], np.convolve(collisions, kernel, "valid"))
        ev = ", ".join(
            f"{e['step']}: {e['success_rate']:.2f}, {e['collision_rate']:.2f}" for e in evals
        )
        print(
            f"| {run.name} | {len(episodes)} | {first['return']:.2f} / {last['return']:.2f} "
            f"| {first['collision']:.2f} / {last['collision']:.2f} "
            f"| {first['median_final_e_pos_m']:.3f} / {last['median_final_e_pos_m']:.3f} | {ev} |"
        )
    axes[0].set_title(f"training return (rolling mean of {args.window} episodes)")
    axes[1].set_title(f"training collision rate (rolling {args.window})")
    for ax in axes:
        ax.set_xlabel("env steps")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(args.root / "end_to_end_progress.png", dpi=110)
    (args.root / "end_to_end_progress.json").write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
