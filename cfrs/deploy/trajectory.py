"""`cfrs export` and `cfrs replay`: one episode as a trajectory file, and that file replayed.

`record_episode` runs one seeded episode of a policy (a built-in such as scripted or ompl, or
a trained run) through ``env.step`` and samples the simulation after the reset and after every
control step of 40 ms, the scripted grasp and placement included (they run inside one env
step): the time, the measured joint angles, the servo targets, the TCP pose, the claw target
and whether the spool is welded to the claw. Changes of the claw and of the weld, and the
stages the env counted as reached, are the episode's events. The layout is stored with the
cell's digest, so the scene can be rebuilt exactly.

Formats (`write_trajectory`, `read_trajectory`; units in every column name)
    json      ``{"format", "version", "meta", "layout", "columns", "rows", "events"}``
    csv       comment lines first: ``# cfrs-trajectory 1``, ``# meta: {JSON}`` (versions, env,
              policy, seed, outcome, layout, events), a line of units, then a header such as
              ``t[s],env_step[1],q_shoulder_pan[rad],...,q_cmd_wrist_3[rad],tcp_x[m],...``
    urscript  a UR controller program (`cfrs.deploy.urscript`); output only

Both text formats name the versions of cfrs, MuJoCo and the layout format. A failed episode
(collision, step limit, failed skill, planning) is refused unless ``allow_failed``; then the
file says so (``meta.outcome``, and a NOTE line).

`replay` rebuilds the layout in a fresh simulation, starts the first stage as the env does
(`tasks.start_state`), re-applies the weld where the recording attached or released the
spool, and steps the recorded servo targets and claw targets. It reports the TCP's deviation
from the recording at every sample, collisions, and whether every stage the recording
reached is reached again (TCP within 10 mm / 3 deg of the stage goal at that sample).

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
import os
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError

__all__ = [
    "COLUMNS",
    "ExportConfig",
    "ReplayConfig",
    "ReplayResult",
    "Trajectory",
    "TrajectoryError",
    "cell_digest",
    "export_main",
    "read_trajectory",
    "record_episode",
    "replay",
    "replay_main",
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


# ---- configs ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportConfig:
    """Record one episode of a policy and write it as a trajectory file (CSV, JSON or
    URScript)."""

    policy: str = "scripted"
    """scripted, ompl (or another built-in of cfrs eval), or the folder of a cfrs train run
    (it then runs in the env it was trained in, and --env is ignored)."""
    env: str = "cfrs/TextileReach-v0"
    """Env id or segment name: full, reach, transfer, return."""
    seed: int = 0
    """Reset seed of the episode (the layout); cfrs eval's held-out layouts start at
    10000000."""
    n_obstacles: int = 5
    """Box obstacles of the scene (0-10)."""
    cell: Literal["paper", "cluttered"] | None = None
    """The work cell (paper or cluttered); unset: the env id's, or the run's."""
    scene: Path | None = None
    """A scene file (`cfrs scene`): the episode runs on that layout."""
    format: Literal["csv", "json", "urscript"] = "json"
    """File format: csv, json (both replayable) or urscript (a UR controller program)."""
    out: Path = Path("runs/export/trajectory.json")
    """Output file (written atomically)."""
    allow_failed: bool = False
    """Export an episode that collided or did not finish too (the file then says so)."""
    planner: str = "rrtconnect"
    """OMPL planner of the ompl policy."""
    planning_time: float = 1.0
    """Planning-time budget per query of the ompl policy (s)."""
    max_steps: int | None = None
    """Step limit of the episode; unset: the env's own (2000)."""


@dataclass(frozen=True)
class ReplayConfig:
    """Rebuild a trajectory file's layout, replay its joint trajectory in the simulator, and
    report whether it still succeeds and how far the TCP deviates from the recording."""

    file: Path | None = None
    """The trajectory file (CSV or JSON from cfrs export); also the positional FILE."""
    tolerance: float = 0.001
    """Largest TCP deviation from the recording (m) a faithful replay keeps."""
    video: Path | None = None
    """Also write a video of the replay (mp4 or gif by the suffix; MUJOCO_GL=egl)."""
    video_camera: Literal["kinect_0", "kinect_1", "kinect_2", "all"] = "kinect_0"
    """Camera of the video, or all three side by side."""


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


