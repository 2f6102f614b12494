"""`cfrs reproduce --adopt`: finished runs trained by hand become trials when, and only when,
they trained what the trial would; an adopted trial is evaluated, never trained again."""

import dataclasses
import json
from pathlib import Path

import pytest

from cfrs.configuration import ConfigError, to_toml
from cfrs.sweeps import adopt as A
from cfrs.sweeps import reproduce as R
from cfrs.sweeps import trial_runner as runner
from tests.evaluation.test_protocol import write_model_zip
from tests.sweeps import reproduce_fakes as fakes

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def plan_config(tmp_path, **kw):
    return R.ReproduceConfig(
        out=tmp_path / "out", configs=CONFIGS, labels=("BS1",), arms=("urs", "cfrs_pg"), **kw
    )


def hand_run(root: Path, trial, steps: int | None = None, **changes) -> Path:
    """A finished `cfrs train` run of `trial`'s config as a user would have trained it: its
    own folder, a final evaluation, other checkpoint and buffer sizes, a replay file."""
    fields = {
        "out": root,
        "final_eval_episodes": 50,
        "checkpoint_every": 5000,
        "buffer_size": 1_000_000,
        "exp_name": trial.arm,
        **changes,
    }
    config = dataclasses.replace(trial.config, **fields)
    run = root / f"TextileReach-v0__{trial.arm}__{trial.seed}__20261217-000000"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.toml").write_text(to_toml(config))
    (run / "metrics.jsonl").write_text(
        json.dumps({"step": 10, "return": 1.0, "success": True, "collision": False}) + "\n"
    )
    (run / "checkpoints" / "replay_0000000200.npz").write_bytes(b"x" * 1000)
    write_model_zip(run / "model.zip", steps or trial.config.total_steps, 12.0)
    return run


def test_a_matching_finished_run_is_adopted_evaluated_and_never_trained(tmp_path, capsys):
    cfg = plan_config(tmp_path, adopt=(str(tmp_path / "hand" / "*"),))
    urs, cfrs_pg = R.selected_plan(cfg)
    run = hand_run(tmp_path / "hand", urs)
    assert A.learning_differences(urs, A.read_config(run)) == {}
    assert "reward" in A.learning_differences(cfrs_pg, A.read_config(run))

    assert R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(1)) == 0
    out = capsys.readouterr().out
    assert f"adopted {run.name} as BS1 urs seed 0 [{urs.trial_id}]" in out
    folder = runner.trial_folder(cfg.storage_path(), urs)
    copied = folder / run.name
    assert (copied / "model.zip").read_bytes() == (run / "model.zip").read_bytes()
    assert not (copied / "checkpoints" / "replay_0000000200.npz").exists()  # a resume's only
    assert not (folder / "calls.jsonl").exists()  # evaluated, not trained
    result = json.loads((folder / runner.RESULT).read_text())
    assert result["adopted_from"] == str(run) and result["run"] == run.name
    record = json.loads((folder / runner.ADOPTED).read_text())
    assert set(record["differs_in"]) == {
        "buffer_size", "checkpoint_every", "final_eval_episodes", "out"
    }  # fmt: skip
    report = (cfg.out / "report.md").read_text()
    assert f"`{urs.trial_id}` | BS1 | URS | 0 | smoke | none | done (adopted) |" in report
    assert f"`{cfrs_pg.trial_id}` | BS1 | CFRS + phase goals | 0 | smoke | none | done |" in report
    other = runner.trial_folder(cfg.storage_path(), cfrs_pg)
    assert len((other / "calls.jsonl").read_text().splitlines()) == 1  # trained as usual

    assert A.adopt(R.selected_plan(cfg), cfg.storage_path(), cfg.adopt) == (
        [f"not adopted {run.name}: BS1 urs seed 0 [{urs.trial_id}] has a run already"],
        set(),
    )


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"learning_rate": 1e-3}, "learning_rate 0.001 (trial: 0.0003)"),
        ({"buffer_size": 150}, "buffer_size 150"),  # it wraps around before the end: not equal
        ({"total_steps": 400}, "total_steps 400"),
    ],
)
def test_a_run_that_learned_differently_is_refused_with_the_difference(tmp_path, changes, named):
    cfg = plan_config(tmp_path)
    urs, _ = R.selected_plan(cfg)
    run = hand_run(tmp_path / "hand", urs, **changes)
    (line,), adopted = A.adopt(R.selected_plan(cfg), cfg.storage_path(), (str(run),))
    assert adopted == set()
    assert line.startswith(f"not adopted {run.name}: nearest trial BS1 urs differs in ")
    assert named in line
    assert not runner.trial_folder(cfg.storage_path(), urs).exists()


