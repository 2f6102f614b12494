"""A recorded trajectory as a URScript program for a UR5 controller (`cfrs export --format
urscript`).

The program moves to the recorded start with ``movej`` (URScript's default joint speed and
acceleration), then streams the recorded servo targets with ``servoj``, one call per 40 ms
sample, and switches tool digital output 0 where the claw opens (True) or closes (False).
The arm's joint angles are the UR5's own (the model is built from UR's DH table); the
TCP is set 0.15 m along the flange axis, as the claw's.

Limits. Every sample interval is stretched by one factor, so that the joint speeds between
consecutive targets stay within ``speed`` and their changes within ``acceleration``, the
defaults being URScript's movej defaults (1.05 rad/s, 1.4 rad/s^2), a third of the UR5's
180 deg/s joint speed: the simulated episode steps at up to 1.25 rad/s and changes speed
within one 40 ms step, which a real arm should not be asked to do. The factor is printed in
the program's header; ``servoj``'s ``a`` and ``v`` are unused by the controller (0 here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["UR5_JOINT_SPEED", "UrLimits", "time_scale", "urscript_program"]

UR5_JOINT_SPEED = math.pi
"""The UR5's largest joint speed (rad/s): 180 deg/s on every joint (datasheet)."""


@dataclass(frozen=True)
class UrLimits:
    """Speed and acceleration bounds of the program (rad/s, rad/s^2) and servoj's tracking."""

    speed: float = 1.05
    """Largest joint speed between consecutive targets (URScript's movej default)."""
    acceleration: float = 1.4
    """Largest change of joint speed per second (URScript's movej default)."""
    lookahead_time: float = 0.1
    """servoj lookahead (s, 0.03-0.2): smooths the streamed targets."""
    gain: int = 300
    """servoj proportional gain (100-2000)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.speed <= UR5_JOINT_SPEED:
            raise ValueError(f"speed must be in (0, {UR5_JOINT_SPEED:.4f}] rad/s, got {self.speed}")
        if not self.acceleration > 0.0:
            raise ValueError(f"acceleration must be positive, got {self.acceleration}")


def _speeds(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint speeds between targets and their changes per second, from rest to rest."""
    padded = np.vstack([q[:1], q, q[-1:]])
    v = np.diff(padded, axis=0) / dt
    return v, np.diff(v, axis=0) / dt


def time_scale(q: np.ndarray, dt: float, limits: UrLimits) -> float:
    """The least factor >= 1 on the sample interval ``dt`` that keeps the targets ``q`` (T, 6)
    within ``limits`` (speeds scale with 1 / factor, accelerations with 1 / factor^2)."""
    v, a = _speeds(np.asarray(q, dtype=float), dt)
    peak_v = float(np.max(np.abs(v))) if v.size else 0.0
    peak_a = float(np.max(np.abs(a))) if a.size else 0.0
    return max(1.0, peak_v / limits.speed, math.sqrt(peak_a / limits.acceleration)) * (1 + 1e-9)


def _joints(q: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6f}" for v in q) + "]"


def urscript_program(traj: Any, limits: UrLimits | None = None) -> str:
    """The program text of a `cfrs.deploy.trajectory.Trajectory`."""
    limits = limits or UrLimits()
    meta = traj.meta
    q = traj.columns("q_cmd_")
    dt = float(meta["frame_skip"]) * float(meta["physics_dt"])
    scale = time_scale(q, dt, limits)
    t = dt * scale
    by_sample: dict[int, list[str]] = {}
    for event in traj.events:
        kind = event["kind"]
        line = {
            "claw_open": "set_tool_digital_out(0, True)  # claw opens (fingers out)",
            "claw_close": "set_tool_digital_out(0, False)  # claw closes (fingers in)",
            "attach": "# spool held: add its 1.0 kg to the payload",
            "release": "# spool released",
            "stage_reached": f"# {event.get('stage', '')} goal reached",
        }.get(kind)
        if line is not None:
            by_sample.setdefault(int(event["sample"]), []).append(line)
    lines = [
        f"# cfrs trajectory: cfrs {meta.get('cfrs')}, MuJoCo {meta.get('mujoco')}, layout "
        f"v{meta.get('layout_version')} cell {meta.get('cell')}",
        f"# {meta.get('env_id')}, policy {meta.get('policy')}, seed {meta.get('seed')}, "
        f"outcome {meta.get('outcome')}",
    ]
    if not meta.get("success", False):
        lines.append(f"# NOTE: this episode did not succeed ({meta.get('outcome')})")
    lines += [
        "# joints in rad (UR5 joint positions), t in s, a in rad/s^2, v in rad/s",
        f"# {len(q)} samples of {dt:.3f} s played at {t:.4f} s each (time scale {scale:.3f}): "
        f"joint speed <= {limits.speed} rad/s, acceleration <= {limits.acceleration} rad/s^2",
        "def cfrs_trajectory():",
        "  set_tcp(p[0.0, 0.0, 0.15, 0.0, 0.0, 0.0])",
        "  set_tool_digital_out(0, False)",
        f"  movej({_joints(q[0])}, a={limits.acceleration}, v={limits.speed})",
    ]
    for k in range(1, len(q)):
        lines += [f"  {line}" for line in by_sample.get(k, [])]
        lines.append(
            f"  servoj({_joints(q[k])}, 0, 0, {t:.6f}, {limits.lookahead_time}, {limits.gain})"
        )
    lines += [f"  stopj({limits.acceleration})", "end", "cfrs_trajectory()"]
    return "\n".join(lines) + "\n"
