"""Does every seed learn? One recipe on many seeds, judged on held-out layouts.

    MUJOCO_GL=egl .venv/bin/python benchmarks/seed_sweep.py --config configs/cfrs_reach.toml \
        --seeds 0-9 --parallel 2 --eval-episodes 200 --json benchmarks/seed_sweep_reach.json

Each seed is one `cfrs train` of the recipe unchanged (keep_best, its own budget), run two at a
time by `time_to_success.run` (relaunched, it goes on where it stopped); its kept model is
evaluated on the same held-out layouts (seeds 10,000,000 + k, 3-7 obstacles); with
``--carry`` the seeds an earlier JSON measured (on this machine or another) are kept, so ten
seeds can be spread over several sessions (``--carry F --json F``). Printed and
written: per seed the held-out success and collisions with Wilson intervals and the steps to
90 % validation success; over the seeds the IQM of the success rates with a bootstrap
interval (Agarwal et al. 2021), the worst seed, and how many seeds reach 95 %. The verdict
is issue 32's target: at least 9 of 10 seeds at or above 95 %, none under 80 %, and
collisions at or under 2 % on every seed.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from time_to_success import Variant, parse_seeds, read_priors, run, write_result

TARGET_SEEDS_AT_95 = 0.9
"""Fraction of seeds at or above 95 % held-out success the target asks for (9 of 10)."""
FLOOR = 0.8
"""No seed under this held-out success."""
MAX_COLLISION = 0.02
"""Collision rate at or under this on every seed."""


def verdict(spread: dict[str, Any], seeds: int) -> dict[str, Any]:
    """Issue 32's three conditions on one recipe's seeds, each True or False."""
    return {
        "seeds_at_95": spread["seeds_at_or_above_95"] >= TARGET_SEEDS_AT_95 * seeds,
        "no_seed_under_80": spread["worst_seed_success"] >= FLOOR,
        "collisions_at_most_2pct": spread["worst_seed_collision"] <= MAX_COLLISION,
    }


def judged(result: dict[str, Any], seeds: int) -> dict[str, Any]:
    """`result` with issue 32's verdict, once every seed has a held-out evaluation (None
    before: a partial result judges nothing)."""
    spread = result["variants"][0]
    complete = all("held_out_episodes" in r for r in result["runs"])
    ready = complete and "iqm_success" in spread
    return {**result, "verdict": verdict(spread, seeds) if ready else None}


def table(result: dict[str, Any]) -> str:
    lines = [
        "| seed | held-out success [95 %] | collisions | steps to 90 % validation |",
        "|---|---|---|---|",
    ]
    for r in result["runs"]:
        if "held_out_episodes" not in r:
            lines.append(f"| {r['seed']} | not evaluated | | |")
            continue
        lo, hi = r["held_out_success_ci95"]
        reached = "never" if r["steps_to_target"] is None else f"{r['steps_to_target']:,}"
        lines.append(
            f"| {r['seed']} | {r['held_out_successes']}/{r['held_out_episodes']} "
            f"[{lo:.3f}, {hi:.3f}] | {r['held_out_collisions']} | {reached} |"
        )
    spread = result["variants"][0]
    if "iqm_success" in spread:
        lo, hi = spread["iqm_success_ci95"]
        lines += [
            "",
            f"IQM {spread['iqm_success']:.3f} [{lo:.3f}, {hi:.3f}], worst seed "
            f"{spread['worst_seed_success']:.3f}, {spread['seeds_at_or_above_95']} of "
            f"{spread['seeds']} seeds at >= 95 %, worst collisions "
            f"{spread['worst_seed_collision']:.3f}; target met: {result['verdict']}",
        ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", type=Path, required=True, help="the recipe (a TrainConfig TOML)")
    p.add_argument("--seeds", default="0-9", help="0-9 or 0,1,2")
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--out", type=Path, help="folder of the runs; unset: runs/seed_sweep/RECIPE")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--note", default="", help="what else ran on the machine (for the JSON)")
    p.add_argument(
        "--carry", type=Path, action="append", help="an earlier JSON: its seeds are kept (repeat)"
    )
    args = p.parse_args()
    seeds = parse_seeds(args.seeds)
    out = args.out or Path("runs/seed_sweep") / args.config.stem
    result = run(
        args.config,
        [Variant("recipe", {}, {})],
        seeds,
        out,
        parallel=args.parallel,
        eval_episodes=args.eval_episodes,
        note=args.note,
        priors=read_priors(args.carry),
        on_progress=lambda partial: write_result(args.json, judged(partial, len(seeds))),
    )
    result = judged(result, len(seeds))
    write_result(args.json, result)
    print(table(result))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
