"""Reward ablation (Section 5.3): state-based DDPG/TD3 on the reach segment, URS vs UFRS vs CFRS.

Each (reward, seed) run is a `cfrs train` run (`cfrs.training.train.train`, the same code
and agent builder a user runs) in its own process, `--parallel` at a time; the parent then
aggregates the runs' periodic evaluations (eval_history.jsonl, validation seeds) and final
evaluations (eval.json, 100 held-out layouts):

    .venv/bin/python benchmarks/reward_ablation.py --algo td3 --steps 150000 --seeds 0,1,2

writes the run folders under `runs/ablation/<algo>/`, `summary.json` and `learning_curves.png`
there, and prints the markdown table recorded in benchmarks/RESULTS.md. `--aggregate-only`
redraws from existing run folders. The assisted variants (`--action-mode tcp`,
`--scripted-starts F`, `--finisher servo`, `--demos N`) are not the paper's method and are
reported apart from the pure-RL runs; give each variant its own `--out`.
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

from cfrs.saved_runs.folder import read_jsonl  # noqa: E402  (torn last lines skipped)


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--rewards",
        default="urs,ufrs,cfrs",
        help="ablation arms: a reward, with _pg for phase goals, e.g. urs,cfrs,urs_pg,cfrs_pg",
    )
    p.add_argument(
        "--config",
        type=Path,
        help="a `cfrs train` TOML (e.g. configs/cfrs_transfer.toml) as every arm's recipe: "
        "the arms change only reward and phase_goals (and seed, --steps, --out); the "
        "learner, segment and action flags below are then taken from the file",
    )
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
        help="scripted demonstration episodes: in the replay buffer and a behaviour-cloning "
        "term in the actor loss (cfrs.agents.demonstrations; not pure RL)",
    )
    p.add_argument("--n-steps", type=int, default=1, help="n-step TD targets")
    p.add_argument("--demo-bc-weight", type=float, default=1.0)
    p.add_argument("--demo-bc-decay-steps", type=int, default=0)
    p.add_argument("--demo-q-filter", action="store_true")
    p.add_argument(
        "--scripted-starts",
        type=float,
        default=0.0,
        help="fraction of training episodes starting part-way along the scripted path "
        "(cfrs.envs.curriculum; not pure RL)",
    )
    p.add_argument("--final-eval-episodes", type=int, default=100)
    p.add_argument("--checkpoint-every", type=int, default=25_000)
    p.add_argument("--finisher", default="none", choices=["none", "servo"])
    p.add_argument("--segment", default="reach", choices=["reach", "transfer", "return"])
    p.add_argument(
        "--action-mode", default="joint", choices=["joint", "tcp", "tcp_task", "tcp_leg"]
    )
    p.add_argument("--library", default="sb3", choices=["sb3", "sbx"])
    p.add_argument("--noise", default="ou", choices=["ou", "gaussian"])
    p.add_argument("--gaussian-sigma", type=float, default=0.1)
    p.add_argument("--epsilon", type=float, default=0.9, help="noise decay factor (1: none)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--keep-best", action="store_true", help="model selection (TrainConfig)")
    p.add_argument("--out", type=Path, default=Path("runs/ablation"))
    p.add_argument("--aggregate-only", action="store_true")
    p.add_argument("--worker", nargs=2, metavar=("REWARD", "SEED"), help=argparse.SUPPRESS)
    args = p.parse_args()
    args.recipe = None
    if args.config is not None:  # read once; the run folders sit under its algorithm
        from cfrs.configuration import from_dict, load_toml
        from cfrs.saved_runs.train_config import TrainConfig

        fields = load_toml(TrainConfig, args.config)
        args.recipe = from_dict(TrainConfig, fields, source=str(args.config))
        args.algo = args.recipe.algorithm
    return args


def train_config(args, arm: str, seed: int):
    """The `cfrs train` config of one (arm, seed) run: what a user would run. An arm is a
    reward, with the suffix _pg for phase goals (`cfrs.sweeps.trials.arm_config`, the
    arms of `cfrs reproduce`)."""
    from cfrs.saved_runs.train_config import TrainConfig
    from cfrs.sweeps.trials import arm_config

    run = {
        "total_steps": args.steps,
        "seed": seed,
        "final_eval_episodes": args.final_eval_episodes,
        "out": args.out / args.algo,
        "progress_bar": False,
    }
    if args.recipe is not None:
        return arm_config(args.recipe, arm, **run)
    recipe = TrainConfig(
        env_id=f"cfrs/Textile{args.segment.capitalize()}-v0",
        library=args.library,
        noise=args.noise,
        gaussian_sigma=args.gaussian_sigma,
        epsilon=args.epsilon,
        batch_size=args.batch_size,
        keep_best=args.keep_best,
        algorithm=args.algo,
        n_obstacles=args.n_obstacles,
        max_episode_steps=args.max_episode_steps,
        learning_rate=args.learning_rate,
        ou_sigma=args.ou_sigma,
        net_arch=(256, 256),
        learning_starts=2000,
        buffer_size=args.steps + 250 * args.demos,  # demonstrations are never overwritten
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        checkpoint_every=args.checkpoint_every,
        action_mode=args.action_mode,
        scripted_starts=args.scripted_starts,
        n_steps=args.n_steps,
        demo_episodes=args.demos,
        demo_bc_weight=args.demo_bc_weight,
        demo_bc_decay_steps=args.demo_bc_decay_steps,
        demo_q_filter=args.demo_q_filter,
        finisher=args.finisher,
    )
    return arm_config(recipe, arm, **run)


def worker(args, reward: str, seed: int) -> None:
    from cfrs.training.train import train

    train(train_config(args, reward, seed))


def run_dir(args, reward: str, seed: int) -> Path | None:
    """The newest run folder of (reward, seed) under the output folder."""
    runs = sorted((args.out / args.algo).glob(f"*__{reward}__{seed}__*"))
    return runs[-1] if runs else None


def first_reaching(steps: np.ndarray, success: np.ndarray, level: float = 0.8) -> float | None:
    hit = np.flatnonzero(success >= level)
    return float(steps[hit[0]]) if hit.size else None


def training_stats(runs: list[list[dict]], horizon: int, window: int = 20_000) -> dict:
    """Training episodes pooled over seeds: collisions and successes in the first and the last
    `window` env steps (up to `horizon`), the median final distance to the goal of the last
    window's episodes that did not collide, and the closest any episode ended."""
    episodes = [e for run in runs for e in run if e["step"] <= horizon]
    first = [e for e in episodes if e["step"] <= window]
    last = [e for e in episodes if e["step"] > horizon - window]
    ends = [e["final_e_pos"] for e in last if not e["collision"] and e.get("final_e_pos")]
    closest = [e["final_e_pos"] for e in episodes if e.get("final_e_pos") is not None]
    return {
        "collision_first": float(np.mean([e["collision"] for e in first])) if first else None,
        "collision_last": float(np.mean([e["collision"] for e in last])) if last else None,
        "success_first": float(np.mean([e["success"] for e in first])) if first else None,
        "success_last": float(np.mean([e["success"] for e in last])) if last else None,
        "median_final_e_pos_last_m": float(np.median(ends)) if ends else None,
        "closest_final_e_pos_m": float(min(closest)) if closest else None,
    }


