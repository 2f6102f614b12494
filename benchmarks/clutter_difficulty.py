"""How hard the cluttered cell is: Table 6 (success by obstacle count) for reference policies.

On held-out layouts of the cluttered cell (seeds 10,000,000 + k, drawn once per count and
shared by every policy), per segment and obstacle count:

- route: the blind route follower (`scripted.RouteFollower` on the route planned without
  the movable obstacles, what every policy of the cell is given): the floor;
- scripted: the scripted planner that sees the obstacles (the layouts' feasibility check);
- ompl: OMPL RRT-Connect with the env's checker (`cfrs.planning.OmplPolicy`, 1 s a query),
  with its planning times: the ceiling;
- straight and random: for scale.

It also reports the sampler's rejection rate per count and how often each camera sees the
spool (its pixels in the segmentation render). Writes a JSON and prints the tables.

    python benchmarks/clutter_difficulty.py --episodes 200 --out benchmarks/clutter_difficulty.json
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

SEED_BASE = 10_000_000
COUNTS = (3, 4, 5, 6, 7)
POLICIES = ("route", "scripted", "ompl", "straight", "random")


def draw_layouts(counts, episodes: int):
    """Held-out layouts per count (drawn as `TextileCellEnv.reset(seed)` draws them) and the
    sampler's statistics."""
    import gymnasium as gym

    import cfrs.envs  # noqa: F401

    layouts, stats, seconds = {}, {}, {}
    for n in counts:
        env = gym.make("cfrs/ClutteredReach-v0", n_obstacles=n).unwrapped
        t = time.perf_counter()
        layouts[n] = []
        for k in range(episodes):
            env.reset(seed=SEED_BASE + 1000 * n + k)
            layouts[n].append(env.layout)
        seconds[n] = time.perf_counter() - t
        s = dict(env._layouts.sampler.stats)
        stats[n] = {
            **s,
            "rejection_rate": 1.0 - s["accepted"] / s["draws"],
            "resets_per_s": episodes / seconds[n],
        }
        env.close()
    return layouts, stats


def spool_visibility(layouts) -> dict[str, float]:
    """Fraction of layouts in which each camera sees at least 20 spool pixels (64 x 48)."""
    import mujoco

    from cfrs.envs import tasks
    from cfrs.envs.simulation import Simulation

    sim = Simulation(layouts[0].spec)
    spool = set(int(g) for g in sim.spool_geoms)
    renderer = mujoco.Renderer(sim.model, 48, 64)
    renderer.enable_segmentation_rendering()
    seen = np.zeros(len(sim.camera_names))
    anyone = 0
    for layout in layouts:
        tasks.start_state(sim, layout, "reach")
        here = []
        for name in sim.camera_names:
            renderer.update_scene(sim.data, camera=name)
            seg = renderer.render()
            ids = seg[..., 0][seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)]
            here.append(np.isin(ids, list(spool)).sum() >= 20)
        seen += here
        anyone += any(here)
    renderer.close()
    out = dict(zip(sim.camera_names, (seen / len(layouts)).tolist(), strict=True))
    return {**out, "any": anyone / len(layouts)}


def make_policy(name: str, env, seed: int):
    from cfrs.envs import scripted

    if name == "route":
        return scripted.RouteFollower(env)
    if name == "scripted":
        return scripted.ScriptedPolicy(env)
    if name == "straight":
        return scripted.StraightLinePolicy(env)
    if name == "ompl":
        from cfrs.planning.ompl_planner import OmplParams, OmplPolicy

        return OmplPolicy(env, OmplParams(time_limit=1.0))
    from cfrs.policies.builtin import RandomPolicy

    return RandomPolicy(env, seed)


def run(segment: str, policy: str, layouts, max_steps: int):
    import gymnasium as gym

    from cfrs.envs.scripted import PlanningError

    env = gym.make(
        f"cfrs/Cluttered{segment.capitalize()}-v0",
        n_obstacles=3,
        phase_goals=True,
        max_episode_steps=max_steps,
    )
    pol = make_policy(policy, env, 0)
    out = []
    for k, layout in enumerate(layouts):
        obs, info = env.reset(seed=SEED_BASE + k, options={"layout": layout})
        success = collision = planning = False
        try:
            pol.reset(seed=SEED_BASE + k)
            while True:
                obs, _, term, trunc, info = env.step(pol(obs))
                if term or trunc:
                    break
            success, collision = bool(info["is_success"]), bool(info["collision"])
        except PlanningError:
            planning = True
        times = [q.planning_time_s for q in getattr(pol, "queries", ())]
        out.append(
            {
                "success": success,
                "collision": collision,
                "planning_failed": planning,
                "plan_s": times,
            }
        )
        if hasattr(pol, "queries"):
            pol.queries.clear()
    env.close()
    return out


def summarise(rows):
    from cfrs.evaluation.stats import wilson_interval

    n = len(rows)
    s = sum(r["success"] for r in rows)
    c = sum(r["collision"] for r in rows)
    out = {
        "episodes": n,
        "success": s / n,
        "success_ci95": list(wilson_interval(s, n)),
        "collision": c / n,
        "collision_ci95": list(wilson_interval(c, n)),
        "planning_failed": sum(r["planning_failed"] for r in rows) / n,
    }
    times = [t for r in rows for t in r["plan_s"]]
    if times:
        out["plan_ms_median"] = 1000 * float(np.median(times))
        out["plan_ms_p95"] = 1000 * float(np.percentile(times, 95))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200, help="layouts per obstacle count")
    ap.add_argument("--scale-episodes", type=int, default=50, help="for straight and random")
    ap.add_argument("--segments", default="reach,transfer,return")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/clutter_difficulty.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    layouts, stats = draw_layouts(COUNTS, args.episodes)
    result = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d"),
        "episodes_per_count": args.episodes,
        "sampler": {str(n): s for n, s in stats.items()},
        "spool_visible": spool_visibility([lay for n in COUNTS for lay in layouts[n]]),
        "table6": {},
    }
    print(json.dumps(result["sampler"], indent=1), result["spool_visible"], flush=True)
    for segment in args.segments.split(","):
        for policy in args.policies.split(","):
            k = args.scale_episodes if policy in ("straight", "random") else args.episodes
            row = {}
            for n in COUNTS:
                row[str(n)] = summarise(run(segment, policy, layouts[n][:k], args.max_steps))
            result["table6"].setdefault(segment, {})[policy] = row
            cells = " ".join(
                f"{row[str(n)]['success']:.3f}/{row[str(n)]['collision']:.3f}" for n in COUNTS
            )
            print(
                f"{segment:9s} {policy:9s} {cells}  ({time.perf_counter() - t0:.0f} s)", flush=True
            )
            result["wall_s"] = time.perf_counter() - t0
            from cfrs.atomic import atomic_open

            with atomic_open(args.out) as fh:
                json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