def layout_dict(layout: Any) -> dict[str, Any]:
    return {
        "spool_xy": layout.spool_xy.tolist(),
        "place_xy": layout.place_xy.tolist(),
        "start_tcp": layout.start_tcp.tolist(),
        "obstacles": layout.obstacles.tolist(),
        "obstacle_sizes": layout.obstacle_sizes.tolist(),
        "obstacle_bottoms": layout.obstacle_bottoms.tolist(),
    }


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


# ---- recording ------------------------------------------------------------------------------


def _quat(R: np.ndarray) -> np.ndarray:
    """`kinematics.quat_from_matrix`, imported on first use (`cfrs.envs` imports gymnasium)."""
    from cfrs.envs.kinematics import quat_from_matrix

    return quat_from_matrix(R)


class _Recorder:
    """Samples the simulation after every `Simulation.step` while it is entered."""

    def __init__(self, env: Any) -> None:
        self.env = env.unwrapped
        self.rows: list[list[float]] = []
        self.stages: list[str] = []
        self.env_step = 0

    def sample(self) -> None:
        sim = self.env.sim
        pos, rot = sim.tcp_pose()
        row = [sim.time, float(self.env_step), *sim.qpos_arm()]
        row += [*sim.data.ctrl[sim.arm_actuators], *pos, *_quat(rot)]
        row += [float(sim.data.ctrl[sim.claw_actuator[0]]), float(sim.spool_attached)]
        self.rows.append([float(v) for v in row])
        self.stages.append(self.env.stage)

    def __enter__(self) -> _Recorder:
        self._hook = self.env.sim.after_each_step(self.sample)
        self._hook.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._hook.__exit__(*exc)


def _events(data: np.ndarray, reached: dict[int, str]) -> list[dict]:
    """Claw ramps, weld changes and reached stages, in sample order."""
    names = [c for c, _ in COLUMNS]
    t, claw, attached = (data[:, names.index(c)] for c in ("t", "claw", "attached"))
    env_step = data[:, names.index("env_step")]
    events: list[dict[str, Any]] = []
    moving = 0
    for k in range(1, len(data)):
        direction = int(np.sign(claw[k] - claw[k - 1]))
        if direction and direction != moving:
            kind = "claw_open" if direction > 0 else "claw_close"
            events.append({"sample": k, "t": float(t[k]), "kind": kind})
        moving = direction
        if attached[k] != attached[k - 1]:
            kind = "attach" if attached[k] else "release"
            events.append({"sample": k, "t": float(t[k]), "kind": kind})
    for step, stage in reached.items():
        first = int(np.flatnonzero(env_step == step)[0])
        events.append(
            {"sample": first, "t": float(t[first]), "kind": "stage_reached", "stage": stage}
        )
    return sorted(events, key=lambda e: (e["sample"], e["kind"] != "stage_reached"))


