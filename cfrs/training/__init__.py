"""How a policy is trained: the training loop (`train`, `cfrs train`), its callbacks
(`callbacks`: logging, checkpoints, the periodic evaluation that keeps the best model) and
the learning curve.

May import: cfrs.evaluation and everything below it. Only cfrs.cli imports `train`.
"""
