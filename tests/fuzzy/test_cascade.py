"""The cascade: phase weights, the continuity bound, the hard switch, batched vs scalar."""

import numpy as np
import pytest

from cfrs.fuzzy import PHASES, CascadedSystem, PhaseSchedule, ScalarCascade, evaluate, load_phase


@pytest.fixture(scope="module")
def cascade():
    return CascadedSystem.paper()


def test_weights_are_a_partition_of_unity_and_pick_the_right_phase():
    sched = PhaseSchedule()
    rng = np.random.default_rng(0)
    w = sched.weights(rng.random(5000), rng.random(5000), rng.random(5000))
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=-1), 1.0, atol=1e-12)
    start, avoid, align = (PHASES.index(p) for p in ("start", "avoid", "align"))
    assert sched.weights(0.0, 1.0, 0.0)[start] == 1.0  # at the segment's start, safe
    assert sched.weights(0.5, 1.0, 0.0)[avoid] == 1.0  # mid-course, safe
    assert sched.weights(0.5, 0.01, 0.0)[align] == 1.0  # at the goal
    assert sched.weights(0.5, 0.01, 1.0)[align] == 1.0  # at the goal, alignment has priority
    assert sched.weights(0.5, 1.0, 0.95)[start] == 1.0  # mid-course but too close: safety rules


@pytest.mark.parametrize("signal", ["progress", "goal_distance", "safety"])
def test_smooth_switching_respects_the_documented_bound(cascade, signal):
    sched = cascade.schedule
    n = 20001
    sweep = np.linspace(0.0, 1.0, n)
    base = {"progress": 0.15, "goal_distance": 0.10, "safety": 0.5}
    rng = np.random.default_rng(1)
    bound = sched.max_slope()[signal] * (sweep[1] - sweep[0])
    for _ in range(20):  # random fixed costs; the safety sweep drives r_aff through `safety`
        costs = {n_: float(v) for n_, v in zip(cascade.inputs, rng.random(3), strict=True)}
        sig = {**base, signal: sweep}
        out = cascade.evaluate(costs, sig["progress"], sig["goal_distance"], sig["safety"])
        jumps = np.abs(np.diff(out.reward))
        assert jumps.max() <= bound * (1 + 1e-9)
        spread = out.per_phase["reward"].max(-1) - out.per_phase["reward"].min(-1)
        assert (jumps <= spread[1:] * bound + 1e-12).all()


def test_hard_switching_jumps(cascade):
    hard = CascadedSystem(cascade.systems, PhaseSchedule(switching="hard"))
    d = np.linspace(0.0, 0.3, 3001)
    # r_aff M, r_lim G, r_pos M: Table 3 (avoid) gives r_t G then reward G (0.75);
    # Table 4 (align) gives r_t M then reward M (0.5).
    costs = {"r_aff": 0.5, "r_lim": 0.25, "r_pos": 0.5}
    jumps = np.abs(np.diff(hard.evaluate(costs, 0.5, d, 0.0).reward))
    smooth = np.abs(np.diff(cascade.evaluate(costs, 0.5, d, 0.0).reward))
    assert jumps.max() > 10 * smooth.max()
    assert jumps.max() == pytest.approx(0.25, abs=1e-9)


def test_each_phase_alone_equals_its_rule_base(cascade):
    x = {n: np.random.default_rng(2).random(200) for n in cascade.inputs}
    signals = {"start": (0.0, 1.0, 0.0), "avoid": (0.6, 1.0, 0.0), "align": (0.9, 0.0, 0.0)}
    for phase, (p, d, s) in signals.items():
        out = cascade.evaluate(x, p, d, s)
        np.testing.assert_allclose(out.reward, evaluate(load_phase(phase), x).output, atol=1e-15)
        assert (out.phase == PHASES.index(phase)).all()
        assert out.per_phase["r_t"].shape == (200, 3)


def test_safety_defaults_to_r_aff(cascade):
    x = {"r_aff": np.array([0.0, 0.95]), "r_lim": 0.1, "r_pos": 0.5}
    out = cascade.evaluate(x, progress=0.6, goal_distance=1.0)
    assert list(out.phase) == [PHASES.index("avoid"), PHASES.index("start")]


@pytest.mark.parametrize("form", ["centroid", "weighted"])
def test_scalar_cascade_equals_batched(cascade, form):
    rng = np.random.default_rng(3)
    n = 400
    x = {name: rng.random(n) for name in cascade.inputs}
    prog, dist = rng.random(n), rng.random(n) * 0.3
    batch = cascade.evaluate(x, prog, dist, form=form)
    sc = ScalarCascade(cascade, form)
    for k in range(n):
        reward, w, _ = sc(
            *(x[name][k] for name in cascade.inputs), progress=prog[k], goal_distance=dist[k]
        )
        assert abs(reward - batch.reward[k]) < 1e-12
        np.testing.assert_allclose(w, batch.weights[k], atol=1e-14)


def test_bad_schedules_and_signals(cascade):
    with pytest.raises(ValueError, match="start_width"):
        PhaseSchedule(start_width=0.0)
    with pytest.raises(ValueError, match="switching"):
        PhaseSchedule(switching="sudden")
    with pytest.raises(ValueError, match="'goal_distance' contains NaN"):
        cascade.evaluate({"r_aff": 0.1, "r_lim": 0.1, "r_pos": 0.1}, 0.5, np.nan)
    with pytest.raises(ValueError, match="in that order"):
        CascadedSystem({"avoid": load_phase("avoid")})
