"""`DistillConfig`, the config of a `cfrs distill` run, and what follows from it alone.

Its own module (as `train_config`) so that the CLI's ``--help`` and `cfrs eval` can read a
distill run's config without importing torch or the DAgger loop.

The student's env is the teacher's env with image observations: every env setting of the
teacher run (action mode and its frames, phase goals and route, reward, obstacle count, step
limit) is taken from the teacher's config.toml (`teacher_env_config`), so the two read the
same state in the same frame; a setting given here that differs from the teacher's is refused
by name. A teacher trained on the whole obstacle set (``obstacles = "all"``) still reads it,
privileged, while the student sees the obstacles only in its images. The scripted route
teacher ("route") has no run: its env is built from the fields here, with phase goals and a
TCP action mode.

Seeds: the layout of DAgger episode k (counted over the run) comes from ``(seed, k)``
(`layout_seed`, below 10 000 000); periodic evaluations use 20 000 000 + k and the final
evaluation 10 000 000 + k, as `cfrs train` does, so no evaluation layout is trained on.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cfrs.configuration import ConfigError, non_finite_fields
from cfrs.saved_runs.train_config import (
    EVAL_SEED_BASE,
    TrainConfig,
    apply_resume_changes,
    read_run_config,
)
from cfrs.saved_runs.train_config import learning_aids as train_learning_aids

ROUTE_TEACHER = "route"
"""`DistillConfig.teacher` naming the scripted route follower (`cfrs.envs.scripted`)."""
ENV_SETTINGS = ("reward", "action_mode", "phase_goals", "n_obstacles", "max_episode_steps")
"""The student-env fields that come from the teacher run and must agree with it."""
TCP_MODES = ("tcp", "tcp_task", "tcp_leg")
"""The action modes the route teacher can command (a TCP step towards its phase goal)."""


@dataclass(frozen=True)
class DistillConfig:
    """Distil a privileged state teacher into an RGB-D student by DAgger (issue 13)."""

    env_id: str = "cfrs/TextileReach-v0"
    """Gymnasium id: cfrs/TextileReach-v0, cfrs/TextileTransfer-v0, cfrs/TextileReturn-v0 or
    cfrs/TextileFull-v0. With a teacher run it must be the run's."""
    teacher: str = ROUTE_TEACHER
    """The folder of a `cfrs train` run on state observations (its model.zip, else its newest
    checkpoint, acts on the env's state vector), or route: the scripted follower of the
    phase-goal route (needs phase_goals and a TCP action mode)."""
    reward: Literal["urs", "ufrs", "cfrs"] | None = None
    """Reward of the student's env (reported in the episode records, not learned from);
    unset: the teacher run's (route: cfrs)."""
    action_mode: Literal["joint", "tcp", "tcp_task", "tcp_leg"] | None = None
    """Action space, shared by teacher and student; unset: the teacher run's (route:
    tcp_task). The teacher's leg_frame_stages and align_step_scale come with its run."""
    phase_goals: bool | None = None
    """Phase-goal routes in the env (the route the student's route input points along);
    unset: the teacher run's (route: true, which it needs)."""
    n_obstacles: int | None = None
    """Boxes on the table; unset: the teacher run's (route: 3)."""
    max_episode_steps: int | None = None
    """Time limit per episode; unset: the teacher run's (route: the registry's 2000)."""
    image_size: int = 64
    """Camera width = height of the student's three RGB-D cameras (pixels)."""
    renderer: Literal["egl", "raycast"] = "egl"
    """egl (RGB + depth, OpenGL) or raycast (depth only, no OpenGL)."""
    depth_noise: bool = False
    """Domain randomisation: Kinect-like depth noise and missing pixels
    (`cfrs.envs.cameras.kinect_depth`) on the DAgger episodes' images. The evaluations (the
    periodic ones and eval.json) see the nominal cameras, so they compare with a student
    distilled without it; `cfrs eval --depth-noise` measures the robustness."""
    camera_jitter: tuple[float, float] = (0.0, 0.0)
    """Domain randomisation (m, deg): every DAgger episode moves each camera up to that far
    along each world axis and turns it up to that much about its own axes (as `cfrs eval
    --camera-jitter`); the evaluations see the nominal cameras."""
    lighting: float = 0.0
    """Domain randomisation: strength (0-0.9) of a lighting change drawn at every DAgger
    episode (`cfrs.envs.lighting`, as `cfrs eval --lighting`); the evaluations see the
    nominal lights."""
    iterations: int = 10
    """DAgger iterations: each collects episodes_per_iteration episodes, labels every state
    with the teacher's action, aggregates them and retrains the student on the whole buffer."""
    episodes_per_iteration: int = 10
    """Episodes collected per iteration."""
    beta: float = 1.0
    """Probability, per step, of executing the teacher's action instead of the student's
    in iteration 0 (1: the first iteration is behaviour cloning of the teacher's own
    trajectories)."""
    beta_decay: float = 0.5
    """Iteration i executes the teacher with probability beta * beta_decay ** i (Ross et al.
    2011's p ** i; 0: the student alone after iteration 0)."""
    epochs: int = 5
    """Passes over the aggregated buffer per iteration."""
    batch_size: int = 64
    """Mini-batch size of the regression."""
    learning_rate: float = 0.0003
    """Adam learning rate of the student."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layers of the student's MLP head (after the RGB-D extractor)."""
    features_dim: int = 256
    """Output size of the RGB-D feature extractor (`cfrs.agents.extractors.RGBDExtractor`)."""
    route_vector: bool = True
    """Whether the student reads the vector to its active phase goal (`route` input). The
    goals are planned from the cell's true geometry, so with the vector a student can follow
    its route without using its cameras; false: it reads only its phase and the fraction of
    its route done, and must find the goal in its images (run name: _novec)."""
    obstacle_aux_weight: float = 0.0
    """Weight of an auxiliary loss in the regression: a second head on the student's image
    features predicts the obstacles near the TCP, as the simulator knows them (d_min,
    nearest_dir and the three nearest obstacles' centre - TCP, half extents and yaw; the
    state's fields), so the encoder must find the stacks in the images. The head never drives
    the action and the student never reads the obstacles; a privileged training signal like
    the teacher's labels (learning aid obstacle_aux, run name _oaux). 0: none."""
    obstacle_to_action: bool = False
    """The action head also reads the obstacle head's own estimate of d_min and nearest_dir
    (detached: the estimate learns from the obstacle loss only), the teacher's localized
    inputs predicted from the images, so the action can lean on what the encoder finds of
    the stacks (needs obstacle_aux_weight > 0; run name _o2a). Still no obstacle pose in
    the observation: the estimate is a function of the student's own inputs."""
    look_weight: float = 0.0
    """Weight of the states where looking matters: each labelled state counts 1 +
    look_weight * |a(s) - a(s')| in the regression, a(s) the teacher's action and a(s') its
    action in the same state with the movable boxes off the table
    (`TextileCellEnv.state_without_obstacles`): the part of the label only the boxes
    explain, which an action loss over mostly free-space states lets a student fit by
    joints and route alone (session 32's seeds 0 and 2). A privileged training signal
    (learning aid look_weighted, run name _look); needs a teacher run. 0: every state
    counts 1."""
    counterfactual_boxes: int = 0
    """Extra labelled samples per visited state, each the same state with a random half of
    its boxes taken off the table (each kept with probability 1/2, at least one removed;
    `TextileCellEnv.obstacles_replaced`): the same joints, stage and route, the images of
    the sparser clutter, the teacher's label in it. Only the images tell such samples
    apart, so a detour carried by the joints and route cannot fit them all. Privileged
    (the simulator moves the boxes; learning aid counterfactual_boxes, run name _cf); never
    executed. 0: none."""
    buffer_size: int | None = None
    """Capacity of the aggregated buffer (samples; the oldest are dropped when full); unset:
    what buffer_ram_fraction of the available RAM holds, at most 1 000 000."""
    buffer_ram_fraction: float = 0.5
    """Largest fraction of the available RAM an automatic buffer may take."""
    eval_every: int = 2
    """Iterations between evaluations of the student alone on validation seeds (0: none)."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation."""
    final_eval_episodes: int = 100
    """Episodes of the final evaluation on held-out layouts, written to eval.json (0: skip)."""
    checkpoint_every: int = 1
    """Iterations between checkpoints (0: none; the last iteration always writes one); the
    last two are kept."""
    seed: int = 1
    """Seed of the student's weights, the layouts and the beta draws (0 <= seed < 9 999 000)."""
    device: str = "auto"
    """Torch device of the student: auto (CUDA where present), cpu, cuda, ..."""
    torch_threads: int = 1
    """Torch CPU threads (0: torch's default)."""
    tensorboard: bool = True
    """Write TensorBoard scalars into the run folder."""
    out: Path = Path("runs/distill")
    """Folder that receives the run folder."""
    exp_name: str | None = None
    """Experiment name of the run folder; unset: distill_<teacher> (the route, or the teacher
    run's experiment name)."""
    resume: Path | None = None
    """Distill run folder to continue from its last checkpoint (its config.toml is used; of
    the other fields only those in RESUME_CHANGES may change)."""

    def __post_init__(self) -> None:
        from cfrs.envs import ENV_IDS
        from cfrs.envs.arguments import check_camera_jitter, check_lighting

        def need(name: str, ok: bool, expected: str) -> None:
            if not ok:
                raise ConfigError(f"{name}: must be {expected}, got {getattr(self, name)!r}")

        for name, choices in (
            ("reward", ("urs", "ufrs", "cfrs", None)),
            ("action_mode", ("joint", "tcp", "tcp_task", "tcp_leg", None)),
            ("renderer", ("egl", "raycast")),
        ):
            if getattr(self, name) not in choices:
                shown = ", ".join(str(c) for c in choices if c is not None)
                raise ConfigError(f"{name}: {getattr(self, name)!r} is not one of {shown}")
        if self.env_id not in ENV_IDS:
            raise ConfigError(f"env_id: unknown env {self.env_id!r}; one of {', '.join(ENV_IDS)}")
        for name in non_finite_fields(self):
            need(name, False, "a finite number")
        need("teacher", bool(self.teacher), "route or a cfrs train run folder")
        need(
            "n_obstacles",
            self.n_obstacles is None or 0 <= self.n_obstacles <= 10,
            "in 0..10 or unset",
        )
        need(
            "max_episode_steps",
            self.max_episode_steps is None or self.max_episode_steps >= 1,
            ">= 1 or unset",
        )
        need("image_size", 8 <= self.image_size <= 4096, "in 8..4096")
        try:  # their messages name the field
            check_camera_jitter(self.camera_jitter, "rgbd")
            check_lighting(self.lighting, "rgbd", self.renderer)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        need("iterations", self.iterations >= 1, ">= 1")
        need("episodes_per_iteration", self.episodes_per_iteration >= 1, ">= 1")
        need("beta", 0.0 <= self.beta <= 1.0, "in [0, 1]")
        need("beta_decay", 0.0 <= self.beta_decay <= 1.0, "in [0, 1]")
        need("epochs", self.epochs >= 1, ">= 1")
        need("batch_size", self.batch_size >= 1, ">= 1")
        need("learning_rate", self.learning_rate > 0, "> 0")
        need("net_arch", len(self.net_arch) > 0 and min(self.net_arch) >= 1, "positive sizes")
        need("features_dim", self.features_dim >= 1, ">= 1")
        need("obstacle_aux_weight", self.obstacle_aux_weight >= 0, ">= 0")
        if self.obstacle_to_action and self.obstacle_aux_weight <= 0:
            raise ConfigError(
                "obstacle_to_action: reads the obstacle head's estimate: needs "
                f"obstacle_aux_weight > 0, got {self.obstacle_aux_weight!r}"
            )
        need("look_weight", self.look_weight >= 0, ">= 0")
        if self.look_weight > 0 and self.teacher == ROUTE_TEACHER:
            raise ConfigError(
                "look_weight: weighs the teacher's action against its action without the "
                "boxes, which the route teacher (it reads no obstacle) does not have: name a "
                "teacher run"
            )
        need("counterfactual_boxes", 0 <= self.counterfactual_boxes <= 8, "in 0..8")
        need("buffer_size", self.buffer_size is None or self.buffer_size >= 1, ">= 1 or unset")
        need("buffer_ram_fraction", 0 < self.buffer_ram_fraction <= 1, "in (0, 1]")
        need("eval_every", self.eval_every >= 0, ">= 0")
        need("eval_episodes", self.eval_episodes >= 0, ">= 0")
        need("final_eval_episodes", self.final_eval_episodes >= 0, ">= 0")
        need("checkpoint_every", self.checkpoint_every >= 0, ">= 0")
        need("seed", 0 <= self.seed < EVAL_SEED_BASE - 1000, "in [0, 9 999 000)")
        need("torch_threads", self.torch_threads >= 0, ">= 0")
        if self.teacher == ROUTE_TEACHER:
            if self.phase_goals is False:
                raise ConfigError(
                    "phase_goals: the route teacher follows the phase-goal route, so it "
                    "cannot be false"
                )
            if self.action_mode is not None and self.action_mode not in TCP_MODES:
                raise ConfigError(
                    f"action_mode: the route teacher commands TCP steps ({', '.join(TCP_MODES)}"
                    f"), not {self.action_mode!r}"
                )
        if self.exp_name is not None and (
            not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", self.exp_name) or "__" in self.exp_name
        ):
            raise ConfigError(
                f"exp_name: {self.exp_name!r} must be letters, digits and _ . + - without '__'"
            )


