"""`cfrs.planning`: classical motion planners on the work cell's scenes.

`cfrs.planning.ompl_planner` plans in joint space with the Open Motion Planning Library (the
``ompl`` wheel's Python bindings) and checks states with the env's own MuJoCo scene and
collision rules (`cfrs.envs.scripted.SceneChecker`). This package imports `cfrs.envs`; nothing
in `cfrs.envs` imports it (one-way: envs <- planning <- experiments). OMPL is imported only
when a planner is built.
"""

from __future__ import annotations

__all__ = [
    "PLANNERS",
    "OmplParams",
    "OmplPlanner",
    "OmplPolicy",
    "OmplRoute",
    "Query",
    "phase_goals_of_plan",
]

PLANNERS: tuple[str, ...] = ("rrtconnect", "rrtstar", "bitstar", "prm")
"""OMPL planners `OmplParams.planner` may name: RRT-Connect (the default), RRT*, BIT*, PRM."""


def __getattr__(name: str):
    # Lazy: `import cfrs.planning` (e.g. for PLANNERS in a config) does not load OMPL or MuJoCo.
    if name in __all__:
        from cfrs.planning import ompl_planner

        return getattr(ompl_planner, name)
    raise AttributeError(f"module 'cfrs.planning' has no attribute {name!r}")
