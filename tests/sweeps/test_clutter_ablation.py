"""`cfrs.sweeps.clutter_ablation`: steps to 80 / 95 % validation success, training collisions
per block and the verdict, from hand-made run folders (eval_history.jsonl, metrics.jsonl)
and held-out evaluations whose numbers are worked out by hand below."""

import json
from pathlib import Path

import pytest

from cfrs.sweeps import clutter_ablation as A
from cfrs.sweeps import clutter_trials as C
from cfrs.sweeps import trial_runner as runner

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
K = 1000
NEVER = None
STEPS_80 = {"cfrs_pg": (10 * K, 15 * K, 10 * K), "ufrs_pg": (20 * K, 20 * K, 30 * K),
            "urs_pg": (30 * K, 10 * K, NEVER)}  # fmt: skip
"""Per arm and seed 0-2: the first validation at 80 % (seed 1's URS beats UFRS)."""
STEPS_95 = {"cfrs_pg": (20 * K, 25 * K, NEVER), "ufrs_pg": (30 * K, NEVER, NEVER),
            "urs_pg": (NEVER, NEVER, NEVER)}  # fmt: skip
"""...and at 95 % (seeds 1 and 2 end in ties of two runs that never get there)."""
TRAIN_COLLISIONS = {"cfrs_pg": (10, 10, 10), "ufrs_pg": (20, 20, 20), "urs_pg": (40, 45, 15)}
"""Training episodes (of 100 per run) that collide: the first ones (seed 2's URS beats UFRS)."""
HELD_OUT = {"cfrs_pg": "s" * 10, "ufrs_pg": "s" * 9 + "-", "urs_pg": "s" * 8 + "cc"}
"""Held-out outcomes per run: CFRS and UFRS never collide (a tie), URS twice in 10."""


def validations(steps_80, steps_95, total=40 * K):
    """eval_history.jsonl records every 5k: 0.5 before steps_80, 0.9 from it, 1.0 from
    steps_95; and one dip to 0.3 after the first crossing, which must not count."""
    out = []
    for step in range(5 * K, total + 1, 5 * K):
        rate = 0.5
        if steps_80 is not None and step >= steps_80:
            rate = 0.3 if step == steps_80 + 5 * K else 0.9
        if steps_95 is not None and step >= steps_95:
            rate = 1.0
        out.append({"step": step, "episodes": 20, "successes": round(20 * rate),
                    "success_rate": rate, "collision_rate": 0.0})  # fmt: skip
    return out


