"""Trained models: load one from a run folder, run it (`cfrs.policies` drives `cfrs eval` with it).

Checkpoints and ``model.zip`` are `cfrs.agents.checkpoints` archives: NumPy arrays and JSON
only, read with ``allow_pickle=False``, so loading one never executes code from the file
(SB3's own ``.zip`` is cloudpickle and is not used). `load_model` rebuilds the model from the
stored config and copies the arrays in. ``model.zip`` is therefore not an SB3 ``.zip``:
load it with `load_model`, not ``DDPG.load``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

from cfrs.configuration import from_dict
from cfrs.saved_runs.envs import env_factory
from cfrs.saved_runs.folder import newest_model
from cfrs.saved_runs.train_config import TrainConfig, agent_config


def load_model(path: str | Path, env=None, device: str | None = None):
    """(model, config) from a run folder (its model.zip, else newest checkpoint) or a file.

    Nothing is unpickled: the config comes from the file's JSON record, the model is rebuilt
    with `make_agent` (a replay buffer of one transition) on `env` (default: a fresh env of
    the run's config) and the arrays are copied in.
    """
    from cfrs.agents.checkpoints import read_checkpoint

    return model_from_checkpoint(read_checkpoint(model_file(Path(path))), env, device)


def model_from_checkpoint(checkpoint, env=None, device: str | None = None):
    """(model, config) of a checkpoint already read (`load_model` without reading the file)."""
    from cfrs.agents import make_agent
    from cfrs.agents.checkpoints import restore_checkpoint

    config = _stored_config(checkpoint)
    if device is not None:
        config = dataclasses.replace(config, device=device)
    if env is None:
        env = env_factory(config, monitor=False)()
    model = make_agent(agent_config(config), env, buffer_size=1)
    restore_checkpoint(model, checkpoint)
    return model, config


def trained_config(path: str | Path) -> TrainConfig:
    """The config that the model `load_model` would load from `path` was trained with (its
    record, not the folder's config.toml), without building the model."""
    from cfrs.agents.checkpoints import read_checkpoint

    return _stored_config(read_checkpoint(model_file(Path(path))))


def model_file(path: Path) -> Path:
    """A run folder's model.zip, else its newest checkpoint (`newest_model`); a file as it is."""
    from cfrs.agents.checkpoints import CheckpointError

    if not path.is_dir():
        return path
    found = newest_model(path)
    if found is None:
        raise CheckpointError(f"{path}: no model.zip or checkpoint")
    return found


def _stored_config(checkpoint) -> TrainConfig:
    from cfrs.agents.checkpoints import CheckpointError

    stored = checkpoint.meta.get("config")
    if not isinstance(stored, dict):
        raise CheckpointError(f"{checkpoint.path}: no config in the checkpoint")
    return from_dict(TrainConfig, {**stored, "resume": None}, source=str(checkpoint.path))


def run_episodes(model, env: gym.Env, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Deterministic episodes of `model` on `env` (an `EpisodeStats`-wrapped env), one per seed."""
    records = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        stats = info["episode_stats"]
        records.append({"seed": int(seed), **stats})
    return records
