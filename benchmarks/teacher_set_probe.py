"""Does a state policy need the obstacle inputs it reads? Its success with them blanked.

    MUJOCO_GL=egl .venv/bin/python benchmarks/teacher_set_probe.py \
        --runs 'benchmarks/reproduce_clutter_cpu/trials/CL1__cfrs_pg_all__*/ClutteredReach*' \
        --episodes 100 --json benchmarks/teacher_set_probe.json

A student distilled from an obstacle-set teacher can only learn to look where the teacher's
action depends on the boxes. This drives each `obstacles = "all"` run on the same held-out
layouts (seeds 10,000,000 + k, all at --n-obstacles) with its state as it is and with the
obstacle set zeroed (every row masked out: the policy is told there are no movable boxes;
d_min and nearest_dir, the localized inputs, stay), and splits both by whether the blind
route follower gets through each layout (`blind_route_split.route_outcomes`). A teacher
that still passes most route-blocked layouts without its set has a habitual detour that
its joints and route carry, and its student need not look to copy it.

`--conditions 'as is,blind'` adds the teacher told nothing of any obstacle: the set zeroed,
d_min at its cap (0.5 m), nearest_dir zero and the CFRS phase weights (which blend on the
safety cost of d_min mid-course) those of its latched route phase, as if the cell were empty
(the beam and posts vanish from these inputs too). Its success on route-blocked layouts is
what a student could copy with no eyes at all. Runs without an obstacle set (the localized state)
take every condition but "set blanked".
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import numpy as np
from blind_route_split import route_outcomes

from cfrs.atomic import atomic_write_text
from cfrs.envs.cell_env import state_layout
from cfrs.envs.observations import OBSTACLE_VIEWS
from cfrs.evaluation.episodes import run_episode
from cfrs.evaluation.evaluate import EvalConfig, factories
from cfrs.evaluation.stats import outcome_rates
from cfrs.saved_runs.train_config import EVAL_SEED_BASE

D_MIN_CAP = 0.5
"""d_min's value with nothing within reach (the state caps it there)."""
CONDITIONS: dict[str, dict[str, float | str]] = {
    "as is": {},
    "set blanked": {"obstacle_set": 0.0},
    "blind": {
        "obstacle_set": 0.0,
        "d_min": D_MIN_CAP,
        "nearest_dir": 0.0,
        "phase": "route_phase",  # nothing near: the latched phase's rule base alone
    },
}
"""Each condition's state fields and the value they are held at (a field's name: that
field's own values, of the same length)."""


class Blanked:
    """The policy, fed its state with some fields held at fixed values."""

    def __init__(self, policy, fills: list[tuple[slice, float | slice]]) -> None:
        self.policy, self.fills = policy, fills

    def reset(self, seed: int | None = None) -> None:
        self.policy.reset(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.array(obs, copy=True)
        for block, value in self.fills:
            obs[..., block] = obs[..., value] if isinstance(value, slice) else value
        return self.policy(obs)


def probe(
    run: str, episodes: int, n: int, conditions: list[str]
) -> tuple[str, dict[str, list[dict]]]:
    env_factory, policy_factory, env_id = factories(EvalConfig(policy=run))
    env = env_factory(n)
    sizes = {v: max(b.stop for b in state_layout(v).values()) for v in OBSTACLE_VIEWS}
    view = next((v for v, size in sizes.items() if env.observation_space.shape == (size,)), None)
    if view is None:
        raise SystemExit(f"{run}: not a state policy of the cell ({env.observation_space.shape})")
    layout = state_layout(view)
    rows: dict[str, list[dict]] = {}
    try:
        for name in conditions:
            held = {f: v for f, v in CONDITIONS[name].items() if f in layout}
            if CONDITIONS[name] and not held:
                continue  # "set blanked" of a localized run: it has no set
            rows[name] = []
            policy = policy_factory(env, EVAL_SEED_BASE)  # run_episode resets it each episode
            if held:
                fills = [
                    (layout[field], layout[value] if isinstance(value, str) else value)
                    for field, value in held.items()
                ]
                policy = Blanked(policy, fills)
            for k in range(episodes):
                record = run_episode(env, policy, k, EVAL_SEED_BASE + k, n)
                rows[name].append(
                    {"seed": record.seed, "success": record.success, "collision": record.collision}
                )
    finally:
        env.close()
    return env_id, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", required=True, help="glob of obstacles-'all' run folders")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--n-obstacles", type=int, default=7)
    parser.add_argument("--json", type=Path)
    parser.add_argument(
        "--conditions", default="as is,set blanked", help=f"comma list of {list(CONDITIONS)}"
    )
    args = parser.parse_args()
    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown or not conditions:
        raise SystemExit(f"--conditions: {unknown or 'none'} not among {list(CONDITIONS)}")
    runs = sorted(glob.glob(args.runs))
    if not runs:
        raise SystemExit(f"no run folder matches {args.runs!r}")
    route = None
    out = []
    for run in runs:
        env_id, rows = probe(run, args.episodes, args.n_obstacles, conditions)
        if route is None:
            layouts = [(EVAL_SEED_BASE + k, args.n_obstacles) for k in range(args.episodes)]
            route = route_outcomes(env_id, layouts)
        entry = {"run": run, "conditions": {}}
        for name, records in rows.items():
            blocked = [r for r in records if not route[(r["seed"], args.n_obstacles)]]
            entry["conditions"][name] = {
                "all": outcome_rates(records),
                "route_blocked": outcome_rates(blocked),
            }
            a, b = entry["conditions"][name]["all"], entry["conditions"][name]["route_blocked"]
            print(
                f"{Path(run).name} {name:11s} success {a['successes']}/{a['episodes']} "
                f"(collisions {a['collisions']}); route-blocked layouts "
                f"{b['successes']}/{b['episodes']}",
                flush=True,
            )
        out.append(entry)
    if args.json:
        record = {"n_obstacles": args.n_obstacles, "route_clear": sum(route.values()), "runs": out}
        atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
