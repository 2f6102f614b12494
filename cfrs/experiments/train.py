"""`cfrs train`: train DDPG (the paper's Algorithm 1), TD3 or SAC on a textile-cell env.

One run is one folder ``{out}/{env}__{exp_name}__{seed}__{YYYYmmdd-HHMMSS}`` holding

=====================  ======================================================================
config.toml            the resolved `TrainConfig` (written first; read back by ``--resume``)
events.out.tfevents.*  TensorBoard: charts/ (episodic_return, episode_length, SPS,
                       noise_scale; success_rate and collision_rate over the last 100
                       episodes), reward/ (episode mean of every reward term;
                       phase_start/avoid/align occupancy), losses/ (SB3's actor/critic
                       losses), eval/ (periodic evaluation), rollout/ (SB3's)
metrics.jsonl          one JSON record per finished training episode (env step, return,
                       success, collision, length, reward-term means, phase occupancy)
eval_history.jsonl     periodic evaluations (every `eval_every` steps, `eval_episodes`)
checkpoints/           ``step_<N>.npz`` (+ ``replay_<N>.npz``), the last two kept
model.zip              the final model (same safe format as a checkpoint, see below)
eval.json              final evaluation on held-out seeds with 95 % Wilson intervals
learning_curve.png     success / collision rate and return against env steps
=====================  ======================================================================

Seeds: training resets draw layouts from the env's generator seeded with ``seed + rank``
(``seed`` < 10 000 000); periodic evaluations use seeds 20 000 000 + k, the final evaluation
10 000 000 + k, so neither shares a seed with training.

Checkpoints and ``model.zip`` are `cfrs.agents.checkpoints` archives: NumPy arrays and JSON
only, read with ``allow_pickle=False``, so loading one never executes code from the file
(SB3's own ``.zip`` is cloudpickle and is not used). `load_model` rebuilds the model from the
stored config and copies the arrays in. ``model.zip`` is therefore not an SB3 ``.zip``:
load it with `load_model`, not ``DDPG.load``.

Resume (``--resume RUN_DIR``): the run's own config.toml is used. Of the other flags (and a
``--config`` file's values), those in `RESUME_CHANGES` are applied and written to config.toml
(e.g. ``--total-steps`` to extend a run); any other that differs from the run's own value is
refused by name (`resume_config`). The newest checkpoint is restored
(weights, optimizers, step and update counters; the replay buffer when
`save_replay_buffer`), the step counter continues (``reset_num_timesteps=False``), and
metrics.jsonl / eval_history.jsonl / TensorBoard (``purge_step``) are cut back to the
checkpoint, so a run killed at any moment (SIGKILL included) loses at most one checkpoint
interval. Without a saved replay buffer the resumed run collects `learning_starts` fresh
random steps before learning again. Every resume reseeds the training envs and SB3's
generators with ``seed + step`` so the resumed part does not replay the first episodes.
A resume always finishes: killed after its last checkpoint but before ``model.zip``, the run
writes ``model.zip`` from that checkpoint; a checkpoint (or ``model.zip``) that cannot be read
is moved aside as ``*.damaged`` with a warning, and the older checkpoint is used; an
unreadable replay file is skipped with a warning (the run then starts learning again after
`learning_starts` fresh steps).

Episodes: ``step`` in metrics.jsonl is SB3's ``num_timesteps`` (agent decisions);
``length`` counts env steps, which differ only with the servo finisher (one agent decision
then covers the servo's steps).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from functools import partial
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from cfrs.atomic import atomic_savefig, atomic_write_text
from cfrs.configuration import ConfigError, from_dict, load_toml, non_finite_fields, to_toml
from cfrs.experiments.evaluate import outcome_rates

EVAL_SEED_BASE = 10_000_000
"""Final evaluation episode k uses seed EVAL_SEED_BASE + k (training seeds stay below)."""
VALIDATION_SEED_BASE = 20_000_000
"""Periodic evaluation episode k uses seed VALIDATION_SEED_BASE + k."""
KEEP_CHECKPOINTS = 2
"""Checkpoints (and replay files) kept on disk."""
RATE_WINDOW = 100
"""Episodes in the rolling success / collision rates of charts/."""
LOG_EVERY = 1000
"""Env steps between TensorBoard dumps (besides one at every episode end)."""
PHASES = ("start", "avoid", "align")


@dataclass(frozen=True)
class TrainConfig:
    """Train an agent on a textile-cell env (Zhao et al. 2024, Algorithm 1 / Table 5)."""

    env_id: str = "cfrs/TextileReach-v0"
    """Gymnasium id: cfrs/TextileReach-v0, cfrs/TextileTransfer-v0, cfrs/TextileReturn-v0
    or cfrs/TextileFull-v0."""
    reward: Literal["urs", "ufrs", "cfrs"] = "cfrs"
    """Reward system: urs (Eq. 2), ufrs (one rule base) or cfrs (the cascade)."""
    obs_mode: Literal["state", "rgbd"] = "state"
    """state: the 63-dim hand-crafted state (MLP); rgbd: three RGB-D cameras + joints (CNN)."""
    algorithm: Literal["ddpg", "td3", "sac"] = "ddpg"
    """Learner: ddpg (the paper's), td3 or sac."""
    library: Literal["sb3", "sbx"] = "sb3"
    """sb3 (Stable-Baselines3, PyTorch; every feature) or sbx (Stable-Baselines-Jax: the same
    algorithms 1.4x (TD3) to 1.9x (SAC) faster per second on a CPU; state observations, no
    demonstrations)."""
    total_steps: int = 400_000
    """Env steps (agent decisions) to train for; the paper trains 400 k iterations."""
    seed: int = 1
    """Seed of networks, exploration and training layouts (0 <= seed < 10 000 000)."""
    n_envs: int = 1
    """Parallel training envs; > 1 runs them in subprocesses (SubprocVecEnv, forkserver)."""
    n_obstacles: int = 3
    """Boxes on the table (the paper uses 3-7)."""
    image_size: int = 64
    """Camera width = height in pixels for obs_mode rgbd (the Kinect's 640 x 480 is too big)."""
    renderer: Literal["egl", "raycast"] = "egl"
    """rgbd renderer: egl (RGB + depth, OpenGL) or raycast (depth only, no OpenGL)."""
    max_episode_steps: int | None = None
    """Time limit per episode; None keeps the registry's 2000 (Table 5)."""
    device: str = "auto"
    """Torch device: auto (CUDA where present), cpu, cuda, cuda:1, ..."""
    torch_threads: int = 1
    """Torch CPU threads (0: torch's default). One is fastest for these small batches on a
    shared CPU: measured 100 vs 6 env steps/s with two threads on a loaded 2-core machine."""
    learning_rate: float = 0.003
    """Adam learning rate of actor and critic (Table 5: 0.003)."""
    gamma: float = 0.99
    """Discount factor (Table 5)."""
    tau: float = 0.005
    """Soft target-update factor (Table 5)."""
    batch_size: int = 64
    """Mini-batch size (Table 5)."""
    buffer_size: int | None = None
    """Replay capacity in transitions; None: min(1e6, buffer_ram_fraction of free RAM)."""
    buffer_ram_fraction: float = 0.5
    """Largest fraction of the available RAM an automatic replay buffer may take."""
    learning_starts: int = 1000
    """Env steps of uniformly random actions before learning starts."""
    ou_theta: float = 0.2
    """OU noise mean-reversion rate (Table 5: theta = 0.2, mu = 0)."""
    ou_sigma: float = 0.2
    """OU noise diffusion per unit of the normalised action."""
    noise: Literal["ou", "gaussian"] = "ou"
    """Exploration noise of ddpg/td3: ou (Table 5) or gaussian (independent per step, the
    TD3 paper's), both scaled by the epsilon decay."""
    gaussian_sigma: float = 0.1
    """Standard deviation of the gaussian noise per unit of the normalised action."""
    epsilon: float = 0.9
    """Exploring factor (Table 5): the noise scale is epsilon ** (step / epsilon_decay_steps)."""
    epsilon_decay_steps: int = 40_000
    """Env steps per factor of epsilon in the noise-scale decay (1.0 at step 0)."""
    net_arch: tuple[int, ...] = (400, 300)
    """Hidden layer sizes of actor and critic."""
    features_dim: int = 256
    """Output size of the rgbd feature extractor."""
    checkpoint_every: int = 10_000
    """Env steps between checkpoints (0: none); the last two are kept."""
    save_replay_buffer: bool = True
    """Store the replay buffer with each checkpoint (rgbd buffers take GBs)."""
    eval_every: int = 20_000
    """Env steps between periodic evaluations on held-out seeds (0: none)."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation (deterministic policy)."""
    final_eval_episodes: int = 100
    """Episodes of the final evaluation written to eval.json (0: skip)."""
    final_video: bool = False
    """After the final evaluation, film its first successful episode (or its first episode,
    if none succeeded) into videos/ of the run folder (`cfrs eval --video`)."""
    explain: bool = False
    """Print a newcomer's reading of the results and what to run next (`make demo`)."""
    keep_best: bool = False
    """Model selection: model.zip is the periodic-evaluation model with the best success
    rate minus collision rate (the latest among equals), saved as best.npz when it is
    evaluated; the last model is kept as model_last.zip. Validation seeds (20 000 000 + k)
    are disjoint from the final evaluation's, so eval.json stays a held-out estimate.
    Guards against TD3's late collapses (benchmarks/RESULTS.md)."""
    action_mode: Literal["joint", "tcp", "tcp_task", "tcp_leg"] = "joint"
    """joint: the paper's six joint-target deltas (up to 0.05 rad a step); tcp: a TCP twist
    (up to 2 cm and 0.05 rad a step) turned into joint deltas by the env's Jacobian;
    tcp_task: a TCP step (up to 2 cm) and a tool tilt about the goal orientation bounded by
    2.3 deg (the env holds the orientation the task needs); tcp_leg: tcp_task
    with the step, the route vectors and nearest_dir in the active leg's frame, so one action
    means "forward along the leg" on every leg (benchmarks/RESULTS.md)."""
    phase_goals: bool = False
    """Give each segment a route of phase goals (lift-off, via points past the obstacles,
    goal; `cfrs.envs.phase_goals`) with a latched phase and a staged potential. Part of the
    reward, not a learning aid: the policy sees only its latched phase and the vector to the
    active goal, which a controller knows of its own route."""
    align_step_scale: float = 1.0
    """TCP step in the align phase (the last leg, within ~10 cm of the goal) as a fraction of
    the full step (tcp and tcp_task actions): a finer step there lets a deterministic policy
    settle inside the 10 mm success radius (benchmarks/RESULTS.md)."""
    phase_route: Path | None = None
    """A TOML file of your own phase goals per stage (`cfrs.envs.phase_goals.load_routes`);
    unset: the scripted planner's route. Only with phase_goals."""
    scripted_starts: float = 0.0
    """Fraction of training episodes that begin part-way along the scripted path
    (`cfrs.envs.curriculum.ScriptedStarts`); evaluation always starts at A. Privileged: runs
    with it are named _ss and reported apart from the paper-faithful ones."""
    layer_norm: bool = False
    """LayerNorm in the critics' hidden layers (library sbx only): steadier Q targets on the
    long routes of the transfer and the full task."""
    n_steps: int = 1
    """n-step TD targets (SB3's NStepReplayBuffer), state observations only; 1 is the paper's
    one-step DDPG target. Longer targets carry the success bonus back along a ~46-step path
    in fewer updates."""
    demo_episodes: int = 0
    """Scripted demonstration episodes (ddpg/td3, joint actions): put in the replay buffer,
    and the actor gets a behaviour-cloning term (`cfrs.agents.demonstrations`,
    DDPGfD-style). Privileged: runs with it are named _demo{N} and reported apart."""
    demo_bc_weight: float = 1.0
    """Weight of the cloning term against the normalised Q term (only with demo_episodes)."""
    demo_bc_decay_steps: int = 0
    """Env steps over which the cloning weight falls linearly to 0 (0: constant). After it the
    actor learns from its reward alone: what it keeps of the demonstrations it keeps for
    that reward."""
    demo_noise: float = 0.3
    """Std of the Gaussian noise added to the demonstrator's executed actions (normalised
    units); the labels stay clean, so the demonstrations show how to get back onto the path
    (DART). 0 records clean demonstrations, which an MLP clones badly (see RESULTS.md)."""
    demo_q_filter: bool = False
    """Clone only where the critic rates the demonstrated action above the actor's (Nair et
    al. 2018); off by default: a young critic overrates its actor's actions and the filter
    then drops nearly every demonstration (see `cfrs.agents.demonstrations`)."""
    finisher: Literal["none", "servo"] = "none"
    """servo: a Jacobian servo takes over within 50 mm / 10 deg of the goal (privileged state;
    a different method, reported separately); none: the policy alone (the paper's)."""
    out: Path = Path("runs")
    """Folder that receives the run folder."""
    exp_name: str | None = None
    """Experiment name in the run folder; None: {algorithm}_{reward}_{obs_mode}[_servo]."""
    resume: Path | None = None
    """Run folder to continue from its last checkpoint (its config.toml is used; of the
    other flags only those in RESUME_CHANGES, e.g. total_steps, may change)."""
    progress_bar: bool = True
    """Show a tqdm progress bar on stderr."""

    def __post_init__(self) -> None:
        from cfrs.envs import ENV_IDS

        def need(name: str, ok: bool, expected: str) -> None:
            if not ok:
                raise ConfigError(f"{name}: must be {expected}, got {getattr(self, name)!r}")

        for name, choices in (
            ("reward", ("urs", "ufrs", "cfrs")),
            ("obs_mode", ("state", "rgbd")),
            ("algorithm", ("ddpg", "td3", "sac")),
            ("renderer", ("egl", "raycast")),
            ("finisher", ("none", "servo")),
            ("action_mode", ("joint", "tcp", "tcp_task", "tcp_leg")),
            ("library", ("sb3", "sbx")),
            ("noise", ("ou", "gaussian")),
        ):
            if getattr(self, name) not in choices:
                raise ConfigError(
                    f"{name}: {getattr(self, name)!r} is not one of {', '.join(choices)}"
                )
        if self.env_id not in ENV_IDS:
            raise ConfigError(f"env_id: unknown env {self.env_id!r}; one of {', '.join(ENV_IDS)}")
        for name in non_finite_fields(self):
            need(name, False, "a finite number")
        need("total_steps", self.total_steps >= 1, ">= 1")
        need("seed", 0 <= self.seed < EVAL_SEED_BASE - 1000, "in [0, 9 999 000)")
        need("n_envs", 1 <= self.n_envs <= 256, "in 1..256")
        need("n_obstacles", 0 <= self.n_obstacles <= 10, "in 0..10")
        need("image_size", 8 <= self.image_size <= 4096, "in 8..4096")
        need(
            "max_episode_steps",
            self.max_episode_steps is None or self.max_episode_steps >= 1,
            ">= 1 or unset",
        )
        need("torch_threads", self.torch_threads >= 0, ">= 0")
        need("learning_rate", self.learning_rate > 0, "> 0")
        need("gamma", 0 < self.gamma <= 1, "in (0, 1]")
        need("tau", 0 < self.tau <= 1, "in (0, 1]")
        need("batch_size", self.batch_size >= 1, ">= 1")
        need("buffer_size", self.buffer_size is None or self.buffer_size >= 1, ">= 1 or unset")
        need("buffer_ram_fraction", 0 < self.buffer_ram_fraction <= 1, "in (0, 1]")
        need("learning_starts", self.learning_starts >= 0, ">= 0")
        need("ou_theta", self.ou_theta >= 0, ">= 0")
        need("ou_sigma", self.ou_sigma >= 0, ">= 0")
        need("gaussian_sigma", self.gaussian_sigma >= 0, ">= 0")
        need("epsilon", 0 < self.epsilon <= 1, "in (0, 1]")
        need("epsilon_decay_steps", self.epsilon_decay_steps >= 1, ">= 1")
        need("net_arch", len(self.net_arch) > 0 and min(self.net_arch) >= 1, "positive sizes")
        need("features_dim", self.features_dim >= 1, ">= 1")
        need("checkpoint_every", self.checkpoint_every >= 0, ">= 0")
        need("eval_every", self.eval_every >= 0, ">= 0")
        need("eval_episodes", self.eval_episodes >= 0, ">= 0")
        need("final_eval_episodes", self.final_eval_episodes >= 0, ">= 0")
        need("align_step_scale", 0 < self.align_step_scale <= 1, "in (0, 1]")
        need("scripted_starts", 0.0 <= self.scripted_starts <= 1.0, "in [0, 1]")
        need("n_steps", self.n_steps >= 1, ">= 1")
        if self.n_steps > 1 and self.obs_mode == "rgbd":
            raise ConfigError(
                "n_steps: n-step returns need obs_mode 'state' (SB3 has no n-step buffer for "
                "the rgbd Dict observations)"
            )
        need("demo_episodes", self.demo_episodes >= 0, ">= 0")
        need("demo_bc_weight", self.demo_bc_weight >= 0, ">= 0")
        need("demo_noise", 0 <= self.demo_noise <= 2, "in [0, 2]")
        need("demo_bc_decay_steps", self.demo_bc_decay_steps >= 0, ">= 0")
        if self.demo_episodes > 0 and self.algorithm == "sac":
            raise ConfigError("demo_episodes: demonstrations need algorithm ddpg or td3, not sac")
        if self.phase_route is not None:
            from cfrs.envs.phase_goals import PhaseGoalError, load_routes

            if not self.phase_goals:
                raise ConfigError("phase_route: set phase_goals = true to use it")
            try:
                load_routes(self.phase_route)
            except PhaseGoalError as exc:
                raise ConfigError(f"phase_route: {exc}") from None
        if self.library == "sbx" and (self.obs_mode != "state" or self.demo_episodes > 0):
            raise ConfigError(
                "library: sbx takes state observations and no demonstrations "
                f"(obs_mode {self.obs_mode!r}, demo_episodes {self.demo_episodes}); use sb3"
            )
        if self.demo_episodes > 0 and self.action_mode != "joint":
            raise ConfigError(
                "demo_episodes: demonstrations need action_mode 'joint' (the scripted "
                f"controller commands joint targets), got {self.action_mode!r}"
            )
        if self.exp_name is not None and (
            not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", self.exp_name) or "__" in self.exp_name
        ):
            raise ConfigError(
                f"exp_name: {self.exp_name!r} must be letters, digits and _ . + - without '__'"
            )


# ---- config helpers -------------------------------------------------------------------------


def config_dict(config: TrainConfig) -> dict[str, Any]:
    """JSON-able field values (Paths as strings, tuples as lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, Path):
            value = str(value)
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    return out


def learning_aids(config: TrainConfig) -> list[str]:
    """The privileged learning aids of a run, as its folder names them; [] is the paper's
    method (pure RL from the policy's own observations). TCP-twist actions are a choice of
    action space (the paper says only "6 motion-space actions"), and phase goals are part of
    the reward: neither is an aid, both are named in the run folder (`default_exp_name`)."""
    aids = []
    if config.scripted_starts > 0:
        aids.append(f"ss{config.scripted_starts:g}")
    if config.demo_episodes > 0:
        aids.append(f"demo{config.demo_episodes}")
    if config.finisher == "servo":
        aids.append("servo")
    return aids


def run_exp_name(config: TrainConfig) -> str:
    """The experiment name of the run folder: `exp_name` (or `default_exp_name`), with each
    learning aid it does not name appended, so an aided run never reads as pure RL."""
    exp_name = config.exp_name or default_exp_name(config)
    unnamed = [aid for aid in learning_aids(config) if aid not in exp_name.split("_")]
    return "_".join([exp_name, *unnamed])


def default_exp_name(config: TrainConfig) -> str:
    choices = ["pg"] if config.phase_goals else []
    if config.action_mode != "joint":
        choices.append(config.action_mode.replace("_", ""))
    return "_".join(
        [f"{config.algorithm}_{config.reward}_{config.obs_mode}", *choices, *learning_aids(config)]
    )


def agent_config(config: TrainConfig, seed: int | None = None, learning_starts: int | None = None):
    """The learner's half of `config` (`cfrs.agents.AgentConfig`): every AgentConfig field
    that `TrainConfig` also has, by name (``policy_kwargs`` is not a file setting)."""
    from cfrs.agents import AgentConfig

    shared = {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(AgentConfig)
        if f.name != "policy_kwargs"
    }
    if seed is not None:
        shared["seed"] = seed
    if learning_starts is not None:
        shared["learning_starts"] = learning_starts
    return AgentConfig(**shared)


def read_run_config(run_dir: str | Path) -> TrainConfig:
    """The TrainConfig stored in a run folder's config.toml."""
    path = Path(run_dir) / "config.toml"
    if not path.is_file():
        raise ConfigError(f"resume: {run_dir} is not a run folder (no config.toml)")
    return from_dict(TrainConfig, load_toml(TrainConfig, path), source=str(path))


RESUME_CHANGES = (
    "total_steps",
    "checkpoint_every",
    "final_eval_episodes",
    "final_video",
    "explain",
    "progress_bar",
    "device",
    "torch_threads",
)
"""Fields a ``--resume`` may change: the length of the run, its checkpoint interval, the final
report, and where it computes. Every other field shapes what is learned (the env, the
learner, the seeds, the periodic evaluations that keep_best compares) and stays the run's."""


def resume_config(run_dir: str | Path, changes: dict[str, Any] | None = None) -> TrainConfig:
    """The run's stored config with `changes` (field -> value, e.g. the flags given with
    ``--resume``) applied where `RESUME_CHANGES` allows; any other change is refused by name.
    (`train` writes the changed config to the run's config.toml, so a later resume keeps it.)"""
    run_dir = Path(run_dir)
    stored = read_run_config(run_dir)
    if stored.buffer_size is None:
        raise ConfigError(f"{run_dir}/config.toml: buffer_size must be resolved")
    changes = dict(changes or {})
    if changes.get("exp_name") is not None:  # compared as the folder names it
        changes["exp_name"] = run_exp_name(
            dataclasses.replace(stored, exp_name=changes["exp_name"])
        )
    changed = {k: v for k, v in changes.items() if k != "resume" and v != getattr(stored, k)}
    refused = [k for k in changed if k not in RESUME_CHANGES]
    if refused:
        what = "; ".join(
            f"--{k.replace('_', '-')} {changed[k]!r} (the run has {getattr(stored, k)!r})"
            for k in refused
        )
        allowed = ", ".join(f"--{k.replace('_', '-')}" for k in RESUME_CHANGES)
        raise ConfigError(
            f"resume: {run_dir} cannot change {what}; a resume may change only {allowed} "
            "(start a new run for the others)"
        )
    return dataclasses.replace(stored, **changed) if changed else stored


# ---- envs -------------------------------------------------------------------------------------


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
    kwargs: dict[str, Any] = {
        "obs_mode": config.obs_mode,
        "reward": config.reward,
        "n_obstacles": config.n_obstacles,
    }
    if config.action_mode != "joint":
        kwargs["action_mode"] = config.action_mode
    if config.align_step_scale != 1.0:
        kwargs["align_step_scale"] = config.align_step_scale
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


def _env_factory(
    config: TrainConfig, monitor: bool, training: bool = False
) -> Callable[[], gym.Env]:
    starts = config.scripted_starts if training else 0.0
    return partial(make_env, config.env_id, env_kwargs(config), config.finisher, monitor, starts)


def make_vec_env(config: TrainConfig):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    factories = [_env_factory(config, monitor=True, training=True) for _ in range(config.n_envs)]
    if config.n_envs == 1:
        return DummyVecEnv(factories)
    return SubprocVecEnv(factories, start_method="forkserver")


# ---- statistics ---------------------------------------------------------------------------------


def run_episodes(model, env: gym.Env, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Deterministic episodes of `model` on `env` (an `EpisodeStats`-wrapped env), one per seed."""
    records = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        stats = info["episode_stats"]
        records.append({"seed": int(seed), **stats})
    return records


def summarise(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Rates with 95 % Wilson intervals (`cfrs.experiments.evaluate.outcome_rates`), timeouts,
    mean return and length."""
    n = len(records)
    return {
        **outcome_rates(records),
        "timeouts": sum(r["truncated"] for r in records),
        "mean_return": float(np.mean([r["return"] for r in records])) if n else float("nan"),
        "mean_length": float(np.mean([r["length"] for r in records])) if n else float("nan"),
    }


# ---- logging -----------------------------------------------------------------------------------


def _metric_name(key: str) -> str:
    """SB3's keys -> this project's prefixes (losses/, charts/)."""
    if key.startswith("train/") and key.endswith("_loss"):
        return "losses/" + key[len("train/") :]
    return {
        "train/learning_rate": "charts/learning_rate",
        "train/ent_coef": "losses/ent_coef",
        "train/n_updates": "charts/n_updates",
        "time/fps": "charts/SPS",
    }.get(key, key)


def _make_logger(run_dir: Path, purge_step: int | None):
    from stable_baselines3.common.logger import KVWriter, Logger
    from torch.utils.tensorboard import SummaryWriter

    class TensorBoardWriter(KVWriter):
        """Scalars to TensorBoard under this project's names; purges steps >= purge_step."""

        def __init__(self) -> None:
            self.writer = SummaryWriter(log_dir=str(run_dir), purge_step=purge_step)

        def write(self, key_values, key_excluded, step=0):
            for key, value in key_values.items():
                excluded = key_excluded.get(key) or ()
                if "tensorboard" in excluded or isinstance(value, str | bool):
                    continue
                if isinstance(value, int | float | np.number):
                    self.writer.add_scalar(_metric_name(key), float(value), step)
            self.writer.flush()

        def close(self):
            self.writer.close()

    return Logger(str(run_dir), [TensorBoardWriter()])


def _callbacks():
    """The callback classes (defined lazily so importing this module does not need SB3)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLogger(BaseCallback):
        """metrics.jsonl records and charts/ + reward/ scalars for every finished episode."""

        def __init__(self, path: Path):
            super().__init__()
            self.path = path
            self.success: deque[bool] = deque(maxlen=RATE_WINDOW)
            self.collision: deque[bool] = deque(maxlen=RATE_WINDOW)
            self.episodes = 0
            self._last_dump = 0

        def _on_training_start(self) -> None:
            self._last_dump = self.num_timesteps
            self.episodes = self.model._episode_num
            self._file = self.path.open("a", encoding="utf-8")
            # seed the rolling windows with the episodes already on disk (resume)
            for record in read_jsonl(self.path)[-RATE_WINDOW:]:
                self.success.append(record["success"])
                self.collision.append(record["collision"])

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                stats = info.get("episode_stats")
                if stats is not None:
                    self._episode(stats)
            if self.num_timesteps - self._last_dump >= LOG_EVERY:
                self._last_dump = self.num_timesteps
                self.logger.dump(self.num_timesteps)
            return True

        def _episode(self, stats: dict[str, Any]) -> None:
            self.episodes += 1
            self.success.append(stats["success"])
            self.collision.append(stats["collision"])
            record = {
                "step": int(self.num_timesteps),
                "episode": self.episodes,
                "return": stats["return"],
                "length": stats["length"],
                "success": stats["success"],
                "collision": stats["collision"],
                "truncated": stats["truncated"],
                "stage": stats["stage"],
                "failure": stats["failure"],
                "servo_steps": stats.get("servo_steps", 0),
                "scripted_start_steps": stats.get("scripted_start_steps", 0),
                "final_e_pos": stats.get("final_e_pos"),
                "final_e_rot": stats.get("final_e_rot"),
                "reward_terms": stats["reward_terms"],
                "phases": stats["phases"],
                "time": time.time(),
            }
            self._file.write(json.dumps(record) + "\n")
            self._file.flush()
            log = self.logger
            log.record_mean("charts/episodic_return", stats["return"])
            log.record_mean("charts/episode_length", stats["length"])
            log.record("charts/success_rate", float(np.mean(self.success)))
            log.record("charts/collision_rate", float(np.mean(self.collision)))
            for key, value in stats["reward_terms"].items():
                log.record_mean(f"reward/{key}", value)
            for key, value in stats["phases"].items():
                log.record_mean(f"reward/phase_{key}", value)

        def _on_training_end(self) -> None:
            self.logger.dump(self.num_timesteps)
            self._file.close()

    class Checkpointer(BaseCallback):
        """Safe checkpoints every `every` env steps, written after the step's transition is
        stored (on rollout end); keeps the newest KEEP_CHECKPOINTS."""

        def __init__(self, folder: Path, every: int, save_replay: bool, meta: dict[str, Any]):
            super().__init__()
            self.folder, self.every, self.save_replay, self.meta = folder, every, save_replay, meta
            self._due = False

        def _on_training_start(self) -> None:
            self._mark = self.num_timesteps // self.every

        def _on_step(self) -> bool:
            mark = self.num_timesteps // self.every
            if mark > self._mark:
                self._mark, self._due = mark, True
            return True

        def _on_rollout_end(self) -> None:
            if self._due:
                self._due = False
                save_checkpoint_files(self.model, self.folder, self.save_replay, self.meta)

    class PeriodicEval(BaseCallback):
        """Deterministic episodes on validation seeds every `every` env steps."""

        def __init__(
            self,
            config: TrainConfig,
            every: int,
            episodes: int,
            path: Path,
            best: tuple[Path, dict[str, Any]] | None = None,
        ):
            super().__init__()
            self.config, self.every, self.episodes, self.path = config, every, episodes, path
            self.env: gym.Env | None = None
            self.best = best
            """(best.npz, checkpoint meta) with keep_best; the best score is read back from
            the history, so a resumed run keeps comparing against it."""
            self.best_score = -math.inf
            if best is not None and path.is_file():
                scores = [_score(r) for r in read_jsonl(path)]
                self.best_score = max(scores, default=-math.inf)

        def _on_training_start(self) -> None:
            self._mark = self.num_timesteps // self.every

        def _on_step(self) -> bool:
            mark = self.num_timesteps // self.every
            if mark > self._mark:
                self._mark = mark
                self._evaluate()
            return True

        def _evaluate(self) -> None:
            if self.env is None:
                self.env = _env_factory(self.config, monitor=False)()
            seeds = range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + self.episodes)
            summary = summarise(run_episodes(self.model, self.env, seeds))
            record = {"step": int(self.num_timesteps), **summary}
            with self.path.open("a", encoding="utf-8") as fh:
                fh.write(json.dumps(record) + "\n")
            if self.best is not None and _score(summary) >= self.best_score:
                from cfrs.agents.checkpoints import save_checkpoint

                self.best_score = _score(summary)
                path, meta = self.best
                save_checkpoint(self.model, path, {**meta, "validation": summary})
            self.logger.record("eval/success_rate", summary["success_rate"])
            self.logger.record("eval/collision_rate", summary["collision_rate"])
            self.logger.record("eval/episodic_return", summary["mean_return"])
            self.logger.dump(self.num_timesteps)

        def _on_training_end(self) -> None:
            if self.env is not None:
                self.env.close()

    class ProgressBar(BaseCallback):
        """tqdm bar over env steps (SB3's own bar needs rich, which is not a dependency)."""

        def __init__(self, total: int):
            super().__init__()
            self.total = total

        def _on_training_start(self) -> None:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total, initial=self.num_timesteps, unit="step", dynamic_ncols=True
            )
            self._shown = self.num_timesteps

        def _on_step(self) -> bool:
            self.bar.update(self.num_timesteps - self._shown)
            self._shown = self.num_timesteps
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return EpisodeLogger, Checkpointer, PeriodicEval, ProgressBar


# ---- files --------------------------------------------------------------------------------------


def _score(summary: dict[str, Any]) -> float:
    """Model-selection score of a periodic evaluation: success rate minus collision rate."""
    return float(summary["success_rate"]) - float(summary["collision_rate"])


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Records of a .jsonl file; a torn last line (killed mid-write) is skipped."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def _truncate_jsonl(path: Path, step: int) -> None:
    """Keep the records of `path` logged at env steps <= `step`."""
    if path.exists():
        kept = [r for r in read_jsonl(path) if r.get("step", 0) <= step]
        atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in kept))


_CKPT = re.compile(r"step_(\d+)\.npz")


def list_checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """(step, path) of the checkpoints in `folder`, oldest first."""
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CKPT.fullmatch(p.name))]
    return sorted(found)


