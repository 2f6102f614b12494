"""The paper's tables as test data (tests/data/paper_tables.toml, which names its source).

An independent transcription: the shipped rule bases and `cfrs protocol`'s reference numbers
are compared with it, never with themselves.
"""

import tomllib
from pathlib import Path

PAPER_TABLES = Path(__file__).parent / "data" / "paper_tables.toml"

with PAPER_TABLES.open("rb") as _fh:
    PAPER = tomllib.load(_fh)
"""The parsed file: labels, rules.{start,avoid,align}.{layer1,layer2}, table5, ete0, table6."""
