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

and optionally a CSV with one row per `EpisodeRecord`. Policies come from the registry of
policy kinds (`cfrs.policies`): the eval hands every kind the same `PolicySettings` and runs
the `PolicySetup` it returns, so nothing here depends on how a kind is built.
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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError
from cfrs.evaluation.episodes import (
    EpisodeRecord,
    failure_kind,
    run_episode,
    run_filmed_episode,
)
from cfrs.evaluation.stats import outcome_rates
from cfrs.policies import (
    POLICIES,
    Policy,
    PolicySettings,
    PolicySetup,
    is_chain,
    is_trained,
    kind_of,
    policy_setup,
)
from cfrs.saved_runs.envs import env_segments, in_cell, resolve_env_id
from cfrs.saved_runs.train_config import EVAL_SEED_BASE
from cfrs.viz.render import CameraChoice

__all__ = [
    "EpisodeRecord",
    "EvalConfig",
    "evaluate",
    "factories",
    "main",
    "make_env",
    "policy_settings",
    "setup",
]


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
    blank_cameras: bool = False
    """Every pixel of every camera zero (depth and RGB; nothing is rendered), the joints,
    stage and route unchanged, for trained runs and students too: does a policy on rgbd
    observations look? One that succeeds as often blanked does not need its cameras."""
    lighting: float = 0.0
    """Strength (0-0.9) of a lighting change drawn at every reset: each light's brightness
    scaled by up to that fraction, its colour tinted by up to a third of it, and the
    directional lights turned about the vertical by up to 90 deg times it
    (`cfrs.envs.lighting`), for trained runs and students too: a robustness test of policies
    on RGB images (depth and layouts unchanged)."""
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
    torch_threads: int = 1
    """Torch CPU threads of a trained run's or student's networks (0: torch's default, one per
    core). Their networks are small: on a 2-core machine with a training beside it, torch's
    default made a student's episode 3x slower than one thread (benchmarks/RESULTS.md)."""


# ---- envs -----------------------------------------------------------------------------------


def eval_cell(config: EvalConfig) -> str | None:
    """The cell the eval asks for: the scene's, else --cell (None: the env's own)."""
    if config.scene is not None:
        from cfrs.envs.scene_file import load_scene

        return load_scene(config.scene, check_path=False).spec.name
    return config.cell


def with_sensor_changes(kwargs: dict[str, Any], config: EvalConfig) -> dict[str, Any]:
    """`kwargs` of an env with the eval's changes to it: the cell and the scene, and the
    camera perturbations (depth_noise, camera_jitter, blank_cameras, lighting); a ConfigError when
    those are asked of a policy that does not read the cameras."""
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
    from cfrs.envs.arguments import sensor_kwargs

    sensors = sensor_kwargs(
        config.depth_noise, config.camera_jitter, config.lighting, config.blank_cameras
    )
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
    if kind_of(config.policy) is None:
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
    threads = config.torch_threads
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ConfigError(f"torch_threads must be a non-negative integer, got {threads!r}")
    if config.video_format not in ("mp4", "gif"):
        raise ConfigError(f"video_format must be mp4 or gif, got {config.video_format!r}")
    if config.video_camera not in get_args(CameraChoice):
        cameras = ", ".join(get_args(CameraChoice))
        raise ConfigError(f"video_camera must be one of {cameras}, got {config.video_camera!r}")
    if config.video is not None and Path(config.video).exists() and not Path(config.video).is_dir():
        raise ConfigError(f"video must be a folder, but {config.video} is a file")
    from cfrs.envs.cell_env import check_camera_jitter, check_lighting

    try:
        check_camera_jitter(config.camera_jitter, "rgbd")
        check_lighting(config.lighting, "rgbd")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    kind_of(config.policy).check(config.policy, policy_settings(config))


TRAINED_SEED_BASE = EVAL_SEED_BASE
"""Default first evaluation seed of a trained run: layouts training never drew (the seeds of
its final evaluation)."""


def policy_settings(config: EvalConfig) -> PolicySettings:
    """What the eval asks of its policy, whatever the policy's kind (`cfrs.policies`)."""
    return PolicySettings(
        env_id=in_cell(resolve_env_id(config.env), eval_cell(config)),
        make_env=lambda n: make_env(config, n),
        cell=eval_cell(config),
        change_env=lambda kwargs: with_sensor_changes(kwargs, config),
        max_steps=config.max_steps,
        planner=config.planner,
        planning_time=config.planning_time,
    )


def setup(config: EvalConfig) -> PolicySetup:
    """The env and policy of ``config``'s policy, whatever its kind; a trained kind's networks
    on ``config.torch_threads`` threads (torch's setting is the process's)."""
    if config.torch_threads > 0 and _runs_own_env(config):
        import torch as th

        th.set_num_threads(config.torch_threads)
    return policy_setup(config.policy, policy_settings(config))


def factories(config: EvalConfig):
    """(env factory ``n_obstacles -> env``, policy factory ``(env, seed) -> Policy``, env id)
    of ``config``'s policy (`setup` as a tuple)."""
    found = setup(config)
    return found.make_env, found.make_policy, found.env_id


def _runs_own_env(config: EvalConfig) -> bool:
    """Whether the policy is of a trained kind: it runs in its runs' own env."""
    kind = kind_of(config.policy)
    return kind is not None and kind.trained


def first_layout_seed(config: EvalConfig) -> int:
    """The first layout's seed: `config.seed`, else the held-out base for trained runs and
    chains (never drawn in training) and 0 for the built-in policies."""
    if config.seed is not None:
        return config.seed
    return TRAINED_SEED_BASE if _runs_own_env(config) else 0


def evaluate(config: EvalConfig) -> dict[str, Any]:
    """Run the episodes of ``config``; the result dict (module docstring) without writing."""
    _validate(config)
    found = setup(config)
    env_factory, policy_factory, env_id = found.make_env, found.make_policy, found.env_id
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
        **training_settings(found.trained),
        **outcome_rates(rows),
        "mean_steps": float(np.mean([r.steps for r in records])),
        "mean_return": float(np.mean([r.episode_return for r in records])),
        "mean_path_length_m": float(np.mean([r.path_length_m for r in records])),
        "mean_episode_wall_s": float(np.mean([r.wall_s for r in records])),
        "mean_min_distance_m": float(np.mean([r.min_distance_m for r in records])),
        "failures": dict(Counter(failure_kind(r.failure) for r in records if r.failure)),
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


def training_settings(trained: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How a trained policy was trained (result keys learning_aids, finisher, trained; none
    for a built-in policy), so that its result never reads as pure RL when it is not.
    ``trained``: the records of its runs (`PolicySetup.trained`), read when they were loaded."""
    if not trained:
        return {}
    finishers = {t["finisher"] for t in trained}
    return {
        "learning_aids": sorted({aid for t in trained for aid in t["learning_aids"]}),
        "finisher": finishers.pop() if len(finishers) == 1 else sorted(finishers),
        "trained": list(trained),
    }


RUN_DECIDES = ("env", "reward", "obs_mode", "phase_goals")
"""EvalConfig fields a trained run or chain takes from its own config.toml (its env is
rebuilt as trained): null in the result's config block, whose `trained` block has the run's."""


def _config_dict(config: EvalConfig) -> dict[str, Any]:
    """The eval settings as JSON values; those a trained policy ignores are null."""
    ignored = RUN_DECIDES if _runs_own_env(config) else ()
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
