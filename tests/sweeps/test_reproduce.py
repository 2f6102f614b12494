"""`cfrs reproduce` with stand-in trials (tests/sweeps/reproduce_fakes.py): skipping,
resuming, failures, locks, the dry run and the CLI. The real-training sweeps are slow tests
(test_reproduce_slow.py)."""

import dataclasses
import json
import os
from pathlib import Path

import pytest

from cfrs.cli import main as cli_main
from cfrs.saved_runs.train_config import read_run_config
from cfrs.sweeps import reproduce as R
from cfrs.sweeps import trial_runner as runner
from cfrs.sweeps.trials import EvalTrial, estimate_seconds
from tests.sweeps import reproduce_fakes as fakes

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def config(tmp_path, **kw):
    kw.setdefault("labels", ("BS1", "BS3"))
    kw.setdefault("arms", ("urs", "cfrs"))
    return R.ReproduceConfig(out=tmp_path / "out", configs=CONFIGS, workers=2, **kw)


FAKES = (fakes.train, fakes.evaluate)


def calls(folder: Path) -> list[dict]:
    path = folder / "calls.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def test_a_sweep_trains_each_trial_once_and_a_rerun_skips_them(tmp_path, capsys):
    cfg = config(tmp_path)
    assert R.run(cfg, fakes.train, fakes.evaluate) == 0  # the spawn-context process pool
    trials = R.selected_plan(cfg)
    assert len(trials) == 4
    out = capsys.readouterr().out
    for t in trials:
        folder = runner.trial_folder(cfg.storage_path(), t)
        assert runner.trial_state(folder) == "done"
        assert len(calls(folder)) == 1
        assert calls(folder)[0]["pid"] != os.getpid()  # a worker process trained it
        assert f"queued   {t.label}" in out and t.trial_id in out
    assert out.count("done     ") == 4
    report = (cfg.out / "report.md").read_text()
    for name in ("fig9.png", "table6.png", "fig10_convergence.png", "fig11_collisions.png"):
        assert (cfg.out / name).stat().st_size > 1000
    # the folder's report is the whole plan's; the filter chose what ran
    assert "42 planned, 4 done, 0 failed, 38 not run." in report
    assert len(json.loads((cfg.out / "plan.json").read_text())) == 42

    assert R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2)) == 0
    assert "skipped  4 trials" in capsys.readouterr().out
    assert all(len(calls(runner.trial_folder(cfg.storage_path(), t))) == 1 for t in trials)
    assert (cfg.out / "report.md").read_text().split("Wall time")[0] == report.split("Wall time")[0]


def test_report_only_writes_an_interim_report_and_trains_nothing(tmp_path, capsys):
    assert R.run(config(tmp_path, labels=("BS1",)), fakes.train, fakes.evaluate,
                 R.InProcessBackend(2)) == 0  # fmt: skip
    capsys.readouterr()
    cfg = config(tmp_path, report_only=True)
    assert R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2)) == 0
    out = capsys.readouterr().out
    assert "queued" not in out and "wrote" in out and "2/42 trials done" in out
    counts = {t.label: len(calls(runner.trial_folder(cfg.storage_path(), t)))
              for t in R.selected_plan(cfg)}  # fmt: skip
    assert counts == {"BS1": 1, "BS3": 0}
    interim = (cfg.out / "report.md").read_text()
    assert "42 planned, 2 done, 0 failed" in interim
    assert "Wall time" not in interim  # a report-only run timed no training


def test_a_failed_trial_is_reported_and_stops_no_other(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(fakes.FAIL_LABEL_ENV, "BS3")  # inherited by the spawned workers
    cfg = config(tmp_path)
    assert R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2)) == 1
    out = capsys.readouterr().out
    assert out.count("failed   BS3") == 2 and "fake divergence" in out
    report = (cfg.out / "report.md").read_text()
    assert "2 done, 2 failed" in report
    assert "## Failed trials" in report and "RuntimeError: fake divergence" in report
    states = {t.label: runner.trial_state(runner.trial_folder(cfg.storage_path(), t))
              for t in R.selected_plan(cfg)}  # fmt: skip
    assert states == {"BS1": "done", "BS3": "failed"}

    monkeypatch.delenv(fakes.FAIL_LABEL_ENV)  # fixed: a rerun retries only the failed ones
    assert R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2)) == 0
    for t in R.selected_plan(cfg):
        folder = runner.trial_folder(cfg.storage_path(), t)
        assert len(calls(folder)) == (2 if t.label == "BS3" else 1)
        assert not (folder / runner.FAILURE).exists()


