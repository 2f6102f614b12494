"""`cfrs train`: train DDPG (the paper's Algorithm 1), TD3 or SAC on a textile-cell env.

The training loop and only that: `train` (a new run, or ``--resume``) and `main` (the CLI's
entry). What it builds on has a module of its own in `cfrs.experiments`, none of which
imports this one (only `cfrs.cli` does): `train_config` (`TrainConfig`, seeds, what a resume
may change), `train_envs` (the envs of a run), `run_folder` (what a run folder holds, and
where), `models` (loading and running a trained model), `callbacks` (what runs inside
``model.learn``), `stats` and `learning_curve`.

Resume (``--resume RUN_DIR``): the run's own config.toml is used. Of the other flags (and a
``--config`` file's values), those in `RESUME_CHANGES` are applied and written to config.toml
(e.g. ``--total-steps`` to extend a run); any other that differs from the run's own value is
refused by name (`resume_config`). The newest checkpoint is restored
(weights, optimizers, step and update counters; the replay buffer when
`save_replay_buffer`), the step counter continues (``reset_num_timesteps=False``), and
metrics.jsonl / eval_history.jsonl / TensorBoard (``purge_step``) are cut back to the
checkpoint, so a run killed at any moment (SIGKILL included) loses at most one checkpoint
interval. Without a saved replay buffer the resumed run collects `learning_starts` fresh
random steps before learning again. Every resume reseeds the training envs and SB3's
generators with ``seed + step`` so the resumed part does not replay the first episodes.
A resume of a complete run (model.zip and eval.json) changes nothing and says so.
A resume always finishes: killed after its last checkpoint but before ``model.zip``, the run
writes ``model.zip`` from that checkpoint; a checkpoint (or ``model.zip``) that cannot be read
is moved aside as ``*.damaged`` with a warning, and the older checkpoint is used; an
unreadable replay file is skipped with a warning (the run then starts learning again after
`learning_starts` fresh steps).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError, from_dict, to_toml
from cfrs.evaluation.stats import rates_line, summarise
from cfrs.saved_runs.envs import env_factory, env_kwargs, make_vec_env
from cfrs.saved_runs.folder import (
    list_checkpoints,
    new_run_dir,
    read_or_set_aside,
    truncate_jsonl,
    warn,
)
from cfrs.saved_runs.models import model_from_checkpoint, run_episodes
from cfrs.saved_runs.train_config import (
    EVAL_SEED_BASE,
    TrainConfig,
    agent_config,
    config_dict,
    learning_aids,
    read_run_config,
    resume_config,
    run_exp_name,
)
from cfrs.training.learning_curve import plot_learning_curve


def resolve(config: TrainConfig) -> TrainConfig:
    """Fill the automatic fields: exp_name (an explicit one gets the run's learning aids
    appended where it does not name them), max_episode_steps, buffer_size."""
    from cfrs.agents.builders import replay_capacity

    exp_name = run_exp_name(config)
    max_steps = config.max_episode_steps or gym.spec(config.env_id).max_episode_steps
    buffer_size = config.buffer_size
    if buffer_size is None:
        probe = gym.make(config.env_id, **env_kwargs(config))  # spaces only; no reset
        try:
            buffer_size = replay_capacity(
                probe.observation_space,
                probe.action_space,
                ram_fraction=config.buffer_ram_fraction,
            )
        finally:
            probe.close()
    return dataclasses.replace(
        config, exp_name=exp_name, max_episode_steps=max_steps, buffer_size=buffer_size
    )


def check_student(config: TrainConfig) -> None:
    """A ConfigError naming each setting that must be the student's (`init_student`) for
    its networks to fit the learner's: checked before the run folder is made."""
    from cfrs.saved_runs.distill_config import DistillConfig, fine_tune_fit
    from cfrs.saved_runs.students import read_student, student_file

    try:
        _, meta = read_student(student_file(Path(config.init_student)))
    except Exception as error:
        raise ConfigError(f"init_student: {config.init_student}: {error}") from None
    student_config = from_dict(DistillConfig, {**meta["config"], "resume": None})
    if student_config.obstacle_to_action:
        raise ConfigError(
            f"init_student: {config.init_student} acts on its obstacle head's estimate "
            "(obstacle_to_action), which a TD3 actor has no layer for: fine-tune a student "
            "distilled without it"
        )
    wanted = fine_tune_fit(student_config, bool(meta["env_kwargs"].get("phase_goals")))
    differ = {k: v for k, v in wanted.items() if getattr(config, k) != v}
    if differ:
        fix = ", ".join(
            f"{k} = {list(v) if isinstance(v, tuple) else v!r}" for k, v in differ.items()
        )
        raise ConfigError(f"init_student: {config.init_student} needs {fix}")


