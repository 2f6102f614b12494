"""How a path goes to an arm: the trajectory file (`trajectory`), recording an episode into
it (`export`, `cfrs export`), replaying it in simulation (`replay`, `cfrs replay`), and
writing it as a UR controller program (`urscript`).

May import: cfrs.evaluation and everything below it.
"""
