"""learning_curve.png of a run folder: rolling success / collision rate and return vs env steps.

Drawn from the run's JSONL logs alone, so it can be redrawn for any run folder, finished or
not, without the model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cfrs.atomic import atomic_savefig
from cfrs.evaluation.stats import RATE_WINDOW
from cfrs.saved_runs.folder import read_jsonl


def _rolling(values: np.ndarray, window: int) -> np.ndarray:
    c = np.cumsum(np.insert(values.astype(float), 0, 0.0))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def plot_learning_curve(run_dir: str | Path, path: str | Path | None = None) -> Path:
    """learning_curve.png of a run: rolling success / collision rate and return vs env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    path = Path(path) if path is not None else run_dir / "learning_curve.png"
    records = read_jsonl(run_dir / "metrics.jsonl")
    evals = read_jsonl(run_dir / "eval_history.jsonl")
    fig, (ax_rate, ax_ret) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    fig.suptitle(run_dir.name, fontsize=9)
    if records:
        step = np.array([r["step"] for r in records])
        window = min(RATE_WINDOW, len(records))
        for key, colour in (("success", "tab:green"), ("collision", "tab:red")):
            rate = _rolling(np.array([r[key] for r in records]), window)
            ax_rate.plot(step, rate, color=colour, label=f"{key} (last {window} episodes)")
        returns = np.array([r["return"] for r in records])
        ax_ret.plot(step, returns, ".", color="tab:blue", alpha=0.25, ms=3, label="episode")
        ax_ret.plot(step, _rolling(returns, window), color="tab:blue", label=f"mean of {window}")
    else:
        ax_rate.text(0.5, 0.5, "no finished episodes", ha="center", transform=ax_rate.transAxes)
    if evals:
        es = [e["step"] for e in evals]
        ax_rate.plot(
            es, [e["success_rate"] for e in evals], "o", color="darkgreen", label="eval success"
        )
        ax_rate.plot(
            es, [e["collision_rate"] for e in evals], "s", color="darkred", label="eval collision"
        )
        ax_ret.plot(es, [e["mean_return"] for e in evals], "o", color="navy", label="eval")
    ax_rate.set_ylim(-0.02, 1.02)
    ax_rate.set_ylabel("rate")
    ax_ret.set_ylabel("episodic return")
    ax_ret.set_xlabel("env steps")
    for ax in (ax_rate, ax_ret):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path
