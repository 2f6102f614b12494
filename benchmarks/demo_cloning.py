"""How well an MLP clones the scripted controller from the hand-crafted state (offline, no RL).

A diagnostic for `cfrs.agents.demonstrations`: record scripted reach demonstrations (clean,
and with DART noise on the executed actions), fit an MLP policy by mean squared error
(inputs standardised), and run it deterministically on held-out layouts. It tells whether the
state carries what the demonstrator knows, and whether cloned behaviour survives its own
compounding errors, before any RL is spent on it:

    .venv/bin/python benchmarks/demo_cloning.py --episodes 200 --noise 0,0.3 --seeds 0,1

prints one markdown row per (noise, seed): successes, collisions and the median final
distance to B over `--eval` held-out layouts (seeds 10,000,000+), and what collided.
"""

from __future__ import annotations

import argparse
import collections
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch as th  # noqa: E402

import cfrs.envs  # noqa: E402, F401
from cfrs.agents.demonstrations import record_demonstrations  # noqa: E402
from cfrs.saved_runs.train_config import EVAL_SEED_BASE  # noqa: E402  (the held-out layouts)


def fit(transitions, seed: int, steps: int, hidden: int = 256):
    """MLP policy (tanh output) fitted to the labels; returns a numpy-in, numpy-out callable."""
    th.manual_seed(seed)
    x = th.as_tensor(np.stack([t["obs"] for t in transitions]))
    y = th.as_tensor(np.stack([t["label"] for t in transitions]))
    mean, std = x.mean(0), x.std(0) + 1e-3
    net = th.nn.Sequential(
        th.nn.Linear(x.shape[1], hidden),
        th.nn.ReLU(),
        th.nn.Linear(hidden, hidden),
        th.nn.ReLU(),
        th.nn.Linear(hidden, y.shape[1]),
        th.nn.Tanh(),
    )
    opt = th.optim.Adam(net.parameters(), lr=1e-3)
    generator = th.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = th.randint(0, len(x), (256,), generator=generator)
        loss = ((net((x[idx] - mean) / std) - y[idx]) ** 2).sum(1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    def policy(obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return net((th.as_tensor(obs)[None] - mean) / std)[0].numpy()

    return policy, float(loss.item())


def evaluate(env, policy, episodes: int) -> dict:
    outcomes, ends, contacts = [], [], collections.Counter()
    for k in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_BASE + k)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            done = terminated or truncated
        outcomes.append((bool(info["is_success"]), bool(info["collision"])))
        ends.append(float(info["e_pos"]))
        if info["collision"]:
            contacts[" / ".join(info.get("collision_pairs", [("?", "?")])[0])] += 1
    return {
        "successes": sum(s for s, _ in outcomes),
        "collisions": sum(c for _, c in outcomes),
        "median_final_e_pos_m": float(np.median(ends)),
        "contacts": dict(contacts.most_common(3)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=200, help="demonstration episodes")
    p.add_argument("--noise", default="0,0.3", help="comma-separated DART noise levels")
    p.add_argument("--seeds", default="0,1", help="network seeds")
    p.add_argument("--steps", type=int, default=6000, help="gradient steps (batch 256)")
    p.add_argument("--eval", type=int, default=20, help="held-out evaluation layouts")
    p.add_argument("--n-obstacles", type=int, default=3)
    args = p.parse_args()
    th.set_num_threads(1)
    env = gym.make("cfrs/TextileReach-v0", n_obstacles=args.n_obstacles, max_episode_steps=200)
    print(
        "| demo noise | net seed | demos (transitions) | fit loss | successes | collisions "
        "| median final e_pos (m) | most frequent contacts |"
    )
    print("|---:|---:|---|---:|---:|---:|---:|---|")
    for noise in (float(n) for n in args.noise.split(",")):
        transitions, successes = record_demonstrations(env, args.episodes, noise=noise)
        for seed in (int(s) for s in args.seeds.split(",")):
            policy, loss = fit(transitions, seed, args.steps)
            r = evaluate(env, policy, args.eval)
            print(
                f"| {noise:g} | {seed} | {successes} ({len(transitions)}) | {loss:.4f} "
                f"| {r['successes']}/{args.eval} | {r['collisions']}/{args.eval} "
                f"| {r['median_final_e_pos_m']:.3f} | {r['contacts'] or '-'} |",
                flush=True,
            )
    env.close()


if __name__ == "__main__":
    main()
