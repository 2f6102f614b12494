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

A `cfrs distill` run (its config.toml a DistillConfig) is matched to a distill trial the same
way: distilled from that trial's teacher run (however the path is written), every field that
shapes the student equal once the trial's config is resolved against that teacher as
`cfrs distill` resolves it, and complete (student.npz and every DAgger iteration). Its
aggregated buffer may differ in capacity where neither drops a sample the run collected; the
copy leaves out its dataset chunks, which only a resume to more iterations reads.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import shutil
from pathlib import Path
from typing import Any

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError, from_dict, load_toml
from cfrs.saved_runs import distill_config as distill_cfg
from cfrs.saved_runs.folder import read_jsonl
from cfrs.saved_runs.train_config import RESUME_CHANGES, TrainConfig, config_dict
from cfrs.sweeps import trial_runner as runner
from cfrs.sweeps.trials import DISTILL_IGNORED_FIELDS, IGNORED_FIELDS, DistillTrial, Trial

Adoptable = Trial | DistillTrial
RunConfig = TrainConfig | distill_cfg.DistillConfig

NOT_LEARNING = tuple(
    sorted({*IGNORED_FIELDS, *RESUME_CHANGES, "exp_name", "save_replay_buffer"} - {"total_steps"})
)
"""Fields a run may differ in from its trial: none changes a training step (exp_name names
the folder; a run's learning aids are fields of their own, compared like the rest)."""


DISTILL_NOT_LEARNING = tuple(
    sorted(
        {*DISTILL_IGNORED_FIELDS, *distill_cfg.RESUME_CHANGES}
        - {"teacher", "iterations", "buffer_size"}
    )
)
"""DistillConfig fields a distill run may differ in from its trial: where it is written, how
it reports, checkpoints and computes (the teacher is compared as a folder, the buffer by what
it held)."""


def read_config(run_dir: Path) -> RunConfig:
    """The run's config: a DistillConfig where config.toml says so (its first line names the
    class, `cfrs.configuration.to_toml`), else a TrainConfig."""
    path = run_dir / "config.toml"
    with path.open(encoding="utf-8") as f:
        header = f.readline().strip()
    cls = distill_cfg.DistillConfig if header == "# DistillConfig" else TrainConfig
    return from_dict(cls, load_toml(cls, path), source=str(path))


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


def _samples_kept(run_dir: Path) -> int | None:
    """The samples a distill run collected, where its aggregated buffer still holds every
    one of them; None where it dropped some."""
    metrics = read_jsonl(run_dir / "metrics.jsonl")
    collected = sum(int(m.get("new_samples", 0)) for m in metrics)
    held = int(metrics[-1].get("buffer_size", -1)) if metrics else 0
    return collected if held == collected else None


def distill_differences(
    run: distill_cfg.DistillConfig,
    wanted: distill_cfg.DistillConfig,
    run_dir: Path | None = None,
) -> dict[str, tuple[Any, Any]]:
    """Field -> (trial's value, run's value) for every field that shapes the student and
    differs; `wanted` the trial's config resolved against its teacher's run (`_wanted`). The
    buffer capacity may differ where neither the run's (`run_dir`) nor the trial's drops a
    sample the run collected."""
    want, have = config_dict(wanted), config_dict(run)
    out = {}
    for name in sorted(set(want) | set(have)):
        a, b = want.get(name), have.get(name)
        if name in DISTILL_NOT_LEARNING or a == b:
            continue
        if name == "teacher" and _same_path(a, b):
            continue
        if name == "buffer_size" and run_dir is not None:  # None: sized to RAM; equal in
            kept = _samples_kept(run_dir)  # effect while neither drops a sample
            if kept is not None and (a is None or a >= kept):
                continue
        out[name] = (a, b)
    return out


def _differences(
    trial: Adoptable, run: RunConfig, wanted: RunConfig, run_dir: Path | None = None
) -> dict[str, tuple[Any, Any]]:
    if isinstance(trial, DistillTrial):
        return distill_differences(run, wanted, run_dir)
    return learning_differences(trial, run, wanted)


def _ignored(
    trial: Adoptable, run: RunConfig, wanted: RunConfig, run_dir: Path
) -> dict[str, tuple[Any, Any]]:
    want, have = config_dict(wanted), config_dict(run)
    differ = _differences(trial, run, wanted, run_dir)
    return {
        k: (want.get(k), have.get(k))
        for k in sorted(set(want) | set(have))
        if want.get(k) != have.get(k) and k not in differ
    }


def _wanted(trial: Adoptable, storage: Path) -> RunConfig:
    """A trial's config as it runs: a distill trial's with its teacher's run folder filled in
    and resolved against that run as `cfrs distill` resolves it."""
    if not isinstance(trial, DistillTrial):
        return runner.trial_config(trial, storage)
    teacher = runner.as_local(runner.teacher_run(trial, storage))  # as the trial names it
    config = dataclasses.replace(trial.config, teacher=str(teacher))
    return distill_cfg.resolve(config, read_config(teacher))


