"""`cfrs eval`: a tiny end-to-end run, videos, the CLI, bad inputs, trained runs."""

import os

# mujoco picks its OpenGL backend when it is first imported; EGL renders without a display.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import csv
import dataclasses
import json
import math

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest

from cfrs.cli import main as cli_main
from cfrs.configuration import field_docs
from cfrs.evaluation import evaluate
from cfrs.evaluation.evaluate import EvalConfig, main
from cfrs.evaluation.stats import wilson_interval
from cfrs.policies import PolicySettings, make_policy, policy_setup, register_policy
from cfrs.policies.builtin import ZeroPolicy
from cfrs.policies.trained import ChainedPolicy
from tests.tiny_runs import tiny_trained_run


def test_every_config_field_is_documented():
    docs = field_docs(EvalConfig)
    assert {f.name for f in dataclasses.fields(EvalConfig)} == set(docs)


def test_tiny_run_writes_consistent_json_and_csv(tmp_path, capsys):
    out, table = tmp_path / "eval.json", tmp_path / "eval.csv"
    config = EvalConfig(
        env="reach", policy="scripted", episodes=3, n_obstacles=(3, 5), seed=7, json=out, csv=table
    )
    assert main(config) == 0
    result = json.loads(out.read_text())
    for key in (
        "success_rate",
        "success_ci95",
        "collision_rate",
        "collision_ci95",
        "mean_steps",
        "mean_path_length_m",
        "mean_episode_wall_s",
        "config",
        "records",
    ):
        assert key in result
    records = result["records"]
    assert [r["seed"] for r in records] == [7, 8, 9]
    assert [r["n_obstacles"] for r in records] == [3, 5, 3]
    assert result["success_rate"] == sum(r["success"] for r in records) / 3 == 1.0
    assert result["collision_rate"] == 0.0
    assert result["success_ci95"] == pytest.approx(wilson_interval(3, 3))
    assert result["mean_steps"] == pytest.approx(np.mean([r["steps"] for r in records]))
    assert result["config"]["env"] == "reach" and result["config"]["json"] == str(out)
    assert result["env_id"] == "cfrs/TextileReach-v0"
    for r in records:
        assert r["failure"] == "" and r["e_pos"] < 0.01 and r["e_rot"] < 3.0
        assert 0.5 < r["path_length_m"] < 3.0  # A -> B is about 0.8 m straight, more around
    rows = list(csv.DictReader(table.open()))
    assert [int(r["seed"]) for r in rows] == [7, 8, 9]
    assert rows[0]["success"] == "True"
    assert "success 3/3" in capsys.readouterr().out


def test_failures_are_classified(tmp_path):
    out = tmp_path / "e.json"
    main(
        EvalConfig(env="reach", policy="zero", episodes=2, max_steps=5, n_obstacles=(3,), json=out)
    )
    result = json.loads(out.read_text())
    assert result["success_rate"] == 0.0 and result["failures"] == {"step limit": 2}
    assert [r["steps"] for r in result["records"]] == [5, 5]
    assert all(r["path_length_m"] < 0.01 for r in result["records"])

    main(EvalConfig(env="cfrs/TextileReach-v0", policy="straight", episodes=1, json=out))
    (record,) = json.loads(out.read_text())["records"]
    assert record["collision"] and record["failure"] == "collision"
    assert "beam" in record["collision_pairs"] and record["nearest"] == "beam"


