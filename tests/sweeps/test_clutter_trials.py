"""`cfrs.sweeps.clutter_trials`: the plan of `cfrs reproduce --cell cluttered`, and the paper
cell's plan left exactly as it was."""

import dataclasses
import shutil
from collections import Counter
from pathlib import Path

import pytest

from cfrs.configuration import ConfigError
from cfrs.saved_runs.train_config import config_dict
from cfrs.sweeps import clutter_trials as C
from cfrs.sweeps import reproduce as R
from cfrs.sweeps import trials as T

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
SEGMENTS = ("reach", "transfer", "return")
ROUTES = {"reach": "geodesic", "transfer": "arm_geodesic", "return": "arm_geodesic"}


@pytest.fixture(scope="module")
def cpu_plan():
    return C.clutter_plan("cpu", CONFIGS)


def test_the_paper_cells_plan_and_ids_are_unchanged():
    # golden ids of the code before the cluttered cell (benchmarks/reproduce_cpu.md has the
    # cpu ones): a field or option added since must leave every paper trial where it was
    golden = {
        ("cpu", "BS1", "urs", 0): "b3d2c6ec19cc",
        ("cpu", "BS2", "cfrs_pg", 2): "96347c0bad28",
        ("cpu", "ETE0", "cfrs_pg", 0): "12f6c3f1a7aa",
        ("smoke", "BS1", "urs", 0): "a502f7cd3d8f",
        ("paper", "BS1", "urs", 0): "2767045dbdc2",
    }
    for (scale, label, arm, seed), trial_id in golden.items():
        t = next(
            t for t in T.plan(scale, CONFIGS) if (t.label, t.arm, t.seed) == (label, arm, seed)
        )
        assert t.trial_id == trial_id
    default = R.ReproduceConfig(scale="cpu", configs=CONFIGS)
    assert default.cell == "paper" and default.out == Path("runs/reproduce")
    assert [t.trial_id for t in R.selected_plan(default)] == [
        t.trial_id for t in T.plan("cpu", CONFIGS)
    ]
    for t in T.plan("paper", CONFIGS):  # every field added later sits at its neutral value
        assert t.cell == "paper" and not set(T.NEUTRAL_ADDITIONS) & set(t.spec()["train"])


def test_the_cpu_plan_has_exactly_the_issues_trials(cpu_plan):
    kind = {T.EvalTrial: "eval", T.DistillTrial: "distill", T.Trial: "train",
            T.FineTuneTrial: "fine-tune"}  # fmt: skip
    kinds = Counter((kind[type(t)], t.segment, t.arm, t.seed) for t in cpu_plan)
    train = {("train", s, a, seed): 1 for s in SEGMENTS for a in (*C.ABLATION_ARMS, "cfrs_pg_all")
             for seed in (0, 1, 2)}  # fmt: skip
    chains = {("eval", "full", "chain", seed): 1 for seed in (0, 1, 2)}
    builtins = {("eval", s, p, None): 1 for s in SEGMENTS for p in ("route", "ompl")}
    students = {("distill", "reach", "student", seed): 1 for seed in (0, 1, 2)}
    tuned = {("fine-tune", "reach", "student_rl", seed): 1 for seed in (0, 1, 2)}
    assert kinds == Counter({**train, **chains, **builtins, **students, **tuned})
    assert len(cpu_plan) == 36 + 3 + 6 + 3 + 3 == len({t.trial_id for t in cpu_plan})
    assert {t.eval_episodes for t in cpu_plan} == {1000}  # 200 per obstacle count
    labels = {(t.segment, t.obs_mode): t.label for t in cpu_plan}
    assert labels == {("reach", "state"): "CL1", ("transfer", "state"): "CL2",
                      ("return", "state"): "CL3", ("full", "state"): "CL0",
                      ("reach", "rgbd"): "CE1"}  # fmt: skip


