"""`cfrs replay`: a trajectory file replayed in a fresh simulation.

`replay` rebuilds the layout, starts the first stage as the env does (`tasks.start_state`),
re-applies the weld where the recording attached or released the spool, and steps the
recorded servo targets and claw targets. It reports the TCP's deviation from the recording
at every sample, collisions, and whether every stage the recording reached is reached again
(TCP within 10 mm / 3 deg of the stage goal at that sample).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cfrs.configuration import ConfigError
from cfrs.deploy.trajectory import Trajectory, read_trajectory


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
