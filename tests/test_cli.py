"""The `cfrs` command: surfaces and fuzzy eval as a user runs them, config files, errors."""

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pytest

from cfrs.cli import main
from cfrs.configuration import ConfigError, build, from_dict, to_toml
from cfrs.fuzzy import evaluate, load_phase


def write_csv(path: Path, rows: list[list]) -> Path:
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return path


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_fuzzy_eval_writes_inputs_and_outputs(tmp_path, capsys):
    rng = np.random.default_rng(0)
    x = rng.random((50, 3))
    src = write_csv(
        tmp_path / "in.csv",
        [["id", "r_aff", "r_lim", "r_pos"]] + [[i, *row] for i, row in enumerate(x)],
    )
    for form in ("centroid", "weighted"):
        out = tmp_path / f"out_{form}.csv"
        code = main(
            [
                "fuzzy",
                "eval",
                "--phase",
                "align",
                "--form",
                form,
                "--input",
                str(src),
                "--output",
                str(out),
            ]
        )
        assert code == 0
        rows = read_csv(out)
        assert list(rows[0]) == ["id", "r_aff", "r_lim", "r_pos", "r_t", "reward"]
        ref = evaluate(
            load_phase("align"), {"r_aff": x[:, 0], "r_lim": x[:, 1], "r_pos": x[:, 2]}, form
        )
        np.testing.assert_allclose([float(r["reward"]) for r in rows], ref.output, atol=1e-15)
        assert [r["id"] for r in rows] == [str(i) for i in range(50)]
    assert "wrote 50 rows" in capsys.readouterr().out


def test_fuzzy_eval_with_a_user_rule_file_and_a_config_file(tmp_path):
    from cfrs.fuzzy import dumps

    rules = tmp_path / "mine.toml"
    rules.write_text(dumps(load_phase("start")).replace('name = "start"', 'name = "mine"'))
    src = write_csv(tmp_path / "in.csv", [["r_pos", "r_lim", "r_aff"], [0, 0, 0], [1, 1, 1]])
    out = tmp_path / "o.csv"
    config = tmp_path / "eval.toml"
    config.write_text(f'rules = "{rules}"\ninput = "{src}"\noutput = "{out}"\nform = "centroid"\n')
    assert main(["fuzzy", "eval", "--config", str(config)]) == 0
    rows = read_csv(out)
    assert float(rows[0]["reward"]) == pytest.approx(131 / 144)
    # flags override the file
    assert main(["fuzzy", "eval", "--config", str(config), "--form", "weighted"]) == 0
    assert float(read_csv(out)[0]["reward"]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("rows", "args", "message"),
    [
        ([["r_aff", "r_lim"], [0, 0]], ["--phase", "start"], "missing columns ['r_pos']"),
        (
            [["r_aff", "r_lim", "r_pos"], [0, "x", 0]],
            ["--phase", "start"],
            "line 2, column 'r_lim': 'x' is not a number",
        ),
        ([["r_aff", "r_lim", "r_pos"], [0, "nan", 0]], ["--phase", "start"], "is not finite"),
        ([["r_aff", "r_lim", "r_pos"], [0, 0, 0]], [], "exactly one of --phase"),
        ([["r_aff", "r_lim", "r_pos"], [0, 0, 0]], ["--phase", "middle"], "'middle' is not one"),
        ([["r_aff", "r_lim", "r_pos"], [0, 0, 0]], ["--rules", "/no/such.toml"], "cannot read"),
        (
            [["r_aff", "r_lim", "r_pos"], [0, 2, 0]],
            ["--phase", "start", "--out-of-range", "raise"],
            "'r_lim' has value 2.0 outside",
        ),
    ],
)
def test_fuzzy_eval_errors_are_clear(tmp_path, capsys, rows, args, message):
    src = write_csv(tmp_path / "in.csv", rows)
    out = tmp_path / "out.csv"
    code = main(["fuzzy", "eval", "--input", str(src), "--output", str(out), *args])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_fuzzy_eval_errors_give_the_file_line_after_blank_rows(tmp_path, capsys):
    rows = [["r_aff", "r_lim", "r_pos"], [0, 0, 0], [], ["", "", ""], [0.5, 0.5, 0.5], [0, "x", 0]]
    src = write_csv(tmp_path / "in.csv", rows)
    assert src.read_text().splitlines()[5] == "0,x,0"  # the file's line 6
    out = tmp_path / "out.csv"
    code = main(["fuzzy", "eval", "--phase", "start", "--input", str(src), "--output", str(out)])
    assert code == 2
    assert "line 6, column 'r_lim': 'x' is not a number" in capsys.readouterr().err
    rows[5] = [0, 3, 0]
    write_csv(src, rows)
    args = ["--input", str(src), "--output", str(out), "--out-of-range", "raise"]
    assert main(["fuzzy", "eval", "--phase", "start", *args]) == 2
    assert "line 6, column 'r_lim': 'r_lim' has value 3.0 outside" in capsys.readouterr().err


