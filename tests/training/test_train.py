"""`cfrs.training.train`: tiny-budget train -> kill -> resume -> eval round trips."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cfrs.configuration import ConfigError, build
from cfrs.policies.trained import TrainedPolicy
from cfrs.saved_runs.envs import env_kwargs, make_env
from cfrs.saved_runs.folder import KEEP_CHECKPOINTS, list_checkpoints, read_jsonl
from cfrs.saved_runs.models import load_model
from cfrs.saved_runs.train_config import (
    EVAL_SEED_BASE,
    TrainConfig,
    default_exp_name,
    learning_aids,
    read_run_config,
)
from cfrs.training import train as T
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


# ---- config, as train reads it --------------------------------------------------------------


def test_unreadable_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("total_steps = = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        build(TrainConfig, {"config": bad})
    with pytest.raises(ConfigError, match="cannot read"):
        build(TrainConfig, {"config": tmp_path / "missing.toml"})
    with pytest.raises(ConfigError, match=r"no config\.toml"):
        T.train(TrainConfig(resume=tmp_path))


def test_resolve_fills_the_automatic_fields():
    c = T.resolve(TrainConfig())
    assert c.exp_name == "ddpg_cfrs_state"
    assert c.max_episode_steps == PAPER["table5"]["max_steps"]  # the registry's limit
    assert c.buffer_size == 1_000_000
    servo = T.resolve(TrainConfig(finisher="servo", obs_mode="rgbd", image_size=16))
    assert servo.exp_name == "ddpg_cfrs_rgbd_servo"
    assert 1 <= servo.buffer_size <= 1_000_000


def test_an_explicit_exp_name_still_names_the_learning_aids():
    aided = T.resolve(TrainConfig(exp_name="ablation", finisher="servo", scripted_starts=0.5))
    assert aided.exp_name == "ablation_ss0.5_servo"
    named = T.resolve(TrainConfig(exp_name="mine_servo", finisher="servo"))
    assert named.exp_name == "mine_servo"  # already named: not twice
    assert T.resolve(TrainConfig(exp_name="pure")).exp_name == "pure"


# ---- end to end -----------------------------------------------------------------------------


def _tiny(out: Path, **kw) -> TrainConfig:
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
    return TrainConfig(**base)


def _check_round_trip(tmp_path: Path, config: TrainConfig, kill_at: int, ckpt_step: int):
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(kill_at)])
    run = _only_run(tmp_path)
    assert run.name.startswith(f"TextileReach-v0__{default_exp_name(config)}__3__")
    assert (run / "config.toml").is_file() and not (run / "model.zip").exists()
    steps = [s for s, _ in list_checkpoints(run / "checkpoints")]
    assert steps[-1] == ckpt_step and len(steps) <= KEEP_CHECKPOINTS
    before = read_jsonl(run / "metrics.jsonl")
    assert any(r["step"] > ckpt_step for r in before)  # episodes past the checkpoint, lost

    from cfrs.agents import read_checkpoint

    saved = read_checkpoint(run / "checkpoints" / f"step_{ckpt_step:010d}.npz")
    probe = _probe()
    T.train(TrainConfig(resume=run), callbacks=[probe])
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

    model, loaded_config = load_model(run)
    assert model.num_timesteps == config.total_steps  # not total_steps + ckpt_step
    assert loaded_config.total_steps == config.total_steps
    records = read_jsonl(run / "metrics.jsonl")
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
    assert [r["seed"] for r in result["records"]] == [EVAL_SEED_BASE, EVAL_SEED_BASE + 1]
    assert 0.0 <= result["success_ci95"][0] <= result["success_ci95"][1] <= 1.0
    assert (run / "learning_curve.png").stat().st_size > 10_000
    evals = read_jsonl(run / "eval_history.jsonl")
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
    terms = read_jsonl(run / "metrics.jsonl")[-1]["reward_terms"]
    assert terms and {f"reward/{k}" for k in terms} <= tags  # every reward term is logged
    # a trained model as a cfrs.policies.Policy
    model, config = load_model(run)
    env = make_env(config.env_id, env_kwargs(config))
    obs, _ = env.reset(seed=EVAL_SEED_BASE)
    policy = TrainedPolicy(model)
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
    # the run's own env and reward, not the eval command's defaults (reach, cfrs, state)
    assert [result["config"][k] for k in ("env", "reward", "obs_mode", "phase_goals")] == [None] * 4
    assert result["config"]["max_steps"] == 20
    assert [r["seed"] for r in result["records"]] == [10_000_000, 10_000_001]
    assert all(r["steps"] <= 20 for r in result["records"])
    assert json.loads((run / "eval.json").read_text())["n_obstacles"] == [config.n_obstacles]
    # a resume of a complete run changes nothing: not the model, not the final evaluation
    stamps = {f: (run / f).stat().st_mtime_ns for f in ("model.zip", "eval.json")}
    T.train(TrainConfig(resume=run))
    assert {f: (run / f).stat().st_mtime_ns for f in stamps} == stamps
    # killed during the final evaluation: the resume does it
    (run / "eval.json").unlink()
    T.train(TrainConfig(resume=run))
    assert (run / "eval.json").is_file() and (run / "model.zip").stat().st_mtime_ns == stamps[
        "model.zip"
    ]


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
        "from cfrs.configuration import build; from cfrs.training.train import train;"
        "from cfrs.saved_runs.train_config import TrainConfig;"
        f"train(build(TrainConfig, {{'config': {str(tmp_path / 'c.toml')!r}}}))"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.time() + 300  # a loaded machine: the import alone can take a minute
        while time.time() < deadline and proc.poll() is None:
            runs = [p for p in tmp_path.iterdir() if p.is_dir()]
            if runs and list_checkpoints(runs[0] / "checkpoints"):
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    run = _only_run(tmp_path)
    last = list_checkpoints(run / "checkpoints")[-1][0]
    assert 100 <= last < 400 and not (run / "model.zip").exists()
    probe = _probe()
    T.train(TrainConfig(resume=run), callbacks=[probe])
    assert probe.start_step == last and probe.buffer_pos == last
    model, _ = load_model(run)
    assert model.num_timesteps == 400
    steps = [r["step"] for r in read_jsonl(run / "metrics.jsonl")]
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
    assert [s for s, _ in list_checkpoints(run / "checkpoints")] == [100, 200]
    assert not (run / "model.zip").exists()
    copies = {}
    for name in ("damaged", "no_replay"):
        copies[name] = tmp_path / name / run.name
        shutil.copytree(run, copies[name])

    # The last checkpoint is the trained model: resume writes model.zip from it and finishes.
    probe = _probe()
    T.train(TrainConfig(resume=run), callbacks=[probe])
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
    T.train(TrainConfig(resume=damaged), callbacks=[probe])
    err = capsys.readouterr().err
    assert "step_0000000200.npz: not a readable checkpoint (damaged?)" in err
    assert "moved it aside as step_0000000200.npz.damaged" in err
    assert "resuming from the older checkpoint step_0000000100.npz" in err
    assert (damaged / "checkpoints" / "step_0000000200.npz.damaged").is_file()
    assert probe.start_step == 100 and probe.buffer_pos == 100
    assert read_checkpoint(damaged / "model.zip").num_timesteps == 200
    steps = [r["step"] for r in read_jsonl(damaged / "metrics.jsonl")]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)

    # ... and a damaged replay file of that checkpoint: resumed without it, said so.
    no_replay = copies["no_replay"]
    _flip_a_byte(no_replay / "checkpoints" / "step_0000000200.npz")
    _flip_a_byte(no_replay / "checkpoints" / "replay_0000000100.npz")
    probe = _probe()
    T.train(TrainConfig(resume=no_replay), callbacks=[probe])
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
    assert read_run_config(run).total_steps == 300
    assert read_checkpoint(run / "model.zip").num_timesteps == 300
    assert json.loads((run / "eval.json").read_text())["env_steps"] == 300


@pytest.mark.slow
def test_n_step_run_kill_resume_keeps_its_buffer(tmp_path):
    run = _check_round_trip(tmp_path, _tiny(tmp_path, n_steps=3), kill_at=250, ckpt_step=200)
    model, config = load_model(run)
    assert config.n_steps == 3 and model.n_steps == 3


def test_two_envs_in_subprocesses(tmp_path):
    config = _tiny(tmp_path, n_envs=2, total_steps=400, eval_every=0, checkpoint_every=200)
    run = T.train(config)
    model, _ = load_model(run)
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
    assert default_exp_name(config) == "ddpg_cfrs_state_tcp_ss1"
    run = T.train(config)
    episodes = read_jsonl(run / "metrics.jsonl")
    assert episodes and all(e["scripted_start_steps"] >= 1 for e in episodes)
    # the evaluation env starts at A and keeps the run's action mode
    model, loaded = load_model(run)
    assert loaded.action_mode == "tcp" and loaded.scripted_starts == 1.0
    eval_env = make_env(loaded.env_id, env_kwargs(loaded))
    assert eval_env.unwrapped.action_mode == "tcp"
    _, info = eval_env.reset(seed=EVAL_SEED_BASE)
    assert "scripted_start_steps" not in info
    assert json.loads((run / "eval.json").read_text())["episodes"] == 2
    # `cfrs eval` of the run says it was trained with an aid
    from cfrs.evaluation import evaluate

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
    assert default_exp_name(config) == "td3_cfrs_state_demo2"
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(250)])
    run = _only_run(tmp_path)
    env = make_env(config.env_id, env_kwargs(config))
    demos, successes = record_demonstrations(env, 2, noise=config.demo_noise)
    assert successes == 2
    probe = _probe()
    T.train(TrainConfig(resume=run), callbacks=[probe])
    # the restored buffer starts with the demonstrations, then the run's own 200 steps,
    # and the resume did not add the demonstrations again
    n = len(demos)
    assert probe.start_step == 200 and probe.buffer_pos == n + 200
    assert np.array_equal(probe.actions[:n], np.stack([d["action"] for d in demos]))
    assert np.allclose(probe.rewards[:n], [d["reward"] for d in demos])
    model, loaded = load_model(run)
    assert type(model).__name__ == "TD3FromDemonstrations" and loaded.demo_episodes == 2
    assert json.loads((run / "eval.json").read_text())["demo_episodes"] == 2


def test_kill_before_the_first_checkpoint_restarts_in_the_same_folder(tmp_path):
    config = _tiny(
        tmp_path, total_steps=120, learning_starts=50, eval_every=0, final_eval_episodes=1
    )
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(90)])
    run = _only_run(tmp_path)
    assert list_checkpoints(run / "checkpoints") == [] and read_jsonl(run / "metrics.jsonl")
    probe = _probe()
    assert T.train(TrainConfig(resume=run), callbacks=[probe]) == run
    assert probe.start_step == 0
    steps = [r["step"] for r in read_jsonl(run / "metrics.jsonl")]
    assert steps == sorted(steps) and steps[-1] <= 120
    assert load_model(run)[0].num_timesteps == 120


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
    assert default_exp_name(config) == "td3_cfrs_state_pg_tcptask"
    assert learning_aids(config) == []  # action space and reward choices, not aids
    with pytest.raises(Killed):
        T.train(config, callbacks=[_killer(250)])
    run = _only_run(tmp_path)
    T.train(TrainConfig(resume=run))
    history = read_jsonl(run / "eval_history.jsonl")
    assert [h["step"] for h in history] == [100, 200, 300]
    scores = [(h["success_rate"] - h["collision_rate"], h["mean_return"]) for h in history]
    best_step = max(h["step"] for h, s in zip(history, scores, strict=True) if s == max(scores))
    from cfrs.agents import read_checkpoint

    final = read_checkpoint(run / "model.zip")
    assert final.meta["selected_step"] == best_step
    assert final.num_timesteps == 300  # the run counts as done; a resume does nothing more
    assert (run / "model_last.zip").is_file()
    result = json.loads((run / "eval.json").read_text())
    assert result["selected_step"] == best_step and result["learning_aids"] == []
    model, loaded = load_model(run)
    assert loaded.library == "sbx" and type(model).__module__.startswith("sbx")


def test_keep_best_breaks_equal_rates_by_the_validation_return(tmp_path):
    """Seed 0 of the full task held 20 of 20 from 15k to 40k (RESULTS, "Every seed learns"):
    the return ranks tied rates, a higher rate outranks any return, and a resumed run reads
    its best back from eval_history.jsonl in the same order."""
    from cfrs.training.callbacks import PeriodicEval, _score

    def record(step, success, collision, ret):
        return {
            "step": step,
            "success_rate": success,
            "collision_rate": collision,
            "mean_return": ret,
        }

    history = [
        record(15000, 1.0, 0.0, 202.097),
        record(30000, 1.0, 0.0, 202.433),
        record(40000, 1.0, 0.0, 202.419),
        record(45000, 0.95, 0.0, 260.0),
        record(50000, 1.0, 0.05, 250.0),
    ]
    ranked = sorted(history, key=_score, reverse=True)
    assert [r["step"] for r in ranked] == [30000, 40000, 15000, 45000, 50000]
    path = tmp_path / "eval_history.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in history))
    resumed = PeriodicEval(TrainConfig(), 100, 2, path, best=(tmp_path / "best.npz", {}))
    assert resumed.best_score == (1.0, 202.433)
    assert PeriodicEval(TrainConfig(), 100, 2, path).best_score[0] == -float("inf")


def test_the_newcomer_explanation_names_the_method_and_the_counts(tmp_path):
    pure = TrainConfig(algorithm="td3", library="sbx", phase_goals=True, total_steps=15000)
    result = {"successes": 19, "episodes": 20, "collisions": 1}
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "ep0000_seed10000000_success.mp4").write_bytes(b"")
    text = T._explanation(tmp_path, pure, result)
    assert "TD3 (sbx) with the CFRS reward and phase goals, 15000 env steps" in text
    assert "pure RL" in text and "19/20 reached the goal" in text and "1 collided" in text
    assert "ep0000_seed10000000_success.mp4" in text
    aided = TrainConfig(demo_episodes=5, algorithm="td3")
    assert "learning aids demo5 (not the paper's method)" in T._explanation(tmp_path, aided, result)
    assert "detour" not in text and "configs/cfrs_return.toml" in text
    clutter = TrainConfig(env_id="cfrs/ClutteredReach-v0", phase_goals=True, total_steps=15000)
    filmed = {**result, "filmed": {"seed": 10000000, "success": True, "detour": True}}
    text = T._explanation(tmp_path, clutter, filmed)
    assert "(a detour: the blind route follower collides on this layout)" in text
    assert "configs/clutter_return.toml" in text


@pytest.mark.slow  # ~90 s on two loaded CPU cores: 300 rgbd steps, then two evaluations
def test_an_asymmetric_rgbd_run_names_its_aid_and_evaluates(tmp_path):
    """``asymmetric = true``: the run folder, eval.json and `cfrs eval` name the learning aid,
    and the deployed actor acts on the images alone (whatever critic_state holds)."""
    config = _tiny(
        tmp_path,
        obs_mode="rgbd",
        image_size=16,
        renderer="raycast",
        algorithm="td3",
        asymmetric=True,
        batch_size=4,
        net_arch=(32,),
        features_dim=32,
        buffer_size=300,
        save_replay_buffer=False,
        checkpoint_every=0,
        eval_every=0,
        final_eval_episodes=1,
    )
    run = T.train(config)
    assert "__td3_cfrs_rgbd_asymcritic__3__" in run.name
    stored = read_run_config(run)
    assert stored.asymmetric and learning_aids(stored) == ["asymcritic"]
    assert json.loads((run / "eval.json").read_text())["learning_aids"] == ["asymcritic"]

    model, loaded = load_model(run)
    env = make_env(loaded.env_id, env_kwargs(loaded))
    obs, _ = env.reset(seed=EVAL_SEED_BASE)
    env.close()
    policy = TrainedPolicy(model)
    blind = dict(obs, critic_state=np.zeros_like(obs["critic_state"]))
    np.testing.assert_array_equal(policy(blind), policy(obs))

    from cfrs.cli import main as cli_main

    out = tmp_path / "cli_eval.json"
    argv = ["eval", "--policy", str(run), "--episodes", "2", "--max-steps", "20"]
    assert cli_main([*argv, "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["episodes"] == 2 and result["learning_aids"] == ["asymcritic"]
    assert result["trained"][0]["learning_aids"] == ["asymcritic"]


def test_the_cluttered_final_video_films_a_detour_the_blind_route_would_not_make():
    """final_video in the cluttered cell: the first success on a layout where the blind route
    follower collides, over an earlier success where it does not."""
    config = TrainConfig(env_id="cfrs/ClutteredReach-v0", phase_goals=True, n_obstacles=7)
    seeds = range(20_000_000, 20_000_012)
    from cfrs.saved_runs.envs import env_factory

    env = env_factory(config, monitor=False)()
    outcome = {s: T._blind_route_collides(env, s) for s in seeds}
    env.close()
    blocked = [s for s in seeds if outcome[s]]
    clear = [s for s in seeds if not outcome[s]]
    assert blocked and clear  # at 7 obstacles the follower collides on about half
    records = [
        {"seed": clear[0], "success": True},
        {"seed": blocked[0], "success": True},
        {"seed": blocked[-1], "success": False},
    ]
    assert T._episode_to_film(config, records) == {
        "seed": blocked[0],
        "success": True,
        "detour": True,
    }
    assert T._episode_to_film(config, records[:1])["seed"] == clear[0]
    assert T._episode_to_film(config, records[:1])["detour"] is False
    failed = [{"seed": clear[1], "success": False}, {"seed": blocked[0], "success": False}]
    assert T._episode_to_film(config, failed) == {
        "seed": clear[1],
        "success": False,
        "detour": False,
    }
