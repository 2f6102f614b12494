"""Inference forms: agreement with scikit-fuzzy and with plain loops, golden values, properties."""

import itertools

import numpy as np
import pytest
import skfuzzy  # noqa: F401  (a test dependency: required, never skipped)

from cfrs.fuzzy import (
    PHASES,
    FuzzySystem,
    ScalarEvaluator,
    aggregate,
    centroid_discrete,
    centroid_exact,
    evaluate,
    load_phase,
)
from cfrs.fuzzy.interop import SkfuzzyHierarchy


def _single_layer(system: FuzzySystem, index: int) -> FuzzySystem:
    layer = system.layers[index]
    names = (layer.rows, layer.columns, layer.output)
    return FuzzySystem(
        f"{system.name}-{layer.name}", {n: system.variables[n] for n in names}, (layer,)
    )


@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.parametrize("layer", [0, 1])
def test_exact_centroid_matches_scikit_fuzzy(phase, layer):
    system = _single_layer(load_phase(phase), layer)
    # a fixed seed per case (hash() of a str is salted per process: not reproducible)
    rng = np.random.default_rng(10 * PHASES.index(phase) + layer)
    x = {n: rng.random(1000) for n in system.inputs}
    # include the partition's peaks and cell edges, where kinks sit
    grid = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    a, b = np.meshgrid(grid, grid)
    x = {n: np.r_[v, g.ravel()] for (n, v), g in zip(x.items(), (a, b), strict=True)}
    ours = evaluate(system, x).output
    ref = SkfuzzyHierarchy(system, resolution=1001)(**x)[system.output]
    assert np.abs(ours - ref).max() < 1e-5


def test_whole_hierarchy_matches_scikit_fuzzy():
    system = load_phase("align")
    x = {n: np.random.default_rng(7).random(1000) for n in system.inputs}
    ref = SkfuzzyHierarchy(system)(**x)
    out = evaluate(system, x)
    for name in ("r_t", "reward"):
        assert np.abs(out.values[name] - ref[name]).max() < 1e-5


def _weighted_loop(system: FuzzySystem, x_row: float, x_col: float, layer_index: int) -> float:
    """Eq. 7 literally: sum over all 25 rules of C_i * prod_j v_j(x) / sum of prod_j v_j(x)."""
    layer = system.layers[layer_index]
    rv, cv, ov = (system.variables[n] for n in (layer.rows, layer.columns, layer.output))
    mu_r = rv.partition.memberships(x_row)
    mu_c = cv.partition.memberships(x_col)
    num = den = 0.0
    for i, j in itertools.product(range(5), range(5)):
        w = mu_r[rv.set_of_label(i)] * mu_c[cv.set_of_label(j)]
        num += w * ov.label_peak(ov.labels[layer.table[i][j]])
        den += w
    return num / den


@pytest.mark.parametrize("phase", PHASES)
def test_weighted_form_equals_a_loop_over_the_25_rules(phase):
    system = load_phase(phase)
    rng = np.random.default_rng(3)
    x = {n: rng.random(1000) for n in system.inputs}
    out = evaluate(system, x, "weighted")
    for k in range(1000):
        r_t = _weighted_loop(system, x["r_lim"][k], x["r_aff"][k], 0)
        reward = _weighted_loop(system, x["r_pos"][k], r_t, 1)
        assert abs(out.values["r_t"][k] - r_t) < 1e-12
        assert abs(out.output[k] - reward) < 1e-12


