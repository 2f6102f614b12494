"""The built-in controllers: what `cfrs eval --policy NAME` runs without a trained run.

`POLICIES` maps a name to ``factory(env, seed) -> Policy``; `register_policy` adds one of
that simple form. A policy that needs more than the env and a seed (a planner with its
budget, a trained run with its own env) is a policy kind of `cfrs.policies.registry`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from cfrs.configuration import ConfigError


class Policy(Protocol):
    """What `cfrs.evaluation.evaluate` drives: ``reset(seed)`` after every ``env.reset``, then
    ``policy(obs) -> action`` each step."""

    def reset(self, seed: int | None = None) -> None: ...

    def __call__(self, obs: Any) -> np.ndarray: ...


class RandomPolicy:
    """Uniform random actions in [-1, 1]^6, reseeded by every ``reset(seed)``."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.shape = env.action_space.shape
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def __call__(self, obs: Any) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.shape).astype(np.float32)


class ZeroPolicy:
    """Zero actions: the arm holds its servo targets."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.shape = env.action_space.shape

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        return np.zeros(self.shape, np.float32)


def _scripted(env: Any, seed: int = 0) -> Policy:
    from cfrs.envs.scripted import ScriptedPolicy

    return ScriptedPolicy(env)


def _route(env: Any, seed: int = 0) -> Policy:
    from cfrs.envs.scripted import RouteFollower

    return RouteFollower(env)


def _straight(env: Any, seed: int = 0) -> Policy:
    from cfrs.envs.scripted import StraightLinePolicy

    return StraightLinePolicy(env)


def ompl_policy(env: Any, planner: str = "rrtconnect", planning_time: float = 1.0) -> Policy:
    """`cfrs.planning.OmplPolicy` with that planner and per-query time budget."""
    from cfrs.planning.ompl_planner import OmplParams, OmplPolicy

    return OmplPolicy(env, OmplParams(planner=planner, time_limit=planning_time))


POLICIES: dict[str, Callable[[Any, int], Policy]] = {
    "scripted": _scripted,
    "straight": _straight,
    "route": _route,
    "random": RandomPolicy,
    "zero": ZeroPolicy,
    "ompl": lambda env, seed=0: ompl_policy(env),
}
"""Policy factories by name: ``factory(env, seed) -> Policy`` (ompl with its default
budget; `cfrs eval` gives it --planner and --planning-time through its policy kind)."""


def register_policy(name: str, factory: Callable[[Any, int], Policy]) -> None:
    """Add a policy factory ``factory(env, seed) -> Policy`` under ``name``."""
    if not name or name in POLICIES:
        raise ValueError(f"policy name {name!r} is empty or already registered")
    POLICIES[name] = factory


def make_policy(name: str, env: Any, seed: int = 0) -> Policy:
    """The policy called ``name`` for ``env`` (see `POLICIES`)."""
    factory = POLICIES.get(name)
    if factory is None:
        raise ConfigError(f"unknown policy {name!r}; one of {', '.join(POLICIES)}")
    return factory(env, seed)