def start_from_student(model, config: TrainConfig) -> None:
    """Put the distilled student `config.init_student` (checked by `check_student`) into a
    fresh `model` (`cfrs.agents.fine_tune.copy_student`), and with ``student_bc_weight``
    freeze it as the actor's anchor (`anchor_to_student`)."""
    from cfrs.agents.fine_tune import anchor_to_student, copy_student
    from cfrs.saved_runs.students import load_student

    student, _, _ = load_student(config.init_student, env=model.env)
    try:
        copy_student(model, student)
    except ValueError as error:
        raise ConfigError(f"init_student: {config.init_student}: {error}") from None
    if config.student_bc_weight > 0:
        anchor_to_student(model)


def train(config: TrainConfig, *, callbacks: Sequence[Any] = (), given: Sequence[str] = ()) -> Path:
    """Train (or resume) one run; returns its folder. Extra SB3 `callbacks` run last.

    With ``config.resume``, `given` names the fields of `config` the user set (flags, a
    ``--config`` file); they are checked against the run's own (`resume_config`)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch as th
    from stable_baselines3.common.callbacks import CallbackList

    from cfrs.agents import exploration_callback, make_agent
    from cfrs.agents.checkpoints import CheckpointError, load_replay, restore_checkpoint
    from cfrs.training.callbacks import (
        Checkpointer,
        EpisodeLogger,
        PeriodicEval,
        ProgressBar,
        make_logger,
    )

    config_resumed = config.resume is not None
    if config_resumed:
        run_dir = Path(config.resume)
        config = resume_config(run_dir, {k: getattr(config, k) for k in given})
    else:
        config = resolve(config)
        if config.student_bc_weight > 0 and config.init_student is None:
            # checked here, not in TrainConfig: a shipped fine-tuning config names the
            # weight and leaves the student to the command line (--init-student)
            raise ConfigError("student_bc_weight: clones a student: give --init-student")
        if config.init_student is not None:
            check_student(config)
        run_dir = new_run_dir(config)
        atomic_write_text(run_dir / "config.toml", to_toml(config))
    if config.torch_threads > 0:
        th.set_num_threads(config.torch_threads)

    ckpt_dir = run_dir / "checkpoints"
    for stale in ckpt_dir.glob(".*.tmp") if ckpt_dir.is_dir() else ():
        stale.unlink(missing_ok=True)  # a write killed half-way
    meta = {"config": config_dict(config), "run": run_dir.name}

    final = run_dir / "model.zip"
    checkpoint, replay_path = _resume_point(run_dir, config.total_steps)
    start_step = 0 if checkpoint is None else checkpoint.num_timesteps
    if start_step > config.total_steps:
        raise ConfigError(
            f"total_steps: {config.total_steps} is below the {start_step} steps {run_dir} "
            "has already trained"
        )
    if config_resumed and _is_complete(run_dir, start_step, config.total_steps):
        print(
            f"cfrs: {run_dir.name} is already complete ({start_step} steps, model.zip and "
            f"eval.json); nothing changed. `cfrs eval --policy {run_dir}` evaluates it again, "
            "--total-steps N trains it further.",
            file=sys.stderr,
        )
        return run_dir
    if config_resumed and config != read_run_config(run_dir):
        atomic_write_text(run_dir / "config.toml", to_toml(config))  # the flags it changed
    truncate_jsonl(run_dir / "metrics.jsonl", start_step)
    truncate_jsonl(run_dir / "eval_history.jsonl", start_step)
    from cfrs.agents.checkpoints import read_checkpoint

    best_path = run_dir / "best.npz"
    best = read_or_set_aside(best_path, read_checkpoint) if best_path.is_file() else None
    if best is not None and best.num_timesteps > start_step:
        # Saved past the checkpoint resumed from, whose history was just cut: the next
        # evaluation that matches the best kept score writes it anew.
        best_path.unlink()

    training_done = start_step >= config.total_steps
    env = None
    try:
        if not training_done:
            seed = config.seed + start_step  # distinct streams after a resume
            resumed_without_replay = start_step > 0 and not (
                config.save_replay_buffer and replay_path is not None and replay_path.is_file()
            )
            learning_starts = (
                start_step + config.learning_starts if resumed_without_replay else None
            )
            env = make_vec_env(config)
            agent = agent_config(
                config, seed=seed % EVAL_SEED_BASE, learning_starts=learning_starts
            )
            model = make_agent(agent, env, buffer_size=config.buffer_size)
            anchored = config.student_bc_weight > 0
            if config.init_student is not None and (checkpoint is None or anchored):
                start_from_student(model, config)  # a resume restores its own weights below
            if checkpoint is not None:
                restore_checkpoint(model, checkpoint)
                if not resumed_without_replay:
                    try:
                        load_replay(model.replay_buffer, replay_path)
                    except CheckpointError as exc:
                        warn(
                            f"{exc}; resuming without the replay buffer "
                            f"({config.learning_starts} random steps before learning again)"
                        )
                        model.learning_starts = start_step + config.learning_starts
            purge = start_step if config_resumed else None  # hide TB steps past the checkpoint
            model.set_logger(make_logger(run_dir, purge_step=purge))
            cbs: list[Any] = [EpisodeLogger(run_dir / "metrics.jsonl")]
            noise = exploration_callback(agent)
            if noise is not None:
                cbs.insert(0, noise)
            if config.checkpoint_every > 0:
                cbs.append(
                    Checkpointer(ckpt_dir, config.checkpoint_every, config.save_replay_buffer, meta)
                )
            if config.eval_every > 0 and config.eval_episodes > 0:
                cbs.append(
                    PeriodicEval(
                        config,
                        config.eval_every,
                        config.eval_episodes,
                        run_dir / "eval_history.jsonl",
                        (best_path, meta) if config.keep_best else None,
                    )
                )
            if config.demo_episodes > 0:
                from cfrs.agents.demonstrations import DemonstrationCallback

                cbs.insert(
                    0,
                    DemonstrationCallback(
                        env_factory(config, monitor=False),
                        config.demo_episodes,
                        config.demo_noise,
                    ),
                )
            if config.progress_bar:
                cbs.append(ProgressBar(config.total_steps))
            cbs.extend(callbacks)
            started = time.perf_counter()
            model.learn(
                total_timesteps=config.total_steps - start_step,
                callback=CallbackList(cbs),
                log_interval=1,
                reset_num_timesteps=False,
            )
            elapsed = time.perf_counter() - started
            _save_final(model, run_dir, config, {**meta, "train_seconds": elapsed})
            model.logger.close()
            env.close()
            env = None
        elif not final.is_file():
            # Killed after the last checkpoint (at total_steps) but before model.zip: the
            # checkpoint is the trained model. Its training time is not known.
            env = env_factory(config, monitor=False)()
            model, _ = model_from_checkpoint(checkpoint, env)
            source = checkpoint.path.relative_to(run_dir).as_posix()
            selected = _save_final(model, run_dir, config, {**meta, "recovered_from": source})
            best = "" if selected is None else f" (keep_best: the weights of step {selected})"
            print(f"cfrs: {run_dir.name}: wrote model.zip from {source}{best}", file=sys.stderr)
            env.close()
            env = None
        _finish(run_dir, config)
    finally:
        if env is not None:
            env.close()
    return run_dir


def _is_complete(run_dir: Path, trained_steps: int, total_steps: int) -> bool:
    """Trained to `total_steps`, model.zip written and the final evaluation done: a resume
    has nothing left to do (and must not overwrite eval.json, the curve or the video)."""
    final_model = run_dir / "model.zip"
    return (
        trained_steps >= total_steps and final_model.is_file() and (run_dir / "eval.json").is_file()
    )


def _resume_point(run_dir: Path, total_steps: int):
    """(checkpoint, replay file) a run continues from: model.zip when it holds `total_steps`,
    else the newest readable checkpoint (an unreadable one is moved aside,
    `run_folder.read_or_set_aside`, and the older one is used); (None, None) to start afresh."""
    from cfrs.agents.checkpoints import read_checkpoint

    final = run_dir / "model.zip"
    if final.is_file():
        checkpoint = read_or_set_aside(final, read_checkpoint)
        if checkpoint is not None and checkpoint.num_timesteps >= total_steps:
            return checkpoint, None
        # total_steps was raised (or model.zip is damaged): continue from the checkpoints
    ckpt_dir = run_dir / "checkpoints"
    newest_first = list(reversed(list_checkpoints(ckpt_dir)))
    for k, (step, path) in enumerate(newest_first):
        checkpoint = read_or_set_aside(path, read_checkpoint)
        if checkpoint is not None:
            if k > 0:
                warn(f"{run_dir.name}: resuming from the older checkpoint {path.name}")
            return checkpoint, ckpt_dir / f"replay_{step:010d}.npz"
    return None, None


def _save_final(model, run_dir: Path, config: TrainConfig, meta: dict[str, Any]) -> int | None:
    """model.zip of a trained model (with keep_best: the best evaluated weights, and the last
    ones as model_last.zip); returns the step the kept weights come from (None: the last)."""
    from cfrs.agents.checkpoints import save_checkpoint

    best_path = run_dir / "best.npz"
    selected = None
    if config.keep_best and best_path.is_file():
        save_checkpoint(model, run_dir / "model_last.zip", meta)
        selected = _restore_best(model, best_path)
        meta = {**meta, "selected_step": selected}
    save_checkpoint(model, run_dir / "model.zip", meta)
    return selected


def _restore_best(model, best: Path) -> int:
    """Load best.npz's weights into `model`, keeping its step counter (model.zip then still
    marks the run as done); returns the step the weights come from."""
    from cfrs.agents.checkpoints import read_checkpoint, restore_checkpoint

    steps = model.num_timesteps
    checkpoint = read_checkpoint(best)
    restore_checkpoint(model, checkpoint)
    model.num_timesteps = steps
    return checkpoint.num_timesteps


def _finish(run_dir: Path, config: TrainConfig) -> None:
    """Final evaluation (eval.json) and learning curve of a trained run."""
    from cfrs.agents.checkpoints import read_checkpoint

    if config.final_eval_episodes > 0:
        final = read_checkpoint(run_dir / "model.zip")
        eval_env = env_factory(config, monitor=False)()
        try:
            model, _ = model_from_checkpoint(final, eval_env)
            seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + config.final_eval_episodes)
            records = run_episodes(model, eval_env, seeds)
        finally:
            eval_env.close()
        result = {
            "run": run_dir.name,
            "env_id": config.env_id,
            "reward": config.reward,
            "obs_mode": config.obs_mode,
            "algorithm": config.algorithm,
            "finisher": config.finisher,
            "demo_episodes": config.demo_episodes,
            "learning_aids": learning_aids(config),
            "env_steps": int(model.num_timesteps),
            "selected_step": final.meta.get("selected_step"),  # keep_best chose these weights
            "deterministic": True,
            "seed_start": EVAL_SEED_BASE,
            "n_obstacles": [config.n_obstacles],  # the run's own count; cfrs eval for 3-7
            **summarise(records),
            "records": records,
        }
        filmed = _episode_to_film(config, records) if config.final_video else None
        if filmed is not None:
            result["filmed"] = filmed
        atomic_write_text(run_dir / "eval.json", json.dumps(result, indent=1) + "\n")
        if filmed is not None:
            _film_one(run_dir, config, filmed["seed"])
    plot_learning_curve(run_dir)


def _episode_to_film(config: TrainConfig, records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The final-evaluation episode to film: in the cluttered cell the first success on a
    layout where the blind route follower collides (a detour the policy found), else the
    first success, else the first episode. ``{"seed", "success", "detour"}``."""
    successes = [r for r in records if r["success"]]
    chosen, detour = (successes[0] if successes else records[0]), False
    if config.env_id.startswith("cfrs/Cluttered") and config.phase_goals and successes:
        env = env_factory(config, monitor=False)()
        try:
            blocked = next((r for r in successes if _blind_route_collides(env, r["seed"])), None)
        finally:
            env.close()
        if blocked is not None:
            chosen, detour = blocked, True
    return {"seed": int(chosen["seed"]), "success": bool(chosen["success"]), "detour": detour}