def test_random_policy_is_reproducible():
    class Env:
        action_space = type("Space", (), {"shape": (6,)})()

    a, b = make_policy("random", Env(), 0), make_policy("random", Env(), 0)
    a.reset(seed=3)
    b.reset(seed=3)
    np.testing.assert_array_equal(a(None), b(None))
    assert np.abs(a(None)).max() <= 1.0


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"policy": "nope"}, "unknown policy 'nope'"),
        ({"policy": "runs/no/such/folder"}, "'runs/no/such/folder': no such file or folder"),
        ({"env": "cfrs/Nope-v0"}, "unknown env 'cfrs/Nope-v0'"),
        ({"episodes": 0}, "episodes must be a positive integer"),
        ({"episodes": -3}, "episodes must be a positive integer"),
        ({"max_steps": 0}, "max_steps must be a positive integer"),
        ({"n_obstacles": (3, 11)}, "n_obstacles must be integers in 0..10"),
        ({"n_obstacles": ()}, "at least one"),
        ({"torch_threads": -1}, "torch_threads must be a non-negative integer"),
        ({"video_episodes": -1}, "video_episodes must be a non-negative integer"),
        ({"video_format": "avi"}, "video_format must be mp4 or gif"),
        ({"video_camera": "kinect_9"}, "video_camera must be one of kinect_0, kinect_1"),
        ({"camera_jitter": (0.5, 1.0)}, "camera_jitter: the shift must be in"),
        ({"camera_jitter": (0.02,)}, "camera_jitter must be two numbers"),
        ({"camera_jitter": (0.02, 2.0)}, "camera_jitter perturb the cameras, but this policy"),
        ({"depth_noise": True}, "depth_noise perturb the cameras, but this policy reads"),
        ({"blank_cameras": True}, "blank_cameras perturb the cameras, but this policy reads"),
        ({"lighting": 0.95}, "lighting must be in \\[0, 0.9\\]"),
        ({"lighting": 0.3}, "lighting perturb the cameras, but this policy reads"),
    ],
)
def test_bad_inputs_raise_clear_errors(tmp_path, changes, message):
    config = EvalConfig(json=tmp_path / "e.json", **changes)
    with pytest.raises(ValueError, match=message):
        main(config)
    assert not (tmp_path / "e.json").exists()


def test_make_policy_registry():
    with pytest.raises(ValueError, match="one of scripted, straight, route, random, zero"):
        make_policy("td3", None)
    with pytest.raises(ValueError, match="already registered"):
        register_policy("zero", ZeroPolicy)


