"""Training speed: env steps per second of `cfrs train`'s learners, learning included.

Run: `MUJOCO_GL=egl .venv/bin/python benchmarks/train_speed.py [--steps 600] [--threads 1]`.

Each case builds the env and the model exactly as `cfrs.experiments.train` does (DummyVecEnv
with Monitor + EpisodeStats, `make_agent`), fills `learning_starts` steps (random actions, not
timed), then times `--steps` further steps, each one env step plus one gradient step of
batch 64 (Table 5). Cases: DDPG with the MLP on the state obs and DDPG with the RGB-D CNN at
64 x 64 (EGL renderer: three cameras, RGB + depth). Reach, 3 obstacles, CFRS reward.
Prints a markdown table.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def measure(config, steps: int) -> tuple[float, float]:
    """(env steps/s of learning, env steps/s of the bare env with random actions)."""
    from cfrs.agents import make_agent
    from cfrs.experiments.train import agent_config, make_vec_env

    env = make_vec_env(config)
    model = make_agent(agent_config(config), env, buffer_size=config.buffer_size)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    import torch as th

    from cfrs.experiments.train import TrainConfig

    th.set_num_threads(args.threads)
    cases = {
        "DDPG, MLP (400, 300), state (47)": TrainConfig(buffer_size=100_000),
        "DDPG, CNN 64 x 64 RGB-D x 3 cameras": TrainConfig(
            obs_mode="rgbd", image_size=64, renderer="egl", buffer_size=5_000
        ),
    }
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
