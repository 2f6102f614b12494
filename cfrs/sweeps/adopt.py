"""Adopting finished `cfrs train` runs as trials of `cfrs reproduce`.

A user who trained the runs of a plan by hand (an ablation, one `cfrs train` per arm and
seed) should not train them again to get the report. `adopt` matches each finished run
folder to the planned trial whose config it trained with and copies it into that trial's
folder; the sweep then evaluates it on the trial's held-out layouts like any other trial.

A run matches a trial when every field that shapes what is learned is equal. Fields that say
where a run is written, how it reports, or how often it checkpoints (`NOT_LEARNING`) may
differ. The replay buffer may differ in size when neither holds fewer transitions than the
run's steps, so that none is ever overwritten and every batch is drawn from the same data.
Only complete runs are adopted (model.zip at the trial's total_steps); the copy leaves out
the replay buffers, which only a resume reads.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
from pathlib import Path
from typing import Any

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError, from_dict, load_toml
from cfrs.saved_runs.train_config import RESUME_CHANGES, TrainConfig, config_dict
from cfrs.sweeps import trial_runner as runner
from cfrs.sweeps.trials import IGNORED_FIELDS, Trial

NOT_LEARNING = tuple(
    sorted({*IGNORED_FIELDS, *RESUME_CHANGES, "exp_name", "save_replay_buffer"} - {"total_steps"})
)
"""Fields a run may differ in from its trial: none changes a training step (exp_name names
the folder; a run's learning aids are fields of their own, compared like the rest)."""


def read_config(run_dir: Path) -> TrainConfig:
    path = run_dir / "config.toml"
    return from_dict(TrainConfig, load_toml(TrainConfig, path), source=str(path))


def _default_episode_steps(env_id: str) -> int | None:
    import gymnasium as gym

    import cfrs.envs  # noqa: F401  (registers the cell's envs)

    return gym.spec(env_id).max_episode_steps


def _same_path(a: Any, b: Any) -> bool:
    return a is not None and b is not None and Path(a).resolve() == Path(b).resolve()


def learning_differences(
    trial: Trial, run: TrainConfig, wanted: TrainConfig | None = None
) -> dict[str, tuple[Any, Any]]:
    """Field -> (trial's value, run's value) for every field that shapes learning and differs;
    empty when the run trained exactly what the trial would. `wanted`: the trial's config as
    it runs, where the plan's lacks a folder (`trial_runner.trial_config`)."""
    want, have = config_dict(wanted or trial.config), config_dict(run)
    out = {}
    for name in sorted(set(want) | set(have)):
        a, b = want.get(name), have.get(name)
        if name in NOT_LEARNING or a == b:
            continue
        if name == "init_student" and _same_path(a, b):  # the same student, however named
            continue
        if name == "buffer_size":  # None: sized to RAM (at least total_steps on any machine
            # that can hold the trial); equal in effect while neither wraps around
            steps = trial.config.total_steps
            if (a is None or a >= steps) and b is not None and b >= steps:
                continue
        if name == "max_episode_steps" and None in (a, b):
            default = _default_episode_steps(trial.config.env_id)
            if (a if a is not None else default) == (b if b is not None else default):
                continue
        out[name] = (a, b)
    return out


def _ignored(trial: Trial, run: TrainConfig, wanted: TrainConfig) -> dict[str, tuple[Any, Any]]:
    want, have = config_dict(wanted), config_dict(run)
    return {
        k: (want.get(k), have.get(k))
        for k in sorted(set(want) | set(have))
        if want.get(k) != have.get(k) and k not in learning_differences(trial, run, wanted)
    }


def _wanted_configs(trials: list[Trial], storage: Path) -> dict[str, TrainConfig]:
    """Trial id -> its config as it runs; a fine-tuning trial whose student is not done yet
    is left out (no run can be matched to a student that does not exist)."""
    wanted = {}
    for t in trials:
        try:
            wanted[t.trial_id] = runner.trial_config(t, storage)
        except RuntimeError:
            continue
    return wanted


def run_folders(patterns: tuple[str, ...]) -> list[Path]:
    """The run folders (with a config.toml) the glob patterns name; a pattern that names none
    is an error, so a typo does not silently adopt nothing."""
    found: list[Path] = []
    for pattern in patterns:
        hits = [Path(p) for p in sorted(glob.glob(pattern)) if (Path(p) / "config.toml").is_file()]
        if not hits:
            raise ConfigError(f"adopt: {pattern!r} names no run folder (one with a config.toml)")
        found += [h for h in hits if h not in found]
    return found


def _copy_run(run_dir: Path, folder: Path, staging: Path) -> Path:
    """Copy `run_dir` into `folder` without its replay buffers: staged beside the trial
    folders and renamed into place, so the sweep never finds half a run."""
    shutil.rmtree(staging, ignore_errors=True)
    shutil.copytree(run_dir, staging, ignore=shutil.ignore_patterns("replay_*.npz", "*.tmp"))
    target = folder / run_dir.name
    os.replace(staging, target)
    return target


def _no_match(
    run_dir: Path, config: TrainConfig, candidates: list[Trial], wanted: dict[str, TrainConfig]
) -> str:
    """Why `run_dir` matches no trial: the nearest candidate's differences, or none at all."""
    if not candidates:
        later = " (a fine-tuning trial: once its student is done)" if config.init_student else ""
        return (
            f"not adopted {run_dir.name}: no trial of this plan trains {config.env_id} "
            f"({config.obs_mode}) with seed {config.seed}{later}"
        )

    def differences(t: Trial) -> dict[str, tuple[Any, Any]]:
        return learning_differences(t, config, wanted[t.trial_id])

    nearest = min(candidates, key=lambda t: len(differences(t)))
    diff = differences(nearest)
    what = ", ".join(f"{k} {b!r} (trial: {a!r})" for k, (a, b) in diff.items())
    return (
        f"not adopted {run_dir.name}: nearest trial {nearest.label} {nearest.arm} differs in {what}"
    )


def adopt(
    trials: list[Trial], storage: Path, patterns: tuple[str, ...], dry_run: bool = False
) -> tuple[list[str], set[str]]:
    """Copy each finished run that `patterns` name into the trial it matches (`dry_run`: only
    say which). Returns one line per run (adopted as which trial, or why not) and the ids of
    the trials adopted (or, in a dry run, that would be)."""
    lines, adopted = [], set()
    wanted = _wanted_configs(trials, storage)
    by_key: dict[tuple[str, str, int], list[Trial]] = {}
    for t in trials:
        if t.trial_id in wanted:
            by_key.setdefault((t.config.env_id, t.obs_mode, t.seed), []).append(t)
    for run_dir in run_folders(patterns):
        try:
            config = read_config(run_dir)
        except ConfigError as exc:
            lines.append(f"not adopted {run_dir.name}: {exc}")
            continue
        candidates = by_key.get((config.env_id, config.obs_mode, config.seed), [])
        match = next(
            (t for t in candidates if not learning_differences(t, config, wanted[t.trial_id])),
            None,
        )
        if match is None:
            lines.append(_no_match(run_dir, config, candidates, wanted))
            continue
        name = f"{match.label} {match.arm} seed {match.seed} [{match.trial_id}]"
        steps, total = runner.trained_steps(run_dir), match.config.total_steps
        if not (run_dir / "model.zip").is_file() or steps < total:
            lines.append(f"not adopted {run_dir.name}: not finished ({steps} of {total} steps)")
            continue
        folder = runner.trial_folder(storage, match)
        with runner.trial_lock(folder) as held:
            if not held:
                lines.append(f"not adopted {run_dir.name}: {name} is being run")
            elif runner.trial_state(folder) != "new":
                lines.append(f"not adopted {run_dir.name}: {name} has a run already")
            elif dry_run:
                lines.append(f"would adopt {run_dir.name} as {name}")
                adopted.add(match.trial_id)
            else:
                _copy_run(run_dir, folder, Path(storage) / f".adopting-{match.trial_id}")
                record = {
                    "source": str(run_dir),
                    "run": run_dir.name,
                    "differs_in": {
                        k: list(v)
                        for k, v in _ignored(match, config, wanted[match.trial_id]).items()
                    },
                }
                text = json.dumps(record, indent=1, default=str) + "\n"
                atomic_write_text(folder / runner.ADOPTED, text)
                lines.append(f"adopted {run_dir.name} as {name}")
                adopted.add(match.trial_id)
    return lines, adopted
