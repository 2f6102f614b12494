"""The layouts an env's resets draw in its cell: the paper cell's sampler, or the cluttered
cell's feasibility-checked one (`cfrs.envs.clutter`), cached by seed.

A cluttered layout drawn for an explicit seed is cached with the generator's state after the
draw (`LAYOUT_CACHE`): the validation and evaluation seeds come back every few thousand
steps, and the feasibility check costs ~0.3 s. Restoring the state makes a cached reset
exactly the reset it replaces. Behind it, `layout_store` keeps them on disk for every other
process of the machine (each trial of a sweep evaluates the same held-out seeds).
"""

from __future__ import annotations

import numpy as np

from cfrs.envs import layout_store
from cfrs.envs.layout import CellSpec, Layout, sample_layout

LAYOUT_CACHE: dict[tuple, tuple[Layout, dict]] = {}
"""Cluttered layouts by (cell, n_obstacles, seed), with the generator state after the draw."""
LAYOUT_CACHE_SIZE = 4096


class LayoutDraws:
    """Layouts of one cell; the cluttered cell's sampler is built on first use (it holds a
    scratch simulation)."""

    def __init__(self, spec: CellSpec) -> None:
        self.spec = spec
        self.sampler = None
        """The `clutter.ClutterSampler` once a cluttered layout has been drawn."""

    def draw(self, rng: np.random.Generator, n_obstacles: int, seed: int | None) -> Layout:
        """A layout from ``rng`` (``seed``: the one it was seeded with, None if not)."""
        cell = self.spec.name
        if cell == "paper":
            return sample_layout(rng, n_obstacles, self.spec)
        key = (cell, n_obstacles, seed)
        if seed is not None and key in LAYOUT_CACHE:
            layout, state = LAYOUT_CACHE[key]
            rng.bit_generator.state = state
            return layout
        store = layout_store.default_store() if seed is not None else None
        stored = None if store is None else store.load(self.spec, n_obstacles, seed)
        if stored is not None:
            layout, state = stored
            rng.bit_generator.state = state
            self._remember(key, layout, state)
            return layout
        if self.sampler is None:
            from cfrs.envs.clutter import ClutterSampler

            self.sampler = ClutterSampler(self.spec)
        layout = self.sampler.sample(rng, n_obstacles)
        if seed is not None:
            state = rng.bit_generator.state
            self._remember(key, layout, state)
            if store is not None:
                store.store(self.spec, n_obstacles, seed, layout, state)
        return layout

    @staticmethod
    def _remember(key: tuple, layout: Layout, state: dict) -> None:
        if len(LAYOUT_CACHE) >= LAYOUT_CACHE_SIZE:
            LAYOUT_CACHE.pop(next(iter(LAYOUT_CACHE)))
        LAYOUT_CACHE[key] = (layout, state)
