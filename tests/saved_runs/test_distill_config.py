"""`DistillConfig`: validation, the teacher's env settings, seeds, beta, resume rules."""

from pathlib import Path

import pytest

from cfrs.configuration import ConfigError, from_dict, to_toml
from cfrs.saved_runs.distill_config import (
    DistillConfig,
    beta_at,
    is_distill_run,
    layout_seed,
    learning_aids,
    resolve,
    resume_config,
    student_env_kwargs,
    teacher_env_config,
)
from cfrs.saved_runs.train_config import EVAL_SEED_BASE, TrainConfig


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"beta": 1.5}, "beta"),
        ({"beta_decay": -0.1}, "beta_decay"),
        ({"iterations": 0}, "iterations"),
        ({"episodes_per_iteration": 0}, "episodes_per_iteration"),
        ({"epochs": 0}, "epochs"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"image_size": 4}, "image_size"),
        ({"buffer_ram_fraction": 0.0}, "buffer_ram_fraction"),
        ({"n_obstacles": 11}, "n_obstacles"),
        ({"seed": EVAL_SEED_BASE}, "seed"),
        ({"env_id": "cfrs/Nope-v0"}, "env_id"),
        ({"renderer": "opengl"}, "renderer"),
        ({"exp_name": "a__b"}, "exp_name"),
        ({"learning_rate": float("nan")}, "learning_rate"),
        ({"phase_goals": False}, "phase_goals"),  # the route teacher needs the route
        ({"action_mode": "joint"}, "action_mode"),  # ... and a TCP action
    ],
)
def test_bad_values_are_named(values, field):
    with pytest.raises(ConfigError, match=field):
        from_dict(DistillConfig, values)


def test_toml_round_trip(tmp_path):
    config = DistillConfig(iterations=3, net_arch=(32, 16), out=tmp_path)
    path = tmp_path / "c.toml"
    path.write_text(to_toml(config))
    from cfrs.configuration import load_toml

    assert from_dict(DistillConfig, load_toml(DistillConfig, path)) == config
    assert path.read_text().startswith("# DistillConfig\n")


def _teacher_run(tmp_path: Path, name: str = "TextileReach-v0__td3_pg__1__20261217-000000", **kw):
    run = tmp_path / name
    run.mkdir()
    base = dict(algorithm="td3", phase_goals=True, action_mode="tcp_leg", max_episode_steps=300)
    (run / "config.toml").write_text(to_toml(TrainConfig(**{**base, **kw})))
    return run


def test_the_route_teacher_env_is_built_from_the_fields():
    teacher = teacher_env_config(DistillConfig(n_obstacles=5))
    assert (teacher.phase_goals, teacher.action_mode, teacher.n_obstacles) == (True, "tcp_task", 5)
    resolved = resolve(DistillConfig(), teacher)
    assert resolved.exp_name == "distill_route" and resolved.max_episode_steps == 2000
    assert resolve(DistillConfig(route_vector=False), teacher).exp_name == "distill_route_novec"
    kwargs = student_env_kwargs(DistillConfig(image_size=32, renderer="raycast"), teacher)
    assert kwargs["obs_mode"] == "rgbd" and kwargs["camera_width"] == kwargs["camera_height"] == 32
    assert kwargs["renderer"] == "raycast" and kwargs["phase_goals"] is True


def test_a_teacher_run_gives_its_env_settings(tmp_path):
    run = _teacher_run(tmp_path, leg_frame_stages=(), align_step_scale=0.5)
    config = DistillConfig(teacher=str(run))
    taught = teacher_env_config(config)
    resolved = resolve(config, taught)
    assert (resolved.action_mode, resolved.phase_goals, resolved.max_episode_steps) == (
        "tcp_leg",
        True,
        300,
    )
    assert resolved.exp_name == "distill_td3_pg"
    kwargs = student_env_kwargs(resolved, taught)
    assert kwargs["align_step_scale"] == 0.5 and kwargs["action_mode"] == "tcp_leg"
    teacher_env_config(resolved)  # a resolved config agrees with its teacher


def test_a_teacher_on_the_obstacle_set_gets_a_student_that_sees_them_only_in_images(tmp_path):
    run = _teacher_run(
        tmp_path,
        "ClutteredReach-v0__td3_obsall__1__20261221-000000",
        env_id="cfrs/ClutteredReach-v0",
        library="sbx",
        obstacles="all",
        set_encoder="deepsets",
    )
    config = DistillConfig(teacher=str(run), env_id="cfrs/ClutteredReach-v0")
    taught = teacher_env_config(config)
    assert taught.obstacles == "all"
    kwargs = student_env_kwargs(resolve(config, taught), taught)
    assert kwargs["obstacles"] == "nearest" and kwargs["obs_mode"] == "rgbd"


@pytest.mark.parametrize(
    ("run_kw", "given", "field"),
    [
        ({}, {"action_mode": "tcp_task"}, "action_mode"),
        ({}, {"n_obstacles": 5}, "n_obstacles"),
        ({}, {"max_episode_steps": 100}, "max_episode_steps"),
        ({}, {"reward": "urs"}, "reward"),
        ({}, {"env_id": "cfrs/TextileReturn-v0"}, "env_id"),
        ({"obs_mode": "rgbd"}, {}, "teacher"),
        ({"finisher": "servo"}, {}, "teacher"),
    ],
)
def test_a_student_env_unlike_the_teacher_run_is_refused(tmp_path, run_kw, given, field):
    run = _teacher_run(tmp_path, **run_kw)
    with pytest.raises(ConfigError, match=field):
        teacher_env_config(DistillConfig(teacher=str(run), **given))


def test_a_folder_that_is_no_run_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"teacher.*no config\.toml"):
        teacher_env_config(DistillConfig(teacher=str(tmp_path)))


def test_unset_step_limit_of_the_teacher_is_the_registry_one(tmp_path):
    run = _teacher_run(tmp_path, max_episode_steps=None)
    teacher_env_config(DistillConfig(teacher=str(run), max_episode_steps=2000))


def test_learning_aids_name_the_teacher_and_its_own_aids(tmp_path):
    route = DistillConfig()
    assert learning_aids(route, teacher_env_config(route)) == ["distilled", "teacher_route"]
    run = _teacher_run(tmp_path, scripted_starts=0.5)
    config = DistillConfig(teacher=str(run))
    assert learning_aids(config, teacher_env_config(config)) == [
        "distilled",
        "teacher_td3_pg",
        "ss0.5",
    ]


def test_beta_decays_geometrically():
    config = DistillConfig(beta=0.8, beta_decay=0.5)
    assert [beta_at(config, i) for i in range(4)] == pytest.approx([0.8, 0.4, 0.2, 0.1])
    assert beta_at(DistillConfig(beta_decay=0.0), 1) == 0.0


def test_layout_seeds_are_fixed_distinct_and_below_the_evaluation_seeds():
    seeds = [layout_seed(1, k) for k in range(200)]
    assert seeds == [layout_seed(1, k) for k in range(200)]
    assert len(set(seeds)) == 200 and max(seeds) < EVAL_SEED_BASE
    assert layout_seed(2, 0) != layout_seed(1, 0)


def test_resume_changes_only_what_it_may(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(to_toml(DistillConfig(iterations=2, buffer_size=10)))
    assert is_distill_run(run) and is_distill_run(run / "student.npz")
    assert not is_distill_run(_teacher_run(tmp_path))
    assert resume_config(run, {"iterations": 5}).iterations == 5
    with pytest.raises(ConfigError, match="beta"):
        resume_config(run, {"beta": 0.5})
