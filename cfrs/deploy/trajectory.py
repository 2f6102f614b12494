"""The trajectory file of `cfrs export` and `cfrs replay`: one recorded episode
(`Trajectory`), its formats, writing and reading it.

A trajectory samples the simulation after the reset and after every control step of 40 ms
(`cfrs.deploy.export`): the time, the measured joint angles, the servo targets, the TCP pose,
the claw target and whether the spool is welded to the claw, and the episode's events (claw,
weld, stages reached). The layout is stored with the cell's digest, so the scene can be
rebuilt exactly (`cfrs.deploy.replay`).

Formats (`write_trajectory`, `read_trajectory`; units in every column name)
    json      ``{"format", "version", "meta", "layout", "columns", "rows", "events"}``
    csv       comment lines first: ``# cfrs-trajectory 1``, ``# meta: {JSON}`` (versions, env,
              policy, seed, outcome, layout, events), a line of units, then a header such as
              ``t[s],env_step[1],q_shoulder_pan[rad],...,q_cmd_wrist_3[rad],tcp_x[m],...``
    urscript  a UR controller program (`cfrs.deploy.urscript`); output only

Both text formats name the versions of cfrs, MuJoCo and the layout format. A failed episode
(collision, step limit, failed skill, planning) is refused unless ``allow_failed``; then the
file says so (``meta.outcome``, and a NOTE line).

Bad files raise `TrajectoryError` (one line from `cfrs`) naming the problem:
a missing or unreadable file, a corrupt one, a wrong format or version, missing columns,
wrong units, a layout that cannot be rebuilt in this cell.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError

__all__ = [
    "COLUMNS",
    "Trajectory",
    "TrajectoryError",
    "cell_digest",
    "read_trajectory",
    "trajectory_text",
    "write_trajectory",
]

FORMAT = "cfrs-trajectory"
FORMAT_VERSION = 1
LAYOUT_VERSION = 1
"""Version of the stored layout's fields (spool_xy, place_xy, start_tcp, obstacles)."""
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "s"),
    ("env_step", "1"),
    *((f"q_{j}", "rad") for j in JOINTS),
    *((f"q_cmd_{j}", "rad") for j in JOINTS),
    ("tcp_x", "m"),
    ("tcp_y", "m"),
    ("tcp_z", "m"),
    ("tcp_qw", "1"),
    ("tcp_qx", "1"),
    ("tcp_qy", "1"),
    ("tcp_qz", "1"),
    ("claw", "m"),
    ("attached", "1"),
)
"""Numeric columns (name, unit): simulated time; the env step that produced the sample (0:
the reset); measured joint angles; servo targets (what a robot is commanded); TCP position
and orientation quaternion (w, x, y, z) in the world (base of the arm at (0, 0, 0.80));
the claw's radial finger target; 1 while the spool is welded to the claw. A text column
``stage`` follows in CSV."""


class TrajectoryError(ConfigError):
    """A trajectory file that cannot be used (names the file and the problem); `cfrs`
    reports it in one line, as a bad config value."""


# ---- the trajectory -------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One recorded episode."""

    meta: dict[str, Any]
    """Versions, env, policy, seed, outcome, frame_skip, physics_dt (see `record_episode`)."""
    layout: Any
    """The `cfrs.envs.layout.Layout` of the episode."""
    data: np.ndarray
    """(T, len(COLUMNS)) samples, columns as `COLUMNS`."""
    stages: tuple[str, ...]
    """The env's stage at every sample."""
    events: tuple[dict[str, Any], ...]
    """{"sample", "t", "kind", ...}: claw_open, claw_close, attach, release, stage_reached."""

    def column(self, name: str) -> np.ndarray:
        names = [c for c, _ in COLUMNS]
        return self.data[:, names.index(name)]

    def columns(self, prefix: str) -> np.ndarray:
        """The six joint columns ``prefix + joint`` (e.g. 'q_cmd_'), (T, 6)."""
        return np.stack([self.column(prefix + j) for j in JOINTS], axis=1)


def versions(spec: Any = None) -> dict[str, Any]:
    import mujoco

    try:
        cfrs_version = metadata.version("cfrs")
    except metadata.PackageNotFoundError:
        cfrs_version = "unknown"
    return {
        "cfrs": cfrs_version,
        "mujoco": mujoco.__version__,
        "layout_version": LAYOUT_VERSION,
        "cell": cell_digest(spec),
    }


def cell_digest(spec: Any = None) -> str:
    """A short digest of a cell's dimensions (default `layout.CELL`): a layout is rebuilt
    only in the cell it was sampled in. The paper cell's digest is unchanged by the cluttered
    cell (its spec's ``name`` is left out), so older files still replay."""
    from cfrs.envs.layout import CELL

    fields = dataclasses.asdict(spec or CELL)
    fields.pop("name", None)
    return hashlib.sha256(repr(fields).encode()).hexdigest()[:16]


def cell_of_digest(digest: str) -> Any:
    """The `CellSpec` whose digest is ``digest``, or None."""
    from cfrs.envs.layout import CELLS

    return next((s for s in CELLS.values() if cell_digest(s) == digest), None)