def _wanted_configs(trials: list[Adoptable], storage: Path) -> dict[str, RunConfig]:
    """Trial id -> its config as it runs; a fine-tuning trial whose student, or a distill
    trial whose teacher, is not done yet is left out (no run can be matched to it)."""
    wanted = {}
    for t in trials:
        try:
            wanted[t.trial_id] = _wanted(t, storage)
        except RuntimeError:
            continue
    return wanted


def _key(config: RunConfig) -> tuple[str, str, int]:
    obs_mode = "rgbd" if isinstance(config, distill_cfg.DistillConfig) else config.obs_mode
    return (config.env_id, obs_mode, config.seed)


def _unfinished(trial: Adoptable, run_dir: Path) -> str | None:
    """Why `run_dir` is not a finished run of `trial`'s length, or None."""
    done, total = runner.run_progress(trial, run_dir), runner.run_length(trial)
    distill = isinstance(trial, DistillTrial)
    final, unit = ("student.npz", "DAgger iterations") if distill else ("model.zip", "steps")
    if (run_dir / final).is_file() and done >= total:
        return None
    return f"not finished ({done} of {total} {unit})"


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
    """Copy `run_dir` into `folder` without its replay buffers (a distill run: without its
    dataset chunks), which only a resume to a longer run reads: staged beside the trial
    folders and renamed into place, so the sweep never finds half a run."""
    shutil.rmtree(staging, ignore_errors=True)
    left_out = shutil.ignore_patterns("replay_*.npz", "*.tmp", "dataset")
    shutil.copytree(run_dir, staging, ignore=left_out)
    target = folder / run_dir.name
    os.replace(staging, target)
    return target


def _no_match(
    run_dir: Path,
    config: RunConfig,
    candidates: list[Adoptable],
    wanted: dict[str, RunConfig],
) -> str:
    """Why `run_dir` matches no trial: the nearest candidate's differences, or none at all."""
    if not candidates:
        env_id, obs_mode, seed = _key(config)
        if isinstance(config, distill_cfg.DistillConfig):
            later, what = " (once its teacher is done)", "distils"
        else:
            tuning = config.init_student is not None
            later = " (a fine-tuning trial: once its student is done)" if tuning else ""
            what = "trains"
        return (
            f"not adopted {run_dir.name}: no trial of this plan {what} {env_id} "
            f"({obs_mode}) with seed {seed}{later}"
        )

    def differences(t: Adoptable) -> dict[str, tuple[Any, Any]]:
        return _differences(t, config, wanted[t.trial_id], run_dir)

    nearest = min(candidates, key=lambda t: len(differences(t)))
    diff = differences(nearest)
    what = ", ".join(f"{k} {b!r} (trial: {a!r})" for k, (a, b) in diff.items())
    return (
        f"not adopted {run_dir.name}: nearest trial {nearest.label} {nearest.arm} differs in {what}"
    )


def adopt(
    trials: list[Adoptable], storage: Path, patterns: tuple[str, ...], dry_run: bool = False
) -> tuple[list[str], set[str]]:
    """Copy each finished run that `patterns` name into the trial it matches (`dry_run`: only
    say which). Returns one line per run (adopted as which trial, or why not) and the ids of
    the trials adopted (or, in a dry run, that would be)."""
    lines, adopted = [], set()
    wanted = _wanted_configs(trials, storage)
    by_key: dict[tuple[str, str, int], list[Adoptable]] = {}
    for t in trials:
        if t.trial_id in wanted:
            by_key.setdefault(_key(wanted[t.trial_id]), []).append(t)
    for run_dir in run_folders(patterns):
        try:
            config = read_config(run_dir)
        except ConfigError as exc:
            lines.append(f"not adopted {run_dir.name}: {exc}")
            continue
        candidates = [
            t
            for t in by_key.get(_key(config), [])
            if isinstance(t, DistillTrial) == isinstance(config, distill_cfg.DistillConfig)
        ]
        match = next(
            (t for t in candidates if not _differences(t, config, wanted[t.trial_id], run_dir)),
            None,
        )
        if match is None:
            lines.append(_no_match(run_dir, config, candidates, wanted))
            continue
        name = f"{match.label} {match.arm} seed {match.seed} [{match.trial_id}]"
        unfinished = _unfinished(match, run_dir)
        if unfinished:
            lines.append(f"not adopted {run_dir.name}: {unfinished}")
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
                        for k, v in _ignored(match, config, wanted[match.trial_id], run_dir).items()
                    },
                }
                text = json.dumps(record, indent=1, default=str) + "\n"
                atomic_write_text(folder / runner.ADOPTED, text)
                lines.append(f"adopted {run_dir.name} as {name}")
                adopted.add(match.trial_id)
    return lines, adopted
