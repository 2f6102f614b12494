"""One trial of `cfrs reproduce` in its own folder: train (or resume), evaluate, record.

A trial folder ``{storage}/{label}__{arm}__{seed}__{id}/`` holds (an evaluation trial,
`trials.EvalTrial`, has no run folder or progress: it evaluates a built-in policy, or the
chain of the run folders of the trials it depends on, once they are done; a distill trial,
`trials.DistillTrial`, holds a `cfrs distill` run of its teacher trial's run instead of a
`cfrs train` run; a fine-tuning trial, `trials.FineTuneTrial`, a `cfrs train` run that starts
from its student trial's run)

=================  ===========================================================================
trial.json         the trial's spec (what its id hashes) and labels, written first
.lock              held (flock) by the process working on the trial; a second sweep, a
                   Ray task on another node or an orphan of a killed sweep cannot run it twice
attempts.jsonl     one line per attempt: the env step it starts from (the last checkpoint)
progress.json      the running attempt's env steps and steps/s, rewritten every few seconds
<run folder>/      the `cfrs train` run (config.toml, checkpoints/, metrics.jsonl, model.zip)
eval.json          `cfrs eval` of the run on held-out layouts at 3-7 obstacles
adopted.json       only for a run trained elsewhere and adopted (`cfrs.sweeps.adopt`)
restore.json       a done training trial whose run folder this machine lacks, while a trial
                   that needs its model (a chain, a student) is still to run: the sweep marks
                   it so, and the next attempt trains the run again and re-evaluates it
result.json        the trial's numbers for the report; its presence marks the trial done
failure.json       why the last attempt failed (removed when the next attempt starts)
=================  ===========================================================================

Every file is written atomically, and training checkpoints every ``checkpoint_every`` steps,
so a SIGKILL at any moment loses at most the steps since the last checkpoint: the next
attempt resumes the run folder from it (`cfrs train --resume`). The training loop is passed
in (`train_fn`, from the CLI), as only the CLI imports `cfrs.training.train`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import shutil
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from cfrs.atomic import atomic_write_text
from cfrs.saved_runs.folder import list_checkpoints, read_jsonl
from cfrs.saved_runs.train_config import TrainConfig
from cfrs.sweeps.trials import (
    EVAL_OBSTACLES,
    DistillTrial,
    EvalTrial,
    FineTuneTrial,
    Planned,
    Trial,
)

TrainFn = Callable[..., Path]
"""``train_fn(config, callbacks=[...]) -> run folder``: `cfrs.training.train.train`."""
DistillFn = Callable[..., Path]
"""``distill_fn(config) -> run folder``: `cfrs.distillation.distill.distill` unless a test
fakes it."""
EvalFn = Callable[[Planned, Path | str], dict[str, Any]]
"""``eval_fn(trial, policy) -> cfrs eval result``, the policy being a training or distill
trial's run folder or an evaluation trial's `eval_policy`: `held_out_eval` unless a test
fakes it."""

RESULT, FAILURE, PROGRESS, ATTEMPTS, SPEC, LOCK, EVAL, ADOPTED, RESTORE = (
    "result.json",
    "failure.json",
    "progress.json",
    "attempts.jsonl",
    "trial.json",
    ".lock",
    "eval.json",
    "adopted.json",
    "restore.json",
)
PROGRESS_EVERY_S = 2.0
"""Least wall time between two writes of progress.json."""
CURVE_BINS = 20
"""Points of a trial's training curve (Figs. 10-11)."""


def trial_folder(storage: Path, trial: Planned) -> Path:
    return Path(storage) / trial.folder_name


def read_json(path: Path) -> dict[str, Any] | None:
    """The JSON object at `path`; None when absent or unreadable (a folder being written)."""
    try:
        return json.loads(path.read_text("utf-8"))
    except (OSError, ValueError):
        return None


def trial_state(folder: Path) -> str:
    """done (result.json), failed (failure.json), partial (a run folder) or new."""
    if (folder / RESULT).is_file():
        return "done"
    if (folder / FAILURE).is_file():
        return "failed"
    return "partial" if find_run(folder) is not None else "new"


def find_run(folder: Path) -> Path | None:
    """The trial's `cfrs train` run folder (the one with a config.toml), or None."""
    runs = sorted(p.parent for p in folder.glob("*/config.toml"))
    return runs[0] if runs else None


