"""An SBX TD3/DDPG policy whose actor and critics read the obstacle set through DeepSets.

Why. With ``obstacles="all"`` the state ends with every movable obstacle, one row each,
nearest first (`cfrs.agents.set_encoder` documents the rows). SBX's MLP over those 153
numbers learned nothing on the cluttered reach in 40k steps (0 of 20 validation layouts at
every 5k, layer norm or not), where the same recipe on the localized state held 18 of 20 at
25k (benchmarks/RESULTS.md, issue 28). The rows are re-sorted every step, so an obstacle
jumps from one slot to another as the arm moves past it, and half the block is padding. The
torch encoders of `cfrs.agents.set_encoder` fix both, but run on SB3, several times slower
per update than SBX. This module is the same DeepSets encoder in flax for SBX:

* one per-item MLP on every real row (padding rows are zeroed before it and left out of the
  pools), masked mean and max pooled, with the fraction of real rows, then a dense layer;
* the features replace the block; the rest of the state passes through as is;
* the features are scaled by a learned gate that starts at 0 (ReZero, Bachlechner et al.
  2020): a fresh learner is the localized-state learner, which learns the cluttered reach,
  and the set enters as far as the gradient finds it useful. Without the gate, SBX
  DeepSets learned nothing to 20k steps (0 of 20; the arm drove 0.8-1.3 m away from B in
  its training episodes at 5-15k, where the localized learner was 0.3 m from it);
* the actor and each critic own an encoder, as SB3's default (``share_features_extractor=
  False``): the critics' encoders learn from the TD error, the actor's from its loss.

The output is invariant to the order of the rows and to what padding rows hold (tested).
Not a learning aid: the networks read only the policy's own observation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import flax.linen as nn
import jax.numpy as jnp
import numpy as np

from cfrs.agents.actor_inputs import PartialInputTD3Policy
from cfrs.configuration import ConfigError

SET_HIDDEN = 64
"""Width of the per-item MLP's two layers."""


class ObstacleSetFeatures(nn.Module):
    """Flat state ``(..., dim)`` -> the state without its obstacle block, then ``out_dim``
    DeepSets features of the block (rows ``[set_start, set_start + n_items * item_dim)``,
    column 0 the mask)."""

    set_start: int
    n_items: int
    item_dim: int
    out_dim: int = 64

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        stop = self.set_start + self.n_items * self.item_dim
        rest = jnp.concatenate([x[..., : self.set_start], x[..., stop:]], axis=-1)
        # The per-item MLP runs on one (rows, item_dim) matrix: the same numbers as on the
        # (..., n_items, item_dim) block, and the encoder's gradient 1.5-1.9x faster on
        # XLA's CPU (benchmarks/RESULTS.md, time to a working planner).
        rows = x[..., self.set_start : stop].reshape(-1, self.item_dim)
        is_real = rows[:, :1] > 0.5
        real = is_real.astype(x.dtype)
        h = jnp.where(is_real, rows[:, 1:], 0.0)  # not a product: NaN * 0 is NaN
        h = nn.relu(nn.Dense(SET_HIDDEN)(h))
        h = nn.relu(nn.Dense(SET_HIDDEN)(h)) * real
        h = h.reshape(*x.shape[:-1], self.n_items, SET_HIDDEN)
        real = real.reshape(*x.shape[:-1], self.n_items, 1)
        count = real.sum(axis=-2)
        mean = h.sum(axis=-2) / jnp.maximum(count, 1.0)
        peak = h.max(axis=-2)  # h >= 0 and padding rows are 0, so they never win the max
        pooled = jnp.concatenate([mean, peak, count / self.n_items], axis=-1)
        gate = self.param("gate", nn.initializers.zeros, ())
        features = gate * nn.relu(nn.Dense(self.out_dim)(pooled))
        return jnp.concatenate([rest, features], axis=-1)


@dataclass(frozen=True)
class SetBlock:
    """Where the obstacle block lies in a network's input, and how wide its features are."""

    start: int
    n_items: int
    item_dim: int
    features: int = 64

    def encoder(self) -> ObstacleSetFeatures:
        """A fresh encoder (call it inside the owning module's compact ``__call__``)."""
        return ObstacleSetFeatures(self.start, self.n_items, self.item_dim, self.features)


class SetActor(nn.Module):
    """SBX's TD3 actor (MLP, tanh) on `ObstacleSetFeatures` of its input."""

    net_arch: Sequence[int]
    action_dim: int
    block: SetBlock

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        x = self.block.encoder()(x)
        for n_units in self.net_arch:
            x = nn.relu(nn.Dense(n_units)(x))
        return nn.tanh(nn.Dense(self.action_dim)(x))


class SetCritic(nn.Module):
    """SBX's continuous critic (MLP on features and action) on `ObstacleSetFeatures`."""

    net_arch: Sequence[int]
    block: SetBlock
    use_layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
        x = self.block.encoder()(x)
        x = jnp.concatenate([x, action], -1)
        for n_units in self.net_arch:
            x = nn.Dense(n_units)(x)
            if self.use_layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return nn.Dense(1)(x)


class SetVectorCritic(nn.Module):
    """``n_critics`` independent `SetCritic`, stacked on axis 0 as SBX's ``VectorCritic``."""

    net_arch: Sequence[int]
    block: SetBlock
    use_layer_norm: bool = False
    n_critics: int = 2

    @nn.compact
    def __call__(self, obs: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
        critics = nn.vmap(
            SetCritic,
            variable_axes={"params": 0},
            split_rngs={"params": True, "dropout": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.n_critics,
        )
        return critics(
            net_arch=self.net_arch, block=self.block, use_layer_norm=self.use_layer_norm
        )(obs, action)


class SetEncoderTD3Policy(PartialInputTD3Policy):
    """`PartialInputTD3Policy` whose actor and critics are `SetActor` / `SetVectorCritic`.

    ``set_start`` is the block's index in the env's state; the actor reads ``obs[...,
    actor_keep]`` (all of it when ``actor_keep`` is empty), in which the block must survive
    whole."""

    def __init__(
        self,
        *args,
        set_start: int,
        set_items: int,
        set_item_dim: int,
        set_features: int = 64,
        actor_keep: tuple[int, ...] = (),
        **kwargs,
    ):
        self.block = SetBlock(int(set_start), int(set_items), int(set_item_dim), int(set_features))
        super().__init__(*args, actor_keep=actor_keep, **kwargs)

    def _default_keep(self, dim: int) -> tuple[int, ...]:
        return tuple(range(dim))

    def _actor_module(self, keep: tuple[int, ...]) -> nn.Module:
        b = self.block
        rows = tuple(range(b.start, b.start + b.n_items * b.item_dim))
        where = [keep.index(i) if i in keep else -1 for i in rows]
        if -1 in where or where != list(range(where[0], where[0] + len(rows))):
            raise ConfigError(
                "actor_hidden_fields: the set encoder's actor must read the whole obstacle_set"
            )
        return SetActor(
            net_arch=self.net_arch_pi,
            action_dim=int(np.prod(self.action_space.shape)),
            block=dataclasses.replace(self.block, start=where[0]),
        )

    def _critic_module(self) -> nn.Module:
        return SetVectorCritic(
            net_arch=self.net_arch_qf,
            block=self.block,
            use_layer_norm=self.layer_norm,
            n_critics=self.n_critics,
        )