def test_fuzzy_eval_overwrites_an_input_column_named_like_an_output_and_says_so(tmp_path, capsys):
    x = np.array([[0.1, 0.2, 0.3], [0.9, 0.5, 0.05]])
    src = write_csv(
        tmp_path / "in.csv", [["r_t", "r_aff", "r_lim", "r_pos"], *[[7, *row] for row in x]]
    )
    out = tmp_path / "out.csv"
    code = main(["fuzzy", "eval", "--phase", "avoid", "--input", str(src), "--output", str(out)])
    assert code == 0
    with open(out, newline="") as fh:
        header = next(csv.reader(fh))
    assert header == ["r_t", "r_aff", "r_lim", "r_pos", "reward"]  # one r_t, in its place
    rows = read_csv(out)
    ref = evaluate(load_phase("avoid"), {"r_aff": x[:, 0], "r_lim": x[:, 1], "r_pos": x[:, 2]})
    np.testing.assert_allclose([float(r["r_t"]) for r in rows], ref.values["r_t"], atol=1e-15)
    np.testing.assert_allclose([float(r["reward"]) for r in rows], ref.output, atol=1e-15)
    printed = capsys.readouterr().out
    assert "wrote 2 rows" in printed
    assert "the input column(s) r_t were overwritten with the computed values" in printed


def test_surfaces_writes_pngs(tmp_path):
    out = tmp_path / "surf"
    assert main(["surfaces", "--out", str(out), "--resolution", "9", "--forms", "weighted"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "cascade_weights.png",
        "membership_functions.png",
        "surface_align_weighted.png",
        "surface_avoid_weighted.png",
        "surface_start_weighted.png",
    ]
    for p in out.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


@dataclass(frozen=True)
class Demo:
    """A config for testing."""

    steps: int = 10
    """How many."""
    rate: float = 0.5
    """How fast."""
    mode: Literal["a", "b"] = "a"
    """Which."""
    path: Path | None = None
    """Where."""
    flag: bool = False
    """Whether."""


def test_configuration_round_trip_and_errors(tmp_path):
    cfg = from_dict(Demo, {"steps": "20", "rate": "0.25", "mode": "b", "flag": "true"})
    assert cfg == Demo(steps=20, rate=0.25, mode="b", flag=True)
    text = to_toml(cfg)
    assert "# How many." in text and "steps = 20" in text
    (tmp_path / "c.toml").write_text(text)
    assert build(Demo, {"config": tmp_path / "c.toml"}) == cfg
    assert build(Demo, {"config": tmp_path / "c.toml", "steps": "3"}).steps == 3
    with pytest.raises(ConfigError, match="steps: expected int"):
        from_dict(Demo, {"steps": "many"})
    with pytest.raises(ConfigError, match="steps: expected an integer"):
        from_dict(Demo, {"steps": 2.5})
    with pytest.raises(ConfigError, match="'c' is not one of a, b"):
        from_dict(Demo, {"mode": "c"})
    with pytest.raises(ConfigError, match=r"unknown fields \['speed'\]"):
        from_dict(Demo, {"speed": 1})
    (tmp_path / "bad.toml").write_text("steps = = 1")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        build(Demo, {"config": tmp_path / "bad.toml"})


def test_wrong_toml_types_name_the_file_and_the_field(tmp_path):
    cases = {
        "path = 5": "path: expected a path (a string), got 5",
        "path = [1]": "path: expected a path",
        "steps = [1]": "steps: expected int, got [1]",
        "steps = true": "steps: expected a number, got True",
        'flag = "maybe"': "flag: expected true or false",
        "mode = 3": "3 is not one of a, b",
    }
    for line, message in cases.items():
        (tmp_path / "c.toml").write_text(line + "\n")
        with pytest.raises(ConfigError) as exc:
            build(Demo, {"config": tmp_path / "c.toml"})
        assert str(exc.value).startswith(f"{tmp_path / 'c.toml'}: "), line
        assert message in str(exc.value), line
    # a flag given over the file's value is named as the flag's, not the file's
    (tmp_path / "c.toml").write_text("steps = 3\n")
    with pytest.raises(ConfigError, match=r"^--steps: expected int, got .x."):
        build(Demo, {"config": tmp_path / "c.toml", "steps": "x"})


def test_abbreviated_flags_are_refused(capsys):
    for argv in (
        ["train", "--total", "5"],
        ["fuzzy", "eval", "--inp", "x.csv", "--output", "y.csv", "--phase", "start"],
        ["eval", "--episode", "3"],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert f"unrecognized arguments: {argv[-2] if argv[0] != 'fuzzy' else argv[2]}" in (
            capsys.readouterr().err
        )


def test_user_errors_are_one_line_and_bugs_keep_their_traceback(tmp_path, monkeypatch, capsys):
    from cfrs.configuration import UsageError
    from cfrs.viz import fuzzy_csv

    src = write_csv(tmp_path / "in.csv", [["r_aff", "r_lim", "r_pos"], [0, 0, 0]])
    argv = ["fuzzy", "eval", "--phase", "start", "--input", str(src), "--output", "o.csv"]

    def fail(error):
        def run(config):
            raise error

        monkeypatch.setattr(fuzzy_csv, "run", run)

    fail(UsageError("in.csv: something the user can fix"))
    assert main(argv) == 2
    assert capsys.readouterr().err == "cfrs: error: in.csv: something the user can fix\n"
    for bug in (ValueError("internal"), KeyError("k"), FileNotFoundError("asset.xml")):
        fail(bug)
        with pytest.raises(type(bug)):
            main(argv)


def test_a_damaged_model_is_one_line_naming_the_file(tmp_path, capsys):
    from cfrs.saved_runs.train_config import TrainConfig

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(to_toml(TrainConfig(buffer_size=10)))
    for name, data in (("truncated", b"PK\x03\x04" + b"\x00" * 40), ("text", b"not a zip")):
        (run / "model.zip").write_bytes(data)
        assert main(["eval", "--policy", str(run), "--episodes", "1"]) == 2, name
        err = capsys.readouterr().err
        assert err.startswith(f"cfrs: error: {run / 'model.zip'}: not a readable checkpoint")
        assert err.count("\n") == 1, err
