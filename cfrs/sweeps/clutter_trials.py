"""The trials of `cfrs reproduce --cell cluttered`: issue 28's experiment in the cluttered cell.

Recipes: ``configs/clutter_{reach,transfer,return}.toml`` (envs ``cfrs/Cluttered*-v0``; phase
goals, the localized state ``obstacles = "nearest"``, the reward measured the way round the
obstacles: ``reward_route`` geodesic on the reach, arm_geodesic on the transfer and the
return). Per segment (CL1 reach, CL2 transfer, CL3 return) and seed of the scale:

- the reward ablation, arms ``urs_pg``, ``ufrs_pg``, ``cfrs_pg``: the recipe with only its
  ``reward`` changed (each keeps the recipe's phase goals and reward route). ``cfrs_pg`` is
  the recipe itself, Table 6's localized CFRS row (the paper's BS row), trained once;
- ``cfrs_pg_all``: the recipe with ``obstacles = "all"`` (the whole obstacle set in the
  state) read through ``set_encoder = "deepsets"`` (an MLP over the set learned nothing),
  Table 6's CFRS row "obstacles all". Where its budget was chosen on validation apart from
  the recipe's (`ALL_OBSTACLES_STEPS`: the reach, 90 % first at 95k against 15-25k), the cpu
  and paper scales train it that long; elsewhere the recipe's budget.

Then, distilled (`trials.DistillTrial`, CE1): per seed an RGB-D student of the reach
(``configs/distill_clutter_reach.toml``), taught by that seed's ``cfrs_pg_all`` reach, which
reads the whole obstacle set (privileged) while the student sees the stacks only in its
three cameras: Table 6's end-to-end row. Learning aids: distilled, and its teacher. Each
student is then trained on by RL (`trials.FineTuneTrial`, CE1 arm ``student_rl``): TD3 on its
three cameras with the cascaded fuzzy reward, from the student
(``configs/ete_finetune_clutter_reach.toml``: a state critic, a cloning term towards the
student), judged on the student's held-out layouts: issue 29's before and after. Learning
aids: the student's, ftstudent, asymcritic.

Then, evaluated only (`trials.EvalTrial`, nothing trained): per seed the full task (CL0) as
the chain of that seed's three ``cfrs_pg`` runs (``cfrs eval --policy chain:REACH,TRANSFER,
RETURN``), and per segment Table 6's floor and ceiling, the blind route follower (``route``)
and OMPL (``ompl``). Every trial is judged on the same held-out layouts at 3-7 obstacles.

Scales: smoke as the paper cell's (200 env steps, tiny networks, 5 episodes); cpu each
recipe's own budget, seeds 0-2, 1000 held-out episodes (200 per obstacle count); paper the
cpu plan with the paper's 5 seeds and 2000 episodes. Table 5's 400 k budget belongs to the
paper's DDPG in the paper's cell and the recipes were chosen at their own budgets, so the
paper scale here means more seeds and episodes, not longer runs.

Pure planning, as `cfrs.sweeps.trials`: nothing here imports a learner or MuJoCo.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from cfrs.configuration import ConfigError, from_dict, load_toml
from cfrs.saved_runs.distill_config import DistillConfig, fine_tune_fit
from cfrs.saved_runs.train_config import TrainConfig
from cfrs.sweeps.trials import (
    CLUTTER_LABELS,
    SCALES,
    DistillTrial,
    EvalTrial,
    FineTuneTrial,
    Planned,
    Trial,
    arm_config,
    load_recipe,
)

ABLATION_ARMS: tuple[str, ...] = ("urs_pg", "ufrs_pg", "cfrs_pg")
"""The reward ablation's arms, in the order of the paper's ranking's reverse (URS < UFRS <
CFRS): each with phase goals and its recipe's reward route."""
LOCALIZED_ARM = "cfrs_pg"
"""The recipe itself: CFRS on the localized state (Table 6's BS row); its runs are chained."""
ALL_OBSTACLES_ARM = "cfrs_pg_all"
"""The recipe with ``obstacles = "all"`` and the SBX DeepSets encoder."""
ALL_OBSTACLES_STEPS: dict[str, int] = {"reach": 100_000}
"""The obstacle-set arm's budget where validation chose one apart from the recipe's
(benchmarks/RESULTS.md, issue 28, session 24)."""
CHAIN_ARM = "chain"
STUDENT_ARM = "student"
"""The RGB-D student distilled from the obstacle-set reach (label CE1)."""
STUDENT_RECIPE = "distill_clutter_reach.toml"
STUDENT_SMOKE: dict[str, object] = {
    "image_size": 16,
    "renderer": "raycast",
    "iterations": 1,
    "episodes_per_iteration": 1,
    "epochs": 1,
    "batch_size": 16,
    "net_arch": (16,),
    "features_dim": 16,
    "buffer_size": 500,
    "eval_every": 0,
}
"""The smoke scale's student: one DAgger episode through tiny depth-only cameras."""
FINETUNE_ARM = "student_rl"
"""The student trained on by RL: TD3 on its three cameras with the cascaded fuzzy reward."""
FINETUNE_RECIPE = "ete_finetune_clutter_reach.toml"
FINETUNE_SMOKE: dict[str, object] = {
    "total_steps": 200,
    "learning_starts": 100,
    "critic_warmup_steps": 50,
    "buffer_size": 200,
    "batch_size": 16,
    "checkpoint_every": 50,
    "eval_every": 0,
    "keep_best": False,
}
"""The smoke scale's fine-tuning: 200 steps from the smoke student, every stage run once."""
BUILTIN_ARMS: tuple[str, ...] = ("route", "ompl")
"""Table 6's floor (the blind route follower) and ceiling (OMPL, which sees the obstacles)."""
CLUTTER_ARMS: tuple[str, ...] = (
    *ABLATION_ARMS,
    ALL_OBSTACLES_ARM,
    STUDENT_ARM,
    FINETUNE_ARM,
    CHAIN_ARM,
    *BUILTIN_ARMS,
)
"""Every arm of the cluttered plan (what `--arms` may name with `--cell cluttered`)."""
FULL_ENV = "cfrs/ClutteredFull-v0"
"""Where a chain runs (it builds the full task in its runs' cell)."""


