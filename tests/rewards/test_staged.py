"""The staged potential of phase goals: per-leg r_pos scale, latched rule bases, Phi."""

import math

import pytest

from cfrs.envs.tasks import SAFE_HIGH, SAFE_LOW
from cfrs.fuzzy import PhaseSchedule, ScalarEvaluator, load_phase
from cfrs.rewards import (
    URS_RANGE,
    CostModel,
    CostParams,
    Leg,
    RewardConfig,
    RewardSystem,
    leg_position_scale,
)


def test_leg_scale_puts_the_ends_and_the_tolerance_where_documented():
    knee, log_range = leg_position_scale(0.09, 0.01)
    assert knee == pytest.approx(1e-4 / 0.07)  # tol^2 / (L - 2 tol)
    r = lambda e: math.log1p(e / knee) / log_range  # noqa: E731
    assert r(0.09) == pytest.approx(1.0)
    assert r(0.01) == pytest.approx(0.5)
    assert r(0.0) == 0.0
    # Short legs are rated as 2.5 tolerances long; bad input is named.
    assert leg_position_scale(0.01, 0.03) == leg_position_scale(0.075, 0.03)
    with pytest.raises(ValueError, match="tolerance"):
        leg_position_scale(0.1, 0.0)


def test_cost_model_takes_the_leg_scale():
    model = CostModel(CostParams(rotation_weight=0.0), SAFE_LOW, SAFE_HIGH)
    q = (SAFE_LOW + SAFE_HIGH) / 2
    plain = model(0.01, 0.0, q, 0.3)
    leg = model(0.01, 0.0, q, 0.3, leg_position_scale(0.09, 0.01))
    assert plain.r_pos == pytest.approx(math.log1p(5) / math.log1p(750))
    assert leg.r_pos == pytest.approx(0.5)
    assert (leg.r_lim, leg.r_aff) == (plain.r_lim, plain.r_aff)


def test_latched_weights_pick_the_phase_and_keep_the_safety_switch():
    s = PhaseSchedule()
    assert s.latched_weights("start", 0.9) == (1.0, 0.0, 0.0)
    assert s.latched_weights("align", 0.9) == (0.0, 0.0, 1.0)
    assert s.latched_weights("avoid", 0.0) == (0.0, 1.0, 0.0)
    assert s.latched_weights("avoid", 1.0) == (1.0, 0.0, 0.0)
    w = s.latched_weights("avoid", 0.5)
    assert w == pytest.approx((0.5, 0.5, 0.0)) and sum(w) == pytest.approx(1.0)
    hard = PhaseSchedule(switching="hard")
    assert hard.latched_weights("avoid", 0.51) == (1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown phase 'lift'"):
        s.latched_weights("lift", 0.0)


def terms_at(r_pos, r_aff=0.0, r_lim=0.1, e=0.1):
    from cfrs.rewards import CostTerms

    return CostTerms(e, 0.0, r_pos, r_lim, r_aff, 0.3, e)


@pytest.mark.parametrize("kind", ["urs", "ufrs", "cfrs"])
def test_the_staged_potential_steps_by_g_max_per_goal_and_never_drops(kind):
    system = RewardSystem(RewardConfig(kind=kind))
    g_max = URS_RANGE if kind == "urs" else 1.0
    assert system.max_goodness == g_max
    segment = terms_at(0.8, e=0.8)
    near = Leg(0, "start", terms_at(0.5, e=0.03))  # at goal 0's tolerance
    far = Leg(1, "avoid", terms_at(1.0, e=1.2))  # start of the next, long leg
    phi_near = system.potential(segment, near)[0]
    phi_far = system.potential(segment, far)[0]
    assert phi_far >= phi_near  # passing a goal never lowers Phi
    assert g_max <= phi_far <= 2 * g_max


def test_cfrs_rates_each_leg_with_its_phase_rule_base():
    system = RewardSystem(RewardConfig(kind="cfrs"))
    x = terms_at(0.4, r_aff=0.01, r_lim=0.1)
    for k, phase in enumerate(("start", "avoid", "align")):
        ev = ScalarEvaluator(load_phase(phase), form="weighted")
        expected = ev(x.r_aff, x.r_lim, x.r_pos)[1]
        phi, parts = system.potential(x, Leg(k, phase, x))
        assert parts["leg_goodness"] == pytest.approx(expected, abs=1e-12)
        assert phi == pytest.approx(k + expected, abs=1e-12)


def test_the_step_reward_is_k_times_the_change_of_phi():
    system = RewardSystem(RewardConfig(kind="ufrs"))
    seg = terms_at(0.8)
    system.reset(seg, Leg(0, "start", terms_at(0.7)))
    r1, p1 = system(seg, False, False, Leg(0, "start", terms_at(0.6)))
    r2, p2 = system(seg, False, False, Leg(1, "avoid", terms_at(0.95)))
    ev = ScalarEvaluator(load_phase("avoid"), form="weighted")
    g = lambda rp: ev(0.0, 0.1, rp)[1]  # noqa: E731
    assert r1 == pytest.approx(10 * (g(0.6) - g(0.7)))
    assert r2 == pytest.approx(10 * (1 + g(0.95) - g(0.6)))
    assert r2 > 0