# ---- the teacher and the student's env -----------------------------------------------------


def teacher_env_config(config: DistillConfig) -> TrainConfig:
    """The state-observation `TrainConfig` of the teacher's env: the teacher run's own
    config.toml (checked: state observations, no finisher, the same env id, and every
    setting of `ENV_SETTINGS` given in `config` equal to the run's), or for the route
    teacher one built from `config`'s fields. `config`'s obstacle count and step limit,
    where given, are the ones used."""
    if config.teacher == ROUTE_TEACHER:
        return TrainConfig(
            env_id=config.env_id,
            reward=config.reward or "cfrs",
            action_mode=config.action_mode or "tcp_task",
            phase_goals=True,
            n_obstacles=3 if config.n_obstacles is None else config.n_obstacles,
            max_episode_steps=config.max_episode_steps,
        )
    run = Path(config.teacher)
    if not (run / "config.toml").is_file():
        raise ConfigError(
            f"teacher: {config.teacher!r} is neither {ROUTE_TEACHER!r} nor a cfrs train run "
            "folder (no config.toml)"
        )
    if is_distill_run(run):
        raise ConfigError(f"teacher: {run} is a distill run; the teacher must act on the state")
    taught = read_run_config(run)
    if taught.obs_mode != "state":
        raise ConfigError(
            f"teacher: {run} was trained on {taught.obs_mode!r} observations; a teacher reads "
            "the privileged state (obs_mode 'state')"
        )
    if taught.finisher != "none":
        raise ConfigError(
            f"teacher: {run} hands over to the {taught.finisher!r} finisher near the goal; "
            "distil a run without one"
        )
    if taught.env_id != config.env_id:
        raise ConfigError(
            f"env_id: {config.env_id!r}, but the teacher {run.name} was trained on "
            f"{taught.env_id!r}"
        )
    for name in ENV_SETTINGS:
        given, own = getattr(config, name), getattr(taught, name)
        if name == "max_episode_steps" and own is None:  # the registry's limit
            import gymnasium as gym

            import cfrs.envs  # noqa: F401  (registers the ids)

            own = gym.spec(taught.env_id).max_episode_steps
        if given is not None and given != own:
            raise ConfigError(
                f"{name}: {given!r}, but the teacher {run.name} was trained with {own!r}; the "
                "student's env must be the teacher's (leave it unset to take the teacher's)"
            )
    return taught


