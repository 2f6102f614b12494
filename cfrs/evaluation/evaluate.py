"""`cfrs eval`: run seeded episodes of a policy in a cell env; success and collision rates.

Episode ``k`` (0-based) is reset with seed ``seed + k`` in a scene of
``n_obstacles[k % len(n_obstacles)]`` boxes, so the same config gives the same scenes for every
policy. Each episode runs until the env terminates (success, collision, failed skill, unstable
physics) or truncates (its step limit). The result is one JSON file (written atomically):

    config              the resolved `EvalConfig` (paths as strings)
    env_id, policy      what ran
    episodes            number of episodes
    success_rate        fraction of episodes ending with ``info["is_success"]``
    success_ci95        95 % Wilson score interval of it (`stats.outcome_rates`)
    collision_rate      fraction of episodes ending with ``info["collision"]``
    collision_ci95      95 % Wilson score interval of it
    mean_steps          mean env steps per episode
    mean_return         mean undiscounted return
    mean_path_length_m  mean TCP path length (m, summed over env steps, so the scripted
                        grasp and placement motions that run inside a step are included)
    mean_episode_wall_s mean wall time per episode (s: policy + env)
    mean_min_distance_m mean over episodes of the closest approach to anything (info d_min)
    failures            count of failed episodes per failure kind ('collision', 'step limit',
                        'skill', 'physics', 'planning')
    records             one `EpisodeRecord` per episode
    learning_aids,      only for a trained policy (a run or a chain of runs): the privileged
    finisher, trained   aids of its training (`learning_aids`; [] is pure RL, the
                        paper's method), its finisher, and per run its algorithm, reward,
                        observations, aids and finisher, as its model file records them
    videos              the video files of the first ``video_episodes`` episodes when
                        ``video`` names a folder (a frame at the reset, then one per env step)
    planning, queries   only for a planner policy (ompl): `planning_summary` and one
                        `cfrs.planning.Query` per planning query (planning time, joint and
                        TCP path length, clearance), with its episode and seed

and optionally a CSV with one row per `EpisodeRecord`. Policies come from `make_policy`
(`POLICIES`; `register_policy` adds more, e.g. trained agents).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol, get_args

import numpy as np

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError
from cfrs.evaluation.stats import outcome_rates
from cfrs.saved_runs.train_config import EVAL_SEED_BASE, learning_aids
from cfrs.viz.render import CameraChoice

__all__ = [
    "POLICIES",
    "EpisodeRecord",
    "EvalConfig",
    "Policy",
    "env_segments",
    "evaluate",
    "factories",
    "main",
    "make_env",
    "make_policy",
    "register_policy",
    "resolve_env_id",
]

VIDEO_WIDTH, VIDEO_HEIGHT = 640, 480
"""Size of a video camera's image (the Kinect's, as ``env.render()``)."""


@dataclass(frozen=True)
class EvalConfig:
    """Run seeded episodes of a policy in a cell env; write success/collision rates as JSON."""

    env: str = "cfrs/TextileReach-v0"
    """Env id (one of cfrs.envs.ENV_IDS) or segment name: full, reach, transfer, return."""
    policy: str = "scripted"
    """Policy: scripted (privileged reference controller), straight (straight TCP line to the
    goal), route (proportional follower of the phase-goal route; sets phase_goals), ompl
    (OMPL joint-space planner, see --planner and --planning-time), random (uniform actions),
    zero (hold still), chain:REACH,TRANSFER,RETURN (three segment runs on
    the full task, each driving its own stage), or the folder of a `cfrs train` or
    `cfrs distill` run (or a model file of one): it then runs deterministically in the env it
    was trained in (id, observations, image size, reward, finisher), and --env, --reward,
    --obs-mode are ignored."""
    episodes: int = 20
    """Number of episodes."""
    n_obstacles: tuple[int, ...] = (3, 4, 5, 6, 7)
    """Box obstacles per scene (0-10; the paper uses 3-7); episode k uses entry k mod length."""
    seed: int | None = None
    """Seed of the first episode; episode k is reset with seed + k (the random policy too).
    Unset: 0, or 10000000 for a trained run (layouts disjoint from training)."""
    json: Path | None = None
    """Result JSON file; unset: runs/eval/SEGMENT__POLICY__SEED__TIME.json."""
    csv: Path | None = None
    """Also write the per-episode records to this CSV file."""
    max_steps: int | None = None
    """Step limit per episode; unset: the env's own (2000)."""
    reward: Literal["urs", "ufrs", "cfrs"] = "cfrs"
    """Reward system of the env (the return is reported)."""
    obs_mode: Literal["state", "rgbd"] = "state"
    """Observation mode of the env (rgbd renders three cameras per step: slow)."""
    phase_goals: bool = False
    """Give the env's segments routes of phase goals (`cfrs.envs.phase_goals`); the route
    policy turns it on by itself."""
    depth_noise: bool = False
    """Kinect-like depth noise and missing pixels on every depth image
    (`cfrs.envs.cameras.kinect_depth`), for trained runs and students too: a robustness test
    of policies on rgbd observations."""
    camera_jitter: tuple[float, float] = (0.0, 0.0)
    """(m, deg): every reset moves each camera up to that far along each world axis and turns
    it up to that much about each of its own axes, for trained runs and students too: a
    robustness test of policies on rgbd observations (the layouts stay those of no jitter)."""
    video: Path | None = None
    """Folder (created if missing) for videos of the first video_episodes episodes; unset: no
    video. One file per episode, epKKKK_seedS_OUTCOME.FORMAT, OUTCOME being success or the
    failure kind (collision, step-limit, skill, physics, planning), e.g.
    ep0003_seed10000003_success.mp4; a rerun replaces an episode's earlier file. A frame of
    the reset state, then one per env step (a scripted grasp or placement inside one step is
    one frame), at real time; filming changes no episode."""
    video_episodes: int = 3
    """How many episodes to film, from the first (0: none; more than episodes: all)."""
    video_format: Literal["mp4", "gif"] = "mp4"
    """Video container: mp4 (H.264 through imageio-ffmpeg, streamed to disk) or gif (its
    frames are kept in memory: keep episodes short with max_steps)."""
    video_camera: CameraChoice = "kinect_0"
    """Camera of the videos (640 x 480 pixels), or all three side by side."""
    cell: Literal["paper", "cluttered"] | None = None
    """The work cell: paper or cluttered (stacks in the way, `cfrs.envs.clutter`); unset: the
    env id's own, or for a trained run the cell it was trained in. A run trained in one cell
    can be judged in the other."""
    scene: Path | None = None
    """A scene file (`cfrs scene`, `cfrs.envs.scene_file`): every episode runs on that
    layout (its cell and obstacles; n_obstacles is then the scene's)."""
    planner: str = "rrtconnect"
    """OMPL planner of the ompl policy: rrtconnect, rrtstar, bitstar or prm."""
    planning_time: float = 1.0
    """Planning-time budget per query of the ompl policy (s)."""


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


