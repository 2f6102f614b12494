"""The checks of `TextileCellEnv`'s arguments, each refusal a ValueError naming what is
wrong (the env's docstring lists the arguments and what they mean)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from cfrs.envs import phase_goals as pg
from cfrs.envs import tasks
from cfrs.envs.action_modes import ACTION_MODES, TCP_STEP_MODES
from cfrs.envs.layout import CELLS, MAX_OBSTACLES, Layout
from cfrs.envs.lighting import checked_strength
from cfrs.envs.observations import check_obstacle_view
from cfrs.rewards import RewardConfig

__all__ = [
    "MAX_CAMERA_JITTER",
    "REWARD_ROUTES",
    "CheckedArguments",
    "check_arguments",
    "check_camera_jitter",
    "check_lighting",
    "sensor_kwargs",
]

REWARD_ROUTES: tuple[str, ...] = ("straight", "geodesic", "arm_geodesic")
"""How the reward measures the way to the active phase goal (`TextileCellEnv` reward_route)."""


MAX_CAMERA_JITTER = (0.10, 10.0)
"""Largest camera_jitter (m, deg): beyond it a camera no longer sees the cell it was aimed at."""


def check_camera_jitter(jitter: Any, obs_mode: str) -> tuple[float, float]:
    """`camera_jitter` as (metres, degrees), or a ValueError that names what is wrong."""
    try:
        shift, angle = (float(v) for v in jitter)
    except (TypeError, ValueError):
        raise ValueError(
            f"camera_jitter must be two numbers (metres, degrees), got {jitter!r}"
        ) from None
    for name, value, top in (
        ("shift", shift, MAX_CAMERA_JITTER[0]),
        ("angle", angle, MAX_CAMERA_JITTER[1]),
    ):
        if not 0.0 <= value <= top:  # also refuses NaN
            raise ValueError(f"camera_jitter: the {name} must be in [0, {top:g}], got {value!r}")
    if (shift or angle) and obs_mode != "rgbd":
        raise ValueError(
            f"camera_jitter moves the cameras, which obs_mode {obs_mode!r} does not read: "
            "use obs_mode 'rgbd'"
        )
    return shift, angle


def check_lighting(strength: Any, obs_mode: str, renderer: str = "egl") -> float:
    """`lighting` as a float in [0, MAX_LIGHTING] (`lighting.checked_strength`) that the
    observation can show, or a ValueError that names what is wrong."""
    strength = checked_strength(strength)
    if strength and obs_mode != "rgbd":
        raise ValueError(
            f"lighting changes the cameras' RGB images, which obs_mode {obs_mode!r} does not "
            "read: use obs_mode 'rgbd'"
        )
    if strength and renderer != "egl":
        raise ValueError(
            f"lighting changes RGB images, which renderer {renderer!r} does not make (depth "
            "only): use renderer 'egl'"
        )
    return strength


def _check_range(name: str, value: float, top: float, interval: str) -> None:
    """A ValueError unless 0 < value <= top (``interval`` as the message writes it)."""
    if not 0.0 < value <= top:
        raise ValueError(f"{name} must be in {interval}, got {value}")


class CheckedArguments(NamedTuple):
    """The arguments `check_arguments` normalises, in the form the env keeps."""

    camera_jitter: tuple[float, float]
    lighting: float
    leg_frame_stages: tuple[str, ...]
    stage_step_limits: dict[str, int]
    stages: tuple[str, ...]
    """The segment's stages in order."""
    phase_route: pg.RouteSource
    """The route source: the scripted planner's `ScriptedRoute`, or the routes given (a
    TOML path loaded)."""
    scene: Layout | None
    """A scene file loaded."""
    n_obstacles: int
    """The scene's with a scene."""
    reward_config: RewardConfig
    """``RewardConfig(kind=reward)`` when none is given."""
    stage_reward_routes: dict[str, str]
    """stage -> its reward route: one name for every stage, or a mapping per stage."""


