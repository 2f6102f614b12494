"""SBX's TD3 with a penalty on the actor's pre-tanh output (``actor_squash_penalty``).

Why. A deterministic actor a = tanh(u) that the critic pushes to a bound ends with |u| of
3-9 on the cell's transfer (benchmarks/RESULTS.md), where tanh' = 1 - a^2 is 1e-2 to 1e-7:
the critic's gradient no longer reaches the actor, and Gaussian exploration of 0.1 around a
bound explores only one side of it. Policies that had learned a leg then held an action
that no longer paid, or oscillated between two saturated actions beside the goal. The actor
loss here is

    -min_i Q_i(s, tanh u(s)) + w * mean(u^2),

which leaves an unsaturated actor nearly alone (the gradient 2 w u is small where |u| < 1)
and holds u where tanh' is still alive: at the balance 2 w u = |dQ/da| (1 - tanh^2 u), a
critic slope of 0.5 and w = 3e-3 give u = 3.2 (a = 0.997), so full speed stays reachable.
It is the pre-activation form of the action penalty of OpenAI's HER DDPG (``action_l2``),
which penalises a itself and so also the speed. A learner setting, not a learning aid: the
policy still acts on its own observation and learns only from the reward.

The SBX critic and TD3's target smoothing are untouched; only ``update_actor`` differs.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp


def pre_tanh(params: Any, observations: jax.Array) -> jax.Array:
    """u of SBX's TD3 ``Actor`` (Dense + ReLU layers, then a Dense; a = tanh u) from its
    parameters: the module computes tanh(u) only, and the penalty needs u itself."""
    layers = params["params"]
    names = sorted(layers, key=lambda name: int(name.rsplit("_", 1)[1]))
    h = observations.reshape(observations.shape[0], -1)
    for name in names[:-1]:
        h = jax.nn.relu(h @ layers[name]["kernel"] + layers[name]["bias"])
    return h @ layers[names[-1]]["kernel"] + layers[names[-1]]["bias"]


def actor_update(actor_loss):
    """SBX's jitted ``update_actor`` (one gradient step of the actor, the critic and the key
    passed on) for another loss: ``actor_loss(params, actor_state, qf_state, observations,
    dropout_key)``. The penalised actors of `cfrs.agents` differ only in that loss."""

    @jax.jit
    def update_actor(actor_state, qf_state, observations, key):
        key, dropout_key = jax.random.split(key, 2)

        def loss(params):
            return actor_loss(params, actor_state, qf_state, observations, dropout_key)

        value, grads = jax.value_and_grad(loss)(actor_state.params)
        return actor_state.apply_gradients(grads=grads), qf_state, value, key

    return update_actor


@functools.cache
def squash_penalty_class(base: type, weight: float) -> type:
    """A subclass of the SBX algorithm `base` (TD3 or its DDPG) whose actor loss carries
    ``weight * mean(u^2)``; one class per (base, weight), since SBX's update is a jitted
    static method."""
    if not weight > 0.0:
        raise ValueError(f"actor_squash_penalty must be > 0, got {weight}")

    def actor_loss(params, actor_state, qf_state, observations, dropout_key):
        u = pre_tanh(params, observations)
        q = qf_state.apply_fn(
            qf_state.params, observations, jnp.tanh(u), rngs={"dropout": dropout_key}
        )
        return -jnp.min(q, axis=0).mean() + weight * jnp.mean(u**2)

    update_actor = actor_update(actor_loss)

    return type(
        f"{base.__name__}SquashPenalty",
        (base,),
        {
            "update_actor": staticmethod(update_actor),
            "squash_penalty": weight,
            "__doc__": f"SBX {base.__name__} with actor_squash_penalty = {weight:g}.",
        },
    )
