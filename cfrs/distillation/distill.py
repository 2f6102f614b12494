"""`cfrs distill`: a privileged state teacher distilled into an RGB-D student by DAgger.

Why. An RL agent learns from images slowly: every update pushes three cameras through four
CNNs, and the reward says little about what to do. A teacher that reads the privileged
state (a `cfrs train` run on the 63-dim state vector, or the scripted route follower)
already solves the task; what the images must learn is only to act as it does. Regressing
the student on the teacher's actions is supervised learning, so each image sample is used
for many cheap updates, and no critic is needed.

Why DAgger and not plain cloning. A student cloned on the teacher's trajectories alone
meets, as soon as it errs, states the teacher never visited, where it has no labels and
errs more (Ross et al. 2011). DAgger rolls out the student, asks the teacher what it would
have done in each state the student reached, and aggregates those labels with all earlier
ones. Iteration i executes, at each step, the teacher's action with probability
``beta * beta_decay ** i`` and the student's otherwise (`DistillConfig.beta`); with beta = 1
iteration 0 is behaviour cloning of the teacher's own trajectories. Every visited state is
labelled with the teacher's action, whoever acted.

Students that do not look. In the cluttered cell a student can meet the action loss on
most states by its joints and route alone (a detour of its own that passes many layouts),
so the images matter only where the boxes change the label. Two privileged reshapings of
the data aim there: `look_weight` weighs each label by how far the teacher's action moves
with the boxes off the table (`TextileCellEnv.state_without_obstacles`), and
`counterfactual_boxes` labels each visited state again with a random half of its boxes off
(`counterfactual_samples`): the same joints and route with other images and another label,
which nothing but the images can tell apart.

One env state, two observations: the env runs with ``obs_mode="rgbd"``, and the student
sees only that observation's images, joints, stage and its own route (`cfrs.agents.student`,
`STUDENT_KEYS`); the teacher reads the state vector of the same state
(`TextileCellEnv.state_observation`), in the teacher's own env config, so frames
(``tcp_leg``, ``leg_frame_stages``) agree. Teacher and student share the action space.

Each iteration: collect `episodes_per_iteration` episodes, write them to
``dataset/iter_<i>.npz`` (atomic; each sample is written once), add them to the
buffer (sized by RAM as the replay buffer is: `buffer_capacity`; the oldest samples go first
when it is full), retrain the student for `epochs` passes of MSE on the whole buffer, log a
metrics.jsonl record, evaluate the student alone every `eval_every` iterations on validation
seeds, and checkpoint (weights, Adam state, iterations done). Layout seeds, beta draws and
mini-batch orders are functions of (seed, iteration), so a resume after a SIGKILL repeats
exactly what the killed run would have done: the newest readable checkpoint is restored, the
dataset chunks and log records after it are dropped, the buffer is refilled from the chunks.

The run folder is `cfrs train`'s: ``runs/distill/ENV__distill_<teacher>__SEED__TIME/`` with
config.toml, metrics.jsonl, eval_history.jsonl, TensorBoard scalars, checkpoints/,
dataset/, student.npz (the final student; `cfrs eval --policy RUN` loads it) and eval.json
(final evaluation on held-out seeds 10 000 000 + k). Its `learning_aids` are "distilled",
the teacher and the teacher's own aids: a student is never reported as pure RL.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from cfrs.atomic import atomic_write_text
from cfrs.configuration import ConfigError, to_toml
from cfrs.evaluation.stats import rates_line, summarise
from cfrs.saved_runs.distill_config import (
    ROUTE_TEACHER,
    DistillConfig,
    beta_at,
    layout_seed,
    learning_aids,
    randomized_sensors,
    read_distill_config,
    resolve,
    resume_config,
    run_folder_of,
    student_env_kwargs,
    teacher_env_config,
)
from cfrs.saved_runs.folder import (
    KEEP_CHECKPOINTS,
    list_checkpoints,
    new_run_dir,
    read_jsonl,
    read_or_set_aside,
    truncate_jsonl,
)
from cfrs.saved_runs.students import (
    ACTION_DIM,
    CHECKPOINT_PREFIX,
    OBSTACLE_TARGETS,
    make_student,
    read_student,
    save_student,
    student_checkpoints,
)
from cfrs.saved_runs.train_config import EVAL_SEED_BASE, VALIDATION_SEED_BASE, config_dict

DATASET_FORMAT = "cfrs-distill-dataset-v1"
"""Format tag of a dataset chunk: one iteration's observations and teacher labels."""
MAX_BUFFER_SIZE = 1_000_000
"""Upper bound of the automatic buffer size."""

