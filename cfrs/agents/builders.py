"""Builds the learners: DDPG (the paper's), TD3, SAC (Stable-Baselines3 or SBX) and CrossQ (SBX).

State-based and image-based agents differ only in the feature extractor: ``MlpPolicy`` on the
63-dim state vector (153 with obstacles = "all", optionally through an obstacle-set encoder,
`cfrs.agents.set_encoder`), ``MultiInputPolicy`` with `RGBDExtractor` on the rgbd Dict (with
``asymmetric``, the critic's extractor reads the Dict's state vector instead:
`cfrs.agents.asymmetric`).

Algorithm 1 and SB3
-------------------
Algorithm 1, line 14 prints the critic loss with a state-value critic, ``C(s)`` and
``C'(s')``; lines 15-16 then differentiate ``C(s, a)`` with respect to the action, which only
an action-value critic allows. A DDPG critic is ``Q(s, a)`` (Lillicrap et al. 2016), and so is
SB3's: the target is ``r + gamma (1 - done) Q'(s', A'(s'))``. Line 14 is read as a typo.
By default one gradient step per env step (``train_freq=1``, ``gradient_steps=-1``: as many
as the env steps just collected, so also one per transition with several envs); fewer
(``gradient_steps`` < ``train_freq * n_envs``) trade samples for wall-clock. Table 5's values are
the defaults (`AgentConfig`); Table 5's learning rate of 0.003 is used for actor and critic
alike (SB3 has one rate) although it is high for Adam on a DDPG actor; configs may override.

TD3 uses the same OU exploration noise as DDPG (for a like-for-like comparison; the TD3 paper
used Gaussian noise). SAC explores through its own stochastic policy and gets no action noise.
CrossQ (Bhatt et al. 2024; SBX only) is SAC without target networks: its critics
batch-renormalise the current and next state-action pairs in one pass, which keeps the
bootstrap bounded, and are updated three times per actor update. It takes the config's
``net_arch`` for actor and critics alike (its paper's critics are 2048 wide: 64x the cost
of a 256-wide layer pair on a CPU) and SBX's other defaults.

Replay-buffer size
------------------
SB3 keeps ``observations`` and ``next_observations`` (``optimize_memory_usage`` is not
available for Dict spaces), the action (float32), reward, done and timeout (float32 each), in
the spaces' dtypes. So one transition costs

    2 * obs_bytes + action_bytes + 3 * 4 bytes

e.g. 2 * 252 + 24 + 12 = 540 B for the 63-float state, and for rgbd at 64 x 64 with three
cameras 2 * (3*64*64*3 + 2*3*64*64 + 24 + 12) + 36 = 122 988 B (~123 kB; ~211 kB at 84 x 84).
`replay_capacity` gives ``min(max_size, ram_fraction * available RAM / bytes_per_transition)``
(available RAM from psutil when installed, else ``MemAvailable`` of /proc/meminfo): 1e6 for
the state obs on any machine with more than ~1 GB free, ~93 000 rgbd-64 transitions with
23 GB free and ``ram_fraction=0.5``. NumPy allocates the buffer lazily, so the pages are
touched only as it fills.

SBX (``library="sbx"``)
-----------------------
Stable-Baselines-Jax runs the same algorithms with flax networks and a jitted update loop,
1.4x (TD3) and 1.9x (SAC) the env steps per second of SB3 for the same MLP on this project's
CPUs (benchmarks/RESULTS.md). It reuses
SB3's rollout loop, replay buffers (also the n-step one) and NumPy action noise, so
`make_agent` passes it the same hyper-parameters and noise objects, and the noise-schedule
callback and `cfrs.agents.checkpoints.save_replay` work unchanged. The critic learning rate
is set to ``learning_rate`` explicitly (sbx's DDPG defaults to 1e-3; SB3 has one rate).
What SBX cannot do here: the rgbd Dict observation (its ``MultiInputPolicy`` only
concatenates the raw arrays into an MLP and takes no torch `RGBDExtractor`) and the
demonstration learners (they subclass SB3's torch TD3/DDPG). Differences that remain inside
sbx: flax's weight initialisation, JAX's random streams, and TD3's target networks move at
every gradient step (SB3 moves them with the delayed actor update). ``device`` is a torch
setting; JAX runs on its own default device. sbx is imported only when asked for, so the
SB3 path never imports JAX.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from cfrs.agents.demonstrations import with_demonstrations
from cfrs.agents.extractors import ROUTE_FEATURES, RGBDExtractor
from cfrs.agents.noise import EpsilonDecay, NoiseScheduleCallback, ScaledNoise, ou_noise
from cfrs.configuration import ConfigError

Algorithm = Literal["ddpg", "td3", "sac", "crossq"]
ALGORITHMS: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}
"""Algorithm name -> SB3 class; SBX has these and CrossQ (`sbx_class`)."""
ALGORITHM_NAMES: tuple[str, ...] = ("ddpg", "td3", "sac", "crossq")
STOCHASTIC: tuple[str, ...] = ("sac", "crossq")
"""Learners that explore through their own stochastic policy (no action noise, no epsilon)."""
Library = Literal["sb3", "sbx"]
LIBRARIES: tuple[str, ...] = ("sb3", "sbx")
"""The learner libraries: Stable-Baselines3 (torch) or SBX (JAX)."""
MAX_BUFFER_SIZE = 1_000_000
"""Upper bound of the automatic replay-buffer size."""
_SCALAR_BYTES = 3 * 4
"""reward, done and timeout: float32 each."""


@dataclass(frozen=True)
class AgentConfig:
    """Everything `make_agent` needs (the learner's half of a training config)."""

    algorithm: Algorithm = "ddpg"
    """ddpg (the paper's), td3, sac or crossq (sbx only)."""
    library: Library = "sb3"
    """sb3 (Stable-Baselines3, torch) or sbx (Stable-Baselines-Jax: faster on CPU; state
    observations only, no demonstrations)."""
    learning_rate: float = 0.003
    """Adam learning rate of actor and critic (Table 5: 0.003)."""
    gamma: float = 0.99
    """Discount factor (Table 5)."""
    tau: float = 0.005
    """Soft target-update factor (Table 5)."""
    batch_size: int = 64
    """Mini-batch size (Table 5)."""
    buffer_size: int | None = None
    """Replay capacity in transitions; None sizes it from the observation and free RAM."""
    buffer_ram_fraction: float = 0.5
    """Largest fraction of the available RAM an automatic buffer may take."""
    learning_starts: int = 1000
    """Env steps of uniformly random actions before the first gradient step."""
    ou_theta: float = 0.2
    """OU mean-reversion rate (Table 5: 0.2; mu is 0)."""
    noise: Literal["ou", "gaussian"] = "ou"
    """Exploration noise of ddpg/td3: ou (Table 5) or gaussian (the TD3 paper's)."""
    gaussian_sigma: float = 0.1
    """Standard deviation of the gaussian noise (normalised action units)."""
    ou_sigma: float = 0.2
    """OU diffusion per unit of the normalised action."""
    epsilon: float = 0.9
    """Exploring factor (Table 5): noise scale = epsilon ** (step / epsilon_decay_steps)."""
    epsilon_decay_steps: int = 40_000
    """Env steps per factor of epsilon in the noise-scale decay."""
    net_arch: tuple[int, ...] = (400, 300)
    """Hidden layers of actor and critic (SB3's DDPG default)."""
    features_dim: int = 256
    """Output size of the rgbd feature extractor."""
    layer_norm: bool = False
    """LayerNorm after each hidden layer of the critics (sbx only; SB3's critics have none).
    It keeps the critic's targets bounded where the replay data is thin (Ball et al.'s RLPD,
    Nauman et al.'s BRO)."""
    actor_squash_penalty: float = 0.0
    """Weight w of w * mean(u^2) on the actor's pre-tanh output u (sbx td3/ddpg only;
    `cfrs.agents.squash_penalty`): keeps a deterministic actor out of tanh saturation,
    where the critic's gradient no longer reaches it. 0: SBX's actor loss unchanged."""
    actor_temporal_smoothness: float = 0.0
    """Weight w of w * mean |pi(s) - pi(s')|^2 over consecutive states in the actor loss (CAPS;
    sbx td3/ddpg, state observations; `cfrs.agents.smoothness`): damps the two-step cycles
    of a deterministic actor beside a goal. 0: SBX's actor loss unchanged."""
    actor_hidden_fields: tuple[str, ...] = ()
    """State fields the actor does not read (sbx td3/ddpg, state observations;
    `cfrs.agents.actor_inputs`), e.g. ("phase", "route_phase"): the critic still reads them.
    (): the actor reads the whole state."""
    actor_stage_heads: bool = False
    """One actor head (an MLP of its own) per stage, picked by the state's stage one-hot
    (sbx td3/ddpg, state observations; `cfrs.agents.actor_inputs`): one policy for the full
    task without one stage's updates overwriting another's actions."""
    set_encoder: Literal["none", "deepsets", "attention", "flat"] = "none"
    """Encoder of the obstacle set (``obstacles = "all"``): deepsets or attention (invariant
    to the obstacles' order), flat (an MLP over the sorted, padded list), library sb3
    (`cfrs.agents.set_encoder`); deepsets also library sbx td3/ddpg
    (`cfrs.agents.jax_set_encoder`); none: the MLP reads the whole state."""
    asymmetric: bool = False
    """Critic on the state vector, actor on the images (sb3, rgbd observations that hold
    ``critic_state``; `cfrs.agents.asymmetric`): privileged in training, a learning aid."""
    n_steps: int = 1
    """TD targets over n steps (SB3's NStepReplayBuffer; 1: the paper's one-step target).
    State observations only: SB3 has no n-step buffer for Dict spaces."""
    train_freq: int = 1
    """Env steps (of every env) between two rounds of updates."""
    gradient_steps: int = -1
    """Gradient steps per round of updates; -1: one per transition just collected
    (train_freq * n_envs). SBX runs a round's steps in one jitted loop."""
    route_features: Literal["none", "vector", "phase"] = "none"
    """What an rgbd learner's extractor reads of the route besides the images (sb3;
    `cfrs.agents.fine_tune.RouteRGBDExtractor`): none (the paper's end-to-end agent), vector
    (a distilled student's route inputs) or phase (its phase only): a student fits it."""
    critic_warmup_steps: int = 0
    """Gradient steps at the start in which only the critics learn (sb3 td3/ddpg;
    `cfrs.agents.fine_tune`): an actor loaded from a student is not undone by a blank critic."""
    warmup_actions: Literal["random", "policy"] = "random"
    """What acts before learning_starts (sb3 td3/ddpg): uniform random actions (SB3's), or
    the policy with its exploration noise (a loaded student fills the buffer)."""
    student_bc_weight: float = 0.0
    """Weight of the term pulling the actor towards the student it started as (sb3 td3/ddpg,
    `cfrs.agents.fine_tune.StudentAnchor`, TD3+BC's form); 0: off."""
    student_bc_decay_steps: int = 0
    """Env steps over which student_bc_weight falls linearly to 0 (0: constant)."""
    demo_episodes: int = 0
    """Scripted demonstrations (ddpg/td3 only): > 0 builds the learner with the cloning term
    of `cfrs.agents.demonstrations` (privileged; not the paper's method)."""
    demo_bc_weight: float = 1.0
    """Weight of the cloning term against the normalised Q term of the actor loss."""
    demo_bc_decay_steps: int = 0
    """Env steps over which the cloning weight falls linearly to 0 (0: constant)."""
    demo_q_filter: bool = False
    """Clone a demonstrated action only where the critic prefers it (Nair et al.'s filter)."""
    seed: int = 0
    """Seed of SB3's generators (torch, numpy, action space)."""
    device: str = "auto"
    """Torch device; auto picks CUDA when present."""
    policy_kwargs: dict = field(default_factory=dict, compare=False)
    """Extra SB3 policy kwargs (not part of the file config)."""

    @property
    def fine_tunes(self) -> bool:
        """Whether the learner is `cfrs.agents.fine_tune`'s (critic warm-up, policy warm-up
        actions or the cloning term towards a student)."""
        return (
            self.critic_warmup_steps > 0
            or self.warmup_actions == "policy"
            or self.student_bc_weight > 0
        )

    def __post_init__(self) -> None:
        checks = [
            ("algorithm", self.algorithm in ALGORITHM_NAMES, f"one of {list(ALGORITHM_NAMES)}"),
            ("library", self.library in LIBRARIES, f"one of {list(LIBRARIES)}"),
            ("learning_rate", self.learning_rate > 0, "> 0"),
            ("gamma", 0.0 < self.gamma <= 1.0, "in (0, 1]"),
            ("tau", 0.0 < self.tau <= 1.0, "in (0, 1]"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("buffer_size", self.buffer_size is None or self.buffer_size >= 1, ">= 1 or None"),
            ("buffer_ram_fraction", 0.0 < self.buffer_ram_fraction <= 1.0, "in (0, 1]"),
            ("learning_starts", self.learning_starts >= 0, ">= 0"),
            ("ou_theta", self.ou_theta >= 0, ">= 0"),
            ("ou_sigma", self.ou_sigma >= 0, ">= 0"),
            ("noise", self.noise in ("ou", "gaussian"), "ou or gaussian"),
            ("gaussian_sigma", self.gaussian_sigma >= 0, ">= 0"),
            ("epsilon", 0.0 < self.epsilon <= 1.0, "in (0, 1]"),
            ("epsilon_decay_steps", self.epsilon_decay_steps > 0, "> 0"),
            ("net_arch", len(self.net_arch) > 0 and min(self.net_arch) >= 1, "positive sizes"),
            ("features_dim", self.features_dim >= 1, ">= 1"),
            ("n_steps", self.n_steps >= 1, ">= 1"),
            ("train_freq", self.train_freq >= 1, ">= 1"),
            ("gradient_steps", self.gradient_steps == -1 or self.gradient_steps >= 1, "-1 or >= 1"),
            ("actor_squash_penalty", self.actor_squash_penalty >= 0, ">= 0"),
            ("actor_temporal_smoothness", self.actor_temporal_smoothness >= 0, ">= 0"),
            ("demo_episodes", self.demo_episodes >= 0, ">= 0"),
            ("route_features", self.route_features in ROUTE_FEATURES, f"one of {ROUTE_FEATURES}"),
            ("critic_warmup_steps", self.critic_warmup_steps >= 0, ">= 0"),
            ("warmup_actions", self.warmup_actions in ("random", "policy"), "random or policy"),
            ("demo_bc_weight", self.demo_bc_weight >= 0, ">= 0"),
            ("demo_bc_decay_steps", self.demo_bc_decay_steps >= 0, ">= 0"),
            ("student_bc_weight", self.student_bc_weight >= 0, ">= 0"),
            ("student_bc_decay_steps", self.student_bc_decay_steps >= 0, ">= 0"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(f"{name}: must be {expected}, got {getattr(self, name)!r}")
        if self.demo_episodes > 0 and self.algorithm in STOCHASTIC:
            raise ConfigError(
                f"demo_episodes: demonstrations need algorithm ddpg or td3, not {self.algorithm}"
            )
        if self.algorithm == "crossq" and self.library != "sbx":
            raise ConfigError("algorithm: crossq is SBX's (library sbx); SB3 has none")
        if self.fine_tunes and (self.library != "sb3" or self.algorithm not in ("td3", "ddpg")):
            raise ConfigError(
                "critic_warmup_steps, warmup_actions, student_bc_weight: need library sb3 and "
                f"algorithm td3 or ddpg, got {self.library} {self.algorithm}"
            )
        if self.route_features != "none" and self.library != "sb3":
            raise ConfigError("route_features: the route-reading extractor is sb3's (torch)")
        if self.actor_squash_penalty > 0 and (
            self.library != "sbx" or self.algorithm not in ("td3", "ddpg")
        ):
            raise ConfigError(
                "actor_squash_penalty: needs library sbx and algorithm td3 or ddpg (a "
                f"deterministic tanh actor), got {self.library} {self.algorithm}"
            )
        if self.actor_hidden_fields and (
            self.library != "sbx" or self.algorithm not in ("td3", "ddpg")
        ):
            raise ConfigError(
                "actor_hidden_fields: needs library sbx and algorithm td3 or ddpg, got "
                f"{self.library} {self.algorithm}"
            )
        if self.actor_stage_heads and (
            self.library != "sbx" or self.algorithm not in ("td3", "ddpg")
        ):
            raise ConfigError(
                "actor_stage_heads: needs library sbx and algorithm td3 or ddpg, got "
                f"{self.library} {self.algorithm}"
            )
        if (self.actor_hidden_fields or self.actor_stage_heads) and self.actor_squash_penalty > 0:
            raise ConfigError(
                "actor_hidden_fields and actor_squash_penalty: choose one (the penalty "
                "reads the whole state's actor)"
            )
        if self.actor_temporal_smoothness > 0:
            if self.library != "sbx" or self.algorithm not in ("td3", "ddpg"):
                raise ConfigError(
                    "actor_temporal_smoothness: needs library sbx and algorithm td3 or ddpg, "
                    f"got {self.library} {self.algorithm}"
                )
            if self.actor_squash_penalty > 0:
                raise ConfigError(
                    "actor_temporal_smoothness and actor_squash_penalty: choose one (each "
                    "replaces SBX's actor loss)"
                )
        if self.set_encoder not in ("none", "deepsets", "attention", "flat"):
            raise ConfigError(
                f"set_encoder: one of none, deepsets, attention, flat, got {self.set_encoder!r}"
            )
        if self.set_encoder not in ("none", "deepsets") and self.library != "sb3":
            raise ConfigError(
                f"set_encoder: {self.set_encoder} is a torch encoder (library sb3); library "
                "sbx has deepsets"
            )
        if self.set_encoder != "none" and self.library == "sbx":
            if self.algorithm not in ("td3", "ddpg"):
                raise ConfigError(
                    "set_encoder: the sbx encoder needs algorithm td3 or ddpg, got "
                    f"{self.algorithm}"
                )
            if self.actor_squash_penalty > 0:
                raise ConfigError(
                    "set_encoder and actor_squash_penalty: choose one (the penalty reads "
                    "SBX's plain actor)"
                )
        if self.layer_norm and self.library != "sbx":
            raise ConfigError("layer_norm: critic LayerNorm needs library sbx (SB3 has none)")
        if self.asymmetric and self.library == "sbx":
            raise ConfigError(
                "asymmetric: the state critic needs library sb3 (sbx takes state "
                "observations only), not sbx"
            )
        if self.demo_episodes > 0 and self.library == "sbx":
            raise ConfigError(
                "demo_episodes: demonstrations need library sb3 (the cloning learner "
                "subclasses SB3's torch TD3/DDPG), not sbx"
            )


def available_memory_bytes() -> int:
    """RAM available to new allocations: psutil if installed, else /proc/meminfo."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        return int(psutil.virtual_memory().available)
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:  # POSIX fallback: free physical pages
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 4 * 1024**3


def space_bytes(space: gym.Space) -> int:
    """Bytes one observation of `space` takes in SB3's replay buffer."""
    if isinstance(space, gym.spaces.Dict):
        return sum(space_bytes(s) for s in space.spaces.values())
    if isinstance(space, gym.spaces.Box):
        return math.prod(space.shape) * np.dtype(space.dtype).itemsize
    raise ValueError(f"unsupported observation space {space}")


def transition_bytes(observation_space: gym.Space, action_space: gym.spaces.Box) -> int:
    """Bytes of one stored transition: obs and next_obs, action (float32), 3 float32 scalars."""
    action = math.prod(action_space.shape) * np.dtype(action_space.dtype).itemsize
    return 2 * space_bytes(observation_space) + action + _SCALAR_BYTES


def replay_capacity(
    observation_space: gym.Space,
    action_space: gym.spaces.Box,
    *,
    ram_fraction: float = 0.5,
    max_size: int = MAX_BUFFER_SIZE,
    available_bytes: int | None = None,
) -> int:
    """Transitions that fit in ``ram_fraction`` of the available RAM, at most `max_size`."""
    per = transition_bytes(observation_space, action_space)
    return ram_capacity(per, "transition", ram_fraction, max_size, available_bytes)


def ram_capacity(
    per: int,
    item: str,
    ram_fraction: float,
    max_size: int,
    available_bytes: int | None = None,
    error: type[Exception] = ValueError,
) -> int:
    """Items of `per` bytes that fit in ``ram_fraction`` of the available RAM, at most
    `max_size`; `error` (naming buffer_size) when not one does."""
    if available_bytes is None:
        available_bytes = available_memory_bytes()
    fit = int(ram_fraction * available_bytes) // per
    if fit < 1:
        raise error(
            f"buffer_size: not one {item} ({per} B) fits in {ram_fraction:.0%} of "
            f"{available_bytes / 1e9:.2f} GB available RAM"
        )
    return int(min(max_size, fit))


def resolve_buffer_size(config: AgentConfig, env: gym.Env) -> int:
    """`config.buffer_size`, or the automatic size for this env's spaces."""
    if config.buffer_size is not None:
        return config.buffer_size
    return replay_capacity(
        env.observation_space, env.action_space, ram_fraction=config.buffer_ram_fraction
    )


def policy_name(observation_space: gym.Space) -> str:
    return "MultiInputPolicy" if isinstance(observation_space, gym.spaces.Dict) else "MlpPolicy"


def sbx_class(algorithm: str) -> type[OffPolicyAlgorithm]:
    """The SBX class of `algorithm` (imports sbx, and with it JAX)."""
    import sbx

    return {"ddpg": sbx.DDPG, "td3": sbx.TD3, "sac": sbx.SAC, "crossq": sbx.CrossQ}[algorithm]


def _action_noise(config: AgentConfig, env) -> ScaledNoise:
    n_actions = int(np.prod(env.action_space.shape))
    if config.noise == "gaussian":
        from stable_baselines3.common.noise import NormalActionNoise

        sigma = np.full(n_actions, config.gaussian_sigma)
        return ScaledNoise(NormalActionNoise(np.zeros(n_actions), sigma))
    return ScaledNoise(ou_noise(n_actions, sigma=config.ou_sigma, theta=config.ou_theta))


def _obstacle_set_block(env) -> dict[str, int]:
    """Where the obstacle set lies in ``env``'s state (obstacles 'all'), as the set
    encoders' keyword arguments; a `ValueError` for a state without one."""
    from cfrs.envs.cell_env import state_layout
    from cfrs.envs.observations import OBSTACLE_FEATURES

    block = state_layout("all")["obstacle_set"]
    if env.observation_space.shape != (block.stop,):
        raise ValueError(
            "set_encoder: encodes the obstacle set of the state (obstacles 'all'); this "
            f"env's observation has none ({env.observation_space})"
        )
    n_items = (block.stop - block.start) // OBSTACLE_FEATURES
    return {"set_start": block.start, "set_items": n_items, "set_item_dim": OBSTACLE_FEATURES}


def _make_sbx_agent(config: AgentConfig, env, size: int, verbose: int) -> OffPolicyAlgorithm:
    """The SBX model: SB3's hyper-parameters and noise, an MLP on the state vector."""
    if isinstance(env.observation_space, gym.spaces.Dict):
        raise ValueError(
            "library: sbx takes state observations only; its MultiInputPolicy flattens the "
            "rgbd Dict into an MLP and cannot use the torch RGBDExtractor (use library sb3)"
        )
    policy_kwargs = {"net_arch": list(config.net_arch), **config.policy_kwargs}
    if config.layer_norm:
        policy_kwargs["layer_norm"] = True
    policy: str | type = "MlpPolicy"
    if config.actor_hidden_fields or config.actor_stage_heads:
        from cfrs.agents.actor_inputs import PartialInputTD3Policy, kept_indices

        policy = PartialInputTD3Policy
        dim = int(env.observation_space.shape[0])
        policy_kwargs["actor_keep"] = kept_indices(tuple(config.actor_hidden_fields), dim)
        if config.actor_stage_heads:
            from cfrs.envs.cell_env import STATE_DIM, state_layout

            policy_kwargs["actor_heads_by"] = tuple(range(STATE_DIM)[state_layout()["stage"]])
    if config.set_encoder != "none":
        from cfrs.agents.jax_set_encoder import SetEncoderTD3Policy

        policy = SetEncoderTD3Policy
        policy_kwargs.update(_obstacle_set_block(env))
    kwargs = _learner_kwargs(config, env, size, policy_kwargs, verbose)
    kwargs["qf_learning_rate"] = config.learning_rate  # sbx's DDPG would keep 1e-3 for Q
    algorithm = sbx_class(config.algorithm)
    if config.actor_squash_penalty > 0:
        from cfrs.agents.squash_penalty import squash_penalty_class

        algorithm = squash_penalty_class(algorithm, float(config.actor_squash_penalty))
    if config.actor_temporal_smoothness > 0:
        algorithm = _with_temporal_smoothness(algorithm, config, env, kwargs)
    return algorithm(policy, env, **kwargs)


def _with_temporal_smoothness(algorithm: type, config: AgentConfig, env, kwargs: dict) -> type:
    """The SBX class with CAPS' temporal term, and ``kwargs`` set to the replay buffer that
    hands its actor update each state's successor (`cfrs.agents.smoothness`)."""
    from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer

    from cfrs.agents.smoothness import one_step_next_buffer, temporal_smoothness_class

    base = NStepReplayBuffer if config.n_steps > 1 else ReplayBuffer
    kwargs["replay_buffer_class"] = one_step_next_buffer(base)
    if config.n_steps > 1:
        kwargs["replay_buffer_kwargs"] = {"n_steps": config.n_steps, "gamma": config.gamma}
        kwargs["n_steps"] = 1  # the buffer computes the n-step targets itself
    dim = int(env.observation_space.shape[0])
    return temporal_smoothness_class(algorithm, float(config.actor_temporal_smoothness), dim)


def _learner_kwargs(config: AgentConfig, env, size: int, policy_kwargs: dict, verbose: int):
    """The hyper-parameters both libraries take alike."""
    kwargs = dict(
        learning_rate=config.learning_rate,
        buffer_size=size,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        tau=config.tau,
        gamma=config.gamma,
        train_freq=config.train_freq,
        gradient_steps=config.gradient_steps,
        n_steps=config.n_steps,
        policy_kwargs=policy_kwargs,
        seed=config.seed,
        verbose=verbose,
    )
    if config.algorithm in ("ddpg", "td3"):
        kwargs["action_noise"] = _action_noise(config, env)
    if config.algorithm == "crossq":
        del kwargs["tau"]  # no target networks: batch renormalisation keeps Q bounded
    return kwargs


def make_agent(
    config: AgentConfig, env, *, buffer_size: int | None = None, verbose: int = 0
) -> OffPolicyAlgorithm:
    """The SB3 (or SBX) model for `config` on `env` (a gymnasium env or SB3 VecEnv).

    ``buffer_size`` overrides both `config.buffer_size` and the automatic size (evaluation
    passes 1; a resumed run passes the size it was started with).
    """
    size = buffer_size if buffer_size is not None else resolve_buffer_size(config, env)
    if config.library == "sbx":
        return _make_sbx_agent(config, env, size, verbose)
    cls = ALGORITHMS[config.algorithm]
    if config.demo_episodes > 0:
        cls = with_demonstrations(cls)
    if config.fine_tunes:
        from cfrs.agents.fine_tune import fine_tune_class

        cls = fine_tune_class(
            cls,
            config.critic_warmup_steps,
            config.warmup_actions == "policy",
            anchored=config.student_bc_weight > 0,
        )
    policy_kwargs = {"net_arch": list(config.net_arch), **config.policy_kwargs}
    if config.route_features != "none":
        if not isinstance(env.observation_space, gym.spaces.Dict):
            raise ValueError("route_features: reads the route beside the images (obs_mode rgbd)")
        from cfrs.agents.fine_tune import route_policy_kwargs

        for key, value in route_policy_kwargs(config.route_features, config.features_dim).items():
            policy_kwargs.setdefault(key, value)
    if isinstance(env.observation_space, gym.spaces.Dict):
        if config.n_steps > 1:
            raise ValueError(
                "n_steps: n-step returns need state observations (SB3 has no "
                f"n-step buffer for Dict spaces), got n_steps={config.n_steps}"
            )
        policy_kwargs.setdefault("features_extractor_class", RGBDExtractor)
        policy_kwargs.setdefault("features_extractor_kwargs", {"features_dim": config.features_dim})
        policy_kwargs.setdefault("normalize_images", False)
    if config.set_encoder != "none":
        from cfrs.agents.set_encoder import set_encoder_policy_kwargs

        start = _obstacle_set_block(env)["set_start"]
        for key, value in set_encoder_policy_kwargs(start, config.set_encoder).items():
            policy_kwargs.setdefault(key, value)
    policy: str | type = policy_name(env.observation_space)
    if config.asymmetric:
        from cfrs.agents.asymmetric import POLICIES, check_critic_space

        check_critic_space(env.observation_space)
        policy = POLICIES[config.algorithm]
        policy_kwargs.setdefault("share_features_extractor", False)
    kwargs = _learner_kwargs(config, env, size, policy_kwargs, verbose)
    kwargs["device"] = config.device
    model = cls(policy, env, **kwargs)
    if config.demo_episodes > 0:
        model.demo_bc_weight = config.demo_bc_weight
        model.demo_bc_decay_steps = config.demo_bc_decay_steps
        model.demo_q_filter = config.demo_q_filter
    if config.student_bc_weight > 0:  # the student itself comes with init_student
        model.student_bc_weight = config.student_bc_weight
        model.student_bc_decay_steps = config.student_bc_decay_steps
    return model


def exploration_callback(config: AgentConfig) -> NoiseScheduleCallback | None:
    """The epsilon noise-decay callback (None for SAC and CrossQ: no action noise)."""
    if config.algorithm in STOCHASTIC:
        return None
    return NoiseScheduleCallback(EpsilonDecay(config.epsilon, config.epsilon_decay_steps))