# ---- policies -------------------------------------------------------------------------------


class Policy(Protocol):
    """What `evaluate` drives: ``reset(seed)`` after every ``env.reset``, then
    ``policy(obs) -> action`` each step."""

    def reset(self, seed: int | None = None) -> None: ...

    def __call__(self, obs: Any) -> np.ndarray: ...


class RandomPolicy:
    """Uniform random actions in [-1, 1]^6, reseeded by every ``reset(seed)``."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.shape = env.action_space.shape
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def __call__(self, obs: Any) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.shape).astype(np.float32)


class ZeroPolicy:
    """Zero actions: the arm holds its servo targets."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.shape = env.action_space.shape

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        return np.zeros(self.shape, np.float32)


def _scripted(env: Any, seed: int = 0) -> Policy:
    from cfrs.envs.scripted import ScriptedPolicy

    return ScriptedPolicy(env)


def _route(env: Any, seed: int = 0) -> Policy:
    from cfrs.envs.scripted import RouteFollower

    return RouteFollower(env)


def _straight(env: Any, seed: int = 0) -> Policy:
    from cfrs.envs.scripted import StraightLinePolicy

    return StraightLinePolicy(env)


def ompl_policy(env: Any, planner: str = "rrtconnect", planning_time: float = 1.0) -> Policy:
    """`cfrs.planning.OmplPolicy` with that planner and per-query time budget."""
    from cfrs.planning.ompl_planner import OmplParams, OmplPolicy

    return OmplPolicy(env, OmplParams(planner=planner, time_limit=planning_time))