Teacher = Callable[[Any], np.ndarray]
"""``teacher(cell) -> action``: the teacher's action in the current state of the unwrapped
`TextileCellEnv` `cell` (it may read everything the env knows)."""
TARGET_OBSTACLES = 3
"""Obstacles (nearest first) in the obstacle head's target (`obstacle_targets`)."""


def obstacle_targets(cell: Any) -> np.ndarray:
    """What the student's obstacle head learns to predict from its images in the current
    state (`DistillConfig.obstacle_aux_weight`), from the privileged state the simulator
    knows: d_min, nearest_dir and the three nearest obstacles' nine numbers of the
    obstacle set (mask, centre - TCP, half extents, cos 2 yaw, sin 2 yaw; zero rows where
    there are fewer), in the frame of the env's action."""
    from cfrs.envs.observations import OBSTACLE_FEATURES, state_layout

    state = cell.state_observation(obstacles="all")
    layout = state_layout("all")
    nearest = state[layout["obstacle_set"]][: TARGET_OBSTACLES * OBSTACLE_FEATURES]
    out = np.concatenate([state[layout["d_min"]], state[layout["nearest_dir"]], nearest])
    assert out.shape == (OBSTACLE_TARGETS,)
    return out.astype(np.float32)


# ---- teachers -------------------------------------------------------------------------------


class RouteTeacher:
    """The scripted route follower (`cfrs.envs.scripted.RouteFollower`) as a teacher."""

    def __init__(self, env: gym.Env) -> None:
        from cfrs.envs.scripted import RouteFollower

        self.follower = RouteFollower(env)

    def __call__(self, cell: Any) -> np.ndarray:
        return np.asarray(self.follower(), dtype=np.float32)


