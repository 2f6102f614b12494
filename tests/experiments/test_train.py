"""`cfrs.experiments.train`: configs, tiny-budget train -> kill -> resume -> eval round trips."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cfrs.configuration import ConfigError, build, field_docs, from_dict
from cfrs.experiments import train as T
from tests.paper import PAPER


class Killed(Exception):
    """Stands in for SIGKILL: raised from inside `learn`, nothing after it runs."""


def _killer(at_step: int):
    from stable_baselines3.common.callbacks import BaseCallback

    class Kill(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= at_step:
                raise Killed
            return True

    return Kill()


def _probe():
    """Records the model's state when (re)starting training."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Probe(BaseCallback):
        def _on_training_start(self) -> None:
            self.start_step = self.model.num_timesteps
            self.buffer_pos = self.model.replay_buffer.pos
            buffer = self.model.replay_buffer
            self.actions = buffer.actions[: buffer.pos, 0].copy()
            self.rewards = buffer.rewards[: buffer.pos, 0].copy()
            self.learning_starts = self.model.learning_starts
            self.weights = {
                k: v.detach().clone() for k, v in self.model.policy.state_dict().items()
            }

        def _on_step(self) -> bool:
            return True

    return Probe()


def _only_run(out: Path) -> Path:
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    return run


# ---- config ---------------------------------------------------------------------------------


def test_defaults_follow_table5_and_every_field_is_documented():
    c = T.TrainConfig()
    table5 = PAPER["table5"]  # the transcription in tests/data, not the defaults' own copy
    for name in ("learning_rate", "gamma", "tau", "batch_size", "ou_theta", "epsilon"):
        assert getattr(c, name) == table5[name], name
    assert c.total_steps == 400_000  # "400 k iterations per model" (Section 5.1)
    assert (c.algorithm, c.reward) == ("ddpg", "cfrs")
    assert c.env_id == "cfrs/TextileReach-v0" and c.n_obstacles == 3 and c.finisher == "none"
    docs = field_docs(T.TrainConfig)
    assert {f.name for f in dataclasses.fields(T.TrainConfig)} <= set(docs)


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
        ({"scripted_starts": 1.5}, "scripted_starts"),
        ({"action_mode": "cartesian"}, "action_mode"),
        ({"demo_episodes": -1}, "demo_episodes"),
        ({"demo_episodes": 5, "algorithm": "sac"}, "demo_episodes"),
        ({"demo_episodes": 5, "action_mode": "tcp"}, "action_mode"),
        ({"demo_bc_weight": -0.5}, "demo_bc_weight"),
        ({"demo_noise": -0.1}, "demo_noise"),
        ({"demo_bc_decay_steps": -1}, "demo_bc_decay_steps"),
        ({"n_steps": 0}, "n_steps"),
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
        from_dict(T.TrainConfig, values)


def test_every_float_field_must_be_finite():
    floats = [f.name for f in dataclasses.fields(T.TrainConfig) if f.type == "float"]
    assert {"ou_sigma", "ou_theta", "demo_bc_weight", "learning_rate", "gamma"} <= set(floats)
    for name in floats:
        for bad in (math.inf, -math.inf, math.nan):
            with pytest.raises(ConfigError, match=f"^{name}: must be"):
                T.TrainConfig(**{name: bad})


