"""`cfrs.sweeps.trials`: the plan of `cfrs reproduce`, trial ids and time estimates."""

import dataclasses
import shutil
from pathlib import Path

import pytest

from cfrs.configuration import ConfigError
from cfrs.sweeps import trials as T

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_the_id_is_a_hash_of_canonical_json():
    # golden: sha256(b'{"a":1,"b":[2,3]}'); key order and spacing must not matter
    assert T.trial_id({"b": [2, 3], "a": 1}) == "efbd0040190f"


@pytest.mark.parametrize(
    ("scale", "count"), [("smoke", 7 * 6 * 1), ("cpu", 3 * 6 * 3 + 4 * 2 * 1), ("paper", 7 * 6 * 5)]
)
def test_every_scale_crosses_labels_arms_and_seeds_with_unique_stable_ids(scale, count):
    first, again = T.plan(scale, CONFIGS), T.plan(scale, CONFIGS)
    assert len(first) == count
    assert [t.trial_id for t in first] == [t.trial_id for t in again]
    assert len({t.trial_id for t in first}) == count
    ete_arms = T.SCALES[scale].ete_arms
    assert {(t.label, t.arm) for t in first} == {
        (lab, a) for lab in T.LABELS for a in (T.ARMS if lab.startswith("BS") else ete_arms)
    }
    for t in first:
        assert t.config.obs_mode == t.obs_mode
        assert t.config.env_id == T.SEGMENT_ENVS[t.segment]
        assert t.config.final_eval_episodes == 0 and t.eval_episodes % 5 == 0
        assert t.config.torch_threads == 1 and not t.config.progress_bar


def test_arms_differ_only_in_reward_and_phase_goals():
    by_key = {}
    for t in T.plan("cpu", CONFIGS):
        by_key.setdefault((t.label, t.seed), []).append(t)
    for group in by_key.values():
        base = T.config_dict(group[0].config)
        for t in group:
            diff = {k for k, v in T.config_dict(t.config).items() if base[k] != v}
            assert diff <= {"reward", "phase_goals", "exp_name"}
        arms = T.ARMS if group[0].obs_mode == "state" else T.SCALES["cpu"].ete_arms
        assert {(t.config.reward, t.config.phase_goals) for t in group} == {
            (a.partition("_")[0], a.endswith("_pg")) for a in arms
        }
    with pytest.raises(ConfigError):
        T.arm_config(group[0].config, "cfrs_x")


def test_baselines_use_the_shipped_state_recipes():
    plan = {(t.label, t.arm): t for t in T.plan("paper", CONFIGS)}
    transfer = plan[("BS2", "cfrs_pg")].config
    assert (transfer.action_mode, transfer.library, transfer.n_steps) == ("tcp_leg", "sbx", 3)
    assert transfer.total_steps == 400_000  # Table 5's budget at paper scale
    ete0 = plan[("ETE0", "cfrs")].config
    assert (ete0.obs_mode, ete0.algorithm, ete0.image_size) == ("rgbd", "ddpg", 84)
    assert ete0.max_episode_steps is None  # Table 5's 2000


def test_the_cpu_scale_trains_the_shipped_recipes_at_their_own_budgets():
    recipes = {s: T.load_recipe(CONFIGS, f"cfrs_{s}.toml") for s in ("reach", "transfer", "return")}
    for t in T.plan("cpu", CONFIGS):
        if t.obs_mode == "state":
            assert t.config.total_steps == recipes[t.segment].total_steps
    assert recipes["transfer"].total_steps == 100_000  # where CFRS+pg converges (55-80 k)


def test_changing_a_config_field_changes_only_the_trials_it_shapes(tmp_path):
    configs = tmp_path / "configs"
    shutil.copytree(CONFIGS, configs)
    before = {t.folder_name: t.trial_id for t in T.plan("smoke", configs)}
    path = configs / "cfrs_return.toml"
    path.write_text(path.read_text().replace("gaussian_sigma = 0.1", "gaussian_sigma = 0.15"))
    after = {t.folder_name.rsplit("__", 1)[0]: t.trial_id for t in T.plan("smoke", configs)}
    changed = {k for k, v in after.items() if v not in before.values()}
    assert changed == {f"BS3__{arm}__0" for arm in T.ARMS}


def test_where_a_run_is_written_is_not_part_of_the_id():
    t = T.plan("smoke", CONFIGS)[0]
    moved = dataclasses.replace(t, config=dataclasses.replace(t.config, out=Path("/elsewhere")))
    assert moved.trial_id == t.trial_id
    seeded = dataclasses.replace(t, config=dataclasses.replace(t.config, seed=7))
    fewer = dataclasses.replace(t, eval_episodes=10)
    assert len({t.trial_id, seeded.trial_id, fewer.trial_id}) == 3


def test_a_field_added_later_hashes_only_when_it_changes_what_is_trained():
    t = T.plan("smoke", CONFIGS)[0]
    assert "align_step_clamp" not in t.spec()["train"]  # at its neutral value: ids as before
    clamped = dataclasses.replace(t, config=dataclasses.replace(t.config, align_step_clamp=True))
    assert clamped.spec()["train"]["align_step_clamp"] is True
    assert clamped.trial_id != t.trial_id


def test_estimates_fit_the_scales_promises():
    smoke = [T.estimate_seconds(t) for t in T.plan("smoke", CONFIGS)]
    cpu = [T.estimate_seconds(t) for t in T.plan("cpu", CONFIGS)]
    assert T.makespan(smoke, 2) <= 10 * 60
    assert 2 * 3600 <= T.makespan(cpu, 2) <= 8 * 3600  # "a working day on 2 cores"
    t = T.plan("smoke", CONFIGS)[0]
    assert T.estimate_seconds(t, t.config.total_steps) < T.estimate_seconds(t, 100)


def test_makespan_schedules_longest_first():
    assert T.makespan([3, 3, 2, 2, 2], 2) == 7  # 3+2+2 | 3+2
    assert T.makespan([5, 1, 1], 4) == 5
    assert T.makespan([], 2) == 0