def student_env_kwargs(config: DistillConfig, teacher: TrainConfig) -> dict[str, Any]:
    """``gym.make`` keyword arguments of the student's env: the teacher's env
    (`train_envs.env_kwargs`: frames, route, reward, step limit) with the rgbd cameras, and
    the localized obstacle view whatever the teacher's (an image observation holds no
    obstacle pose; a teacher on the whole set reads it through `state_observation`)."""
    from cfrs.saved_runs.envs import env_kwargs

    return {
        **env_kwargs(teacher),
        "obstacles": "nearest",
        "obs_mode": "rgbd",
        "camera_width": config.image_size,
        "camera_height": config.image_size,
        "renderer": config.renderer,
    }


def fine_tune_fit(config: DistillConfig, phase_goals: bool) -> dict[str, Any]:
    """The `TrainConfig` settings an RL run started from this student (``init_student``)
    must have for the student's networks to fit its learner: image size, widths and the
    route input (none without phase goals, there being no route to read)."""
    route = ("vector" if config.route_vector else "phase") if phase_goals else "none"
    return {
        "image_size": config.image_size,
        "features_dim": config.features_dim,
        "net_arch": tuple(config.net_arch),
        "route_features": route,
    }


def randomized_sensors(config: DistillConfig) -> dict[str, Any]:
    """The env keyword arguments of `config`'s domain randomisation (empty: none), added to
    `student_env_kwargs` for the DAgger episodes only."""
    from cfrs.envs.arguments import sensor_kwargs

    return sensor_kwargs(config.depth_noise, config.camera_jitter, config.lighting)