def run_missing(folder: Path) -> bool:
    """A done trial whose run folder is not on this machine (its numbers came from another:
    git keeps a trial's numbers; a run folder only where it was trained, or since session 31
    its config and model)."""
    return (folder / RESULT).is_file() and find_run(folder) is None


def mark_restore(folder: Path, needed_by: list[str]) -> None:
    """Ask the next attempt at this done trial to train its run again (`needed_by`: the
    trials that need its model), as `run_trial` does on seeing the mark."""
    record = {"reason": "run folder missing on this machine", "needed_by": needed_by}
    atomic_write_text(folder / RESTORE, json.dumps(record, indent=1) + "\n")


def trained_steps(run_dir: Path | None) -> int:
    """The env step an attempt resumes from: model.zip's, else the newest checkpoint's."""
    if run_dir is None:
        return 0
    if (run_dir / "model.zip").is_file():
        from cfrs.agents import read_checkpoint

        with contextlib.suppress(Exception):
            return int(read_checkpoint(run_dir / "model.zip").num_timesteps)
    checkpoints = list_checkpoints(run_dir / "checkpoints")
    return checkpoints[-1][0] if checkpoints else 0


def run_progress(trial: Planned, run_dir: Path | None) -> int:
    """How far a trial's run got, in the units its estimate counts (`trials.estimate_seconds`):
    DAgger iterations for a distill trial, env steps otherwise."""
    if isinstance(trial, DistillTrial):
        return len(read_jsonl(run_dir / "metrics.jsonl")) if run_dir is not None else 0
    return trained_steps(run_dir)


def run_length(trial: Planned) -> int:
    """A trial's whole run in those units."""
    return trial.config.iterations if isinstance(trial, DistillTrial) else trial.total_steps


@contextlib.contextmanager
def trial_lock(folder: Path) -> Iterator[bool]:
    """Hold the trial's lock for the block; yields False (and holds nothing) when another
    process has it. The kernel drops a flock when its holder dies, even by SIGKILL."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)


def _progress_callback(path: Path, total: int):
    """An SB3 callback writing ``{step, total, steps_per_s}`` to `path` every few seconds."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressFile(BaseCallback):
        def _on_training_start(self) -> None:
            self._t0, self._s0, self._last = time.monotonic(), self.num_timesteps, 0.0

        def _write(self) -> None:
            now = time.monotonic()
            rate = (self.num_timesteps - self._s0) / max(now - self._t0, 1e-9)
            record = {"step": int(self.num_timesteps), "total": total, "steps_per_s": rate}
            atomic_write_text(path, json.dumps(record) + "\n")
            self._last = now

        def _on_step(self) -> bool:
            if time.monotonic() - self._last >= PROGRESS_EVERY_S:
                self._write()
            return True

        def _on_training_end(self) -> None:
            self._write()

    return ProgressFile()


def held_out_eval(trial: Planned, policy: Path | str) -> dict[str, Any]:
    """`cfrs eval` of the run (or of an evaluation trial's policy): deterministic on
    held-out layouts (seeds 10 000 000 + k) with 3 + (k mod 5) obstacles, a run in the env
    it was trained in, a built-in policy in the trial's env."""
    from cfrs.evaluation.evaluate import EvalConfig, evaluate
    from cfrs.saved_runs.train_config import EVAL_SEED_BASE

    settings: dict[str, Any] = {}
    if isinstance(trial, EvalTrial):  # a built-in's first seed is 0 unless given
        settings = {"env": trial.env_id, "seed": EVAL_SEED_BASE, **trial.policy_settings}
    return evaluate(
        EvalConfig(
            policy=str(policy),
            episodes=trial.eval_episodes,
            n_obstacles=EVAL_OBSTACLES,
            max_steps=trial.eval_max_steps,
            **settings,
        )
    )


def eval_policy(trial: EvalTrial, storage: Path) -> str:
    """The `cfrs eval --policy` of an evaluation trial: its built-in policy's name, or
    ``chain:`` and the run folders of the trials it depends on (each must be done)."""
    if not trial.depends:
        return trial.arm
    runs = []
    for t in trial.depends:
        folder = trial_folder(storage, t)
        run_dir = find_run(folder)
        if trial_state(folder) != "done" or run_dir is None:
            raise RuntimeError(f"its run {t.folder_name} is not done")
        if "," in str(run_dir):
            raise RuntimeError(f"a chained run's folder must not hold a comma: {run_dir}")
        runs.append(str(run_dir))
    return "chain:" + ",".join(runs)


