"""`cfrs scene`: write the layout an env draws for a seed as a scene file (`cfrs.envs.scene_file`).

The file is what `--scene` of `cfrs eval`, `cfrs export` and `cfrs render` reads back; a user
edits it (or writes one from scratch) to describe their own cell.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from cfrs.configuration import ConfigError


@dataclass(frozen=True)
class SceneConfig:
    """Write the layout of a seeded scene (spool, C, start, every obstacle) as a TOML file."""

    cell: Literal["paper", "cluttered"] = "cluttered"
    """The work cell: paper or cluttered (stacks in the way, `cfrs.envs.clutter`)."""
    seed: int = 0
    """Seed of the scene: the layout `env.reset(seed=...)` (and so `cfrs eval --seed`) draws."""
    n_obstacles: int = 5
    """Obstacles of the scene (0-10; the paper uses 3-7)."""
    out: Path = Path("runs/scenes/scene.toml")
    """The scene file to write (atomically)."""

    def __post_init__(self) -> None:
        if not 0 <= self.n_obstacles <= 10:
            raise ConfigError(f"n_obstacles must be in 0..10, got {self.n_obstacles}")
        if self.cell not in ("paper", "cluttered"):
            raise ConfigError(f"cell must be paper or cluttered, got {self.cell!r}")


def main(config: SceneConfig) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from cfrs.envs.cell_env import TextileCellEnv
    from cfrs.envs.scene_file import write_scene

    env = TextileCellEnv(segment="reach", cell=config.cell, n_obstacles=config.n_obstacles)
    try:
        env.reset(seed=config.seed)
        path = write_scene(env.layout, config.out)
    finally:
        env.close()
    print(path)
    return 0