def save_checkpoint_files(model, folder: Path, save_replay: bool, meta: dict[str, Any]) -> Path:
    """replay_<N>.npz (optional) then step_<N>.npz, both atomic; prune to the newest two."""
    from cfrs.agents.checkpoints import save_checkpoint
    from cfrs.agents.checkpoints import save_replay as write_replay

    step = int(model.num_timesteps)
    folder.mkdir(parents=True, exist_ok=True)
    if save_replay:
        write_replay(model.replay_buffer, folder / f"replay_{step:010d}.npz", {"step": step})
    path = folder / f"step_{step:010d}.npz"
    save_checkpoint(model, path, meta)
    kept = {s for s, _ in list_checkpoints(folder)[-KEEP_CHECKPOINTS:]}
    for s, p in list_checkpoints(folder):
        if s not in kept:
            p.unlink(missing_ok=True)
    for p in folder.glob("replay_*.npz"):
        if int(p.stem.split("_")[1]) not in kept:
            p.unlink(missing_ok=True)
    return path


# ---- plotting -----------------------------------------------------------------------------------


def _rolling(values: np.ndarray, window: int) -> np.ndarray:
    c = np.cumsum(np.insert(values.astype(float), 0, 0.0))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def plot_learning_curve(run_dir: str | Path, path: str | Path | None = None) -> Path:
    """learning_curve.png of a run: rolling success / collision rate and return vs env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    path = Path(path) if path is not None else run_dir / "learning_curve.png"
    records = read_jsonl(run_dir / "metrics.jsonl")
    evals = read_jsonl(run_dir / "eval_history.jsonl")
    fig, (ax_rate, ax_ret) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    fig.suptitle(run_dir.name, fontsize=9)
    if records:
        step = np.array([r["step"] for r in records])
        window = min(RATE_WINDOW, len(records))
        for key, colour in (("success", "tab:green"), ("collision", "tab:red")):
            rate = _rolling(np.array([r[key] for r in records]), window)
            ax_rate.plot(step, rate, color=colour, label=f"{key} (last {window} episodes)")
        returns = np.array([r["return"] for r in records])
        ax_ret.plot(step, returns, ".", color="tab:blue", alpha=0.25, ms=3, label="episode")
        ax_ret.plot(step, _rolling(returns, window), color="tab:blue", label=f"mean of {window}")
    else:
        ax_rate.text(0.5, 0.5, "no finished episodes", ha="center", transform=ax_rate.transAxes)
    if evals:
        es = [e["step"] for e in evals]
        ax_rate.plot(
            es, [e["success_rate"] for e in evals], "o", color="darkgreen", label="eval success"
        )
        ax_rate.plot(
            es, [e["collision_rate"] for e in evals], "s", color="darkred", label="eval collision"
        )
        ax_ret.plot(es, [e["mean_return"] for e in evals], "o", color="navy", label="eval")
    ax_rate.set_ylim(-0.02, 1.02)
    ax_rate.set_ylabel("rate")
    ax_ret.set_ylabel("episodic return")
    ax_ret.set_xlabel("env steps")
    for ax in (ax_rate, ax_ret):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


# ---- models -------------------------------------------------------------------------------------


def load_model(path: str | Path, env=None, device: str | None = None):
    """(model, config) from a run folder (its model.zip, else newest checkpoint) or a file.

    Nothing is unpickled: the config comes from the file's JSON record, the model is rebuilt
    with `make_agent` (a replay buffer of one transition) on `env` (default: a fresh env of
    the run's config) and the arrays are copied in.
    """
    from cfrs.agents import make_agent
    from cfrs.agents.checkpoints import read_checkpoint, restore_checkpoint

    path = _model_file(Path(path))
    checkpoint = read_checkpoint(path)
    config = _stored_config(checkpoint)
    if device is not None:
        config = dataclasses.replace(config, device=device)
    if env is None:
        env = _env_factory(config, monitor=False)()
    model = make_agent(agent_config(config), env, buffer_size=1)
    restore_checkpoint(model, checkpoint)
    return model, config


def trained_config(path: str | Path) -> TrainConfig:
    """The config that the model `load_model` would load from `path` was trained with (its
    record, not the folder's config.toml), without building the model."""
    from cfrs.agents.checkpoints import read_checkpoint

    return _stored_config(read_checkpoint(_model_file(Path(path))))


def _model_file(path: Path) -> Path:
    """A run folder's model.zip, else its newest checkpoint; a file as it is."""
    from cfrs.agents.checkpoints import CheckpointError

    if not path.is_dir():
        return path
    newest_first = [p for _, p in reversed(list_checkpoints(path / "checkpoints"))]
    found = [p for p in (path / "model.zip", *newest_first) if p.is_file()]
    if not found:
        raise CheckpointError(f"{path}: no model.zip or checkpoint")
    return found[0]


def _stored_config(checkpoint) -> TrainConfig:
    from cfrs.agents.checkpoints import CheckpointError

    stored = checkpoint.meta.get("config")
    if not isinstance(stored, dict):
        raise CheckpointError(f"{checkpoint.path}: no config in the checkpoint")
    return from_dict(TrainConfig, {**stored, "resume": None}, source=str(checkpoint.path))


class TrainedPolicy:
    """A trained model as a `cfrs.experiments.evaluate.Policy` (deterministic actions)."""

    def __init__(self, model) -> None:
        self.model = model

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


# ---- training -----------------------------------------------------------------------------------


def _new_run_dir(config: TrainConfig) -> Path:
    env_short = config.env_id.split("/")[-1]
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = f"{env_short}__{config.exp_name}__{config.seed}__{stamp}"
    run_dir = Path(config.out) / base
    k = 1
    while True:
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return run_dir
        except FileExistsError:
            k += 1
            run_dir = Path(config.out) / f"{base}-{k}"


def resolve(config: TrainConfig) -> TrainConfig:
    """Fill the automatic fields: exp_name (an explicit one gets the run's learning aids
    appended where it does not name them), max_episode_steps, buffer_size."""
    from cfrs.agents.builders import replay_capacity

    exp_name = run_exp_name(config)
    max_steps = config.max_episode_steps or gym.spec(config.env_id).max_episode_steps
    buffer_size = config.buffer_size
    if buffer_size is None:
        probe = gym.make(config.env_id, **env_kwargs(config))  # spaces only; no reset
        try:
            buffer_size = replay_capacity(
                probe.observation_space,
                probe.action_space,
                ram_fraction=config.buffer_ram_fraction,
            )
        finally:
            probe.close()
    return dataclasses.replace(
        config, exp_name=exp_name, max_episode_steps=max_steps, buffer_size=buffer_size
    )


def train(config: TrainConfig, *, callbacks: Sequence[Any] = (), given: Sequence[str] = ()) -> Path:
    """Train (or resume) one run; returns its folder. Extra SB3 `callbacks` run last.

    With ``config.resume``, `given` names the fields of `config` the user set (flags, a
    ``--config`` file); they are checked against the run's own (`resume_config`)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch as th
    from stable_baselines3.common.callbacks import CallbackList

    from cfrs.agents import exploration_callback, make_agent
    from cfrs.agents.checkpoints import CheckpointError, load_replay, restore_checkpoint

    config_resumed = config.resume is not None
    if config_resumed:
        run_dir = Path(config.resume)
        config = resume_config(run_dir, {k: getattr(config, k) for k in given})
    else:
        config = resolve(config)
        run_dir = _new_run_dir(config)
        atomic_write_text(run_dir / "config.toml", to_toml(config))
    if config.torch_threads > 0:
        th.set_num_threads(config.torch_threads)

    ckpt_dir = run_dir / "checkpoints"
    for stale in ckpt_dir.glob(".*.tmp") if ckpt_dir.is_dir() else ():
        stale.unlink(missing_ok=True)  # a write killed half-way
    meta = {"config": config_dict(config), "run": run_dir.name}

    final = run_dir / "model.zip"
    checkpoint, replay_path = _resume_point(run_dir, config.total_steps)
    start_step = 0 if checkpoint is None else checkpoint.num_timesteps
    if start_step > config.total_steps:
        raise ConfigError(
            f"total_steps: {config.total_steps} is below the {start_step} steps {run_dir} "
            "has already trained"
        )
    if config_resumed and config != read_run_config(run_dir):
        atomic_write_text(run_dir / "config.toml", to_toml(config))  # the flags it changed
    _truncate_jsonl(run_dir / "metrics.jsonl", start_step)
    _truncate_jsonl(run_dir / "eval_history.jsonl", start_step)
    best_path = run_dir / "best.npz"
    best = _readable(best_path) if best_path.is_file() else None
    if best is not None and best.num_timesteps > start_step:
        # Saved past the checkpoint resumed from, whose history was just cut: the next
        # evaluation that matches the best kept score writes it anew.
        best_path.unlink()

    training_done = start_step >= config.total_steps
    env = None
    try:
        if not training_done:
            seed = config.seed + start_step  # distinct streams after a resume
            resumed_without_replay = start_step > 0 and not (
                config.save_replay_buffer and replay_path is not None and replay_path.is_file()
            )
            learning_starts = (
                start_step + config.learning_starts if resumed_without_replay else None
            )
            env = make_vec_env(config)
            agent = agent_config(
                config, seed=seed % EVAL_SEED_BASE, learning_starts=learning_starts
            )
            model = make_agent(agent, env, buffer_size=config.buffer_size)
            if checkpoint is not None:
                restore_checkpoint(model, checkpoint)
                if not resumed_without_replay:
                    try:
                        load_replay(model.replay_buffer, replay_path)
                    except CheckpointError as exc:
                        _warn(
                            f"{exc}; resuming without the replay buffer "
                            f"({config.learning_starts} random steps before learning again)"
                        )
                        model.learning_starts = start_step + config.learning_starts
            purge = start_step if config_resumed else None  # hide TB steps past the checkpoint
            model.set_logger(_make_logger(run_dir, purge_step=purge))
            EpisodeLogger, Checkpointer, PeriodicEval, ProgressBar = _callbacks()
            cbs: list[Any] = [EpisodeLogger(run_dir / "metrics.jsonl")]
            noise = exploration_callback(agent)
            if noise is not None:
                cbs.insert(0, noise)
            if config.checkpoint_every > 0:
                cbs.append(
                    Checkpointer(ckpt_dir, config.checkpoint_every, config.save_replay_buffer, meta)
                )
            if config.eval_every > 0 and config.eval_episodes > 0:
                cbs.append(
                    PeriodicEval(
                        config,
                        config.eval_every,
                        config.eval_episodes,
                        run_dir / "eval_history.jsonl",
                        (best_path, meta) if config.keep_best else None,
                    )
                )
            if config.demo_episodes > 0:
                from cfrs.agents.demonstrations import DemonstrationCallback

                cbs.insert(
                    0,
                    DemonstrationCallback(
                        _env_factory(config, monitor=False),
                        config.demo_episodes,
                        config.demo_noise,
                    ),
                )
            if config.progress_bar:
                cbs.append(ProgressBar(config.total_steps))
            cbs.extend(callbacks)
            started = time.perf_counter()
            model.learn(
                total_timesteps=config.total_steps - start_step,
                callback=CallbackList(cbs),
                log_interval=1,
                reset_num_timesteps=False,
            )
            elapsed = time.perf_counter() - started
            _save_final(model, run_dir, config, {**meta, "train_seconds": elapsed})
            model.logger.close()
            env.close()
            env = None
        elif not final.is_file():
            # Killed after the last checkpoint (at total_steps) but before model.zip: the
            # checkpoint is the trained model. Its training time is not known.
            env = _env_factory(config, monitor=False)()
            model, _ = load_model(checkpoint.path, env)
            source = checkpoint.path.relative_to(run_dir).as_posix()
            selected = _save_final(model, run_dir, config, {**meta, "recovered_from": source})
            best = "" if selected is None else f" (keep_best: the weights of step {selected})"
            print(f"cfrs: {run_dir.name}: wrote model.zip from {source}{best}", file=sys.stderr)
            env.close()
            env = None
        _finish(run_dir, config)
    finally:
        if env is not None:
            env.close()
    return run_dir


def _warn(message: str) -> None:
    print(f"cfrs: warning: {message}", file=sys.stderr)


def _readable(path: Path):
    """The checkpoint at `path`, or None when it cannot be read: it is then moved aside as
    ``<name>.damaged`` (kept for a look, out of the checkpoint list) with a warning."""
    from cfrs.agents.checkpoints import CheckpointError, read_checkpoint

    try:
        return read_checkpoint(path)
    except CheckpointError as exc:
        damaged = path.with_name(path.name + ".damaged")
        os.replace(path, damaged)
        _warn(f"{exc}; moved it aside as {damaged.name}")
        return None


def _resume_point(run_dir: Path, total_steps: int):
    """(checkpoint, replay file) a run continues from: model.zip when it holds `total_steps`,
    else the newest readable checkpoint (an unreadable one is moved aside, see `_readable`,
    and the older one is used); (None, None) to start afresh."""
    final = run_dir / "model.zip"
    if final.is_file():
        checkpoint = _readable(final)
        if checkpoint is not None and checkpoint.num_timesteps >= total_steps:
            return checkpoint, None
        # total_steps was raised (or model.zip is damaged): continue from the checkpoints
    ckpt_dir = run_dir / "checkpoints"
    newest_first = list(reversed(list_checkpoints(ckpt_dir)))
    for k, (step, path) in enumerate(newest_first):
        checkpoint = _readable(path)
        if checkpoint is not None:
            if k > 0:
                _warn(f"{run_dir.name}: resuming from the older checkpoint {path.name}")
            return checkpoint, ckpt_dir / f"replay_{step:010d}.npz"
    return None, None


def _save_final(model, run_dir: Path, config: TrainConfig, meta: dict[str, Any]) -> int | None:
    """model.zip of a trained model (with keep_best: the best evaluated weights, and the last
    ones as model_last.zip); returns the step the kept weights come from (None: the last)."""
    from cfrs.agents.checkpoints import save_checkpoint

    best_path = run_dir / "best.npz"
    selected = None
    if config.keep_best and best_path.is_file():
        save_checkpoint(model, run_dir / "model_last.zip", meta)
        selected = _restore_best(model, best_path)
        meta = {**meta, "selected_step": selected}
    save_checkpoint(model, run_dir / "model.zip", meta)
    return selected


def _restore_best(model, best: Path) -> int:
    """Load best.npz's weights into `model`, keeping its step counter (model.zip then still
    marks the run as done); returns the step the weights come from."""
    from cfrs.agents.checkpoints import read_checkpoint, restore_checkpoint

    steps = model.num_timesteps
    checkpoint = read_checkpoint(best)
    restore_checkpoint(model, checkpoint)
    model.num_timesteps = steps
    return checkpoint.num_timesteps


def _selected_step(path: Path) -> int | None:
    """The step whose weights model.zip holds when keep_best chose them (else None)."""
    from cfrs.agents.checkpoints import read_checkpoint

    return read_checkpoint(path).meta.get("selected_step")


def _finish(run_dir: Path, config: TrainConfig) -> None:
    """Final evaluation (eval.json) and learning curve of a trained run."""
    if config.final_eval_episodes > 0:
        eval_env = _env_factory(config, monitor=False)()
        try:
            model, _ = load_model(run_dir / "model.zip", eval_env)
            seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + config.final_eval_episodes)
            records = run_episodes(model, eval_env, seeds)
        finally:
            eval_env.close()
        result = {
            "run": run_dir.name,
            "env_id": config.env_id,
            "reward": config.reward,
            "obs_mode": config.obs_mode,
            "algorithm": config.algorithm,
            "finisher": config.finisher,
            "demo_episodes": config.demo_episodes,
            "learning_aids": learning_aids(config),
            "env_steps": int(model.num_timesteps),
            "selected_step": _selected_step(run_dir / "model.zip"),
            "deterministic": True,
            "seed_start": EVAL_SEED_BASE,
            **summarise(records),
            "records": records,
        }
        atomic_write_text(run_dir / "eval.json", json.dumps(result, indent=1) + "\n")
        if config.final_video:
            _film_one(run_dir, config, records)
    plot_learning_curve(run_dir)


def _film_one(run_dir: Path, config: TrainConfig, records: Sequence[dict[str, Any]]) -> None:
    """Film the first successful final-evaluation episode again, by its seed, into videos/."""
    from cfrs.experiments import evaluate

    chosen = next((r for r in records if r["success"]), records[0])
    evaluate.evaluate(
        evaluate.EvalConfig(
            policy=str(run_dir),
            episodes=1,
            seed=int(chosen["seed"]),
            n_obstacles=(config.n_obstacles,),
            video=run_dir / "videos",
            video_episodes=1,
        )
    )


def main(config: TrainConfig, given: Sequence[str] = ()) -> int:
    """Train, then print the run folder and the evaluation summary (`given`: see `train`)."""
    run_dir = train(config, given=given)
    print(run_dir)
    result_path = run_dir / "eval.json"
    if result_path.is_file():
        r = json.loads(result_path.read_text())
        lo, hi = r["success_ci95"]
        clo, chi = r["collision_ci95"]
        print(
            f"success {r['success_rate']:.3f} [{lo:.3f}, {hi:.3f}]  collision "
            f"{r['collision_rate']:.3f} [{clo:.3f}, {chi:.3f}]  over {r['episodes']} episodes",
            file=sys.stderr,
        )
        if config.explain:
            print(_explanation(run_dir, config, r))
    return 0


def _explanation(run_dir: Path, config: TrainConfig, r: dict[str, Any]) -> str:
    """What a newcomer should read in the run's results, and what to run next."""
    aids = learning_aids(config)
    method = (
        "pure RL (no demonstrations, scripted starts or servo)"
        if not aids
        else f"learning aids {', '.join(aids)} (not the paper's method)"
    )
    videos = sorted((run_dir / "videos").glob("*")) if (run_dir / "videos").is_dir() else []
    lines = [
        "",
        f"What this was: {config.algorithm.upper()} ({config.library}) with the "
        f"{config.reward.upper()} reward{' and phase goals' if config.phase_goals else ''}, "
        f"{config.total_steps} env steps on {config.env_id}, {method}.",
        f"Held-out layouts (never seen in training): {r['successes']}/{r['episodes']} reached "
        "the goal within 10 mm and 3 deg, "
        f"{r['collisions']} collided; the brackets above are 95 % Wilson intervals.",
        f"Learning curve: {run_dir / 'learning_curve.png'}",
    ]
    if videos:
        lines.append(f"Video: {videos[0]}")
    lines += [
        f"Next: cfrs eval --policy {run_dir} --episodes 200 --n-obstacles 3,4,5,6,7",
        "      cfrs train --config configs/cfrs_return.toml   (the return segment, C to A)",
        "      benchmarks/RESULTS.md: results over seeds, the reward ablation, and what does "
        "not learn yet (the transfer, the full task).",
    ]
    return "\n".join(lines)