def test_golden_values_by_hand():
    s = load_phase("start")
    # All costs 0: layer 1 fires (VG, VG) -> VG at height 1; the VG goodness set is the half
    # triangle on [0.75, 1], centroid 0.75 + 2/3 * 0.25 = 11/12. Layer 2: r_t = 11/12 is VG to
    # 2/3 and G to 1/3; with r_pos VG both rules say VG, so VG is clipped at 2/3: in cell
    # coordinates area 2/3 - (2/3)^2/2 = 4/9, moment 23/81, centroid t = 23/36,
    # y = 0.75 + 0.25 * 23/36 = 131/144.
    out = evaluate(s, {"r_aff": 0.0, "r_lim": 0.0, "r_pos": 0.0})
    assert float(out.values["r_t"]) == pytest.approx(11 / 12, abs=1e-14)
    assert float(out.output) == pytest.approx(131 / 144, abs=1e-14)
    # All costs 1: every rule says VB: half triangle on [0, 0.25], centroid 1/12 (twice).
    out = evaluate(s, {"r_aff": 1.0, "r_lim": 1.0, "r_pos": 1.0})
    assert float(out.values["r_t"]) == pytest.approx(1 / 12, abs=1e-14)
    # layer 2: r_t = 1/12 is VB 2/3, B 1/3; r_pos VB row says VB for both -> VB clipped at 2/3
    assert float(out.output) == pytest.approx(1 - 131 / 144, abs=1e-14)
    # Middle: r_aff = r_lim = 0.5 -> (M, M) -> M at height 1: symmetric triangle, centroid 0.5.
    out = evaluate(s, {"r_aff": 0.5, "r_lim": 0.5, "r_pos": 0.5})
    assert float(out.values["r_t"]) == pytest.approx(0.5, abs=1e-14)
    # Weighted form at the same point: bilinear interpolation of peaks; (M, M) -> M = 0.5.
    assert float(evaluate(s, {"r_aff": 0.5, "r_lim": 0.5, "r_pos": 0.5}, "weighted").output) == 0.5
    # Weighted, r_aff = 0.125 (VG 1/2, G 1/2), r_lim = 0 (VG): rules VG, VG -> 1, 1 -> r_t = 1.
    w = evaluate(s, {"r_aff": 0.125, "r_lim": 0.0, "r_pos": 0.0}, "weighted")
    assert float(w.values["r_t"]) == pytest.approx(1.0, abs=1e-15)
    # r_lim = 0.125 (VG/G halves), r_aff = 0.375 (G/M halves): cells VG-G: VG(1), VG-M: G(.75),
    # G-G: G(.75), G-M: G(.75) -> 0.25*(1 + .75*3) = 0.8125
    w = evaluate(s, {"r_aff": 0.375, "r_lim": 0.125, "r_pos": 0.0}, "weighted")
    assert float(w.values["r_t"]) == pytest.approx(0.8125, abs=1e-15)


def test_exact_centroid_of_hand_built_aggregates():
    peaks = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    # One full triangle M at height 1: centroid at its peak.
    assert centroid_exact(np.array([[0, 0, 1.0, 0, 0]]), peaks)[0] == pytest.approx(0.5)
    # G clipped at 0.5 only: symmetric trapezoid around 0.75.
    assert centroid_exact(np.array([[0, 0, 0, 0.5, 0]]), peaks)[0] == pytest.approx(0.75)
    # B and G at equal heights: symmetric about 0.5.
    assert centroid_exact(np.array([[0, 0.3, 0, 0.3, 0]]), peaks)[0] == pytest.approx(0.5)


def test_exact_centroid_against_fine_quadrature_on_random_heights():
    rng = np.random.default_rng(11)
    peaks = np.array([0.0, 0.1, 0.45, 0.8, 1.0])  # uneven cells
    h = rng.random((300, 5)) * (rng.random((300, 5)) < 0.7)
    h[:, 2] = np.maximum(h[:, 2], 0.01)  # never all zero; heights stay in [0, 1]
    y = np.linspace(0.0, 1.0, 200001)
    mu = aggregate(h, peaks, y)
    ref = np.trapezoid(mu * y, y, axis=1) / np.trapezoid(mu, y, axis=1)
    np.testing.assert_allclose(centroid_exact(h, peaks), ref, atol=2e-9)


def test_discrete_centroid_error_shrinks_with_resolution():
    s = load_phase("avoid")
    x = {n: np.random.default_rng(5).random(2000) for n in s.inputs}
    exact = evaluate(s, x).output
    errors = [
        np.abs(evaluate(s, x, "centroid_discrete", resolution=n).output - exact).max()
        for n in (11, 101, 1001, 10001)
    ]
    assert all(b < a for a, b in itertools.pairwise(errors)), errors
    assert errors[-1] < 1e-7


