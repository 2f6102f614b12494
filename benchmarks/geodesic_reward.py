"""Does the geodesic reward lead round the boxes? Greedy descent of each reward's leg error
against the blind route follower, on the same cluttered layouts; and what a field costs.

Each policy steps the TCP 2 cm per step, tool held at the goal orientation (tcp_task):
- ``blind``: straight at the active phase goal of the blind route (`RouteFollower`'s rule);
- ``greedy straight`` / ``greedy geodesic`` / ``greedy arm geodesic``: of the 26
  directions, the one that lowers the env's own leg error most (`TextileCellEnv._leg_error`:
  the straight distance, the way round for the TCP, or the way round for the whole arm),
  then straight down the last leg. A reward whose greedy descent succeeds has a
  potential that leads to the goal without a local minimum at a box.

    python benchmarks/geodesic_reward.py --layouts 20 --out benchmarks/geodesic_reward.json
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

DIRECTIONS = np.array(
    [
        (x, y, z)
        for x in (-1, 0, 1)
        for y in (-1, 0, 1)
        for z in (-1, 0, 1)
        if (x, y, z) != (0, 0, 0)
    ],
    dtype=float,
)
DIRECTIONS /= np.linalg.norm(DIRECTIONS, axis=1, keepdims=True)


def make(segment: str, n: int, reward_route: str):
    from cfrs.envs.cell_env import TextileCellEnv

    return TextileCellEnv(
        segment,
        cell="cluttered",
        n_obstacles=n,
        phase_goals=True,
        action_mode="tcp_task",
        reward_route=reward_route,
    )


def step_of(env, greedy: bool) -> np.ndarray:
    """The blind follower's step (`RouteFollower`'s), or the greedy one; tool held level."""
    pos = env.sim.tcp_pose()[0]
    move = env.tracker.goal.position - pos
    if greedy and not env.tracker.is_last:
        i = env.tracker.index
        errors = [env._leg_error(i, pos + 0.02 * d) for d in DIRECTIONS]
        move = DIRECTIONS[int(np.argmin(errors))] * env.twist_scale[0]
    return env.task_action(move / env.twist_scale[:3])


def episode(env, seed: int, greedy: bool) -> str:
    env.reset(seed=seed)
    info: dict = {}
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(step_of(env, greedy))
        if terminated or truncated:
            break
    if info.get("is_success"):
        return "success"
    return "collision" if info.get("collision") else "timeout"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, default=20, help="layouts per obstacle count")
    parser.add_argument("--counts", default="3,5,7")
    parser.add_argument("--segments", default="reach,transfer,return")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/geodesic_reward.json"))
    args = parser.parse_args()
    counts = [int(c) for c in args.counts.split(",")]
    result: dict = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "layouts": args.layouts,
        "seeds": "20,000,000 + 1000 n + k (validation)",
        "rows": {},
    }
    variants = {"blind": ("straight", False), "greedy straight": ("straight", True)}
    variants["greedy geodesic"] = ("geodesic", True)
    variants["greedy arm geodesic"] = ("arm_geodesic", True)
    for segment in args.segments.split(","):
        for n in counts:
            for name, (reward_route, greedy) in variants.items():
                env = make(segment, n, reward_route)
                outcomes = [
                    episode(env, 20_000_000 + 1000 * n + k, greedy) for k in range(args.layouts)
                ]
                env.close()
                row = {o: outcomes.count(o) / len(outcomes) for o in ("success", "collision")}
                result["rows"][f"{segment} {n} {name}"] = row
                print(segment, n, name, row, flush=True)
    env = make("reach", 7, "geodesic")
    env.reset(seed=20_000_007)
    started = time.perf_counter()
    for _ in range(5):
        env._begin_stage()
    legs = len(env.tracker.route) - 1
    result["fields_ms_per_leg"] = 1000 * (time.perf_counter() - started) / (5 * legs)
    env.close()
    print(f"one field: {result['fields_ms_per_leg']:.0f} ms")
    args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
