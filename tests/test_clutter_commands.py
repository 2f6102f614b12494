"""The cluttered cell through the commands a user runs: `cfrs scene`, `--cell`, `--scene`,
export and replay, and the learning aid of a route that sees the obstacles."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cfrs.cli import main
from cfrs.deploy import export
from cfrs.deploy import trajectory as tj
from cfrs.deploy.replay import replay
from cfrs.envs.scene_file import load_scene
from cfrs.saved_runs.train_config import TrainConfig, learning_aids, run_exp_name


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    assert main(["scene", "--seed", "4", "--n-obstacles", "6", "--out", str(path)]) == 0
    return path


def test_scene_command_writes_the_layout_eval_draws(scene, tmp_path):
    from cfrs.envs.cell_env import TextileCellEnv

    layout = load_scene(scene)
    env = TextileCellEnv("transfer", cell="cluttered", n_obstacles=6)
    env.reset(seed=4)
    np.testing.assert_allclose(env.layout.obstacles, layout.obstacles, atol=1e-12)
    np.testing.assert_allclose(env.layout.obstacle_sizes, layout.obstacle_sizes, atol=1e-12)
    env.close()


def test_eval_on_a_scene_and_in_the_cluttered_cell(scene, tmp_path, capsys):
    out = tmp_path / "eval.json"
    code = main(
        ["eval", "--policy", "scripted", "--scene", str(scene), "--episodes", "2",
         "--json", str(out)]
    )  # fmt: skip
    assert code == 0
    result = json.loads(out.read_text())
    assert result["env_id"] == "cfrs/ClutteredReach-v0"
    assert result["success_rate"] == 1.0
    out2 = tmp_path / "eval2.json"
    code = main(
        ["eval", "--env", "reach", "--cell", "cluttered", "--policy", "straight",
         "--episodes", "2", "--n-obstacles", "7", "--json", str(out2)]
    )  # fmt: skip
    assert code == 0 and json.loads(out2.read_text())["env_id"] == "cfrs/ClutteredReach-v0"


def test_a_bad_scene_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('cell = "cluttered"\nspool = [0.3, -0.5]\nplace = [0.2, 0.57]\n')
    assert main(["eval", "--policy", "route", "--scene", str(bad), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "missing 'start'" in err


def test_export_and_replay_in_the_cluttered_cell(scene, tmp_path):
    config = export.ExportConfig(
        policy="scripted", env="transfer", scene=scene, out=tmp_path / "t.json", format="json"
    )
    assert export.export_main(config) == 0
    traj = tj.read_trajectory(config.out)
    assert traj.layout.spec.name == "cluttered"
    np.testing.assert_allclose(traj.layout.obstacle_sizes, load_scene(scene).obstacle_sizes)
    result = replay(traj)
    assert result.success and result.collisions == 0 and result.max_deviation_m < 1e-3


def test_a_route_that_sees_the_obstacles_is_a_named_aid():
    pure = TrainConfig(env_id="cfrs/ClutteredReach-v0", phase_goals=True, obstacles="all")
    aided = TrainConfig(env_id="cfrs/ClutteredReach-v0", phase_goals=True, planned_route=True)
    assert learning_aids(pure) == [] and "obsall" in run_exp_name(pure)
    assert learning_aids(aided) == ["plannedroute"]
    assert run_exp_name(aided).endswith("_plannedroute")


def test_the_reward_route_is_named_but_is_no_aid():
    """The reward may use what the simulator knows: a reward that measures the way round the
    obstacles is named in the run folder, not listed as a learning aid; the env gets it."""
    from cfrs.saved_runs.envs import env_kwargs

    config = TrainConfig(env_id="cfrs/ClutteredReach-v0", phase_goals=True, reward_route="geodesic")
    assert learning_aids(config) == [] and "rwgeo" in run_exp_name(config).split("_")
    assert env_kwargs(config)["reward_route"] == "geodesic"
    assert "reward_route" not in env_kwargs(TrainConfig(phase_goals=True))
    arm = TrainConfig(
        env_id="cfrs/ClutteredReach-v0", phase_goals=True, reward_route="arm_geodesic"
    )
    assert learning_aids(arm) == [] and "rwarmgeo" in run_exp_name(arm).split("_")


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"planned_route": True}, "planned_route"),
        ({"obstacles": "all", "obs_mode": "rgbd"}, "obstacles"),
        ({"env_id": "cfrs/ClutteredReach-v0", "cell": "paper"}, "cell"),
        ({"set_encoder": "deepsets", "library": "sbx"}, "set_encoder"),
        ({"reward_route": "geodesic"}, "reward_route"),
        ({"reward_route": "blind", "phase_goals": True}, "reward_route"),
    ],
)
def test_bad_clutter_settings_name_the_field(fields, message):
    from cfrs.configuration import ConfigError

    with pytest.raises(ConfigError, match=message):
        TrainConfig(**fields)


def test_a_set_encoder_learner_on_the_cluttered_state():
    from cfrs.agents import make_agent
    from cfrs.agents.set_encoder import StateWithObstacleSetExtractor
    from cfrs.envs.cell_env import TextileCellEnv
    from cfrs.saved_runs.train_config import agent_config

    config = TrainConfig(
        env_id="cfrs/ClutteredReach-v0",
        algorithm="td3",
        library="sb3",
        obstacles="all",
        set_encoder="deepsets",
        phase_goals=True,
        action_mode="tcp_task",
    )
    env = TextileCellEnv(
        "reach", cell="cluttered", obstacles="all", phase_goals=True, action_mode="tcp_task"
    )
    model = make_agent(agent_config(config), env, buffer_size=100)
    assert isinstance(model.actor.features_extractor, StateWithObstacleSetExtractor)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (6,) and np.isfinite(action).all()
    env.close()


def test_eval_records_the_scene_s_obstacle_count(scene, tmp_path):
    out = tmp_path / "eval.json"
    main(["eval", "--policy", "route", "--scene", str(scene), "--episodes", "1",
          "--n-obstacles", "3", "--json", str(out)])  # fmt: skip
    assert json.loads(out.read_text())["records"][0]["n_obstacles"] == 6


def test_a_paper_id_trained_in_the_cluttered_cell_names_its_folder_so(tmp_path):
    from dataclasses import replace

    from cfrs.saved_runs.folder import new_run_dir

    config = TrainConfig(env_id="cfrs/TextileReach-v0", cell="cluttered", out=tmp_path)
    run = new_run_dir(replace(config, exp_name=run_exp_name(config)))
    assert run.name.startswith("ClutteredReach-v0__")