@dataclass(frozen=True)
class ClutterScale:
    """How big the cluttered cell's experiment is at one of `trials.SCALES`."""

    seeds: tuple[int, ...]
    """Training seeds of every segment and arm (and so of the chains)."""
    eval_episodes: int
    """Held-out episodes per trial (a multiple of 5: the same number per obstacle count)."""
    steps: int | None
    """Env steps of every training trial; None: each recipe's own total_steps."""
    meaning: str
    """What the numbers of this scale mean, printed at the top of the report."""


CLUTTER_SCALES: dict[str, ClutterScale] = {
    "smoke": ClutterScale(
        seeds=(0,),
        eval_episodes=5,
        steps=200,
        meaning="SMOKE SCALE: 200 env steps per run and 5 evaluation episodes. It checks that "
        "the pipeline runs end to end; the numbers mean nothing.",
    ),
    "cpu": ClutterScale(
        seeds=(0, 1, 2),
        eval_episodes=1000,
        steps=None,
        meaning="CPU SCALE: the shipped cluttered recipes at their own budgets (reach 40 k, "
        "transfer 250 k, return 80 k env steps), 3 seeds, 1000 held-out episodes per trial "
        "(200 per obstacle count). Indicative numbers: three seeds decide an ordering only "
        "where they agree.",
    ),
    "paper": ClutterScale(
        seeds=(0, 1, 2, 3, 4),
        eval_episodes=2000,
        steps=None,
        meaning="PAPER SCALE in the cluttered cell: the cpu plan (the recipes at their own "
        "budgets; Table 5's 400 k belongs to the paper's learner in the paper's cell) with "
        "the paper's 5 seeds and 2000 held-out episodes per trial (Section 5.1).",
    ),
}


def student_recipe(configs: Path, teacher: Trial, scale: str) -> DistillConfig:
    """The student of `teacher` at `scale`: the shipped distill recipe with the teacher's
    seed and the teacher trial named (the run folder is filled in when it runs)."""
    path = Path(configs) / STUDENT_RECIPE
    if not path.is_file():
        raise ConfigError(f"configs: {path} not found (run from the repository root or set it)")
    recipe = from_dict(DistillConfig, load_toml(DistillConfig, path), source=str(path))
    changes = STUDENT_SMOKE if scale == "smoke" else {}
    return dataclasses.replace(
        recipe,
        **changes,
        teacher=teacher.folder_name,
        seed=teacher.seed,
        final_eval_episodes=0,  # the trial's own evaluation covers 3-7 obstacles
        exp_name=STUDENT_ARM,
    )