def test_a_student_distils_its_seeds_obstacle_set_reach(cpu_plan):
    training = {t.trial_id: t for t in cpu_plan if isinstance(t, T.Trial)}
    students = [t for t in cpu_plan if isinstance(t, T.DistillTrial)]
    recipe = C.student_recipe(CONFIGS, students[0].teacher, "cpu")
    for student in students:
        (teacher,) = student.depends
        assert training[teacher.trial_id] is teacher  # trained once, in the plan
        assert (teacher.label, teacher.arm, teacher.seed) == ("CL1", "cfrs_pg_all", student.seed)
        assert student.config == dataclasses.replace(
            recipe, seed=student.seed, teacher=teacher.folder_name
        )
        assert student.config.env_id == teacher.config.env_id == "cfrs/ClutteredReach-v0"
        assert student.eval_max_steps == teacher.config.max_episode_steps == 200
        assert student.total_steps == 0 and student.config.final_eval_episodes == 0
        spec = student.spec()
        assert spec["teacher"] == teacher.trial_id and "teacher" not in spec["distill"]
        assert spec["eval"]["episodes"] == 1000
        aids = student.describe()["learning_aids"]
        assert aids == [
            "distilled", "teacher_cfrs_pg_all", "obstacle_aux", "counterfactual_boxes"
        ]  # its teacher: pure RL  # fmt: skip
        assert student.folder_name == f"CE1__student__{student.seed}__{student.trial_id}"
    assert len({s.trial_id for s in students}) == 3


def test_a_fine_tuning_trains_its_seeds_student_on_by_rl(cpu_plan):
    students = {t.trial_id: t for t in cpu_plan if isinstance(t, T.DistillTrial)}
    tuned = [t for t in cpu_plan if isinstance(t, T.FineTuneTrial)]
    recipe = T.load_recipe(CONFIGS, C.FINETUNE_RECIPE)
    assert (recipe.total_steps, recipe.asymmetric, recipe.student_bc_weight) == (10_000, True, 1.0)
    order = [t.trial_id for t in cpu_plan]
    for t in tuned:
        (student,) = t.depends
        assert students[student.trial_id] is student and student.seed == t.seed
        assert order.index(student.trial_id) < order.index(t.trial_id)
        # the recipe with the student's seed; every network setting already the student's
        planned = dataclasses.replace(
            recipe, seed=t.seed, final_eval_episodes=0, progress_bar=False, torch_threads=1,
            exp_name="student_rl",
        )  # fmt: skip
        assert t.config == planned and t.config.init_student is None
        assert (t.config.image_size, t.config.features_dim) == (student.config.image_size, 256)
        assert t.eval_max_steps == student.eval_max_steps == 200
        spec = t.spec()
        assert spec["student"] == student.trial_id and "init_student" not in spec["train"]
        aids = t.describe()["learning_aids"]
        assert aids == ["asymcritic", "ftstudent", "distilled", "teacher_cfrs_pg_all",
                        "obstacle_aux", "counterfactual_boxes"]  # fmt: skip
        assert t.folder_name == f"CE1__student_rl__{t.seed}__{t.trial_id}"
    assert len({t.trial_id for t in tuned}) == 3
    smoke = next(t for t in C.clutter_plan("smoke", CONFIGS) if isinstance(t, T.FineTuneTrial))
    (student,) = smoke.depends  # a smoke fine-tuning fits the smoke student's tiny networks
    assert (smoke.config.image_size, smoke.config.renderer) == (16, "raycast")
    assert smoke.config.net_arch == student.config.net_arch == (16,)
    assert smoke.config.features_dim == 16 and smoke.total_steps == 200


