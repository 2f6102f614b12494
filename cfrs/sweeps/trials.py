"""The trials of `cfrs reproduce`: which runs the paper's experimental section needs, at a scale.

A trial is one `cfrs train` run plus its held-out evaluation at 3-7 obstacles (`Trial`), or
a held-out evaluation alone of a policy that trains nothing here: a built-in controller or
a chain of three trials' runs (`EvalTrial`). Its id is a hash of everything that shapes its
numbers (the resolved-by-plan `TrainConfig` and the evaluation settings; an evaluation's
policy and the ids of the trials it chains), so the same plan finds the same folders again
and a changed field makes a new trial beside the old one instead of overwriting it.

The plan crosses the paper's labels (BS1-BS3 on the state, ETE0-ETE3 on RGB-D; BS0 is
derived, never run) with the reward arms (URS, UFRS, CFRS, each with and without phase goals;
the end-to-end labels only the scale's ``ete_arms``) and the seeds of the scale. Recipes come
from the shipped configs: ``cfrs_{segment}.toml`` for the baselines, ``ete_reach.toml``
(paper) or ``ete_reach_cpu.toml`` (smoke, cpu) with the segment's env for the end-to-end
runs; the arm changes only reward and phase_goals. The cluttered cell's plan
(`--cell cluttered`) is `cfrs.sweeps.clutter_trials`'s.

Pure planning: nothing here imports torch, JAX or MuJoCo, so ``--dry-run`` is instant.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cfrs.configuration import ConfigError, from_dict, load_toml
from cfrs.evaluation.protocol import LABELS, PAPER_TABLE5  # LABELS: label -> (segment, obs)
from cfrs.saved_runs.distill_config import DistillConfig, training_signal_aids
from cfrs.saved_runs.train_config import (
    FINE_TUNED_STUDENT,
    TrainConfig,
    config_dict,
    learning_aids,
)

ARMS: tuple[str, ...] = ("urs", "ufrs", "cfrs", "urs_pg", "ufrs_pg", "cfrs_pg")
"""Reward arms: a reward system, with _pg for phase goals (`cfrs.envs.phase_goals`)."""
SEGMENT_ENVS: dict[str, str] = {
    "reach": "cfrs/TextileReach-v0",
    "transfer": "cfrs/TextileTransfer-v0",
    "return": "cfrs/TextileReturn-v0",
    "full": "cfrs/TextileFull-v0",
}
CLUTTER_LABELS: dict[str, tuple[str, str]] = {
    "CL1": ("reach", "state"),
    "CL2": ("transfer", "state"),
    "CL3": ("return", "state"),
    "CL0": ("full", "state"),
    "CE1": ("reach", "rgbd"),
}
"""Labels of the cluttered cell's trials (`cfrs.sweeps.clutter_trials`), label -> (segment,
observation mode): CL1-CL3 train on a segment as BS1-BS3 do; CL0, the full task, chains the
runs of CL1-CL3 and is evaluated only; CE1, end to end on the reach, distils a CL1 run into
an RGB-D student (`DistillTrial`)."""
SEGMENTS_OF: dict[str, tuple[str, str]] = {**LABELS, **CLUTTER_LABELS}
"""Every label of either cell -> (segment, observation mode)."""
EVAL_OBSTACLES: tuple[int, ...] = (3, 4, 5, 6, 7)
"""Obstacle counts of the held-out evaluation (Table 6's columns); episode k has entry k mod 5."""
IGNORED_FIELDS = ("out", "resume", "progress_bar", "explain")
"""TrainConfig fields that say where a run is written and how it talks, not what it learns:
left out of the trial id."""

NEUTRAL_ADDITIONS: dict[str, Any] = {
    "actor_temporal_smoothness": 0.0,
    "align_step_clamp": False,
    "cell": None,
    "critic_warmup_steps": 0,
    "gradient_steps": -1,
    "init_student": None,
    "obstacles": "nearest",
    "planned_route": False,
    "reward_route": "straight",
    "route_features": "none",
    "set_encoder": "none",
    "student_bc_decay_steps": 0,
    "student_bc_weight": 0.0,
    "train_freq": 1,
    "warmup_actions": "random",
}
"""TrainConfig fields added after trials were first hashed, each with the value that trains
exactly as before the field existed: at that value a field is left out of the trial id, so a
new option does not orphan the trials of a sweep under way; any other value is hashed."""


def identity_fields(
    values: dict[str, Any], ignored: Sequence[str], neutral: dict[str, Any]
) -> dict[str, Any]:
    """The config `values` an id hashes: without the `ignored` fields, and without each
    field of `neutral` while it has its neutral value (added later; trains as before)."""
    return {
        k: v
        for k, v in values.items()
        if k not in ignored and not (k in neutral and v == neutral[k])
    }


def arm_config(recipe: TrainConfig, arm: str, **changes: Any) -> TrainConfig:
    """`recipe` as reward arm `arm` (``urs``, ``cfrs_pg``, ...): only reward and phase_goals
    change (plus `changes`); exp_name is the arm, so the run folder names it."""
    reward, _, variant = arm.partition("_")
    if reward not in ("urs", "ufrs", "cfrs") or variant not in ("", "pg"):
        raise ConfigError(f"arm: {arm!r} is not a reward (urs, ufrs, cfrs) with optional _pg")
    return dataclasses.replace(
        recipe, reward=reward, phase_goals=variant == "pg", exp_name=arm, **changes
    )


@dataclass(frozen=True)
class Scale:
    """How big a reproduction is: seeds, budgets and evaluation sizes."""

    name: str
    bs_seeds: tuple[int, ...]
    """Seeds of the baseline (state) trials."""
    ete_seeds: tuple[int, ...]
    """Seeds of the end-to-end (RGB-D) trials."""
    ete_recipe: str
    """Config file (in the configs folder) the end-to-end trials start from."""
    eval_episodes: int
    """Held-out episodes per state trial (a multiple of 5: the same number per obstacle count)."""
    ete_eval_episodes: int
    """Held-out episodes per RGB-D trial (rendering three cameras a step is slow on a CPU)."""
    bs_steps: dict[str, int] | None
    """Env steps per segment for the baselines; None: each recipe's own total_steps."""
    ete_steps: int | None
    """Env steps of each end-to-end trial; None: the recipe's."""
    changes: dict[str, Any]
    """Fields set on every trial (tiny networks and buffers for smoke)."""
    meaning: str
    """What the numbers of this scale mean, printed at the top of the report."""
    ete_arms: tuple[str, ...] = ARMS
    """Reward arms of the end-to-end trials (all six unless a scale's image budget is too
    small for an ablation to mean anything)."""


SCALES: dict[str, Scale] = {
    "smoke": Scale(
        name="smoke",
        bs_seeds=(0,),
        ete_seeds=(0,),
        ete_recipe="ete_reach_cpu.toml",
        eval_episodes=5,
        ete_eval_episodes=5,
        bs_steps={s: 200 for s in ("reach", "transfer", "return")},
        ete_steps=200,
        changes={
            "learning_starts": 100,
            "buffer_size": 200,
            "batch_size": 32,
            "net_arch": (64, 64),
            "features_dim": 32,
            "image_size": 16,
            "max_episode_steps": 40,
            "checkpoint_every": 50,
            "eval_every": 0,
            "keep_best": False,
            "save_replay_buffer": True,
        },
        meaning="SMOKE SCALE: 200 env steps per run and 5 evaluation episodes. It checks that "
        "the pipeline runs end to end; the numbers mean nothing.",
    ),
    "cpu": Scale(
        name="cpu",
        bs_seeds=(0, 1, 2),
        ete_seeds=(0,),
        ete_recipe="ete_reach_cpu.toml",
        eval_episodes=200,
        ete_eval_episodes=50,
        bs_steps=None,
        ete_steps=2_000,
        changes={},
        ete_arms=("cfrs", "cfrs_pg"),
        meaning="CPU SCALE: budgets that fit a working day on 2 cores. The baselines are the "
        "shipped recipes at their own budgets (reach 20 k, transfer 100 k, return 40 k env "
        "steps), 3 seeds, 200 held-out episodes each: indicative numbers. End-to-end runs "
        "are 2 k steps at 16 x 16 pixels, far short of learning, for the paper's reward and "
        "ours only (CFRS, CFRS+pg): they show the pipeline, not the paper's experiment.",
    ),
    "paper": Scale(
        name="paper",
        bs_seeds=(0, 1, 2, 3, 4),
        ete_seeds=(0, 1, 2, 3, 4),
        ete_recipe="ete_reach.toml",
        eval_episodes=2000,
        ete_eval_episodes=2000,
        bs_steps={s: PAPER_TABLE5["total_steps"] for s in ("reach", "transfer", "return")},
        ete_steps=PAPER_TABLE5["total_steps"],
        changes={},
        meaning="PAPER SCALE: Table 5's budget (400 k env steps per run), 5 seeds, 2000 "
        "held-out episodes per run as in Section 5.1.",
    ),
}


class _Labelled:
    """What a trial of either kind derives from its label and its `spec`: its segment,
    observation, cell, held-out evaluation and id."""

    label: str
    arm: str
    seed: int | None
    scale: str
    eval_episodes: int

    @property
    def segment(self) -> str:
        return SEGMENTS_OF[self.label][0]

    @property
    def obs_mode(self) -> str:
        return SEGMENTS_OF[self.label][1]

    @property
    def cell(self) -> str:
        return "cluttered" if self.label in CLUTTER_LABELS else "paper"

    def _held_out(self) -> dict[str, Any]:
        """The held-out evaluation's part of the spec (the same layouts for every trial)."""
        return {
            "episodes": self.eval_episodes,
            "n_obstacles": list(EVAL_OBSTACLES),
            "max_steps": self.eval_max_steps,
            "seeds": "held-out (10 000 000 + k)",
        }

    @property
    def trial_id(self) -> str:
        return trial_id(self.spec())

    def _identity(self) -> dict[str, Any]:
        """The keys every kind of trial's `describe` opens with."""
        return {
            "trial_id": self.trial_id,
            "label": self.label,
            "arm": self.arm,
            "seed": self.seed,
            "scale": self.scale,
            "segment": self.segment,
            "obs_mode": self.obs_mode,
        }

    @property
    def folder_name(self) -> str:
        """``{label}__{arm}__{seed}__{id}``: readable, and unique by the id (seed ``-`` for
        a built-in policy, which has none)."""
        seed = "-" if self.seed is None else self.seed
        return f"{self.label}__{self.arm}__{seed}__{self.trial_id}"


@dataclass(frozen=True)
class Trial(_Labelled):
    """One run of the plan: a label, an arm, a seed and the config that trains it."""

    label: str
    arm: str
    scale: str
    config: TrainConfig
    eval_episodes: int

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def eval_max_steps(self) -> int | None:
        """Step limit of an evaluation episode: the training episodes' limit."""
        return self.config.max_episode_steps

    @property
    def total_steps(self) -> int:
        """Env steps the trial trains."""
        return self.config.total_steps

    @property
    def depends(self) -> tuple[Trial, ...]:
        """Trials that must be done before this one starts: none for a training trial."""
        return ()

    def spec(self) -> dict[str, Any]:
        """Everything that shapes the trial's numbers, JSON-able (what the id hashes)."""
        train = identity_fields(config_dict(self.config), IGNORED_FIELDS, NEUTRAL_ADDITIONS)
        return {"train": train, "eval": self._held_out()}

    def describe(self) -> dict[str, Any]:
        """What the report says about the trial beside its numbers."""
        return {
            **self._identity(),
            "algorithm": self.config.algorithm,
            "library": self.config.library,
            "total_steps": self.config.total_steps,
            "learning_aids": learning_aids(self.config),
        }


OMPL_SETTINGS: dict[str, Any] = {"planner": "rrtconnect", "planning_time": 1.0}
"""`cfrs eval`'s settings of the ompl policy in an evaluation trial (its defaults, written
out so that the id hashes them)."""


@dataclass(frozen=True)
class EvalTrial(_Labelled):
    """A trial that trains nothing: the held-out evaluation of a built-in policy (``route``,
    ``ompl``) or of the chain of three training trials' runs (``chain``, `depends` in stage
    order), on the held-out layouts at 3-7 obstacles the training trials are judged on."""

    label: str
    arm: str
    """The policy: route or ompl (`cfrs.policies`), or chain (of the `depends` runs)."""
    scale: str
    env_id: str
    """The env the policy runs in (a chain: the full task's, in its runs' cell)."""
    eval_episodes: int
    eval_max_steps: int
    """Step limit of an episode: the training episodes' limit (a chain: the sum of its runs')."""
    seed: int | None = None
    """The seed its chained runs trained with; None for a built-in policy."""
    depends: tuple[Trial, ...] = ()
    """The runs a chain drives the full task with, reach, transfer, return."""

    @property
    def total_steps(self) -> int:
        """Env steps the trial trains: none."""
        return 0

    @property
    def policy_settings(self) -> dict[str, Any]:
        """`cfrs eval` settings of the policy beyond its name (the planner of ompl)."""
        return dict(OMPL_SETTINGS) if self.arm == "ompl" else {}

    def spec(self) -> dict[str, Any]:
        """Everything that shapes the trial's numbers, JSON-able (what the id hashes)."""
        return {
            "eval": {
                "policy": self.arm,
                **self.policy_settings,
                "env_id": self.env_id,
                "runs": [t.trial_id for t in self.depends],
                **self._held_out(),
            },
        }

    def describe(self) -> dict[str, Any]:
        """What the report says about the trial beside its numbers; learning_aids: those of
        the chained runs, None for a built-in policy (it learns nothing)."""
        aids = (
            sorted({aid for t in self.depends for aid in learning_aids(t.config)})
            if self.depends
            else None
        )
        return {
            **self._identity(),
            "algorithm": None,
            "library": None,
            "total_steps": 0,
            "learning_aids": aids,
            "policy": self.arm,
            "env_id": self.env_id,
            "runs": [t.folder_name for t in self.depends],
        }


DISTILL_IGNORED_FIELDS = ("teacher", "out", "resume", "exp_name", "device", "tensorboard")
"""DistillConfig fields left out of a distill trial's id: where it is written, how it talks,
and the teacher's run folder (the id hashes the teacher trial's id instead)."""
DISTILL_NEUTRAL_ADDITIONS: dict[str, Any] = {
    "obstacle_aux_weight": 0.0,
    "obstacle_to_action": False,
    "look_weight": 0.0,
    "counterfactual_boxes": 0,
}
"""DistillConfig fields added after distill trials ran, with the value that distils as before
they existed: left out of the id at that value (as `NEUTRAL_ADDITIONS` for training)."""


@dataclass(frozen=True)
class DistillTrial(_Labelled):
    """A `cfrs distill` run of a state training trial (`teacher`, which must be done first)
    into an RGB-D student, and the student's held-out evaluation: Table 6's end-to-end row.
    The config's teacher is filled in with the teacher trial's run folder when it runs."""

    label: str
    arm: str
    scale: str
    config: DistillConfig
    eval_episodes: int
    teacher: Trial

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def eval_max_steps(self) -> int | None:
        """Step limit of an evaluation episode: the teacher's training episodes' limit."""
        return self.teacher.eval_max_steps

    @property
    def total_steps(self) -> int:
        """Env steps the trial trains by RL: none (DAgger's episodes are counted apart)."""
        return 0

    @property
    def depends(self) -> tuple[Trial, ...]:
        return (self.teacher,)

    def spec(self) -> dict[str, Any]:
        """Everything that shapes the trial's numbers, JSON-able (what the id hashes)."""
        distill = identity_fields(
            config_dict(self.config), DISTILL_IGNORED_FIELDS, DISTILL_NEUTRAL_ADDITIONS
        )
        return {"distill": distill, "teacher": self.teacher.trial_id, "eval": self._held_out()}

    def describe(self) -> dict[str, Any]:
        """What the report says about the trial; learning_aids: distilled, the teacher, and
        the teacher's own (a student is never pure RL)."""
        return {
            **self._identity(),
            "algorithm": "dagger",
            "library": None,
            "total_steps": 0,
            "learning_aids": [
                "distilled",
                f"teacher_{self.teacher.arm}",
                *training_signal_aids(self.config),
                *learning_aids(self.teacher.config),
            ],
            "teacher": self.teacher.folder_name,
            "iterations": self.config.iterations,
            "image_size": self.config.image_size,
        }


@dataclass(frozen=True)
class FineTuneTrial(Trial):
    """A `cfrs train` run that starts from a distill trial's student (`student`, done first)
    and trains it on by RL in the image env (``init_student``, filled in with the student
    trial's run folder when it runs), and its held-out evaluation on the layouts the student
    was judged on: Table 6's RL fine-tuned end-to-end row."""

    student: DistillTrial

    @property
    def depends(self) -> tuple[DistillTrial, ...]:
        return (self.student,)

    def spec(self) -> dict[str, Any]:
        """The training trial's spec with the student trial's id for its student (the id
        hashes no folder)."""
        return {**super().spec(), "student": self.student.trial_id}

    def describe(self) -> dict[str, Any]:
        """As a training trial's; learning_aids: its own, ftstudent, and everything the
        student learned from (a fine-tuned student is never pure RL)."""
        own = [a for a in learning_aids(self.config) if a != FINE_TUNED_STUDENT]
        own.append(FINE_TUNED_STUDENT)  # init_student is filled in only when it runs
        inherited = self.student.describe()["learning_aids"]
        return {
            **super().describe(),
            "learning_aids": [*own, *(a for a in inherited if a not in own)],
            "student": self.student.folder_name,
        }


Planned = Trial | EvalTrial | DistillTrial
"""Any trial of a plan (a `FineTuneTrial` is a `Trial`)."""


def trial_id(spec: dict[str, Any]) -> str:
    """12 hex digits of the SHA-256 of `spec` as canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def load_recipe(configs: Path, name: str) -> TrainConfig:
    path = Path(configs) / name
    if not path.is_file():
        raise ConfigError(f"configs: {path} not found (run from the repository root or set it)")
    return from_dict(TrainConfig, load_toml(TrainConfig, path), source=str(path))


def plan(scale: str, configs: Path = Path("configs")) -> list[Trial]:
    """Every trial of `scale`, in a fixed order: label, then seed, then arm."""
    if scale not in SCALES:
        raise ConfigError(f"scale: {scale!r} is not one of {', '.join(SCALES)}")
    s = SCALES[scale]
    ete = load_recipe(configs, s.ete_recipe)
    trials = []
    for label, (segment, obs_mode) in LABELS.items():
        state = load_recipe(configs, f"cfrs_{segment}.toml")
        if obs_mode == "state":
            base = state
            steps = state.total_steps if s.bs_steps is None else s.bs_steps[segment]
            seeds, episodes = s.bs_seeds, s.eval_episodes
        else:
            # the segment's env, with the state recipe's episode length (the full task's
            # route is three segments long); paper scale: Table 5's 2000
            max_steps = None if scale == "paper" else state.max_episode_steps
            base = dataclasses.replace(
                ete, env_id=SEGMENT_ENVS[segment], max_episode_steps=max_steps
            )
            steps = s.ete_steps or ete.total_steps
            seeds, episodes = s.ete_seeds, s.ete_eval_episodes
        changes = {k: v for k, v in s.changes.items() if obs_mode == "rgbd" or k != "image_size"}
        arms = ARMS if obs_mode == "state" else s.ete_arms
        for seed in seeds:
            for arm in arms:
                config = arm_config(
                    base,
                    arm,
                    **changes,
                    total_steps=steps,
                    seed=seed,
                    final_eval_episodes=0,  # the trial's own evaluation covers 3-7 obstacles
                    progress_bar=False,
                    torch_threads=1,
                    n_envs=1,
                )
                trials.append(Trial(label, arm, scale, config, episodes))
    return trials


# ---- time estimates -------------------------------------------------------------------------

CLUTTER_FACTOR = 0.5
"""Training env steps/s in the cluttered cell over the paper cell's, on the state: the reach
26-32 steps/s beside a second run, the transfer 28, the return 32 (benchmarks/RESULTS.md,
issue 28), against 60 below: every reset draws a layout checked feasible and, with a geodesic
reward route, computes a field per leg."""
TRAIN_RATE = {
    "state": 60.0,
    "rgbd16": 35.0,
    "rgbd": 2.5,
    "clutter": CLUTTER_FACTOR * 60.0,
    "clutter_rgbd": 8.0,
}
"""Env steps/s of one training process on a shared 2-core CPU (benchmarks/RESULTS.md: SBX TD3
47-136 steps/s on the state; SB3 TD3 on RGB-D 39-49 steps/s at 16 x 16 pixels in the cpu
sweep's end-to-end trials, beside one state run; 2.9 at 64 x 64; the cluttered cell at
`CLUTTER_FACTOR` of the state's; RL fine-tuning of a cluttered student at 64 x 64 px with a
state critic 6-11 steps/s beside another run, session 32)."""
ENV_RATE = {
    "state": 800.0,
    "rgbd16": 80.0,
    "rgbd": 30.0,
    "clutter": CLUTTER_FACTOR * 800.0,
    "clutter_rgbd": 20.0,
}
"""Env steps/s before learning_starts (uniform random actions, no gradient steps; a
fine-tuning run's are the student's own, rendered)."""
EVAL_RATE = {"state": 500.0, "rgbd16": 60.0, "rgbd": 25.0}
"""Env steps/s of a deterministic evaluation (policy + env; RGB-D renders three cameras)."""
CLUTTER_EPISODE_S = {
    "reach": 0.4,
    "transfer": 1.0,
    "return": 0.8,
    "full": 2.5,
    "route": 0.05,
    "ompl": 0.2,
}
"""Wall time (s) of one held-out episode in the cluttered cell beside other jobs (layouts
from the disk store): the sweep's trials measured (mean_episode_wall_s of their result.json,
session 35): a trained reach 0.23-0.36 s, a return 0.12-0.83 s; the transfer's longer carry
assumed 1.0 s, a chain of the three 2.5 s; the built-in policies 0.03-0.05 s (route) and
0.06-0.19 s (ompl, on the transfer the slowest)."""
STARTUP_S = {"state": 12.0, "rgbd16": 6.0, "rgbd": 8.0, "clutter": 18.0, "clutter_rgbd": 18.0}
"""Per-trial fixed cost: building the env and learner, JIT compiling SBX (measured: 11 s;
the cluttered cell adds the arm's reachability mask, 4-6 s, for arm_geodesic)."""
EVAL_LENGTH_FRACTION = 0.5
"""Assumed mean evaluation episode length as a fraction of its step limit."""


def _rate_key(trial: Trial) -> str:
    if trial.cell == "cluttered":
        return "clutter" if trial.obs_mode == "state" else "clutter_rgbd"
    if trial.obs_mode == "state":
        return "state"
    return "rgbd16" if trial.config.image_size <= 32 else "rgbd"


DAGGER_EPISODE_S = 1.0
"""Wall time (s) of one DAgger episode of the cluttered reach at 64 x 64 px, teacher and
student acting (the sweep's first student, CE1 seed 0: 400 episodes in 6.7 minutes beside
two other processes, benchmarks/RESULTS.md)."""
DAGGER_SAMPLES_PER_EPISODE = 44
"""Labelled states per DAgger episode of the cluttered reach (17 684 in 400 episodes)."""
STUDENT_FIT_RATE = 650.0
"""Samples/s of the student's regression at 64 x 64 px on one thread (the same run: 25
minutes for its 20 iterations of 5 epochs over the growing buffer)."""
STUDENT_EPISODE_S = 0.7
"""Wall time (s) of one held-out episode of an RGB-D student at 64 x 64 px in the cluttered
cell (the same trial: 1000 episodes and its validations in about 11 minutes)."""


def _distill_seconds(trial: DistillTrial, iterations_done: int = 0) -> float:
    """A distill trial's DAgger iterations left after `iterations_done` (each collects its
    episodes, then fits the whole buffer `epochs` times; counterfactual boxes render, label
    and fit each visited state 1 + K times), its periodic validations among them and its
    held-out evaluation."""
    c = trial.config
    scale = max((c.image_size / 64) ** 2, 0.1)
    per_state = 1 + c.counterfactual_boxes
    left = range(iterations_done, c.iterations)
    collect = len(left) * c.episodes_per_iteration * DAGGER_EPISODE_S * scale * per_state
    samples = c.episodes_per_iteration * DAGGER_SAMPLES_PER_EPISODE * per_state
    fitted = c.epochs * samples * sum(i + 1 for i in left)
    validations = sum(c.eval_every > 0 and (i + 1) % c.eval_every == 0 for i in left)
    evaluate = (validations * c.eval_episodes + trial.eval_episodes) * STUDENT_EPISODE_S * scale
    return STARTUP_S["rgbd"] + collect + fitted * scale / STUDENT_FIT_RATE + evaluate


def estimate_seconds(trial: Planned, steps_done: int = 0) -> float:
    """Wall time left to the trial on one core of a shared 2-core CPU (constants above) once
    `steps_done` env steps are trained (a distill trial: DAgger iterations done; 0: the whole
    trial)."""
    if isinstance(trial, DistillTrial):
        return _distill_seconds(trial, steps_done)
    if isinstance(trial, EvalTrial):
        episode_s = CLUTTER_EPISODE_S["full" if trial.depends else trial.arm]
        return STARTUP_S["clutter"] + trial.eval_episodes * episode_s
    key = _rate_key(trial)
    if key == "clutter":
        eval_s = trial.eval_episodes * CLUTTER_EPISODE_S[trial.segment]
    elif key == "clutter_rgbd":
        eval_s = trial.eval_episodes * STUDENT_EPISODE_S
    else:
        limit = trial.eval_max_steps or 2000
        eval_s = trial.eval_episodes * limit * EVAL_LENGTH_FRACTION / EVAL_RATE[key]
    random_steps = max(min(trial.config.learning_starts, trial.config.total_steps) - steps_done, 0)
    learned_steps = max(trial.config.total_steps - max(steps_done, trial.config.learning_starts), 0)
    train_s = random_steps / ENV_RATE[key] + learned_steps / TRAIN_RATE[key]
    return (STARTUP_S[key] if steps_done == 0 else 0.0) + train_s + eval_s


def makespan(seconds: list[float], workers: int) -> float:
    """Wall time of running jobs of these lengths on `workers` slots, longest first (LPT)."""
    slots = [0.0] * max(workers, 1)
    for s in sorted(seconds, reverse=True):
        slots[slots.index(min(slots))] += s
    return max(slots)
