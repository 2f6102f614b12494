"""How a state-trained teacher becomes an image student: DAgger (`distill`, `cfrs distill`).

May import: cfrs.evaluation and everything below it (the student's file format and loader
live in `cfrs.saved_runs.students`, so evaluation can run a student without this wing).
"""
