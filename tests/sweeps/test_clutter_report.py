"""`cfrs.sweeps.clutter_report`: Table 6 in the cluttered cell from synthetic trial results
(Wilson intervals worked out by hand), the report's sections, and its atomic writing."""

import json
from pathlib import Path

import pytest

from cfrs.sweeps import clutter_report as CR
from cfrs.sweeps import clutter_trials as C
from tests.sweeps.test_reproduce_report import result

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
ROWS = [name for name, _, _ in CR.TABLE6_ROWS]


def pick(plan, label, arm, seed=0):
    return next(t for t in plan if (t.label, t.arm, t.seed) == (label, arm, seed))


@pytest.fixture(scope="module")
def synthetic():
    """The cpu plan with some of Table 6's trials done; episode k at 3 + k mod 5 obstacles."""
    plan = C.clutter_plan("cpu", CONFIGS)
    outcomes = {
        ("CL1", "cfrs_pg", 0): "sssssccccc",  # per count: one success, one collision
        ("CL2", "cfrs_pg", 0): "ssssssssss",
        ("CL1", "cfrs_pg", 1): "----------",
        ("CL1", "route", None): "s-s-s-s-s-",
        ("CL0", "chain", 0): "sssss-----",
        ("CE1", "student", 0): "sssssssss-",  # 2/2 at 3 obstacles, 1/2 at 7
    }
    results = {}
    for key, o in outcomes.items():
        t = pick(plan, *key)
        results[t.trial_id] = result(t, o)
    return plan, results


def test_table6_pools_segments_per_seed_and_seeds_per_row(synthetic):
    plan, results = synthetic
    rows = {r["name"]: r for r in CR.table6_rows(plan, results)}
    assert list(rows) == ROWS
    localized = rows["CFRS, localized (the paper's BS row)"]
    assert localized["seeds"][0]["from"] == ["CL1", "CL2"] and localized["seeds"][1]["from"] == [
        "CL1"
    ]
    three = localized["seeds"][0]["cells"]["3"]  # CL1's episodes 0 (s) and 5 (c), CL2's 0, 5 (s)
    assert (three["successes"], three["collisions"], three["episodes"]) == (3, 1, 4)
    pooled = localized["pooled"]
    assert (pooled["3"]["successes"], pooled["3"]["episodes"]) == (3, 6)
    assert (pooled["all"]["successes"], pooled["all"]["collisions"]) == (15, 5)
    assert rows["blind route follower (floor)"]["seeds"] == {}  # a built-in has no seed
    assert rows["blind route follower (floor)"]["pooled"]["all"]["successes"] == 5
    assert rows["CFRS, obstacles all"]["pooled"] == {}

    md = CR.to_markdown(plan, results, {})
    # 3/6: Wilson [0.1876, 0.8124]; 1/6: [0.0300, 0.5635]
    assert (
        "| **CFRS, localized (the paper's BS row)** (CL1, CL2) | pooled | none "
        "| 50.0 % (3/6) [18.8, 81.2]<br>coll. 16.7 % [3.0, 56.4] |"
    ) in md
    assert "| CFRS, localized (the paper's BS row) (CL1, CL2) | 0 | none | 75.0 % (3/4)" in md
    assert "| the paper's baseline row (paper cell) | – | none | 89.2 % | 76.5 % | 64.3 %" in md
    assert "| the paper's end-to-end row (paper cell) | – | none | 94.0 % | 93.1 %" in md
    assert "| **blind route follower (floor)** (CL1) | – | n/a (not learned) | 50.0 % (1/2)" in md
    assert "| **CFRS, obstacles all** (not run) | – | none | – | – |" in md
    assert "| **full task: chain of the CFRS runs** (CL0) | pooled | none |" in md
    student = "| **end to end: RGB-D student of the obstacle-set reach** (CE1) | pooled "
    aids = "| counterfactual_boxes distilled obstacle_aux teacher_cfrs_pg_all |"
    assert student + aids + " 100.0 % (2/2)" in md
    # the paper's end-to-end row sits beneath the student's, its baseline row beneath ours
    lines = md.splitlines()
    at = next(i for i, x in enumerate(lines) if x.startswith(student))
    assert lines[at + 1].startswith("| the paper's end-to-end row (paper cell) |")
    # drops 3 -> 7 on the reach: the student 2/2 - 1/2, the localized CL1 runs 1/4 - 1/4
    # (seed 0's 1/2 and seed 1's 0/2 each; the transfer's episodes left out), Newcombe
    assert "- end to end: the RGB-D student (CE1): 50.0 points [-27.3, 90.5]" in md
    assert "- CFRS, localized, on the reach (CL1): 0.0 points [-49.4, 49.4]" in md
    assert "- CFRS, obstacles all, on the reach (CL1): not measured" in md
    assert "Verdict, the student: **undecided**: the two intervals overlap" in md
    assert "- end to end, RL fine-tuned (CE1): not measured" in md
    assert "Verdict, the fine-tuned student: not yet measured" in md
    assert "| – | not yet measured (a seed needs both trials done) |" in md


