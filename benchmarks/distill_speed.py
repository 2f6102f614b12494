"""Speed of `cfrs distill`'s two halves: image env steps and student-training samples.

Run: `MUJOCO_GL=egl .venv/bin/python benchmarks/distill_speed.py [--seconds 10] [--size 64]`.

For each renderer (egl: RGB + depth through Mesa's llvmpipe, raycast: depth by MuJoCo ray
casts, no OpenGL) the reach env with phase goals renders three cameras at ``--size`` px per
step, and three rates are measured over ``--seconds`` each (resets inside the timing):

* env steps/s: the env stepped with the route teacher's actions (`collect` with beta = 1,
  so the student is never called); this is the env and its cameras, plus the teacher;
* DAgger steps/s: `collect` with beta = 0: the student's forward pass on every step too;
* training samples/s: `fit` (MSE, Adam, batch ``--batch-size``) over the samples collected,
  one epoch counted as samples processed per second.

Per core: BLAS, torch and llvmpipe are pinned to one thread, and every rate is given per
wall second and per CPU second of the process (the second is the per-core rate on a shared
machine). The issue asks for these rates
alongside the student's success (<= 2 hours of one CPU core per student). Prints a markdown
table for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch as th  # noqa: E402

from cfrs.distillation import distill as D  # noqa: E402
from cfrs.saved_runs.distill_config import (  # noqa: E402
    DistillConfig,
    layout_seed,
    student_env_kwargs,
    teacher_env_config,
)
from cfrs.saved_runs.envs import make_env  # noqa: E402


class Clock:
    """Wall and process CPU time since its start: on a shared machine the rate per CPU
    second is the per-core figure (the issue's budget is in CPU-core hours)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def rates(self, count: int) -> tuple[float, float]:
        wall = time.perf_counter() - self.wall
        cpu = time.process_time() - self.cpu
        return count / wall, count / max(cpu, 1e-9)

    def elapsed(self) -> float:
        return time.perf_counter() - self.wall


def timed_collect(env, teacher, student, beta: float, seconds: float, first: int):
    """Whole episodes of `collect` until `seconds` have passed: ((per wall s, per CPU s),
    the rollouts)."""
    rng = np.random.default_rng(0)
    parts, steps, k = [], 0, first
    clock = Clock()
    while clock.elapsed() < seconds:
        rollouts = D.collect(env, teacher, student, beta, [layout_seed(0, k)], rng)
        parts.append(rollouts)
        steps += len(rollouts.labels)
        k += 1
    return clock.rates(steps), parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0, help="per measurement")
    parser.add_argument("--size", type=int, default=64, help="camera width = height (px)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--max-steps", type=int, default=200, help="episode step limit")
    parser.add_argument("--renderers", default="egl,raycast")
    args = parser.parse_args()
    th.set_num_threads(1)

    rows = []
    for renderer in args.renderers.split(","):
        config = DistillConfig(
            renderer=renderer, image_size=args.size, max_episode_steps=args.max_steps
        )
        env = make_env(config.env_id, student_env_kwargs(config, teacher_env_config(config)))
        env.reset(seed=0)  # the GL context and route planner warm up outside the timing
        teacher = D.RouteTeacher(env)
        student = D.make_student(env.observation_space, config)
        env_rate, parts = timed_collect(env, teacher, student, 1.0, args.seconds, 0)
        dagger_rate, more = timed_collect(env, teacher, student, 0.0, args.seconds, 1000)
        buffer = D.Buffer(env.observation_space, sum(len(p.labels) for p in parts + more))
        for p in parts + more:
            buffer.extend(p.obs, p.labels)
        optimizer = th.optim.Adam(student.parameters(), lr=config.learning_rate)
        D.fit(student, optimizer, buffer, 1, args.batch_size, th.Generator().manual_seed(0))
        clock, samples = Clock(), 0
        while clock.elapsed() < args.seconds:
            D.fit(student, optimizer, buffer, 1, args.batch_size, th.Generator().manual_seed(1))
            samples += len(buffer)
        train_rate = clock.rates(samples)
        env.close()
        rows.append((renderer, env_rate, dagger_rate, train_rate, len(buffer)))

    print(
        f"distill speed, 3 cameras at {args.size} x {args.size} px, batch {args.batch_size}, "
        f"one thread ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)\n"
    )
    print("rates per wall second / per CPU second of this process\n")
    print("| renderer | env steps/s | DAgger steps/s | training samples/s | samples |")
    print("|---|---:|---:|---:|---:|")
    for renderer, env_rate, dagger_rate, train_rate, n in rows:
        cells = [f"{wall:.1f} / {cpu:.1f}" for wall, cpu in (env_rate, dagger_rate, train_rate)]
        print(f"| {renderer} | {' | '.join(cells)} | {n} |")


if __name__ == "__main__":
    main()
