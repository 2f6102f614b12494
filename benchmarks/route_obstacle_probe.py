"""Does the phase-goal route carry information about the obstacles? (issue 13)

An RGB-D policy may know its own route, not the true poses of the obstacles it must see.
This plans every segment's route twice on held-out layouts (seeds 10 000 000 + k, 3 + k mod 5
obstacles): with the box obstacles (the state env's route) and without them (the RGB-D env's,
`ScriptedRoute(sees_obstacles=False)`), and reports how far apart the two routes' goals are.

    .venv/bin/python benchmarks/route_obstacle_probe.py --layouts 100 \
        --json benchmarks/route_obstacle_probe.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np

import cfrs.envs  # noqa: F401  (registers the ids)
from cfrs.envs.scripted import ScriptedRoute

SEGMENTS = ("reach", "transfer", "return")


def route_gap(with_obstacles, without) -> float:
    """Largest distance (m) between corresponding goals; inf when the lengths differ."""
    if len(with_obstacles) != len(without):
        return float("inf")
    return max(
        float(np.linalg.norm(a.position - b.position))
        for a, b in zip(with_obstacles, without, strict=True)
    )


def probe(segment: str, layouts: int) -> dict:
    seeing, blind = ScriptedRoute(), ScriptedRoute(sees_obstacles=False)
    envs = {}
    gaps, t0 = [], time.perf_counter()
    for k in range(layouts):
        n = 3 + k % 5
        if n not in envs:
            envs[n] = gym.make(
                f"cfrs/Textile{segment.capitalize()}-v0", n_obstacles=n, phase_goals=True
            ).unwrapped
        env = envs[n]
        env.reset(seed=10_000_000 + k)
        gaps.append(route_gap(seeing(env), blind(env)))
    for env in envs.values():
        env.close()
    g = np.array(gaps)
    return {
        "segment": segment,
        "layouts": layouts,
        "identical_within_1mm": int((g < 1e-3).sum()),
        "different_length": int(np.isinf(g).sum()),
        "max_gap_m": float(g[np.isfinite(g)].max()) if np.isfinite(g).any() else None,
        "planning_fallbacks": [seeing.fallbacks, blind.fallbacks],
        "wall_s": time.perf_counter() - t0,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layouts", type=int, default=100, help="held-out layouts per segment")
    p.add_argument("--segments", default=",".join(SEGMENTS))
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    rows = [probe(s, args.layouts) for s in args.segments.split(",")]
    for r in rows:
        print(
            f"{r['segment']:<8} {r['identical_within_1mm']}/{r['layouts']} identical, "
            f"{r['different_length']} of another length, max gap {r['max_gap_m']} m, "
            f"fallbacks {r['planning_fallbacks']} ({r['wall_s']:.0f} s)"
        )
    if args.json is not None:
        cores = os.cpu_count()
        machine = f"{platform.machine()}, {cores} cores, Python {platform.python_version()}"
        args.json.write_text(json.dumps({"machine": machine, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