@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.parametrize("form", ["centroid", "weighted"])
def test_batched_equals_scalar_loop(phase, form):
    s = load_phase(phase)
    rng = np.random.default_rng(2)
    x = {n: rng.random(500) for n in s.inputs}
    batch = evaluate(s, x, form)
    ev = ScalarEvaluator(s, form)
    for k in range(500):
        r_t, reward = ev(*(x[n][k] for n in s.inputs))
        assert abs(r_t - batch.values["r_t"][k]) < 1e-12
        assert abs(reward - batch.output[k]) < 1e-12


@pytest.mark.parametrize("phase", PHASES)
def test_weighted_form_is_monotone_in_every_cost_and_spans_unit_interval(phase):
    s = load_phase(phase)
    grid = np.linspace(0.0, 1.0, 41)
    a, b, c = np.meshgrid(grid, grid, grid, indexing="ij")
    out = evaluate(s, {"r_aff": a, "r_lim": b, "r_pos": c}, "weighted").output
    for axis in range(3):
        assert (np.diff(out, axis=axis) <= 1e-12).all(), f"not monotone along axis {axis}"
    assert out.min() == pytest.approx(0.0) and out.max() == pytest.approx(1.0)


def test_centroid_form_is_not_monotone_and_stays_inside_its_range():
    """Documented defect of the paper's min + centroid form (README, 'Reward forms')."""
    s = load_phase("start")
    grid = np.linspace(0.0, 1.0, 81)
    a, b, c = np.meshgrid(grid, grid, grid, indexing="ij")
    out = evaluate(s, {"r_aff": a, "r_lim": b, "r_pos": c}).output
    assert out.min() == pytest.approx(1 / 12, abs=1e-3)
    assert out.max() == pytest.approx(11 / 12, abs=1e-3)
    # zero costs earn less than some worse state: not monotone
    zero = float(evaluate(s, {"r_aff": 0.0, "r_lim": 0.0, "r_pos": 0.0}).output)
    assert zero < out.max() - 0.005
    increases = (np.diff(out, axis=2) > 1e-9).any()
    assert increases


def test_objective_weights():
    s = load_phase("avoid")
    rng = np.random.default_rng(9)
    x = {n: rng.random(400) for n in s.inputs}
    for form in ("centroid", "weighted"):
        plain = evaluate(s, x, form).output
        ones = evaluate(s, x, form, weights={"r_aff": 1.0, "r_lim": 1.0, "r_pos": 1.0}).output
        np.testing.assert_allclose(ones, plain, atol=1e-14)
        # weight 0: the output no longer depends on that input
        w0 = {"r_aff": 0.0}
        base = evaluate(s, x, form, weights=w0).output
        moved = evaluate(s, {**x, "r_aff": rng.random(400)}, form, weights=w0).output
        np.testing.assert_allclose(moved, base, atol=1e-12)
        # partial weights agree with the scalar general loop
        w = {"r_aff": 0.6, "r_lim": 0.3}
        batch = evaluate(s, x, form, weights=w).output
        ev = ScalarEvaluator(s, form, w)
        loop = [ev(*(x[n][k] for n in s.inputs))[-1] for k in range(400)]
        np.testing.assert_allclose(batch, loop, atol=1e-12)
    # weighted form: lowering a weight moves the output monotonically from the full-importance
    # value towards the "don't care" value, and the form stays monotone in every cost
    outs = [evaluate(s, x, "weighted", weights={"r_aff": c}).output for c in (1.0, 0.6, 0.3, 0.0)]
    lo, hi = np.minimum(outs[0], outs[-1]), np.maximum(outs[0], outs[-1])
    for mid in outs[1:-1]:
        assert ((mid >= lo - 1e-12) & (mid <= hi + 1e-12)).all()
    assert np.abs(outs[1] - outs[0]).max() > 0.01
    grid = np.linspace(0.0, 1.0, 21)
    a, b, c = np.meshgrid(grid, grid, grid, indexing="ij")
    w = {"r_aff": 0.4, "r_lim": 0.7, "r_pos": 0.5}
    out = evaluate(s, {"r_aff": a, "r_lim": b, "r_pos": c}, "weighted", weights=w).output
    for axis in range(3):
        assert (np.diff(out, axis=axis) <= 1e-12).all()
    with pytest.raises(ValueError, match="r_speed"):
        evaluate(s, x, weights={"r_speed": 0.5})
    with pytest.raises(ValueError, match=r"r_aff.*\[0, 1\]"):
        evaluate(s, x, weights={"r_aff": 1.5})


