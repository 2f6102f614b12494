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


def distill_plan(storage: Path):
    """The smoke plan's student trial, its teacher trial done (a run with its config)."""
    from cfrs.sweeps import clutter_trials as C
    from cfrs.sweeps.trials import DistillTrial

    (student,) = (t for t in C.clutter_plan("smoke", CONFIGS) if isinstance(t, DistillTrial))
    teacher = runner.trial_folder(storage, student.teacher) / "Reach__cfrs_pg_all__0__then"
    teacher.mkdir(parents=True)
    (teacher / "config.toml").write_text(to_toml(student.teacher.config))
    (teacher.parent / runner.RESULT).write_text("{}")
    return student, teacher


def hand_student(root: Path, student, teacher: Path, done: int | None = None, wrapped=False,
                 **changes) -> Path:  # fmt: skip
    """A `cfrs distill` run of `student`'s config as a user would have run it: resolved
    against its teacher as `cfrs distill` does, its own folder, name, checkpoints and buffer
    capacity, a dataset; `done` DAgger iterations of 30 samples each (`wrapped`: the buffer
    dropped some)."""
    from cfrs.saved_runs.distill_config import resolve

    named = dataclasses.replace(student.config, teacher=str(teacher))
    config = resolve(named, A.read_config(teacher))
    fields = {"out": root, "exp_name": "distill_x_cf", "checkpoint_every": 3,
              "final_eval_episodes": 20, "buffer_size": 5000, **changes}  # fmt: skip
    config = dataclasses.replace(config, **fields)
    run = root / f"ClutteredReach-v0__distill_x_cf__{config.seed}__20261224-000000"
    (run / "dataset").mkdir(parents=True)
    (run / "config.toml").write_text(to_toml(config))
    done = student.config.iterations if done is None else done
    rows = [{"iteration": i + 1, "new_samples": 30, "buffer_size": min(30 * (i + 1),
             20 if wrapped else 10**6)} for i in range(done)]  # fmt: skip
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "dataset" / "iter_000000.npz").write_bytes(b"x" * 1000)
    (run / "student.npz").write_bytes(b"weights")
    return run


def test_a_distilled_student_is_adopted_from_its_own_teacher_and_evaluated(tmp_path, monkeypatch):
    """A `cfrs distill` run becomes the distill trial it distilled (the teacher's run however
    the path is written; out, name, checkpoints, final evaluation and an unwrapped buffer may
    differ), copied without its dataset, then evaluated and never distilled again."""
    monkeypatch.chdir(tmp_path)
    storage = Path("trials")
    student, teacher = distill_plan(storage)
    run = hand_student(Path("runs"), student, teacher.absolute())
    (line,), adopted = A.adopt([student], storage, (str(run),))
    assert adopted == {student.trial_id}
    assert line == f"adopted {run.name} as CE1 student seed 0 [{student.trial_id}]"
    folder = runner.trial_folder(storage, student)
    copied = folder / run.name
    assert (copied / "student.npz").read_bytes() == b"weights"
    assert not (copied / "dataset").exists()  # only a resume to more iterations reads it
    record = json.loads((folder / runner.ADOPTED).read_text())
    assert set(record["differs_in"]) == {
        "buffer_size", "checkpoint_every", "exp_name", "final_eval_episodes", "out", "teacher"
    }  # fmt: skip
    outcome = runner.run_trial(student, storage, None, fakes.evaluate, fakes.distill)
    assert outcome["status"] == "done"
    (call,) = [json.loads(x) for x in (folder / "calls.jsonl").read_text().splitlines()]
    assert call["resume"] == str(copied)  # resumed (complete: kept), not distilled afresh
    assert json.loads((folder / runner.RESULT).read_text())["adopted_from"] == str(run)


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"counterfactual_boxes": 2}, "counterfactual_boxes 2 (trial: "),
        ({"learning_rate": 1e-3}, "learning_rate 0.001 (trial: 0.0003)"),
        ({"teacher": "elsewhere/Reach__x"}, "elsewhere/Reach__x' (trial: "),
        ({"wrapped": True}, "buffer_size 5000 (trial: 500)"),  # it dropped samples
        ({"done": 20}, "buffer_size 5000 (trial: 500)"),  # the trial's would drop some
    ],
)
def test_a_student_distilled_differently_is_refused_with_the_difference(tmp_path, changes, named):
    storage = tmp_path / "trials"
    student, teacher = distill_plan(storage)
    changes = dict(changes)
    other_teacher = changes.pop("teacher", None)
    if other_teacher is not None:
        (tmp_path / other_teacher).mkdir(parents=True)
        (tmp_path / other_teacher / "config.toml").write_text(to_toml(student.teacher.config))
    run = hand_student(tmp_path / "runs", student, tmp_path / other_teacher if other_teacher
                       else teacher, **changes)  # fmt: skip
    (line,), adopted = A.adopt([student], storage, (str(run),))
    assert adopted == set()
    assert line.startswith(f"not adopted {run.name}: nearest trial CE1 student differs in ")
    assert named in line
    assert not runner.trial_folder(storage, student).exists()


def test_an_unfinished_student_or_one_whose_teacher_is_not_done_is_not_adopted(tmp_path):
    storage = tmp_path / "trials"
    student, teacher = distill_plan(storage)
    total = student.config.iterations
    half = hand_student(tmp_path / "half", student, teacher, done=total - 1)
    assert A.adopt([student], storage, (str(half),)) == (
        [f"not adopted {half.name}: not finished ({total - 1} of {total} DAgger iterations)"],
        set(),
    )
    run = hand_student(tmp_path / "runs", student, teacher)
    (teacher.parent / runner.RESULT).unlink()  # the teacher trial is not done
    (line,), adopted = A.adopt([student], storage, (str(run),))
    assert adopted == set() and line == (
        f"not adopted {run.name}: no trial of this plan distils cfrs/ClutteredReach-v0 (rgbd) "
        "with seed 0 (once its teacher is done)"
    )