def test_a_partial_trial_resumes_its_own_run_folder(tmp_path):
    cfg = config(tmp_path, labels=("BS1",), arms=("cfrs",))
    (trial,) = R.selected_plan(cfg)
    folder = runner.trial_folder(cfg.storage_path(), trial)
    folder.mkdir(parents=True)
    run = fakes.train(trial.config.__class__(**{**trial.config.__dict__, "out": folder}))
    (folder / "calls.jsonl").unlink()
    ckpt = run / "checkpoints"
    ckpt.mkdir()
    (ckpt / "step_0000000100.npz").write_bytes(b"")  # killed after its checkpoint at 100
    stale = folder / "Fake__cfrs__0__later"  # killed before writing its config.toml
    stale.mkdir()
    assert runner.run_trial(trial, cfg.storage_path(), fakes.train, fakes.evaluate)["status"] == (
        "done"
    )
    assert calls(folder) == [{"resume": str(run), "pid": calls(folder)[0]["pid"]}]
    attempts = [json.loads(x) for x in (folder / runner.ATTEMPTS).read_text().splitlines()]
    assert [a["start_step"] for a in attempts] == [100]
    assert not stale.exists()
    assert runner.run_trial(trial, cfg.storage_path(), fakes.train, fakes.evaluate) == {
        "trial_id": trial.trial_id, "status": "skipped", "reason": ""
    }  # fmt: skip


def test_an_interim_report_says_how_far_a_partial_trial_got(tmp_path):
    cfg = config(tmp_path, labels=("BS1",), report_only=True)
    urs, cfrs = R.selected_plan(cfg)
    folder = runner.trial_folder(cfg.storage_path(), cfrs)
    folder.mkdir(parents=True)
    run = fakes.train(cfrs.config.__class__(**{**cfrs.config.__dict__, "out": folder}))
    (run / "checkpoints").mkdir()
    for step in (5000, 15000):  # the newest checkpoint is where a restart resumes
        (run / "checkpoints" / f"step_{step:010d}.npz").write_bytes(b"")
    assert R.partial_steps([urs, cfrs], cfg.storage_path()) == {cfrs.trial_id: 15000}
    assert R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2)) == 0
    report = (cfg.out / "report.md").read_text()
    assert "42 planned, 0 done, 0 failed, 42 not run (1 of them partial)." in report
    row = next(x for x in report.splitlines() if x.startswith(f"| `{cfrs.trial_id}`"))
    assert f"| partial (step 15000 of {cfrs.config.total_steps}) |" in row
    row = next(x for x in report.splitlines() if x.startswith(f"| `{urs.trial_id}`"))
    assert "| not run |" in row


def test_a_locked_trial_is_left_to_its_holder(tmp_path):
    cfg = config(tmp_path, labels=("BS1",), arms=("cfrs",))
    (trial,) = R.selected_plan(cfg)
    folder = runner.trial_folder(cfg.storage_path(), trial)
    with runner.trial_lock(folder) as held:
        assert held
        outcome = runner.run_trial(trial, cfg.storage_path(), fakes.train, fakes.evaluate)
    assert outcome["status"] == "busy" and calls(folder) == []
    assert runner.run_trial(trial, cfg.storage_path(), fakes.train, fakes.evaluate)["status"] == (
        "done"
    )