def teacher_run(trial: DistillTrial, storage: Path) -> Path:
    """The run folder of a distill trial's teacher trial (which must be done)."""
    folder = trial_folder(storage, trial.teacher)
    run_dir = find_run(folder)
    if trial_state(folder) != "done" or run_dir is None:
        raise RuntimeError(f"its teacher {trial.teacher.folder_name} is not done")
    return run_dir


def student_run(trial: FineTuneTrial, storage: Path) -> Path:
    """The run folder of a fine-tuning trial's student trial (which must be done): the
    ``init_student`` it starts from, relative to the working folder where it lies under it."""
    folder = trial_folder(storage, trial.student)
    run_dir = find_run(folder)
    if trial_state(folder) != "done" or run_dir is None:
        raise RuntimeError(f"its student {trial.student.folder_name} is not done")
    return as_local(run_dir)


def trial_config(trial: Trial, storage: Path) -> TrainConfig:
    """The `cfrs train` config of a training trial as it runs: a fine-tuning trial's with
    its student's run folder filled in (the plan cannot know it before the student ran)."""
    if isinstance(trial, FineTuneTrial):
        return dataclasses.replace(trial.config, init_student=str(student_run(trial, storage)))
    return trial.config


def as_local(path: Path) -> Path:
    """`path` relative to the working folder where it lies under it: a local sweep's run
    configs and models (which git keeps) name no machine path; a Ray worker, whose working
    folder is not the sweep's, keeps the absolute one."""
    with contextlib.suppress(ValueError):
        return path.relative_to(Path.cwd())
    return path


def _distill(
    trial: DistillTrial, folder: Path, storage: Path, distill_fn: DistillFn | None
) -> Path:
    """The trial's `cfrs distill` run folder, distilled to its iterations (started,
    resumed from its last checkpoint, or kept when complete)."""
    from cfrs.saved_runs.distill_config import DistillConfig

    if distill_fn is None:
        from cfrs.distillation.distill import distill as distill_fn

    _drop_unstarted_runs(folder)
    run_dir = find_run(folder)
    done = run_progress(trial, run_dir)
    _attempt(folder, done)  # a distill trial counts DAgger iterations, not env steps
    if run_dir is not None:
        return Path(distill_fn(DistillConfig(resume=run_dir)))
    teacher = as_local(teacher_run(trial, storage))
    config = dataclasses.replace(trial.config, teacher=str(teacher), out=as_local(folder))
    return Path(distill_fn(config))


def _distill_result(trial: DistillTrial, run_dir: Path, evaluation: dict[str, Any]):
    """result.json of a distill trial: as a training trial's, its training the DAgger
    iterations (wall time, labelled states) and its validations the periodic ones."""
    metrics = read_jsonl(run_dir / "metrics.jsonl")
    seconds = sum(float(m["collect_s"]) + float(m["fit_s"]) for m in metrics)
    keep = ("iteration", "episodes", "successes", "success_rate", "collisions", "collision_rate")
    validations = [{k: r.get(k) for k in keep} for r in read_jsonl(run_dir / "eval_history.jsonl")]
    return {
        **trial.describe(),
        "run": run_dir.name,
        "evaluation": {k: evaluation.get(k) for k in EVALUATION_KEYS},
        "episodes": [{k: r.get(k) for k in EPISODE_KEYS} for r in evaluation["records"]],
        "training": {
            "seconds": seconds,
            "env_steps": int(metrics[-1]["env_steps"]) if metrics else 0,
            "note": f"DAgger: {len(metrics)} iterations (collection and fit; validations apart)",
        },
        "curve": [],
        "validation": [],
        "dagger_validation": validations,
        "attempts": len(read_jsonl(run_dir.parent / ATTEMPTS)),
        "adopted_from": (read_json(run_dir.parent / ADOPTED) or {}).get("source"),
    }


