"""A distill trial of `cfrs reproduce --cell cluttered` for real: the real `cfrs distill` of
a tiny obstacle-set teacher run into a tiny RGB-D student, its held-out evaluation, and a
rerun after a kill that keeps the student instead of distilling it again."""

import json
import shutil

import pytest

from cfrs.saved_runs.distill_config import read_distill_config
from cfrs.saved_runs.folder import read_jsonl
from cfrs.saved_runs.train_config import read_run_config
from cfrs.sweeps import clutter_trials as C
from cfrs.sweeps import trial_runner as runner
from cfrs.sweeps.trials import DistillTrial, FineTuneTrial
from tests.sweeps.test_clutter_trials import CONFIGS
from tests.tiny_runs import tiny_trained_run


@pytest.fixture(scope="module")
def student_and_storage(tmp_path_factory):
    storage = tmp_path_factory.mktemp("trials")
    (student,) = (t for t in C.clutter_plan("smoke", CONFIGS) if isinstance(t, DistillTrial))
    teacher = runner.trial_folder(storage, student.teacher)
    teacher.mkdir(parents=True)
    tiny_trained_run(teacher, env_id="cfrs/ClutteredReach-v0", obstacles="all")
    return student, storage


def test_a_student_waits_for_its_teacher_then_distils_its_run(student_and_storage):
    student, storage = student_and_storage
    outcome = runner.run_trial(student, storage, train_fn=None)
    assert outcome["status"] == "failed"  # the teacher trial is not done yet
    reason = f"RuntimeError: its teacher {student.teacher.folder_name} is not done"
    assert outcome["reason"] == reason
    teacher_folder = runner.trial_folder(storage, student.teacher)
    (teacher_folder / runner.RESULT).write_text("{}")  # done

    assert runner.run_trial(student, storage, train_fn=None)["status"] == "done"
    folder = runner.trial_folder(storage, student)
    run = runner.find_run(folder)
    assert run.name.startswith("ClutteredReach-v0__student__0__")
    config = read_distill_config(run)
    assert config.teacher == str(runner.find_run(teacher_folder)) and config.iterations == 1
    assert (run / "student.npz").is_file() and len(read_jsonl(run / "metrics.jsonl")) == 1
    evaluation = json.loads((folder / runner.EVAL).read_text())
    assert evaluation["episodes"] == 5 and evaluation["trained"][0]["algorithm"] == "dagger"
    assert [r["seed"] for r in evaluation["records"]] == [10_000_000 + k for k in range(5)]
    assert [r["n_obstacles"] for r in evaluation["records"]] == [3, 4, 5, 6, 7]
    result = json.loads((folder / runner.RESULT).read_text())
    assert result["learning_aids"] == [
        "distilled", "teacher_cfrs_pg_all", "obstacle_aux", "counterfactual_boxes"
    ]  # fmt: skip
    assert result["training"]["env_steps"] == read_jsonl(run / "metrics.jsonl")[0]["env_steps"]
    assert result["evaluation"]["episodes"] == 5 and result["teacher"] == teacher_folder.name

    # killed after the student was written, before result.json: the rerun keeps the student
    weights = (run / "student.npz").read_bytes()
    (folder / runner.RESULT).unlink()
    assert runner.run_trial(student, storage, train_fn=None)["status"] == "done"
    assert runner.find_run(folder) == run and (run / "student.npz").read_bytes() == weights
    assert len(read_jsonl(run / "metrics.jsonl")) == 1
    assert [a["start_step"] for a in read_jsonl(folder / runner.ATTEMPTS)] == [0, 0, 1]


