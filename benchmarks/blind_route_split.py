"""Where does a policy need its eyes? Its success split by whether the blind route gets through.

    MUJOCO_GL=egl .venv/bin/python benchmarks/blind_route_split.py \
        benchmarks/distill_clutter_reach_oaux_s1_obs7.json \
        benchmarks/distill_clutter_reach_oaux_s1_blank7.json \
        --json benchmarks/blind_route_split_ce1.json

In the cluttered cell the stacks stand in the way of the blind route on some layouts and not
on others (at 7 obstacles the route follower gets through about a third of them). A student
whose cameras are blanked still has its route, so on the layouts where the route is clear it
succeeds whatever it sees: its blanked success cannot fall below the route follower's. What
the cameras are for shows on the other layouts. This reruns the route follower (`cfrs eval
--policy route`, learning nothing) on the layouts of the given `cfrs eval` JSONs (the same
seeds and obstacle counts, in their env's cell) and prints each JSON's success and
collisions on the route-clear and on the route-blocked layouts, with Wilson intervals.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cfrs.atomic import atomic_write_text
from cfrs.evaluation.episodes import run_episode
from cfrs.evaluation.evaluate import EvalConfig, factories
from cfrs.evaluation.stats import outcome_rates


def route_outcomes(env_id: str, layouts: list[tuple[int, int]]) -> dict[tuple[int, int], bool]:
    """Whether the blind route follower succeeds on each (seed, obstacle count) in env_id."""
    env_factory, policy_factory, _ = factories(EvalConfig(policy="route", env=env_id))
    envs, out = {}, {}
    try:
        for k, (seed, n) in enumerate(layouts):
            if n not in envs:
                envs[n] = env_factory(n)
            record = run_episode(envs[n], policy_factory(envs[n], seed), k, seed, n)
            out[(seed, n)] = bool(record.success)
    finally:
        for env in envs.values():
            env.close()
    return out


def rates(records: list[dict]) -> dict:
    """`outcome_rates` of the records; only the count where there are none (strict JSON)."""
    return outcome_rates(records) if records else {"episodes": 0}


def split(path: Path, route: dict[tuple[int, int], bool]) -> dict:
    result = json.loads(path.read_text())
    records = result["records"]
    clear = [r for r in records if route[(r["seed"], r["n_obstacles"])]]
    blocked = [r for r in records if not route[(r["seed"], r["n_obstacles"])]]
    config = result["config"]
    perturbed = [k for k in ("blank_cameras", "depth_noise") if config.get(k)]
    if any(config.get("camera_jitter") or ()):
        perturbed.append("camera_jitter")
    if config.get("lighting"):
        perturbed.append("lighting")
    return {
        "eval": str(path),
        "policy": result["policy"],
        "perturbed": perturbed,
        "all": rates(records),
        "route_clear": rates(clear),
        "route_blocked": rates(blocked),
    }


def line(entry: dict, part: str) -> str:
    r = entry[part]
    if not r["episodes"]:
        return f"{part} -"
    lo, hi = r["success_ci95"]
    return f"{part} {r['successes']}/{r['episodes']} [{lo:.2f}, {hi:.2f}] coll. {r['collisions']}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("evals", nargs="+", type=Path, help="cfrs eval JSONs (one env)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    results = [json.loads(p.read_text()) for p in args.evals]
    env_ids = {r["env_id"] for r in results}
    if len(env_ids) != 1:
        raise SystemExit(f"the JSONs were run in different envs: {sorted(env_ids)}")
    layouts = sorted({(r["seed"], r["n_obstacles"]) for res in results for r in res["records"]})
    route = route_outcomes(env_ids.pop(), layouts)
    clear = sum(route.values())
    print(f"blind route follower: {clear}/{len(route)} layouts clear")
    entries = [split(p, route) for p in args.evals]
    for entry in entries:
        tag = ",".join(entry["perturbed"]) or "as rendered"
        parts = "; ".join(line(entry, p) for p in ("all", "route_clear", "route_blocked"))
        print(f"{entry['eval']} ({tag}): {parts}")
    if args.json:
        record = {"route_clear_layouts": clear, "layouts": len(route), "evals": entries}
        atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