def run_folder(root: Path, arm: str, seed: int) -> Path:
    """A run folder: its validations, and 100 training episodes every 400 steps to 40k whose
    first `TRAIN_COLLISIONS` collide."""
    run = root / f"ClutteredReach-v0__{arm}__{seed}__now"
    run.mkdir(parents=True)
    records = validations(STEPS_80[arm][seed], STEPS_95[arm][seed])
    (run / "eval_history.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    collide = TRAIN_COLLISIONS[arm][seed]
    episodes = [{"step": 400 * (i + 1), "return": 0.0, "success": i >= collide,
                 "collision": i < collide} for i in range(100)]  # fmt: skip
    (run / "metrics.jsonl").write_text("".join(json.dumps(e) + "\n" for e in episodes))
    return run


def result(trial, run: Path, outcomes: str) -> dict:
    """result.json of `trial` as `trial_runner` writes it, from the run folder's logs and a
    held-out evaluation with these outcomes ('s' success, 'c' collision, '-' neither)."""
    return {
        **trial.describe(),
        "run": run.name,
        "evaluation": {"episodes": len(outcomes), "successes": outcomes.count("s"),
                       "collisions": outcomes.count("c")},
        "episodes": [{"success": o == "s", "collision": o == "c", "steps": 30, "wall_s": 1.0,
                      "n_obstacles": 3 + k % 5, "seed": 10_000_000 + k}
                     for k, o in enumerate(outcomes)],
        "training": {"seconds": None, "env_steps": trial.total_steps, "note": ""},
        "curve": runner.training_curve(run, trial.total_steps),
        "validation": runner.validation_history(run),
        "attempts": 1,
    }  # fmt: skip


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """The cpu plan with the reach's ablation (3 arms x 3 seeds) done, nothing else."""
    root = tmp_path_factory.mktemp("runs")
    plan = C.clutter_plan("cpu", CONFIGS)
    results = {}
    for t in plan:
        if t.label == "CL1" and t.arm in C.ABLATION_ARMS:
            results[t.trial_id] = result(t, run_folder(root, t.arm, t.seed), HELD_OUT[t.arm])
    return plan, results


def test_steps_to_a_threshold_is_the_first_validation_at_or_above_it():
    records = validations(10 * K, 20 * K)
    assert [r["success_rate"] for r in records[:5]] == [0.5, 0.9, 0.3, 1.0, 1.0]
    assert A.steps_to(records, 0.8) == 10 * K  # not 20k, after the dip at 15k
    assert A.steps_to(records, 0.95) == 20 * K
    assert A.steps_to(records, 0.9) == 10 * K  # at, not only above
    assert A.steps_to(validations(None, None), 0.8) is None


def test_the_ablations_numbers(synthetic):
    plan, results = synthetic
    reach = A.ablation(plan, results)["reach"]
    assert reach["label"] == "CL1" and reach["total_steps"] == 40 * K
    assert A.ablation(plan, results)["transfer"]["arms"] == {}
    for arm, a in reach["arms"].items():
        for seed, s in a["seeds"].items():
            assert s["steps_to"] == {"0.8": STEPS_80[arm][seed], "0.95": STEPS_95[arm][seed]}
            assert s["training_collisions"]["episodes"] == 100
            assert s["training_collisions"]["collisions"] == TRAIN_COLLISIONS[arm][seed]
    urs = reach["arms"]["urs_pg"]
    # blocks of 8k steps hold 20 episodes each: seed 0's 40 collisions fill two, seed 1's 45
    # spill 5 into the third, seed 2's 15 stay in the first
    assert [(b["start"], b["end"]) for b in urs["blocks"]] == [
        (0, 8 * K), (8 * K, 16 * K), (16 * K, 24 * K), (24 * K, 32 * K), (32 * K, 40 * K)
    ]  # fmt: skip
    assert [(b["collisions"], b["episodes"]) for b in urs["blocks"]] == [
        (55, 60), (40, 60), (5, 60), (0, 60), (0, 60)
    ]  # fmt: skip
    assert urs["training_collisions"]["collisions"] == 100
    assert urs["training_collisions"]["rate"] == pytest.approx(1 / 3)
    assert (urs["held_out"]["successes"], urs["held_out"]["collisions"]) == (24, 6)
    assert reach["arms"]["cfrs_pg"]["held_out_collisions"]["rate"] == 0.0


def test_the_verdict_says_which_orderings_hold_on_how_many_seeds(synthetic):
    plan, results = synthetic
    lines, tally = A.verdict(A.ablation(plan, results))
    reach = next(x for x in lines if x.startswith("- **reach**"))
    # 80 %: seed 0 10 < 20 < 30, seed 2 10 < 30 < never hold; seed 1's URS (10k) beats UFRS
    assert (
        "env steps to 80 % validation success (CFRS / UFRS / URS: seed 0 10 k / 20 k / 30 k; "
        "seed 1 15 k / 20 k / 10 k; seed 2 10 k / 30 k / never): per seed the ordering "
        "**holds on 2 of 3 seeds** only (CFRS before UFRS on 3 of 3, UFRS before URS on 2 of 3, "
        "CFRS before URS on 2 of 3)"
    ) in reach
    # 95 %: only seed 0 holds; never against never is a tie, which counts against
    assert (
        "seed 2 never / never / never): per seed the ordering **holds on 1 of 3 seeds** only "
        "(CFRS before UFRS on 2 of 3, UFRS before URS on 1 of 3, CFRS before URS on 2 of 3)"
    ) in reach
    # training collisions 10 %, 20 %, 33 % pooled (30, 60, 100 of 300): Wilson intervals apart
    assert "seed 2 10.0 % / 20.0 % / 15.0 %): per seed the ordering **holds on 2 of 3" in reach
    assert (
        "pooled CFRS 10.0 % [7.1, 13.9], UFRS 20.0 % [15.9, 24.9], URS 33.3 % [28.2, 38.8]" in reach
    )
    assert "the ordering holds, the intervals apart" in reach
    # held out: CFRS and UFRS never collide, a tie on every seed
    assert (
        "held-out collision rate (CFRS / UFRS / URS: seed 0 0.0 % / 0.0 % / 20.0 %; "
        "seed 1 0.0 % / 0.0 % / 20.0 %; seed 2 0.0 % / 0.0 % / 20.0 %): per seed the ordering "
        "**does not hold** on any seed (0 of 3)"
    ) in reach
    assert "- **transfer**: not judged (an arm has no finished trial yet)." in lines
    assert [v for _, _, v in tally] == ["some seeds", "some seeds", "some seeds", "no seed"]
    assert A.summary(tally) == (
        "In all, of the 4 (segment, criterion) pairs judged, the paper's ordering CFRS > UFRS > "
        "URS holds on every seed in 0; on some seeds in 3; on no seed in 1 (reach: held-out "
        "collision rate)."
    )


def test_runs_without_validations_are_not_judged_on_convergence(synthetic):
    plan, results = synthetic
    blind = {i: {**r, "validation": []} for i, r in results.items()}
    lines, tally = A.verdict(A.ablation(plan, blind))
    assert "env steps to 80 % validation success: not judged (no validation history)" in lines[0]
    assert [v for _, _, v in tally][:2] == ["not judged", "not judged"]
