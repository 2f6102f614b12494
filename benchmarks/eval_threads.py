"""How fast `cfrs eval` drives a distilled student on one torch thread and on torch's default.

    MUJOCO_GL=egl .venv/bin/python benchmarks/eval_threads.py --policy STUDENT_RUN \
        --episodes 6 --json benchmarks/eval_threads.json

A student's networks are small convolutions over three camera views; torch's default is one
thread per core, and on a 2-core machine that already runs a training the threads wait on
each other. This runs the same held-out episodes (7 obstacles) back to back in one process
with each setting, after one warm-up episode each, and prints the wall time per episode.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from cfrs.atomic import atomic_write_text
from cfrs.evaluation.evaluate import EvalConfig, evaluate


def seconds_per_episode(policy: str, episodes: int, threads: int) -> float:
    settings = {"policy": policy, "n_obstacles": (7,), "torch_threads": threads}
    evaluate(EvalConfig(episodes=1, **settings))  # warm-up: loading, first renders
    start = time.perf_counter()
    evaluate(EvalConfig(episodes=episodes, **settings))
    return (time.perf_counter() - start) / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True, help="a cfrs distill (or train) run folder")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--threads", default="1,0", help="settings to time, 0 = torch's default")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    import torch as th

    default = th.get_num_threads()
    rows = []
    for threads in (int(t) for t in args.threads.split(",")):
        if threads == 0:
            th.set_num_threads(default)  # torch's default, as a fresh process has it
        s = seconds_per_episode(args.policy, args.episodes, threads)
        rows.append({"torch_threads": threads or default, "setting": threads, "s_per_episode": s})
        print(f"torch threads {threads or default} (setting {threads}): {s:.2f} s/episode")
    record = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "policy": args.policy,
        "episodes": args.episodes,
        "rows": rows,
    }
    if args.json:
        atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
