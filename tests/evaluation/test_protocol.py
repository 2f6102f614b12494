"""`cfrs protocol`: BS0 derived the paper's way, Wilson intervals, Table 6 counts, label checks.

Every input is a small synthetic file with known outcomes: no env is made, nothing trains.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from cfrs.cli import main as cli_main
from cfrs.configuration import ConfigError, UsageError, field_docs, to_toml
from cfrs.evaluation import protocol as P
from cfrs.saved_runs.train_config import TrainConfig
from tests.paper import PAPER

REACH, TRANSFER, RETURN, FULL = (
    "cfrs/TextileReach-v0",
    "cfrs/TextileTransfer-v0",
    "cfrs/TextileReturn-v0",
    "cfrs/TextileFull-v0",
)


def outcomes(successes: int, collisions: int, n: int) -> list[tuple[bool, bool]]:
    """n episodes: the first `successes` succeed, the next `collisions` collide."""
    assert successes + collisions <= n
    return [(k < successes, successes <= k < successes + collisions) for k in range(n)]


def write_eval_json(
    path: Path,
    env_id: str,
    episodes: list[tuple[bool, bool]],
    *,
    policy: str = "scripted",
    obs_mode: str = "state",
    n_obstacles: tuple[int, ...] = (3, 4, 5, 6, 7),
    steps: int = 100,
    wall_s: float = 0.5,
    **extra,
) -> Path:
    """A `cfrs eval` result with the given (success, collision) per episode."""
    records = [
        {
            "episode": k,
            "seed": k,
            "n_obstacles": n_obstacles[k % len(n_obstacles)],
            "success": s,
            "collision": c,
            "steps": steps,
            "wall_s": wall_s,
        }
        for k, (s, c) in enumerate(episodes)
    ]
    data = {
        "config": {"env": env_id, "policy": policy, "obs_mode": obs_mode},
        "env_id": env_id,
        "policy": policy,
        "episodes": len(records),
        "records": records,
        **extra,
    }
    path.write_text(json.dumps(data))
    return path


def write_model_zip(path: Path, env_steps: int, train_seconds: float | None) -> None:
    """A model.zip as `cfrs.agents.checkpoints` documents it: an .npz whose ``__state__`` is
    UTF-8 JSON (weights left out: the protocol reads only counters and metadata)."""
    from cfrs.agents.checkpoints import FORMAT

    meta = {} if train_seconds is None else {"train_seconds": train_seconds}
    state = {"format": FORMAT, "num_timesteps": env_steps, "meta": meta}
    blob = np.frombuffer(json.dumps(state).encode("utf-8"), dtype=np.uint8)
    with path.open("wb") as fh:
        np.savez(fh, __state__=blob)


def make_run(
    folder: Path,
    env_id: str,
    obs_mode: str,
    episodes: list[tuple[bool, bool]],
    *,
    train_seconds: float | None = 100.0,
    env_steps: int = 400_000,
    episode_times: tuple[float, ...] = (1000.0, 1050.0),
    n_obstacles: int = 3,
    length: int = 200,
    **config_fields,
) -> Path:
    """A `cfrs train` run folder: config.toml, metrics.jsonl, model.zip and eval.json."""
    folder.mkdir(parents=True)
    config = TrainConfig(env_id=env_id, obs_mode=obs_mode, n_obstacles=n_obstacles, **config_fields)
    (folder / "config.toml").write_text(to_toml(config))
    metrics = [
        {"step": k, "success": False, "collision": False, "time": t}
        for k, t in enumerate(episode_times)
    ]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(m) + "\n" for m in metrics))
    write_model_zip(folder / "model.zip", env_steps, train_seconds)
    records = [
        {"seed": k, "return": 0.0, "length": length, "success": s, "collision": c}
        for k, (s, c) in enumerate(episodes)
    ]
    result = {
        "run": folder.name,
        "env_id": env_id,
        "reward": "cfrs",
        "obs_mode": obs_mode,
        "algorithm": "ddpg",
        "finisher": "none",
        "env_steps": env_steps,
        "records": records,
    }
    (folder / "eval.json").write_text(json.dumps(result))
    return folder


def wilson_by_formula(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_every_config_field_is_documented_and_one_entry_is_needed():
    docs = field_docs(P.ProtocolConfig)
    assert {f.name for f in dataclasses.fields(P.ProtocolConfig)} == set(docs)
    assert set(P.LABELS) == {f.name.upper() for f in dataclasses.fields(P.ProtocolConfig)} - {"OUT"}
    with pytest.raises(ConfigError, match="at least one of --bs1"):
        P.ProtocolConfig()


def test_rates_and_wilson_intervals(tmp_path):
    path = write_eval_json(tmp_path / "bs1.json", REACH, outcomes(8, 1, 10))
    row = P.tabulate(P.ProtocolConfig(bs1=path, out=tmp_path))["entries"]["BS1"]
    assert (row["episodes"], row["successes"], row["collisions"]) == (10, 8, 1)
    assert row["success_rate"] == 0.8 and row["collision_rate"] == 0.1
    # by hand: (0.8 + 0.19207 -/+ 1.96 * 0.16001) / 1.38415
    assert row["success_ci95"] == pytest.approx([0.4902, 0.9433], abs=5e-5)
    assert row["success_ci95"] == pytest.approx(wilson_by_formula(8, 10), abs=1e-12)
    ci = binomtest(1, 10).proportion_ci(confidence_level=0.95, method="wilson")
    assert row["collision_ci95"] == pytest.approx([ci.low, ci.high], abs=1e-12)
    assert row["mean_steps"] == 100 and row["mean_episode_wall_s"] == 0.5
    # a builtin policy has no run folder: no training time or steps, never a made-up one
    assert row["training_time_s"] is None and row["env_steps_trained"] is None
    assert row["obs_mode"] == "state" and row["policy"] == "scripted"


def test_bs0_sums_times_and_averages_rates_of_the_three_segments(tmp_path):
    bs = {
        "bs1": make_run(
            tmp_path / "r1",
            REACH,
            "state",
            outcomes(8, 1, 10),
            train_seconds=100.0,
            env_steps=1000,
            length=50,
        ),
        "bs2": make_run(
            tmp_path / "r2",
            TRANSFER,
            "state",
            outcomes(5, 4, 20),
            train_seconds=200.5,
            env_steps=2000,
            length=70,
        ),
        "bs3": make_run(
            tmp_path / "r3",
            RETURN,
            "state",
            outcomes(4, 0, 4),
            train_seconds=300.0,
            env_steps=3000,
            length=90,
        ),
    }
    result = P.tabulate(P.ProtocolConfig(**bs, out=tmp_path))
    rows, bs0 = result["entries"], result["bs0"]
    assert [rows[k]["training_time_s"] for k in ("BS1", "BS2", "BS3")] == [100.0, 200.5, 300.0]
    assert [rows[k]["env_steps_trained"] for k in ("BS1", "BS2", "BS3")] == [1000, 2000, 3000]
    assert bs0["derived"] and bs0["derived_from"] == ["BS1", "BS2", "BS3"]
    assert bs0["success_rate"] == pytest.approx((0.8 + 0.25 + 1.0) / 3)
    assert bs0["success_rate"] != pytest.approx(17 / 34)  # averaged, not pooled
    assert bs0["collision_rate"] == pytest.approx((0.1 + 0.2 + 0.0) / 3)
    assert bs0["training_time_s"] == 600.5
    assert bs0["env_steps_trained"] == 6000
    assert bs0["mean_steps"] == 50 + 70 + 90
    assert bs0["episodes"] is None and bs0["success_ci95"] is None  # not measured
    assert bs0["mean_episode_wall_s"] is None  # train's eval.json times no episode
    # the run's fixed obstacle count (3) puts every baseline episode in one column
    cells = result["obstacle_table"]["rows"]["baseline"]["cells"]
    assert list(cells) == ["3"]
    assert (cells["3"]["episodes"], cells["3"]["successes"], cells["3"]["success_rate"]) == (
        34,
        17,
        0.5,
    )
    assert cells["3"]["success_ci95"] == pytest.approx(wilson_by_formula(17, 34), abs=1e-12)


def test_bs0_needs_all_three_and_unknown_times_stay_unknown(tmp_path):
    one = write_eval_json(tmp_path / "1.json", REACH, outcomes(1, 0, 2), steps=10, wall_s=1.0)
    two = write_eval_json(tmp_path / "2.json", TRANSFER, outcomes(2, 0, 2), steps=20, wall_s=2.0)
    three = write_eval_json(tmp_path / "3.json", RETURN, outcomes(0, 1, 2), steps=30, wall_s=4.0)
    assert P.tabulate(P.ProtocolConfig(bs1=one, bs2=two, out=tmp_path))["bs0"] is None
    bs0 = P.tabulate(P.ProtocolConfig(bs1=one, bs2=two, bs3=three, out=tmp_path))["bs0"]
    assert bs0["mean_steps"] == 60 and bs0["mean_episode_wall_s"] == 7.0
    assert bs0["success_rate"] == pytest.approx(0.5) and bs0["collision_rate"] == pytest.approx(
        1 / 6
    )
    assert bs0["training_time_s"] is None and bs0["env_steps_trained"] is None


def test_resumed_run_reports_no_training_time(tmp_path):
    # one session cannot hold episodes 500 s apart if it lasted 100 s: model.zip times only
    # the session after the resume
    run = make_run(
        tmp_path / "run",
        REACH,
        "state",
        outcomes(1, 0, 1),
        train_seconds=100.0,
        episode_times=(1000.0, 1500.0),
    )
    row = P.tabulate(P.ProtocolConfig(bs1=run, out=tmp_path))["entries"]["BS1"]
    assert row["training_time_s"] is None and row["env_steps_trained"] == 400_000
    assert "resumed run" in row["training_note"] and "500 s" in row["training_note"]
    old = make_run(tmp_path / "old", REACH, "state", outcomes(1, 0, 1), train_seconds=None)
    row = P.tabulate(P.ProtocolConfig(bs1=old, out=tmp_path))["entries"]["BS1"]
    assert row["training_time_s"] is None and "no training time" in row["training_note"]


def test_eval_json_of_a_trained_run_finds_the_run(tmp_path):
    run = make_run(
        tmp_path / "ete",
        FULL,
        "rgbd",
        outcomes(1, 0, 1),
        train_seconds=42.0,
        env_steps=777,
        episode_times=(1000.0, 1040.0),
    )
    path = write_eval_json(tmp_path / "e.json", FULL, outcomes(3, 1, 5), policy=str(run))
    row = P.tabulate(P.ProtocolConfig(ete0=path, out=tmp_path))["entries"]["ETE0"]
    assert row["episodes"] == 5 and row["successes"] == 3  # the eval JSON's episodes
    assert (row["training_time_s"], row["env_steps_trained"]) == (42.0, 777)
    assert (row["obs_mode"], row["algorithm"]) == ("rgbd", "ddpg")  # from the run's config
    # eval config's obs_mode is ignored for a trained policy: once the run is gone, unknown
    gone = write_eval_json(tmp_path / "g.json", FULL, outcomes(1, 0, 2), policy="moved/run")
    result = P.tabulate(P.ProtocolConfig(ete0=gone, out=tmp_path))
    row = result["entries"]["ETE0"]
    assert row["obs_mode"] is None and row["training_time_s"] is None
    # ... and so are its learning aids: unknown is not "none"
    assert row["learning_aids"] is None
    (line,) = [x for x in P.to_markdown(result).splitlines() if x.startswith("- ETE0:")]
    assert "learning aids unknown (not known to be the paper's method)" in line
    # a result of `cfrs eval` records them (evaluate.training_settings): they are used
    trained = [
        {
            "run": "moved/run",
            "env_id": FULL,
            "algorithm": "td3",
            "reward": "cfrs",
            "obs_mode": "rgbd",
            "finisher": "servo",
            "learning_aids": ["servo"],
        }
    ]
    recorded = write_eval_json(
        tmp_path / "r.json",
        FULL,
        outcomes(1, 0, 2),
        policy="moved/run",
        learning_aids=["servo"],
        finisher="servo",
        trained=trained,
    )
    result = P.tabulate(P.ProtocolConfig(ete0=recorded, out=tmp_path))
    row = result["entries"]["ETE0"]
    assert (row["obs_mode"], row["algorithm"], row["finisher"]) == ("rgbd", "td3", "servo")
    assert row["learning_aids"] == ["servo"]
    (line,) = [x for x in P.to_markdown(result).splitlines() if x.startswith("- ETE0:")]
    assert "learning aids servo (not the paper's method)" in line
    # a built-in policy is named as such, with no word about aids
    builtin = write_eval_json(tmp_path / "b.json", REACH, outcomes(1, 0, 2))
    markdown = P.to_markdown(P.tabulate(P.ProtocolConfig(bs1=builtin, out=tmp_path)))
    (line,) = [x for x in markdown.splitlines() if x.startswith("- BS1:")]
    assert "policy scripted" in line and "learning aids" not in line


def test_obstacle_table_counts(tmp_path):
    # episode k has 3 + k % 5 obstacles; success where k % 5 < 2 over 10 episodes
    wins = [(k % 5 < 2, False) for k in range(10)]
    bs1 = write_eval_json(tmp_path / "b1.json", REACH, wins)
    bs2 = write_eval_json(tmp_path / "b2.json", TRANSFER, outcomes(5, 0, 5))  # all, 3..7 once
    ete1 = write_eval_json(tmp_path / "e1.json", REACH, outcomes(0, 0, 3), obs_mode="rgbd")
    ete0 = write_eval_json(
        tmp_path / "e0.json", FULL, outcomes(2, 0, 2), obs_mode="rgbd", n_obstacles=(4,)
    )
    table = P.tabulate(P.ProtocolConfig(bs1=bs1, bs2=bs2, ete1=ete1, ete0=ete0, out=tmp_path))[
        "obstacle_table"
    ]
    assert table["columns"] == [3, 4, 5, 6, 7] and table["left_out"] == 0
    base = table["rows"]["baseline"]
    assert base["from"] == ["BS1", "BS2"]
    got = {n: (c["successes"], c["episodes"]) for n, c in base["cells"].items()}
    assert got == {"3": (3, 3), "4": (3, 3), "5": (1, 3), "6": (1, 3), "7": (1, 3)}
    ete = table["rows"]["end-to-end"]
    assert ete["from"] == ["ETE0"] and ete["cells"]["4"]["successes"] == 2
    assert set(ete["cells"]) == {"4"}
    # without ETE0 the segments are pooled
    table = P.tabulate(P.ProtocolConfig(ete1=ete1, out=tmp_path))["obstacle_table"]
    assert table["rows"]["end-to-end"]["from"] == ["ETE1"] and "baseline" not in table["rows"]
    assert {n: c["episodes"] for n, c in table["rows"]["end-to-end"]["cells"].items()} == {
        "3": 1,
        "4": 1,
        "5": 1,
    }


def test_label_segment_and_obs_mode_mismatches(tmp_path):
    transfer = write_eval_json(tmp_path / "t.json", TRANSFER, outcomes(1, 0, 1))
    with pytest.raises(ConfigError, match=r"bs1: .*cfrs/TextileTransfer-v0.*BS1 is the reach"):
        P.tabulate(P.ProtocolConfig(bs1=transfer))
    with pytest.raises(ConfigError, match=r"ete0: .*segment transfer.*cfrs/TextileFull-v0"):
        P.tabulate(P.ProtocolConfig(ete0=transfer))
    state_run = make_run(tmp_path / "run", FULL, "state", outcomes(1, 0, 1))
    with pytest.raises(ConfigError, match=r"ete0: .* uses obs_mode state; ETE0 needs rgbd"):
        P.tabulate(P.ProtocolConfig(ete0=state_run))
    rgbd = write_eval_json(tmp_path / "r.json", RETURN, outcomes(1, 0, 1), obs_mode="rgbd")
    with pytest.raises(ConfigError, match=r"bs3: .* uses obs_mode rgbd; BS3 needs state"):
        P.tabulate(P.ProtocolConfig(bs3=rgbd))


def test_missing_and_unreadable_inputs_name_the_path(tmp_path):
    missing = tmp_path / "nowhere.json"
    with pytest.raises(ConfigError, match=re.escape(f"bs2: {missing} does not exist")):
        P.tabulate(P.ProtocolConfig(bs2=missing))
    run = make_run(tmp_path / "run", REACH, "state", outcomes(1, 0, 1))
    (run / "eval.json").unlink()
    with pytest.raises(ConfigError, match=re.escape(f"{run / 'eval.json'} does not exist")):
        P.tabulate(P.ProtocolConfig(bs1=run))
    with pytest.raises(ConfigError, match="not a run folder"):
        P.tabulate(P.ProtocolConfig(bs1=tmp_path))
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(UsageError, match=r"bad\.json is not JSON"):
        P.tabulate(P.ProtocolConfig(bs1=bad))
    empty = write_eval_json(tmp_path / "empty.json", REACH, [])
    with pytest.raises(UsageError, match="holds no episodes"):
        P.tabulate(P.ProtocolConfig(bs1=empty))


def test_reference_numbers_equal_the_paper():
    """protocol.py's copy of the paper's results against the transcription in tests/data."""
    assert P.PAPER_ETE0 == PAPER["ete0"]
    table6 = PAPER["table6"]
    for name in ("baseline", "end-to-end"):
        assert P.PAPER_TABLE6[name] == dict(zip(table6["obstacles"], table6[name], strict=True))


def test_cli_round_trip(tmp_path, capsys):
    paths = {
        "--bs1": write_eval_json(tmp_path / "1.json", REACH, outcomes(8, 1, 10)),
        "--bs2": write_eval_json(tmp_path / "2.json", TRANSFER, outcomes(9, 0, 10)),
        "--bs3": write_eval_json(tmp_path / "3.json", RETURN, outcomes(7, 2, 10)),
        "--ete0": make_run(tmp_path / "run", FULL, "rgbd", outcomes(9, 1, 10), train_seconds=1234),
    }
    out = tmp_path / "out"
    argv = ["protocol", *(str(x) for pair in paths.items() for x in pair), "--out", str(out)]
    assert cli_main(argv) == 0
    printed = capsys.readouterr().out
    markdown = (out / "protocol.md").read_text()
    assert printed.startswith(markdown) and "wrote" in printed
    result = json.loads((out / "protocol.json").read_text())
    assert result["bs0"]["success_rate"] == pytest.approx(0.8)
    assert result["entries"]["ETE0"]["training_time_s"] == 1234
    assert "| BS0 (derived) | full | state | – | 80.0 % | 10.0 % |" in markdown
    assert "| ETE0 | full | rgbd | 10 | 90.0 % [59.6, 98.2] |" in markdown
    ete0 = PAPER["ete0"]  # the paper's numbers from tests/data, not protocol.py's own copy
    assert (
        f"| ETE0 (paper) | full | rgbd | {ete0['episodes']} | {100 * ete0['success_rate']:.1f} % "
        f"| {100 * ete0['collision_rate']:.1f} % |"
    ) in markdown
    assert "| ETE0 (paper) | full | rgbd | 2000 | 90.1 % | 5.7 % |" in markdown
    table6 = PAPER["table6"]
    assert table6["obstacles"] == [3, 4, 5, 6, 7]
    for name in ("baseline", "end-to-end"):
        cells = " | ".join(f"{v:.3f}" for v in table6[name])
        assert f"| {name} (paper) | {cells} |" in markdown
    assert "| end-to-end (ETE0) | 0.900 (9/10) | – | – | – | – |" in markdown
    assert "derived from BS1-BS3" in markdown
    assert not list(out.glob(".*.tmp"))
    assert cli_main(["protocol", "--bs1", str(paths["--bs2"]), "--out", str(out)]) == 2
    assert "bs1:" in capsys.readouterr().err


def test_runs_with_learning_aids_say_so(tmp_path):
    aided = make_run(
        tmp_path / "aided",
        REACH,
        "state",
        outcomes(9, 0, 10),
        algorithm="td3",
        demo_episodes=200,
        finisher="servo",
    )
    pure = make_run(tmp_path / "pure", TRANSFER, "state", outcomes(1, 0, 10))
    result = P.tabulate(P.ProtocolConfig(bs1=aided, bs2=pure, out=tmp_path))
    assert result["entries"]["BS1"]["learning_aids"] == ["demo200", "servo"]
    assert result["entries"]["BS2"]["learning_aids"] == []
    markdown = P.to_markdown(result)
    (line,) = [x for x in markdown.splitlines() if x.startswith("- BS1:")]
    assert "learning aids demo200 servo (not the paper's method)" in line
    (line,) = [x for x in markdown.splitlines() if x.startswith("- BS2:")]
    assert "learning aids" not in line