def test_dry_run_lists_every_trial_with_state_and_estimate(tmp_path, capsys):
    cfg = config(tmp_path)
    R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2))
    capsys.readouterr()
    rc = cli_main(["reproduce", "--scale", "cpu", "--dry-run", "--workers", "2",
                   "--configs", str(CONFIGS), "--out", str(cfg.out)])  # fmt: skip
    lines = capsys.readouterr().out.splitlines()
    assert rc == 0 and len(lines) == 62 + 1
    assert all(" est. " in line for line in lines[:-1])
    assert lines[-1].startswith("62 trials, 62 to run:") and "on 2 workers" in lines[-1]
    assert not (
        cfg.out
        / "trials"
        / R.selected_plan(R.ReproduceConfig(scale="cpu", configs=CONFIGS))[0].folder_name
    ).exists()  # fmt: skip  (nothing ran)
    smoke = R.dry_run_lines(R.selected_plan(cfg), cfg.storage_path(), 2)
    assert all(" done " in line and "est. 0 s" in line for line in smoke[:-1])
    assert smoke[-1].startswith("4 trials, 0 to run")


def test_a_changed_config_makes_a_new_trial_beside_the_old(tmp_path):
    cfg = config(tmp_path, labels=("BS1",), arms=("cfrs",))
    R.run(cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2))
    (old,) = R.selected_plan(cfg)
    old_result = (runner.trial_folder(cfg.storage_path(), old) / runner.RESULT).read_bytes()
    configs = tmp_path / "configs"
    import shutil

    shutil.copytree(CONFIGS, configs)
    path = configs / "cfrs_reach.toml"
    path.write_text(path.read_text().replace("learning_rate = 0.0003", "learning_rate = 0.0005"))
    new_cfg = R.ReproduceConfig(**{**cfg.__dict__, "configs": configs})
    R.run(new_cfg, fakes.train, fakes.evaluate, R.InProcessBackend(2))
    (new,) = R.selected_plan(new_cfg)
    assert new.trial_id != old.trial_id
    assert (runner.trial_folder(cfg.storage_path(), old) / runner.RESULT).read_bytes() == (
        old_result
    )
    assert runner.trial_state(runner.trial_folder(cfg.storage_path(), new)) == "done"


def test_bool_flags_alone_mean_true_and_bad_values_are_refused(capsys):
    from cfrs.cli import make_parser

    args = make_parser().parse_args(["reproduce", "--dry-run"])
    assert args.dry_run == "true"
    assert cli_main(["reproduce", "--scale", "huge"]) == 2
    assert "'huge' is not one of smoke, cpu, paper" in capsys.readouterr().err
    assert cli_main(["reproduce", "--storage", "s3://bucket/trials", "--dry-run"]) == 2
    assert "object stores are not supported" in capsys.readouterr().err


