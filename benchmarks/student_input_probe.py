"""Which inputs a distilled RGB-D student acts on: its success with one input group blanked.

    MUJOCO_GL=egl .venv/bin/python benchmarks/student_input_probe.py \
        --runs 'runs/distill/TextileReach-v0__distill_route__*' --episodes 40 \
        --json benchmarks/student_input_probe.json

A robustness test of the images (depth noise, moved cameras) means something only if the
student reads the images. For every run this drives the student on held-out layouts (seeds
10 000 000 + k, 3-7 obstacles, the episodes `cfrs eval` runs) with its observation as it is
and with one group of inputs replaced by zeros: the cameras (depth, and RGB where the student
has it: what a blind student sees), the route (latched phase, fraction done, vector to the
active phase goal), the joints. It prints success and collisions per condition, with Wilson
intervals, and the mean change of the action when the group is blanked, measured on the
states of the unchanged episodes.
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

import numpy as np

import cfrs.envs  # noqa: F401  (registers the envs)
from cfrs.atomic import atomic_write_text
from cfrs.evaluation.episodes import run_episode
from cfrs.evaluation.evaluate import EvalConfig, factories
from cfrs.evaluation.stats import outcome_rates
from cfrs.saved_runs.train_config import EVAL_SEED_BASE

GROUPS = {"none": (), "cameras": ("depth", "rgb"), "route": ("route",), "joints": ("joints",)}
OBSTACLES = (3, 4, 5, 6, 7)


def blanked(obs: dict, keys: tuple[str, ...]) -> dict:
    return {k: np.zeros_like(v) if k in keys else v for k, v in obs.items()}


class BlankedPolicy:
    """The student, fed its observation with `keys` set to zero; records how far the blank
    moves the action in the states it visits (measured against the unblanked action)."""

    def __init__(self, student, keys: tuple[str, ...]) -> None:
        self.student, self.keys = student, keys
        self.changes: list[float] = []

    def reset(self, seed: int | None = None) -> None:
        self.student.reset(seed)

    def __call__(self, obs: dict) -> np.ndarray:
        action = self.student(blanked(obs, self.keys))
        if self.keys:
            self.changes.append(float(np.abs(action - self.student(obs)).max()))
        return action


def probe(run: str, episodes: int, groups: list[str]) -> dict:
    env_factory, policy_factory, env_id = factories(EvalConfig(policy=run))
    envs = {n: env_factory(n) for n in OBSTACLES}
    out = {"run": run, "env_id": env_id, "episodes": episodes, "conditions": {}}
    try:
        for group in groups:
            rows, changes = [], []
            for k in range(episodes):
                n = OBSTACLES[k % len(OBSTACLES)]
                policy = BlankedPolicy(policy_factory(envs[n], EVAL_SEED_BASE), GROUPS[group])
                record = run_episode(envs[n], policy, k, EVAL_SEED_BASE + k, n)
                rows.append({"success": record.success, "collision": record.collision})
                changes += policy.changes
            rates = outcome_rates(rows)
            rates["mean_max_action_change"] = float(np.mean(changes)) if changes else 0.0
            out["conditions"][group] = rates
            print(
                f"{Path(run).name} {group:8s} success {rates['successes']}/{episodes} "
                f"{[round(v, 3) for v in rates['success_ci95']]} collisions {rates['collisions']} "
                f"action change {rates['mean_max_action_change']:.3f}",
                flush=True,
            )
    finally:
        for env in envs.values():
            env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", required=True, help="glob of distill run folders")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--groups", default="cameras,route,joints", help=f"of {list(GROUPS)}")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    runs = sorted(glob.glob(args.runs))
    if not runs:
        raise SystemExit(f"no run folder matches {args.runs!r}")
    groups = args.groups.split(",")
    unknown = sorted(set(groups) - set(GROUPS))
    if unknown:
        raise SystemExit(f"--groups: {unknown} are not input groups; choose from {list(GROUPS)}")
    results = [probe(run, args.episodes, groups) for run in runs]
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
