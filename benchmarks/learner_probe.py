"""Quick learner probes on a cell segment: SB3 or SBX TD3/SAC, evaluated every `every` steps.

The diagnosis runs of benchmarks/RESULTS.md ("Phase goals: why the learners failed") used this
script before the findings went into `cfrs train`; it is kept so that those numbers can be
reproduced. Each evaluation runs 20 deterministic episodes on the validation seeds
(20 000 000 + k) and prints one JSON line: success and collision rates, the mean latched route
index, the median final position error (m) and orientation error (deg).

    XLA_FLAGS=--xla_cpu_multi_thread_eigen=false MUJOCO_GL=egl .venv/bin/python \\
        benchmarks/learner_probe.py td3 60000 mode=tcp_task noise=0.1 seed=1

Options (key=value): seg (Reach, Transfer, Return, Full), reward, pg (1/0: phase goals), mode
(joint, tcp, tcp_task), tilt (max_task_tilt, rad), align (align_step_scale), nobs, seed, T
(episode limit), lib (sbx or sb3), lr, bs, ls (learning_starts), gamma, noise (TD3 gaussian
std; SAC explores by its own policy), every.
"""

from __future__ import annotations

import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np

import cfrs.envs  # noqa: F401  (registers the ids)


def main() -> None:
    alg, steps = sys.argv[1], int(sys.argv[2])
    opts = dict(a.split("=", 1) for a in sys.argv[3:])
    kwargs = dict(
        n_obstacles=int(opts.get("nobs", 3)),
        phase_goals=opts.get("pg", "1") == "1",
        action_mode=opts.get("mode", "tcp"),
        max_episode_steps=int(opts.get("T", 200)),
        reward=opts.get("reward", "cfrs"),
    )
    if "tilt" in opts:
        kwargs["max_task_tilt"] = float(opts["tilt"])
    if "align" in opts:
        kwargs["align_step_scale"] = float(opts["align"])
    env_id = f"cfrs/Textile{opts.get('seg', 'Reach')}-v0"
    if opts.get("lib", "sbx") == "sb3":
        import stable_baselines3 as lib
    else:
        import sbx as lib
    model_kwargs = dict(
        learning_starts=int(opts.get("ls", 2000)),
        batch_size=int(opts.get("bs", 256)),
        policy_kwargs=dict(net_arch=[256, 256]),
        seed=int(opts.get("seed", 0)),
        learning_rate=float(opts.get("lr", 1e-3)),
        gamma=float(opts.get("gamma", 0.99)),
    )
    if alg == "td3" and "noise" in opts:
        from stable_baselines3.common.noise import NormalActionNoise

        model_kwargs["action_noise"] = NormalActionNoise(
            np.zeros(6), float(opts["noise"]) * np.ones(6)
        )
    model = {"td3": lib.TD3, "sac": lib.SAC}[alg](
        "MlpPolicy", gym.make(env_id, **kwargs), **model_kwargs
    )
    ev = gym.make(env_id, **kwargs)
    t0, done, every = time.time(), 0, int(opts.get("every", 5000))
    while done < steps:
        model.learn(every, reset_num_timesteps=False)
        done += every
        ends = []
        for k in range(20):
            obs, info = ev.reset(seed=20_000_000 + k)
            while True:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = ev.step(action)
                if terminated or truncated:
                    break
            ends.append(info)
        record = {
            "step": done,
            "wall_s": round(time.time() - t0),
            "success": float(np.mean([i["is_success"] for i in ends])),
            "collision": float(np.mean([i["collision"] for i in ends])),
            "route": float(np.mean([i["route_index"] for i in ends])),
            "median_e_pos": float(np.median([i["e_pos"] for i in ends])),
            "median_e_rot": float(np.median([i["e_rot"] for i in ends])),
        }
        print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