def _film_one(run_dir: Path, config: TrainConfig, seed: int) -> None:
    """Film the final-evaluation episode of `seed` again into videos/."""
    from cfrs.evaluation import evaluate

    evaluate.evaluate(
        evaluate.EvalConfig(
            policy=str(run_dir),
            episodes=1,
            seed=int(seed),
            n_obstacles=(config.n_obstacles,),
            video=run_dir / "videos",
            video_episodes=1,
        )
    )


def _blind_route_collides(env: gym.Env, seed: int) -> bool:
    """Whether the route follower (`scripted.RouteFollower`) on ``env`` (a run's phase-goal
    env, whose route cannot see the movable obstacles) ends the episode of `seed` in a
    collision."""
    from cfrs.envs.scripted import RouteFollower

    follower = RouteFollower(env)
    env.reset(seed=int(seed))
    while True:
        _, _, terminated, truncated, info = env.step(follower())
        if terminated or truncated:
            return bool(info["episode_stats"]["collision"])


def main(config: TrainConfig, given: Sequence[str] = ()) -> int:
    """Train, then print the run folder and the evaluation summary (`given`: see `train`)."""
    run_dir = train(config, given=given)
    print(run_dir)
    result_path = run_dir / "eval.json"
    if result_path.is_file():
        r = json.loads(result_path.read_text())
        print(rates_line(r), file=sys.stderr)
        if config.explain:
            print(_explanation(run_dir, config, r))
    return 0