def test_a_wrong_toml_type_is_a_one_line_error_naming_the_field(tmp_path, capsys):
    from cfrs.cli import main as cli_main

    bad = tmp_path / "bad.toml"
    bad.write_text("out = 5\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: out: expected a path"):
        build(T.TrainConfig, {"config": bad})
    assert cli_main(["train", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cfrs: error: ") and "out: expected a path" in err
    assert err.count("\n") == 1


def test_direct_construction_is_validated_too():
    with pytest.raises(ConfigError, match="reward"):
        T.TrainConfig(reward="sparse")  # type: ignore[arg-type]


def test_unreadable_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("total_steps = = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        build(T.TrainConfig, {"config": bad})
    with pytest.raises(ConfigError, match="cannot read"):
        build(T.TrainConfig, {"config": tmp_path / "missing.toml"})
    with pytest.raises(ConfigError, match=r"no config\.toml"):
        T.train(T.TrainConfig(resume=tmp_path))


def test_resolve_fills_the_automatic_fields():
    c = T.resolve(T.TrainConfig())
    assert c.exp_name == "ddpg_cfrs_state"
    assert c.max_episode_steps == PAPER["table5"]["max_steps"]  # the registry's limit
    assert c.buffer_size == 1_000_000
    servo = T.resolve(T.TrainConfig(finisher="servo", obs_mode="rgbd", image_size=16))
    assert servo.exp_name == "ddpg_cfrs_rgbd_servo"
    assert 1 <= servo.buffer_size <= 1_000_000


def test_an_explicit_exp_name_still_names_the_learning_aids():
    aided = T.resolve(T.TrainConfig(exp_name="ablation", finisher="servo", scripted_starts=0.5))
    assert aided.exp_name == "ablation_ss0.5_servo"
    named = T.resolve(T.TrainConfig(exp_name="mine_servo", finisher="servo"))
    assert named.exp_name == "mine_servo"  # already named: not twice
    assert T.resolve(T.TrainConfig(exp_name="pure")).exp_name == "pure"


def test_resume_config_applies_safe_changes_and_names_the_others(tmp_path):
    from cfrs.configuration import to_toml

    stored = T.TrainConfig(exp_name="ablation_servo", finisher="servo", buffer_size=100)
    (tmp_path / "config.toml").write_text(to_toml(stored))
    # the same values as the folder names them (exp_name without its aids) change nothing
    same = {"exp_name": "ablation", "finisher": "servo", "seed": stored.seed}
    assert T.resume_config(tmp_path, same) == stored
    longer = T.resume_config(tmp_path, {"total_steps": 9, "device": "cpu"})
    assert (longer.total_steps, longer.device) == (9, "cpu")
    with pytest.raises(ConfigError) as exc:
        T.resume_config(tmp_path, {"total_steps": 9, "seed": 5, "reward": "urs"})
    message = str(exc.value)
    assert "cannot change --seed 5 (the run has 1); --reward 'urs' (the run has 'cfrs')" in message
    assert "--total-steps" in message.split("may change only")[1]


def test_summary_uses_wilson_intervals():
    records = [
        {"success": i < 3, "collision": i == 9, "truncated": False, "return": -1.0, "length": 10}
        for i in range(10)
    ]
    s = T.summarise(records)
    assert (s["successes"], s["collisions"], s["episodes"]) == (3, 1, 10)
    lo, hi = s["success_ci95"]
    assert lo == pytest.approx(0.10779, abs=1e-4) and hi == pytest.approx(0.60322, abs=1e-4)


# ---- end to end -----------------------------------------------------------------------------


def _tiny(out: Path, **kw) -> T.TrainConfig:
    base = dict(
        total_steps=300,
        learning_starts=100,
        batch_size=32,
        net_arch=(64, 64),
        max_episode_steps=40,
        checkpoint_every=100,
        eval_every=150,
        eval_episodes=1,
        final_eval_episodes=2,
        out=out,
        progress_bar=False,
        seed=3,
    )
    base.update(kw)
    return T.TrainConfig(**base)


def _check_round_trip(tmp_path: Path, config: T.TrainConfig, kill_at: int, ckpt_step: int):
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(kill_at)])
    run = _only_run(tmp_path)
    assert run.name.startswith(f"TextileReach-v0__{T.default_exp_name(config)}__3__")
    assert (run / "config.toml").is_file() and not (run / "model.zip").exists()
    steps = [s for s, _ in T.list_checkpoints(run / "checkpoints")]
    assert steps[-1] == ckpt_step and len(steps) <= T.KEEP_CHECKPOINTS
    before = T.read_jsonl(run / "metrics.jsonl")
    assert any(r["step"] > ckpt_step for r in before)  # episodes past the checkpoint, lost

    from cfrs.agents import read_checkpoint

    saved = read_checkpoint(run / "checkpoints" / f"step_{ckpt_step:010d}.npz")
    probe = _probe()
    T.train(T.TrainConfig(resume=run), callbacks=[probe])
    assert probe.start_step == ckpt_step  # the step counter continues
    if config.save_replay_buffer:
        assert probe.buffer_pos == ckpt_step  # the replay buffer came back
        assert probe.learning_starts == config.learning_starts
    else:
        assert probe.learning_starts == ckpt_step + config.learning_starts
    from cfrs.agents.checkpoints import _decode

    weights = _decode(saved.state["policy"], saved.arrays)
    for key, value in probe.weights.items():
        assert np.array_equal(value.numpy(), weights[key].numpy()), key

    model, loaded_config = T.load_model(run)
    assert model.num_timesteps == config.total_steps  # not total_steps + ckpt_step
    assert loaded_config.total_steps == config.total_steps
    records = T.read_jsonl(run / "metrics.jsonl")
    steps = [r["step"] for r in records]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)  # no replayed duplicates
    assert [r["episode"] for r in records] == list(range(1, len(records) + 1))
    assert all(set(r) >= {"step", "return", "success", "collision", "length"} for r in records)
    kept = [r for r in before if r["step"] <= ckpt_step]
    assert records[: len(kept)] == kept  # cut back to the checkpoint, then continued
    assert all(r["time"] > before[-1]["time"] for r in records[len(kept) :])
    result = json.loads((run / "eval.json").read_text())
    assert result["episodes"] == 2 and result["env_steps"] == config.total_steps
    assert result["finisher"] == config.finisher
    assert [r["seed"] for r in result["records"]] == [T.EVAL_SEED_BASE, T.EVAL_SEED_BASE + 1]
    assert 0.0 <= result["success_ci95"][0] <= result["success_ci95"][1] <= 1.0
    assert (run / "learning_curve.png").stat().st_size > 10_000
    evals = T.read_jsonl(run / "eval_history.jsonl")
    every = config.eval_every
    assert [e["step"] for e in evals] == list(range(every, config.total_steps + 1, every))
    tb = list(run.glob("events.out.tfevents.*"))
    assert len(tb) == 2  # one per process; the second purges steps >= the checkpoint
    return run


