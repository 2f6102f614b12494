"""`cfrs export` / `cfrs replay`: round trips reproduce the recorded TCP path, failed
episodes are refused or marked, bad files give one clear error naming the problem."""

import json

import numpy as np
import pytest

from cfrs.cli import main
from cfrs.deploy import export
from cfrs.deploy import trajectory as tj
from cfrs.deploy.replay import replay
from cfrs.evaluation.evaluate import TRAINED_SEED_BASE
from tests.tiny_runs import tiny_trained_run


def _export(tmp_path, fmt="json", **kwargs):
    config = export.ExportConfig(format=fmt, out=tmp_path / f"t.{fmt}", **kwargs)
    assert export.export_main(config) == 0
    return config.out


@pytest.fixture(scope="module")
def reach_json(tmp_path_factory):
    return _export(tmp_path_factory.mktemp("reach"), "json", policy="scripted", seed=3)


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_round_trip_scripted_reach(tmp_path, fmt):
    path = _export(tmp_path, fmt, policy="scripted", env="reach", seed=3)
    traj = tj.read_trajectory(path)
    assert traj.meta["success"] and traj.meta["cfrs"] and traj.meta["mujoco"]
    assert traj.meta["layout_version"] == tj.LAYOUT_VERSION
    result = replay(traj)
    assert result.success and result.recorded_success and result.collisions == 0
    assert result.max_deviation_m < 1e-3
    assert result.stages_reached == ("reach",)
    # The file keeps every number exactly.
    again = tj.read_trajectory(path)
    assert np.array_equal(traj.data, again.data)


def test_round_trip_ompl_full_task_with_gripper_events(tmp_path):
    path = _export(tmp_path, "csv", policy="ompl", env="full", seed=TRAINED_SEED_BASE + 1)
    traj = tj.read_trajectory(path)
    kinds = [e["kind"] for e in traj.events]
    assert kinds.count("stage_reached") == 3
    order = [k for k in kinds if k != "stage_reached"]
    assert order == ["claw_open", "attach", "claw_close", "release"]
    result = replay(traj)
    assert result.success and result.max_deviation_m < 1e-3
    assert result.stages_reached == ("reach", "transfer", "return")
    assert set(traj.stages) == {"reach", "transfer", "return"}


@pytest.fixture(scope="module")
def tiny_reach_run(tmp_path_factory):
    """A trained reach run, built here (runs/ is not in the repository)."""
    return tiny_trained_run(tmp_path_factory.mktemp("learned"))


def test_round_trip_learned_reach(tmp_path, tiny_reach_run):
    """A trained run exports as one (the file says so) and replays its recorded path; a run
    this short does not reach B, so the export is allowed to have failed."""
    path = _export(
        tmp_path, "json", policy=str(tiny_reach_run), seed=TRAINED_SEED_BASE, allow_failed=True
    )
    traj = tj.read_trajectory(path)
    assert traj.meta["policy"] == "trained run" and traj.meta["run"] == tiny_reach_run.name
    result = replay(traj)
    assert result.max_deviation_m < 1e-3


def test_failed_episode_is_refused_unless_allowed(tmp_path):
    with pytest.raises(tj.ConfigError, match=r"collision.*--allow-failed"):
        _export(tmp_path, "json", policy="straight", seed=1)
    path = _export(tmp_path, "json", policy="straight", seed=1, allow_failed=True)
    doc = json.loads(path.read_text())
    assert doc["meta"]["outcome"] == "collision" and "did not succeed" in doc["note"]
    csv_path = _export(tmp_path, "csv", policy="straight", seed=1, allow_failed=True)
    assert "# NOTE: this episode did not succeed (collision)" in csv_path.read_text()
    result = replay(tj.read_trajectory(path))
    assert not result.success and not result.recorded_success and result.collisions >= 1


def _edit(doc, **changes):
    doc = json.loads(json.dumps(doc))
    for key, value in changes.items():
        target = doc
        *parents, leaf = key.split(".")
        for p in parents:
            target = target[p]
        target[leaf] = value
    return json.dumps(doc)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: "", "not a cfrs-trajectory file"),
        (lambda d: json.dumps(d)[:200], "corrupt JSON"),
        (lambda d: _edit(d, format="other"), "format 'other'"),
        (lambda d: _edit(d, version=9), "format version 9"),
        (lambda d: _edit(d, columns=d["columns"][1:]), "column 't' is missing"),
        (
            lambda d: _edit(d, columns=[c.replace("[rad]", "[deg]") for c in d["columns"]]),
            r"column 'q_shoulder_pan' is in \[deg\], expected \[rad\]",
        ),
        (lambda d: _edit(d, rows=[r[:-2] for r in d["rows"]]), "row 0 has"),
        (lambda d: _edit(d, **{"layout.spool_xy": [5.0, 5.0]}), "layout cannot be rebuilt"),
        (lambda d: _edit(d, **{"layout.obstacles": [[0, 0, 0]] * 11}), "11 obstacles"),
        (lambda d: _edit(d, **{"meta.cell": "0" * 16}), "different dimensions"),
    ],
)
def test_bad_files_name_the_problem(reach_json, tmp_path, change, message):
    doc = json.loads(reach_json.read_text())
    bad = tmp_path / "bad.json"
    bad.write_text(change(doc))
    with pytest.raises(tj.TrajectoryError, match=message):
        tj.read_trajectory(bad)


def test_replay_command(reach_json, tmp_path, capsys):
    assert main(["replay", str(reach_json)]) == 0
    out = capsys.readouterr().out
    assert "replay succeeds (recorded: success)" in out and "deviation max 0.000 mm" in out
    assert main(["replay", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"cfrs: error: {tmp_path / 'missing.json'}: no such trajectory file"]
    script = tmp_path / "p.urscript"
    assert main(["export", "--seed", "3", "--format", "urscript", "--out", str(script)]) == 0
    capsys.readouterr()
    assert main(["replay", "--file", str(script)]) == 2
    assert "URScript" in capsys.readouterr().err
