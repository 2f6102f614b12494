"""`cfrs.sweeps.reproduce_report`: the report's tables from synthetic trial results,
numbers checked by hand (Wilson intervals, BS0 derived per seed, IQM over seeds, Table 6
pooling), and its atomic writing."""

import dataclasses
from pathlib import Path

import pytest

from cfrs.evaluation.protocol import PAPER_TABLE5
from cfrs.sweeps import reproduce_report as RR
from cfrs.sweeps import trials as T

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def result(trial, outcomes, seconds=10.0):
    """A result.json of `trial` whose episode k has outcome outcomes[k] ('s', 'c' or '-')."""
    episodes = [
        {
            "success": o == "s",
            "collision": o == "c",
            "steps": 20,
            "wall_s": 0.5,
            "n_obstacles": 3 + k % 5,
            "seed": 10_000_000 + k,
        }
        for k, o in enumerate(outcomes)
    ]
    n, s, c = len(outcomes), outcomes.count("s"), outcomes.count("c")
    return {
        **trial.describe(),
        "run": f"run_{trial.trial_id}",
        "evaluation": {"episodes": n, "successes": s, "collisions": c},
        "episodes": episodes,
        "training": {"seconds": seconds, "env_steps": trial.total_steps, "note": ""},
        "curve": [{"step": 100, "episodes": 2, "return": -1.0, "success": 0.0, "collision": 0.5}],
        "attempts": 1,
    }


@pytest.fixture(scope="module")
def cpu_plan():
    return T.plan("cpu", CONFIGS)


def pick(plan, label, arm, seed=0):
    return next(t for t in plan if (t.label, t.arm, t.seed) == (label, arm, seed))


def test_figure9_rows_wilson_per_run_bs0_per_seed_and_iqm_over_seeds(cpu_plan):
    results = {}
    rates = {0: "sssss", 1: "ss---", 2: "-----"}  # BS1 success 1.0, 0.4, 0.0 by seed
    for seed, outcomes in rates.items():
        results[pick(cpu_plan, "BS1", "cfrs", seed).trial_id] = result(
            pick(cpu_plan, "BS1", "cfrs", seed), outcomes, seconds=100.0 + seed
        )
        for label, o in (("BS2", "s-c--"), ("BS3", "-----")):
            t = pick(cpu_plan, label, "cfrs", seed)
            results[t.trial_id] = result(t, o, seconds=50.0)
    rows = {(r["label"], r["arm"]): r for r in RR.figure9_rows(cpu_plan, results)}
    assert set(rows) == {("BS1", "cfrs"), ("BS2", "cfrs"), ("BS3", "cfrs"), ("BS0", "cfrs")}
    bs1 = rows[("BS1", "cfrs")]
    assert bs1["seeds"] == [0, 1, 2]
    assert [r["success_rate"] for r in bs1["runs"]] == [1.0, 0.4, 0.0]
    # Wilson 5/5: lower bound n / (n + z^2) = 5 / 8.8415
    assert bs1["runs"][0]["success_ci95"][0] == pytest.approx(5 / (5 + 1.959963984540054**2))
    # IQM of three values: the middle whole, the outer two a quarter each
    assert bs1["success"]["iqm"] == pytest.approx((0.25 * 0.0 + 0.4 + 0.25 * 1.0) / 1.5)
    lo, hi = bs1["success"]["ci95"]
    assert 0.0 <= lo < bs1["success"]["iqm"] < hi <= 1.0
    bs0 = rows[("BS0", "cfrs")]
    assert bs0["derived"] and bs0["runs"][1]["success_ci95"] is None
    # seed 1: BS1 0.4, BS2 0.2, BS3 0.0 averaged; training times summed
    assert bs0["runs"][1]["success_rate"] == pytest.approx((0.4 + 0.2 + 0.0) / 3)
    assert bs0["runs"][1]["collision_rate"] == pytest.approx((0.0 + 0.2 + 0.0) / 3)
    assert bs0["runs"][1]["training_time_s"] == pytest.approx(101.0 + 50 + 50)
    assert bs1["paper"] is None


def test_table6_pools_seeds_per_obstacle_count_and_sits_beside_the_paper(cpu_plan):
    results = {}
    for seed, outcomes in ((0, "s" * 10), (1, "-" * 10)):
        for label in ("ETE0", "BS1"):
            t = next(
                (x for x in cpu_plan if (x.label, x.arm, x.seed) == (label, "cfrs", seed)), None
            )
            if t is not None:
                results[t.trial_id] = result(t, outcomes)
    rows = {r["kind"]: r for r in RR.table6_rows(cpu_plan, results) if r["arm"] == "cfrs"}
    assert rows["baseline"]["from"] == ["BS1"]
    cell = rows["baseline"]["cells"]["3"]  # episodes 0 and 5 of each seed
    assert (cell["successes"], cell["episodes"]) == (2, 4)
    assert cell["over_seeds"]["seeds"] == 2 and cell["over_seeds"]["iqm"] == pytest.approx(0.5)
    ete = rows["end-to-end"]["cells"]["7"]  # the cpu scale has one ETE seed
    assert (ete["successes"], ete["episodes"]) == (2, 2)
    md = RR.to_markdown(cpu_plan, results, {})
    assert "| CFRS | paper | none | end-to-end (paper) | 94.0 % | 93.1 % | 92.4 %" in md
    assert "| CFRS | cpu | none | baseline (BS1) | 50.0 % (2/4) [15.0, 85.0]" in md


