"""Success rate of the scripted reference controller per segment and obstacle count, and the
collision rate of the straight-line baseline on the reach segment.

Run: `MUJOCO_GL=egl .venv/bin/python benchmarks/scripted_success.py [--episodes 40]`
(episodes per cell; the cell of n obstacles uses seeds 1000 n + seed + 0, 1, ...). Pins BLAS to
one thread and prints a markdown table for benchmarks/RESULTS.md: one row
per segment, one column per obstacle count (3-7), successes/episodes, the pooled rate with its
95 % Wilson interval, and the mean steps and wall time per episode; then the same for the
straight line's collisions (with the beam among the contacts) on reach. With
``--json FILE`` the raw `cfrs.evaluation.evaluate` results are written too.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from cfrs.atomic import atomic_write_text  # noqa: E402
from cfrs.evaluation.evaluate import EvalConfig, evaluate  # noqa: E402
from cfrs.evaluation.stats import wilson_interval  # noqa: E402

SEGMENTS = ("reach", "transfer", "return", "full")
OBSTACLES = (3, 4, 5, 6, 7)


def cell(policy: str, segment: str, n_obstacles: int, episodes: int, seed: int) -> dict:
    """`evaluate` of one cell; seeds seed + 1000 n .. (so every cell has its own scenes)."""
    config = EvalConfig(
        env=segment,
        policy=policy,
        episodes=episodes,
        n_obstacles=(n_obstacles,),
        seed=seed + 1000 * n_obstacles,
    )
    return evaluate(config)


def row(name: str, results: list[dict], key: str, count) -> str:
    """One markdown row: per obstacle count k/n, pooled rate [Wilson 95 %], steps, time."""
    parts, k_all, n_all = [], 0, 0
    for r in results:
        k = sum(count(rec) for rec in r["records"])
        n = r["episodes"]
        parts.append(f"{k}/{n}")
        k_all, n_all = k_all + k, n_all + n
    lo, hi = wilson_interval(k_all, n_all)
    steps = np.mean([r["mean_steps"] for r in results])
    wall = np.mean([r["mean_episode_wall_s"] for r in results])
    return (
        f"| {name} | {key} | " + " | ".join(parts) + f" | {k_all / n_all:.3f} "
        f"[{lo:.3f}, {hi:.3f}] | {steps:.0f} | {wall:.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=40, help="episodes per cell")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--segments", default=",".join(SEGMENTS))
    parser.add_argument("--json", type=Path, default=None, help="also write the raw results")
    args = parser.parse_args()

    header = (
        "| policy / segment | counts | "
        + " | ".join(f"{n} obstacles" for n in OBSTACLES)
        + " | pooled [95 % Wilson] | mean steps | s / episode |"
    )
    lines = [header, "|---|---|" + "---:|" * (len(OBSTACLES) + 3)]
    raw: dict[str, list[dict]] = {}
    failures: dict[str, Counter] = {}
    start = time.perf_counter()
    for segment in args.segments.split(","):
        results = [cell("scripted", segment, n, args.episodes, args.seed) for n in OBSTACLES]
        raw[f"scripted/{segment}"] = results
        failures[segment] = Counter(
            rec["failure"][:70] for r in results for rec in r["records"] if rec["failure"]
        )
        lines.append(row(f"scripted / {segment}", results, "successes", lambda r: r["success"]))
    results = [cell("straight", "reach", n, args.episodes, args.seed) for n in OBSTACLES]
    raw["straight/reach"] = results

    def beam_hit(rec: dict) -> bool:
        return rec["collision"] and ("beam" in rec["collision_pairs"] or rec["nearest"] == "beam")

    lines.append(row("straight / reach", results, "collisions", lambda r: r["collision"]))
    lines.append(row("straight / reach", results, "beam hits", beam_hit))
    total = time.perf_counter() - start

    print(
        f"`MUJOCO_GL=egl .venv/bin/python benchmarks/scripted_success.py --episodes "
        f"{args.episodes}`, {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}; {total:.0f} s in all.\n"
    )
    print("\n".join(lines))
    for segment, counter in failures.items():
        for why, k in counter.most_common(5):
            print(f"- scripted / {segment}: {k} x {why}")
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(raw, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