def validation_history(run_dir: Path) -> list[dict[str, Any]]:
    """The run's periodic validations (eval_history.jsonl): per validation its env step,
    episodes, successes, collisions and their rates."""
    keep = ("step", "episodes", "successes", "success_rate", "collisions", "collision_rate")
    return [{k: r.get(k) for k in keep} for r in read_jsonl(run_dir / "eval_history.jsonl")]


def training_curve(run_dir: Path, total: int, bins: int = CURVE_BINS) -> list[dict[str, Any]]:
    """Training episodes (metrics.jsonl) in `bins` equal spans of env steps: per span its end
    step, episodes, mean return, success and collision rate (empty spans left out)."""
    episodes = read_jsonl(run_dir / "metrics.jsonl")
    curve = []
    width = max(total / bins, 1.0)
    for k in range(bins):
        lo, hi = k * width, (k + 1) * width
        group = [e for e in episodes if lo < e["step"] <= hi or (k == 0 and e["step"] == 0)]
        if group:
            n = len(group)
            curve.append(
                {
                    "step": round(hi),
                    "episodes": n,
                    "return": sum(float(e["return"]) for e in group) / n,
                    "success": sum(bool(e["success"]) for e in group) / n,
                    "collision": sum(bool(e["collision"]) for e in group) / n,
                }
            )
    return curve


EVALUATION_KEYS = (
    "episodes",
    "successes",
    "success_rate",
    "success_ci95",
    "collisions",
    "collision_rate",
    "collision_ci95",
    "mean_steps",
    "mean_episode_wall_s",
)
"""The `cfrs eval` result's summary that a trial's result.json keeps."""
EPISODE_KEYS = ("success", "collision", "steps", "wall_s", "n_obstacles", "seed")
"""What result.json keeps of each evaluation episode."""


def _result(trial: Trial, run_dir: Path, evaluation: dict[str, Any]) -> dict[str, Any]:
    from cfrs.agents.checkpoints import CheckpointError
    from cfrs.evaluation.protocol import Training, read_training

    try:
        training = read_training(run_dir)
    except CheckpointError as exc:  # evaluated, yet its model file cannot be read back
        training = Training(None, None, str(exc))
    return {
        **trial.describe(),
        "run": run_dir.name,
        "evaluation": {k: evaluation.get(k) for k in EVALUATION_KEYS},
        "episodes": [{k: r.get(k) for k in EPISODE_KEYS} for r in evaluation["records"]],
        "training": dataclasses.asdict(training),
        "curve": training_curve(run_dir, trial.config.total_steps),
        "validation": validation_history(run_dir),
        "attempts": len(read_jsonl(run_dir.parent / ATTEMPTS)),
        "adopted_from": (read_json(run_dir.parent / ADOPTED) or {}).get("source"),
    }


def _eval_result(trial: EvalTrial, folder: Path, policy: str, evaluation: dict[str, Any]):
    """result.json of an evaluation trial: as a training trial's, with no training; its
    `run` names the policy (a chain by its run folders' names, not their paths)."""
    runs = policy.removeprefix("chain:").split(",")
    run = "chain:" + ",".join(Path(r).name for r in runs) if trial.depends else policy
    return {
        **trial.describe(),
        "run": run,
        "evaluation": {k: evaluation.get(k) for k in EVALUATION_KEYS},
        "episodes": [{k: r.get(k) for k in EPISODE_KEYS} for r in evaluation["records"]],
        "training": {"seconds": None, "env_steps": None, "note": "an evaluation: trains nothing"},
        "curve": [],
        "validation": [],
        "attempts": len(read_jsonl(folder / ATTEMPTS)),
        "adopted_from": None,
    }


def _drop_unstarted_runs(folder: Path) -> None:
    """Remove run folders killed before their config.toml (a train or distill run's)."""
    for stale in folder.glob("*__*__*__*"):
        if stale.is_dir() and not (stale / "config.toml").exists():
            shutil.rmtree(stale)


def _attempt(folder: Path, start: int) -> None:
    with (folder / ATTEMPTS).open("a", encoding="utf-8") as fh:
        fh.write(json.dumps({"start_step": start, "time": time.time()}) + "\n")