def test_a_local_sweep_names_the_teacher_relative_to_its_folder(tmp_path, monkeypatch):
    """Run from the repository root (as the developers' sweep is), the student's config and
    every record made from it name the teacher by a relative path, no machine path."""
    from tests.sweeps import reproduce_fakes as fakes

    (student,) = (t for t in C.clutter_plan("smoke", CONFIGS) if isinstance(t, DistillTrial))
    monkeypatch.chdir(tmp_path)
    storage = (tmp_path / "sweep" / "trials").absolute()  # as ReproduceConfig.storage_path
    teacher = runner.trial_folder(storage, student.teacher) / "Reach__cfrs_pg_all__0__now"
    teacher.mkdir(parents=True)
    (teacher / "config.toml").write_text("")
    (teacher.parent / runner.RESULT).write_text("{}")
    outcome = runner.run_trial(student, storage, None, fakes.evaluate, fakes.distill)
    assert outcome["status"] == "done"
    (call,) = [json.loads(x) for x in (runner.trial_folder(storage, student) / "calls.jsonl")
               .read_text().splitlines()]  # fmt: skip
    assert call["teacher"] == str(teacher.relative_to(tmp_path)) and not call["teacher"].startswith(
        "/"
    )
    (run,) = runner.trial_folder(storage, student).glob("Fake__*")
    assert read_distill_config(run).out == (runner.trial_folder(storage, student).relative_to(
        tmp_path))  # fmt: skip

    # the teacher's own run, trained by the sweep, names no machine path either
    reach = student.teacher
    (runner.trial_folder(storage, reach) / runner.RESULT).unlink()
    shutil.rmtree(teacher)
    assert runner.run_trial(reach, storage, fakes.train, fakes.evaluate)["status"] == "done"
    trained = runner.find_run(runner.trial_folder(storage, reach))
    assert read_run_config(trained).out == trained.parent.relative_to(tmp_path)


def test_a_student_distilled_by_hand_is_adopted_and_evaluated_not_distilled_again(tmp_path):
    """A `cfrs distill` run of the trial's own config, copied into its folder with an
    adopted.json (as `cfrs.sweeps.adopt` leaves a training run): the sweep resumes it (it is
    complete), evaluates it and names its source."""
    from tests.sweeps import reproduce_fakes as fakes

    (student,) = (t for t in C.clutter_plan("smoke", CONFIGS) if isinstance(t, DistillTrial))
    storage = tmp_path / "trials"
    folder = runner.trial_folder(storage, student)
    run = folder / "Reach__student_oaux__0__then"
    run.mkdir(parents=True)
    (run / "config.toml").write_text("")
    (folder / runner.ADOPTED).write_text(json.dumps({"source": "runs/distill/Reach__x"}))
    outcome = runner.run_trial(student, storage, None, fakes.evaluate, fakes.distill)
    assert outcome["status"] == "done"
    (call,) = [json.loads(x) for x in (folder / "calls.jsonl").read_text().splitlines()]
    assert call["resume"] == str(run)  # resumed (complete: kept), not distilled afresh
    result = json.loads((folder / runner.RESULT).read_text())
    assert result["adopted_from"] == "runs/distill/Reach__x" and result["run"] == run.name


def test_a_fine_tuning_waits_for_its_student_then_trains_it_on_by_rl(student_and_storage):
    """The real `cfrs train` of the smoke fine-tuning: TD3 in the image env from the smoke
    student's run, which the trial's config names only once the student trial is done."""
    from cfrs.agents import read_checkpoint
    from cfrs.training.train import train

    student, storage = student_and_storage
    (tuned,) = (t for t in C.clutter_plan("smoke", CONFIGS) if isinstance(t, FineTuneTrial))
    assert tuned.student == student
    with pytest.raises(RuntimeError, match=f"its student {student.folder_name} is not done"):
        runner.trial_config(tuned, storage / "elsewhere")
    (runner.trial_folder(storage, student.teacher) / runner.RESULT).write_text("{}")
    assert runner.run_trial(student, storage, train_fn=None)["status"] in ("done", "skipped")

    assert runner.run_trial(tuned, storage, train_fn=train)["status"] == "done"
    folder = runner.trial_folder(storage, tuned)
    run = runner.find_run(folder)
    config = read_run_config(run)
    assert config.init_student == str(runner.find_run(runner.trial_folder(storage, student)))
    assert "ftstudent" in run.name and "asymcritic" in run.name
    assert read_checkpoint(run / "model.zip").num_timesteps == 200
    result = json.loads((folder / runner.RESULT).read_text())
    assert result["learning_aids"] == ["asymcritic", "ftstudent", "distilled",
                                       "teacher_cfrs_pg_all", "obstacle_aux",
                                       "counterfactual_boxes"]  # fmt: skip
    assert result["student"] == student.folder_name and result["evaluation"]["episodes"] == 5
    assert [e["seed"] for e in result["episodes"]] == [10_000_000 + k for k in range(5)]
