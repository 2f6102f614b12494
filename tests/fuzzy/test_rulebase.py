"""Rule-base files: the shipped phases equal the paper's tables; errors point at the fault."""

import re

import pytest

from cfrs.fuzzy import PHASES, RuleBaseError, dumps, load, load_phase, loads
from tests.paper import PAPER

TABLE_OF_PHASE = {"start": "Table 2", "avoid": "Table 3", "align": "Table 4"}


@pytest.mark.parametrize("phase", PHASES)
def test_shipped_tables_equal_the_paper(phase):
    """Every one of the 50 cells of each phase against the transcription in tests/data."""
    expected = [PAPER["rules"][phase]["layer1"], PAPER["rules"][phase]["layer2"]]
    system = load_phase(phase)
    assert [(ly.rows, ly.columns, ly.output) for ly in system.layers] == [
        ("r_lim", "r_aff", "r_t"),
        ("r_pos", "r_t", "reward"),
    ]
    for layer, grid in zip(system.layers, expected, strict=True):
        labels = system.variables[layer.output].labels
        got = [[labels[v] for v in row] for row in layer.table]
        assert got == grid, (TABLE_OF_PHASE[phase], layer.name)
        # rows and columns run VG..VB in the file as in the paper
        for name in (layer.rows, layer.columns):
            assert list(system.variables[name].labels) == PAPER["labels"], name
    assert system.n_rules == 50
    assert system.inputs == ("r_aff", "r_lim", "r_pos")


def test_start_table_spot_checks():
    # Independent of the data file: a few cells read off Table 2 of the paper.
    s = load_phase("start")
    l1, l2 = s.layers
    lab = s.variables["r_t"].labels
    assert lab[l1.table[2][4]] == "VB"  # r_lim M, r_aff VB
    assert lab[l1.table[4][0]] == "B"  # r_lim VB, r_aff VG
    assert s.variables["reward"].labels[l2.table[0][4]] == "M"  # r_pos VG, r_t VB


@pytest.mark.parametrize("phase", PHASES)
def test_round_trip(phase, tmp_path):
    system = load_phase(phase)
    path = tmp_path / f"{phase}.toml"
    path.write_text(dumps(system))
    again = load(path)
    assert again.layers == system.layers
    assert dict(again.variables) == dict(system.variables)
    assert dumps(again) == dumps(system)


def _start_text() -> str:
    return dumps(load_phase("start"))


def test_unknown_label_names_file_layer_row_and_column(tmp_path):
    text = _start_text()
    # Third row of layer 1 (r_lim = M), fifth column (r_aff = VB) holds "VB": break it.
    lines = text.splitlines()
    idx = next(i for i, ln in enumerate(lines) if ln.strip().endswith("# r_lim = M"))
    lines[idx] = re.sub(r'"VB"\s*\]', '"XX"]', lines[idx])
    path = tmp_path / "broken.toml"
    path.write_text("\n".join(lines))
    with pytest.raises(RuleBaseError) as err:
        load(path)
    msg = str(err.value)
    for part in ("broken.toml", "layer1", "row 3 (r_lim = M)", "column 5 (r_aff = VB)", "'XX'"):
        assert part in msg


def test_short_row_and_bad_peaks_and_undeclared_variable():
    text = _start_text()
    short = text.replace('"VB"],  # r_pos = VB', "],  # r_pos = VB", 1)
    with pytest.raises(RuleBaseError, match=r"layer2.*row 5 \(r_pos = VB\).*5 labels"):
        loads(short, "short.toml")
    bad_peaks = text.replace("peaks = [0.25, 0.5, 0.75]", "peaks = [0.5, 0.25, 0.75]", 1)
    with pytest.raises(RuleBaseError, match=r"r_aff.*0 < p1 < p2 < p3 < 1"):
        loads(bad_peaks, "peaks.toml")
    undeclared = text.replace('rows = "r_pos"', 'rows = "r_speed"')
    with pytest.raises(RuleBaseError, match="rows = 'r_speed' is not a declared variable"):
        loads(undeclared, "u.toml")


def test_structural_errors():
    with pytest.raises(RuleBaseError, match="not valid TOML"):
        loads("format = ", "x.toml")
    with pytest.raises(RuleBaseError, match="'format' must be"):
        loads('name = "x"', "x.toml")
    with pytest.raises(RuleBaseError, match="cannot read"):
        load("/nonexistent/rules.toml")
    swapped = _start_text()
    first = swapped.index("[[layers]]")
    second = swapped.index("[[layers]]", first + 1)
    reordered = swapped[:first] + swapped[second:] + "\n" + swapped[first:second]
    with pytest.raises(RuleBaseError, match="reads 'r_t' before layer 'layer1' computes it"):
        loads(reordered, "order.toml")
    with pytest.raises(ValueError, match="unknown phase"):
        load_phase("middle")