POLICIES: dict[str, Callable[[Any, int], Policy]] = {
    "scripted": _scripted,
    "straight": _straight,
    "route": _route,
    "random": RandomPolicy,
    "zero": ZeroPolicy,
    "ompl": lambda env, seed=0: ompl_policy(env),
}
"""Policy factories by name: ``factory(env, seed) -> Policy``."""


def register_policy(name: str, factory: Callable[[Any, int], Policy]) -> None:
    """Add a policy factory ``factory(env, seed) -> Policy`` under ``name``."""
    if not name or name in POLICIES:
        raise ValueError(f"policy name {name!r} is empty or already registered")
    POLICIES[name] = factory


def make_policy(name: str, env: Any, seed: int = 0) -> Policy:
    """The policy called ``name`` for ``env`` (see `POLICIES`)."""
    factory = POLICIES.get(name)
    if factory is None:
        raise ConfigError(f"unknown policy {name!r}; one of {', '.join(POLICIES)}")
    return factory(env, seed)


# ---- envs -----------------------------------------------------------------------------------


def env_segments() -> dict[str, str]:
    """The segment of every registered cell env id (from its registered kwargs)."""
    import gymnasium as gym

    from cfrs.envs import ENV_IDS

    return {env_id: gym.spec(env_id).kwargs["segment"] for env_id in ENV_IDS}


def resolve_env_id(env: str) -> str:
    """The registered env id of an id or a segment name ('reach' -> 'cfrs/TextileReach-v0')."""
    from cfrs.envs import ENV_IDS

    if env in ENV_IDS:
        return env
    by_segment: dict[str, str] = {}
    for env_id, segment in env_segments().items():  # the paper cell's ids come first
        by_segment.setdefault(segment, env_id)
    if env in by_segment:
        return by_segment[env]
    known = f"{', '.join(ENV_IDS)} or {', '.join(by_segment)}"
    raise ConfigError(f"unknown env {env!r}; one of {known}")


def in_cell(env_id: str, cell: str | None) -> str:
    """The id of ``env_id``'s segment in ``cell`` (None: ``env_id`` itself)."""
    if cell is None:
        return env_id
    prefix = "cfrs/Cluttered" if cell == "cluttered" else "cfrs/Textile"
    name = env_id.removeprefix("cfrs/Textile").removeprefix("cfrs/Cluttered")
    return prefix + name


def eval_cell(config: EvalConfig) -> str | None:
    """The cell the eval asks for: the scene's, else --cell (None: the env's own)."""
    if config.scene is not None:
        from cfrs.envs.scene_file import load_scene

        return load_scene(config.scene, check_path=False).spec.name
    return config.cell


