"""A classical planner against the scripted controller and a learned policy, on the same
held-out layouts: OMPL RRT-Connect (`cfrs.planning.OmplPolicy`), the scripted reference
controller (`cfrs.envs.scripted.ScriptedPolicy`) and a trained run (pure RL).

Run (the learned run's folder is in runs/, which git ignores, so it is an argument):

    nice -n 19 .venv/bin/python benchmarks/planner_comparison.py \
        --learned runs/cfrs/TextileReach-v0__td3_cfrs_state_pg_tcptask__0__20261215-140054 \
        --json benchmarks/planner_comparison.json
    nice -n 19 .venv/bin/python benchmarks/planner_comparison.py --segments full \
        --policies ompl,scripted --json benchmarks/planner_comparison_full.json
    nice -n 19 .venv/bin/python benchmarks/planner_comparison.py --segments reach \
        --policies ompl --planner rrtstar --planning-time 0.5   # also bitstar, prm

Layouts: `cfrs eval`'s for trained policies: episode k has seed TRAINED_SEED_BASE + k and
3 + (k mod 5) obstacles, so 200 episodes are 40 per count at 3-7 obstacles, and every row of
a segment sees the same 200 scenes. Each episode runs through ``env.step`` until success,
collision, a failed skill or the step limit (`cfrs.evaluation.episodes.run_episode`). One
process, BLAS and XLA pinned to one thread. Prints one markdown table for benchmarks/RESULTS.md:

    success, collisions      counts of 200, the success rate's 95 % Wilson interval
    TCP path                 mean TCP path length of the successful episodes (m)
    clearance                least distance to anything over the episode (the env's d_min),
                             mean over episodes and the least of all (mm)
    decision time            the learned policy: inference per env step (median, ms); the
                             planners: planning per query (median and 90th percentile of wall
                             time, and the median CPU time, ms); tracking per step beside it
    steps                    env steps to the goal (mean of the successful episodes)
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from cfrs.atomic import atomic_write_text  # noqa: E402
from cfrs.evaluation import evaluate as ev  # noqa: E402
from cfrs.evaluation.episodes import run_episode  # noqa: E402
from cfrs.evaluation.stats import wilson_interval  # noqa: E402
from cfrs.policies import make_policy  # noqa: E402
from cfrs.policies.builtin import ompl_policy  # noqa: E402
from cfrs.saved_runs.envs import env_segments  # noqa: E402

OBSTACLES = (3, 4, 5, 6, 7)


class Timed:
    """A `cfrs.policies.Policy` that times its own calls: ``reset`` (where the
    scripted controller plans its first stage) and every action."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.step_s: list[float] = []
        self.reset_s: list[float] = []

    @property
    def queries(self) -> list:
        return getattr(self.policy, "queries", [])

    def reset(self, seed: int | None = None) -> None:
        t = time.perf_counter()
        try:
            self.policy.reset(seed=seed)
        finally:
            self.reset_s.append(time.perf_counter() - t)

    def __call__(self, obs: Any) -> np.ndarray:
        t = time.perf_counter()
        action = self.policy(obs)
        self.step_s.append(time.perf_counter() - t)
        return action


def factories(kind: str, segment: str, learned: Path | None, planner: str, budget: float):
    """(env factory n -> env, policy factory env -> policy) of one row."""
    if kind == "learned":
        from cfrs.policies.trained import TrainedPolicy
        from cfrs.saved_runs.envs import env_kwargs, make_env
        from cfrs.saved_runs.models import load_model

        model, config = load_model(learned)
        kwargs = env_kwargs(config)
        return (
            lambda n: make_env(config.env_id, {**kwargs, "n_obstacles": n}, config.finisher),
            lambda env: TrainedPolicy(model),
        )
    config = ev.EvalConfig(env=segment, policy=kind)
    if kind == "ompl":
        return (lambda n: ev.make_env(config, n)), (lambda env: ompl_policy(env, planner, budget))
    return (lambda n: ev.make_env(config, n)), (lambda env: make_policy(kind, env))


def run_row(kind: str, segment: str, episodes: int, args: argparse.Namespace) -> dict[str, Any]:
    """Episodes of one policy on one segment; records, queries and timings."""
    env_factory, policy_factory = factories(
        kind, segment, args.learned, args.planner, args.planning_time
    )
    envs: dict[int, Any] = {}
    policies: dict[int, Timed] = {}
    records, queries = [], []
    start = time.perf_counter()
    for k in range(episodes):
        n = OBSTACLES[k % len(OBSTACLES)]
        if n not in envs:
            envs[n] = env_factory(n)
            policies[n] = Timed(policy_factory(envs[n]))
        seed = ev.TRAINED_SEED_BASE + k
        records.append(run_episode(envs[n], policies[n], k, seed, n))
        queries += [{"episode": k, **q.as_dict()} for q in policies[n].queries]
    for env in envs.values():
        env.close()
    step_s = [t for p in policies.values() for t in p.step_s]
    reset_s = [t for p in policies.values() for t in p.reset_s]
    return {
        "policy": kind,
        "segment": segment,
        "records": [dataclasses.asdict(r) for r in records],
        "queries": queries,
        "median_step_ms": float(np.median(step_s)) * 1000 if step_s else float("nan"),
        "median_reset_ms": float(np.median(reset_s)) * 1000 if reset_s else float("nan"),
        "wall_s": time.perf_counter() - start,
    }


