"""What the disk store of seeded layouts (`cfrs.envs.layout_store`) saves a held-out evaluation.

Part 1, in one process, alternating blocks on the same seeds: a held-out reset of the
cluttered reach as `cfrs eval` makes it (episode k: seed 10,000,000 + k, obstacles 3-7 by
k mod 5, phase goals, the geodesic reward's fields), the in-process cache cleared before
every reset, so each reset is a new process's first:

- ``drawn``: the store turned off, the layout drawn and checked feasible;
- ``stored``: the store holding the layout (filled before the first block).

The two must give the same observation bit for bit (checked on every seed); only the time may
differ. Part 2 (``--run RUN``): `cfrs eval --policy RUN` on the same episodes as a user runs
it, in fresh processes: the store off, an empty store (it fills as it goes), the filled store.

    python benchmarks/layout_store_speed.py --episodes 40 --blocks 3 \
        --run runs/clutter/REACH_RUN --out benchmarks/layout_store_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from cfrs.atomic import atomic_write_text
from cfrs.envs import layout_draws, layout_store
from cfrs.envs.cell_env import TextileCellEnv

FIRST_SEED = 10_000_000
COUNTS = (3, 4, 5, 6, 7)


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--blocks", type=int, default=3)
    p.add_argument("--run", type=Path, help="a trained cluttered run for part 2")
    p.add_argument("--eval-episodes", type=int, default=40)
    p.add_argument("--load", default="", help="what else ran on the machine (for the JSON)")
    p.add_argument("--out", type=Path)
    return p.parse_args()


def envs() -> dict[int, TextileCellEnv]:
    return {
        n: TextileCellEnv(
            "reach", cell="cluttered", n_obstacles=n, phase_goals=True, reward_route="geodesic"
        )
        for n in COUNTS
    }


def use_store(root: str) -> None:
    os.environ[layout_store.CACHE_VARIABLE] = root
    layout_store.default_store.cache_clear()


def resets(by_count: dict[int, TextileCellEnv], episodes: int) -> tuple[float, list[np.ndarray]]:
    """Seconds per held-out reset, each a process's first, and the observations."""
    observations = []
    start = time.perf_counter()
    for k in range(episodes):
        layout_draws.LAYOUT_CACHE.clear()
        obs, _ = by_count[COUNTS[k % len(COUNTS)]].reset(seed=FIRST_SEED + k)
        observations.append(obs)
    return (time.perf_counter() - start) / episodes, observations


def part_one(episodes: int, blocks: int, root: str) -> dict:
    by_count = envs()
    use_store(root)
    _, reference = resets(by_count, episodes)  # fills the store
    times: dict[str, list[float]] = {"drawn": [], "stored": []}
    for _ in range(blocks):
        for variant, where in (("drawn", "off"), ("stored", root)):
            use_store(where)
            seconds, observations = resets(by_count, episodes)
            for a, b in zip(observations, reference, strict=True):
                np.testing.assert_array_equal(a, b)
            times[variant].append(seconds)
    return {
        "episodes": episodes,
        "blocks": blocks,
        "s_per_reset": times,
        "median_s": {k: float(np.median(v)) for k, v in times.items()},
        "speedup": float(np.median(times["drawn"]) / np.median(times["stored"])),
        "same_observations": True,
    }


def eval_once(run: Path, episodes: int, where: str, json_out: Path) -> dict:
    env = {**os.environ, layout_store.CACHE_VARIABLE: where}
    command = [
        sys.executable,
        "-m",
        "cfrs.cli",
        "eval",
        "--policy",
        str(run),
        "--episodes",
        str(episodes),
        "--n-obstacles",
        ",".join(map(str, COUNTS)),
        "--json",
        str(json_out),
    ]
    start = time.perf_counter()
    subprocess.run(command, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - start
    result = json.loads(json_out.read_text())
    return {"wall_s": wall, "successes": result.get("successes"), "store": where != "off"}


def part_two(run: Path, episodes: int) -> dict:
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch)
        rows = {
            "off": eval_once(run, episodes, "off", out / "a.json"),
            "empty": eval_once(run, episodes, str(Path(scratch) / "fresh"), out / "b.json"),
            "filled": eval_once(run, episodes, str(Path(scratch) / "fresh"), out / "c.json"),
        }
    for row in rows.values():
        row["s_per_episode"] = row["wall_s"] / episodes
    return {"run": run.name, "episodes": episodes, "evals": rows}


def main() -> None:
    args = parse()
    with tempfile.TemporaryDirectory() as root:
        result = {
            "benchmark": "layout_store_speed",
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
            "load": args.load,
            "resets": part_one(args.episodes, args.blocks, root),
        }
    if args.run is not None:
        result["cfrs_eval"] = part_two(args.run, args.eval_episodes)
    print(json.dumps(result, indent=2))
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