def with_sensor_changes(kwargs: dict[str, Any], config: EvalConfig) -> dict[str, Any]:
    """`kwargs` of an env with the eval's changes to it: the cell and the scene, and the
    camera perturbations (depth_noise, camera_jitter); a ConfigError when those are asked of
    a policy that does not read the cameras."""
    changes: dict[str, Any] = {}
    if config.cell is not None:
        changes["cell"] = config.cell
    if config.scene is not None:
        from cfrs.envs.scene_file import load_scene

        scene = load_scene(config.scene)
        changes["scene"] = scene
        changes["cell"] = scene.spec.name
        if config.cell not in (None, scene.spec.name):
            raise ConfigError(
                f"scene {config.scene} is a {scene.spec.name} scene, --cell {config.cell}"
            )
    sensors: dict[str, Any] = {}
    if config.depth_noise:
        sensors["depth_noise"] = True
    if any(config.camera_jitter):
        sensors["camera_jitter"] = tuple(config.camera_jitter)
    obs_mode = kwargs.get("obs_mode", "state")
    if sensors and obs_mode != "rgbd":
        raise ConfigError(
            f"{' and '.join(sensors)} perturb the cameras, but this policy reads obs_mode "
            f"{obs_mode!r}: they test policies on rgbd observations"
        )
    return {**kwargs, **changes, **sensors}


def make_env(config: EvalConfig, n_obstacles: int) -> Any:
    """A Gymnasium env of ``config`` with ``n_obstacles`` boxes (step limit applied)."""
    import gymnasium as gym

    import cfrs.envs  # noqa: F401  (registers the ids)

    kwargs: dict[str, Any] = {
        "n_obstacles": n_obstacles,
        "reward": config.reward,
        "obs_mode": config.obs_mode,
    }
    if config.phase_goals or config.policy == "route":
        kwargs["phase_goals"] = True
    if config.max_steps is not None:
        kwargs["max_episode_steps"] = config.max_steps
    env_id = in_cell(resolve_env_id(config.env), eval_cell(config))
    return gym.make(env_id, **with_sensor_changes(kwargs, config))


def _validate(config: EvalConfig) -> None:
    from cfrs.envs.layout import MAX_OBSTACLES

    resolve_env_id(config.env)
    if is_chain(config.policy):
        runs = config.policy.removeprefix(CHAIN_PREFIX).split(",")
        missing = [r for r in runs if not Path(r).exists()]
        if len(runs) != 3 or missing:
            raise ConfigError(
                f"policy {config.policy!r}: chain: takes three run folders (reach, transfer, "
                f"return) separated by commas; missing: {missing or 'none'}"
            )
    elif config.policy not in POLICIES and not is_trained(config.policy):
        if "/" in config.policy and not Path(config.policy).exists():
            raise ConfigError(f"policy {config.policy!r}: no such file or folder")
        raise ConfigError(
            f"unknown policy {config.policy!r}; one of {', '.join(POLICIES)} or the folder "
            "of a cfrs train run"
        )
    if not isinstance(config.episodes, int) or config.episodes <= 0:
        raise ConfigError(f"episodes must be a positive integer, got {config.episodes!r}")
    if config.max_steps is not None and config.max_steps <= 0:
        raise ConfigError(f"max_steps must be a positive integer, got {config.max_steps!r}")
    if not config.n_obstacles:
        raise ConfigError("n_obstacles must list at least one obstacle count")
    for n in config.n_obstacles:
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= MAX_OBSTACLES:
            raise ConfigError(f"n_obstacles must be integers in 0..{MAX_OBSTACLES}, got {n!r}")
    count = config.video_episodes
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ConfigError(f"video_episodes must be a non-negative integer, got {count!r}")
    if config.video_format not in ("mp4", "gif"):
        raise ConfigError(f"video_format must be mp4 or gif, got {config.video_format!r}")
    if config.video_camera not in get_args(CameraChoice):
        cameras = ", ".join(get_args(CameraChoice))
        raise ConfigError(f"video_camera must be one of {cameras}, got {config.video_camera!r}")
    if config.video is not None and Path(config.video).exists() and not Path(config.video).is_dir():
        raise ConfigError(f"video must be a folder, but {config.video} is a file")
    from cfrs.envs.cell_env import check_camera_jitter

    try:
        check_camera_jitter(config.camera_jitter, "rgbd")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if config.policy == "ompl":
        from cfrs.planning.ompl_planner import OmplParams

        try:
            OmplParams(planner=config.planner, time_limit=config.planning_time)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


