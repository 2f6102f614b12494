"""Encoders of the padded, masked obstacle set in the state observation.

With ``obstacles="all"`` the env's flat state vector holds, from index ``set_start``, a block
of ``n_items`` rows of ``item_dim`` floats, one row per obstacle, sorted by distance:

=====  ===================  =====  ============================================
index  field                unit   meaning
=====  ===================  =====  ============================================
0      mask                 -      1 for a real obstacle, 0 for a padding row
1-3    dx, dy, dz           m      obstacle centre minus the tool centre point
4-6    hx, hy, hz           m      half extents
7-8    cos 2yaw, sin 2yaw   -      yaw on a half turn (a box is symmetric under pi)
=====  ===================  =====  ============================================

Why a set encoder. A plain MLP over the block learns "the obstacle in slot 3" as a separate
input from "the obstacle in slot 4", although the two swap whenever their distances cross,
and it spends weights on padding. The encoders here see each obstacle through one shared
per-item network and pool with a symmetric operation, so their output does not depend on the
row order and padding rows, whatever they hold, do not reach it.

Kinds (`ObstacleSetEncoder`):

* ``"deepsets"`` (Zaheer et al. 2017): per-item MLP, masked mean and masked max pooled and
  concatenated, then an MLP.
* ``"attention"``: one learned query attends over the item embeddings (a Set Transformer's
  pooling by multi-head attention, Lee et al. 2019), padding rows masked out of the keys; a
  set with no real items reads a learned empty embedding instead, since a softmax over no
  keys is undefined.
* ``"flat"``: an MLP over the whole sorted, padded block. It is *not* permutation invariant;
  it is the baseline the set encoders are compared against.

Both invariant kinds also read the fraction of real rows, which mean pooling and attention
weights otherwise normalise away. Rows count as real where ``mask > 0.5``: the block must
reach the extractor unnormalised (a `VecNormalize` over the state would shift the mask and
the zero padding).

`StateWithObstacleSetExtractor` cuts the block out of the state, encodes it and appends the
features to the rest of the state, which passes through as is. `set_encoder_policy_kwargs`
builds the ``policy_kwargs`` entries for SB3's TD3, SAC and DDPG. Those algorithms default to
``share_features_extractor=False``: actor, critic and their targets each own an extractor, so
the set encoder is trained by the critic's TD error as well as by the actor's loss; this
module leaves that default alone.
"""

from __future__ import annotations

from typing import Any, Literal, get_args

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

SetKind = Literal["deepsets", "attention", "flat"]
SET_KINDS: tuple[str, ...] = get_args(SetKind)
"""Encoder kinds, invariant ones first."""


def _check_encoder_args(kind: str, n_items: int, item_dim: int, out_dim: int) -> None:
    """Fail on arguments no encoder can be built from, naming the bad one."""
    if kind not in SET_KINDS:
        raise ValueError(f"kind={kind!r} is not one of {', '.join(SET_KINDS)}")
    if n_items <= 0:
        raise ValueError(f"n_items must be positive, got {n_items}")
    if item_dim < 2:
        raise ValueError(f"item_dim must hold the mask and at least one feature, got {item_dim}")
    if out_dim <= 0:
        raise ValueError(f"set_features (out_dim) must be positive, got {out_dim}")


def _mlp(n_in: int, n_hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(n_in, n_hidden), nn.ReLU(), nn.Linear(n_hidden, n_out), nn.ReLU()
    )


