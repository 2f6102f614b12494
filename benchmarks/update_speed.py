"""What one gradient step of the shipped learner costs, and what fusing and shrinking save.

The shipped recipes take one SBX TD3 gradient step per env step, and the step is about 90 %
of a run's time. This measures the learner alone, on a filled replay buffer of the 63-dim
state (no env), in one process with alternating blocks so that the variants share the load:

- ``per_step``: one gradient step per `train` call, as `train_freq = 1` runs it;
- ``fused K``: K gradient steps in one call (`train_freq = gradient_steps = K`: SBX samples
  K batches at once and runs them in one jitted loop);
- the same per-step call at batch 512 and with 128 x 128 networks;
- the obstacle-set learner (153-dim state, SBX DeepSets encoder) per step and fused.

    XLA_FLAGS=--xla_cpu_multi_thread_eigen=false python benchmarks/update_speed.py \
        --blocks 3 --updates 512 --json benchmarks/update_speed.json

Run it again without XLA_FLAGS for XLA's multi-threaded Eigen (both cores on one update).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from cfrs.agents import AgentConfig, make_agent
from cfrs.atomic import atomic_write_text
from cfrs.envs.observations import state_layout

STATE_DIM, ACTION_DIM = 63, 6


class StateSpaces(gym.Env):
    """The spaces of the state env (`dim` 63, or 153 with the obstacle set), for building
    the learner; never stepped."""

    def __init__(self, dim: int = STATE_DIM):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, False, {}


def learner(batch_size: int, net_arch: tuple[int, ...], set_encoder: str = "none"):
    """The shipped recipes' SBX TD3 (learning rate 3e-4, gamma 0.95), its buffer filled with
    20,000 random transitions; with ``set_encoder="deepsets"`` on the 153-dim state of
    ``obstacles = "all"`` (the cluttered obstacle-set recipes)."""
    config = AgentConfig(
        library="sbx",
        algorithm="td3",
        learning_rate=3e-4,
        gamma=0.95,
        batch_size=batch_size,
        net_arch=net_arch,
        buffer_size=20_000,
        learning_starts=0,
        noise="gaussian",
        seed=0,
        set_encoder=set_encoder,
    )
    dim = STATE_DIM if set_encoder == "none" else state_layout("all")["obstacle_set"].stop
    model = make_agent(config, StateSpaces(dim))
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    buffer = model.replay_buffer
    buffer.observations[:] = rng.normal(size=buffer.observations.shape).astype(np.float32)
    buffer.next_observations[:] = rng.normal(size=buffer.observations.shape).astype(np.float32)
    buffer.actions[:] = rng.uniform(-1, 1, buffer.actions.shape).astype(np.float32)
    buffer.rewards[:] = rng.normal(size=buffer.rewards.shape).astype(np.float32)
    buffer.full, buffer.pos = True, 0
    return model


def rate(model, fused: int, updates: int) -> float:
    """Gradient steps per second over `updates` steps in calls of `fused` steps each."""
    for _ in range(2):  # compile: K is static, and so is TD3's policy-delay offset
        model.train(gradient_steps=fused, batch_size=model.batch_size)
    start = time.perf_counter()
    for _ in range(updates // fused):
        model.train(gradient_steps=fused, batch_size=model.batch_size)
    return (updates // fused) * fused / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--blocks", type=int, default=3)
    p.add_argument("--updates", type=int, default=512, help="gradient steps per variant a block")
    p.add_argument("--load", default="", help="what else ran on the machine (for the JSON)")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    models = {
        "batch256_net256": learner(256, (256, 256)),
        "batch512_net256": learner(512, (256, 256)),
        "batch256_net128": learner(256, (128, 128)),
        "deepsets": learner(256, (256, 256), "deepsets"),
    }
    variants = {
        "per_step": ("batch256_net256", 1),
        "fused 8": ("batch256_net256", 8),
        "fused 32": ("batch256_net256", 32),
        "per_step, batch 512": ("batch512_net256", 1),
        "per_step, net 128 x 128": ("batch256_net128", 1),
        "per_step, obstacle set (DeepSets)": ("deepsets", 1),
        "fused 8, obstacle set (DeepSets)": ("deepsets", 8),
    }
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.blocks):
        for name, (model, fused) in variants.items():
            rates[name].append(rate(models[model], fused, args.updates))
    base = float(np.median(rates["per_step"]))
    print(f"| variant | gradient steps/s (median of {args.blocks}) | vs per step |")
    print("|---|---|---|")
    for name, values in rates.items():
        median = float(np.median(values))
        print(f"| {name} | {median:,.0f} | {median / base:.2f}x |")
    if args.json:
        result = {
            "machine": {"platform": platform.platform(), "cores": os.cpu_count()},
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "load": args.load,
            "updates_per_block": args.updates,
            "gradient_steps_per_s": rates,
        }
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
