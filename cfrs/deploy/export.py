"""`cfrs export`: one seeded episode of a policy, recorded as a `Trajectory` and written as
a file (`cfrs.deploy.trajectory`).

`record_episode` runs the episode through ``env.step`` as `cfrs eval` does (any policy
kind of `cfrs.policies`) and samples the simulation after the reset and after every control
step of 40 ms, the scripted grasp and placement included (they run inside one env step).
Changes of the claw and of the weld, and the stages the env counted as reached, are the
episode's events. A failed episode is refused unless ``allow_failed``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cfrs.configuration import ConfigError
from cfrs.deploy.trajectory import COLUMNS, Trajectory, versions, write_trajectory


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