def test_state_train_kill_resume_eval(tmp_path):
    run = _check_round_trip(tmp_path, _tiny(tmp_path), kill_at=250, ckpt_step=200)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set()
    for f in run.glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(f))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    expected = {
        "charts/episodic_return",
        "charts/success_rate",
        "charts/collision_rate",
        "charts/episode_length",
        "reward/phase_start",
        "reward/phase_avoid",
        "reward/phase_align",
        "losses/actor_loss",
        "losses/critic_loss",
        "eval/success_rate",
    }
    assert expected <= tags
    terms = T.read_jsonl(run / "metrics.jsonl")[-1]["reward_terms"]
    assert terms and {f"reward/{k}" for k in terms} <= tags  # every reward term is logged
    # a trained model as an evaluate.Policy
    model, config = T.load_model(run)
    env = T.make_env(config.env_id, T.env_kwargs(config))
    obs, _ = env.reset(seed=T.EVAL_SEED_BASE)
    policy = T.TrainedPolicy(model)
    policy.reset(seed=0)
    action = policy(obs)
    assert action.shape == (6,) and np.all(np.abs(action) <= 1.0)
    np.testing.assert_array_equal(action, policy(obs))  # deterministic
    env.close()
    # `cfrs eval --policy RUN_DIR`: the run's own env, layouts disjoint from training
    from cfrs.cli import main as cli_main

    out = tmp_path / "cli_eval.json"
    assert (
        cli_main(
            [
                "eval",
                "--policy",
                str(run),
                "--episodes",
                "2",
                "--n-obstacles",
                "3",
                "--max-steps",
                "20",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    assert result["env_id"] == config.env_id and result["episodes"] == 2
    assert result["learning_aids"] == [] and result["finisher"] == "none"  # how it trained
    (trained,) = result["trained"]
    assert [trained[k] for k in ("algorithm", "reward", "obs_mode")] == ["ddpg", "cfrs", "state"]
    assert [r["seed"] for r in result["records"]] == [10_000_000, 10_000_001]
    assert all(r["steps"] <= 20 for r in result["records"])
    # a second resume of a finished run re-does nothing but the report
    mtime = (run / "model.zip").stat().st_mtime_ns
    T.train(T.TrainConfig(resume=run))
    assert (run / "model.zip").stat().st_mtime_ns == mtime


@pytest.mark.parametrize(
    "renderer", ["raycast", pytest.param("egl", marks=pytest.mark.slow)]
)  # egl renders RGB too (4 channels per camera) but takes ~20 s on two CPU cores
def test_rgbd_train_kill_resume_eval_without_replay(tmp_path, renderer):
    config = _tiny(
        tmp_path,
        obs_mode="rgbd",
        image_size=16,
        renderer=renderer,
        total_steps=160,
        learning_starts=40,
        checkpoint_every=80,
        eval_every=80,
        batch_size=4,
        net_arch=(32,),
        features_dim=32,
        buffer_size=400,
        save_replay_buffer=False,
        max_episode_steps=40,
    )
    _check_round_trip(tmp_path, config, kill_at=125, ckpt_step=80)


def test_sigkill_after_the_first_checkpoint_then_resume(tmp_path):
    """A real SIGKILL of a training process right after its first checkpoint, then --resume."""
    config = _tiny(tmp_path, total_steps=400, checkpoint_every=100, eval_every=0)
    from cfrs.configuration import to_toml

    (tmp_path / "c.toml").write_text(to_toml(config))
    code = (
        "from cfrs.configuration import build; from cfrs.experiments import train;"
        f"train.train(build(train.TrainConfig, {{'config': {str(tmp_path / 'c.toml')!r}}}))"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.time() + 300  # a loaded machine: the import alone can take a minute
        while time.time() < deadline and proc.poll() is None:
            runs = [p for p in tmp_path.iterdir() if p.is_dir()]
            if runs and T.list_checkpoints(runs[0] / "checkpoints"):
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    run = _only_run(tmp_path)
    last = T.list_checkpoints(run / "checkpoints")[-1][0]
    assert 100 <= last < 400 and not (run / "model.zip").exists()
    probe = _probe()
    T.train(T.TrainConfig(resume=run), callbacks=[probe])
    assert probe.start_step == last and probe.buffer_pos == last
    model, _ = T.load_model(run)
    assert model.num_timesteps == 400
    steps = [r["step"] for r in T.read_jsonl(run / "metrics.jsonl")]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert json.loads((run / "eval.json").read_text())["env_steps"] == 400


def _kill_at_training_end():
    """Raises Killed once `learn` has returned its last step: after the checkpoint at
    total_steps, before model.zip is written."""
    from stable_baselines3.common.callbacks import BaseCallback

    class KillAtEnd(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            raise Killed

    return KillAtEnd()


def _flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))


def test_a_run_killed_before_model_zip_finishes_and_a_damaged_checkpoint_falls_back(
    tmp_path, capsys
):
    import shutil

    from cfrs.agents import read_checkpoint
    from cfrs.agents.checkpoints import _decode

    config = _tiny(tmp_path / "out", total_steps=200, eval_every=0, final_eval_episodes=1)
    with pytest.raises(Killed):
        T.train(config, callbacks=[_kill_at_training_end()])
    run = _only_run(tmp_path / "out")
    assert [s for s, _ in T.list_checkpoints(run / "checkpoints")] == [100, 200]
    assert not (run / "model.zip").exists()
    copies = {}
    for name in ("damaged", "no_replay"):
        copies[name] = tmp_path / name / run.name
        shutil.copytree(run, copies[name])

    # The last checkpoint is the trained model: resume writes model.zip from it and finishes.
    probe = _probe()
    T.train(T.TrainConfig(resume=run), callbacks=[probe])
    assert not hasattr(probe, "start_step")  # nothing was trained again
    last = read_checkpoint(run / "checkpoints" / "step_0000000200.npz")
    final = read_checkpoint(run / "model.zip")
    assert final.num_timesteps == 200 and "train_seconds" not in final.meta
    assert final.meta["recovered_from"] == "checkpoints/step_0000000200.npz"
    saved, written = (_decode(c.state["policy"], c.arrays) for c in (last, final))
    assert all(np.array_equal(saved[k].numpy(), written[k].numpy()) for k in saved)
    assert json.loads((run / "eval.json").read_text())["env_steps"] == 200
    assert "wrote model.zip from checkpoints/step_0000000200.npz" in capsys.readouterr().err

    # A damaged newest checkpoint: moved aside, said so, and the older one (with its replay
    # buffer) is resumed from.
    damaged = copies["damaged"]
    _flip_a_byte(damaged / "checkpoints" / "step_0000000200.npz")
    probe = _probe()
    T.train(T.TrainConfig(resume=damaged), callbacks=[probe])
    err = capsys.readouterr().err
    assert "step_0000000200.npz: not a readable checkpoint (damaged?)" in err
    assert "moved it aside as step_0000000200.npz.damaged" in err
    assert "resuming from the older checkpoint step_0000000100.npz" in err
    assert (damaged / "checkpoints" / "step_0000000200.npz.damaged").is_file()
    assert probe.start_step == 100 and probe.buffer_pos == 100
    assert read_checkpoint(damaged / "model.zip").num_timesteps == 200
    steps = [r["step"] for r in T.read_jsonl(damaged / "metrics.jsonl")]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)

    # ... and a damaged replay file of that checkpoint: resumed without it, said so.
    no_replay = copies["no_replay"]
    _flip_a_byte(no_replay / "checkpoints" / "step_0000000200.npz")
    _flip_a_byte(no_replay / "checkpoints" / "replay_0000000100.npz")
    probe = _probe()
    T.train(T.TrainConfig(resume=no_replay), callbacks=[probe])
    assert "replay_0000000100.npz: not a readable checkpoint" in capsys.readouterr().err
    assert probe.start_step == 100 and probe.buffer_pos == 0
    assert probe.learning_starts == 100 + config.learning_starts
    assert read_checkpoint(no_replay / "model.zip").num_timesteps == 200

    # --resume applies the flags that are safe to change and refuses the others by name.
    from cfrs.cli import main as cli_main

    stored = (run / "config.toml").read_text()
    assert cli_main(["train", "--resume", str(run), "--learning-rate", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "cannot change --learning-rate 0.1 (the run has 0.003)" in err
    assert "may change only --total-steps" in err
    assert cli_main(["train", "--resume", str(run), "--total-steps", "150"]) == 2
    assert "total_steps: 150 is below the 200 steps" in capsys.readouterr().err
    assert (run / "config.toml").read_text() == stored  # a refused change is not written
    assert cli_main(["train", "--resume", str(run), "--total-steps", "300"]) == 0
    assert T.read_run_config(run).total_steps == 300
    assert read_checkpoint(run / "model.zip").num_timesteps == 300
    assert json.loads((run / "eval.json").read_text())["env_steps"] == 300


@pytest.mark.slow
def test_n_step_run_kill_resume_keeps_its_buffer(tmp_path):
    run = _check_round_trip(tmp_path, _tiny(tmp_path, n_steps=3), kill_at=250, ckpt_step=200)
    model, config = T.load_model(run)
    assert config.n_steps == 3 and model.n_steps == 3


def test_two_envs_in_subprocesses(tmp_path):
    config = _tiny(tmp_path, n_envs=2, total_steps=400, eval_every=0, checkpoint_every=200)
    run = T.train(config)
    model, _ = T.load_model(run)
    assert model.num_timesteps == 400
    assert json.loads((run / "eval.json").read_text())["episodes"] == 2


def test_tcp_actions_and_scripted_starts_train_and_evaluate_from_a(tmp_path):
    config = _tiny(
        tmp_path,
        total_steps=200,
        action_mode="tcp",
        scripted_starts=1.0,
        eval_every=0,
        checkpoint_every=0,
        final_eval_episodes=2,
    )
    assert T.default_exp_name(config) == "ddpg_cfrs_state_tcp_ss1"
    run = T.train(config)
    episodes = T.read_jsonl(run / "metrics.jsonl")
    assert episodes and all(e["scripted_start_steps"] >= 1 for e in episodes)
    # the evaluation env starts at A and keeps the run's action mode
    model, loaded = T.load_model(run)
    assert loaded.action_mode == "tcp" and loaded.scripted_starts == 1.0
    eval_env = T.make_env(loaded.env_id, T.env_kwargs(loaded))
    assert eval_env.unwrapped.action_mode == "tcp"
    _, info = eval_env.reset(seed=T.EVAL_SEED_BASE)
    assert "scripted_start_steps" not in info
    assert json.loads((run / "eval.json").read_text())["episodes"] == 2
    # `cfrs eval` of the run says it was trained with an aid
    from cfrs.experiments import evaluate

    result = evaluate.evaluate(evaluate.EvalConfig(policy=str(run), episodes=1, max_steps=3))
    assert result["learning_aids"] == ["ss1"] and result["trained"][0]["learning_aids"] == ["ss1"]


def test_demonstrations_train_resume_without_doubling_the_buffer(tmp_path):
    from cfrs.agents.demonstrations import record_demonstrations

    # a scripted reach takes ~46 steps: the episodes (and so the demonstrations) need room
    config = _tiny(
        tmp_path,
        algorithm="td3",
        demo_episodes=2,
        learning_starts=20,
        eval_every=0,
        max_episode_steps=80,
    )
    assert T.default_exp_name(config) == "td3_cfrs_state_demo2"
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(250)])
    run = _only_run(tmp_path)
    env = T.make_env(config.env_id, T.env_kwargs(config))
    demos, successes = record_demonstrations(env, 2, noise=config.demo_noise)
    assert successes == 2
    probe = _probe()
    T.train(T.TrainConfig(resume=run), callbacks=[probe])
    # the restored buffer starts with the demonstrations, then the run's own 200 steps,
    # and the resume did not add the demonstrations again
    n = len(demos)
    assert probe.start_step == 200 and probe.buffer_pos == n + 200
    assert np.array_equal(probe.actions[:n], np.stack([d["action"] for d in demos]))
    assert np.allclose(probe.rewards[:n], [d["reward"] for d in demos])
    model, loaded = T.load_model(run)
    assert type(model).__name__ == "TD3FromDemonstrations" and loaded.demo_episodes == 2
    assert json.loads((run / "eval.json").read_text())["demo_episodes"] == 2


def test_kill_before_the_first_checkpoint_restarts_in_the_same_folder(tmp_path):
    config = _tiny(
        tmp_path, total_steps=120, learning_starts=50, eval_every=0, final_eval_episodes=1
    )
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(90)])
    run = _only_run(tmp_path)
    assert T.list_checkpoints(run / "checkpoints") == [] and T.read_jsonl(run / "metrics.jsonl")
    probe = _probe()
    assert T.train(T.TrainConfig(resume=run), callbacks=[probe]) == run
    assert probe.start_step == 0
    steps = [r["step"] for r in T.read_jsonl(run / "metrics.jsonl")]
    assert steps == sorted(steps) and steps[-1] <= 120
    assert T.load_model(run)[0].num_timesteps == 120


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[2] / "configs").glob("*.toml")), ids=lambda p: p.name
)
def test_shipped_configs_load(path):
    from cfrs.configuration import load_toml

    config = from_dict(T.TrainConfig, load_toml(T.TrainConfig, path))
    assert config.total_steps >= 1000 and config.env_id.startswith("cfrs/Textile")


