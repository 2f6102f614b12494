"""The JAX half of the checkpoints: an SBX model's learning state as named NumPy arrays.

An SBX model keeps its learning state in flax train states (parameters, target parameters,
optax optimizer states and step counts) and in JAX PRNG keys, not in torch modules. Only
their leaves are stored: `model_leaves` flattens each tree with `jax.tree_util` into
``(path, array)`` pairs, where the path (e.g. ``.params['params']['Dense_0']['kernel']``)
names the leaf. The tree structure itself is never written: a restore takes it from a model
freshly built with `cfrs.agents.make_agent` from the same config, so nothing in the file
decides what objects are created. `leaf_mismatches` lists where saved leaves do not fit
that model (count, path, shape, dtype) and `load_leaves` puts them in.

The keys are stored too (``key``: the algorithm's training key; ``policy_key`` and
``policy_noise_key``: the keys SAC's stochastic actions are drawn with). Without them a
restored model would draw other target-policy noise and other exploration actions than the
run it continues, and a resume could not repeat the uninterrupted run.

This module imports JAX; `cfrs.agents.checkpoints` imports it only for SBX models.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

Leaves = list[tuple[str, np.ndarray]]
"""(path, array) of every leaf of one tree, in `jax.tree_util` order."""

_POLICY_KEYS = {"policy_key": "key", "policy_noise_key": "noise_key"}
"""Stored name -> attribute of ``model.policy`` holding a PRNG key."""


def model_trees(model) -> dict[str, Any]:
    """The pytrees that make up an SBX model's learning state, by stored name."""
    trees: dict[str, Any] = {
        "actor_state": model.policy.actor_state,
        "qf_state": model.policy.qf_state,
    }
    if getattr(model, "ent_coef_state", None) is not None:  # SAC's entropy coefficient
        trees["ent_coef_state"] = model.ent_coef_state
    trees["key"] = model.key
    for name, attribute in _POLICY_KEYS.items():
        if getattr(model.policy, attribute, None) is not None:
            trees[name] = getattr(model.policy, attribute)
    return trees


def _set_tree(model, name: str, tree: Any) -> None:
    if name in ("actor_state", "qf_state"):
        setattr(model.policy, name, tree)
    elif name in _POLICY_KEYS:
        setattr(model.policy, _POLICY_KEYS[name], tree)
    else:
        setattr(model, name, tree)


def _is_typed_key(leaf: Any) -> bool:
    return isinstance(leaf, jax.Array) and jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def _to_numpy(leaf: Any) -> np.ndarray:
    """A leaf as the array JAX would compute with (Python scalars become int32/float32)."""
    if _is_typed_key(leaf):
        leaf = jax.random.key_data(leaf)
    return np.asarray(jax.device_get(jnp.asarray(leaf)))


def _flatten(tree: Any) -> Leaves:
    with_paths, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(path), _to_numpy(leaf)) for path, leaf in with_paths]


def model_leaves(model) -> dict[str, Leaves]:
    """Every leaf of every tree of `model`, as NumPy arrays named by their tree paths."""
    return {name: _flatten(tree) for name, tree in model_trees(model).items()}


def leaf_mismatches(model, saved: dict[str, Leaves]) -> list[str]:
    """Where `saved` does not fit `model`'s trees (empty: it fits)."""
    expected = model_leaves(model)
    if set(saved) != set(expected):
        return [f"trees {sorted(saved)} != {sorted(expected)}"]
    problems = []
    for name, leaves in expected.items():
        stored = saved[name]
        if len(stored) != len(leaves):
            problems.append(f"{name}: {len(stored)} leaves, the model has {len(leaves)}")
            continue
        for (path, want), (saved_path, got) in zip(leaves, stored, strict=True):
            if saved_path != path:
                problems.append(f"{name}: leaf {saved_path} where the model has {path}")
            elif got.shape != want.shape or got.dtype != want.dtype:
                problems.append(
                    f"{name}{path}: saved {got.dtype}{list(got.shape)}, "
                    f"the model has {want.dtype}{list(want.shape)}"
                )
    return problems


def load_leaves(model, saved: dict[str, Leaves]) -> None:
    """Put `saved` (checked with `leaf_mismatches`) into `model`'s trees."""
    for name, tree in model_trees(model).items():
        old, treedef = jax.tree_util.tree_flatten(tree)
        new = []
        for before, (_, array) in zip(old, saved[name], strict=True):
            leaf = jnp.asarray(array)
            if _is_typed_key(before):
                leaf = jax.random.wrap_key_data(leaf, impl=jax.random.key_impl(before))
            new.append(leaf)
        _set_tree(model, name, jax.tree_util.tree_unflatten(treedef, new))
