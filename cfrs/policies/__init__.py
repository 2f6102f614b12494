"""Which policy drives the arm: the registry of policy kinds and the kinds themselves.

A kind (a built-in controller, the OMPL planner, a trained run, a distilled student, a
chain of three runs) registers a factory that reads its own settings and returns the env it
runs in and the policy; `cfrs eval`, `cfrs export` and the sweeps look a policy up here by
name, so none of them special-cases a kind.

May import: cfrs.envs, cfrs.agents, cfrs.planning, cfrs.saved_runs (loading a trained run).
"""