def test_a_training_trial_is_its_recipe_with_only_reward_or_obstacles_changed(cpu_plan):
    for t in cpu_plan:
        if not isinstance(t, T.Trial) or isinstance(t, T.FineTuneTrial):
            continue
        recipe = T.load_recipe(CONFIGS, f"clutter_{t.segment}.toml")
        c = t.config
        assert c.env_id == f"cfrs/Cluttered{t.segment.capitalize()}-v0" == recipe.env_id
        assert c.phase_goals and c.reward_route == ROUTES[t.segment] == recipe.reward_route
        budget = recipe.total_steps  # the cpu scale: the recipe's own budget, or the set's
        if t.arm == "cfrs_pg_all":
            budget = C.ALL_OBSTACLES_STEPS.get(t.segment, budget)
        assert c.total_steps == budget
        as_planned = dataclasses.replace(
            recipe, seed=t.seed, final_eval_episodes=0, progress_bar=False, torch_threads=1,
            n_envs=1,
        )  # fmt: skip
        want, have = config_dict(as_planned), config_dict(c)
        differ = {k for k in want if want[k] != have[k]} - {"exp_name", "total_steps"}
        if t.arm == "cfrs_pg_all":
            assert differ == {"obstacles", "set_encoder"} and c.obstacles == "all"
            assert c.set_encoder == "deepsets" and c.reward == "cfrs"
        else:
            assert differ <= {"reward"} and c.reward == t.arm.removesuffix("_pg")
            assert c.obstacles == "nearest"
        assert c.learning_starts == recipe.learning_starts and not T.learning_aids(c)


def test_the_chain_drives_its_seeds_cfrs_runs_and_trains_none_of_its_own(cpu_plan):
    training = {t.trial_id: t for t in cpu_plan if isinstance(t, T.Trial)}
    chains = [t for t in cpu_plan if t.arm == "chain"]
    for chain in chains:
        assert [d.segment for d in chain.depends] == list(SEGMENTS)
        assert all(d.arm == "cfrs_pg" and d.seed == chain.seed for d in chain.depends)
        assert all(training[d.trial_id] is d for d in chain.depends)  # trained once, in the plan
        assert chain.eval_max_steps == 200 + 300 + 200 and chain.total_steps == 0
        assert chain.env_id == "cfrs/ClutteredFull-v0"
        assert chain.spec()["eval"]["runs"] == [d.trial_id for d in chain.depends]
        assert chain.describe()["learning_aids"] == []
    route = next(t for t in cpu_plan if (t.label, t.arm) == ("CL2", "route"))
    assert (route.env_id, route.eval_max_steps, route.seed) == (
        "cfrs/ClutteredTransfer-v0",
        300,
        None,
    )
    assert route.folder_name == f"CL2__route__-__{route.trial_id}"
    ompl = next(t for t in cpu_plan if (t.label, t.arm) == ("CL2", "ompl"))
    assert (
        ompl.spec()["eval"]["planner"] == "rrtconnect" and route.describe()["learning_aids"] is None
    )


def test_a_changed_recipe_renews_its_trials_and_the_chains_that_use_them(tmp_path):
    configs = tmp_path / "configs"
    shutil.copytree(CONFIGS, configs)
    before = {
        t.folder_name.rsplit("__", 1)[0]: t.trial_id for t in C.clutter_plan("smoke", configs)
    }
    path = configs / "clutter_transfer.toml"
    path.write_text(path.read_text().replace("gaussian_sigma = 0.1", "gaussian_sigma = 0.15"))
    after = {t.folder_name.rsplit("__", 1)[0]: t.trial_id for t in C.clutter_plan("smoke", configs)}
    changed = {k for k in after if after[k] != before[k]}
    arms = (*C.ABLATION_ARMS, "cfrs_pg_all")
    assert changed == {f"CL2__{arm}__0" for arm in arms} | {"CL0__chain__0"}
    path = configs / "clutter_reach.toml"  # the students' teacher is a reach run
    path.write_text(path.read_text().replace("gaussian_sigma = 0.1", "gaussian_sigma = 0.15"))
    again = {t.folder_name.rsplit("__", 1)[0]: t.trial_id for t in C.clutter_plan("smoke", configs)}
    changed = {k for k in again if again[k] != after[k]}
    ete = {"CE1__student__0", "CE1__student_rl__0"}  # the student, and the RL from it
    assert changed == {f"CL1__{arm}__0" for arm in arms} | {"CL0__chain__0", *ete}
    path = configs / "distill_clutter_reach.toml"  # the student's own recipe: the student alone
    path.write_text(path.read_text().replace("beta_decay = 0.5", "beta_decay = 0.6"))
    last = {t.folder_name.rsplit("__", 1)[0]: t.trial_id for t in C.clutter_plan("smoke", configs)}
    assert {k for k in last if last[k] != again[k]} == ete
    path = configs / "ete_finetune_clutter_reach.toml"  # the fine-tuning's: that trial alone
    path.write_text(path.read_text().replace("gaussian_sigma = 0.05", "gaussian_sigma = 0.1"))
    tuned = {t.folder_name.rsplit("__", 1)[0]: t.trial_id for t in C.clutter_plan("smoke", configs)}
    assert {k for k in tuned if tuned[k] != last[k]} == {"CE1__student_rl__0"}