def check_arguments(
    *,
    segment: str,
    obs_mode: str,
    reward: str,
    n_obstacles: int,
    camera_width: int,
    camera_height: int,
    renderer: str,
    camera_jitter: Any,
    max_joint_step: float,
    action_mode: str,
    max_tcp_step: float,
    max_tcp_rotation: float,
    max_task_tilt: float,
    leg_frame_stages: Sequence[str],
    align_step_scale: float,
    align_step_clamp: bool,
    stage_step_limits: Mapping[str, int] | None,
    frame_skip: int,
    physics_dt: float,
    reward_config: RewardConfig | None,
    phase_goals: bool,
    phase_route: pg.RouteSource,
    critic_state: bool,
    render_mode: str | None,
    cell: str,
    obstacles: str,
    planned_route: bool,
    reward_route: str | Mapping[str, str],
    scene: Any,
    **unchecked: Any,
) -> CheckedArguments:
    """`TextileCellEnv`'s arguments checked in the order the env has always checked them
    (the first thing wrong is the one named), and the ones it normalises. ``unchecked``:
    the rest (depth_noise, blank_cameras, lighting, cost_params), taken as they are,
    blank_cameras and lighting checked here."""
    if segment not in tasks.SEGMENTS:
        raise ValueError(f"unknown segment {segment!r}; one of {list(tasks.SEGMENTS)}")
    if obs_mode not in ("state", "rgbd"):
        raise ValueError(f"obs_mode must be 'state' or 'rgbd', got {obs_mode!r}")
    if renderer not in ("egl", "raycast"):
        raise ValueError(f"renderer must be 'egl' or 'raycast', got {renderer!r}")
    if not (isinstance(n_obstacles, int | np.integer) and 0 <= n_obstacles <= MAX_OBSTACLES):
        raise ValueError(
            f"n_obstacles must be an integer in 0..{MAX_OBSTACLES}, got {n_obstacles!r}"
        )
    for name, value in (("camera_width", camera_width), ("camera_height", camera_height)):
        if not (isinstance(value, int | np.integer) and 8 <= value <= 4096):
            raise ValueError(f"{name} must be an integer in 8..4096, got {value!r}")
    camera_jitter = check_camera_jitter(camera_jitter, obs_mode)
    lighting = check_lighting(unchecked.get("lighting", 0.0), obs_mode, renderer)
    blank = unchecked.get("blank_cameras", False)
    if not isinstance(blank, bool | np.bool_):
        raise ValueError(f"blank_cameras must be True or False, got {blank!r}")
    if blank and obs_mode != "rgbd":
        raise ValueError(
            f"blank_cameras blanks the cameras, which obs_mode {obs_mode!r} does not read: "
            "it probes policies on rgbd observations"
        )
    if not (isinstance(frame_skip, int | np.integer) and frame_skip >= 1):
        raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {list(ACTION_MODES)}, got {action_mode!r}")
    leg_frame_stages = tuple(leg_frame_stages)
    unknown = sorted(set(leg_frame_stages) - set(tasks.STAGES))
    if unknown:
        raise ValueError(
            f"leg_frame_stages: {unknown} are not stages; choose from {list(tasks.STAGES)}"
        )
    if leg_frame_stages and action_mode != "tcp_task":
        raise ValueError(
            "leg_frame_stages: the named stages step in tcp_leg's frame and the others in "
            f"tcp_task's, so action_mode must be 'tcp_task', got {action_mode!r}"
        )
    stage_step_limits = dict(stage_step_limits or {})
    stages = tasks.STAGES if segment == "full" else (segment,)
    unknown = sorted(set(stage_step_limits) - set(stages))
    if unknown:
        raise ValueError(
            f"stage_step_limits: {unknown} are not stages of segment {segment!r}; "
            f"choose from {list(stages)}"
        )
    for stage, limit in stage_step_limits.items():
        if isinstance(limit, bool) or not (isinstance(limit, int | np.integer) and limit >= 1):
            raise ValueError(
                f"stage_step_limits: {stage!r} must be a positive integer, got {limit!r}"
            )
    _check_range("max_tcp_step", max_tcp_step, 0.2, "(0, 0.2] m")
    _check_range("max_tcp_rotation", max_tcp_rotation, 0.5, "(0, 0.5] rad")
    _check_range("align_step_scale", align_step_scale, 1.0, "(0, 1]")
    if align_step_clamp and action_mode not in TCP_STEP_MODES:
        raise ValueError(
            f"align_step_clamp needs action_mode in {list(TCP_STEP_MODES)}, got {action_mode!r}"
        )
    _check_range("max_task_tilt", max_task_tilt, 0.5, "(0, 0.5] rad")
    _check_range("max_joint_step", max_joint_step, 0.5, "(0, 0.5] rad")
    _check_range("physics_dt", physics_dt, 0.01, "(0, 0.01] s")
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
    if not isinstance(phase_goals, bool | np.bool_):
        raise ValueError(f"phase_goals must be True or False, got {phase_goals!r}")
    if isinstance(phase_route, str) and phase_route != "scripted":
        phase_route = pg.load_routes(phase_route)
    elif not (isinstance(phase_route, str | dict) or callable(phase_route)):
        raise ValueError(
            "phase_route must be 'scripted', a TOML path, a mapping stage -> phase goals "
            f"or a callable, got {phase_route!r}"
        )
    if critic_state and obs_mode != "rgbd":
        raise ValueError(
            "critic_state: adds the state vector to the rgbd observation; with obs_mode "
            f"{obs_mode!r} the observation is already the state"
        )
    if cell not in CELLS:
        raise ValueError(f"cell must be one of {list(CELLS)}, got {cell!r}")
    if scene is not None and not isinstance(scene, Layout):
        from cfrs.envs.scene_file import load_scene

        scene = load_scene(scene)
    if scene is not None:
        if scene.spec.name != cell:
            raise ValueError(
                f"scene is a layout of the {scene.spec.name!r} cell, the env's cell is "
                f"{cell!r}: pass cell={scene.spec.name!r}"
            )
        n_obstacles = scene.n_obstacles
    check_obstacle_view(obstacles)
    if obstacles == "all" and obs_mode != "state":
        raise ValueError(
            "obstacles='all' puts the obstacles' poses in the state; an rgbd observation "
            "never holds them (the policy must see them): use obstacles='nearest'"
        )
    if not isinstance(planned_route, bool | np.bool_):
        raise ValueError(f"planned_route must be True or False, got {planned_route!r}")
    stage_reward_routes = _stage_reward_routes(reward_route, stages)
    curved = any(r != "straight" for r in stage_reward_routes.values())
    if curved and not phase_goals:
        raise ValueError(
            f"reward_route={reward_route!r} measures each phase goal's leg the way round the "
            "obstacles: it needs phase_goals=True"
        )
    if reward_config is None:
        reward_config = RewardConfig(kind=reward)
    elif reward_config.kind != reward:
        raise ValueError(f"reward={reward!r} but reward_config.kind={reward_config.kind!r}")
    if phase_route == "scripted":
        from cfrs.envs.scripted import ScriptedRoute

        # A policy knows its route, not the obstacles it must sense: planned from the
        # fixtures and the goals alone, unless planned_route (an aid) says otherwise.
        phase_route = ScriptedRoute(sees_obstacles=bool(planned_route))
    elif planned_route:
        raise ValueError("planned_route applies to the scripted route (phase_route 'scripted')")
    return CheckedArguments(
        camera_jitter,
        lighting,
        leg_frame_stages,
        stage_step_limits,
        stages,
        phase_route,
        scene,
        n_obstacles,
        reward_config,
        stage_reward_routes,
    )


