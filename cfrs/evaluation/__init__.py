"""How good is a policy: seeded episodes and their rates (`evaluate`, `cfrs eval`), the
statistics (`stats`: Wilson intervals, IQM, bootstrap) and the paper's tables over run
folders (`protocol`, `cfrs protocol`).

May import: cfrs.policies and everything below it, cfrs.viz (filming). Never training,
distillation or the sweeps: they import evaluation.
"""