def test_agent_config_carries_every_learner_field():
    from cfrs.agents import AgentConfig

    config = T.TrainConfig(
        algorithm="td3",
        learning_rate=1e-4,
        batch_size=32,
        ou_sigma=0.3,
        net_arch=(32, 16),
        epsilon_decay_steps=5,
        seed=7,
        device="cpu",
    )
    agent = T.agent_config(config)
    for f in dataclasses.fields(AgentConfig):
        if f.name != "policy_kwargs":
            assert getattr(agent, f.name) == getattr(config, f.name), f.name
    assert T.agent_config(config, seed=9, learning_starts=3).seed == 9
    assert T.agent_config(config, seed=9, learning_starts=3).learning_starts == 3


def test_sbx_phase_goal_run_keeps_the_best_evaluation_and_resumes(tmp_path):
    config = _tiny(
        tmp_path,
        algorithm="td3",
        library="sbx",
        action_mode="tcp_task",
        phase_goals=True,
        noise="gaussian",
        keep_best=True,
        total_steps=300,
        eval_every=100,
        eval_episodes=2,
        final_eval_episodes=2,
        final_video=False,
    )
    assert T.default_exp_name(config) == "td3_cfrs_state_pg_tcptask"
    assert T.learning_aids(config) == []  # action space and reward choices, not aids
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(250)])
    run = _only_run(tmp_path)
    T.train(T.TrainConfig(resume=run))
    history = T.read_jsonl(run / "eval_history.jsonl")
    assert [h["step"] for h in history] == [100, 200, 300]
    scores = [h["success_rate"] - h["collision_rate"] for h in history]
    best_step = max(h["step"] for h, s in zip(history, scores, strict=True) if s == max(scores))
    from cfrs.agents import read_checkpoint

    final = read_checkpoint(run / "model.zip")
    assert final.meta["selected_step"] == best_step
    assert final.num_timesteps == 300  # the run counts as done; a resume does nothing more
    assert (run / "model_last.zip").is_file()
    result = json.loads((run / "eval.json").read_text())
    assert result["selected_step"] == best_step and result["learning_aids"] == []
    model, loaded = T.load_model(run)
    assert loaded.library == "sbx" and type(model).__module__.startswith("sbx")


def test_sbx_refuses_what_it_cannot_do():
    with pytest.raises(ConfigError, match="library: sbx takes state observations"):
        T.TrainConfig(library="sbx", obs_mode="rgbd")
    with pytest.raises(ConfigError, match="library"):
        T.TrainConfig(library="jax")


def test_the_newcomer_explanation_names_the_method_and_the_counts(tmp_path):
    pure = T.TrainConfig(algorithm="td3", library="sbx", phase_goals=True, total_steps=15000)
    result = {"successes": 19, "episodes": 20, "collisions": 1}
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "ep0000_seed10000000_success.mp4").write_bytes(b"")
    text = T._explanation(tmp_path, pure, result)
    assert "TD3 (sbx) with the CFRS reward and phase goals, 15000 env steps" in text
    assert "pure RL" in text and "19/20 reached the goal" in text and "1 collided" in text
    assert "ep0000_seed10000000_success.mp4" in text
    aided = T.TrainConfig(demo_episodes=5, algorithm="td3")
    assert "learning aids demo5 (not the paper's method)" in T._explanation(tmp_path, aided, result)
