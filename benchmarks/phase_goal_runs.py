"""Held-out evaluation of phase-goal runs: success and collisions per run and over seeds,
success by obstacle count (the paper's Table 6), the route follower as the reference.

    MUJOCO_GL=egl .venv/bin/python benchmarks/phase_goal_runs.py \
        --runs 'runs/cfrs/TextileReach-v0__*' --episodes 200 --json benchmarks/pg_reach.json

Each run folder is evaluated by `cfrs.evaluation.evaluate` (what `cfrs eval --policy RUN`
does): `--episodes` layouts from seed 10 000 000 on, cycling through `--n-obstacles` (200
episodes at 3-7 obstacles: 40 per count), deterministic policy. `--reference` adds the route
follower (`cfrs eval --policy route`) on the same layouts. Prints markdown tables: one row per
run with 95 % Wilson intervals, the pooled rate over the runs, and success per obstacle count.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

PAPER_TABLE6 = {3: 0.940, 4: 0.921, 5: 0.903, 6: 0.889, 7: 0.876}
"""The paper's end-to-end success by obstacle count (Table 6), for the table's last row."""


def evaluate_run(policy: str, env: str, episodes: int, n_obstacles: tuple[int, ...]) -> dict:
    from cfrs.evaluation.evaluate import TRAINED_SEED_BASE, EvalConfig, evaluate

    config = EvalConfig(
        env=env,
        policy=policy,
        episodes=episodes,
        n_obstacles=n_obstacles,
        seed=TRAINED_SEED_BASE,
        video_episodes=0,
    )
    return evaluate(config)


def by_obstacles(records: list[dict]) -> dict[int, tuple[int, int]]:
    out: dict[int, list[int]] = {}
    for r in records:
        s, n = out.setdefault(int(r["n_obstacles"]), [0, 0])
        out[int(r["n_obstacles"])] = [s + bool(r["success"]), n + 1]
    return {k: (v[0], v[1]) for k, v in sorted(out.items())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--runs", required=True, help="glob of run folders")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--n-obstacles", default="3,4,5,6,7")
    p.add_argument("--reference", action="store_true", help="also the route follower")
    p.add_argument("--json", type=Path, help="write the results here")
    args = p.parse_args()

    from cfrs.evaluation.stats import wilson_interval
    from cfrs.saved_runs.train_config import read_run_config

    counts = tuple(int(n) for n in args.n_obstacles.split(","))
    runs = sorted(glob.glob(args.runs))
    if not runs:
        raise SystemExit(f"no run folder matches {args.runs}")
    env_id = read_run_config(runs[0]).env_id
    results = {}
    for run in runs:
        results[Path(run).name] = evaluate_run(run, env_id, args.episodes, counts)
    if args.reference:
        results["route follower (reference)"] = evaluate_run("route", env_id, args.episodes, counts)

    def interval(k: int, n: int) -> str:
        lo, hi = wilson_interval(k, n)
        return f"{k}/{n} = {k / n:.3f} [{lo:.3f}, {hi:.3f}]"

    print(f"{env_id}, {args.episodes} held-out layouts per run at {args.n_obstacles} obstacles")
    print("| run | success | collisions | mean steps | mean TCP path (m) |")
    print("|---|---|---|---:|---:|")
    learned = [k for k in results if "reference" not in k]
    for name, r in results.items():
        print(
            f"| {name} | {interval(r['successes'], r['episodes'])} "
            f"| {interval(r['collisions'], r['episodes'])} | {r['mean_steps']:.1f} "
            f"| {r['mean_path_length_m']:.2f} |"
        )
    k = sum(results[n]["successes"] for n in learned)
    c = sum(results[n]["collisions"] for n in learned)
    n = sum(results[n]["episodes"] for n in learned)
    print(f"| pooled over {len(learned)} runs | {interval(k, n)} | {interval(c, n)} | | |")
    per_seed = [results[n]["success_rate"] for n in learned]
    print(f"\nsuccess per run: {', '.join(f'{v:.3f}' for v in per_seed)}")

    print("\n| obstacles | " + " | ".join(str(o) for o in counts) + " |")
    print("|---|" + "---:|" * len(counts))
    pooled = {o: [0, 0] for o in counts}
    for name in learned:
        for o, (s, m) in by_obstacles(results[name]["records"]).items():
            pooled[o][0] += s
            pooled[o][1] += m
    print("| this (pooled) | " + " | ".join(f"{s / m:.3f}" for s, m in pooled.values()) + " |")
    print("| paper, end to end | " + " | ".join(f"{PAPER_TABLE6[o]:.3f}" for o in counts) + " |")
    if args.json:
        slim = {name: {k: v for k, v in r.items() if k != "records"} for name, r in results.items()}
        for name, r in results.items():
            slim[name]["by_obstacles"] = by_obstacles(r["records"])
        args.json.write_text(json.dumps(slim, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
