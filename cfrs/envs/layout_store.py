"""Cluttered layouts on disk: each seeded draw is paid for once per machine, not once per process.

A cluttered reset with an explicit seed spends most of its time drawing the layout (the
feasibility check plans every stage: 0.6 s alone, 1.3 s beside a training run, about half
of a held-out reach episode). The held-out and validation seeds are the same for every run
and every evaluation, so `cfrs eval`, the validations of a training run and each trial of
`cfrs reproduce` draw the same layouts again. `LayoutStore` keeps each one with the random
generator's state after the draw, so a reset from the store is exactly the reset it replaces.

An entry is valid only for the code and libraries that drew it: the folder is named by a
fingerprint of every source and asset file of `cfrs.envs` and the versions of numpy, scipy
and MuJoCo. A change to any of them starts a fresh folder; nothing stale is ever read, and
the folders of other fingerprints can be deleted at any time (an entry is about 1 kB).

Where: ``$CFRS_LAYOUT_CACHE`` (``off`` turns it off), else ``$XDG_CACHE_HOME/cfrs/layouts``,
else ``~/.cache/cfrs/layouts``. A folder that cannot be written costs speed only.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from cfrs.atomic import atomic_write_text
from cfrs.envs.layout import CellSpec, Layout, _frozen

CACHE_VARIABLE = "CFRS_LAYOUT_CACHE"
OFF = ("off", "0", "false", "no")
ENVS_PACKAGE = Path(__file__).parent
FORMAT = 1
"""Version of the entry's JSON; part of the fingerprint."""


def default_root() -> Path | None:
    """The store's folder from the environment; None when it is turned off."""
    value = os.environ.get(CACHE_VARIABLE)
    if value is not None:
        return None if value.strip().lower() in OFF or not value.strip() else Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "cfrs" / "layouts"


@functools.cache
def code_fingerprint(package: Path = ENVS_PACKAGE) -> str:
    """16 hex digits over the bytes of every file of `package` (sources and assets, by
    relative path) and the versions of the libraries a draw depends on."""
    import mujoco
    import scipy

    digest = hashlib.sha256(f"format {FORMAT}".encode())
    for library in (np, scipy, mujoco):
        digest.update(f"{library.__name__} {library.__version__}\n".encode())
    files = (p for p in package.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    for path in sorted(files):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def spec_key(spec: CellSpec) -> str:
    """The cell's name and 12 hex digits of its full description (a user's own `CellSpec`
    named like a built-in one gets its own entries)."""
    return f"{spec.name}-{hashlib.sha256(repr(spec).encode()).hexdigest()[:12]}"


class LayoutStore:
    """Seeded cluttered layouts by (cell, obstacle count, seed), with the generator state."""

    def __init__(self, root: Path, fingerprint: str | None = None) -> None:
        self.root = Path(root) / (fingerprint or code_fingerprint())
        self._warned = False

    def path(self, spec: CellSpec, n_obstacles: int, seed: int) -> Path:
        return self.root / spec_key(spec) / f"{n_obstacles}_{seed}.json"

    def load(self, spec: CellSpec, n_obstacles: int, seed: int) -> tuple[Layout, dict] | None:
        """The stored layout and generator state; None when absent or unreadable (a torn or
        foreign file is drawn again and overwritten)."""
        try:
            entry = json.loads(self.path(spec, n_obstacles, seed).read_text("utf-8"))
            return _layout_from(entry, spec, n_obstacles), entry["rng_state"]
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def store(
        self, spec: CellSpec, n_obstacles: int, seed: int, layout: Layout, rng_state: dict
    ) -> None:
        """Write the entry atomically; a generator state JSON cannot hold, or a folder that
        cannot be written, leaves the store without it (one warning per store)."""
        try:
            text = json.dumps({"layout": layout.as_dict(), "rng_state": rng_state})
        except TypeError:
            return
        try:
            atomic_write_text(self.path(spec, n_obstacles, seed), text)
        except OSError as why:
            if not self._warned:
                self._warned = True
                warnings.warn(
                    f"layout store {self.root}: not written ({why}); set {CACHE_VARIABLE}=off "
                    "or to a writable folder",
                    stacklevel=2,
                )


@functools.cache
def default_store() -> LayoutStore | None:
    """The process's store from the environment (read once); None when turned off."""
    root = default_root()
    return None if root is None else LayoutStore(root)


def _layout_from(entry: dict[str, Any], spec: CellSpec, n_obstacles: int) -> Layout:
    d = entry["layout"]
    arrays = {k: np.asarray(v, dtype=float) for k, v in d.items()}
    layout = Layout(
        _frozen(arrays["spool_xy"]),
        _frozen(arrays["place_xy"]),
        _frozen(arrays["start_tcp"]),
        _frozen(arrays["obstacles"].reshape(-1, 3)),
        spec,
        arrays["obstacle_sizes"].reshape(-1, 3),
        arrays["obstacle_bottoms"].ravel(),
    )
    if layout.n_obstacles != n_obstacles:
        raise ValueError(f"entry holds {layout.n_obstacles} obstacles, not {n_obstacles}")
    return layout