def test_the_cluttered_cell_end_to_end_its_chain_after_its_runs(tmp_path):
    cfg = R.ReproduceConfig(cell="cluttered", out=tmp_path / "out", configs=CONFIGS, workers=2)
    assert R.run(cfg, *FAKES, R.InProcessBackend(2), fakes.distill) == 0
    trials = R.selected_plan(cfg)
    storage = cfg.storage_path()
    assert len(trials) == 21
    for t in trials:
        folder = runner.trial_folder(storage, t)
        assert runner.trial_state(folder) == "done"
        assert len(calls(folder)) == (0 if isinstance(t, EvalTrial) else 1)  # evaluated only
    chain = next(t for t in trials if t.arm == "chain")
    runs = [runner.find_run(runner.trial_folder(storage, d)) for d in chain.depends]
    assert [r.name.split("__")[1] for r in runs] == ["cfrs_pg"] * 3
    folder = runner.trial_folder(storage, chain)
    assert json.loads((folder / runner.EVAL).read_text())["policy"] == "chain:" + ",".join(
        map(str, runs)
    )
    result = json.loads((folder / runner.RESULT).read_text())
    assert result["run"] == "chain:" + ",".join(r.name for r in runs)  # names, not machine paths
    assert result["training"]["env_steps"] is None and result["learning_aids"] == []
    route = next(t for t in trials if (t.label, t.arm) == ("CL2", "route"))
    assert json.loads((runner.trial_folder(storage, route) / runner.EVAL).read_text())[
        "policy"
    ] == "route"  # fmt: skip
    # the student, once its teacher was done, distilled that run and was evaluated
    student = next(t for t in trials if t.arm == "student")
    folder = runner.trial_folder(storage, student)
    teacher = runner.find_run(runner.trial_folder(storage, student.teacher))
    assert [c["teacher"] for c in calls(folder)] == [str(teacher)]
    assert teacher.name.split("__")[1] == "cfrs_pg_all"
    result = json.loads((folder / runner.RESULT).read_text())
    assert result["learning_aids"] == [
        "distilled", "teacher_cfrs_pg_all", "obstacle_aux", "counterfactual_boxes"
    ]  # fmt: skip
    assert result["training"]["seconds"] == 4.0 and result["training"]["env_steps"] == 40
    assert result["dagger_validation"][0]["success_rate"] == 0.9
    assert json.loads((folder / runner.EVAL).read_text())["policy"] == str(runner.find_run(folder))
    # the fine-tuning, once the student was done, trained from that student's run
    tuned = next(t for t in trials if t.arm == "student_rl")
    (run,) = runner.trial_folder(storage, tuned).glob("Fake__*")
    assert read_run_config(run).init_student == str(runner.find_run(folder))
    report = (cfg.out / "report.md").read_text()
    assert "21 planned, 21 done, 0 failed" in report and "the numbers mean nothing" in report
    for row in ("CFRS, obstacles all", "CFRS, localized (the paper's BS row)",
                "end to end: RGB-D student of the obstacle-set reach",
                "end to end, RL fine-tuned: the student trained on by TD3 with CFRS",
                "full task: chain of the CFRS runs", "blind route follower (floor)",
                "OMPL RRT-Connect (ceiling)"):  # fmt: skip
        assert f"| **{row}** (" in report
    assert "## The reward ablation: URS, UFRS, CFRS (each with phase goals)" in report
    # the fakes validate CFRS at 90 % from step 100, UFRS from 200, URS never
    assert report.count("(CFRS / UFRS / URS: seed 0 100 / 200 / never): per seed the ordering "
                        "**holds** on every seed (1 of 1)") == 3  # fmt: skip
    for name in ("clutter_table6.png", "clutter_convergence.png", "clutter_collisions.png"):
        assert (cfg.out / name).stat().st_size > 1000