def _explanation(run_dir: Path, config: TrainConfig, r: dict[str, Any]) -> str:
    """What a newcomer should read in the run's results, and what to run next."""
    aids = learning_aids(config)
    method = (
        "pure RL (no demonstrations, scripted starts or servo)"
        if not aids
        else f"learning aids {', '.join(aids)} (not the paper's method)"
    )
    videos = sorted((run_dir / "videos").glob("*")) if (run_dir / "videos").is_dir() else []
    lines = [
        "",
        f"What this was: {config.algorithm.upper()} ({config.library}) with the "
        f"{config.reward.upper()} reward{' and phase goals' if config.phase_goals else ''}, "
        f"{config.total_steps} env steps on {config.env_id}, {method}.",
        f"Held-out layouts (never seen in training): {r['successes']}/{r['episodes']} reached "
        "the goal within 10 mm and 3 deg, "
        f"{r['collisions']} collided; the brackets above are 95 % Wilson intervals.",
        f"Learning curve: {run_dir / 'learning_curve.png'}",
    ]
    cluttered = config.env_id.startswith("cfrs/Cluttered")
    if videos:
        detour = r.get("filmed", {}).get("detour", False)
        why = " (a detour: the blind route follower collides on this layout)" if detour else ""
        lines.append(f"Video: {videos[0]}{why}")
    recipe, segment = (
        ("clutter_return", "the return among the boxes, C to A")
        if cluttered
        else ("cfrs_return", "the return segment, C to A")
    )
    lines += [
        f"Next: cfrs eval --policy {run_dir} --episodes 200 --n-obstacles 3,4,5,6,7",
        f"      cfrs train --config configs/{recipe}.toml   ({segment})",
        "      benchmarks/RESULTS.md: results over seeds, the reward ablation, and where "
        "learning in the cluttered cell stands.",
    ]
    return "\n".join(lines)
