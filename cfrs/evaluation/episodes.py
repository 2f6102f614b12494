"""One seeded episode of a policy in an env: what it did (`EpisodeRecord`), and the same
episode filmed.

`cfrs eval` runs its episodes here; so do `cfrs export` and the benchmarks, so an episode
means the same everywhere: reset with its seed, ``policy.reset(seed)``, step until the env
ends it, and a record of why it ended.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cfrs.policies import Policy

VIDEO_WIDTH, VIDEO_HEIGHT = 640, 480
"""Size of a video camera's image (the Kinect's, as ``env.render()``)."""


@dataclass(frozen=True)
class EpisodeRecord:
    """What one episode did."""

    episode: int
    """Index in the run (0-based)."""
    seed: int
    """Reset seed."""
    n_obstacles: int
    """Box obstacles in the scene."""
    success: bool
    """The episode ended with info["is_success"]."""
    collision: bool
    """The episode ended with info["collision"]."""
    steps: int
    """Env steps taken."""
    episode_return: float
    """Undiscounted return."""
    path_length_m: float
    """TCP path length (m)."""
    wall_s: float
    """Wall time (s: policy + env; filming excluded)."""
    min_distance_m: float
    """Least info["d_min"] over the episode: the closest approach of the arm (claw, carried
    spool) to the obstacles and the cell (m, capped at 0.5; negative when penetrating)."""
    failure: str
    """Why it did not succeed: 'collision', 'step limit', 'skill: ...', 'physics: ...',
    'planning: ...' ('' on success)."""
    nearest: str
    """Nearest object at the end (at a collision: what was hit), e.g. 'beam', 'obstacle_2'."""
    collision_pairs: str
    """Contact geom pairs of a collision, 'arm_geom-other_geom' joined by ';'."""
    stage: str
    """Stage at the end (reach, transfer, return)."""
    e_pos: float
    """Final TCP position error (m)."""
    e_rot: float
    """Final largest Euler-angle error (deg)."""
    video: str = ""
    """Video file of the episode ('' when it was not filmed)."""


def run_episode(
    env: Any,
    policy: Policy,
    episode: int,
    seed: int,
    n_obstacles: int,
    capture: Callable[[], None] | None = None,
) -> EpisodeRecord:
    """One seeded episode of ``policy`` in ``env``; its `EpisodeRecord`.

    ``capture()`` (e.g. filming) is called after the reset and after every env step; it must
    leave the simulation as it is, and its time is not counted in ``wall_s``.
    """
    from cfrs.envs.scripted import PlanningError

    capture_s = 0.0

    def observe() -> None:
        nonlocal capture_s
        if capture is not None:
            t = time.perf_counter()
            capture()
            capture_s += time.perf_counter() - t

    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    observe()
    sim = env.unwrapped.sim
    tcp = sim.tcp_pose()[0]
    steps, ret, length = 0, 0.0, 0.0
    closest = float(info.get("d_min", math.inf))
    terminated = truncated = False
    failure = ""
    try:
        policy.reset(seed=seed)
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            observe()
            steps += 1
            ret += float(reward)
            closest = min(closest, float(info.get("d_min", math.inf)))
            new_tcp = sim.tcp_pose()[0]
            length += float(np.linalg.norm(new_tcp - tcp))
            tcp = new_tcp
    except PlanningError as exc:
        failure = f"planning: {exc}"
    success = bool(info.get("is_success", False)) and not failure
    collision = bool(info.get("collision", False))
    if not success and not failure:
        if collision:
            failure = "collision"
        elif "failure" in info:
            failure = str(info["failure"])
            if "skill" in info:
                failure = f"skill: {failure}"
        elif truncated:
            failure = "step limit"
        else:
            failure = "ended without success"
    pairs = ";".join(f"{a}-{b}" for a, b in info.get("collision_pairs", ()))
    layout = getattr(env.unwrapped, "layout", None)  # a scene fixes its own count
    return EpisodeRecord(
        episode=episode,
        seed=seed,
        n_obstacles=layout.n_obstacles if layout is not None else n_obstacles,
        success=success,
        collision=collision,
        steps=steps,
        episode_return=ret,
        path_length_m=length,
        wall_s=time.perf_counter() - start - capture_s,
        min_distance_m=closest,
        failure=failure,
        nearest=str(info.get("nearest", "")),
        collision_pairs=pairs,
        stage=str(info.get("stage", "")),
        e_pos=float(info.get("e_pos", math.nan)),
        e_rot=float(info.get("e_rot", math.nan)),
    )


def failure_kind(failure: str) -> str:
    return failure.split(":", 1)[0] if failure else ""


def real_time_fps(env: Any) -> int:
    """Frames per second that play one frame per env step in simulated real time."""
    cell = env.unwrapped
    return max(1, round(1.0 / (cell.frame_skip * cell.sim.model.opt.timestep)))


def run_filmed_episode(
    env: Any, policy: Policy, episode: int, seed: int, n_obstacles: int, config: Any
) -> EpisodeRecord:
    """`run_episode`, filmed into ``config.video`` in ``config.video_format`` by
    ``config.video_camera`` (an `EvalConfig`; see `EvalConfig.video`); the record names the
    file. The outcome is known only at the end, so the finished (atomically
    written) video is renamed to carry it."""
    from cfrs.viz.render import camera_frame, camera_indices, caption, video_writer

    cell = env.unwrapped
    cameras = camera_indices(cell.sim, config.video_camera)
    folder, fmt = Path(config.video), config.video_format
    stem = f"ep{episode:04d}_seed{seed}"
    recording = folder / f"{stem}.{fmt}"
    frames = 0
    with video_writer(recording, fmt, real_time_fps(env)) as append:

        def capture() -> None:
            nonlocal frames
            frame = camera_frame(cell.sim, VIDEO_WIDTH, VIDEO_HEIGHT, cameras)
            text = f"episode {episode}  seed {seed}  step {frames}  {cell.stage}"
            append(caption(frame, f"{text}  t = {cell.sim.time:5.2f} s"))
            frames += 1

        record = run_episode(env, policy, episode, seed, n_obstacles, capture)
    outcome = "success" if record.success else failure_kind(record.failure).replace(" ", "-")
    path = folder / f"{stem}_{outcome}.{fmt}"
    for earlier in folder.glob(f"{stem}_*.{fmt}"):
        earlier.unlink()
    os.replace(recording, path)
    return dataclasses.replace(record, video=str(path))