def layout_from_dict(data: Any, source: str, spec: Any = None) -> Any:
    """The `Layout` of a file's layout record in cell ``spec`` (default the paper's), or
    `TrajectoryError` saying why not."""
    from cfrs.envs.layout import CELL, MAX_OBSTACLES, Layout

    spec = spec or CELL

    where = f"{source}: layout cannot be rebuilt"
    if not isinstance(data, dict):
        raise TrajectoryError(f"{where}: no layout record")
    arrays = {}
    for key, shape in (("spool_xy", (2,)), ("place_xy", (2,)), ("start_tcp", (3,))):
        try:
            value = np.asarray(data[key], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise TrajectoryError(f"{where}: {key} missing or not numbers") from None
        if value.shape != shape or not np.isfinite(value).all():
            raise TrajectoryError(f"{where}: {key} must be {shape[0]} finite numbers")
        arrays[key] = value
    try:
        obstacles = np.asarray(data["obstacles"], dtype=float).reshape(-1, 3)
    except (KeyError, TypeError, ValueError):
        raise TrajectoryError(f"{where}: obstacles must be rows of (x, y, yaw)") from None
    if len(obstacles) > MAX_OBSTACLES or not np.isfinite(obstacles).all():
        raise TrajectoryError(f"{where}: {len(obstacles)} obstacles (at most {MAX_OBSTACLES})")
    if not spec.region_1.contains(arrays["spool_xy"]):
        raise TrajectoryError(f"{where}: spool_xy {arrays['spool_xy'].tolist()} is off Region 1")
    if not spec.region_2.contains(arrays["place_xy"]):
        raise TrajectoryError(f"{where}: place_xy {arrays['place_xy'].tolist()} is off Region 2")
    for a in (*arrays.values(), obstacles):
        a.setflags(write=False)
    n = len(obstacles)
    try:  # absent in files of the paper cell written before the cluttered cell
        sizes = np.asarray(data.get("obstacle_sizes", spec.obstacle_size * n), float).reshape(n, 3)
        bottoms = np.asarray(data.get("obstacle_bottoms", [spec.table_z] * n), float).reshape(n)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{where}: obstacle_sizes / obstacle_bottoms do not fit") from None
    if not (np.isfinite(sizes).all() and np.isfinite(bottoms).all() and (sizes > 0).all()):
        raise TrajectoryError(f"{where}: obstacle sizes must be positive finite numbers")
    return Layout(
        arrays["spool_xy"], arrays["place_xy"], arrays["start_tcp"], obstacles, spec, sizes, bottoms
    )


# ---- files ----------------------------------------------------------------------------------


def _header_names() -> list[str]:
    return [f"{c}[{u}]" for c, u in COLUMNS] + ["stage"]


def trajectory_text(traj: Trajectory, fmt: str) -> str:
    """The file text of ``traj`` in ``fmt`` (csv, json, urscript)."""
    meta = {**traj.meta, "format": FORMAT, "version": FORMAT_VERSION}
    if fmt == "json":
        doc = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "meta": meta,
            "layout": traj.layout.as_dict(),
            "columns": _header_names(),
            "rows": [[*row.tolist(), s] for row, s in zip(traj.data, traj.stages, strict=True)],
            "events": list(traj.events),
        }
        if not traj.meta["success"]:
            doc["note"] = f"this episode did not succeed ({traj.meta['outcome']})"
        return json.dumps(doc, indent=None, allow_nan=False) + "\n"
    if fmt == "csv":
        buffer = io.StringIO()
        buffer.write(f"# {FORMAT} {FORMAT_VERSION}\n")
        if not traj.meta["success"]:
            buffer.write(f"# NOTE: this episode did not succeed ({traj.meta['outcome']})\n")
        record = {"meta": meta, "layout": traj.layout.as_dict(), "events": list(traj.events)}
        buffer.write(f"# meta: {json.dumps(record, allow_nan=False)}\n")
        units = ", ".join(f"{c} [{u}]" for c, u in COLUMNS)
        buffer.write(f"# units: {units}; quaternion (w, x, y, z); world frame\n")
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(_header_names())
        for row, stage in zip(traj.data, traj.stages, strict=True):
            writer.writerow([repr(float(v)) for v in row] + [stage])
        return buffer.getvalue()
    if fmt == "urscript":
        from cfrs.deploy.urscript import urscript_program

        return urscript_program(traj)
    raise ConfigError(f"format must be csv, json or urscript, got {fmt!r}")


def write_trajectory(traj: Trajectory, path: Path, fmt: str) -> None:
    atomic_write_text(Path(path), trajectory_text(traj, fmt))