def test_the_scales_of_the_cluttered_cell():
    smoke = C.clutter_plan("smoke", CONFIGS)
    assert len(smoke) == 12 + 1 + 6 + 1 + 1
    assert {t.total_steps for t in smoke if isinstance(t, T.Trial)} == {200}
    assert {t.eval_max_steps for t in smoke} == {40, 120}  # the smoke scale's episodes
    (student,) = (t for t in smoke if isinstance(t, T.DistillTrial))
    assert (student.config.iterations, student.config.image_size) == (1, 16)
    assert student.config.renderer == "raycast"
    paper = C.clutter_plan("paper", CONFIGS)  # the cpu plan with 5 seeds and 2000 episodes
    assert len(paper) == 3 * 4 * 5 + 5 + 6 + 5 + 5 and {t.eval_episodes for t in paper} == {2000}
    transfer = {t.total_steps for t in paper if t.segment == "transfer" and isinstance(t, T.Trial)}
    assert transfer == {250_000}  # the recipe's budget, not Table 5's 400 k
    with pytest.raises(ConfigError, match="'huge' is not one of smoke, cpu, paper"):
        C.clutter_plan("huge", CONFIGS)


def test_estimates_use_the_cluttered_rates(cpu_plan):
    reach = next(t for t in cpu_plan if (t.label, t.arm, t.seed) == ("CL1", "cfrs_pg", 0))
    # 18 s start, 2000 random steps at 400/s, 38 000 learned at 30/s, 1000 episodes at 0.4 s
    assert T.estimate_seconds(reach) == pytest.approx(18 + 2000 / 400 + 38_000 / 30 + 400)
    chain = next(t for t in cpu_plan if t.arm == "chain")
    assert T.estimate_seconds(chain) == pytest.approx(18 + 1000 * 2.5)
    ompl = next(t for t in cpu_plan if t.arm == "ompl")
    assert T.estimate_seconds(ompl) == pytest.approx(18 + 1000 * 0.2)
    student = next(t for t in cpu_plan if t.arm == "student")
    c = student.config  # 64 x 64 px: 20 x 20 episodes of 1 s; 5 fits of 880 i samples; each
    # visited state labelled twice (a counterfactual each): twice the collection and the fits
    assert (c.iterations, c.episodes_per_iteration, c.epochs, c.image_size) == (20, 20, 5, 64)
    assert c.counterfactual_boxes == 1
    fitted = 2 * 5 * 880 * sum(range(1, 21)) / 650
    evaluations = (10 * c.eval_episodes + 1000) * 0.7
    assert T.estimate_seconds(student) == pytest.approx(8 + 2 * 400 + fitted + evaluations)
    # 15 iterations done: 5 to collect and fit (16-20), 3 validations (after 16, 18, 20)
    fitted = 2 * 5 * 880 * sum(range(16, 21)) / 650
    left = 8 + 2 * 100 + fitted + (3 * c.eval_episodes + 1000) * 0.7
    assert T.estimate_seconds(student, 15) == pytest.approx(left)
    assert T.estimate_seconds(student, 20) == pytest.approx(8 + 1000 * 0.7)  # adopted: its eval
    tuned = next(t for t in cpu_plan if t.arm == "student_rl")
    # 18 s start, 1000 of the student's own steps at 20/s, 9000 learned at 8/s, 1000 episodes
    assert T.estimate_seconds(tuned) == pytest.approx(18 + 1000 / 20 + 9000 / 8 + 1000 * 0.7)
    assert T.estimate_seconds(tuned, 10_000) == pytest.approx(1000 * 0.7)  # adopted: its eval
    total = [T.estimate_seconds(t) for t in cpu_plan]
    assert 25 * 3600 <= T.makespan(total, 2) <= 35 * 3600  # more than a day on 2 cores


