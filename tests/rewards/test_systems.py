"""URS / UFRS / CFRS: terms, terminal bonus and penalty, no reward pays stalling."""

import itertools

import numpy as np
import pytest

from cfrs.fuzzy import PhaseSchedule
from cfrs.rewards import CostParams, CostTerms, RewardConfig, RewardSystem, position_cost


def terms(e_pos, r_aff=0.01, r_lim=0.05, e_rot=0.0):
    e_pose = e_pos
    r_pos = float(position_cost(e_pose, 0.0, CostParams(rotation_weight=0.0)))
    return CostTerms(e_pos, e_rot, r_pos, r_lim, r_aff, 0.2, e_pose)


def rollout(system: RewardSystem, errors, success_at_end: bool) -> float:
    system.reset(terms(errors[0]))
    total = 0.0
    for i, e in enumerate(errors[1:]):
        last = i == len(errors) - 2
        r, parts = system(terms(e), success=success_at_end and last, collision=False)
        total += r
        assert set(parts) >= {"step", "terminal", "goodness", "progress"}
    return total


@pytest.mark.parametrize("kind", ["urs", "ufrs", "cfrs"])
@pytest.mark.parametrize("shaping", ["offset", "potential"])
@pytest.mark.parametrize("form", ["weighted", "centroid"])
def test_standing_still_earns_less_than_reaching_the_goal(kind, shaping, form):
    cfg = RewardConfig(kind=kind, shaping=shaping, form=form)
    # a 150-step straight approach from 0.7 m ending in success vs 2000 steps standing still
    reach = rollout(RewardSystem(cfg), list(np.linspace(0.7, 0.005, 151)), True)
    stall = rollout(RewardSystem(cfg), [0.7] * 2001, False)
    assert reach > stall + 1.0


def test_cfrs_logs_phase_weights_that_follow_the_path():
    system = RewardSystem(RewardConfig(kind="cfrs"))
    system.reset(terms(0.7))
    _, start = system(terms(0.69), False, False)
    _, mid = system(terms(0.35), False, False)
    _, end = system(terms(0.02), False, False)
    assert start["w_start"] == 1.0 and mid["w_avoid"] == 1.0 and end["w_align"] == 1.0
    _, close = system(terms(0.35, r_aff=0.95), False, False)
    assert close["w_start"] == 1.0  # safety override
    assert sum(mid[f"w_{p}"] for p in ("start", "avoid", "align")) == pytest.approx(1.0)


def test_terminal_terms_and_offset_scale():
    cfg = RewardConfig(kind="ufrs", success_bonus=7.0, collision_penalty=3.0, shaping="offset")
    system = RewardSystem(cfg)
    system.reset(terms(0.5))
    r, parts = system(terms(0.4), success=False, collision=True)
    assert parts["terminal"] == -3.0 and r == pytest.approx(parts["step"] - 3.0)
    assert -1.0 <= parts["step"] <= 0.0
    r, parts = system(terms(0.0), success=True, collision=False)
    assert parts["terminal"] == 7.0


def test_urs_is_eq2():
    system = RewardSystem(RewardConfig(kind="urs", success_bonus=0.0, shaping="offset"))
    system.reset(terms(0.5))
    r, _ = system(terms(0.3), False, False)
    assert r == pytest.approx(-0.3)


def test_potential_shaping_numbers():
    cfg = RewardConfig(kind="urs", potential_scale=10.0, gamma=0.99)
    system = RewardSystem(cfg)
    system.reset(terms(0.5))
    r, parts = system(terms(0.3), False, False)
    assert r == pytest.approx(10 * (0.99 * 1.2 - 1.0))
    assert parts["goodness"] == pytest.approx(1.2)
    r, _ = system(terms(0.3), False, False)  # standing still costs (gamma - 1) k G
    assert r == pytest.approx(10 * (0.99 - 1) * 1.2)
    # no reward kind pays a collision: an early crash returns less than standing still
    for kind in ("urs", "ufrs", "cfrs"):
        crash = RewardSystem(RewardConfig(kind=kind))
        crash.reset(terms(0.7))
        r_crash, _ = crash(terms(0.69), False, True)
        assert r_crash < -9.0


def test_default_shaping_pays_nothing_for_time_anywhere():
    # gamma = 1: standing still earns 0 near the goal and far from it, for every reward kind,
    # so hovering next to the goal is never worse than stalling far away (it was with 0.99)
    for kind in ("urs", "ufrs", "cfrs"):
        for e in (0.8, 0.05, 0.012):
            system = RewardSystem(RewardConfig(kind=kind))
            system.reset(terms(e))
            r, parts = system(terms(e), False, False)
            assert r == 0.0 and parts["step"] == 0.0
    # a round trip away and back nets exactly zero
    system = RewardSystem(RewardConfig(kind="cfrs"))
    system.reset(terms(0.3))
    total = sum(system(terms(e), False, False)[0] for e in (0.5, 0.7, 0.4, 0.3))
    assert total == pytest.approx(0.0, abs=1e-12)


def test_better_state_earns_more_in_the_monotone_form():
    for kind in ("ufrs", "cfrs"):
        system = RewardSystem(RewardConfig(kind=kind))
        system.reset(terms(0.6))
        rs = [system(terms(e), False, False)[0] for e in (0.5, 0.4, 0.3, 0.2)]
        assert all(b > a for a, b in itertools.pairwise(rs))


def test_bad_configs():
    with pytest.raises(ValueError, match="unknown reward 'sparse'"):
        RewardConfig(kind="sparse")
    with pytest.raises(ValueError, match="shaping"):
        RewardConfig(shaping="bonus")
    with pytest.raises(ValueError, match="gamma"):
        RewardConfig(gamma=0.0)
    with pytest.raises(ValueError, match="switching"):
        RewardConfig(schedule=PhaseSchedule(switching="x"))