def test_cli(tmp_path, capsys):
    out = tmp_path / "cli.json"
    argv = ["eval", "--env", "return", "--policy", "scripted", "--episodes", "1"]
    assert cli_main([*argv, "--n-obstacles", "4", "--seed", "3", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["config"]["n_obstacles"] == [4] and result["records"][0]["seed"] == 3
    assert math.isclose(result["success_rate"], 1.0)
    assert cli_main(["eval", "--episodes", "0", "--json", str(out)]) == 2
    assert "episodes must be a positive integer" in capsys.readouterr().err


VIDEO_STEPS = 40


def _without_timing(records):
    """The records without their wall times and video files: what filming must not change."""
    return [{k: v for k, v in r.items() if k not in ("wall_s", "video")} for r in records]


@pytest.mark.render
# imageio reads the mp4 back through an ffmpeg subprocess, which execs at once: JAX's fork
# warning (loaded by an earlier test) cannot mean a deadlock here.
@pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")
def test_video_films_the_first_episodes_without_changing_them(tmp_path, capsys):
    folder = tmp_path / "videos"
    folder.mkdir()
    (folder / "ep0000_seed5_success.mp4").write_bytes(b"a video of an earlier run")
    base = EvalConfig(
        env="reach", policy="scripted", episodes=2, n_obstacles=(3,), seed=5, max_steps=VIDEO_STEPS
    )
    plain = evaluate.evaluate(base)
    assert plain["videos"] == [] and all(r["video"] == "" for r in plain["records"])
    out = tmp_path / "e.json"
    assert main(dataclasses.replace(base, json=out, video=folder, video_episodes=1)) == 0
    filmed = json.loads(out.read_text())
    assert _without_timing(filmed["records"]) == _without_timing(plain["records"])

    first, second = filmed["records"]
    assert (first["steps"], first["failure"]) == (VIDEO_STEPS, "step limit")
    path = folder / "ep0000_seed5_step-limit.mp4"
    assert filmed["videos"] == [first["video"]] == [str(path)] and second["video"] == ""
    assert sorted(p.name for p in folder.iterdir()) == [path.name]  # earlier file replaced
    assert path.stat().st_size > 0
    frames = iio.imread(path)
    assert frames.shape == (VIDEO_STEPS + 1, 480, 640, 3)  # the reset, then every step

    env = gym.make("cfrs/TextileReach-v0", n_obstacles=3)
    try:
        env.reset(seed=5)
        reset_rgb = env.unwrapped.sim.render_rgbd(640, 480, None, kinect=False)[0][0]
    finally:
        env.close()
    below_caption = slice(40, 480)
    first_frame = frames[0, below_caption].astype(int)
    assert np.abs(first_frame - reset_rgb[below_caption]).mean() < 3  # H.264 loses a little
    assert np.abs(frames[-1, below_caption].astype(int) - first_frame).mean() > 1  # arm moved
    assert f"wrote 1 videos to {folder}" in capsys.readouterr().out


@pytest.mark.render
def test_gif_of_all_cameras(tmp_path):
    config = EvalConfig(
        env="reach",
        policy="zero",
        episodes=1,
        n_obstacles=(3,),
        max_steps=2,
        video=tmp_path,
        video_format="gif",
        video_camera="all",
    )
    (video,) = evaluate.evaluate(config)["videos"]
    assert video == str(tmp_path / "ep0000_seed0_step-limit.gif")
    assert iio.imread(video).shape[:3] == (3, 480, 3 * 640)


def test_video_must_be_a_folder(tmp_path):
    a_file = tmp_path / "video.mp4"
    a_file.write_bytes(b"")
    with pytest.raises(ValueError, match="video must be a folder"):
        evaluate.evaluate(EvalConfig(video=a_file))
    assert cli_main(["eval", "--video-episodes", "-1", "--json", str(tmp_path / "e.json")]) == 2


class _Recorder:
    """A model stand-in that remembers the observation it was asked about."""

    def predict(self, obs, deterministic=True):
        self.seen = obs
        return np.zeros(6, np.float32), None


def test_chained_segment_runs_drive_the_full_task(tmp_path):
    runs = []
    for segment in ("Reach", "Transfer", "Return"):
        mode = "tcp_leg" if segment == "Transfer" else "tcp_task"  # frames may differ
        route = {"Reach": "geodesic"}.get(segment, "straight")  # and reward routes
        run = tiny_trained_run(
            tmp_path / segment, f"cfrs/Textile{segment}-v0", mode, reward_route=route
        )
        runs.append(str(run))
    policy = "chain:" + ",".join(runs)
    setup = policy_setup(policy, PolicySettings("cfrs/TextileFull-v0", make_env=None))
    routes = {"reach": "geodesic", "transfer": "straight", "return": "straight"}
    assert setup.make_env(3).unwrapped.stage_reward_routes == routes  # as each run trained
    cluttered = PolicySettings("cfrs/TextileFull-v0", make_env=None, cell="cluttered")
    assert policy_setup(policy, cluttered).env_id == "cfrs/ClutteredFull-v0"  # the cell's id
    result = evaluate.evaluate(EvalConfig(policy=policy, episodes=2, seed=5))
    assert result["env_id"] == "cfrs/TextileFull-v0" and result["episodes"] == 2
    assert result["config"]["env"] is None and result["config"]["seed"] == 5  # runs decide env
    assert all(r["steps"] <= 60 for r in result["records"])  # the three limits summed
    # The stage's policy sees its own frame: after a switch the env speaks tcp_leg.
    env = gym.make("cfrs/TextileFull-v0", phase_goals=True, action_mode="tcp_task")
    env.reset(seed=5)
    models = {stage: (None, "tcp_task") for stage in ("reach", "transfer", "return")}
    models["reach"] = (_Recorder(), "tcp_leg")
    action = ChainedPolicy(models, env)(np.zeros(63, np.float32))
    fresh = gym.make("cfrs/TextileFull-v0", phase_goals=True, action_mode="tcp_leg")
    np.testing.assert_array_equal(models["reach"][0].seen, fresh.reset(seed=5)[0])
    assert env.unwrapped.action_mode == "tcp_leg" and action.shape == (6,)
    with pytest.raises(ValueError, match="switch_action_mode"):
        gym.make("cfrs/TextileReach-v0").unwrapped.switch_action_mode("tcp_leg")
    with pytest.raises(ValueError, match="reach, transfer, return in order"):
        evaluate.evaluate(EvalConfig(policy="chain:" + ",".join(runs[::-1]), episodes=1))
    with pytest.raises(ValueError, match="three run folders"):
        evaluate.evaluate(EvalConfig(policy="chain:" + runs[0], episodes=1))
    other = tiny_trained_run(tmp_path / "Other", "cfrs/TextileReturn-v0", align_step_scale=0.5)
    with pytest.raises(ValueError, match=r"\['align_step_scale'\] differ"):
        evaluate.evaluate(EvalConfig(policy="chain:" + ",".join([*runs[:2], str(other)])))


def test_the_default_json_is_named_after_the_first_layout_seed():
    """Without --seed the file names the seed actually used, never 'None'."""
    assert evaluate._default_json(EvalConfig()).name.startswith("reach__scripted__0__")
    chain = EvalConfig(policy="chain:a,b,c")
    assert evaluate.first_layout_seed(chain) == evaluate.TRAINED_SEED_BASE == 10_000_000
    assert evaluate._default_json(chain).name.startswith("full__chain__10000000__")
    assert evaluate._default_json(dataclasses.replace(chain, seed=7)).name.startswith(
        "full__chain__7__"
    )
