"""The trained kinds of policy: a `cfrs train` run, a `cfrs distill` student, and a chain
of three segment runs through the full task.

Each runs in the env it was trained in, rebuilt from its own record (`cfrs.saved_runs`),
with only the caller's changes to it (cell, scene, camera perturbations, step limit), and
reports how it was trained, from the record it was loaded from. Importing `cfrs.policies`
registers these kinds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cfrs.configuration import ConfigError
from cfrs.policies.builtin import POLICIES
from cfrs.policies.registry import PolicyKind, PolicySettings, PolicySetup, register_kind

CHAIN_PREFIX = "chain:"
"""``chain:REACH_RUN,TRANSFER_RUN,RETURN_RUN``: three segment runs driving the full task."""


def is_trained(policy: str) -> bool:
    """Whether ``policy`` names a training run folder or model file rather than a builtin."""
    return policy not in POLICIES and Path(policy).exists()


def is_chain(policy: str) -> bool:
    """Whether ``policy`` chains three segment runs through the full task."""
    return policy.startswith(CHAIN_PREFIX)


def chain_runs(policy: str) -> list[str]:
    """The runs of a ``chain:`` policy, in order."""
    return policy.removeprefix(CHAIN_PREFIX).split(",")


class TrainedPolicy:
    """A trained model (or student) as a `cfrs.policies.Policy` (deterministic actions)."""

    def __init__(self, model) -> None:
        self.model = model

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


class ChainedPolicy:
    """The full task by three segment policies: each stage is driven by the run trained on
    it; the scripted grasp and placement run between them, as in any full episode."""

    def __init__(self, models: dict[str, tuple[Any, str]], env: Any) -> None:
        self.models, self.env = models, env.unwrapped
        """stage -> (model, the action mode it was trained in)."""

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        model, mode = self.models[self.env.stage]
        if mode != self.env.action_mode:  # tcp_task <-> tcp_leg: the same step, two frames
            obs = self.env.switch_action_mode(mode)
        action, _ = model.predict(obs, deterministic=True)
        return action


def run_record(run: str, config: Any) -> dict[str, Any]:
    """How a `cfrs train` run was trained (its `TrainConfig` as its model file records it)."""
    from cfrs.saved_runs.train_config import learning_aids

    return {
        "run": run,
        "env_id": config.env_id,
        "algorithm": config.algorithm,
        "reward": config.reward,
        "obs_mode": config.obs_mode,
        "finisher": config.finisher,
        "learning_aids": learning_aids(config),
    }


def _run(policy: str, settings: PolicySettings) -> PolicySetup:
    """A `cfrs train` run (folder or model file) in the env of its own config."""
    from cfrs.saved_runs.envs import env_kwargs, in_cell, make_env
    from cfrs.saved_runs.models import load_model

    model, run_config = load_model(policy)
    kwargs = settings.change_env(env_kwargs(run_config))
    if settings.max_steps is not None:
        kwargs["max_episode_steps"] = settings.max_steps

    def env_factory(n: int) -> Any:
        return make_env(run_config.env_id, {**kwargs, "n_obstacles": n}, run_config.finisher)

    return PolicySetup(
        env_factory,
        lambda env, seed: TrainedPolicy(model),
        in_cell(run_config.env_id, settings.cell),
        (run_record(policy, run_config),),
    )


def _is_student(policy: str) -> bool:
    from cfrs.saved_runs.distill_config import is_distill_run

    return is_trained(policy) and is_distill_run(policy)


def _student(policy: str, settings: PolicySettings) -> PolicySetup:
    """A student of `cfrs distill` in the env it was distilled in."""
    from cfrs.saved_runs.envs import make_env
    from cfrs.saved_runs.students import load_student, student_record

    student, _, meta = load_student(policy)
    kwargs = settings.change_env(dict(meta["env_kwargs"]))
    if settings.max_steps is not None:
        kwargs["max_episode_steps"] = settings.max_steps

    def env_factory(n: int) -> Any:
        return make_env(meta["env_id"], {**kwargs, "n_obstacles": n})

    return PolicySetup(
        env_factory,
        lambda env, seed: TrainedPolicy(student),
        meta["env_id"],
        (student_record(policy, meta),),
    )


def _check_chain(policy: str, settings: PolicySettings) -> None:
    runs = chain_runs(policy)
    missing = [r for r in runs if not Path(r).exists()]
    if len(runs) != 3 or missing:
        raise ConfigError(
            f"policy {policy!r}: chain: takes three run folders (reach, transfer, "
            f"return) separated by commas; missing: {missing or 'none'}"
        )


def _chain(policy: str, settings: PolicySettings) -> PolicySetup:
    """Three segment runs on the full task, each driving its own stage."""
    from cfrs.envs.cell_env import TCP_STEP_MODES
    from cfrs.saved_runs.envs import env_kwargs, env_segments, in_cell, make_env, resolve_env_id
    from cfrs.saved_runs.models import load_model

    runs = chain_runs(policy)
    loaded = [load_model(r) for r in runs]
    segments = [env_segments()[c.env_id] for _, c in loaded]
    if segments != ["reach", "transfer", "return"]:
        raise ConfigError(f"chain: needs runs of reach, transfer, return in order, got {segments}")
    kwargs = [env_kwargs(c) for _, c in loaded]
    # Each run acts in the frame it was trained in on its own segment (leg_frame_stages).
    modes = [
        "tcp_leg" if segment in c.leg_frame_stages else c.action_mode
        for segment, (_, c) in zip(segments, loaded, strict=True)
    ]
    # tcp_task and tcp_leg are one action space in two frames: the chain switches per stage.
    # Each stage keeps the reward route its run was trained on: the route's latch decides
    # which blind corner the policy is shown, so it is part of what the run learned. The
    # obstacle count is the evaluation's, whatever the runs trained at.
    free = {"max_episode_steps", "leg_frame_stages", "reward_route", "n_obstacles"}
    free |= {"action_mode"} if set(modes) <= set(TCP_STEP_MODES) else set()
    shared = {k: v for k, v in kwargs[0].items() if k not in free}
    keys = {k for kw in kwargs for k in kw} - free
    differ = sorted(k for k in keys if any(kw.get(k) != shared.get(k) for kw in kwargs))
    if differ:
        raise ConfigError(
            f"chain: the three runs must share their env settings (obs, actions); {differ} differ"
        )
    if "action_mode" in free:
        shared["action_mode"] = modes[0]
    routes = [c.reward_route for _, c in loaded]
    if len(set(routes)) > 1:
        shared["reward_route"] = dict(zip(segments, routes, strict=True))
    elif routes[0] != "straight":
        shared["reward_route"] = routes[0]
    shared["max_episode_steps"] = settings.max_steps or sum(
        kw.get("max_episode_steps", 2000) for kw in kwargs
    )
    shared = settings.change_env(shared)
    stage_models = [(model, mode) for (model, _), mode in zip(loaded, modes, strict=True)]
    models = dict(zip(segments, stage_models, strict=True))
    env_id = in_cell(resolve_env_id("full"), settings.cell or shared.get("cell"))

    def env_factory(n: int) -> Any:
        return make_env(env_id, {**shared, "n_obstacles": n})

    trained = tuple(run_record(r, c) for r, (_, c) in zip(runs, loaded, strict=True))
    return PolicySetup(env_factory, lambda env, seed: ChainedPolicy(models, env), env_id, trained)


register_kind(PolicyKind("run", is_trained, _run, trained=True))
register_kind(PolicyKind("student", _is_student, _student, trained=True))
register_kind(PolicyKind("chain", is_chain, _chain, _check_chain, trained=True))
