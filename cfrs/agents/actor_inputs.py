"""An SBX TD3/DDPG policy whose actor reads only part of the state (``actor_hidden_fields``).

Why. The route's phase (the latched one-hot ``route_phase`` and the CFRS weights ``phase``)
is in the state so that the critic's problem stays Markov: the rule base and the staged
potential depend on it. But "align" first appears on the last leg, which a learner reaches
last, so the actor's answer to that input is whatever its random weights extrapolate. On
the transfer, two TD3 seeds that never learned the last leg drove forward along all nine
earlier legs and, on entering the align leg, turned to a saturated (-1, -1, ...) and
climbed away; with only the phase fields of the same state set back to "avoid", the same
actors drove forward (benchmarks/RESULTS.md, issue 9). An actor that does not see the phase
does on the last leg what it learned on the others (forward, in `tcp_leg` actions), and the
route vectors (`leg_fine` resolves the last centimetre) and `route_done` still tell it
where it is. The critic keeps the whole state.

Stage heads (``actor_stage_heads``). One actor for the full task serves three segments
whose states overlap: the reach leaves A where the return must settle on A, and the transfer
steps in its legs' frame. With one shared network the policy of seed 1 reached 0.85
validation success at 70k steps, then lost it, dithering 2-4 cm from A while its reach and
transfer stayed intact (benchmarks/RESULTS.md). With a head per stage, each an MLP of its
own, the stage one-hot picks the head: one network, one critic and one replay buffer
trained on the full task, and no stage's updates overwrite another's actions (Meta-World's
multi-head multi-task SAC does the same across tasks). The critic keeps one network.

Not a learning aid: both networks read only the policy's own observation (the stage is
part of it); the actor simply reads less of it.
"""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from sbx.common.type_aliases import RLTrainState
from sbx.td3.policies import TD3Policy

from cfrs.configuration import ConfigError


def kept_indices(hidden: tuple[str, ...], dim: int | None = None) -> tuple[int, ...]:
    """Indices of the state vector (of length ``dim``, default the state with
    ``obstacles="nearest"``) the actor reads: all but the `hidden` fields (names of
    `cfrs.envs.cell_env.state_fields`); a name that is not a field is a `ConfigError`."""
    from cfrs.envs.cell_env import STATE_DIM, state_layout

    dim = STATE_DIM if dim is None else int(dim)
    layout = state_layout("all" if dim > STATE_DIM else "nearest")
    unknown = [name for name in hidden if name not in layout]
    if unknown:
        raise ConfigError(
            f"actor_hidden_fields: {unknown} are not state fields; choose from {list(layout)}"
        )
    drop = {i for name in hidden for i in range(dim)[layout[name]]}
    return tuple(i for i in range(dim) if i not in drop)


class PartialInputTD3Policy(TD3Policy):
    """SBX's TD3 policy with the actor (and its target) applied to ``obs[..., keep]``.

    Everything SBX does with the actor goes through ``actor_state.apply_fn`` (acting, the
    target policy of TD3's targets, the actor loss), so replacing that one function and the
    actor's first-layer width is the whole change."""

    def __init__(
        self,
        *args,
        actor_keep: tuple[int, ...],
        actor_heads_by: tuple[int, ...] = (),
        **kwargs,
    ):
        self.actor_keep = tuple(int(i) for i in actor_keep)
        self.actor_heads_by = tuple(int(i) for i in actor_heads_by)
        """Indices of a one-hot in the state (the stage): one actor head per entry, or ()."""
        super().__init__(*args, **kwargs)

    def build(self, key, lr_schedule, qf_learning_rate):
        key = super().build(key, lr_schedule, qf_learning_rate)
        dim = int(np.prod(self.observation_space.shape))
        kept = self.actor_keep or self._default_keep(dim)
        if not kept or max(kept) >= dim:
            raise ConfigError(
                f"actor_hidden_fields: the actor's inputs {self.actor_keep} do not fit a "
                f"state of {dim} values"
            )
        actor = self._actor_module(kept)
        if actor is not self.actor:  # TD3Policy.build jitted its own actor's apply already
            actor.apply = jax.jit(actor.apply)  # type: ignore[method-assign]
            self.actor = actor
        self._rebuild_critic(key, qf_learning_rate)
        keep = jnp.asarray(kept)
        obs = jnp.asarray(self.observation_space.sample()[None])[..., keep]
        key, actor_key = jax.random.split(key)
        if self.actor_heads_by:
            if max(self.actor_heads_by) >= dim:
                raise ConfigError(
                    f"actor_stage_heads: the one-hot {self.actor_heads_by} is not in a state "
                    f"of {dim} values"
                )
            keys = jax.random.split(actor_key, len(self.actor_heads_by))
            params = jax.vmap(self.actor.init, in_axes=(0, None))(keys, obs)
            apply_fn = functools.partial(
                _apply_per_head, self.actor.apply, keep, jnp.asarray(self.actor_heads_by)
            )
        else:
            params = self.actor.init(actor_key, obs)
            apply_fn = functools.partial(_apply_on_kept, self.actor.apply, keep)
        self.actor_state = RLTrainState.create(
            apply_fn=apply_fn,
            params=params,
            target_params=params,
            tx=self.optimizer_class(learning_rate=lr_schedule(1), **self.optimizer_kwargs),
        )
        return key

    def _default_keep(self, dim: int) -> tuple[int, ...]:
        """The actor's inputs when ``actor_keep`` is empty: none (a `ConfigError`); a
        subclass whose actor may read the whole state returns ``range(dim)``."""
        return ()

    def _actor_module(self, keep: tuple[int, ...]) -> nn.Module:
        """The actor network on ``obs[..., keep]``: SBX's MLP as `TD3Policy.build` made it."""
        return self.actor

    def _critic_module(self) -> nn.Module | None:
        """The critics' network, or None to keep SBX's ``VectorCritic``."""
        return None

    def _rebuild_critic(self, key: jax.Array, qf_learning_rate: float) -> None:
        """Replace the critics' network and train state by `_critic_module`'s, if any."""
        critic = self._critic_module()
        if critic is None:
            return
        qf_key, dropout_key = jax.random.split(jax.random.fold_in(key, 1))
        obs = jnp.asarray(self.observation_space.sample()[None])
        action = jnp.asarray(self.action_space.sample()[None])
        params = critic.init({"params": qf_key, "dropout": dropout_key}, obs, action)
        self.qf = critic
        self.qf_state = RLTrainState.create(
            apply_fn=jax.jit(critic.apply),
            params=params,
            target_params=params,
            tx=self.optimizer_class(learning_rate=qf_learning_rate, **self.optimizer_kwargs),
        )


def _apply_on_kept(apply, keep, params, observations):
    return apply(params, observations[..., keep])


def _apply_per_head(apply, keep, one_hot, params, observations):
    """Every head on the kept inputs, then the head the one-hot names (an exact one-hot
    selects one head's action; the others get no gradient)."""
    actions = jax.vmap(apply, in_axes=(0, None))(params, observations[..., keep])
    weights = observations[..., one_hot]
    return jnp.einsum("k...a,...k->...a", actions, weights)