class RunTeacher:
    """A trained state model acting on the env's state vector (`state_observation`), with
    the obstacles as it was trained to see them (``obstacles``: nearest or all)."""

    def __init__(self, model: Any, obstacles: str = "nearest") -> None:
        self.model, self.obstacles = model, obstacles

    def __call__(self, cell: Any) -> np.ndarray:
        state = cell.state_observation(obstacles=self.obstacles)
        action, _ = self.model.predict(state, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def bare_action(self, cell: Any) -> np.ndarray:
        """Its action in the current state with the movable boxes off the table
        (`TextileCellEnv.state_without_obstacles`): the difference from its action is what
        only the boxes explain."""
        state = cell.state_without_obstacles(obstacles=self.obstacles)
        action, _ = self.model.predict(state, deterministic=True)
        return np.asarray(action, dtype=np.float32)


def make_teacher(config: DistillConfig, env: gym.Env, device: str = "cpu") -> Teacher:
    """The teacher `config` names, for `env` (the student's env)."""
    if config.teacher == ROUTE_TEACHER:
        return RouteTeacher(env)
    from cfrs.saved_runs.models import load_model

    model, taught = load_model(config.teacher, device=device)
    return RunTeacher(model, taught.obstacles)


# ---- the aggregated buffer ------------------------------------------------------------------


def sample_bytes(space: gym.spaces.Dict) -> int:
    """Bytes of one stored sample: the student's observation keys and a float32 label."""
    from cfrs.agents.builders import space_bytes
    from cfrs.agents.student import STUDENT_KEYS

    kept = {k: s for k, s in space.spaces.items() if k in STUDENT_KEYS}
    return space_bytes(gym.spaces.Dict(kept)) + ACTION_DIM * 4


def buffer_capacity(
    space: gym.spaces.Dict, ram_fraction: float, available_bytes: int | None = None
) -> int:
    """Samples that fit in `ram_fraction` of the available RAM, at most `MAX_BUFFER_SIZE`
    (61 528 B a sample at 64 x 64 with RGB: 162 000 in 10 GB)."""
    from cfrs.agents.builders import ram_capacity

    per = sample_bytes(space)
    return ram_capacity(per, "sample", ram_fraction, MAX_BUFFER_SIZE, available_bytes, ConfigError)


class Buffer:
    """The aggregated DAgger dataset: the student's observation keys and the teacher's
    labels, a ring of `capacity` samples (the oldest are overwritten when full). NumPy
    allocates the arrays lazily, so pages are touched only as it fills."""

    def __init__(self, space: gym.spaces.Dict, capacity: int, obstacle_dim: int = 0) -> None:
        from cfrs.agents.student import STUDENT_KEYS

        self.capacity = int(capacity)
        self.obs = {
            k: np.zeros((self.capacity, *s.shape), s.dtype)
            for k, s in space.spaces.items()
            if k in STUDENT_KEYS
        }
        self.labels = np.zeros((self.capacity, ACTION_DIM), np.float32)
        self.obstacles = np.zeros((self.capacity, obstacle_dim), np.float32)
        """The obstacle head's targets (`obstacle_targets`); no columns without the head."""
        self.looks = np.zeros(self.capacity, np.float32)
        """|a(s) - a(s without boxes)| of each label (`DistillConfig.look_weight`); 0
        without it."""
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def extend(
        self,
        obs: dict[str, np.ndarray],
        labels: np.ndarray,
        obstacles: np.ndarray | None = None,
        looks: np.ndarray | None = None,
    ) -> None:
        """Append samples (arrays with a leading sample axis) in order; `obstacles`: their
        obstacle targets, which a buffer with an obstacle width needs; `looks`: their
        look gaps (zero where not given)."""
        n = len(labels)
        width = self.obstacles.shape[1]
        if width and (obstacles is None or obstacles.shape != (n, width)):
            got = None if obstacles is None else obstacles.shape
            raise ValueError(f"obstacles: {n} rows of {width} targets needed, got {got}")
        if looks is not None and np.shape(looks) != (n,):
            raise ValueError(f"looks: one per sample ({n}) needed, got {np.shape(looks)}")
        if n == 0:
            return
        skip = max(0, n - self.capacity)  # more than fits: only the newest stay
        idx = (self.pos + np.arange(skip, n)) % self.capacity
        for k, array in self.obs.items():
            array[idx] = obs[k][skip:]
        self.labels[idx] = labels[skip:]
        if width:
            self.obstacles[idx] = obstacles[skip:]
        self.looks[idx] = 0.0 if looks is None else looks[skip:]
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)

    def batch(self, idx: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Samples `idx` (indices into the filled part, in [0, len))."""
        return {k: v[idx] for k, v in self.obs.items()}, self.labels[idx]


# ---- DAgger ----------------------------------------------------------------------------------


class Rollouts(NamedTuple):
    """What one DAgger iteration collected."""

    obs: dict[str, np.ndarray]
    """The student's observation keys of every visited state, stacked (sample axis first)."""
    labels: np.ndarray
    """The teacher's action in each of those states, (N, 6) float32."""
    episodes: list[dict[str, Any]]
    """Per episode: its seed and `EpisodeStats` record (the mixture policy's outcome)."""
    student_steps: int
    """Steps that executed the student's action."""
    obstacles: np.ndarray | None = None
    """The obstacle targets of every visited state (`obstacle_targets`), or None."""
    looks: np.ndarray | None = None
    """|teacher's action - its action with the boxes off| in every visited state (`look_fn`),
    or None."""


def collect(
    env: gym.Env,
    teacher: Teacher,
    student: Any,
    beta: float,
    seeds: Sequence[int],
    rng: np.random.Generator,
    obstacle_fn: Callable[[Any], np.ndarray] | None = None,
    look_fn: Callable[[Any], np.ndarray] | None = None,
    counterfactuals: int = 0,
    counterfactual_rng: np.random.Generator | None = None,
) -> Rollouts:
    """Episodes on `seeds` (an `EpisodeStats`-wrapped rgbd env) in which each step executes
    the teacher's action with probability `beta` (one `rng` draw per step, whatever beta is)
    and the student's otherwise; every visited state is labelled with the teacher's action.
    The student is called only on the observation (`Student.predict`), never on the env.
    `obstacle_fn(cell)` (`obstacle_targets`), where given, records each state's obstacle
    targets beside its label; `look_fn(cell)` (`RunTeacher.bare_action`), where given,
    the distance of each label from the teacher's action with the boxes off the table.
    `counterfactuals` > 0: after each visited state, that many samples of it with a random
    half of its boxes off (`counterfactual_samples`, drawn from `counterfactual_rng`), never
    executed."""
    cell = env.unwrapped
    keys = student.keys
    obs_parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    labels: list[np.ndarray] = []
    targets: list[np.ndarray] = []
    looks: list[float] = []
    episodes: list[dict[str, Any]] = []
    by_student = 0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        while True:
            visited = _labelled(cell, obs, teacher, obstacle_fn, look_fn)
            extra = counterfactual_samples(
                cell, teacher, counterfactuals, counterfactual_rng, obstacle_fn, look_fn
            )
            for sample in (visited, *extra):
                for k in keys:
                    obs_parts[k].append(sample.obs[k])
                labels.append(sample.label)
                targets.append(sample.obstacles)
                looks.append(sample.look)
            if rng.random() < beta:
                action = visited.label
            else:
                action, _ = student.predict(obs)
                by_student += 1
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        episodes.append({"seed": int(seed), **info["episode_stats"]})
    stacked = {k: np.stack(v) for k, v in obs_parts.items()}
    obstacles = np.stack(targets).astype(np.float32) if obstacle_fn is not None else None
    gaps = np.asarray(looks, np.float32) if look_fn is not None else None
    return Rollouts(
        stacked, np.stack(labels).astype(np.float32), episodes, by_student, obstacles, gaps
    )


class Sample(NamedTuple):
    """One labelled state: the student's observation, the teacher's action, and where
    asked its obstacle targets and look gap."""

    obs: dict[str, np.ndarray]
    label: np.ndarray
    obstacles: np.ndarray | None
    look: float


def _labelled(
    cell: Any,
    obs: dict[str, np.ndarray],
    teacher: Teacher,
    obstacle_fn: Callable[[Any], np.ndarray] | None,
    look_fn: Callable[[Any], np.ndarray] | None,
) -> Sample:
    """The cell's current state, seen as `obs`, labelled by the teacher."""
    label = teacher(cell)
    targets = obstacle_fn(cell) if obstacle_fn is not None else None
    look = float(np.linalg.norm(label - look_fn(cell))) if look_fn is not None else 0.0
    return Sample(obs, label, targets, look)


def counterfactual_samples(
    cell: Any,
    teacher: Teacher,
    count: int,
    rng: np.random.Generator | None,
    obstacle_fn: Callable[[Any], np.ndarray] | None = None,
    look_fn: Callable[[Any], np.ndarray] | None = None,
) -> list[Sample]:
    """`count` samples of the cell's current state, each with a random half of its boxes
    off the table (each kept with probability 1/2 from `rng`, at least one removed): the
    images rendered in that clutter (depth noise from `rng` where the env draws it), the
    teacher's action there, its obstacle targets and look gap where asked. The joints,
    stage and route are the state's own: only the images tell the samples apart. None
    without boxes; the env is left as it was."""
    n = cell.layout.n_obstacles if count else 0
    if n == 0:
        return []
    if rng is None:
        raise ValueError("counterfactual_samples: a generator is needed for the draws")
    own, out = cell.layout, []
    for _ in range(count):
        keep = rng.random(n) < 0.5
        if keep.all():
            keep[rng.integers(n)] = False
        with cell.obstacles_replaced(own.with_obstacles(keep)):
            seen = cell.image_observation(rng if cell.depth_noise else None)
            out.append(_labelled(cell, seen, teacher, obstacle_fn, look_fn))
    return out


class FitLoss(NamedTuple):
    """Mean losses of the last pass of `fit`."""

    action: float
    """MSE of the student's actions against the teacher's labels."""
    obstacles: float | None
    """MSE of the obstacle head against the obstacle targets (None without the head)."""


def fit(
    student,
    optimizer,
    buffer: Buffer,
    epochs: int,
    batch_size: int,
    generator,
    obstacle_weight: float = 0.0,
    look_weight: float = 0.0,
) -> FitLoss:
    """`epochs` passes of mini-batch MSE regression of the student on the buffer's labels
    (order drawn from the torch `generator`), each sample weighted 1 + `look_weight` times
    its look gap (the batch's weights normalised to mean 1), plus `obstacle_weight` times
    the obstacle head's MSE on the buffer's obstacle targets where the student has the
    head; returns the mean losses of the last pass (the action's unweighted)."""
    import torch as th

    mse = th.nn.functional.mse_loss
    with_obstacles = obstacle_weight > 0 and student.obstacle_head is not None
    student.train()
    n = len(buffer)
    last = FitLoss(0.0, None)
    for _ in range(epochs):
        order = th.randperm(n, generator=generator).numpy()
        totals = np.zeros(2)
        for start in range(0, n, batch_size):
            idx = np.sort(order[start : start + batch_size])  # sorted: memory order
            obs, labels = buffer.batch(idx)
            target = th.as_tensor(labels, device=student.device)
            actions, predicted = student.act_and_predict(student.tensors(obs))
            loss = mse(actions, target)
            totals[0] += float(loss.detach()) * len(idx)
            if look_weight > 0:
                weights = th.as_tensor(1.0 + look_weight * buffer.looks[idx], device=student.device)
                per_sample = ((actions - target) ** 2).mean(dim=1)
                loss = (weights * per_sample).sum() / weights.sum()
            if with_obstacles:
                wanted = th.as_tensor(buffer.obstacles[idx], device=student.device)
                obstacle_loss = mse(predicted, wanted)
                totals[1] += float(obstacle_loss.detach()) * len(idx)
                loss = loss + obstacle_weight * obstacle_loss
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        last = FitLoss(totals[0] / n, totals[1] / n if with_obstacles else None)
    student.eval()
    return last


def _generator(seed: int, iteration: int):
    import torch as th

    state = np.random.SeedSequence([seed, iteration, 1]).generate_state(1, np.uint64)[0]
    return th.Generator().manual_seed(int(state % 2**63))


def _device(name: str) -> str:
    import torch as th

    if name == "auto":
        return "cuda" if th.cuda.is_available() else "cpu"
    return name


# ---- files of a run ---------------------------------------------------------------------------


def _checkpoint_path(run_dir: Path, done: int) -> Path:
    return run_dir / "checkpoints" / f"iter_{done:06d}.npz"


def _chunk_path(run_dir: Path, iteration: int) -> Path:
    return run_dir / "dataset" / f"iter_{iteration:06d}.npz"


def _resume_point(run_dir: Path, iterations: int) -> tuple[int, dict[str, Any] | None]:
    """(iterations done, student tree) to continue from: student.npz when it holds
    `iterations`, else the newest readable checkpoint; (0, None) to start afresh."""
    final = run_dir / "student.npz"
    if final.is_file():
        read = read_or_set_aside(final, read_student)
        if read is not None and read[1]["iterations_done"] >= iterations:
            return read[1]["iterations_done"], read[0]
    for done, path in reversed(student_checkpoints(run_dir)):
        read = read_or_set_aside(path, read_student)
        if read is not None:
            return done, read[0]
    return 0, None


def _refill(run_dir: Path, buffer: Buffer, done: int, look_weight: float = 0.0) -> None:
    """Drop the dataset chunks of iterations >= `done`; add the others to `buffer` in order."""
    from cfrs.agents.checkpoints import read_record

    for iteration, path in list_checkpoints(run_dir / "dataset", CHECKPOINT_PREFIX):
        if iteration >= done:
            path.unlink()
            continue
        tree, _ = read_record(path, DATASET_FORMAT)
        if buffer.obstacles.shape[1] and "obstacles" not in tree:
            raise ConfigError(
                f"obstacle_aux_weight: {path} holds no obstacle targets (distilled without "
                "the obstacle head); resume it with obstacle_aux_weight = 0"
            )
        if "looks" not in tree and look_weight > 0:
            raise ConfigError(
                f"look_weight: {path} holds no look gaps (distilled without look_weight); "
                "resume it with look_weight = 0"
            )
        buffer.extend(tree["obs"], tree["labels"], tree.get("obstacles"), tree.get("looks"))


def _append_jsonl(path: Path, record: dict[str, Any]) -> None:
    with path.open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")


# ---- the run ---------------------------------------------------------------------------------


def distill(config: DistillConfig, *, given: Sequence[str] = ()) -> Path:
    """Distil (or resume) one run; returns its folder. With ``config.resume``, `given` names
    the fields the user set; they are checked against the run's own (`resume_config`)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch as th

    from cfrs.agents.checkpoints import save_record
    from cfrs.saved_runs.envs import make_env
    from cfrs.saved_runs.models import run_episodes

    resumed = config.resume is not None
    if resumed:
        run_dir = Path(config.resume)
        config = resume_config(run_dir, {k: getattr(config, k) for k in given})
    teacher_config = teacher_env_config(config)
    if not resumed:
        config = resolve(config, teacher_config)
    kwargs = student_env_kwargs(config, teacher_config)
    env = make_env(config.env_id, kwargs)
    episodes_env = env  # the DAgger episodes' env: the same, or with domain randomisation
    try:
        if randomized := randomized_sensors(config):
            episodes_env = make_env(config.env_id, {**kwargs, **randomized})
        space = env.observation_space
        if config.buffer_size is None:
            size = buffer_capacity(space, config.buffer_ram_fraction)
            config = dataclasses.replace(config, buffer_size=size)
        if resumed:
            if config != read_distill_config(run_dir):
                atomic_write_text(run_dir / "config.toml", to_toml(config))
        else:
            run_dir = new_run_dir(config)
            atomic_write_text(run_dir / "config.toml", to_toml(config))
        if config.torch_threads > 0:
            th.set_num_threads(config.torch_threads)
        for folder in (run_dir / "checkpoints", run_dir / "dataset"):
            for stale in folder.glob(".*.tmp") if folder.is_dir() else ():
                stale.unlink(missing_ok=True)  # a write killed half-way
        device = _device(config.device)
        aids = learning_aids(config, teacher_config)
        meta = {
            "config": config_dict(config),
            "run": run_dir.name,
            "env_id": config.env_id,
            "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()},
            "learning_aids": aids,
        }

        done, tree = _resume_point(run_dir, config.iterations)
        if done > config.iterations:
            raise ConfigError(
                f"iterations: {config.iterations} is below the {done} iterations {run_dir} "
                "has already run"
            )
        truncate_jsonl(run_dir / "metrics.jsonl", done, "iteration")
        truncate_jsonl(run_dir / "eval_history.jsonl", done, "iteration")
        student = make_student(space, config, device)
        optimizer = th.optim.Adam(student.parameters(), lr=config.learning_rate)
        if tree is not None:
            student.load_state_dict(tree["student"])
            optimizer.load_state_dict(tree["optimizer"])
        obstacle_dim = OBSTACLE_TARGETS if config.obstacle_aux_weight > 0 else 0
        buffer = Buffer(space, config.buffer_size, obstacle_dim)
        final = run_dir / "student.npz"
        complete = done >= config.iterations and final.is_file()
        if not complete:  # a complete run only reports: no buffer to read
            _refill(run_dir, buffer, done, config.look_weight)
        history = read_jsonl(run_dir / "metrics.jsonl")
        env_steps = int(history[-1]["env_steps"]) if history else 0

        writer = None
        if config.tensorboard and done < config.iterations:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(run_dir), purge_step=done + 1 if resumed else None)
        teacher = (
            make_teacher(config, episodes_env, device="cpu") if done < config.iterations else None
        )
        episodes = config.episodes_per_iteration
        for it in range(done, config.iterations):
            beta = beta_at(config, it)
            seeds = [layout_seed(config.seed, it * episodes + j) for j in range(episodes)]
            started = time.perf_counter()
            draws = np.random.default_rng([config.seed, it])
            rollouts = collect(
                episodes_env,
                teacher,
                student,
                beta,
                seeds,
                draws,
                obstacle_targets if obstacle_dim else None,
                teacher.bare_action if config.look_weight > 0 else None,
                config.counterfactual_boxes,
                np.random.default_rng([config.seed, it, 2]),
            )
            collect_s = time.perf_counter() - started
            n_new = len(rollouts.labels)
            save_record(
                _chunk_path(run_dir, it),
                DATASET_FORMAT,
                {
                    "obs": rollouts.obs,
                    "labels": rollouts.labels,
                    **({"obstacles": rollouts.obstacles} if obstacle_dim else {}),
                    **({"looks": rollouts.looks} if rollouts.looks is not None else {}),
                },
                {"iteration": it, "samples": n_new},
            )
            buffer.extend(rollouts.obs, rollouts.labels, rollouts.obstacles, rollouts.looks)
            started = time.perf_counter()
            loss = fit(
                student,
                optimizer,
                buffer,
                config.epochs,
                config.batch_size,
                _generator(config.seed, it),
                config.obstacle_aux_weight,
                config.look_weight,
            )
            fit_s = time.perf_counter() - started
            visited = sum(int(e["length"]) for e in rollouts.episodes)
            env_steps += visited
            outcome = summarise(rollouts.episodes)
            record = {
                "iteration": it + 1,
                "env_steps": env_steps,
                "beta": beta,
                "episodes": len(rollouts.episodes),
                "new_samples": n_new,
                "buffer_size": len(buffer),
                "student_step_fraction": rollouts.student_steps / max(visited, 1),
                **(
                    {"counterfactual_samples": n_new - visited}
                    if config.counterfactual_boxes
                    else {}
                ),
                "loss": loss.action,
                **({"obstacle_loss": loss.obstacles} if obstacle_dim else {}),
                **(
                    {"look_mean": float(rollouts.looks.mean()) if n_new else 0.0}
                    if rollouts.looks is not None
                    else {}
                ),
                "rollout_success_rate": outcome["success_rate"],
                "rollout_collision_rate": outcome["collision_rate"],
                "rollout_mean_length": outcome["mean_length"],
                "env_steps_per_s": visited / max(collect_s, 1e-9),
                "train_samples_per_s": config.epochs * len(buffer) / max(fit_s, 1e-9),
                "collect_s": collect_s,
                "fit_s": fit_s,
            }
            _append_jsonl(run_dir / "metrics.jsonl", record)
            if (
                config.eval_every > 0
                and config.eval_episodes > 0
                and (it + 1) % config.eval_every == 0
            ):
                seeds = range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + config.eval_episodes)
                summary = summarise(run_episodes(student, env, seeds))
                _append_jsonl(run_dir / "eval_history.jsonl", {"iteration": it + 1, **summary})
                record.update({f"eval_{k}": summary[k] for k in ("success_rate", "collision_rate")})
            if writer is not None:
                _write_scalars(writer, record, it + 1)
            _print_progress(record, config.iterations)
            last = it + 1 == config.iterations
            if last or (config.checkpoint_every > 0 and (it + 1) % config.checkpoint_every == 0):
                state = {
                    **meta,
                    "iterations_done": it + 1,
                    "env_steps": env_steps,
                    "buffer_size": len(buffer),
                }
                save_student(_checkpoint_path(run_dir, it + 1), student, optimizer, state)
                for _, path in student_checkpoints(run_dir)[:-KEEP_CHECKPOINTS]:
                    path.unlink(missing_ok=True)
        if writer is not None:
            writer.close()
        if not complete:
            state = {
                **meta,
                "iterations_done": config.iterations,
                "env_steps": env_steps,
                "buffer_size": len(buffer),
            }
            save_student(final, student, optimizer, state)
        if config.final_eval_episodes > 0:
            seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + config.final_eval_episodes)
            records = run_episodes(student, env, seeds)
            result = {
                "run": run_dir.name,
                "env_id": config.env_id,
                "reward": config.reward,
                "obs_mode": "rgbd",
                "algorithm": "dagger",
                "teacher": config.teacher,
                "finisher": "none",
                "learning_aids": aids,
                "env_steps": env_steps,
                "iterations": config.iterations,
                "deterministic": True,
                "seed_start": EVAL_SEED_BASE,
                **summarise(records),
                "records": records,
            }
            atomic_write_text(run_dir / "eval.json", json.dumps(result, indent=1) + "\n")
    finally:
        env.close()
        if episodes_env is not env:
            episodes_env.close()
    return run_dir


def _write_scalars(writer, record: dict[str, Any], step: int) -> None:
    names = {
        "loss": "losses/mse",
        "obstacle_loss": "losses/obstacle_mse",
        "look_mean": "charts/look_mean",
        "beta": "charts/beta",
        "buffer_size": "charts/buffer_size",
        "env_steps": "charts/env_steps",
        "env_steps_per_s": "charts/env_SPS",
        "train_samples_per_s": "charts/train_samples_per_s",
        "student_step_fraction": "charts/student_step_fraction",
        "rollout_success_rate": "rollout/success_rate",
        "rollout_collision_rate": "rollout/collision_rate",
        "eval_success_rate": "eval/success_rate",
        "eval_collision_rate": "eval/collision_rate",
    }
    for key, name in names.items():
        if key in record and record[key] == record[key]:  # NaN-free
            writer.add_scalar(name, float(record[key]), step)
    writer.flush()


def _print_progress(record: dict[str, Any], iterations: int) -> None:
    print(
        f"iteration {record['iteration']}/{iterations}: beta {record['beta']:.3f}, "
        f"{record['buffer_size']} samples, loss {record['loss']:.5f}"
        + (f" (obstacles {record['obstacle_loss']:.5f})" if "obstacle_loss" in record else "")
        + ", rollouts success "
        f"{record['rollout_success_rate']:.2f} collision {record['rollout_collision_rate']:.2f}, "
        f"{record['env_steps_per_s']:.1f} env steps/s, "
        f"{record['train_samples_per_s']:.0f} samples/s",
        file=sys.stderr,
    )


def main(config: DistillConfig, given: Sequence[str] = ()) -> int:
    """`cfrs distill`: distil, then print the run folder and the evaluation summary."""
    run_dir = distill(config, given=given)
    print(run_dir)
    result_path = run_dir / "eval.json"
    if result_path.is_file():
        print(rates_line(json.loads(result_path.read_text())), file=sys.stderr)
    return 0


__all__ = [
    "Buffer",
    "DistillConfig",
    "RouteTeacher",
    "RunTeacher",
    "buffer_capacity",
    "collect",
    "distill",
    "fit",
    "main",
    "read_distill_config",
    "run_folder_of",
]