def _train(trial: Trial, folder: Path, storage: Path, train_fn: TrainFn) -> Path:
    """The trial's run folder, trained to its total_steps (started, resumed or kept)."""
    _drop_unstarted_runs(folder)
    run_dir = find_run(folder)
    start = trained_steps(run_dir)
    _attempt(folder, start)
    complete = (
        run_dir is not None
        and (run_dir / "model.zip").is_file()
        and start >= trial.config.total_steps
    )
    if not complete:  # a complete run (killed in its evaluation, or adopted) is kept
        callbacks = [_progress_callback(folder / PROGRESS, trial.config.total_steps)]
        config = dataclasses.replace(trial_config(trial, storage), out=as_local(folder))
        if run_dir is not None:
            config = dataclasses.replace(config, resume=run_dir)
        run_dir = Path(train_fn(config, callbacks=callbacks))
    return run_dir


def _write_failure(folder: Path, reason: str, trace: str = "") -> None:
    failure = {"reason": reason, "traceback": trace}
    atomic_write_text(folder / FAILURE, json.dumps(failure, indent=1) + "\n")


def run_trial(
    trial: Planned,
    storage: Path,
    train_fn: TrainFn,
    eval_fn: EvalFn | None = None,
    distill_fn: DistillFn | None = None,
) -> dict[str, Any]:
    """Bring one trial to done: skip it if done, resume or start its run (an evaluation
    trial: build its policy), evaluate it, write result.json. Returns ``{"trial_id",
    "status", "reason"}``, status one of done (now), skipped (already done), busy (another
    process holds it) or failed (reason: the error). Never raises for a failure of the trial
    itself: the sweep goes on."""
    folder = trial_folder(storage, trial)
    out = {"trial_id": trial.trial_id, "status": "failed", "reason": ""}
    with trial_lock(folder) as held:
        if not held:
            return {**out, "status": "busy", "reason": "another process holds its lock"}
        restore = read_json(folder / RESTORE) if isinstance(trial, Trial) else None
        earlier = read_json(folder / RESULT)
        if earlier is not None and restore is None:
            return {**out, "status": "skipped"}
        (folder / FAILURE).unlink(missing_ok=True)
        spec = {**trial.describe(), "spec": trial.spec()}
        atomic_write_text(folder / SPEC, json.dumps(spec, indent=1) + "\n")
        try:
            if isinstance(trial, EvalTrial):
                policy = eval_policy(trial, storage)
                _attempt(folder, 0)
            elif isinstance(trial, DistillTrial):
                policy = _distill(trial, folder, storage, distill_fn)
            else:
                policy = _train(trial, folder, storage, train_fn)
            evaluation = (eval_fn or held_out_eval)(trial, policy)
            atomic_write_text(folder / EVAL, json.dumps(evaluation, indent=1) + "\n")
            if isinstance(trial, EvalTrial):
                result = _eval_result(trial, folder, str(policy), evaluation)
            elif isinstance(trial, DistillTrial):
                result = _distill_result(trial, policy, evaluation)
            else:
                result = _result(trial, policy, evaluation)
            if restore is not None:
                result["restored"] = {**restore, "earlier": _summary(earlier)}
            atomic_write_text(folder / RESULT, json.dumps(result, indent=1) + "\n")
            (folder / RESTORE).unlink(missing_ok=True)
        except Exception as exc:
            reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
            _write_failure(folder, reason, traceback.format_exc()[-4000:])
            return {**out, "reason": reason}
    return {**out, "status": "done"}


def _summary(result: dict[str, Any] | None) -> dict[str, Any]:
    """What a restored trial's result keeps of the result it replaces: the held-out numbers
    of the run trained before (a retrained run is another draw on another machine)."""
    evaluation = (result or {}).get("evaluation", {})
    keep = ("episodes", "successes", "collisions", "success_rate", "collision_rate")
    return {k: evaluation[k] for k in keep if k in evaluation}


def block_trial(trial: Planned, storage: Path, reason: str) -> dict[str, Any]:
    """Mark a trial that cannot start failed (`reason`: which trial it depends on failed),
    as `run_trial` returns it; its failure.json says why, unless another process holds it."""
    folder = trial_folder(storage, trial)
    with trial_lock(folder) as held:
        if held and not (folder / RESULT).is_file():
            _write_failure(folder, reason)
    return {"trial_id": trial.trial_id, "status": "failed", "reason": reason}


def progress_of(folder: Path) -> dict[str, Any] | None:
    """The running attempt's progress.json (None before its first write)."""
    return read_json(folder / PROGRESS)