def test_bad_inputs_are_named():
    s = load_phase("start")
    ok = {"r_aff": 0.2, "r_lim": 0.3, "r_pos": 0.4}
    with pytest.raises(ValueError, match="'r_lim' contains NaN"):
        evaluate(s, {**ok, "r_lim": [0.1, np.nan]})
    with pytest.raises(ValueError, match="'r_pos' contains NaN or inf"):
        evaluate(s, {**ok, "r_pos": np.inf})
    with pytest.raises(ValueError, match=r"missing inputs \['r_pos'\]"):
        evaluate(s, {"r_aff": 0.2, "r_lim": 0.3})
    with pytest.raises(ValueError, match="unknown inputs"):
        evaluate(s, {**ok, "speed": 1.0})
    with pytest.raises(ValueError, match=r"'r_aff' has value 1\.5 outside"):
        evaluate(s, {**ok, "r_aff": 1.5}, out_of_range="raise")
    with pytest.raises(ValueError, match="unknown inference form"):
        evaluate(s, ok, "sugeno")
    with pytest.raises(ValueError, match="do not broadcast"):
        evaluate(s, {**ok, "r_aff": [0.1, 0.2], "r_lim": [0.1, 0.2, 0.3]})
    ev = ScalarEvaluator(s)
    with pytest.raises(ValueError, match="'r_aff' is nan"):
        ev(float("nan"), 0.1, 0.1)


def test_out_of_range_inputs_are_clipped_by_default():
    s = load_phase("start")
    clipped = evaluate(s, {"r_aff": -0.3, "r_lim": 1.7, "r_pos": 0.4}).output
    inside = evaluate(s, {"r_aff": 0.0, "r_lim": 1.0, "r_pos": 0.4}).output
    assert clipped == inside
    assert ScalarEvaluator(s)(-0.3, 1.7, 0.4)[-1] == pytest.approx(float(inside), abs=1e-14)


def test_any_batch_shape():
    s = load_phase("align")
    x = np.random.default_rng(0).random((4, 3, 2))
    out = evaluate(s, {"r_aff": x, "r_lim": x[..., ::-1], "r_pos": 0.3})
    assert out.output.shape == (4, 3, 2) and out.values["r_t"].shape == (4, 3, 2)
    flat = evaluate(s, {"r_aff": x.ravel(), "r_lim": x[..., ::-1].ravel(), "r_pos": 0.3})
    np.testing.assert_array_equal(out.output.ravel(), flat.output)
    assert evaluate(s, {"r_aff": 0.1, "r_lim": 0.2, "r_pos": 0.3}).output.shape == ()


def test_custom_peaks_change_the_output_and_still_match_scikit_fuzzy():
    s = load_phase("start").with_peaks({"r_aff": (0.1, 0.3, 0.6), "r_t": (0.2, 0.6, 0.9)})
    x = {n: np.random.default_rng(4).random(300) for n in s.inputs}
    ref = SkfuzzyHierarchy(s)(**x)["reward"]
    assert np.abs(evaluate(s, x).output - ref).max() < 1e-5
    assert np.abs(evaluate(s, x).output - evaluate(load_phase("start"), x).output).max() > 0.01


def test_discrete_centroid_helper_matches_evaluate():
    s = load_phase("start")
    peaks = np.array(s.variables["reward"].partition.peaks)
    h = np.array([[0.0, 0.2, 0.7, 0.0, 0.1]])
    assert centroid_discrete(h, peaks, 100001)[0] == pytest.approx(
        centroid_exact(h, peaks)[0], abs=1e-9
    )
