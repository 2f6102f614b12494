"""`cfrs.evaluation.stats`: Wilson intervals (by hand and against SciPy), episode summaries."""

import pytest
from scipy.stats import binomtest

from cfrs.evaluation.stats import (
    difference_interval,
    mcnemar_exact,
    paired_outcomes,
    summarise,
    wilson_interval,
)


@pytest.mark.parametrize(
    ("k", "n", "expected"),
    [
        (0, 10, (0.0, 0.2775)),  # by hand: z^2 / (n + z^2) = 3.8415 / 13.8415
        (5, 10, (0.2366, 0.7634)),  # by hand: 0.5 -/+ 1.96 * 0.18602 / 1.38415
        (10, 10, (0.7225, 1.0)),
    ],
)
def test_wilson_golden_values(k, n, expected):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(expected[0], abs=5e-5)
    assert hi == pytest.approx(expected[1], abs=5e-5)


@pytest.mark.parametrize("n", [1, 7, 20, 100, 1000])
def test_wilson_matches_scipy(n):
    for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        lo, hi = wilson_interval(k, n)
        assert lo == pytest.approx(ci.low, abs=1e-12)
        assert hi == pytest.approx(ci.high, abs=1e-12)
        assert lo <= k / n <= hi


def test_wilson_other_levels_and_bad_input():
    ci = binomtest(3, 9).proportion_ci(confidence_level=0.99, method="wilson")
    lo, hi = wilson_interval(3, 9, z=2.5758293035489004)
    assert (lo, hi) == pytest.approx((ci.low, ci.high), abs=1e-12)
    for k, n in [(1, 0), (-1, 5), (6, 5), (1.5, 5), (True, 5)]:
        with pytest.raises(ValueError):
            wilson_interval(k, n)


def test_summary_uses_wilson_intervals():
    records = [
        {"success": i < 3, "collision": i == 9, "truncated": False, "return": -1.0, "length": 10}
        for i in range(10)
    ]
    s = summarise(records)
    assert (s["successes"], s["collisions"], s["episodes"]) == (3, 1, 10)
    lo, hi = s["success_ci95"]
    assert lo == pytest.approx(0.10779, abs=1e-4) and hi == pytest.approx(0.60322, abs=1e-4)


def test_iqm_by_hand_and_against_scipy():
    from scipy.stats import trim_mean

    from cfrs.evaluation.stats import iqm

    assert iqm([0.2, 0.4, 0.6, 1.0]) == pytest.approx(0.5)  # the middle two
    assert iqm([5.0]) == 5.0
    # n = 3: the middle value whole, the outer two a quarter each -> (0.25*0 + 6 + 0.25*30)/1.5
    assert iqm([0.0, 6.0, 30.0]) == pytest.approx((6.0 + 7.5) / 1.5)
    values = [0.9, 0.1, 0.5, 0.7, 0.3, 0.95, 0.0, 0.6]
    assert iqm(values) == pytest.approx(trim_mean(values, 0.25))
    assert iqm([0.0, 0.0, 0.0, 1.0]) == 0.0  # one lucky seed does not move it


def test_bootstrap_interval_is_reproducible_and_agrees_with_scipy():
    import numpy as np
    from scipy.stats import bootstrap

    from cfrs.evaluation.stats import bootstrap_interval

    values = np.random.default_rng(3).uniform(0, 1, 20)
    lo, hi = bootstrap_interval(values, np.mean, resamples=5000)
    assert (lo, hi) == bootstrap_interval(values, np.mean, resamples=5000)  # fixed seed
    ref = bootstrap((values,), np.mean, n_resamples=5000, method="percentile", random_state=1)
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.02)
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.02)
    assert lo < np.mean(values) < hi
    assert bootstrap_interval([0.4]) == (0.4, 0.4)  # one seed: no spread to show
    with pytest.raises(ValueError):
        bootstrap_interval([])


@pytest.mark.parametrize(
    ("k1", "n1", "k2", "n2", "expected"),
    [  # worked examples of Newcombe (1998), method 10 (hybrid score)
        (56, 70, 48, 80, (0.2, 0.0524, 0.3339)),
        (9, 10, 3, 10, (0.6, 0.1705, 0.8090)),
        (10, 10, 0, 10, (1.0, 0.6075, 1.0)),
    ],
)
def test_newcombe_difference_interval_golden_values(k1, n1, k2, n2, expected):
    assert difference_interval(k1, n1, k2, n2) == pytest.approx(expected, abs=5e-5)
    d, lo, hi = difference_interval(k2, n2, k1, n1)  # swapping the two mirrors the interval
    assert (d, lo, hi) == pytest.approx((-expected[0], -expected[2], -expected[1]), abs=5e-5)


@pytest.mark.parametrize(("b", "c"), [(52, 9), (34, 8), (3, 3), (0, 5), (1, 0), (10, 2), (40, 41)])
def test_mcnemar_exact_matches_scipy_binomtest(b, c):
    assert mcnemar_exact(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-9)


def test_mcnemar_exact_golden_values_and_bad_input():
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)  # by hand: 2 * 0.5^5
    assert mcnemar_exact(1, 3) == pytest.approx(2 * 5 / 16)  # 2 * (1 + 4) / 2^4
    with pytest.raises(ValueError, match="only_second"):
        mcnemar_exact(3, -1)
    with pytest.raises(ValueError, match="only_first"):
        mcnemar_exact(2.5, 1)


def test_paired_outcomes_match_by_layout_seed_not_order():
    first = [{"seed": s, "success": ok} for s, ok in [(1, True), (2, True), (3, False), (4, False)]]
    second = [
        {"seed": s, "success": ok} for s, ok in [(4, True), (3, False), (2, False), (1, True)]
    ]
    assert paired_outcomes(first, second) == (1, 1, 1, 1)
    with pytest.raises(ValueError, match=r"layout seeds \[5\]"):
        paired_outcomes(first, [*second, {"seed": 5, "success": True}])
