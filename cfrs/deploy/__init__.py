"""How a path goes to an arm: record an episode as a joint trajectory file, replay it in
simulation (`trajectory`, `cfrs export`, `cfrs replay`), write it as URScript (`urscript`).

May import: cfrs.evaluation and everything below it.
"""