def test_markdown_labels_rows_lists_failures_and_says_smoke_means_nothing():
    plan = T.plan("smoke", CONFIGS)
    ete0 = pick(plan, "ETE0", "cfrs")
    bs1 = pick(plan, "BS1", "urs_pg")
    results = {ete0.trial_id: result(ete0, "sc---"), bs1.trial_id: result(bs1, "-----")}
    failures = {pick(plan, "BS2", "ufrs").trial_id: "RuntimeError: NaN in the critic"}
    md = RR.to_markdown(plan, results, failures)
    assert "the numbers mean nothing" in md
    assert "42 planned, 2 done, 1 failed, 39 not run" in md
    line = next(x for x in md.splitlines() if x.startswith("| ETE0 | CFRS |"))
    # success 1/5 [Wilson 3.6, 62.4], the paper's 90.1 % and 5.7 % beside it
    assert "| smoke | none |" in line and "20.0 % [3.6, 62.4]" in line
    assert line.endswith("| 90.1 % | 5.7 % |")
    other = next(x for x in md.splitlines() if x.startswith("| BS1 | URS + phase goals |"))
    assert other.endswith("| – | – |") and "| smoke | none |" in other
    assert f"`{pick(plan, 'BS2', 'ufrs').folder_name}`: RuntimeError: NaN" in md
    trial_rows = [x for x in md.splitlines() if x.startswith("| `")]
    assert len(trial_rows) == 42 and all("| smoke |" in x for x in trial_rows)


def test_write_report_is_atomic_and_complete(tmp_path):
    plan = T.plan("smoke", CONFIGS)
    t = pick(plan, "BS1", "cfrs")
    (tmp_path / "report.md").write_text("an older report, longer than the new one " * 1000)
    path = RR.write_report(tmp_path, plan, {t.trial_id: result(t, "s----")}, {}, 12.0)
    text = path.read_text()
    assert text.startswith("# `cfrs reproduce`") and "older report" not in text
    for name in (*RR.FIGURES, "results.json"):
        assert (tmp_path / name).stat().st_size > 500
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind
    numbers = __import__("json").loads((tmp_path / "results.json").read_text())
    assert numbers["trials"][t.trial_id]["successes"] == 1
    assert numbers["trials"][pick(plan, "BS2", "cfrs").trial_id] is None


def test_the_report_names_every_departure_from_table5(cpu_plan):
    rows = {r["label"]: r["differs"] for r in RR.recipe_rows(cpu_plan)}
    assert list(rows) == ["BS1", "BS2", "BS3", "ETE1", "ETE2", "ETE3", "ETE0"]
    # the segments learn at gamma 0.95 (RESULTS.md items 36, 38, 39), the RGB-D recipe at 0.99
    assert all(rows[label]["gamma"] == [0.95, 0.99] for label in ("BS1", "BS2", "BS3"))
    assert not any("gamma" in rows[label] for label in ("ETE1", "ETE2", "ETE3", "ETE0"))
    assert rows["BS2"]["total_steps"] == [100_000, 400_000]
    assert rows["BS1"]["algorithm"] == ["td3", "ddpg"]
    md = RR.to_markdown(cpu_plan, {}, {})
    assert "| BS2 | transfer | algorithm td3 (ddpg); total_steps 100 k (400 k);" in md
    assert md.index("## The learners against Table 5") < md.index("## Figure 9")
    # a recipe set to Table 5's values departs in nothing
    bs3 = pick(cpu_plan, "BS3", "cfrs")
    as_paper = T.Trial("BS3", "cfrs", "cpu", dataclasses.replace(bs3.config, **PAPER_TABLE5), 10)
    assert RR.recipe_rows([as_paper]) == [{"label": "BS3", "segment": "return", "differs": {}}]
    assert "| BS3 | return | as Table 5 |" in RR.to_markdown([as_paper], {}, {})


def test_an_arm_keeps_its_colour_in_panels_that_show_only_some_arms(monkeypatch, tmp_path):
    """The end-to-end labels train CFRS and CFRS + phase goals only; matplotlib's colour cycle
    would draw them in URS's and UFRS's colours, against the legend of the baseline panels."""
    figures = {}
    monkeypatch.setattr(RR, "atomic_savefig", lambda fig, path, **kw: figures.update({path: fig}))
    point = [{"step": 100, "return": 1.0, "collision": 0.0}]
    data = {"BS1": {arm: [point] for arm in T.ARMS}, "ETE1": {"cfrs": [point], "cfrs_pg": [point]}}
    RR.plot_curves(data, "return", tmp_path / "f.png", "t")
    bs1, ete1 = figures[tmp_path / "f.png"].axes
    colour = {line.get_label(): line.get_color() for line in bs1.get_lines()}
    assert len(set(colour.values())) == len(T.ARMS)
    assert {line.get_label(): line.get_color() for line in ete1.get_lines()} == {
        RR.arm_name(a): colour[RR.arm_name(a)] for a in ("cfrs", "cfrs_pg")
    }
