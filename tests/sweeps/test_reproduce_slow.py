"""`cfrs reproduce --scale smoke` for real (slow, minutes each): the process pool against Ray
trial for trial, and a SIGKILL at a random moment followed by a restart."""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cfrs.sweeps import reproduce as R
from cfrs.sweeps import trial_runner as runner

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"


def train_fn():
    from cfrs.training.train import train  # as the CLI passes it in

    return train


def numbers(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())["trials"]


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    """One smoke sweep on the local process pool: the reference of both tests."""
    out = tmp_path_factory.mktemp("pool")
    started = time.monotonic()
    cfg = R.ReproduceConfig(scale="smoke", out=out, configs=CONFIGS, workers=2)
    assert R.run(cfg, train_fn()) == 0
    return out, time.monotonic() - started


def test_the_report_is_complete(pool_run):
    out, _ = pool_run
    report = (out / "report.md").read_text()
    assert "42 planned, 42 done, 0 failed" in report and "the numbers mean nothing" in report
    for name in ("fig9.png", "table6.png", "fig10_convergence.png", "fig11_collisions.png"):
        assert (out / name).stat().st_size > 10_000
    assert all(v is not None for v in numbers(out).values())


def test_ray_runs_the_same_trials_with_the_same_numbers(pool_run, tmp_path):
    ray = pytest.importorskip("ray")
    out, _ = pool_run
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        cfg = R.ReproduceConfig(scale="smoke", out=tmp_path, configs=CONFIGS, ray="auto")
        assert R.run(cfg, train_fn()) == 0
    finally:
        ray.shutdown()
    assert numbers(tmp_path) == numbers(out)  # trial for trial: outcomes of every episode


def test_a_sigkill_and_a_restart_lose_nothing(pool_run, tmp_path):
    reference, duration = pool_run
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "cfrs.cli", "reproduce", "--scale", "smoke",
           "--out", str(tmp_path), "--configs", str(CONFIGS), "--workers", "2"]  # fmt: skip
    sweep = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(random.Random().uniform(0.2, 0.8) * duration)
    sweep.send_signal(signal.SIGKILL)  # the sweep only: its workers must die with it
    sweep.wait()
    cfg = R.ReproduceConfig(scale="smoke", out=tmp_path, configs=CONFIGS, workers=2)
    trials = R.selected_plan(cfg)
    folders = {t.trial_id: runner.trial_folder(cfg.storage_path(), t) for t in trials}
    time.sleep(3.0)
    for folder in folders.values():  # no orphan still trains (it would hold the lock)
        if folder.exists():
            with runner.trial_lock(folder) as free:
                assert free, folder
    done_before = {i for i, f in folders.items() if (f / runner.RESULT).is_file()}
    results_before = {i: (folders[i] / runner.RESULT).read_bytes() for i in done_before}
    resume_from, run_at_kill = {}, {}
    for i, folder in folders.items():
        run = runner.find_run(folder) if folder.exists() else None
        if i not in done_before and run is not None:
            resume_from[i], run_at_kill[i] = runner.trained_steps(run), run
    assert 0 < len(done_before) < len(trials), "the kill should fall mid-sweep"

    assert subprocess.run(cmd, env=env, capture_output=True).returncode == 0
    after = numbers(tmp_path)
    ref = numbers(reference)
    assert after.keys() == ref.keys() and all(v is not None for v in after.values())
    for i, folder in folders.items():
        attempts = [json.loads(x) for x in (folder / runner.ATTEMPTS).read_text().splitlines()]
        if i in done_before:  # never touched again
            assert (folder / runner.RESULT).read_bytes() == results_before[i]
            assert len(attempts) == 1
        elif i in resume_from:  # resumed in place, exactly where its last checkpoint left it
            assert attempts[-1]["start_step"] == resume_from[i]
            assert runner.find_run(folder) == run_at_kill[i]
        if len(attempts) == 1 or attempts[-1]["start_step"] in (0, after[i]["env_steps"]):
            # trained in one go (or killed outside training): the very same numbers
            assert after[i] == ref[i], folder.name
        else:  # resumed mid-run: new random streams from the checkpoint on (cfrs train)
            assert after[i]["env_steps"] == ref[i]["env_steps"]
    report = (tmp_path / "report.md").read_text()
    assert "42 planned, 42 done, 0 failed" in report


def test_the_cluttered_cell_at_smoke_scale(tmp_path):
    """The cluttered plan for real: twelve tiny runs on the geodesic reward routes, the blind
    route follower and OMPL on each segment, the chain of the CFRS runs on the full task
    (which runs once those three are done), the student and its RL fine-tuning."""
    cfg = R.ReproduceConfig(
        cell="cluttered", scale="smoke", out=tmp_path, configs=CONFIGS, workers=2
    )
    assert R.run(cfg, train_fn()) == 0
    report = (tmp_path / "report.md").read_text()
    assert "21 planned, 21 done, 0 failed" in report and "the numbers mean nothing" in report
    for row in ("CFRS, obstacles all", "full task: chain of the CFRS runs", "OMPL RRT-Connect",
                "end to end: RGB-D student of the obstacle-set reach",
                "end to end, RL fine-tuned: the student trained on by TD3 with CFRS"):  # fmt: skip
        assert f"| **{row}" in report
    assert (
        "### Verdict" in report
        and "| CL2 CFRS | transfer | `cfrs/ClutteredTransfer-v0` |" in report
    )
    trials = R.selected_plan(cfg)
    chain = next(t for t in trials if t.arm == "chain")
    evaluation = json.loads(
        (runner.trial_folder(cfg.storage_path(), chain) / runner.EVAL).read_text()
    )
    assert [r["env_id"] for r in evaluation["trained"]] == [
        "cfrs/ClutteredReach-v0", "cfrs/ClutteredTransfer-v0", "cfrs/ClutteredReturn-v0"
    ]  # fmt: skip
    assert evaluation["episodes"] == 5 and evaluation["records"][0]["seed"] == 10_000_000
    ompl = next(t for t in trials if (t.label, t.arm) == ("CL1", "ompl"))
    evaluation = json.loads(
        (runner.trial_folder(cfg.storage_path(), ompl) / runner.EVAL).read_text()
    )
    assert evaluation["env_id"] == "cfrs/ClutteredReach-v0"
    assert [r["seed"] for r in evaluation["records"]] == [10_000_000 + k for k in range(5)]
    for name in ("clutter_table6.png", "clutter_convergence.png", "clutter_collisions.png"):
        assert (tmp_path / name).stat().st_size > 10_000