def fine_tune_recipe(configs: Path, student: DistillTrial, scale: str) -> TrainConfig:
    """RL fine-tuning of `student` at `scale`: the shipped recipe with the student's seed and
    every setting its networks fix (image size, widths, renderer, route input), so a smoke
    student fits too; the student's run folder is filled in when it runs."""
    recipe = load_recipe(configs, FINETUNE_RECIPE)
    s = student.config
    return dataclasses.replace(
        recipe,
        **(FINETUNE_SMOKE if scale == "smoke" else {}),
        **fine_tune_fit(s, student.teacher.config.phase_goals),
        seed=s.seed,
        renderer=s.renderer,
        max_episode_steps=student.eval_max_steps,
        final_eval_episodes=0,  # the trial's own evaluation covers 3-7 obstacles
        progress_bar=False,
        torch_threads=1,
        exp_name=FINETUNE_ARM,
    )


def clutter_plan(scale: str, configs: Path = Path("configs")) -> list[Planned]:
    """Every trial of the cluttered cell at `scale`, in a fixed order: the training trials
    (segment, then seed, then arm), the built-in policies per segment, the students per
    seed, the chains per seed."""
    if scale not in CLUTTER_SCALES:
        raise ConfigError(f"scale: {scale!r} is not one of {', '.join(CLUTTER_SCALES)}")
    s = CLUTTER_SCALES[scale]
    changes = {k: v for k, v in SCALES[scale].changes.items() if k != "image_size"}
    training: list[Planned] = []
    builtins: list[Planned] = []
    students: list[Planned] = []
    localized: dict[tuple[str, int], Trial] = {}
    for label, (segment, obs_mode) in CLUTTER_LABELS.items():
        if segment == "full" or obs_mode != "state":  # chained and distilled below
            continue
        recipe = load_recipe(configs, f"clutter_{segment}.toml")
        common = {
            **changes,
            "total_steps": recipe.total_steps if s.steps is None else s.steps,
            "final_eval_episodes": 0,  # the trial's own evaluation covers 3-7 obstacles
            "progress_bar": False,
            "torch_threads": 1,
            "n_envs": 1,
        }
        for seed in s.seeds:
            for arm in ABLATION_ARMS:
                config = arm_config(recipe, arm, seed=seed, **common)
                training.append(Trial(label, arm, scale, config, s.eval_episodes))
                if arm == LOCALIZED_ARM:
                    localized[(segment, seed)] = training[-1]
            steps = common["total_steps"]
            if s.steps is None:
                steps = ALL_OBSTACLES_STEPS.get(segment, steps)
            config = dataclasses.replace(
                arm_config(recipe, LOCALIZED_ARM, seed=seed, **{**common, "total_steps": steps}),
                obstacles="all",
                set_encoder="deepsets",
                exp_name=ALL_OBSTACLES_ARM,
            )
            training.append(Trial(label, ALL_OBSTACLES_ARM, scale, config, s.eval_episodes))
            if segment == "reach":
                teacher = training[-1]
                student = student_recipe(configs, teacher, scale)
                students.append(DistillTrial("CE1", STUDENT_ARM, scale, student,
                                             s.eval_episodes, teacher))  # fmt: skip
                tuned = fine_tune_recipe(configs, students[-1], scale)
                students.append(FineTuneTrial("CE1", FINETUNE_ARM, scale, tuned,
                                              s.eval_episodes, students[-1]))  # fmt: skip
        limit = localized[(segment, s.seeds[0])].eval_max_steps
        for policy in BUILTIN_ARMS:
            builtins.append(EvalTrial(label, policy, scale, recipe.env_id, s.eval_episodes, limit))
    chains: list[Planned] = []
    for seed in s.seeds:
        runs = tuple(localized[(segment, seed)] for segment in ("reach", "transfer", "return"))
        limit = sum(t.eval_max_steps or 0 for t in runs)
        chain = EvalTrial("CL0", CHAIN_ARM, scale, FULL_ENV, s.eval_episodes, limit, seed, runs)
        chains.append(chain)
    return training + builtins + students + chains