class ObstacleSetEncoder(nn.Module):
    """``(batch, n_items, item_dim)`` obstacle rows -> ``(batch, out_dim)`` features.

    Padding rows are replaced by zeros before any layer reads them and left out of every
    pooling, so their contents (NaN included) cannot change the output or the gradients.

    Args:
        n_items: rows in the padded block.
        item_dim: floats per row, the mask first.
        kind: one of `SET_KINDS` (see the module docstring).
        out_dim: size of the output features.
        hidden: width of the per-item network and of the pooled embedding.
        heads: attention heads (``"attention"`` only); must divide `hidden`.
    """

    def __init__(
        self,
        n_items: int = 10,
        item_dim: int = 9,
        kind: SetKind = "deepsets",
        out_dim: int = 64,
        hidden: int = 64,
        heads: int = 4,
    ):
        super().__init__()
        _check_encoder_args(kind, n_items, item_dim, out_dim)
        if hidden <= 0:
            raise ValueError(f"hidden must be positive, got {hidden}")
        if kind == "attention" and (heads <= 0 or hidden % heads):
            raise ValueError(f"heads must be a positive divisor of hidden={hidden}, got {heads}")
        self.n_items, self.item_dim, self.kind, self.out_dim = n_items, item_dim, kind, out_dim
        if kind == "flat":
            self.flat = _mlp(n_items * item_dim, hidden, out_dim)
            return
        # The mask column is 1 on every row the per-item network sees: it carries nothing.
        self.item_mlp = _mlp(item_dim - 1, hidden, hidden)
        if kind == "deepsets":
            self.head = nn.Sequential(nn.Linear(2 * hidden + 1, out_dim), nn.ReLU())
        else:
            self.query = nn.Parameter(th.randn(1, 1, hidden) / hidden**0.5)
            self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
            self.empty = nn.Parameter(th.zeros(hidden))
            self.head = nn.Sequential(nn.Linear(hidden + 1, out_dim), nn.ReLU())

    def forward(self, items: th.Tensor) -> th.Tensor:
        if items.shape[1:] != (self.n_items, self.item_dim):
            raise ValueError(
                f"items must be (batch, {self.n_items}, {self.item_dim}), got {tuple(items.shape)}"
            )
        real = items[..., 0] > 0.5  # (B, N)
        items = th.where(real.unsqueeze(-1), items, th.zeros((), dtype=items.dtype))
        if self.kind == "flat":
            return self.flat(items.flatten(1))
        h = self.item_mlp(items[..., 1:])  # (B, N, hidden)
        count = real.sum(1, keepdim=True)  # (B, 1)
        some = count > 0
        fraction = count.to(h.dtype) / self.n_items
        if self.kind == "deepsets":
            m = real.unsqueeze(-1)
            mean = (h * m).sum(1) / count.clamp(min=1)
            peak = h.masked_fill(~m, float("-inf")).amax(1)
            peak = th.where(some, peak, th.zeros((), dtype=h.dtype))
            return self.head(th.cat([mean, peak, fraction], dim=1))
        # A softmax over no keys is undefined (NaN in some torch versions, zeros in others):
        # empty sets attend to their zeroed rows instead, then read the empty embedding.
        ignore = ~real & some
        query = self.query.expand(h.shape[0], -1, -1)
        pooled, _ = self.attention(query, h, h, key_padding_mask=ignore, need_weights=False)
        pooled = th.where(some, pooled.squeeze(1), self.empty)
        return self.head(th.cat([pooled, fraction], dim=1))


class StateWithObstacleSetExtractor(BaseFeaturesExtractor):
    """State passed through as is, its obstacle block replaced by `ObstacleSetEncoder` features.

    Output: ``[state before the block | state after it | set features]``, so
    ``features_dim = obs_dim - n_items * item_dim + set_features``.

    Args:
        observation_space: the env's flat state Box.
        set_start: index of the block's first float in the state.
        n_items, item_dim, kind: passed to `ObstacleSetEncoder`.
        set_features: the encoder's ``out_dim``.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        set_start: int,
        n_items: int = 10,
        item_dim: int = 9,
        kind: SetKind = "deepsets",
        set_features: int = 64,
    ):
        _check_encoder_args(kind, n_items, item_dim, set_features)
        if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"observation_space must be a flat (1-D) Box, got {observation_space}")
        obs_dim = observation_space.shape[0]
        set_end = set_start + n_items * item_dim
        if set_start < 0 or set_end > obs_dim:
            raise ValueError(
                f"set_start={set_start}: the block [{set_start}, {set_end}) of "
                f"n_items={n_items} x item_dim={item_dim} does not fit the {obs_dim}-float state"
            )
        super().__init__(observation_space, obs_dim - (set_end - set_start) + set_features)
        self.set_start, self.set_end = set_start, set_end
        self.encoder = ObstacleSetEncoder(n_items, item_dim, kind, set_features)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        block = observations[:, self.set_start : self.set_end]
        items = block.reshape(-1, self.encoder.n_items, self.encoder.item_dim)
        rest = [observations[:, : self.set_start], observations[:, self.set_end :]]
        return th.cat([*rest, self.encoder(items)], dim=1)


def set_encoder_policy_kwargs(
    set_start: int,
    kind: SetKind,
    n_items: int = 10,
    item_dim: int = 9,
    set_features: int = 64,
) -> dict[str, Any]:
    """The ``policy_kwargs`` entries that put `StateWithObstacleSetExtractor` in an SB3 policy.

    Merge them with other entries (``net_arch``, ...). Arguments are checked here, so a bad
    one fails before the model is built; the slice is checked once SB3 passes the space.
    """
    _check_encoder_args(kind, n_items, item_dim, set_features)
    if set_start < 0:
        raise ValueError(f"set_start must be non-negative, got {set_start}")
    return {
        "features_extractor_class": StateWithObstacleSetExtractor,
        "features_extractor_kwargs": {
            "set_start": set_start,
            "n_items": n_items,
            "item_dim": item_dim,
            "kind": kind,
            "set_features": set_features,
        },
    }