def test_unfinished_unmatched_and_dry_run_adopt_nothing(tmp_path):
    cfg = plan_config(tmp_path)
    urs, _ = R.selected_plan(cfg)
    trials, storage = R.selected_plan(cfg), cfg.storage_path()
    half = hand_run(tmp_path / "half", urs, steps=100)
    assert A.adopt(trials, storage, (str(half),)) == (
        [f"not adopted {half.name}: not finished (100 of 200 steps)"],
        set(),
    )
    other_seed = hand_run(tmp_path / "seed", urs, seed=7)
    (line,), _ = A.adopt(trials, storage, (str(other_seed),))
    assert "no trial of this plan trains cfrs/TextileReach-v0 (state) with seed 7" in line
    run = hand_run(tmp_path / "hand", urs)
    assert A.adopt(trials, storage, (str(run),), dry_run=True) == (
        [f"would adopt {run.name} as BS1 urs seed 0 [{urs.trial_id}]"],
        {urs.trial_id},
    )
    assert runner.trial_state(runner.trial_folder(storage, urs)) == "new"
    lines = R.dry_run_lines(trials, storage, 2, frozenset({urs.trial_id}))
    assert "adoptable" in lines[0] and "200 steps" in lines[0] and lines[1].count("new") == 1
    assert lines[-1].startswith("2 trials, 2 to run:")  # the adopted one still evaluates
    with pytest.raises(ConfigError, match=r"adopt: .*names no run folder"):
        A.adopt(trials, storage, (str(tmp_path / "typo*"),))


def test_a_fine_tuning_is_adopted_only_from_its_own_student(tmp_path, monkeypatch):
    """A fine-tuning run matches its trial once the trial's student is done, and only when
    its init_student is that student's run folder (however the path is written)."""
    from cfrs.sweeps import clutter_trials as C
    from cfrs.sweeps.trials import FineTuneTrial

    monkeypatch.chdir(tmp_path)
    plan = C.clutter_plan("smoke", CONFIGS)
    (tuned,) = (t for t in plan if isinstance(t, FineTuneTrial))
    storage = Path("trials")
    student_run = runner.trial_folder(storage, tuned.student) / "Reach__student__0__then"
    student_run.mkdir(parents=True)
    (student_run / "config.toml").write_text("")
    (student_run / "student.npz").write_bytes(b"x")
    other = Path("elsewhere") / "Reach__student__0__other"
    other.mkdir(parents=True)
    (other / "student.npz").write_bytes(b"x")
    ours = hand_run(Path("hand"), tuned, init_student=str(student_run.absolute()))
    theirs = hand_run(Path("hand2"), tuned, init_student=str(other))

    lines, adopted = A.adopt([tuned], storage, (str(ours),), dry_run=True)
    assert adopted == set() and "no trial of this plan trains" in lines[0]  # student not done
    (student_run.parent / runner.RESULT).write_text("{}")
    lines, adopted = A.adopt([tuned], storage, (str(theirs),), dry_run=True)
    assert adopted == set() and "differs in init_student" in lines[0]
    lines, adopted = A.adopt([tuned], storage, (str(ours),))
    assert adopted == {tuned.trial_id} and lines == [
        f"adopted {ours.name} as CE1 student_rl seed 0 [{tuned.trial_id}]"
    ]
