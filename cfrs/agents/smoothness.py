"""SBX's TD3 with CAPS' temporal smoothness term on the actor (``actor_temporal_smoothness``).

Why. The deterministic policies of the cell end in two-step cycles beside a goal: on the
cluttered transfer the leg-frame action flips between about (+0.93, -0.24, -0.3) and
(-0.93, +0.43, +0.3) 1.3-2.3 cm above C, while the route follower, from the same state,
lands inside the 10 mm ball in 2-4 steps and earns about 11 of discounted return against
the cycle's 0 (benchmarks/RESULTS.md). The critic prices the landing; the actor has learned
a bang-bang map that overshoots it. CAPS (Mysore et al. 2021, "Regularizing Action Policies
for Smooth Control with Reinforcement Learning") adds to the actor loss the distance between
the actions of consecutive states,

    -min_i Q_i(s, pi(s)) + w * mean |pi(s) - pi(s')|^2,

with s' the state one env step after s. A cycle pays 4 * 0.93^2 per step of it; a
proportional approach, whose actions shrink with the distance, pays almost nothing. A
learner setting, not a learning aid: the policy still acts on its own observation and
learns only from the reward.

How s' reaches the actor update. SBX's jitted training loop hands ``update_actor`` the
batch's observations only, and with n-step targets the batch's next observation is n steps
on. The replay buffer here (`one_step_next_buffer`) therefore returns each sample's
observation with its one-step successor appended, ``[s | s']``; ``update_critic`` reads
the first half and ``update_actor`` both. The critic's update and TD3's target smoothing
are SBX's own.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import torch as th

from cfrs.agents.squash_penalty import actor_update


@functools.cache
def one_step_next_buffer(base: type) -> type:
    """A subclass of the SB3 replay buffer `base` (ReplayBuffer or NStepReplayBuffer) whose
    samples' observations are ``[s | s']``: s' is the stored next observation of the same
    transition (one env step on, the terminal observation at an episode's end)."""

    def _get_samples(self, batch_inds: np.ndarray, env=None):
        # Both SB3 buffers draw the env of each sample first, from numpy's global generator;
        # drawing it here from the same state and putting the state back picks the same envs.
        state = np.random.get_state()  # noqa: NPY002 (SB3's own generator)
        env_indices = np.random.randint(0, self.n_envs, size=batch_inds.shape)  # noqa: NPY002
        np.random.set_state(state)  # noqa: NPY002
        samples = base._get_samples(self, batch_inds, env)
        successor = self._normalize_obs(self.next_observations[batch_inds, env_indices], env)
        both = th.cat([samples.observations, self.to_torch(successor)], dim=1)
        return samples._replace(observations=both)

    return type(
        f"OneStepNext{base.__name__}",
        (base,),
        {
            "_get_samples": _get_samples,
            "__doc__": f"SB3 {base.__name__} whose observations carry their successor.",
        },
    )


@functools.cache
def temporal_smoothness_class(base: type, weight: float, obs_dim: int) -> type:
    """A subclass of the SBX algorithm `base` (TD3 or its DDPG) whose actor loss carries
    ``weight * mean |pi(s) - pi(s')|^2`` for batches of ``[s | s']`` (``obs_dim`` numbers
    each); one class per setting, since SBX's updates are jitted static methods."""
    if not weight > 0.0:
        raise ValueError(f"actor_temporal_smoothness must be > 0, got {weight}")
    base_update_critic = base.update_critic

    @jax.jit
    def update_critic(actor_state, qf_state, observations, *rest):
        return base_update_critic(actor_state, qf_state, observations[:, :obs_dim], *rest)

    def actor_loss(params: Any, actor_state, qf_state, observations, dropout_key) -> jax.Array:
        now, after = observations[:, :obs_dim], observations[:, obs_dim:]
        action = actor_state.apply_fn(params, now)
        q = qf_state.apply_fn(qf_state.params, now, action, rngs={"dropout": dropout_key})
        change = action - actor_state.apply_fn(params, after)
        return -jnp.min(q, axis=0).mean() + weight * jnp.mean(jnp.sum(change**2, axis=-1))

    update_actor = actor_update(actor_loss)

    return type(
        f"{base.__name__}TemporalSmoothness",
        (base,),
        {
            "update_critic": staticmethod(update_critic),
            "update_actor": staticmethod(update_actor),
            "temporal_smoothness": weight,
            "__doc__": f"SBX {base.__name__} with actor_temporal_smoothness = {weight:g}.",
        },
    )
