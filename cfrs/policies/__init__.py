"""Which policy drives the arm: the registry of policy kinds and the kinds themselves.

A kind (a built-in controller, the OMPL planner, a trained run, a distilled student, a
chain of three runs) registers a factory that reads its own settings (`PolicySettings`) and
returns the env it runs in, the policy and how it was trained (`PolicySetup`); `cfrs eval`
and `cfrs export` look a policy up here by name, so neither special-cases a kind.

`builtin` (the controllers and the simple ``(env, seed)`` table `POLICIES`), `registry`
(the kinds, asked in order), `trained` (runs, students, chains; registered on import).

May import: cfrs.envs, cfrs.agents, cfrs.planning, cfrs.saved_runs (loading a trained run).
"""

from cfrs.policies.builtin import POLICIES, Policy, make_policy, register_policy
from cfrs.policies.registry import (
    KINDS,
    PolicyKind,
    PolicySettings,
    PolicySetup,
    kind_of,
    policy_setup,
    register_kind,
)
from cfrs.policies.trained import is_chain, is_trained

__all__ = [
    "KINDS",
    "POLICIES",
    "Policy",
    "PolicyKind",
    "PolicySettings",
    "PolicySetup",
    "is_chain",
    "is_trained",
    "kind_of",
    "make_policy",
    "policy_setup",
    "register_kind",
    "register_policy",
]
