"""What a cluttered reset costs, before and after two changes, in one process, in
alternating blocks on the same seeds:

- the layout draw (the feasibility check plans every stage), with `planner.cartesian_path`
  solving its line in one batched IK against the line solved one sample at a time;
- a reset on a cached layout (the return on ``arm_geodesic``: its legs' geodesic fields),
  with the fields sharing one mask of the solids (`geodesic.fields_towards`) against each
  field finding its own.

Both variants must give the same layouts and fields bit for bit (checked here for the
layouts; tests/envs/test_planner.py and test_reward_route.py check the lines and fields);
only the time may differ.

    python benchmarks/layout_draw_speed.py --layouts 40 --blocks 4 \
        --out benchmarks/layout_draw_speed.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from cfrs.atomic import atomic_write_text
from cfrs.envs import geodesic, planner, tasks
from cfrs.envs import kinematics as kin
from cfrs.envs.cell_env import TextileCellEnv
from cfrs.envs.clutter import ClutterSampler
from cfrs.envs.layout import CLUTTERED

BATCHED = planner.cartesian_path
ROT_STEP = math.radians(2.0)


def one_sample_at_a_time(
    q_start,
    pos_goal,
    R_goal,
    step_m,
    *,
    rot_step=ROT_STEP,
    max_step=None,
    is_free=None,
    keep_branch=True,
    max_jump=0.25,
):
    """The line as it was solved before: `ik_nearest` per sample from the row before."""
    q_start = np.asarray(q_start, dtype=float)
    pos_goal, R_goal = np.asarray(pos_goal, dtype=float), np.asarray(R_goal, dtype=float)
    pos_start, R_start = kin.forward(q_start)
    rotvec = kin.rotation_log(R_start.T @ R_goal)
    n = max(
        math.ceil(float(np.linalg.norm(pos_goal - pos_start)) / step_m),
        math.ceil(float(np.linalg.norm(rotvec)) / rot_step),
        1,
    )
    t = np.arange(1, n + 1)[:, None] / n
    positions = pos_start + t * (pos_goal - pos_start)
    rotations = R_start @ kin.rotation_exp(t * rotvec)
    positions[-1], rotations[-1] = pos_goal, R_goal
    branches = {kin.ik_branch(q_start)} if keep_branch else None
    rows = [q_start.copy()]
    for i in range(n):
        q = kin.ik_nearest(positions[i], rotations[i], rows[-1], is_free=is_free, branches=branches)
        if q is None or float(np.max(np.abs(q - rows[-1]))) > max_jump:
            raise kin.UnreachableError(f"cartesian path: sample {i + 1}/{n}")
        rows.append(q)
    path = np.stack(rows)
    return path if max_step is None else planner.joint_path(path, max_step)


SHARED_MASK = geodesic.fields_towards


def mask_per_field(layout, goals, clearance=None, arm_blocked=None):
    """The fields as they were built before: each finds the solids itself."""
    return [
        geodesic.GeodesicField(layout, goal, clearance, arm_blocked=arm_blocked) for goal in goals
    ]


def cached_reset_seconds(builder, env: TextileCellEnv, seeds: list[int]) -> float:
    geodesic.fields_towards = builder
    start = time.perf_counter()
    for seed in seeds:
        env.reset(seed=seed)
    geodesic.fields_towards = SHARED_MASK
    return time.perf_counter() - start


def use(line_solver) -> None:
    planner.cartesian_path = line_solver
    tasks.cartesian_path = line_solver


def draw_block(sampler: ClutterSampler, seeds: list[int], n_obstacles: int):
    layouts = []
    start = time.perf_counter()
    for seed in seeds:
        layouts.append(sampler.sample(np.random.default_rng(seed), n_obstacles))
    return time.perf_counter() - start, layouts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, default=40, help="layouts per variant")
    parser.add_argument("--blocks", type=int, default=4)
    parser.add_argument("--n-obstacles", type=int, default=5)
    parser.add_argument("--load", default="", help="what else ran on the machine")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    variants = {"one sample at a time": one_sample_at_a_time, "batched": BATCHED}
    samplers = {name: ClutterSampler(CLUTTERED) for name in variants}
    spent = dict.fromkeys(variants, 0.0)
    drawn: dict[str, list] = {name: [] for name in variants}
    per_block = args.layouts // args.blocks
    for b in range(args.blocks):
        seeds = [20_000_000 + b * per_block + k for k in range(per_block)]
        for name, solver in variants.items():
            use(solver)
            seconds, layouts = draw_block(samplers[name], seeds, args.n_obstacles)
            spent[name] += seconds
            drawn[name] += layouts
    use(BATCHED)
    env = TextileCellEnv(
        "return",
        cell="cluttered",
        n_obstacles=args.n_obstacles,
        phase_goals=True,
        action_mode="tcp_task",
        reward_route="arm_geodesic",
    )
    reset_seeds = [20_000_000 + k for k in range(per_block)]
    for seed in reset_seeds:  # draw and cache the layouts first
        env.reset(seed=seed)
    builders = {"a mask per field": mask_per_field, "one shared mask": SHARED_MASK}
    reset_spent = dict.fromkeys(builders, 0.0)
    for _ in range(args.blocks):
        for name, builder in builders.items():
            reset_spent[name] += cached_reset_seconds(builder, env, reset_seeds)
    same = all(
        np.array_equal(a.obstacles, b.obstacles)
        and np.array_equal(a.obstacle_sizes, b.obstacle_sizes)
        and np.array_equal(a.spool_xy, b.spool_xy)
        for a, b in zip(*drawn.values(), strict=True)
    )
    n = per_block * args.blocks
    result = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "load": args.load,
        "n_obstacles": args.n_obstacles,
        "layouts": n,
        "seconds_per_layout": {name: s / n for name, s in spent.items()},
        "speedup": spent["one sample at a time"] / spent["batched"],
        "cached_return_reset_seconds": {name: s / n for name, s in reset_spent.items()},
        "reset_speedup": reset_spent["a mask per field"] / reset_spent["one shared mask"],
        "same_layouts": same,
        "draws": {name: dict(s.stats) for name, s in samplers.items()},
    }
    print(json.dumps(result, indent=2))
    if not same:
        raise SystemExit("the two line solvers drew different layouts")
    if args.out:
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