def teacher_name(config: DistillConfig) -> str:
    """route, or the teacher run's experiment name (its folder's second part)."""
    if config.teacher == ROUTE_TEACHER:
        return ROUTE_TEACHER
    parts = Path(config.teacher).resolve().name.split("__")
    return parts[1] if len(parts) >= 2 else parts[0]


def training_signal_aids(config: DistillConfig) -> list[str]:
    """The aids of the distillation itself beyond its teacher: obstacle_aux where the
    student's obstacle head learns from the privileged state, look_weighted where the
    privileged state weighs the labels, counterfactual_boxes where the simulator moves the
    boxes for extra labels."""
    aids = ["obstacle_aux"] if config.obstacle_aux_weight > 0 else []
    aids += ["look_weighted"] if config.look_weight > 0 else []
    return aids + (["counterfactual_boxes"] if config.counterfactual_boxes else [])


def learning_aids(config: DistillConfig, teacher: TrainConfig) -> list[str]:
    """The run's learning aids: "distilled", the teacher, and the teacher run's own aids,
    so that a student is never reported as pure RL."""
    aids = ["distilled", f"teacher_{teacher_name(config)}", *training_signal_aids(config)]
    if config.teacher != ROUTE_TEACHER:
        aids += train_learning_aids(teacher)
    return aids


