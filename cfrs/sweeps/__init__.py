"""How to run many trials: the plan of `cfrs reproduce` (`trials`), one trial in its folder
(`trial_runner`), the report (`reproduce_report`), the sweep (`reproduce`) and adopting runs
trained elsewhere (`adopt`); for `--cell cluttered` the cluttered cell's plan
(`clutter_trials`), its reward ablation's numbers and verdict (`clutter_ablation`) and its
report (`clutter_report`).

May import: cfrs.evaluation and everything below it; the training loop is passed in by the
CLI, so `cfrs reproduce --dry-run` imports no learner.
"""