def record_episode(config: ExportConfig) -> tuple[Trajectory, Any]:
    """Run one episode of ``config`` and record it: (`Trajectory`, its `EpisodeRecord`)."""
    from cfrs.evaluation import evaluate as ev
    from cfrs.evaluation.episodes import run_episode
    from cfrs.policies import is_trained

    eval_config = ev.EvalConfig(
        env=config.env,
        policy=config.policy,
        episodes=1,
        n_obstacles=(config.n_obstacles,),
        seed=config.seed,
        max_steps=config.max_steps,
        planner=config.planner,
        planning_time=config.planning_time,
        cell=config.cell,
        scene=config.scene,
    )
    ev._validate(eval_config)
    env_factory, policy_factory, env_id = ev.factories(eval_config)
    env = env_factory(config.n_obstacles)
    recorder = _Recorder(env)
    reached: dict[int, str] = {}
    step = env.step

    def counting_step(action):
        recorder.env_step += 1
        out = step(action)
        if "stage_completed" in out[4]:
            reached[recorder.env_step] = out[4]["stage_completed"]
        return out

    try:
        policy = policy_factory(env, config.seed)
        env.step = counting_step
        started = []

        def capture() -> None:  # after the reset: the first sample
            if not started:
                started.append(True)
                recorder.sample()

        with recorder:
            record = run_episode(env, policy, 0, config.seed, config.n_obstacles, capture)
        cell = env.unwrapped
        data = np.array(recorder.rows)
        outcome = "success" if record.success else (record.failure or "unfinished")
        meta = {
            **versions(env.unwrapped.layout.spec),
            "env_id": env_id,
            "segment": cell.segment,
            "policy": config.policy if not is_trained(config.policy) else "trained run",
            "run": Path(config.policy).name if is_trained(config.policy) else "",
            "seed": config.seed,
            "n_obstacles": config.n_obstacles,
            "frame_skip": cell.frame_skip,
            "physics_dt": float(cell.sim.model.opt.timestep),
            "max_joint_step": cell.max_joint_step,
            "outcome": outcome,
            "success": bool(record.success),
            "collision": bool(record.collision),
            "allow_failed": bool(config.allow_failed),
            "env_steps": record.steps,
            "units": dict(COLUMNS),
        }
        layout = cell.layout
        events = _events(data, reached)
    finally:
        env.close()
    return Trajectory(meta, layout, data, tuple(recorder.stages), tuple(events)), record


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
            "layout": layout_dict(traj.layout),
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
        record = {"meta": meta, "layout": layout_dict(traj.layout), "events": list(traj.events)}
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


# ---- replay ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReplayResult:
    """What a replay found."""

    samples: int
    success: bool
    """No collision and every stage the recording reached reached again at its sample
    (and the last stage of the segment among them)."""
    recorded_success: bool
    collisions: int
    """Samples with a penetrating contact."""
    max_deviation_m: float
    """Largest TCP position deviation from the recording over all samples."""
    mean_deviation_m: float
    stages_reached: tuple[str, ...]
    problems: tuple[str, ...]
    """What went differently (a weld that failed, a stage not reached, ...)."""


def replay(traj: Trajectory, video: Path | None = None, camera: str = "kinect_0") -> ReplayResult:
    """Replay ``traj`` in a fresh simulation (module docstring)."""
    from cfrs.envs import kinematics as kin
    from cfrs.envs import tasks
    from cfrs.envs.cell_env import SUCCESS_ANGLE_DEG, SUCCESS_DISTANCE
    from cfrs.envs.simulation import Simulation

    meta = traj.meta
    sim = Simulation(traj.layout.spec)
    sim.model.opt.timestep = float(meta["physics_dt"])
    frame_skip = int(meta["frame_skip"])
    tasks.start_state(sim, traj.layout, traj.stages[0])
    q_cmd = traj.columns("q_cmd_")
    tcp = np.stack([traj.column(c) for c in ("tcp_x", "tcp_y", "tcp_z")], axis=1)
    claw, attached = traj.column("claw"), traj.column("attached")
    reached_at = {e["sample"]: e["stage"] for e in traj.events if e.get("kind") == "stage_reached"}
    deviations = [float(np.linalg.norm(sim.tcp_pose()[0] - tcp[0]))]
    problems: list[str] = []
    collisions, reached = 0, []
    frame = None
    if video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")
    writer = _video(video, frame_skip * sim.model.opt.timestep) if video is not None else None
    try:
        if writer is not None:
            frame = writer.__enter__()
            frame(sim, camera, 0)
        for k in range(1, len(q_cmd)):
            if bool(attached[k]) != sim.spool_attached:
                result = sim.attach_spool() if attached[k] else sim.release_spool()
                if not result.ok:
                    problems.append(f"sample {k}: weld {result.reason}")
            status = sim.step(q_cmd[k], frame_skip, claw=float(claw[k]))
            if status.unstable:
                problems.append(f"sample {k}: physics {status.reason}")
                break
            if sim.collisions().in_collision:
                collisions += 1
            pos, rot = sim.tcp_pose()
            deviations.append(float(np.linalg.norm(pos - tcp[k])))
            if k in reached_at:
                stage = reached_at[k]
                goal = tasks.goal_pose(traj.layout, stage)
                e_pos = float(np.linalg.norm(goal.pos - pos))
                e_rot = float(kin.max_euler_error_deg(rot, goal.rot))
                if e_pos < SUCCESS_DISTANCE and e_rot < SUCCESS_ANGLE_DEG:
                    reached.append(stage)
                else:
                    problems.append(
                        f"sample {k}: {stage} goal missed by {e_pos * 1000:.1f} mm, {e_rot:.2f} deg"
                    )
            if frame is not None:
                frame(sim, camera, k)
    finally:
        if writer is not None:
            writer.__exit__(None, None, None)
        sim.close()
    last = tasks.STAGES[-1] if meta["segment"] == "full" else meta["segment"]
    success = collisions == 0 and not problems and last in reached
    return ReplayResult(
        samples=len(q_cmd),
        success=success,
        recorded_success=bool(meta.get("success", False)),
        collisions=collisions,
        max_deviation_m=max(deviations),
        mean_deviation_m=float(np.mean(deviations)),
        stages_reached=tuple(reached),
        problems=tuple(problems),
    )


