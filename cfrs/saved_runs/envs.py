"""The envs of a run, built from its `TrainConfig`: training, evaluation, vectorised; and the
names of the cell env ids (`resolve_env_id`, `env_segments`, `in_cell`).

Training, the periodic and final evaluations, `cfrs eval` of a run and the loaded models all
build their env here, so a run is always evaluated in the env it was trained in.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import gymnasium as gym

from cfrs.configuration import ConfigError
from cfrs.fuzzy import PHASES
from cfrs.saved_runs.train_config import STAGES, TrainConfig


def env_segments() -> dict[str, str]:
    """The segment of every registered cell env id (from its registered kwargs)."""
    from cfrs.envs import ENV_IDS

    return {env_id: gym.spec(env_id).kwargs["segment"] for env_id in ENV_IDS}


def resolve_env_id(env: str) -> str:
    """The registered env id of an id or a segment name ('reach' -> 'cfrs/TextileReach-v0')."""
    from cfrs.envs import ENV_IDS

    if env in ENV_IDS:
        return env
    by_segment: dict[str, str] = {}
    for env_id, segment in env_segments().items():  # the paper cell's ids come first
        by_segment.setdefault(segment, env_id)
    if env in by_segment:
        return by_segment[env]
    known = f"{', '.join(ENV_IDS)} or {', '.join(by_segment)}"
    raise ConfigError(f"unknown env {env!r}; one of {known}")


def in_cell(env_id: str, cell: str | None) -> str:
    """The id of ``env_id``'s segment in ``cell`` (None: ``env_id`` itself)."""
    if cell is None:
        return env_id
    prefix = "cfrs/Cluttered" if cell == "cluttered" else "cfrs/Textile"
    name = env_id.removeprefix("cfrs/Textile").removeprefix("cfrs/Cluttered")
    return prefix + name


class EpisodeStats(gym.Wrapper):
    """Adds ``info["episode_stats"]`` at the end of each episode (wrap right over the TimeLimit).

    Record: return, length (env steps), success, collision, truncated, stage, failure, the
    mean of every reward term over the episode's steps, and the fraction of steps whose
    dominant CFRS phase was start / avoid / align.
    """

    def reset(self, **kwargs):
        self._return, self._length = 0.0, 0
        self._terms: dict[str, float] = {}
        self._phases = dict.fromkeys(PHASES, 0)
        obs, info = self.env.reset(**kwargs)
        self._scripted_start = int(info.get("scripted_start_steps", 0))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self._length += 1
        for key, value in info.get("reward_terms", {}).items():
            self._terms[key] = self._terms.get(key, 0.0) + float(value)
        phase = info.get("phase")
        if phase in self._phases:
            self._phases[phase] += 1
        if terminated or truncated:
            n = max(self._length, 1)
            info = dict(info)
            info["episode_stats"] = {
                "return": self._return,
                "length": self._length,
                "success": bool(info.get("is_success", False)),
                "collision": bool(info.get("collision", False)),
                "truncated": bool(truncated and not terminated),
                "stage": info.get("stage"),
                "failure": info.get("failure"),
                "reward_terms": {k: v / n for k, v in self._terms.items()},
                "phases": {k: v / n for k, v in self._phases.items()},
                "scripted_start_steps": self._scripted_start,
                "final_e_pos": float(info.get("e_pos", float("nan"))),
                "final_e_rot": float(info.get("e_rot", float("nan"))),
            }
        return obs, reward, terminated, truncated, info


def env_kwargs(config: TrainConfig) -> dict[str, Any]:
    """The ``gym.make`` keyword arguments of `config`'s env."""
    kwargs: dict[str, Any] = {
        "obs_mode": config.obs_mode,
        "reward": config.reward,
        "n_obstacles": config.n_obstacles,
    }
    cell = config.cell or ("cluttered" if config.env_id.startswith("cfrs/Cluttered") else None)
    if cell is not None:  # explicit, so a chain built on the full task's id keeps the cell
        kwargs["cell"] = cell
    if config.obstacles != "nearest":
        kwargs["obstacles"] = config.obstacles
    if config.planned_route:
        kwargs["planned_route"] = True
    if config.reward_route != "straight":
        kwargs["reward_route"] = config.reward_route
    if config.action_mode != "joint":
        kwargs["action_mode"] = config.action_mode
    if config.leg_frame_stages:
        kwargs["leg_frame_stages"] = tuple(config.leg_frame_stages)
    if config.stage_step_limits:
        kwargs["stage_step_limits"] = dict(zip(STAGES, config.stage_step_limits, strict=True))
    if config.align_step_scale != 1.0:
        kwargs["align_step_scale"] = config.align_step_scale
    if config.align_step_clamp:
        kwargs["align_step_clamp"] = True
    if config.phase_goals:
        kwargs["phase_goals"] = True
        if config.phase_route is not None:
            kwargs["phase_route"] = str(config.phase_route)
    if config.obs_mode == "rgbd":
        kwargs.update(
            camera_width=config.image_size,
            camera_height=config.image_size,
            renderer=config.renderer,
        )
        if config.asymmetric:  # the state vector for the critic (`cfrs.agents.asymmetric`)
            kwargs["critic_state"] = True
    if config.max_episode_steps is not None:
        kwargs["max_episode_steps"] = config.max_episode_steps
    return kwargs


def make_env(
    env_id: str,
    kwargs: dict[str, Any],
    finisher: str = "none",
    monitor: bool = False,
    scripted_starts: float = 0.0,
) -> gym.Env:
    """gym.make (+ ScriptedStarts) + EpisodeStats (+ ServoFinisher) (+ SB3 Monitor).

    Module level, so SubprocVecEnv can pickle it. `scripted_starts` is for training envs only.
    """
    import cfrs.envs  # noqa: F401  (registers the ids in a fresh subprocess)

    env = gym.make(env_id, **kwargs)
    if scripted_starts > 0:
        from cfrs.envs.curriculum import ScriptedStarts

        env = ScriptedStarts(env, scripted_starts)
    env = EpisodeStats(env)
    if finisher == "servo":
        from cfrs.agents.finisher import ServoFinisher

        env = ServoFinisher(env)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env)
    return env


def env_factory(
    config: TrainConfig, monitor: bool, training: bool = False
) -> Callable[[], gym.Env]:
    """A picklable factory of `config`'s env (`make_env`); only `training` envs get the
    scripted starts."""
    starts = config.scripted_starts if training else 0.0
    return partial(make_env, config.env_id, env_kwargs(config), config.finisher, monitor, starts)


def make_vec_env(config: TrainConfig):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factories = [env_factory(config, monitor=True, training=True) for _ in range(config.n_envs)]
    if config.n_envs == 1:
        return DummyVecEnv(factories)
    return SubprocVecEnv(factories, start_method="forkserver")
