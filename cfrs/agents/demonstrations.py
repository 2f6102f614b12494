"""Learning from the scripted controller's demonstrations (DDPGfD-style; not the paper's method).

Pure exploration does not find the way over the beam within a CPU budget (benchmarks/RESULTS.md):
no training episode ever reaches B, so no reward system can be told apart. This module adds the
two ingredients of Nair et al. 2018, "Overcoming exploration in reinforcement learning with
demonstrations", to SB3's DDPG and TD3:

1. **Demonstrations in the replay buffer.** `record_demonstrations` runs `ScriptedPolicy` on
   layouts of its own (seeds `DEMO_SEED_BASE`+, disjoint from training and evaluation) through
   `TextileCellEnv.step_joints`, so the stored rewards are the env's own: URS, UFRS and CFRS
   each label the same paths with their own signal. The executed actions carry Gaussian noise
   (``demo_noise``, default 0.3 of the action range) while the cloning labels are the clean
   scripted actions (DART, Laskey et al. 2017): the controller re-commands its plan row every
   step, so a perturbed state is labelled with the way back onto the path. Clean
   demonstrations clone badly: an MLP fitted to 100-500 clean reach demonstrations (fit loss
   5e-4) hit the beam with its upper arm in 20 of 20 held-out episodes, since it never saw a
   state off the path; with noise 0.3 it hit nothing and stopped 15-16 mm from B, the
   controller's approach point (benchmarks/demo_cloning.py); the demonstrator therefore aims
   at the goal itself (`demonstrator_params`). The transitions go into the
   agent's replay buffer once (they stay while the buffer is larger than the run) and into a
   separate demonstration buffer that the cloning term samples from.
2. **A behaviour-cloning term in the actor loss** (`DemonstrationLearner.train`):

       L_actor = -mean Q1(s, pi(s)) / mean|Q1(s, pi(s))|
                 + w * mean_demo( m(s_d) * ||pi(s_d) - a_d||^2 )

   The first term is TD3's actor loss, normalised as in TD3+BC (Fujimoto & Gu 2021) so that
   `w` (``demo_bc_weight``) means the same whatever the reward's scale. With
   ``demo_q_filter`` the mask m is Nair et al.'s Q-filter, [Q1(s_d, a_d) > Q1(s_d, pi(s_d))]:
   clone only where the critic rates the demonstration above the actor's own action. It is
   off by default (m = 1), because here it switched cloning off almost at once: in a 15k-step
   TD3 pilot on the reach (100 demonstrations, CFRS and URS) it kept 2-10 % of the batch,
   a young critic overrating the very actions its actor was fitted to maximise, and the runs
   ended 0.1-0.3 m short like the pure-RL ones. Without the filter the learner can still
   outgrow the teacher off the demonstrated states, and the normalised Q term competes with
   the cloning term on them. With ``demo_bc_decay_steps`` the weight falls linearly to 0 over
   that many env steps: the demonstrations then only start the learner, and what it keeps
   afterwards it keeps for its own reward. The critic update is TD3's (DDPG's: one critic,
   no target noise, no policy delay), n-step discounts included.

The scripted controller reads the simulator (layout, plan, servo targets): runs with
demonstrations are privileged, named ``_demo{N}`` and reported apart from the pure-RL numbers.
The demonstrations are re-recorded on a resume (deterministic from their seeds; ~0.2 s per reach
episode), and added to the replay buffer again only when that buffer was not restored.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

DEMO_SEED_BASE = 30_000_000
"""Layout seeds of demonstration k: DEMO_SEED_BASE + k (training < 10M <= evaluation < 20M)."""
MAX_DEMO_STEPS = 2000
"""Step cap of a demonstration when the env has no time limit (a scripted reach takes ~46)."""


class DemonstrationError(RuntimeError):
    """The scripted controller could not produce the demonstrations asked for."""


def demonstrator_params():
    """The scripted controller's settings for demonstrations: aim at the goal itself.

    `ScriptedParams.approach_height` (15 mm) ends the planned path above the goal and jumps
    down in one servo step, a waypoint for the grasp skill's straight descent that the 10 mm
    success test does not need. Cloned, that waypoint held the learner above B: TD3 with
    demonstrations recorded that way ended its evaluation episodes 12-14 mm from B (success
    needs 10 mm) while its noisy training episodes succeeded. Demonstrations therefore use
    approach_height 0 (15 of 15 scripted reaches succeed with it, with or without noise).
    """
    from cfrs.envs.scripted import ScriptedParams

    return ScriptedParams(approach_height=0.0)


def record_demonstrations(
    env: gym.Env,
    episodes: int,
    seed_base: int = DEMO_SEED_BASE,
    noise: float = 0.0,
    params=None,
) -> tuple[list[dict[str, Any]], int]:
    """Transitions of `episodes` scripted episodes on `env` (a fresh cell env, any wrappers).

    With ``noise`` > 0 the executed action is the scripted one plus Gaussian noise of that
    standard deviation (per joint, normalised units, clipped to the box), while the label is
    the scripted action itself: the controller re-commands its plan row every step, so the
    label in a perturbed state is the correction back onto the path (DART, Laskey et al.
    2017). `params` are the controller's settings (default `demonstrator_params()`).
    Returns (transitions, successes); each transition is a dict with obs, next_obs,
    action (executed), label (scripted), reward, terminated and truncated. Episodes that fail
    (a collision, a planning error, the env's time limit) are dropped and do not count.
    """
    from cfrs.envs.scripted import PlanningError, ScriptedPolicy

    base = env.unwrapped
    if getattr(base, "action_mode", "joint") != "joint":
        raise DemonstrationError(
            "demonstrations need action_mode 'joint': the scripted controller commands joint "
            f"targets, got action_mode {base.action_mode!r}"
        )
    if not noise >= 0.0:
        raise DemonstrationError(f"demonstration noise must be >= 0, got {noise!r}")
    rng = np.random.default_rng(seed_base)
    params = demonstrator_params() if params is None else params
    low, high = env.action_space.low, env.action_space.high
    # step_joints bypasses the TimeLimit wrapper: keep to the training episodes' limit
    limit = getattr(env.spec, "max_episode_steps", None) or MAX_DEMO_STEPS
    transitions: list[dict[str, Any]] = []
    successes = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed_base + k)
        policy = ScriptedPolicy(base, params)
        policy.reset()
        episode: list[dict[str, Any]] = []
        info: dict[str, Any] = {}
        try:
            for _ in range(limit):
                label = np.clip(policy(obs), low, high).astype(np.float32)
                action = label
                if noise > 0:
                    action = np.clip(label + rng.normal(0.0, noise, label.shape), low, high)
                    action = action.astype(np.float32)
                nxt, reward, terminated, truncated, info = base.step_joints(action)
                episode.append(
                    dict(
                        obs=obs,
                        next_obs=nxt,
                        action=action,
                        label=label,
                        reward=float(reward),
                        terminated=bool(terminated),
                        truncated=bool(truncated),
                    )
                )
                obs = nxt
                if terminated or truncated:
                    break
        except PlanningError:
            continue
        if episode and info.get("is_success", False):
            transitions.extend(episode)
            successes += 1
    if not transitions:
        raise DemonstrationError(
            f"none of {episodes} scripted episodes succeeded within the time limit of {limit} "
            "steps (max_episode_steps; a scripted reach takes ~46, transfer ~170)"
        )
    return transitions, successes


def _add(buffer: ReplayBuffer, group: list[dict[str, Any]], action_key: str) -> None:
    """Add len(group) == buffer.n_envs transitions as one vectorised step."""

    def stack(key: str):
        first = group[0][key]
        if isinstance(first, dict):
            return {name: np.stack([t[key][name] for t in group]) for name in first}
        return np.stack([t[key] for t in group])

    infos = [{"TimeLimit.truncated": t["truncated"] and not t["terminated"]} for t in group]
    buffer.add(
        stack("obs"),
        stack("next_obs"),
        stack(action_key),
        np.array([t["reward"] for t in group], dtype=np.float32),
        np.array([t["terminated"] or t["truncated"] for t in group]),
        infos,
    )


def fill_buffer(
    buffer: ReplayBuffer, transitions: list[dict[str, Any]], action_key: str = "action"
) -> int:
    """Add `transitions` to an SB3 buffer in groups of its n_envs; returns how many went in.

    ``action_key`` "action" stores what was executed (the critic's transitions), "label"
    what the controller asked for (the cloning targets).
    """
    n = buffer.n_envs
    used = len(transitions) - len(transitions) % n
    for i in range(0, used, n):
        _add(buffer, transitions[i : i + n], action_key)
    return used


def demonstration_buffer(model, transitions: list[dict[str, Any]]) -> ReplayBuffer:
    """A buffer holding exactly `transitions` with their labels as actions (the cloning
    targets; samples come back as tensors on the model's device, Dict observations included)."""
    cls = DictReplayBuffer if isinstance(model.observation_space, gym.spaces.Dict) else ReplayBuffer
    buffer = cls(
        len(transitions),
        model.observation_space,
        model.action_space,
        device=model.device,
        n_envs=1,
        handle_timeout_termination=True,
    )
    fill_buffer(buffer, transitions, action_key="label")
    return buffer


class DemonstrationLearner:
    """Mixin over SB3's TD3 (and DDPG, its special case): the Q-filtered cloning term.

    Without a demonstration buffer (``demo_buffer is None``: before the callback ran, or a
    model loaded for evaluation) `train` is TD3's update with the plain actor loss.
    """

    demo_buffer: ReplayBuffer | None = None
    demo_bc_weight: float = 1.0
    demo_bc_decay_steps: int = 0
    demo_q_filter: bool = False

    def cloning_weight(self) -> float:
        """`demo_bc_weight`, decayed linearly to 0 over `demo_bc_decay_steps` env steps (0:
        constant); once it is 0 the actor follows the critic of its own reward alone."""
        return linear_decay(self.demo_bc_weight, self.demo_bc_decay_steps, self.num_timesteps)

    def clones(self) -> bool:
        """Whether there is something to clone (a demonstration buffer); without it the
        update is TD3's own."""
        return self.demo_buffer is not None

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses, bc_losses, kept = [], [], [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            critic_losses.append(self._critic_step(batch))
            if self._n_updates % self.policy_delay != 0:
                continue
            pi = self.actor(batch.observations)
            q = self.critic.q1_forward(batch.observations, pi)
            weight = self.cloning_weight()
            if not self.clones():
                actor_loss = -q.mean()
            else:  # normalised Q term throughout, also once the cloning weight has decayed
                actor_loss = -q.mean() / q.abs().mean().detach().clamp_min(1e-6)
                if weight > 0:
                    bc, fraction = self._cloning_loss(batch, pi)
                    actor_loss = actor_loss + weight * bc
                    bc_losses.append(bc.item())
                    if fraction is not None:
                        kept.append(fraction)
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
            polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
            polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
        if actor_losses:
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        if self.clones():
            self.logger.record("train/bc_weight", self.cloning_weight())
        if bc_losses:
            self.logger.record("train/bc_loss", float(np.mean(bc_losses)))
        if kept:
            self.logger.record("train/q_filter_kept", float(np.mean(kept)))

    def _critic_step(self, batch) -> float:
        """TD3's clipped double-Q target (DDPG: one critic, zero target noise)."""
        discounts = batch.discounts if getattr(batch, "discounts", None) is not None else self.gamma
        with th.no_grad():
            noise = th.randn_like(batch.actions) * self.target_policy_noise
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = (self.actor_target(batch.next_observations) + noise).clamp(-1, 1)
            next_q = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1)
            next_q = next_q.min(dim=1, keepdim=True).values
            target = batch.rewards + (1 - batch.dones) * discounts * next_q
        loss = sum(F.mse_loss(q, target) for q in self.critic(batch.observations, batch.actions))
        self.critic.optimizer.zero_grad()
        loss.backward()
        self.critic.optimizer.step()
        return float(loss.item())

    def _cloning_loss(self, batch, pi: th.Tensor) -> tuple[th.Tensor, float | None]:
        """Squared action error on a demonstration batch as large as the replay `batch`
        (Q-filtered when `demo_q_filter`), and the fraction of it kept. The actor's actions
        `pi` on the replay batch are not used: demonstrations have states of their own."""
        demo = self.demo_buffer.sample(len(batch.actions))
        pi = self.actor(demo.observations)
        if self.demo_q_filter:
            with th.no_grad():
                q_demo = self.critic.q1_forward(demo.observations, demo.actions)
                q_pi = self.critic.q1_forward(demo.observations, pi)
                keep = (q_demo > q_pi).float()
        else:
            keep = th.ones_like(pi[:, :1])
        error = ((pi - demo.actions) ** 2).sum(dim=1, keepdim=True)
        return (keep * error).mean(), float(keep.mean().item())


def linear_decay(weight: float, steps: int, t: int) -> float:
    """`weight` falling linearly to 0 over `steps` env steps; constant when `steps` is 0."""
    if steps <= 0:
        return weight
    return weight * max(0.0, 1.0 - t / steps)


_CLASSES: dict[type, type] = {}


def with_demonstrations(cls: type) -> type:
    """`cls` (SB3's TD3 or DDPG) with the `DemonstrationLearner` update; one class per base."""
    from stable_baselines3 import TD3

    if not issubclass(cls, TD3):
        raise ValueError(f"demonstrations need ddpg or td3, not {cls.__name__}")
    if cls not in _CLASSES:
        _CLASSES[cls] = type(f"{cls.__name__}FromDemonstrations", (DemonstrationLearner, cls), {})
    return _CLASSES[cls]


class DemonstrationCallback(BaseCallback):
    """Records the demonstrations when training starts and hands them to the learner (whose
    cloning weight and filter `make_agent` set from the `AgentConfig`).

    `make_env` builds a fresh env of the training config (no wrappers that change actions);
    the transitions go into the replay buffer only when it is empty (a new run, or a resume
    without a stored buffer), so a restored buffer does not get them twice.
    """

    def __init__(self, make_env: Callable[[], gym.Env], episodes: int, noise: float = 0.0):
        super().__init__()
        self.make_env, self.episodes, self.noise = make_env, episodes, noise
        self.successes = 0
        self.transitions = 0

    def _on_training_start(self) -> None:
        env = self.make_env()
        try:
            transitions, self.successes = record_demonstrations(
                env, self.episodes, noise=self.noise
            )
        finally:
            env.close()
        self.transitions = len(transitions)
        if self.model.replay_buffer.size() == 0:
            fill_buffer(self.model.replay_buffer, transitions)
        self.model.demo_buffer = demonstration_buffer(self.model, transitions)
        self.logger.record("demo/episodes", self.successes)
        self.logger.record("demo/transitions", self.transitions)

    def _on_step(self) -> bool:
        return True
