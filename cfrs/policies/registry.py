"""The registry of policy kinds: how a policy name becomes an env and a policy.

A kind says which names it takes (`PolicyKind.matches`) and builds them from the caller's
`PolicySettings` (`PolicyKind.build`): a built-in controller runs in the caller's env, a
planner reads its planner and budget, a trained run or student rebuilds the env it was
trained in and takes only the caller's changes to it. The first kind in `KINDS` that takes a
name builds it, so a caller never branches on the kind. `cfrs.policies.trained` adds the
kinds of trained policies when `cfrs.policies` is imported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cfrs.configuration import ConfigError
from cfrs.policies.builtin import POLICIES, Policy, make_policy, ompl_policy


def _unchanged(kwargs: dict[str, Any]) -> dict[str, Any]:
    return dict(kwargs)


@dataclass(frozen=True)
class PolicySettings:
    """What a caller (`cfrs eval`, `cfrs export`) asks of a policy, whatever its kind; each
    kind reads the fields it needs."""

    env_id: str
    """The env the caller names (registered id, in the caller's cell): built-ins run there."""
    make_env: Callable[[int], Any]
    """The caller's env with ``n`` obstacles (built-in kinds run in it)."""
    cell: str | None = None
    """The cell the caller asks for (None: a trained run's own)."""
    change_env: Callable[[dict[str, Any]], dict[str, Any]] = _unchanged
    """The caller's changes to the ``gym.make`` keyword arguments of a run's own env (its
    cell, scene, camera perturbations)."""
    max_steps: int | None = None
    """Step limit per episode (None: the env's own)."""
    planner: str = "rrtconnect"
    """Planner of a planning kind (ompl)."""
    planning_time: float = 1.0
    """Planning-time budget per query of a planning kind (s)."""


@dataclass(frozen=True)
class PolicySetup:
    """A policy ready to run: its env, the policy, and how it was trained."""

    make_env: Callable[[int], Any]
    """``n_obstacles -> env`` of the env the policy runs in."""
    make_policy: Callable[[Any, int], Policy]
    """``(env, seed) -> Policy``."""
    env_id: str
    """The id of that env."""
    trained: tuple[dict[str, Any], ...] = ()
    """One record per trained run or student behind the policy (run, env_id, algorithm,
    reward, obs_mode, finisher, learning_aids); empty for a built-in."""


def _no_check(policy: str, settings: PolicySettings) -> None:
    pass


@dataclass(frozen=True)
class PolicyKind:
    """One kind of policy: which names it takes and how it builds them."""

    name: str
    matches: Callable[[str], bool]
    """Whether a policy name is of this kind."""
    build: Callable[[str, PolicySettings], PolicySetup]
    """The setup of a policy name of this kind."""
    check: Callable[[str, PolicySettings], None] = field(default=_no_check)
    """Raises a ConfigError when the name or the settings cannot work (before any episode)."""
    trained: bool = False
    """A trained kind runs in the env of its own runs (the caller's env id, reward and
    observations do not apply) and is judged on held-out layouts by default."""


def _builtin(policy: str, settings: PolicySettings) -> PolicySetup:
    return PolicySetup(
        settings.make_env, lambda env, seed: make_policy(policy, env, seed), settings.env_id
    )


def _ompl(policy: str, settings: PolicySettings) -> PolicySetup:
    def factory(env: Any, seed: int) -> Policy:
        return ompl_policy(env, settings.planner, settings.planning_time)

    return PolicySetup(settings.make_env, factory, settings.env_id)


def _check_ompl(policy: str, settings: PolicySettings) -> None:
    from cfrs.planning.ompl_planner import OmplParams

    try:
        OmplParams(planner=settings.planner, time_limit=settings.planning_time)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


KINDS: list[PolicyKind] = [
    PolicyKind("ompl", lambda policy: policy == "ompl", _ompl, _check_ompl),
    PolicyKind("builtin", lambda policy: policy in POLICIES, _builtin),
]
"""The kinds, asked in order; `register_kind` puts new ones first."""


def register_kind(kind: PolicyKind) -> None:
    """Add a policy kind, asked before those already registered."""
    if any(k.name == kind.name for k in KINDS):
        raise ValueError(f"policy kind {kind.name!r} is already registered")
    KINDS.insert(0, kind)


def kind_of(policy: str) -> PolicyKind | None:
    """The kind that takes the policy name ``policy`` (None: no kind does)."""
    return next((kind for kind in KINDS if kind.matches(policy)), None)


def policy_setup(policy: str, settings: PolicySettings) -> PolicySetup:
    """The env and policy of ``policy`` for a caller's ``settings``."""
    kind = kind_of(policy)
    if kind is None:
        raise ConfigError(f"unknown policy {policy!r}; one of {', '.join(POLICIES)}")
    return kind.build(policy, settings)
