"""Training speed: env steps per second of `cfrs train`'s learners, learning included.

Run: `MUJOCO_GL=egl .venv/bin/python benchmarks/train_speed.py [--steps 600] [--threads 1]`.

Each case builds the env and the model exactly as `cfrs.training.train` does (DummyVecEnv
with Monitor + EpisodeStats, `make_agent`), fills `learning_starts` steps (random actions, not
timed), then times `--steps` further steps, each one env step plus one gradient step of
batch 64 (Table 5). Cases: DDPG with the MLP on the state obs and DDPG with the RGB-D CNN at
64 x 64 (EGL renderer: three cameras, RGB + depth). Reach, 3 obstacles, CFRS reward.
`--libraries` adds the SB3 vs SBX comparison on the shipped phase-goal recipe (TD3 and SAC,
MLP (256, 256), batch 256, tcp_task actions, phase goals), the two libraries back to back in
one process with the same env and hyper-parameters. `--config RECIPE --variant 'NAME:
field = value, ...'` (repeatable, as `time_to_success.py` takes them) times a recipe's
variants instead, e.g. the RL fine-tuning of a student with its critics on the images
against a critic on the state (`asymmetric = true`); a recipe with ``init_student`` starts
from the student, its cloning anchor included, and ``critic_warmup_steps`` is set to 0 so
every timed step updates the actor too. Prints a markdown table.

Run with XLA_FLAGS=--xla_cpu_multi_thread_eigen=false to give JAX one thread as torch has.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def measure(config, steps: int) -> tuple[float, float]:
    """(env steps/s of learning, env steps/s of the bare env with random actions)."""
    from cfrs.agents import make_agent
    from cfrs.saved_runs.envs import make_vec_env
    from cfrs.saved_runs.train_config import agent_config

    env = make_vec_env(config)
    model = make_agent(agent_config(config), env, buffer_size=config.buffer_size)
    if config.init_student is not None:
        from cfrs.training.train import check_student, start_from_student

        check_student(config)
        start_from_student(model, config)
    model.learn(config.learning_starts + 1)  # warm-up: random actions, first update
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    learn_rate = steps / (time.perf_counter() - t0)
    env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step([env.action_space.sample()])
    env_rate = steps / (time.perf_counter() - t0)
    env.close()
    return learn_rate, env_rate


def recipe_cases(recipe: Path, variants: list[str]) -> dict:
    """The recipe with each variant's changes, as TrainConfigs named by the variants."""
    from time_to_success import parse_variant

    from cfrs.configuration import from_dict, load_toml
    from cfrs.saved_runs.train_config import TrainConfig

    cases = {}
    for text in variants:
        variant = parse_variant(text)
        values = {**load_toml(TrainConfig, recipe), **variant.changes, "critic_warmup_steps": 0}
        cases[variant.name] = from_dict(TrainConfig, values, source=f"{recipe} + {variant.name}")
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--libraries", action="store_true", help="SB3 vs SBX (TD3, SAC)")
    parser.add_argument("--skip-paper", action="store_true", help="skip the DDPG cases")
    parser.add_argument("--config", type=Path, help="time this recipe's --variant cases only")
    parser.add_argument(
        "--variant", action="append", default=[], help="NAME: field = value, ... (repeat)"
    )
    args = parser.parse_args()

    import torch as th

    from cfrs.saved_runs.train_config import TrainConfig

    th.set_num_threads(args.threads)
    cases = {}
    if args.config is not None:
        cases = recipe_cases(args.config, args.variant or ["recipe:"])
    elif not args.skip_paper:
        cases["DDPG, MLP (400, 300), state (60)"] = TrainConfig(buffer_size=100_000)
        cases["DDPG, CNN 64 x 64 RGB-D x 3 cameras"] = TrainConfig(
            obs_mode="rgbd", image_size=64, renderer="egl", buffer_size=5_000
        )
    if args.libraries:
        recipe = dict(
            action_mode="tcp_task",
            phase_goals=True,
            net_arch=(256, 256),
            batch_size=256,
            buffer_size=100_000,
            noise="gaussian",
            max_episode_steps=200,
        )
        for algorithm in ("td3", "sac"):
            for library in ("sb3", "sbx"):
                name = f"{algorithm.upper()} {library}, MLP (256, 256), batch 256, phase goals"
                cases[name] = TrainConfig(algorithm=algorithm, library=library, **recipe)
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {th.__version__}, {args.threads} thread(s), device {args.device}"
    )
    print("| learner | train steps/s | env alone steps/s |")
    print("|---|---|---|")
    for name, config in cases.items():
        config = TrainConfig(**{**config.__dict__, "learning_starts": 200, "device": args.device})
        learn_rate, env_rate = measure(config, args.steps)
        print(f"| {name} | {learn_rate:.1f} | {env_rate:.1f} |", flush=True)


if __name__ == "__main__":
    main()
