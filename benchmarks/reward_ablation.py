"""Reward ablation (Section 5.3): state-based DDPG on the reach segment, URS vs UFRS vs CFRS.

Each (reward, seed) run trains in its own process (`--parallel` at a time), logs every training
episode and a periodic deterministic evaluation on held-out seeds, and the parent aggregates:

    .venv/bin/python benchmarks/reward_ablation.py --steps 150000 --seeds 0,1,2 --parallel 2

writes `runs/ablation/<algo>/` with per-run `episodes.jsonl` and `evals.jsonl`, `summary.json`,
`learning_curves.png`, and prints the markdown table recorded in benchmarks/RESULTS.md.
`--aggregate-only` redraws from existing run folders.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

EVAL_SEED_BASE = 10_000_000  # evaluation layouts never seen in training


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rewards", default="urs,ufrs,cfrs")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--steps", type=int, default=150_000)
    p.add_argument("--algo", default="ddpg", choices=["ddpg", "td3"])
    p.add_argument("--parallel", type=int, default=2)
    p.add_argument("--n-obstacles", type=int, default=3)
    p.add_argument("--max-episode-steps", type=int, default=200)
    p.add_argument("--eval-every", type=int, default=5000)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--learning-rate", type=float, default=1e-3)
    p.add_argument("--ou-sigma", type=float, default=0.2)
    p.add_argument(
        "--demos",
        type=int,
        default=0,
        help="scripted episodes put into the replay buffer first (not pure RL)",
    )
    p.add_argument(
        "--scripted-starts",
        type=float,
        default=0.0,
        help="fraction of training episodes starting part-way along the scripted path "
        "(cfrs.envs.curriculum; not pure RL)",
    )
    p.add_argument("--action-mode", default="joint", choices=["joint", "tcp"])
    p.add_argument("--out", type=Path, default=Path("runs/ablation"))
    p.add_argument("--aggregate-only", action="store_true")
    p.add_argument("--worker", nargs=2, metavar=("REWARD", "SEED"), help=argparse.SUPPRESS)
    return p.parse_args()


def make_env(args, reward: str, training: bool = False):
    import gymnasium as gym

    import cfrs.envs  # noqa: F401  (registers the ids)
    from cfrs.envs.curriculum import ScriptedStarts

    env = gym.make(
        "cfrs/TextileReach-v0",
        reward=reward,
        n_obstacles=args.n_obstacles,
        max_episode_steps=args.max_episode_steps,
        action_mode=args.action_mode,
    )
    if training and args.scripted_starts > 0:
        env = ScriptedStarts(env, args.scripted_starts)
    return env


def worker(args, reward: str, seed: int) -> None:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from cfrs.agents import AgentConfig, exploration_callback, make_agent

    torch.set_num_threads(1)
    run_dir = args.out / args.algo / f"{reward}__seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    env = make_env(args, reward, training=True)
    eval_env = make_env(args, reward)
    # the package's own builder: OU noise with dt = 1 and the epsilon decay, as `cfrs train`
    agent = AgentConfig(
        algorithm=args.algo,
        learning_rate=args.learning_rate,
        batch_size=64,
        buffer_size=args.steps,
        learning_starts=2000,
        ou_sigma=args.ou_sigma,
        net_arch=(256, 256),
        seed=seed,
        device="cpu",
    )
    model = make_agent(agent, env)

    if args.demos:
        add_demonstrations(model, env, args.demos)

    episodes = open(run_dir / "episodes.jsonl", "w")
    evals = open(run_dir / "evals.jsonl", "w")

    def evaluate(step: int) -> None:
        wins = hits = 0
        lengths = []
        for k in range(args.eval_episodes):
            obs, _ = eval_env.reset(seed=EVAL_SEED_BASE + k)
            done, n, info = False, 0, {}
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, term, trunc, info = eval_env.step(action)
                done, n = term or trunc, n + 1
            wins += info["is_success"]
            hits += info["collision"]
            lengths.append(n)
        rec = {
            "step": step,
            "success": wins / args.eval_episodes,
            "collision": hits / args.eval_episodes,
            "length": float(np.mean(lengths)),
        }
        evals.write(json.dumps(rec) + "\n")
        evals.flush()

    class Log(BaseCallback):
        def __init__(self):
            super().__init__()
            self.ret = 0.0
            self.t0 = time.time()

        def _on_step(self) -> bool:
            info = self.locals["infos"][0]
            self.ret += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                rec = {
                    "step": self.num_timesteps,
                    "return": self.ret,
                    "success": bool(info.get("is_success")),
                    "collision": bool(info.get("collision")),
                    "e_pos": float(info["e_pos"]),
                    "nearest": info.get("nearest", ""),
                    "time": time.time() - self.t0,
                }
                episodes.write(json.dumps(rec) + "\n")
                self.ret = 0.0
            if self.num_timesteps % args.eval_every == 0:
                episodes.flush()
                evaluate(self.num_timesteps)
            return True

    evaluate(0)
    model.learn(
        total_timesteps=args.steps, callback=CallbackList([Log(), exploration_callback(agent)])
    )
    episodes.close()
    evals.close()


def add_demonstrations(model, env, n_episodes: int) -> int:
    """Scripted-controller transitions into the replay buffer (DDPGfD-style prefill).

    Demonstration layouts use seeds 20,000,000+ (disjoint from training and evaluation). The
    rewards are the env's own, so every reward system sees its own signal along the same paths.
    """
    from cfrs.envs.scripted import ScriptedPolicy

    added = 0
    for k in range(n_episodes):
        obs, _ = env.reset(seed=20_000_000 + k)
        policy = ScriptedPolicy(env.unwrapped)
        policy.reset()
        done = False
        while not done:
            action = policy(obs)
            nxt, r, term, trunc, info = env.step(action)
            info = {**info, "TimeLimit.truncated": bool(trunc and not term)}
            model.replay_buffer.add(
                obs[None], nxt[None], action[None], np.array([r]), np.array([term or trunc]), [info]
            )
            obs, done, added = nxt, term or trunc, added + 1
    return added


def read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def first_reaching(steps: np.ndarray, success: np.ndarray, level: float = 0.8) -> float | None:
    hit = np.flatnonzero(success >= level)
    return float(steps[hit[0]]) if hit.size else None


def aggregate(args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = args.out / args.algo
    rewards, seeds = args.rewards.split(","), [int(s) for s in args.seeds.split(",")]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    summary = {}
    for reward in rewards:
        curves = [read_jsonl(root / f"{reward}__seed{s}" / "evals.jsonl") for s in seeds]
        curves = [c for c in curves if c]
        if not curves:
            continue
        n = min(len(c) for c in curves)
        steps = np.array([r["step"] for r in curves[0][:n]])
        succ = np.array([[r["success"] for r in c[:n]] for c in curves])
        coll = np.array([[r["collision"] for r in c[:n]] for c in curves])
        for ax, data, name in ((axes[0], succ, "success"), (axes[1], coll, "collision")):
            mean = data.mean(0)
            ax.plot(steps, mean, label=reward.upper())
            ax.fill_between(steps, data.min(0), data.max(0), alpha=0.2)
            ax.set_title(f"evaluation {name} rate ({len(curves)} seeds, min-max band)")
        last = slice(-3, None)  # final performance: mean of the last three evaluations
        mean_succ = succ.mean(0)
        summary[reward] = {
            "seeds": len(curves),
            "final_steps": int(steps[-1]),
            "final_success": float(succ[:, last].mean()),
            "final_success_per_seed": succ[:, last].mean(1).tolist(),
            "final_collision": float(coll[:, last].mean()),
            "steps_to_80pct_mean_curve": first_reaching(steps, mean_succ),
            "steps_to_80pct_per_seed": [first_reaching(steps, s) for s in succ],
        }
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.set_ylim(-0.02, 1.02)
        ax.legend()
    fig.suptitle(f"reach segment, {args.n_obstacles} obstacles, {args.algo.upper()}, state obs")
    fig.tight_layout()
    fig.savefig(root / "learning_curves.png", dpi=110)
    (root / "summary.json").write_text(json.dumps(summary, indent=2))
    print("| reward | seeds | env steps | final success | final collision | steps to 80 % |")
    print("|---|---:|---:|---:|---:|---|")
    for reward, s in summary.items():
        print(
            f"| {reward.upper()} | {s['seeds']} | {s['final_steps']} | {s['final_success']:.2f} "
            f"| {s['final_collision']:.2f} | {s['steps_to_80pct_mean_curve'] or 'not reached'} |"
        )


def main() -> None:
    args = parse()
    if args.worker:
        worker(args, args.worker[0], int(args.worker[1]))
        return
    if not args.aggregate_only:
        jobs = [(r, s) for s in args.seeds.split(",") for r in args.rewards.split(",")]
        passthrough = [a for a in sys.argv[1:] if a != "--aggregate-only"]
        running: list[subprocess.Popen] = []
        while jobs or running:
            while jobs and len(running) < args.parallel:
                reward, seed = jobs.pop(0)
                cmd = [sys.executable, __file__, *passthrough, "--worker", reward, seed]
                running.append(subprocess.Popen(cmd))
                print(f"started {reward} seed {seed}", flush=True)
            time.sleep(5)
            for p in [p for p in running if p.poll() is not None]:
                running.remove(p)
                if p.returncode:
                    print(f"worker failed with exit code {p.returncode}: {p.args}", flush=True)
    aggregate(args)


if __name__ == "__main__":
    main()
