"""What a trained TD3 critic believes at the states its policy visits, against what happens.

Why: the reach's fall after success (benchmarks/RESULTS.md) left deterministic policies that
stand still or cycle a few centimetres off the goal while validation had been at 75-100 %.
This probe asks the critic of such a model, at chosen steps of deterministic validation
episodes, for Q(s, a) of three actions: the policy's own, the route follower's
(`cfrs.envs.scripted.RouteFollower`, which succeeds on every layout) and a zero TCP step
(standing still). Beside them it measures the discounted Monte-Carlo returns, with the
learner's own gamma, of the policy and of the follower from that same state: the episode is
replayed from its seed with the policy's recorded actions up to the step, then the follower
takes over (the env is deterministic for a seed and actions). A critic that is right has
Q(pi) near MC(pi) and ranks the follower's action above the policy's where the follower's
return is higher.

    XLA_FLAGS=--xla_cpu_multi_thread_eigen=false MUJOCO_GL=egl .venv/bin/python \\
        benchmarks/critic_probe.py RUN [RUN ...] --layouts 4 --at 10,50,150 --json OUT.json

RUN is a run folder (its model.zip, the kept best) or a model file (model_last.zip).
SBX TD3 / DDPG models on state observations, with tcp_task or tcp_leg actions and phase goals.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

VALIDATION_SEED = 20_000_000
"""First validation layout seed of `cfrs train` (disjoint from training and held-out)."""


def critic_values(model, obs: np.ndarray, actions: list[np.ndarray]) -> np.ndarray:
    """min over the twin critics of Q(obs, a) for each action (SBX: ``qf_state``)."""
    import jax.numpy as jnp

    qf = model.policy.qf_state
    o = jnp.asarray(np.repeat(obs[None], len(actions), axis=0), dtype=jnp.float32)
    a = jnp.asarray(np.stack(actions), dtype=jnp.float32)
    return np.asarray(qf.apply_fn(qf.params, o, a)).min(axis=0).ravel()


def discounted(rewards: list[float], gamma: float) -> float:
    return float(sum(r * gamma**i for i, r in enumerate(rewards)))


def follower_return(env, seed: int, prefix: list[np.ndarray], gamma: float) -> tuple[float, bool]:
    """(discounted return, success) of the route follower from the state the policy's first
    ``len(prefix)`` actions reach on layout `seed`."""
    from cfrs.envs.scripted import RouteFollower

    env.reset(seed=seed)
    for action in prefix:
        env.step(action)
    follower = RouteFollower(env)
    rewards, info = [], {}
    while True:
        _, reward, terminated, truncated, info = env.step(follower())
        rewards.append(reward)
        if terminated or truncated:
            return discounted(rewards, gamma), bool(info.get("is_success"))


def probe_run(path: str, layouts: int, at: list[int]) -> dict:
    from cfrs.saved_runs.envs import env_factory
    from cfrs.saved_runs.models import load_model

    model, config = load_model(path)
    env = env_factory(config, monitor=False)()
    replay = env_factory(config, monitor=False)()
    rows, successes = [], 0
    for k in range(layouts):
        seed = VALIDATION_SEED + k
        obs, info = env.reset(seed=seed)
        observations, actions, rewards, infos = [], [], [], []
        while True:
            action, _ = model.predict(obs, deterministic=True)
            observations.append(obs)
            actions.append(np.asarray(action, dtype=np.float32))
            obs, reward, terminated, truncated, info = env.step(action)
            rewards.append(reward)
            infos.append(info)
            if terminated or truncated:
                break
        successes += bool(info.get("is_success"))
        for t in at:
            if t >= len(actions):
                continue
            stand = actions[t].copy()
            stand[:3] = 0.0
            # The follower's action at step t: replay to t and ask it.
            from cfrs.envs.scripted import RouteFollower

            replay.reset(seed=seed)
            for a in actions[:t]:
                replay.step(a)
            follow_action = np.asarray(RouteFollower(replay)(), dtype=np.float32)
            q_pi, q_follow, q_stand = critic_values(
                model, observations[t], [actions[t], follow_action, stand]
            )
            mc_follow, follow_ok = follower_return(replay, seed, actions[:t], config.gamma)
            before = infos[t - 1] if t > 0 else {}
            rows.append(
                {
                    "layout": k,
                    "step": t,
                    "e_pos_m": float(before.get("e_pos", np.nan)),
                    "route_index": before.get("route_index"),
                    "q_policy": float(q_pi),
                    "q_follower": float(q_follow),
                    "q_stand": float(q_stand),
                    "mc_policy": discounted(rewards[t:], config.gamma),
                    "mc_follower": mc_follow,
                    "policy_succeeds": bool(infos[-1].get("is_success")),
                    "follower_succeeds": follow_ok,
                }
            )

    def median(key: str) -> float:
        return float(np.median([r[key] for r in rows])) if rows else float("nan")

    over = [r["q_policy"] - r["mc_policy"] for r in rows]
    gap_q = [r["q_follower"] - r["q_policy"] for r in rows]
    gap_mc = [r["mc_follower"] - r["mc_policy"] for r in rows]
    return {
        "run": path,
        "gamma": config.gamma,
        "layouts": layouts,
        "policy_successes": successes,
        "median_q_policy": median("q_policy"),
        "median_mc_policy": median("mc_policy"),
        "median_overestimate": float(np.median(over)) if over else float("nan"),
        "median_critic_prefers_follower_by": float(np.median(gap_q)) if gap_q else float("nan"),
        "median_follower_better_by": float(np.median(gap_mc)) if gap_mc else float("nan"),
        "rows": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--layouts", type=int, default=4)
    parser.add_argument("--at", default="10,50,150", help="episode steps to probe")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    at = [int(x) for x in args.at.split(",")]
    results = []
    for run in args.runs:
        result = probe_run(run, args.layouts, at)
        results.append(result)
        summary = {k: v for k, v in result.items() if k != "rows"}
        print(json.dumps(summary))
        for r in result["rows"]:
            print(
                f"  layout {r['layout']} step {r['step']:3d} e {1000 * r['e_pos_m']:5.0f} mm "
                f"leg {r['route_index']}  Q pi {r['q_policy']:6.2f} follower "
                f"{r['q_follower']:6.2f} stand {r['q_stand']:6.2f}  |  MC pi "
                f"{r['mc_policy']:6.2f} follower {r['mc_follower']:6.2f}"
            )
    if args.json:
        from cfrs.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