def _check_columns(names: list[str], source: str) -> None:
    expected = _header_names()
    if names == expected:
        return
    given = {}
    for name in names:
        base, _, unit = name.partition("[")
        given[base] = unit.rstrip("]") if unit else None
    for column, unit in [*COLUMNS, ("stage", None)]:
        if column not in given:
            raise TrajectoryError(f"{source}: column {column!r} is missing")
        if given[column] != unit:
            raise TrajectoryError(
                f"{source}: column {column!r} is in [{given[column]}], expected [{unit}]"
            )
    raise TrajectoryError(f"{source}: columns {names} are not {expected} in this order")


def _rows(rows: list[list[Any]], source: str, line0: int) -> tuple[np.ndarray, tuple[str, ...]]:
    width = len(COLUMNS) + 1
    data, stages = [], []
    for k, row in enumerate(rows):
        where = f"{source}: row {k + line0}"
        if len(row) != width:
            raise TrajectoryError(f"{where} has {len(row)} values, expected {width}")
        try:
            values = [float(v) for v in row[:-1]]
        except (TypeError, ValueError):
            raise TrajectoryError(f"{where}: a value is not a number") from None
        if not all(math.isfinite(v) for v in values):
            raise TrajectoryError(f"{where}: a value is not finite")
        data.append(values)
        stages.append(str(row[-1]))
    if not data:
        raise TrajectoryError(f"{source}: no samples")
    return np.array(data), tuple(stages)


def read_trajectory(path: str | Path) -> Trajectory:
    """A trajectory file written by `write_trajectory` (csv or json, by content)."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text("utf-8")
    except FileNotFoundError:
        raise TrajectoryError(f"{source}: no such trajectory file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{source}: cannot read: {exc}") from None
    stripped = text.lstrip()
    if "\ndef cfrs_trajectory():" in text:
        raise TrajectoryError(
            f"{source}: a URScript program is for the robot and is not replayed; replay the "
            "CSV or JSON export of the episode"
        )
    if stripped.startswith("{"):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TrajectoryError(f"{source}: corrupt JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise TrajectoryError(f"{source}: not a {FORMAT} file")
        meta, layout, events = doc.get("meta"), doc.get("layout"), doc.get("events", [])
        _check_format(doc.get("format"), doc.get("version"), source)
        columns = doc.get("columns")
        if not isinstance(columns, list):
            raise TrajectoryError(f"{source}: no columns list")
        _check_columns(columns, source)
        rows = doc.get("rows")
        if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
            raise TrajectoryError(f"{source}: rows must be a list of lists")
        data, stages = _rows(rows, source, 0)
    elif stripped.startswith("#"):
        lines = text.splitlines()
        if not lines[0].startswith(f"# {FORMAT} "):
            raise TrajectoryError(f"{source}: the first line is not '# {FORMAT} VERSION'")
        _check_format(FORMAT, lines[0].split()[-1], source)
        record, body_start = None, None
        for k, line in enumerate(lines):
            if line.startswith("# meta: "):
                try:
                    record = json.loads(line.removeprefix("# meta: "))
                except json.JSONDecodeError as exc:
                    raise TrajectoryError(f"{source}: line {k + 1}: corrupt meta: {exc}") from None
            if not line.startswith("#"):
                body_start = k
                break
        if not isinstance(record, dict) or body_start is None:
            raise TrajectoryError(f"{source}: no '# meta:' line or no header row")
        meta, layout, events = record.get("meta"), record.get("layout"), record.get("events", [])
        reader = list(csv.reader(lines[body_start:]))
        _check_columns(reader[0], source)
        data, stages = _rows(reader[1:], source, body_start + 2)
    else:
        raise TrajectoryError(
            f"{source}: not a {FORMAT} file (CSV or JSON from cfrs export; URScript is "
            "for the robot and is not replayed)"
        )
    if not isinstance(meta, dict):
        raise TrajectoryError(f"{source}: no meta record")
    for key in ("frame_skip", "physics_dt", "cell", "segment"):
        if key not in meta:
            raise TrajectoryError(f"{source}: meta lacks {key!r}")
    spec = cell_of_digest(meta["cell"])
    if spec is None:
        from cfrs.envs.layout import CELLS

        known = ", ".join(f"{cell_digest(c)} ({name})" for name, c in CELLS.items())
        raise TrajectoryError(
            f"{source}: layout cannot be rebuilt: recorded in cell {meta['cell']}, this cfrs "
            f"has cells {known} (different dimensions)"
        )
    units = meta.get("units", {})
    for column, unit in COLUMNS:
        if units.get(column, unit) != unit:
            raise TrajectoryError(
                f"{source}: meta gives {column!r} in [{units[column]}], expected [{unit}]"
            )
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise TrajectoryError(f"{source}: events must be a list of records")
    layout_obj = layout_from_dict(layout, source, spec)
    return Trajectory(meta, layout_obj, data, stages, tuple(events))


def _check_format(fmt: Any, version: Any, source: str) -> None:
    if fmt != FORMAT:
        raise TrajectoryError(f"{source}: format {fmt!r} is not {FORMAT!r}")
    if str(version) != str(FORMAT_VERSION):
        raise TrajectoryError(
            f"{source}: format version {version!r}; this cfrs reads version {FORMAT_VERSION}"
        )