def test_the_cell_option_is_checked_and_picks_its_own_folder():
    assert R.ReproduceConfig(cell="cluttered").out == Path("runs/reproduce_clutter")
    with pytest.raises(ConfigError, match="cell: 'attic' is not one of paper, cluttered"):
        R.ReproduceConfig(cell="attic")
    with pytest.raises(ConfigError, match=r"labels: unknown \['BS1'\] in the cluttered cell"):
        R.ReproduceConfig(cell="cluttered", labels=("BS1",))
    with pytest.raises(ConfigError, match=r"arms: unknown \['chain'\] in the paper cell"):
        R.ReproduceConfig(arms=("chain",))
    cfg = R.ReproduceConfig(cell="cluttered", scale="cpu", configs=CONFIGS, labels=("CL0",))
    chosen = R.selected_plan(cfg)  # the chains bring the runs they chain
    assert Counter(t.arm for t in chosen) == {"chain": 3, "cfrs_pg": 9}


@pytest.mark.skipif(
    shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout"
)
def test_git_keeps_the_models_that_dependents_need_and_no_replay_buffer(cpu_plan):
    """benchmarks/reproduce_clutter_cpu/trials/.gitignore: of every chained run (CL0) and
    teacher (CE1) git keeps config.toml and model.zip, of a student its weights; checkpoints,
    logs and the ablation's URS and UFRS models stay on the machine."""
    import subprocess

    trials = ROOT / "benchmarks" / "reproduce_clutter_cpu" / "trials"
    needed = {d.folder_name for t in cpu_plan for d in t.depends if d.arm != "student"}
    assert needed and all("__cfrs_pg" in name for name in needed)

    def ignored(path: str) -> bool:
        rel = (trials / path).relative_to(ROOT)
        run = subprocess.run(["git", "check-ignore", "-q", str(rel)], cwd=ROOT, check=False)
        return run.returncode == 0

    for name in needed:
        assert not ignored(f"{name}/Run__x/model.zip") and not ignored(f"{name}/Run__x/config.toml")
        assert ignored(f"{name}/Run__x/checkpoints/step_10000.zip")
        assert ignored(f"{name}/Run__x/metrics.jsonl") and ignored(f"{name}/.lock")
    students = [t.folder_name for t in cpu_plan if t.arm == "student"]
    ablation = [t.folder_name for t in cpu_plan if t.arm in ("urs_pg", "ufrs_pg")]
    assert len(students) == 3 and len(ablation) == 18
    for name in students:  # what a fine-tuning on the next machine starts from
        assert not ignored(f"{name}/Run__x/student.npz")
        assert not ignored(f"{name}/Run__x/config.toml")
    for name in (t.folder_name for t in cpu_plan if t.arm == "student_rl"):  # 11 MB a model
        assert not ignored(f"{name}/Run__x/config.toml") and ignored(f"{name}/Run__x/model.zip")
    for name in ablation:
        assert ignored(f"{name}/Run__x/model.zip") and ignored(f"{name}/Run__x/config.toml")
        assert not ignored(f"{name}/result.json") and not ignored(f"{name}/trial.json")
