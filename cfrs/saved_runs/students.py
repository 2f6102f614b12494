"""A distilled student in its file: the format, writing and reading it, loading the student.

``student.npz`` and a distill run's ``checkpoints/iter_<N>.npz`` are `cfrs.agents.checkpoints`
records (arrays and JSON, nothing unpickled): the student's weights, optionally the Adam
state, and a meta record with the resolved `DistillConfig`, the env id and keyword arguments
the student was distilled in and its learning aids. `cfrs distill` writes them; `cfrs eval`
loads them here, without the distillation loop.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym

from cfrs.configuration import from_dict
from cfrs.saved_runs.distill_config import DistillConfig
from cfrs.saved_runs.folder import list_checkpoints

STUDENT_FORMAT = "cfrs-student-v1"
"""Format tag of student.npz and the checkpoints: weights, Adam state, meta."""
ACTION_DIM = 6
"""The student's actions: one per joint (or TCP twist component)."""
OBSTACLE_TARGETS = 31
"""Width of the obstacle head's target (`cfrs.distillation.distill.obstacle_targets`): d_min,
nearest_dir and the three nearest obstacles' nine numbers each."""
CHECKPOINT_PREFIX = "iter"
"""A distill run's checkpoints are ``checkpoints/iter_<iterations done>.npz``."""


def make_student(space: gym.spaces.Dict, config: DistillConfig, device: str = "cpu"):
    """A freshly initialised student for `config` (weights from `config.seed`)."""
    import torch as th

    from cfrs.agents.student import Student

    th.manual_seed(config.seed)
    student = Student(
        space,
        ACTION_DIM,
        config.features_dim,
        config.net_arch,
        route_vector=config.route_vector,
        obstacle_dim=OBSTACLE_TARGETS if config.obstacle_aux_weight > 0 else 0,
        obstacle_to_action=config.obstacle_to_action,
    )
    return student.to(device).eval()


def save_student(path: Path, student, optimizer, meta: dict[str, Any]) -> None:
    """Weights and Adam state of `student` with `meta` (atomic, no pickle)."""
    from cfrs.agents.checkpoints import save_record

    tree = {"student": student.state_dict()}
    if optimizer is not None:
        tree["optimizer"] = optimizer.state_dict()
    save_record(path, STUDENT_FORMAT, tree, meta)


def read_student(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(tree, meta) of a student file."""
    from cfrs.agents.checkpoints import read_record

    return read_record(path, STUDENT_FORMAT)


def student_checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """(iterations done, path) of a distill run's checkpoints, oldest first."""
    return list_checkpoints(run_dir / "checkpoints", CHECKPOINT_PREFIX)


def student_file(path: Path) -> Path:
    """A distill run's student.npz, else its newest checkpoint; a file as it is."""
    from cfrs.agents.checkpoints import CheckpointError

    if not path.is_dir():
        return path
    candidates = [path / "student.npz"]
    candidates += [p for _, p in reversed(student_checkpoints(path))]
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        raise CheckpointError(f"{path}: no student.npz or checkpoint")
    return found


def load_student(path: str | Path, env: gym.Env | None = None, device: str = "cpu"):
    """(student, config, meta) of a distill run folder or student file; the student is built
    from the file's record on `env`'s space (default: a probe of the run's env) and its
    weights copied in. Nothing is unpickled."""
    import cfrs.envs  # noqa: F401

    file = student_file(Path(path))
    tree, meta = read_student(file)
    config = from_dict(DistillConfig, {**meta["config"], "resume": None}, source=str(file))
    probe = env if env is not None else gym.make(meta["env_id"], **meta["env_kwargs"])
    try:
        student = make_student(probe.observation_space, config, device)
    finally:
        if env is None:
            probe.close()
    student.load_state_dict(tree["student"])
    return student, config, meta


def student_record(path: str | Path, meta: dict[str, Any]) -> dict[str, Any]:
    """How a distilled student was trained (from its file's `meta`), as `cfrs eval`'s
    ``trained`` entries say it."""
    config = meta["config"]
    return {
        "run": str(path),
        "env_id": meta["env_id"],
        "algorithm": "dagger",
        "reward": config["reward"],
        "obs_mode": "rgbd",
        "finisher": "none",
        "learning_aids": list(meta["learning_aids"]),
        "teacher": config["teacher"],
    }
