"""What the SBX obstacle-set encoder costs per gradient step, against SBX's MLP.

Three SBX TD3 learners on the cluttered reach: the MLP on the localized state (63 numbers,
the shipped recipe), the MLP on ``obstacles="all"`` (153) and ``set_encoder="deepsets"`` on
``obstacles="all"`` (`cfrs.agents.jax_set_encoder`). Each fills its replay buffer with the same
random-action steps, then the three are timed in alternating blocks of ``--updates`` gradient
steps (batch 256, one jitted SBX ``train`` call per block), so load on the machine falls on
all three alike. Writes a JSON with the machine and prints ms per gradient step.

    python benchmarks/set_encoder_update_speed.py --blocks 5 \
        --out benchmarks/set_encoder_update_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

VARIANTS = {
    "mlp_nearest": {"obstacles": "nearest", "set_encoder": "none"},
    "mlp_all": {"obstacles": "all", "set_encoder": "none"},
    "deepsets_all": {"obstacles": "all", "set_encoder": "deepsets"},
}


def learner(obstacles: str, set_encoder: str, fill: int):
    import gymnasium as gym
    import numpy as np

    import cfrs.envs  # noqa: F401
    from cfrs.agents.builders import AgentConfig, make_agent

    env = gym.make(
        "cfrs/ClutteredReach-v0",
        obstacles=obstacles,
        phase_goals=True,
        reward_route="geodesic",
        n_obstacles=5,
    )
    config = AgentConfig(
        algorithm="td3", library="sbx", set_encoder=set_encoder, buffer_size=fill + 10
    )
    model = make_agent(config, env)
    model.learning_starts = fill  # random actions only: no update while filling
    rng = np.random.default_rng(0)
    model.action_space.seed(int(rng.integers(1 << 31)))
    model.learn(fill)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--fill", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()

    import jax

    models = {name: learner(**kw, fill=args.fill) for name, kw in VARIANTS.items()}
    for model in models.values():  # compile outside the timed blocks
        model.train(gradient_steps=args.updates, batch_size=256)
    times = {name: [] for name in models}
    for _ in range(args.blocks):
        for name, model in models.items():
            start = time.perf_counter()
            model.train(gradient_steps=args.updates, batch_size=256)
            jax.block_until_ready(model.policy.qf_state.params)
            times[name].append((time.perf_counter() - start) / args.updates * 1e3)
    result = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "updates_per_block": args.updates,
        "ms_per_update": {name: statistics.median(t) for name, t in times.items()},
        "blocks_ms_per_update": times,
    }
    base = result["ms_per_update"]["mlp_nearest"]
    for name, ms in result["ms_per_update"].items():
        print(f"{name:14s} {ms:6.2f} ms per gradient step ({ms / base:.2f}x mlp_nearest)")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
