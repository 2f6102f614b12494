"""A run as it is written down: what a `cfrs train` or `cfrs distill` run folder holds and
how to read it back.

The config schemas (`train_config`, `distill_config`), the envs a run's config builds
(`envs`), the folder's layout and logs (`folder`), the trained model and the distilled
student in their files (`models`, `students`). Training writes these, evaluation and the
sweeps read them, so they sit below both.

May import: cfrs.configuration, cfrs.atomic, cfrs.fuzzy, cfrs.envs, cfrs.agents.
"""