# ---- episodes -------------------------------------------------------------------------------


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


def _failure_kind(failure: str) -> str:
    return failure.split(":", 1)[0] if failure else ""


def _real_time_fps(env: Any) -> int:
    """Frames per second that play one frame per env step in simulated real time."""
    cell = env.unwrapped
    return max(1, round(1.0 / (cell.frame_skip * cell.sim.model.opt.timestep)))


def run_filmed_episode(
    env: Any, policy: Policy, episode: int, seed: int, n_obstacles: int, config: EvalConfig
) -> EpisodeRecord:
    """`run_episode`, filmed into ``config.video`` (see `EvalConfig.video`); the record
    names the file. The outcome is known only at the end, so the finished (atomically
    written) video is renamed to carry it."""
    from cfrs.viz.render import camera_frame, camera_indices, caption, video_writer

    cell = env.unwrapped
    cameras = camera_indices(cell.sim, config.video_camera)
    folder, fmt = Path(config.video), config.video_format
    stem = f"ep{episode:04d}_seed{seed}"
    recording = folder / f"{stem}.{fmt}"
    frames = 0
    with video_writer(recording, fmt, _real_time_fps(env)) as append:

        def capture() -> None:
            nonlocal frames
            frame = camera_frame(cell.sim, VIDEO_WIDTH, VIDEO_HEIGHT, cameras)
            text = f"episode {episode}  seed {seed}  step {frames}  {cell.stage}"
            append(caption(frame, f"{text}  t = {cell.sim.time:5.2f} s"))
            frames += 1

        record = run_episode(env, policy, episode, seed, n_obstacles, capture)
    outcome = "success" if record.success else _failure_kind(record.failure).replace(" ", "-")
    path = folder / f"{stem}_{outcome}.{fmt}"
    for earlier in folder.glob(f"{stem}_*.{fmt}"):
        earlier.unlink()
    os.replace(recording, path)
    return dataclasses.replace(record, video=str(path))


TRAINED_SEED_BASE = EVAL_SEED_BASE
"""Default first evaluation seed of a trained run: layouts training never drew (the seeds of
its final evaluation)."""


def is_trained(policy: str) -> bool:
    """Whether ``policy`` names a training run folder or model file rather than a builtin."""
    return policy not in POLICIES and Path(policy).exists()


CHAIN_PREFIX = "chain:"
"""``chain:REACH_RUN,TRANSFER_RUN,RETURN_RUN``: three segment runs driving the full task."""


def is_chain(policy: str) -> bool:
    """Whether ``policy`` chains three segment runs through the full task."""
    return policy.startswith(CHAIN_PREFIX)


class ChainedPolicy:
    """The full task by three segment policies: each stage is driven by the run trained on
    it; the scripted grasp and placement run between them, as in any full episode."""

    def __init__(self, models: dict[str, tuple[Any, str]], env: Any) -> None:
        self.models, self.env = models, env.unwrapped
        """stage -> (model, the action mode it was trained in)."""

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        model, mode = self.models[self.env.stage]
        if mode != self.env.action_mode:  # tcp_task <-> tcp_leg: the same step, two frames
            obs = self.env.switch_action_mode(mode)
        action, _ = model.predict(obs, deterministic=True)
        return action