def _stage_reward_routes(
    reward_route: str | Mapping[str, str], stages: Sequence[str]
) -> dict[str, str]:
    """stage -> reward route. A mapping names each of the segment's stages: a chain of three
    segment runs drives the full task with the route each run was trained on, since the
    route's latch decides which blind corner the policy is shown."""
    if isinstance(reward_route, Mapping):
        routes = {str(k): v for k, v in reward_route.items()}
        wrong = sorted(set(routes) ^ set(stages))
        if wrong:
            raise ValueError(
                f"reward_route: a mapping names exactly the stages {list(stages)}; "
                f"{wrong} {'is' if len(wrong) == 1 else 'are'} wrong"
            )
    else:
        routes = dict.fromkeys(stages, reward_route)
    for stage, route in routes.items():
        if route not in REWARD_ROUTES:
            raise ValueError(
                f"reward_route must be one of {list(REWARD_ROUTES)}, got {route!r}"
                + (f" for stage {stage!r}" if isinstance(reward_route, Mapping) else "")
            )
    return routes


def sensor_kwargs(
    depth_noise: bool = False,
    camera_jitter: Any = (0.0, 0.0),
    lighting: float = 0.0,
    blank_cameras: bool = False,
) -> dict[str, Any]:
    """The env keyword arguments of these camera perturbations, only those that are on (an
    empty dict: the nominal cameras); what `cfrs eval` and `cfrs distill` pass to the env."""
    sensors: dict[str, Any] = {}
    if depth_noise:
        sensors["depth_noise"] = True
    if any(camera_jitter):
        sensors["camera_jitter"] = tuple(camera_jitter)
    if blank_cameras:
        sensors["blank_cameras"] = True
    if lighting:
        sensors["lighting"] = float(lighting)
    return sensors
