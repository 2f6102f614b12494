"""`cfrs.saved_runs.train_config`: defaults, validation, TOML files, the learner's half, resume."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from cfrs.configuration import ConfigError, build, field_docs, from_dict
from cfrs.saved_runs.train_config import TrainConfig, agent_config, resume_config
from tests.paper import PAPER


def test_defaults_follow_table5_and_every_field_is_documented():
    c = TrainConfig()
    table5 = PAPER["table5"]  # the transcription in tests/data, not the defaults' own copy
    for name in ("learning_rate", "gamma", "tau", "batch_size", "ou_theta", "epsilon"):
        assert getattr(c, name) == table5[name], name
    assert c.total_steps == 400_000  # "400 k iterations per model" (Section 5.1)
    assert (c.algorithm, c.reward) == ("ddpg", "cfrs")
    assert c.env_id == "cfrs/TextileReach-v0" and c.n_obstacles == 3 and c.finisher == "none"
    docs = field_docs(TrainConfig)
    assert {f.name for f in dataclasses.fields(TrainConfig)} <= set(docs)


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"reward": "sparse"}, "reward"),
        ({"algorithm": "ppo"}, "algorithm"),
        ({"env_id": "cfrs/Nope-v0"}, "env_id"),
        ({"total_steps": -5}, "total_steps"),
        ({"total_steps": 0}, "total_steps"),
        ({"n_envs": 0}, "n_envs"),
        ({"seed": 10_000_000}, "seed"),
        ({"gamma": 2.0}, "gamma"),
        ({"exp_name": "a__b"}, "exp_name"),
        ({"batch_size": "many"}, "batch_size"),
        ({"lr": 0.1}, "unknown fields"),
        ({"total_step": 5}, "'total_step': did you mean 'total_steps'"),
        ({"scripted_starts": 1.5}, "scripted_starts"),
        ({"action_mode": "cartesian"}, "action_mode"),
        ({"demo_episodes": -1}, "demo_episodes"),
        ({"demo_episodes": 5, "algorithm": "sac"}, "demo_episodes"),
        ({"demo_episodes": 5, "action_mode": "tcp"}, "action_mode"),
        ({"demo_bc_weight": -0.5}, "demo_bc_weight"),
        ({"demo_noise": -0.1}, "demo_noise"),
        ({"demo_bc_decay_steps": -1}, "demo_bc_decay_steps"),
        ({"n_steps": 0}, "n_steps"),
        ({"train_freq": 0}, "train_freq: must be >= 1"),
        ({"gradient_steps": 0}, "gradient_steps: must be -1 or >= 1"),
        ({"gradient_steps": -2}, "gradient_steps"),
        ({"n_steps": 3, "obs_mode": "rgbd"}, "n_steps"),
        ({"ou_sigma": math.inf}, "ou_sigma: must be a finite number, got inf"),
        ({"ou_theta": "inf"}, "ou_theta: must be a finite number, got inf"),
        ({"demo_bc_weight": math.inf}, "demo_bc_weight: must be a finite number"),
        ({"learning_rate": math.inf}, "learning_rate: must be a finite number"),
        ({"gaussian_sigma": "nan"}, "gaussian_sigma: must be a finite number"),
        ({"out": 5}, r"out: expected a path \(a string\), got 5"),
        ({"phase_route": ["a.toml"]}, "phase_route: expected a path"),
        ({"net_arch": [[64]]}, "net_arch: expected int"),
        ({"exp_name": 5}, "exp_name: expected a string"),
    ],
)
def test_bad_configs_name_the_field(values, field):
    with pytest.raises(ConfigError, match=field):
        from_dict(TrainConfig, values)


def test_an_unknown_field_unlike_any_gets_no_guess():
    with pytest.raises(ConfigError) as caught:
        from_dict(TrainConfig, {"zzzz": 1})
    assert "did you mean" not in str(caught.value) and "known: [" in str(caught.value)


def test_every_float_field_must_be_finite():
    floats = [f.name for f in dataclasses.fields(TrainConfig) if f.type == "float"]
    assert {"ou_sigma", "ou_theta", "demo_bc_weight", "learning_rate", "gamma"} <= set(floats)
    for name in floats:
        for bad in (math.inf, -math.inf, math.nan):
            with pytest.raises(ConfigError, match=f"^{name}: must be"):
                TrainConfig(**{name: bad})


def test_a_wrong_toml_type_is_a_one_line_error_naming_the_field(tmp_path, capsys):
    from cfrs.cli import main as cli_main

    bad = tmp_path / "bad.toml"
    bad.write_text("out = 5\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: out: expected a path"):
        build(TrainConfig, {"config": bad})
    assert cli_main(["train", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cfrs: error: ") and "out: expected a path" in err
    assert err.count("\n") == 1


def test_direct_construction_is_validated_too():
    with pytest.raises(ConfigError, match="reward"):
        TrainConfig(reward="sparse")  # type: ignore[arg-type]


def test_sbx_refuses_what_it_cannot_do():
    with pytest.raises(ConfigError, match="library: sbx takes state observations"):
        TrainConfig(library="sbx", obs_mode="rgbd")
    with pytest.raises(ConfigError, match="library"):
        TrainConfig(library="jax")
    with pytest.raises(ConfigError, match="algorithm: crossq is SBX's"):
        TrainConfig(algorithm="crossq", library="sb3")
    with pytest.raises(ConfigError, match="algorithm: 'redq' is not one of ddpg, td3, sac, crossq"):
        TrainConfig(algorithm="redq")  # type: ignore[arg-type]
    assert TrainConfig(algorithm="crossq", library="sbx").algorithm == "crossq"


def test_actor_hidden_fields_are_checked_before_training():
    ok = TrainConfig(library="sbx", algorithm="td3", actor_hidden_fields=("phase", "route_phase"))
    assert agent_config(ok).actor_hidden_fields == ("phase", "route_phase")
    with pytest.raises(ConfigError, match="actor_hidden_fields: needs library sbx"):
        TrainConfig(library="sb3", algorithm="td3", actor_hidden_fields=("phase",))


def test_leg_frame_stages_reach_the_env_and_the_run_name():
    from cfrs.saved_runs.envs import env_kwargs
    from cfrs.saved_runs.train_config import default_exp_name

    config = TrainConfig(
        env_id="cfrs/TextileFull-v0", action_mode="tcp_task", leg_frame_stages=("transfer",)
    )
    assert env_kwargs(config)["leg_frame_stages"] == ("transfer",)
    assert default_exp_name(config).endswith("_tcptask_legtransfer")
    assert "leg_frame_stages" not in env_kwargs(TrainConfig(action_mode="tcp_task"))
    with pytest.raises(ConfigError, match="leg_frame_stages: must be among"):
        TrainConfig(action_mode="tcp_task", leg_frame_stages=("carry",))
    with pytest.raises(ConfigError, match="action_mode must be 'tcp_task', got 'joint'"):
        TrainConfig(leg_frame_stages=("transfer",))


def test_align_step_clamp_reaches_the_env_and_the_run_name():
    from cfrs.saved_runs.envs import env_kwargs
    from cfrs.saved_runs.train_config import default_exp_name

    config = TrainConfig(action_mode="tcp_task", phase_goals=True, align_step_clamp=True)
    assert env_kwargs(config)["align_step_clamp"] is True
    assert default_exp_name(config).endswith("_pg_tcptask_clamp")
    assert "align_step_clamp" not in env_kwargs(TrainConfig(action_mode="tcp_task"))
    with pytest.raises(ConfigError, match=r"align_step_clamp: .* got 'joint'"):
        TrainConfig(align_step_clamp=True)


def test_actor_temporal_smoothness_reaches_the_learner_and_the_run_name():
    from cfrs.saved_runs.train_config import agent_config, default_exp_name

    config = TrainConfig(library="sbx", algorithm="td3", actor_temporal_smoothness=0.3)
    assert agent_config(config).actor_temporal_smoothness == 0.3
    assert default_exp_name(config).endswith("_caps0.3")
    assert "caps" not in default_exp_name(TrainConfig(library="sbx", algorithm="td3"))
    with pytest.raises(ConfigError, match="actor_temporal_smoothness: needs library sbx"):
        TrainConfig(library="sb3", algorithm="td3", actor_temporal_smoothness=0.3)


def test_the_update_ratio_reaches_the_learner_and_the_run_name():
    from cfrs.saved_runs.train_config import agent_config, default_exp_name

    config = TrainConfig(library="sbx", algorithm="td3", train_freq=8, gradient_steps=4)
    assert (agent_config(config).train_freq, agent_config(config).gradient_steps) == (8, 4)
    assert default_exp_name(config).endswith("_tf8gs4")
    assert default_exp_name(TrainConfig(train_freq=8)).endswith("_tf8")
    assert "_tf" not in default_exp_name(TrainConfig())


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[2] / "configs").glob("*.toml")), ids=lambda p: p.name
)
def test_shipped_configs_load(path):
    """Every shipped config loads as the config of its command (`cfrs distill` configs name
    a teacher or, where the teacher is given on the command line, DAgger iterations; the
    rest are `cfrs train` configs)."""
    import tomllib

    from cfrs.configuration import load_toml
    from cfrs.saved_runs.distill_config import DistillConfig

    if {"teacher", "iterations"} & set(tomllib.loads(path.read_text(encoding="utf-8"))):
        config = from_dict(DistillConfig, load_toml(DistillConfig, path))
        assert config.iterations >= 1 and config.env_id.startswith(
            ("cfrs/Textile", "cfrs/Cluttered")
        )
        return
    config = from_dict(TrainConfig, load_toml(TrainConfig, path))
    assert config.total_steps >= 1000 and config.env_id.startswith(
        ("cfrs/Textile", "cfrs/Cluttered")
    )


def test_agent_config_carries_every_learner_field():
    from cfrs.agents import AgentConfig

    config = TrainConfig(
        algorithm="td3",
        learning_rate=1e-4,
        batch_size=32,
        ou_sigma=0.3,
        net_arch=(32, 16),
        epsilon_decay_steps=5,
        seed=7,
        device="cpu",
    )
    agent = agent_config(config)
    for f in dataclasses.fields(AgentConfig):
        if f.name != "policy_kwargs":
            assert getattr(agent, f.name) == getattr(config, f.name), f.name
    assert agent_config(config, seed=9, learning_starts=3).seed == 9
    assert agent_config(config, seed=9, learning_starts=3).learning_starts == 3


def test_resume_config_applies_safe_changes_and_names_the_others(tmp_path):
    from cfrs.configuration import to_toml

    stored = TrainConfig(exp_name="ablation_servo", finisher="servo", buffer_size=100)
    (tmp_path / "config.toml").write_text(to_toml(stored))
    # the same values as the folder names them (exp_name without its aids) change nothing
    same = {"exp_name": "ablation", "finisher": "servo", "seed": stored.seed}
    assert resume_config(tmp_path, same) == stored
    longer = resume_config(tmp_path, {"total_steps": 9, "device": "cpu"})
    assert (longer.total_steps, longer.device) == (9, "cpu")
    with pytest.raises(ConfigError) as exc:
        resume_config(tmp_path, {"total_steps": 9, "seed": 5, "reward": "urs"})
    message = str(exc.value)
    assert "cannot change --seed 5 (the run has 1); --reward 'urs' (the run has 'cfrs')" in message
    assert "--total-steps" in message.split("may change only")[1]


def test_stage_step_limits_reach_the_env_and_the_run_name():
    from cfrs.envs.tasks import STAGES as ENV_STAGES
    from cfrs.saved_runs.envs import env_kwargs
    from cfrs.saved_runs.train_config import STAGES, default_exp_name

    assert STAGES == ENV_STAGES  # the config's copy, kept free of MuJoCo, is the env's order
    config = TrainConfig(env_id="cfrs/TextileFull-v0", stage_step_limits=(200, 300, 150))
    limits = env_kwargs(config)["stage_step_limits"]
    assert limits == {"reach": 200, "transfer": 300, "return": 150}
    assert default_exp_name(config).endswith("_sl200-300-150")
    assert "stage_step_limits" not in env_kwargs(TrainConfig(env_id="cfrs/TextileFull-v0"))
    with pytest.raises(ConfigError, match="stage_step_limits: must be unset on a segment"):
        TrainConfig(stage_step_limits=(200, 300, 150))
    with pytest.raises(ConfigError, match="stage_step_limits: must be three positive"):
        TrainConfig(env_id="cfrs/TextileFull-v0", stage_step_limits=(200, 0, 150))
    with pytest.raises(ConfigError, match="stage_step_limits: must be three positive"):
        TrainConfig(env_id="cfrs/TextileFull-v0", stage_step_limits=(200, 300))