def _chain_factory(config: EvalConfig):
    """(env factory, policy factory, env id) for a ``chain:`` policy on the full task."""
    from cfrs.envs.cell_env import TCP_STEP_MODES
    from cfrs.saved_runs.envs import env_kwargs, make_env
    from cfrs.saved_runs.models import load_model

    runs = config.policy.removeprefix(CHAIN_PREFIX).split(",")
    loaded = [load_model(r) for r in runs]
    segments = [env_segments()[c.env_id] for _, c in loaded]
    if segments != ["reach", "transfer", "return"]:
        raise ConfigError(f"chain: needs runs of reach, transfer, return in order, got {segments}")
    kwargs = [env_kwargs(c) for _, c in loaded]
    # Each run acts in the frame it was trained in on its own segment (leg_frame_stages).
    modes = [
        "tcp_leg" if segment in c.leg_frame_stages else c.action_mode
        for segment, (_, c) in zip(segments, loaded, strict=True)
    ]
    # tcp_task and tcp_leg are one action space in two frames: the chain switches per stage.
    free = {"max_episode_steps", "leg_frame_stages"}
    free |= {"action_mode"} if set(modes) <= set(TCP_STEP_MODES) else set()
    shared = {k: v for k, v in kwargs[0].items() if k not in free}
    if any({k: v for k, v in kw.items() if k not in free} != shared for kw in kwargs):
        raise ConfigError("chain: the three runs must share their env settings (obs, actions)")
    if "action_mode" in free:
        shared["action_mode"] = modes[0]
    shared["max_episode_steps"] = config.max_steps or sum(
        kw.get("max_episode_steps", 2000) for kw in kwargs
    )
    shared = with_sensor_changes(shared, config)
    stage_models = [(model, mode) for (model, _), mode in zip(loaded, modes, strict=True)]
    models = dict(zip(segments, stage_models, strict=True))
    env_id = resolve_env_id("full")

    def env_factory(n: int) -> Any:
        return make_env(env_id, {**shared, "n_obstacles": n})

    return env_factory, (lambda env, seed: ChainedPolicy(models, env)), env_id


def _trained_factory(config: EvalConfig):
    """(env factory, policy factory, env id) for a trained run, built from its own config."""
    from cfrs.saved_runs.distill_config import is_distill_run
    from cfrs.saved_runs.envs import env_kwargs, make_env
    from cfrs.saved_runs.models import TrainedPolicy, load_model

    if is_distill_run(config.policy):  # a student of `cfrs distill`, in its own env
        from cfrs.distillation.distill import distilled_factory

        return distilled_factory(
            config.policy, config.max_steps, lambda kwargs: with_sensor_changes(kwargs, config)
        )
    model, run_config = load_model(config.policy)
    kwargs = with_sensor_changes(env_kwargs(run_config), config)
    if config.max_steps is not None:
        kwargs["max_episode_steps"] = config.max_steps

    def env_factory(n: int) -> Any:
        return make_env(run_config.env_id, {**kwargs, "n_obstacles": n}, run_config.finisher)

    env_id = in_cell(run_config.env_id, eval_cell(config))
    return env_factory, (lambda env, seed: TrainedPolicy(model)), env_id


def factories(config: EvalConfig):
    """(env factory ``n_obstacles -> env``, policy factory ``(env, seed) -> Policy``, env id)
    of ``config``'s policy: a built-in, a trained run (in its own env) or a chain."""
    if is_chain(config.policy):
        return _chain_factory(config)
    if is_trained(config.policy):
        return _trained_factory(config)

    def env_factory(n: int) -> Any:
        return make_env(config, n)

    def policy_factory(env: Any, seed: int) -> Policy:
        if config.policy == "ompl":
            return ompl_policy(env, config.planner, config.planning_time)
        return make_policy(config.policy, env, seed)

    return env_factory, policy_factory, in_cell(resolve_env_id(config.env), eval_cell(config))


def first_layout_seed(config: EvalConfig) -> int:
    """The first layout's seed: `config.seed`, else the held-out base for trained runs and
    chains (never drawn in training) and 0 for the built-in policies."""
    if config.seed is not None:
        return config.seed
    return TRAINED_SEED_BASE if is_trained(config.policy) or is_chain(config.policy) else 0