def resolve(config: DistillConfig, teacher: TrainConfig) -> DistillConfig:
    """`config` with the teacher's env settings, the experiment name and the step limit
    filled in (the buffer size is resolved where the student's space is known)."""
    import gymnasium as gym

    import cfrs.envs  # noqa: F401  (registers the ids)

    steps = teacher.max_episode_steps or gym.spec(config.env_id).max_episode_steps
    return dataclasses.replace(
        config,
        reward=teacher.reward,
        action_mode=teacher.action_mode,
        phase_goals=teacher.phase_goals,
        n_obstacles=teacher.n_obstacles,
        max_episode_steps=steps,
        exp_name=config.exp_name
        or f"distill_{teacher_name(config)}{'' if config.route_vector else '_novec'}"
        f"{'_dr' if randomized_sensors(config) else ''}"
        f"{'_oaux' if config.obstacle_aux_weight > 0 else ''}"
        f"{'_o2a' if config.obstacle_to_action else ''}"
        f"{'_look' if config.look_weight > 0 else ''}"
        f"{'_cf' if config.counterfactual_boxes else ''}",
    )


def beta_at(config: DistillConfig, iteration: int) -> float:
    """Probability of executing the teacher's action in `iteration` (0-based)."""
    return float(config.beta * config.beta_decay**iteration)


def layout_seed(seed: int, episode: int) -> int:
    """The reset seed of DAgger episode `episode` of a run of `seed`: drawn from the two by
    NumPy's SeedSequence, below the evaluation seeds (10 000 000)."""
    state = np.random.SeedSequence([seed, episode]).generate_state(1, np.uint64)[0]
    return int(state % EVAL_SEED_BASE)


# ---- run folders ----------------------------------------------------------------------------


def is_distill_run(path: str | Path) -> bool:
    """Whether `path` is a distill run folder (its config.toml is a `DistillConfig`) or a
    student file inside one."""
    toml = run_folder_of(path) / "config.toml"
    if not toml.is_file():
        return False
    with toml.open(encoding="utf-8") as fh:
        return fh.readline().strip() == f"# {DistillConfig.__name__}"


def run_folder_of(path: str | Path) -> Path:
    """The distill run folder of a run folder or a student file inside it."""
    path = Path(path)
    if path.is_dir():
        return path
    return path.parent.parent if path.parent.name == "checkpoints" else path.parent


def read_distill_config(run_dir: str | Path) -> DistillConfig:
    """The DistillConfig stored in a distill run folder's config.toml."""
    return read_run_config(run_dir, DistillConfig)


RESUME_CHANGES = (
    "iterations",
    "checkpoint_every",
    "final_eval_episodes",
    "device",
    "torch_threads",
    "tensorboard",
)
"""Fields a ``--resume`` may change: the length of the run, its checkpoints, the final report
and where it computes; every other field shapes what is learned and stays the run's."""


def resume_config(run_dir: str | Path, changes: dict[str, Any] | None = None) -> DistillConfig:
    """The run's stored config with `changes` applied where `RESUME_CHANGES` allows; any other
    change is refused by name."""
    stored = read_distill_config(run_dir)
    return apply_resume_changes(stored, dict(changes or {}), RESUME_CHANGES, run_dir)
