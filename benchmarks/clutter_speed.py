"""Speed of the cluttered cell against the paper cell, in one process, back to back.

- env steps/s (state observations, the recipes' settings: phase goals, tcp_task actions) at
  7 obstacles, paper cell vs cluttered cell with ``obstacles="nearest"`` and ``"all"``: the
  same number of steps each, in alternating blocks, on layouts drawn before timing (a step
  that ends an episode resets onto the same layout, so only stepping is timed);
- resets/s with the layout draw included (the cluttered cell's feasibility check is in it),
  per obstacle count.

    python benchmarks/clutter_speed.py --steps 3000 --resets 30 --out benchmarks/clutter_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def make(cell: str, obstacles: str, n: int):
    from cfrs.envs.cell_env import TextileCellEnv

    return TextileCellEnv(
        "reach",
        cell=cell,
        obstacles=obstacles,
        n_obstacles=n,
        phase_goals=True,
        action_mode="tcp_task",
    )


def step_rate(variants: dict, steps: int, blocks: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(steps, 6)).astype(np.float32)
    spent = dict.fromkeys(variants, 0.0)
    for env in variants.values():
        env.reset(seed=1)
    layouts = {name: env.layout for name, env in variants.items()}
    per_block = steps // blocks
    for b in range(blocks):
        for name, env in variants.items():
            t = time.perf_counter()
            for a in actions[b * per_block : (b + 1) * per_block]:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset(seed=1, options={"layout": layouts[name]})
            spent[name] += time.perf_counter() - t
    return {name: per_block * blocks / s for name, s in spent.items()}


def reset_rate(cell: str, n: int, resets: int) -> float:
    env = make(cell, "nearest", n)
    t = time.perf_counter()
    for k in range(resets):
        env.reset(seed=50_000 + k)
    rate = resets / (time.perf_counter() - t)
    env.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--blocks", type=int, default=6)
    ap.add_argument("--resets", type=int, default=30)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/clutter_speed.json"))
    args = ap.parse_args()
    variants = {
        "paper": make("paper", "nearest", 7),
        "cluttered": make("cluttered", "nearest", 7),
        "cluttered_all": make("cluttered", "all", 7),
    }
    steps = step_rate(variants, args.steps, args.blocks)
    # the paper cell's sampler gives up on some seeds at 10 boxes (its packing jams)
    counts = {"paper": (3, 5, 7), "cluttered": (3, 5, 7, 10)}
    resets = {
        cell: {str(n): reset_rate(cell, n, args.resets) for n in counts[cell]} for cell in counts
    }
    result = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d"),
        "steps_per_s": steps,
        "cluttered_vs_paper": steps["cluttered"] / steps["paper"],
        "cluttered_all_vs_paper": steps["cluttered_all"] / steps["paper"],
        "resets_per_s": resets,
    }
    print(json.dumps(result, indent=1))
    from cfrs.atomic import atomic_open

    with atomic_open(args.out) as fh:
        json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