def evaluate(config: EvalConfig) -> dict[str, Any]:
    """Run the episodes of ``config``; the result dict (module docstring) without writing."""
    _validate(config)
    env_factory, policy_factory, env_id = factories(config)
    first_seed = first_layout_seed(config)
    if config.video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless; a no-op once mujoco is imported
    envs: dict[int, Any] = {}
    policies: dict[int, Policy] = {}
    records: list[EpisodeRecord] = []
    queries: list[dict[str, Any]] = []  # planning queries of planner policies (ompl)
    try:
        for k in range(config.episodes):
            n = config.n_obstacles[k % len(config.n_obstacles)]
            if n not in envs:
                envs[n] = env_factory(n)
                policies[n] = policy_factory(envs[n], first_seed)
            args = (envs[n], policies[n], k, first_seed + k, n)
            if config.video is not None and k < config.video_episodes:
                records.append(run_filmed_episode(*args, config))
            else:
                records.append(run_episode(*args))
            for q in getattr(policies[n], "queries", ()):
                queries.append({"episode": k, "seed": first_seed + k, **q.as_dict()})
    finally:
        for env in envs.values():
            env.close()
    rows = [dataclasses.asdict(r) for r in records]
    return {
        "config": _config_dict(config),
        "env_id": env_id,
        "policy": config.policy,
        **training_settings(config),
        **outcome_rates(rows),
        "mean_steps": float(np.mean([r.steps for r in records])),
        "mean_return": float(np.mean([r.episode_return for r in records])),
        "mean_path_length_m": float(np.mean([r.path_length_m for r in records])),
        "mean_episode_wall_s": float(np.mean([r.wall_s for r in records])),
        "mean_min_distance_m": float(np.mean([r.min_distance_m for r in records])),
        "failures": dict(Counter(_failure_kind(r.failure) for r in records if r.failure)),
        "records": rows,
        "videos": [r.video for r in records if r.video],
        **({"planning": planning_summary(queries), "queries": queries} if queries else {}),
    }