def summarise(row: dict[str, Any]) -> dict[str, Any]:
    """The numbers of one table row (times in ms, lengths in m, distances in mm)."""
    recs = row["records"]
    ok = [r for r in recs if r["success"]]
    dmin = np.array([r["min_distance_m"] for r in recs]) * 1000
    out = {
        "segment": row["segment"],
        "policy": row["policy"],
        "episodes": len(recs),
        "successes": len(ok),
        "success_ci95": list(wilson_interval(len(ok), len(recs))),
        "collisions": sum(r["collision"] for r in recs),
        "mean_tcp_path_m": float(np.mean([r["path_length_m"] for r in ok])) if ok else None,
        "mean_clearance_mm": float(dmin.mean()),
        "least_clearance_mm": float(dmin.min()),
        "mean_steps_to_goal": float(np.mean([r["steps"] for r in ok])) if ok else None,
        "median_step_ms": row["median_step_ms"],
        "failures": sorted({r["failure"].split(":", 1)[0] for r in recs if r["failure"]}),
    }
    if row["queries"]:
        q = row["queries"]
        plan = np.array([x["planning_time_s"] for x in q]) * 1000
        cpu = np.array([x["planning_cpu_s"] for x in q]) * 1000
        whole = np.array([x["query_time_s"] for x in q]) * 1000
        out |= {
            "queries": len(q),
            "solved": sum(x["solved"] for x in q),
            "median_planning_ms": float(np.median(plan)),
            "p90_planning_ms": float(np.percentile(plan, 90)),
            "max_planning_ms": float(plan.max()),
            "median_planning_cpu_ms": float(np.median(cpu)),
            "median_query_ms": float(np.median(whole)),
            "least_planned_clearance_mm": 1000 * min(x["clearance_m"] for x in q if x["solved"]),
        }
    elif row["policy"] == "scripted":
        out["median_planning_ms"] = row["median_reset_ms"]
    return out


def table_row(row: dict[str, Any], label: str) -> str:
    s = summarise(row)
    lo, hi = s["success_ci95"]
    if "queries" in s:
        decision = (
            f"plan {s['median_planning_ms']:.1f} / {s['p90_planning_ms']:.1f} ms "
            f"(CPU {s['median_planning_cpu_ms']:.1f}) per query, {s['median_step_ms']:.2f} ms/step"
        )
    elif row["policy"] == "scripted":
        decision = (
            f"plan {s['median_planning_ms']:.1f} ms per query, {s['median_step_ms']:.2f} ms/step"
        )
    else:
        decision = f"{s['median_step_ms']:.2f} ms/step (inference)"
    length = s["mean_tcp_path_m"] or float("nan")
    steps = s["mean_steps_to_goal"] or float("nan")
    return (
        f"| {s['segment']} | {label} | {s['successes']}/{s['episodes']} [{lo:.3f}, {hi:.3f}] | "
        f"{s['collisions']} | {length:.2f} | {s['mean_clearance_mm']:.0f} / "
        f"{s['least_clearance_mm']:.0f} | {decision} | {steps:.0f} | "
        f"{', '.join(s['failures']) or '-'} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--learned", type=Path, default=None, help="run folder (the reach)")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--segments", default="reach,transfer,return")
    parser.add_argument("--policies", default="ompl,scripted,learned")
    parser.add_argument("--planner", default="rrtconnect")
    parser.add_argument("--planning-time", type=float, default=1.0, help="budget per query (s)")
    parser.add_argument("--json", type=Path, default=None, help="also write the table's numbers")
    parser.add_argument("--raw", type=Path, default=None, help="also write every episode")
    args = parser.parse_args()
    if "learned" in args.policies.split(",") and args.learned is None:
        parser.error("--learned RUN_FOLDER is needed for the learned row (or leave it out)")

    load_before = os.getloadavg()
    rows = []
    for segment in args.segments.split(","):
        for kind in args.policies.split(","):
            if kind == "learned":
                from cfrs.saved_runs.train_config import read_run_config

                env_id = read_run_config(args.learned).env_id
                if env_segments()[env_id] != segment:
                    continue
            rows.append(run_row(kind, segment, args.episodes, args))
            print(f"{segment} {kind}: {rows[-1]['wall_s']:.0f} s", flush=True)
    load_after = os.getloadavg()

    labels = {"ompl": f"OMPL {args.planner}", "scripted": "scripted", "learned": "learned (TD3)"}
    lines = [
        "| segment | policy | success [95 % Wilson] | collisions | TCP path (m) | "
        "clearance mean / least (mm) | decision time | steps to goal | failures |",
        "|---|---|---|---:|---:|---:|---|---:|---|",
    ]
    lines += [table_row(r, labels[r["policy"]]) for r in rows]
    machine = (
        f"{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, load average {load_before[0]:.1f} before and "
        f"{load_after[0]:.1f} after"
    )
    print("\n".join(lines))
    print(f"\n{machine}")
    settings = {k: str(v) for k, v in vars(args).items() if k not in ("json", "raw")}
    for path, content in ((args.json, [summarise(r) for r in rows]), (args.raw, rows)):
        if path is not None:
            out = {"machine": machine, "args": settings, "rows": content}
            atomic_write_text(path, json.dumps(ev._finite(out), indent=1) + "\n")


if __name__ == "__main__":
    main()
