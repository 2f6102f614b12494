"""Cost terms (Eqs. 2-4): golden values, scalar == array forms, monotonicity, bad parameters."""

import math

import numpy as np
import pytest

from cfrs.rewards import CostModel, CostParams, joint_range_cost, position_cost, safety_cost

LOW = np.full(6, -math.pi)
HIGH = np.full(6, math.pi)


def test_safety_cost_is_eq4():
    p = CostParams(d_safe=0.05, delta=0.01)
    assert safety_cost(0.05, p) == pytest.approx(0.5)
    assert safety_cost(0.06, p) == pytest.approx(1 / (1 + math.e))
    assert safety_cost(0.0, p) == pytest.approx(1 / (1 + math.exp(-5)))
    assert safety_cost(100.0, p) == pytest.approx(0.0, abs=1e-300)  # no overflow
    d = np.linspace(0, 0.3, 301)
    assert (np.diff(safety_cost(d, p)) < 0).all()


def test_joint_range_cost_is_saturated_eq3():
    p = CostParams(sigma=1.0)
    q = np.zeros(6)
    inner = 6 * math.exp(-(math.pi * math.pi))
    assert joint_range_cost(q, LOW, HIGH, p) == pytest.approx(1 - math.exp(-inner))
    q_lim = np.array([math.pi, 0, 0, 0, 0, 0])  # one joint exactly at its limit: inner term 1
    assert joint_range_cost(q_lim, LOW, HIGH, p) == pytest.approx(
        1 - math.exp(-1 - 5 * math.exp(-(math.pi**2)))
    )
    far = np.array([50.0, 0, 0, 0, 0, 0])
    assert joint_range_cost(far, LOW, HIGH, p) == pytest.approx(1.0)
    sweep = np.zeros((200, 6))
    sweep[:, 2] = np.linspace(0, math.pi, 200)
    assert (np.diff(joint_range_cost(sweep, LOW, HIGH, p)) > 0).all()


def test_position_cost():
    p = CostParams(pos_scale=0.002, pos_range=1.5, rotation_weight=0.0)
    L = math.log(1 + 1.5 / 0.002)
    assert position_cost(0.0, 0.0, p) == 0.0
    assert position_cost(1.5, 0.0, p) == pytest.approx(1.0)
    assert position_cost(3.0, 0.0, p) == 1.0
    assert position_cost(0.01, 45.0, p) == pytest.approx(math.log(6) / L)
    # the G peak (0.25) of the partition lies inside the 10 mm success radius
    assert position_cost(0.0085, 0.0, p) == pytest.approx(0.25, abs=0.002)
    p = CostParams(pos_scale=0.002, rotation_weight=0.1)
    e = 0.01 + 0.1 * math.radians(10)
    assert position_cost(0.01, 10.0, p) == pytest.approx(math.log1p(e / 0.002) / L)
    d = np.linspace(0, 1.5, 1000)
    assert (np.diff(position_cost(d, 0.0, p)) > 0).all()


def test_scalar_model_equals_array_forms():
    rng = np.random.default_rng(0)
    p = CostParams(rotation_weight=0.2, sigma=0.7, d_safe=0.04, delta=0.02)
    low, high = -rng.random(6) * 3, rng.random(6) * 3
    model = CostModel(p, low, high)
    for _ in range(200):
        q = rng.uniform(-3.5, 3.5, 6)
        e_pos, e_rot, d = rng.random(), rng.random() * 90, rng.random() * 0.3
        t = model(e_pos, e_rot, q, d)
        assert t.r_pos == pytest.approx(float(position_cost(e_pos, e_rot, p)), abs=1e-14)
        assert t.r_lim == pytest.approx(float(joint_range_cost(q, low, high, p)), abs=1e-14)
        assert t.r_aff == pytest.approx(float(safety_cost(d, p)), abs=1e-14)
        assert 0 <= t.r_pos < 1 and 0 <= t.r_lim <= 1 and 0 < t.r_aff < 1


@pytest.mark.parametrize("field", ["pos_scale", "pos_range", "sigma", "delta"])
def test_bad_params_are_named(field):
    with pytest.raises(ValueError, match=field):
        CostParams(**{field: 0.0})
    with pytest.raises(ValueError, match="low must be below"):
        CostModel(CostParams(), [0.0] * 6, [0.0] * 6)