def planning_summary(queries: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-query statistics of a planner policy: how many queries were solved, median and
    90th percentile of the planning and whole-query times (ms), mean path lengths, the least
    transit clearance."""
    solved = [q for q in queries if q["solved"]]
    plan_ms = np.array([q["planning_time_s"] for q in queries]) * 1000.0
    query_ms = np.array([q["query_time_s"] for q in queries]) * 1000.0

    def mean(key: str) -> float:
        return float(np.mean([q[key] for q in solved])) if solved else math.nan

    return {
        "queries": len(queries),
        "solved": len(solved),
        "median_planning_ms": float(np.median(plan_ms)),
        "p90_planning_ms": float(np.percentile(plan_ms, 90)),
        "median_query_ms": float(np.median(query_ms)),
        "mean_joint_length_rad": mean("joint_length_rad"),
        "mean_tcp_length_m": mean("tcp_length_m"),
        "min_clearance_m": min((q["clearance_m"] for q in solved), default=math.nan),
    }


def training_settings(config: EvalConfig) -> dict[str, Any]:
    """How a trained policy was trained (result keys learning_aids, finisher, trained; none
    for a built-in policy), so that its result never reads as pure RL when it is not."""
    from cfrs.saved_runs.models import trained_config

    if is_chain(config.policy):
        runs = config.policy.removeprefix(CHAIN_PREFIX).split(",")
    elif is_trained(config.policy):
        runs = [config.policy]
    else:
        return {}
    from cfrs.saved_runs.distill_config import is_distill_run

    trained = []
    for run in runs:
        if is_distill_run(run):
            from cfrs.distillation.distill import trained_record

            trained.append(trained_record(run))
            continue
        c = trained_config(run)
        trained.append(
            {
                "run": run,
                "env_id": c.env_id,
                "algorithm": c.algorithm,
                "reward": c.reward,
                "obs_mode": c.obs_mode,
                "finisher": c.finisher,
                "learning_aids": learning_aids(c),
            }
        )
    finishers = {t["finisher"] for t in trained}
    return {
        "learning_aids": sorted({aid for t in trained for aid in t["learning_aids"]}),
        "finisher": finishers.pop() if len(finishers) == 1 else sorted(finishers),
        "trained": trained,
    }


RUN_DECIDES = ("env", "reward", "obs_mode", "phase_goals")
"""EvalConfig fields a trained run or chain takes from its own config.toml (its env is
rebuilt as trained): null in the result's config block, whose `trained` block has the run's."""


def _config_dict(config: EvalConfig) -> dict[str, Any]:
    """The eval settings as JSON values; those a trained policy ignores are null."""
    ignored = RUN_DECIDES if is_trained(config.policy) or is_chain(config.policy) else ()
    out = {}
    for f in dataclasses.fields(config):
        if f.name in ignored:
            out[f.name] = None
            continue
        value = getattr(config, f.name)
        out[f.name] = (
            str(value)
            if isinstance(value, Path)
            else list(value)
            if isinstance(value, tuple)
            else value
        )
    return out


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _default_json(config: EvalConfig) -> Path:
    stamp, seed = time.strftime("%Y%m%d-%H%M%S"), first_layout_seed(config)
    if is_trained(config.policy):  # beside the run it evaluates
        run = Path(config.policy)
        return (run if run.is_dir() else run.parent) / f"eval_cli__{seed}__{stamp}.json"
    if is_chain(config.policy):
        return Path("runs/eval") / f"full__chain__{seed}__{stamp}.json"
    segment = env_segments()[resolve_env_id(config.env)]
    return Path("runs/eval") / f"{segment}__{config.policy}__{seed}__{stamp}.json"


def records_csv(records: list[dict[str, Any]]) -> str:
    """The per-episode records as CSV text (header = `EpisodeRecord` fields)."""
    buffer = io.StringIO()
    fields = [f.name for f in dataclasses.fields(EpisodeRecord)]
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(records)
    return buffer.getvalue()


def summary_line(result: dict[str, Any]) -> str:
    """A short human-readable summary of a result."""
    s_lo, s_hi = result["success_ci95"]
    c_lo, c_hi = result["collision_ci95"]
    n = result["episodes"]
    return (
        f"{result['env_id']} {result['policy']}: success {result['successes']}/{n} = "
        f"{result['success_rate']:.3f} [{s_lo:.3f}, {s_hi:.3f}], collision "
        f"{result['collisions']}/{n} = {result['collision_rate']:.3f} [{c_lo:.3f}, {c_hi:.3f}]; "
        f"mean {result['mean_steps']:.1f} steps, {result['mean_path_length_m']:.2f} m, "
        f"{result['mean_episode_wall_s']:.2f} s/episode"
    )


def main(config: EvalConfig) -> int:
    """`cfrs eval`: evaluate, write the JSON (and CSV), print a summary. Returns 0."""
    result = evaluate(config)
    path = config.json if config.json is not None else _default_json(config)
    atomic_write_text(path, json.dumps(_finite(result), indent=2, allow_nan=False) + "\n")
    if config.csv is not None:
        atomic_write_text(config.csv, records_csv(result["records"]))
    print(summary_line(result))
    failures = result["failures"]
    if failures:
        print("failures: " + ", ".join(f"{k} {v}" for k, v in sorted(failures.items())))
    print(f"wrote {path}" + (f" and {config.csv}" if config.csv is not None else ""))
    if "planning" in result:
        p = result["planning"]
        print(
            f"planning: {p['solved']}/{p['queries']} queries solved, median "
            f"{p['median_planning_ms']:.1f} ms (90 % {p['p90_planning_ms']:.1f} ms; whole query "
            f"{p['median_query_ms']:.1f} ms), TCP path {p['mean_tcp_length_m']:.2f} m, "
            f"least clearance {p['min_clearance_m'] * 1000:.1f} mm"
        )
    if result["videos"]:
        print(f"wrote {len(result['videos'])} videos to {config.video}")
    return 0