class _video:
    """A video of the replay: one frame per sample (`render.video_writer`)."""

    def __init__(self, path: Path, dt: float) -> None:
        self.path, self.fps = Path(path), max(1, round(1.0 / dt))

    def __enter__(self):
        from cfrs.viz.render import camera_frame, camera_indices, caption, video_writer

        fmt = "gif" if self.path.suffix == ".gif" else "mp4"
        self._context = video_writer(self.path, fmt, self.fps)
        append = self._context.__enter__()

        def frame(sim: Any, camera: str, k: int) -> None:
            image = camera_frame(sim, 640, 480, camera_indices(sim, camera))
            append(caption(image, f"replay  sample {k}  t = {sim.time:5.2f} s"))

        return frame

    def __exit__(self, *exc: Any) -> None:
        self._context.__exit__(*exc)


# ---- commands -------------------------------------------------------------------------------


def export_main(config: ExportConfig) -> int:
    """`cfrs export`: record, refuse a failed episode unless allowed, write. Returns 0."""
    if config.format not in ("csv", "json", "urscript"):
        raise ConfigError(f"format must be csv, json or urscript, got {config.format!r}")
    traj, record = record_episode(config)
    if not record.success and not config.allow_failed:
        raise ConfigError(
            f"the episode did not succeed ({traj.meta['outcome']}); not exported "
            "(--allow-failed true exports it, marked as failed)"
        )
    write_trajectory(traj, config.out, config.format)
    samples = len(traj.data)
    duration = float(traj.column("t")[-1] - traj.column("t")[0])
    print(
        f"{traj.meta['env_id']} {config.policy} seed {config.seed}: {traj.meta['outcome']}, "
        f"{record.steps} env steps, {samples} samples over {duration:.2f} s, "
        f"{len(traj.events)} events"
    )
    print(f"wrote {config.out}")
    return 0


def replay_main(config: ReplayConfig) -> int:
    """`cfrs replay`: replay and report; 0 when the replay reproduces the recording (same
    outcome, TCP within the tolerance), 1 otherwise."""
    if config.file is None:
        raise ConfigError("replay needs a trajectory FILE")
    traj = read_trajectory(config.file)
    result = replay(traj, config.video, config.video_camera)
    same = result.success == result.recorded_success
    faithful = result.max_deviation_m <= config.tolerance
    print(
        f"{config.file}: {result.samples} samples; replay "
        f"{'succeeds' if result.success else 'fails'} (recorded: "
        f"{traj.meta.get('outcome', '?')}), {result.collisions} samples in collision, TCP "
        f"deviation max {result.max_deviation_m * 1000:.3f} mm, mean "
        f"{result.mean_deviation_m * 1000:.3f} mm (tolerance {config.tolerance * 1000:.1f} mm)"
    )
    for problem in result.problems:
        print(f"  {problem}")
    if config.video is not None:
        print(f"wrote {config.video}")
    return 0 if same and faithful else 1