def test_the_fine_tuning_is_paired_with_its_student_on_the_same_layouts():
    plan = C.clutter_plan("cpu", CONFIGS)
    outcomes = {  # the fine-tuned student solves 3 layouts its student did not, loses 1
        ("student", 0): "ss-cc-ssss",
        ("student_rl", 0): "sss-s-sss-",
        ("student", 1): "ssssssssss",
        ("student_rl", 1): "ssssssssss",
        ("student", 2): "cccccccccc",  # no fine-tuning done for seed 2: not paired
    }
    results = {}
    for (arm, seed), o in outcomes.items():
        t = pick(plan, "CE1", arm, seed)
        results[t.trial_id] = result(t, o)
    rows = {r["seed"]: r for r in CR.fine_tune_pairs(plan, results)}
    assert list(rows) == ["0", "1", "pooled"]
    zero = rows["0"]
    assert (zero["before"]["successes"], zero["after"]["successes"]) == (6, 7)
    assert (zero["success"]["student_only"], zero["success"]["fine_tuned_only"]) == (1, 2)
    assert zero["success"]["p"] == pytest.approx(1.0)  # 2 * P(X <= 1 | 3, 1/2) = 2 * 4/8
    assert (zero["collision"]["student_only"], zero["collision"]["fine_tuned_only"]) == (2, 0)
    assert zero["collision"]["p"] == pytest.approx(0.5)
    assert rows["1"]["success"]["p"] == 1.0 and rows["1"]["success"]["student_only"] == 0
    pooled = rows["pooled"]  # the seeds' episodes side by side, each paired within its seed
    assert (pooled["before"]["episodes"], pooled["after"]["successes"]) == (20, 17)
    assert pooled["success"] == zero["success"]
    md = "\n".join(CR.fine_tune_lines(plan, results))
    assert "| 0 | 60.0 % (6/10) [31.3, 83.2]<br>coll. 20.0 % [5.7, 51.0] | 70.0 % (7/10)" in md
    assert "| 1 / 2 (p = 1) | 2 / 0 (p = 0.5) |" in md
    seven = CR.reach_rows(plan, results)[1]  # the fine-tuned row pools its two seeds
    assert seven["arm"] == C.FINETUNE_ARM and seven["pooled"]["all"]["successes"] == 17


def _row(arm, three, seven):
    return {"arm": arm, "name": arm, "pooled": {"3": three, "7": seven}}


def _rates(k, n):
    return {"successes": k, "episodes": n}


@pytest.mark.parametrize(
    ("student", "baseline", "verdict"),
    [
        ((95, 90), (90, 50), "**holds**"),  # the paper's claim: 5 points against 40
        ((90, 50), (95, 90), "**does not hold**"),
        ((95, 85), (95, 80), "**undecided**"),
    ],
)
def test_the_degradation_verdict_compares_the_drops_intervals(student, baseline, verdict):
    rows = [
        _row(C.STUDENT_ARM, _rates(student[0], 100), _rates(student[1], 100)),
        _row(C.FINETUNE_ARM, _rates(baseline[0], 100), _rates(baseline[1], 100)),
        _row(C.LOCALIZED_ARM, _rates(baseline[0], 100), _rates(baseline[1], 100)),
        {"arm": C.ALL_OBSTACLES_ARM, "name": "all", "pooled": {}},
    ]
    text = "\n".join(CR.degradation_lines(rows))
    assert f"Verdict, the student: {verdict}" in text and "- all: not measured" in text
    assert "Verdict, the fine-tuned student: **undecided**" in text  # the baseline's own drop
    d, lo, hi = CR.degradation(rows[0])
    assert d == pytest.approx((student[0] - student[1]) / 100) and lo < d < hi


def test_the_report_has_every_section_and_names_aids_on_every_trial(synthetic):
    plan, results = synthetic
    failures = {pick(plan, "CL3", "ompl", None).trial_id: "PlanningError: no path"}
    md = CR.to_markdown(
        plan, results, failures, partial={pick(plan, "CL2", "urs_pg").trial_id: 30_000}
    )
    assert "Scale **cpu**. CPU SCALE: the shipped cluttered recipes" in md
    assert "51 planned, 6 done, 1 failed, 44 not run (1 of them partial)." in md
    headings = ("## The recipes", "## Table 6 in the cluttered cell", "## The reward ablation",
                "### Verdict", "## Trials", "## Failed trials")  # fmt: skip
    assert all(heading in md for heading in headings)
    assert (
        "| CL1 CFRS | reach | `cfrs/ClutteredReach-v0` | geodesic | nearest | True | td3 (sbx) "
        in md
    )
    assert (
        "| CL2 CFRS, obstacles all | transfer | `cfrs/ClutteredTransfer-v0` | arm_geodesic | all "
        in md
    )
    trial_rows = [x for x in md.splitlines() if x.startswith("| `")]
    assert len(trial_rows) == 51
    distilled = "distilled teacher_cfrs_pg_all obstacle_aux counterfactual_boxes"
    tuned = f"| asymcritic ftstudent {distilled} |"
    aids = ("| none |", "| n/a (not learned) |", f"| {distilled} |", tuned)
    assert all(any(a in x for a in aids) for x in trial_rows)
    assert sum(f"| {distilled} |" in x for x in trial_rows) == 3
    assert sum(tuned in x and "RGB-D student, RL fine-tuned" in x for x in trial_rows) == 3
    assert "| partial (step 30000 of 250000) |" in md
    assert "`CL3__ompl__-__" in md and "PlanningError: no path" in md
    assert "- **reach**: not judged (an arm has no finished trial yet)." in md


def test_write_report_writes_the_report_its_figures_and_numbers(synthetic, tmp_path):
    plan, results = synthetic
    path = CR.write_report(tmp_path, plan, results, {}, 12.0)
    assert path.read_text().startswith("# `cfrs reproduce --cell cluttered`")
    for name in (*CR.FIGURES, "results.json"):
        assert (tmp_path / name).stat().st_size > 500
    numbers = json.loads((tmp_path / "results.json").read_text())
    assert numbers["cell"] == "cluttered"
    chain = pick(plan, "CL0", "chain")
    assert numbers["trials"][chain.trial_id]["successes"] == 5
    assert not list(tmp_path.glob(".*.tmp"))
