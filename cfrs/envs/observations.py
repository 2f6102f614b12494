"""What `TextileCellEnv` shows a policy: the state vector, the rgbd images, their spaces.

Plain functions of what the env measured in a step (`TextileCellEnv._measure`) and of its
route; the env's docstring is the specification (the fields, their frames, the rgbd Dict).
The state's fields are `STATE_FIELDS` (plus `OBSTACLE_SET_FIELD` with ``obstacles="all"``),
their index ranges `state_layout`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from cfrs.envs import kinematics as kin
from cfrs.envs import phase_goals as pg
from cfrs.envs import tasks
from cfrs.envs.layout import MAX_OBSTACLES, Layout, Pose, obstacle_boxes
from cfrs.envs.simulation import Simulation
from cfrs.fuzzy import PHASES
from cfrs.rewards import CostTerms

__all__ = [
    "CRITIC_STATE_KEY",
    "DEPTH_SCALE",
    "OBSTACLE_FEATURES",
    "OBSTACLE_SET_FIELD",
    "OBSTACLE_VIEWS",
    "STATE_DIM",
    "STATE_FIELDS",
    "depth_millimetres",
    "images",
    "in_frame",
    "observation_space",
    "obstacle_set",
    "route_features",
    "stage_one_hot",
    "state_fields",
    "state_layout",
    "state_vector",
    "step_info",
]

STATE_FIELDS: tuple[tuple[str, int, str], ...] = (
    ("q", 6, "joint angles (rad)"),
    ("dq", 6, "joint velocities (rad/s)"),
    ("tcp_pos", 3, "TCP position in the world (m)"),
    ("tcp_rot6", 6, "TCP rotation: first two columns of the rotation matrix"),
    ("goal_pos", 3, "goal TCP position of the current stage (m)"),
    ("goal_rot6", 6, "goal TCP rotation: first two columns"),
    ("goal_delta", 3, "goal_pos - tcp_pos (m)"),
    ("e_pos", 1, "position error (m)"),
    ("e_rot", 1, "largest Euler-angle error / 180 deg"),
    ("d_min", 1, "distance to the nearest obstacle or cell part (m, capped at 0.5)"),
    ("nearest_dir", 3, "unit vector from the arm towards that nearest point"),
    ("stage", 3, "one-hot: reach, transfer, return"),
    ("phase", 3, "CFRS phase weights: start, avoid, align"),
    ("carrying", 1, "1 while the spool is attached to the claw"),
    ("progress", 1, "fraction of the current stage's distance covered, in [0, 1]"),
    ("route_phase", 3, "one-hot of the latched phase of the route: start, avoid, align"),
    ("route_done", 1, "fraction of the route's goals already passed, in [0, 1)"),
    ("leg_delta", 3, "active phase goal - tcp_pos (m)"),
    ("leg_dir", 3, "leg_delta / (|leg_delta| + 5 cm): direction, linear in the last cm"),
    ("leg_fine", 3, "leg_delta / (|leg_delta| + 1 cm): resolves the last centimetre"),
    ("rot_error", 3, "rotation vector of goal_rot tcp_rot^T (rad, world frame)"),
)
STATE_DIM = sum(n for _, n, _ in STATE_FIELDS)
"""Length of the state with ``obstacles="nearest"`` (the default)."""
OBSTACLE_VIEWS: tuple[str, ...] = ("nearest", "all")
"""nearest: d_min and nearest_dir only (the paper's localized state); all: also every
movable obstacle as a padded, masked set (`OBSTACLE_SET_FIELD`)."""
OBSTACLE_FEATURES = 9
"""Numbers per obstacle in the set: mask, centre - TCP (3, m), half extents (3, m),
cos 2 yaw, sin 2 yaw (a box is the same turned by pi)."""
OBSTACLE_SET_FIELD = (
    "obstacle_set",
    MAX_OBSTACLES * OBSTACLE_FEATURES,
    "every obstacle, nearest first: mask, centre - tcp_pos (m), half extents (m), "
    "cos 2 yaw, sin 2 yaw; padded with zero rows",
)
DEPTH_SCALE = 1000.0
"""rgbd depth is stored as uint16 millimetres (0 = no reading, as a Kinect's invalid pixels)."""
CRITIC_STATE_KEY = "critic_state"
"""The rgbd observation's key for the state vector (``critic_state=True``): privileged, read
only by an asymmetric critic in training (`cfrs.agents.asymmetric`), never by the actor."""


def check_obstacle_view(obstacles: Any) -> str:
    """`obstacles` if it is one of `OBSTACLE_VIEWS`, else a ValueError that names it."""
    if obstacles not in OBSTACLE_VIEWS:
        raise ValueError(f"obstacles must be one of {list(OBSTACLE_VIEWS)}, got {obstacles!r}")
    return obstacles


def state_fields(obstacles: str = "nearest") -> tuple[tuple[str, int, str], ...]:
    """The state vector's fields (name, length, meaning) for an obstacle view."""
    check_obstacle_view(obstacles)
    return STATE_FIELDS + ((OBSTACLE_SET_FIELD,) if obstacles == "all" else ())


def state_layout(obstacles: str = "nearest") -> dict[str, slice]:
    """Index range of every named part of the state vector."""
    out, start = {}, 0
    for name, n, _ in state_fields(obstacles):
        out[name] = slice(start, start + n)
        start += n
    return out


def observation_space(
    obs_mode: str, state_dim: int, renderer: str, width: int, height: int, critic_state: bool
) -> spaces.Space:
    """The state Box, or the rgbd Dict (no rgb without OpenGL; the state with critic_state)."""
    if obs_mode == "state":
        return spaces.Box(-np.inf, np.inf, (state_dim,), np.float32)
    h, w = height, width
    parts: dict[str, spaces.Space] = {}
    if renderer == "egl":
        parts["rgb"] = spaces.Box(0, 255, (3, h, w, 3), np.uint8)
    parts["depth"] = spaces.Box(0, np.iinfo(np.uint16).max, (3, h, w), np.uint16)
    parts["joints"] = spaces.Box(-2 * math.pi, 2 * math.pi, (6,), np.float32)
    parts["stage"] = spaces.Box(0.0, 1.0, (3,), np.float32)
    parts["route"] = spaces.Box(-np.inf, np.inf, (7,), np.float32)
    if critic_state:
        parts[CRITIC_STATE_KEY] = spaces.Box(-np.inf, np.inf, (state_dim,), np.float32)
    return spaces.Dict(parts)


def step_info(
    t: CostTerms,
    weights: tuple[float, float, float],
    collision: bool,
    success: bool,
    stage: str,
    last: Mapping[str, Any],
    reward_terms: Mapping[str, float],
    tracker: pg.RouteTracker,
) -> dict[str, Any]:
    """The per-step info (the env's docstring, "Rewards"): the cost terms ``t``, the
    dominant phase of ``weights``, the nearest part (of ``last["prox"]``), the reward's
    terms and the route's latched goal."""
    return {
        "e_pos": t.e_pos,
        "e_rot": t.e_rot,
        "r_pos": t.r_pos,
        "r_lim": t.r_lim,
        "d_min": t.d_min,
        "r_aff": t.r_aff,
        "collision": bool(collision),
        "is_success": bool(success),
        "phase": PHASES[max(range(3), key=weights.__getitem__)],
        "stage": stage,
        "nearest": last["prox"].object,
        "reward_terms": dict(reward_terms),
        "route_index": tracker.index,
        "route_phase": tracker.phase,
    }


def stage_one_hot(stage: str) -> np.ndarray:
    """The stage field: one-hot over `tasks.STAGES`."""
    stage_hot = np.zeros(3, np.float32)
    stage_hot[tasks.STAGES.index(stage)] = 1.0
    return stage_hot


def in_frame(vector: np.ndarray, frame: np.ndarray | None) -> np.ndarray:
    """A world vector as the policy sees it: in ``frame`` (the active leg's, tcp_leg), or
    unchanged (None: the world frame)."""
    if frame is None:
        return vector
    return frame.T @ vector


def route_features(tracker: pg.RouteTracker, delta: np.ndarray) -> np.ndarray:
    """Latched phase one-hot, fraction of goals passed, vector to the active goal (m, as the
    policy sees it: ``delta``) and that vector over (its length + 5 cm) and over (its length
    + 1 cm)."""
    hot = np.zeros(3)
    hot[pg.PHASES.index(tracker.phase)] = 1.0
    done = tracker.index / len(tracker.route)
    length = np.linalg.norm(delta)
    scaled = [delta / (length + 0.05), delta / (length + 0.01)]
    return np.concatenate([hot, [done], delta, *scaled])


def obstacle_set(layout: Layout, tcp_pos: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Every obstacle as a row of `OBSTACLE_FEATURES`, nearest (to its box) first, padded
    to `MAX_OBSTACLES` rows of zeros; the centre in the action's ``frame`` (as
    nearest_dir), extents and yaw in the world."""
    out = np.zeros((MAX_OBSTACLES, OBSTACLE_FEATURES))
    n = layout.n_obstacles
    if n:
        centres, half, yaw = obstacle_boxes(layout)
        rel = centres - tcp_pos
        c, sn = np.cos(yaw), np.sin(yaw)
        local = np.stack([c * rel[:, 0] + sn * rel[:, 1], -sn * rel[:, 0] + c * rel[:, 1]], -1)
        gap = np.maximum(np.abs(np.column_stack([local, rel[:, 2]])) - half, 0.0)
        order = np.argsort(np.linalg.norm(gap, axis=1), kind="stable")
        out[:n, 0] = 1.0
        out[:n, 1:4] = rel[order] @ frame
        out[:n, 4:7] = half[order]
        out[:n, 7] = np.cos(2 * yaw[order])
        out[:n, 8] = np.sin(2 * yaw[order])
    return out.ravel()


def state_vector(
    last: Mapping[str, Any],
    dq: np.ndarray,
    goal: Pose,
    nearest_dir: np.ndarray,
    stage_hot: np.ndarray,
    weights: tuple[float, float, float],
    carrying: bool,
    progress: float,
    route: np.ndarray,
    obstacles: np.ndarray | None = None,
) -> np.ndarray:
    """The state observation (`state_fields`) from a step's measurements ``last`` (pos, rot,
    q, terms), the arm's joint velocities, the stage goal, ``nearest_dir`` and the route
    features as the policy sees them, and the obstacle set (``obstacles="all"``)."""
    t = last["terms"]
    return np.concatenate(
        [
            last["q"],
            dq,
            last["pos"],
            last["rot"][:, :2].T.ravel(),
            goal.pos,
            goal.rot[:, :2].T.ravel(),
            goal.pos - last["pos"],
            [t.e_pos, t.e_rot / 180.0, t.d_min],
            nearest_dir,
            stage_hot,
            weights,
            [float(carrying), progress],
            route,
            kin.rotation_log(goal.rot @ last["rot"].T),
            *([obstacles] if obstacles is not None else []),
        ]
    ).astype(np.float32)


def depth_millimetres(depth: np.ndarray) -> np.ndarray:
    """Metric depth (m) as the observation's uint16 millimetres (`DEPTH_SCALE`)."""
    mm = np.clip(depth, 0.0, 65.535, dtype=np.float32)
    mm *= DEPTH_SCALE
    return np.rint(mm, out=mm).astype(np.uint16)


def blank_images(
    space: spaces.Dict, q: np.ndarray, stage_hot: np.ndarray, route: np.ndarray
) -> dict[str, np.ndarray]:
    """The rgbd observation of `images` with every camera pixel zero (depth 0 reads as
    invalid, as a Kinect's missing pixels): joints, stage and route as they are."""
    cameras = [k for k in ("rgb", "depth") if k in space.spaces]
    out = {k: np.zeros(space[k].shape, space[k].dtype) for k in cameras}
    out["joints"] = q.astype(np.float32)
    out["stage"] = stage_hot
    out["route"] = route[:7].astype(np.float32)
    return out


def images(
    sim: Simulation,
    renderer: str,
    width: int,
    height: int,
    rng: np.random.Generator | None,
    q: np.ndarray,
    stage_hot: np.ndarray,
    route: np.ndarray,
) -> dict[str, np.ndarray]:
    """The rgbd observation (without critic_state): the three cameras' rgb (egl) and depth
    (the Kinect model, noisy with ``rng``), the joints, the stage and the route's first 7
    features."""
    out: dict[str, np.ndarray] = {}
    if renderer == "egl":
        rgb, depth = sim.render_rgbd(width, height, rng)
        out["rgb"] = rgb
    else:
        depth = sim.raycast_depth(width, height, rng)
    out["depth"] = depth_millimetres(depth)
    out["joints"] = q.astype(np.float32)
    out["stage"] = stage_hot
    out["route"] = route[:7].astype(np.float32)
    return out