def demonstration_caption(args) -> str:
    """The demonstration settings for the plot title ('' without demonstrations)."""
    if not args.demos:
        return ""
    caption = f",\n{args.demos} demonstrations, cloning weight {args.demo_bc_weight:g}"
    if args.demo_bc_decay_steps:
        caption += f" decayed to 0 over {args.demo_bc_decay_steps} steps"
    return caption


def aggregate(args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cfrs.evaluation.stats import wilson_interval

    root = args.out / args.algo
    rewards, seeds = args.rewards.split(","), [int(s) for s in args.seeds.split(",")]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    summary = {}
    for reward in rewards:
        folders = [run_dir(args, reward, s) for s in seeds]
        curves = [read_jsonl(f / "eval_history.jsonl") for f in folders if f is not None]
        # a run trained past --steps is compared at --steps (its final eval.json is its own)
        curves = [[r for r in c if r["step"] <= args.steps] for c in curves]
        curves = [c for c in curves if c]
        if not curves:
            continue
        n = min(len(c) for c in curves)
        steps = np.array([r["step"] for r in curves[0][:n]])
        succ = np.array([[r["success_rate"] for r in c[:n]] for c in curves])
        coll = np.array([[r["collision_rate"] for r in c[:n]] for c in curves])
        for ax, data, name in ((axes[0], succ, "success"), (axes[1], coll, "collision")):
            mean = data.mean(0)
            ax.plot(steps, mean, label=reward.upper().replace("_PG", " + phase goals"))
            ax.fill_between(steps, data.min(0), data.max(0), alpha=0.2)
            ax.set_title(f"evaluation {name} rate ({len(curves)} seeds, min-max band)")
        last = slice(-3, None)  # final performance: mean of the last three evaluations
        mean_succ = succ.mean(0)
        finals = [
            json.loads((f / "eval.json").read_text())
            for f in folders
            if f is not None and (f / "eval.json").is_file()
        ]
        training = [read_jsonl(f / "metrics.jsonl") for f in folders if f is not None]
        held_out = {
            k: sum(int(r[k]) for r in finals) for k in ("successes", "collisions", "episodes")
        }
        summary[reward] = {
            "final_eval_pooled": {
                **held_out,
                "success_ci95": wilson_interval(held_out["successes"], held_out["episodes"]),
                "collision_ci95": wilson_interval(held_out["collisions"], held_out["episodes"]),
            },
            "training_episodes": training_stats(training, int(steps[-1])),
            "final_eval_episodes": [r["episodes"] for r in finals],
            "final_eval_success_per_seed": [r["success_rate"] for r in finals],
            "final_eval_collision_per_seed": [r["collision_rate"] for r in finals],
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
    if args.recipe is not None:
        c = train_config(args, rewards[0], seeds[0])
        title = (
            f"{c.env_id.split('/')[-1]}, {c.n_obstacles} obstacles, {c.algorithm.upper()} "
            f"({c.library}), {c.action_mode} actions, layer_norm {c.layer_norm}, "
            f"n_steps {c.n_steps}: the recipe of {args.config.name}"
        )
    else:
        title = (
            f"{args.segment} segment, {args.n_obstacles} obstacles, {args.algo.upper()}, state "
            f"obs, {args.action_mode} actions, scripted starts {args.scripted_starts:g}, "
            f"finisher {args.finisher}{demonstration_caption(args)}"
        )
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(root / "learning_curves.png", dpi=110)
    (root / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        "| reward | seeds | env steps | success (last 3 evals) | collision (last 3 evals) "
        "| final eval success per seed | final eval collision per seed | steps to 80 % |"
    )
    print("|---|---:|---:|---:|---:|---|---|---|")
    for reward, s in summary.items():
        per_seed = " / ".join(f"{v:.2f}" for v in s["final_eval_success_per_seed"])
        per_seed_c = " / ".join(f"{v:.2f}" for v in s["final_eval_collision_per_seed"])
        print(
            f"| {reward.upper()} | {s['seeds']} | {s['final_steps']} | {s['final_success']:.2f} "
            f"| {s['final_collision']:.2f} | {per_seed} | {per_seed_c} "
            f"| {s['steps_to_80pct_mean_curve'] or 'not reached'} |"
        )
    print()
    print("| reward | held out, pooled over seeds: success [95 % Wilson] | collisions |")
    print("|---|---|---|")
    for reward, s in summary.items():
        p = s["final_eval_pooled"]
        lo, hi = p["success_ci95"]
        print(
            f"| {reward.upper()} | {p['successes']}/{p['episodes']} [{lo:.3f}, {hi:.3f}] "
            f"| {p['collisions']}/{p['episodes']} |"
        )
    print()
    print(
        "| reward | training collisions first / last 20k | training successes first / last "
        "20k | median final e_pos, last 20k (m) | closest episode end (m) |"
    )
    print("|---|---|---|---:|---:|")

    def fmt(v):
        return "-" if v is None else f"{v:.2f}"

    for reward, s in summary.items():
        t = s["training_episodes"]
        print(
            f"| {reward.upper()} | {fmt(t['collision_first'])} / {fmt(t['collision_last'])} "
            f"| {fmt(t['success_first'])} / {fmt(t['success_last'])} "
            f"| {fmt(t['median_final_e_pos_last_m'])} | {t['closest_final_e_pos_m'] or 0:.3f} |"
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
