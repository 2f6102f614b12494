"""Scenes as data: a layout (spool, C, start, every obstacle's pose and size) as a TOML file.

`cfrs scene` writes the layout an env draws for a seed; ``scene = FILE`` (env argument, and
``--scene`` of `cfrs eval`, `cfrs export` and `cfrs render`) runs any policy on it. A user
describes their own cell's clutter the same way::

    cell = "cluttered"
    spool = [0.30, -0.50]          # spool centre on the table (Region 1), m
    place = [0.20, 0.57]           # C: placement centre on the platform (Region 2), m
    start = [0.40, 0.20, 1.05]     # start TCP near A, m

    [[obstacle]]
    center = [0.55, -0.45]         # footprint centre, m
    yaw_deg = 30.0
    size = [0.32, 0.22, 0.48]      # length, width, height, m (a stack of four boxes)
    bottom = 0.75                  # what it stands on: the table top (0.75) or the platform (0.60)

`load_scene` checks everything and raises `SceneError` with one line naming the bad item: a
missing or non-finite number, a target outside its region, a box through the table or the
platform, overlapping the spool, inside the arm at A, or a scene with no path
(`clutter.check_feasible`).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from cfrs.atomic import atomic_open
from cfrs.envs.layout import (
    CELLS,
    MAX_OBSTACLES,
    Layout,
    _frozen,
    _rect_point_distance,
    rectangles_overlap,
)

__all__ = ["SceneError", "load_scene", "scene_text", "write_scene"]


class SceneError(ValueError):
    """A scene file is unusable; the message names the item and why."""


def scene_text(layout: Layout) -> str:
    """The TOML text of ``layout`` (`load_scene` reads it back to the same layout)."""

    def nums(a) -> str:
        return "[" + ", ".join(repr(float(v)) for v in a) + "]"

    lines = [
        f'cell = "{layout.spec.name}"',
        f"spool = {nums(layout.spool_xy)}",
        f"place = {nums(layout.place_xy)}",
        f"start = {nums(layout.start_tcp)}",
    ]
    for pose, size, bottom in zip(
        layout.obstacles, layout.obstacle_sizes, layout.obstacle_bottoms, strict=True
    ):
        lines += [
            "",
            "[[obstacle]]",
            f"center = {nums(pose[:2])}",
            f"yaw_deg = {math.degrees(float(pose[2]))!r}",
            f"size = {nums(size)}",
            f"bottom = {float(bottom)!r}",
        ]
    return "\n".join(lines) + "\n"


def write_scene(layout: Layout, path: str | Path) -> Path:
    """Write ``layout`` to ``path`` atomically; the path."""
    path = Path(path)
    with atomic_open(path) as fh:
        fh.write(scene_text(layout))
    return path


def _numbers(table: dict, key: str, n: int, where: str) -> np.ndarray:
    if key not in table:
        raise SceneError(f"{where}: missing {key!r}")
    value = table[key]
    values = value if isinstance(value, list) else [value]
    try:
        arr = np.array([float(v) for v in values])
    except (TypeError, ValueError):
        raise SceneError(f"{where}: {key} must be {n} number(s), got {value!r}") from None
    if arr.shape != (n,) or isinstance(value, list) != (n > 1):
        raise SceneError(f"{where}: {key} must be {n} number(s), got {value!r}")
    if not np.isfinite(arr).all():
        raise SceneError(f"{where}: {key} is not finite: {value!r}")
    return arr


def load_scene(path: str | Path, check_path: bool = True) -> Layout:
    """The layout of a scene file, checked (module docstring). ``check_path=False`` skips
    the planning check (the slowest, ~0.3 s)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(f"scene file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene file {path}: not TOML: {exc}") from None
    where = f"scene {path.name}"
    known = {"cell", "spool", "place", "start", "obstacle"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SceneError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    cell = data.get("cell", "cluttered")
    if cell not in CELLS:
        raise SceneError(f"{where}: cell must be one of {list(CELLS)}, got {cell!r}")
    spec = CELLS[cell]
    spool = _numbers(data, "spool", 2, where)
    place = _numbers(data, "place", 2, where)
    start = _numbers(data, "start", 3, where)
    if not spec.region_1.contains(spool):
        raise SceneError(f"{where}: spool {spool.tolist()} is outside Region 1 {spec.region_1}")
    if not spec.region_2.contains(place):
        raise SceneError(f"{where}: place {place.tolist()} is outside Region 2 {spec.region_2}")
    a, jitter = np.asarray(spec.start_tcp), np.asarray(spec.start_jitter)
    if np.any(np.abs(start - a) > jitter + 1e-9):
        raise SceneError(f"{where}: start {start.tolist()} is more than {jitter.tolist()} from A")
    rows = data.get("obstacle", [])
    if not isinstance(rows, list) or len(rows) > MAX_OBSTACLES:
        raise SceneError(f"{where}: at most {MAX_OBSTACLES} [[obstacle]] tables, got {rows!r}")
    poses, sizes, bottoms = [], [], []
    for k, row in enumerate(rows):
        item = f"{where}: obstacle {k}"
        if not isinstance(row, dict):
            raise SceneError(f"{item}: must be a table")
        extra = sorted(set(row) - {"center", "yaw_deg", "size", "bottom"})
        if extra:
            raise SceneError(f"{item}: unknown key(s) {extra}")
        centre = _numbers(row, "center", 2, item)
        yaw = math.radians(float(_numbers(row, "yaw_deg", 1, item)[0]))
        size = _numbers(row, "size", 3, item)
        bottom = float(_numbers(row, "bottom", 1, item)[0])
        if np.any(size <= 0.0):
            raise SceneError(f"{item}: size must be positive, got {size.tolist()}")
        pose = np.array([*centre, yaw])
        _check_solids(item, pose, size, bottom, spec, spool)
        poses.append(pose)
        sizes.append(size)
        bottoms.append(bottom)
    layout = Layout(
        _frozen(spool),
        _frozen(place),
        _frozen(start),
        _frozen(np.array(poses).reshape(-1, 3)),
        spec,
        np.array(sizes).reshape(-1, 3),
        np.array(bottoms),
    )
    _check_arm(where, layout, check_path)
    return layout


def _check_solids(item: str, pose, size, bottom: float, spec, spool: np.ndarray) -> None:
    """A box that passes through the table or the platform, or into the spool."""
    half = np.asarray(size[:2]) / 2
    top = bottom + size[2]
    for name, slab in (("table top", spec.table_top), ("platform", spec.platform)):
        lo, hi = np.asarray(slab.lo), np.asarray(slab.hi)
        centre = (lo[:2] + hi[:2]) / 2
        over = _overlaps_rect(pose, half, centre, (hi[:2] - lo[:2]) / 2)
        if over and bottom < hi[2] - 1e-6 and top > lo[2]:
            raise SceneError(
                f"{item} goes through the {name} (bottom z {bottom:.3f} < its top {hi[2]:.3f})"
            )
    spool_top = spec.table_z + spec.spool_height
    d = float(_rect_point_distance(pose[None], half, spool)[0])
    if d < spec.spool_radius and bottom < spool_top and top > spec.table_z:
        raise SceneError(f"{item} overlaps the spool ({d:.3f} m from its axis)")


def _overlaps_rect(pose, half, centre, rect_half) -> bool:
    other = np.array([*centre, 0.0])
    return bool(rectangles_overlap(np.asarray(pose), other, half, 0.0, rect_half))


def _check_arm(where: str, layout: Layout, check_path: bool) -> None:
    """An obstacle inside the arm at A, or (``check_path``) a scene with no path."""
    from cfrs.envs import tasks
    from cfrs.envs.clutter import LayoutRejected, check_feasible
    from cfrs.envs.scripted import SceneChecker
    from cfrs.envs.simulation import Simulation

    sim = Simulation(layout.spec)
    tasks.start_state(sim, layout, "reach")
    report = sim.collisions()
    if report.in_collision:
        pair = report.pairs[0]
        raise SceneError(f"{where}: {pair[1]} is inside the arm at the start A ({pair[0]})")
    if check_path:
        try:
            check_feasible(layout, sim, SceneChecker(sim))
        except LayoutRejected as why:
            raise SceneError(f"{where}: no path: {why}") from None
