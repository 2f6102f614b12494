"""How to look at things: camera images and videos of the cell (`render`), the fuzzy
surfaces (`surfaces`), the fuzzy systems on a CSV (`fuzzy_csv`), a layout as a scene file
(`scene`).

May import: cfrs.fuzzy, cfrs.envs. Evaluation imports it to film episodes.
"""