def test_a_chain_whose_run_failed_fails_with_the_reason_then_runs_once_mended(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setenv(fakes.FAIL_LABEL_ENV, "CL2")  # every transfer run diverges
    cfg = R.ReproduceConfig(cell="cluttered", out=tmp_path / "out", configs=CONFIGS, workers=2)
    assert R.run(cfg, *FAKES, R.InProcessBackend(2), fakes.distill) == 1
    out = capsys.readouterr().out
    trials = R.selected_plan(cfg)
    chain = next(t for t in trials if t.arm == "chain")
    reason = f"its run {chain.depends[1].folder_name} failed"
    assert f"failed   CL0  chain   seed 0 [{chain.trial_id}]  {reason}" in out
    states = {(t.label, t.arm): runner.trial_state(runner.trial_folder(cfg.storage_path(), t))
              for t in trials}  # fmt: skip
    assert {k for k, v in states.items() if v == "failed"} == {
        ("CL2", arm) for arm in ("urs_pg", "ufrs_pg", "cfrs_pg", "cfrs_pg_all")
    } | {("CL0", "chain")}  # the transfer's route follower and OMPL train nothing: done
    report = (cfg.out / "report.md").read_text()
    assert "16 done, 5 failed" in report and f"- `{chain.folder_name}`: {reason}" in report

    monkeypatch.delenv(fakes.FAIL_LABEL_ENV)
    assert R.run(cfg, *FAKES, R.InProcessBackend(2), fakes.distill) == 0
    assert "21 planned, 21 done, 0 failed" in (cfg.out / "report.md").read_text()
    reach = chain.depends[0]
    assert len(calls(runner.trial_folder(cfg.storage_path(), reach))) == 1  # not trained again


def test_the_cluttered_dry_run_and_a_bad_cell(tmp_path, capsys):
    args = ["--cell", "cluttered", "--scale", "cpu", "--dry-run", "--workers", "2"]
    rc = cli_main(["reproduce", *args, "--configs", str(CONFIGS), "--out", str(tmp_path)])
    lines = capsys.readouterr().out.splitlines()
    assert rc == 0 and len(lines) == 51 + 1
    assert "CL0  chain   seed 2 [" in lines[-2] and " 1000 eval episodes  new " in lines[-2]
    assert lines[-1].startswith("51 trials, 51 to run:") and "on 2 workers" in lines[-1]
    assert not (tmp_path / "trials").exists()
    assert cli_main(["reproduce", "--cell", "garden", "--dry-run"]) == 2
    assert "--cell: 'garden' is not one of paper, cluttered" in capsys.readouterr().err


def test_a_trial_waits_for_those_it_depends_on(tmp_path):
    cfg = R.ReproduceConfig(cell="cluttered", out=tmp_path / "out", configs=CONFIGS)
    chain = next(t for t in R.selected_plan(cfg) if t.arm == "chain")
    storage, runs = cfg.storage_path(), {d.trial_id for d in chain.depends}
    assert R.dependencies(chain, {}, runs, storage) == "waiting"
    reach, transfer, _ = chain.depends
    finished = {reach.trial_id: "done", transfer.trial_id: "failed"}
    assert (
        R.dependencies(chain, finished, runs, storage) == f"its run {transfer.folder_name} failed"
    )
    assert R.dependencies(chain, {}, set(), storage) == (
        f"its run {reach.folder_name} is not done and not in this plan"
    )
    for d in chain.depends:  # done by an earlier sweep, outside this one's plan
        folder = runner.trial_folder(storage, d)
        folder.mkdir(parents=True)
        (folder / runner.RESULT).write_text("{}")
    assert R.dependencies(chain, {}, set(), storage) == "ready"


def test_a_done_run_that_this_machine_lacks_is_trained_again_for_those_that_need_it(
    tmp_path, capsys
):
    """A sweep spread over machines: the reach's numbers came from another (its result.json,
    no run folder here). The student that needs its model makes the sweep train it again and
    re-evaluate it, the earlier numbers kept beside the new; a reach nothing needs stays."""
    cfg = R.ReproduceConfig(
        cell="cluttered", out=tmp_path / "out", configs=CONFIGS, workers=1, labels=("CE1",)
    )
    storage = cfg.storage_path()
    student = next(t for t in R.selected_plan(cfg) if t.label == "CE1")
    teacher = runner.trial_folder(storage, student.teacher)
    earlier = {"evaluation": {"episodes": 5, "successes": 4, "collisions": 1}, "run": "gone"}
    teacher.mkdir(parents=True)
    (teacher / runner.RESULT).write_text(json.dumps(earlier))
    assert runner.run_missing(teacher)
    assert R.runs_to_restore(R.selected_plan(cfg), storage) == {
        student.teacher.trial_id: [student.folder_name]
    }
    R.run(dataclasses.replace(cfg, dry_run=True), *FAKES)
    (line,) = [x for x in capsys.readouterr().out.splitlines() if student.teacher.trial_id in x]
    assert "done, run to restore" in line and "est. 0 s" not in line

    assert R.run(cfg, *FAKES, R.InProcessBackend(1), fakes.distill) == 0
    out = capsys.readouterr().out
    assert f"restore  CL1  cfrs_pg_all seed 0 [{student.teacher.trial_id}]" in out
    assert len(calls(teacher)) == 1 and not (teacher / runner.RESTORE).exists()
    result = json.loads((teacher / runner.RESULT).read_text())
    assert result["run"] == runner.find_run(teacher).name != "gone"
    assert result["restored"]["earlier"] == {"episodes": 5, "successes": 4, "collisions": 1}
    assert result["restored"]["needed_by"] == [student.folder_name]
    student_folder = runner.trial_folder(storage, student)
    assert runner.trial_state(student_folder) == "done"
    assert [c["teacher"] for c in calls(student_folder)] == [str(runner.find_run(teacher))]
    report = (cfg.out / "report.md").read_text()
    (row,) = [x for x in report.splitlines() if x.startswith(f"| `{student.teacher.trial_id}`")]
    assert "| done (trained again here; the earlier run held 4/5) |" in row

    # nothing left to run needs it: a later sweep restores nothing, trains nothing
    assert R.runs_to_restore(R.selected_plan(cfg), storage) == {}
    assert R.run(cfg, *FAKES, R.InProcessBackend(1), fakes.distill) == 0
    assert len(calls(teacher)) == 1 and "restore  " not in capsys.readouterr().out


def test_a_seed_filter_picks_a_student_and_its_teacher_and_keeps_the_seedless_trials(tmp_path):
    cfg = R.ReproduceConfig(cell="cluttered", scale="cpu", out=tmp_path, configs=CONFIGS)
    picked = R.selected_plan(dataclasses.replace(cfg, labels=("CE1",), seeds=(1,)))
    assert [(t.label, t.arm, t.seed) for t in picked] == [
        ("CL1", "cfrs_pg_all", 1), ("CE1", "student", 1), ("CE1", "student_rl", 1)]  # fmt: skip
    reach = R.selected_plan(dataclasses.replace(cfg, labels=("CL1",), seeds=(0, 2)))
    assert {t.seed for t in reach} == {0, 2, None} and len(reach) == 2 * 4 + 2
    try:
        R.ReproduceConfig(cell="cluttered", seeds=(-1,))
    except R.ConfigError as exc:
        assert str(exc) == "seeds: must be >= 0, got [-1]"
    else:
        raise AssertionError("a negative seed was accepted")


def test_progress_says_evaluating_of_a_complete_run_before_any_progress_file(tmp_path):
    """An adopted (or killed-after-training) run starts its attempt at its last step and
    writes no progress.json: the line says it is evaluating, not "step 0 starting"."""
    import io

    cfg = R.ReproduceConfig(cell="cluttered", scale="cpu", out=tmp_path, configs=CONFIGS)
    tuned = next(t for t in R.selected_plan(cfg) if t.arm == "student_rl")
    folder = runner.trial_folder(tmp_path, tuned)
    folder.mkdir(parents=True)
    stream = io.StringIO()
    progress = R.Progress([tuned], tmp_path, workers=1, stream=stream)
    record = {"start_step": tuned.total_steps, "time": progress.since + 1}
    (folder / runner.ATTEMPTS).write_text(json.dumps(record) + "\n")
    assert progress.is_running(tuned.trial_id)
    progress.report([tuned.trial_id], [])
    line = stream.getvalue().splitlines()[0]
    assert line.startswith("running  CE1  student_rl seed 0 [") and "  evaluating  ETA " in line
    record["start_step"] = 4000  # resumed from a checkpoint: its step, until progress.json
    (folder / runner.ATTEMPTS).write_text(json.dumps(record) + "\n")
    progress.report([tuned.trial_id], [])
    assert "step 4000/10000  starting" in stream.getvalue().splitlines()[2]


def test_a_queued_trial_is_estimated_from_how_far_its_run_got(tmp_path):
    """An adopted student (every DAgger iteration in its run) is estimated at its evaluation
    alone, a half-distilled one at the iterations left, a new one whole."""
    cfg = R.ReproduceConfig(cell="cluttered", scale="cpu", out=tmp_path, configs=CONFIGS)
    student = next(t for t in R.selected_plan(cfg) if t.arm == "student")
    progress = R.Progress([student], tmp_path, workers=1, stream=None)
    whole = estimate_seconds(student)
    assert progress.left(student.trial_id) == whole
    run = runner.trial_folder(tmp_path, student) / "ClutteredReach-v0__student__0__then"
    run.mkdir(parents=True)
    (run / "config.toml").write_text("")
    for done in (10, student.config.iterations):
        rows = [{"iteration": i + 1} for i in range(done)]
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        assert progress.left(student.trial_id) == estimate_seconds(student, done) < whole
    assert progress.left(student.trial_id) == pytest.approx(8 + 1000 * 0.7)  # its evaluation
