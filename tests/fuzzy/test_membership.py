"""Triangular partitions (Eq. 5, corrected falling edge) and their validation."""

import numpy as np
import pytest

from cfrs.fuzzy import TriangularPartition, triangular


def test_triangular_golden_values():
    x = [0.0, 0.1, 0.2, 0.35, 0.5, 0.6, 0.7]
    # a = 0.1, b = 0.2, c = 0.6: rising (x - a)/(b - a), falling (c - x)/(c - b)
    expected = [0.0, 0.0, 1.0, 0.625, 0.25, 0.0, 0.0]
    np.testing.assert_allclose(triangular(x, 0.1, 0.2, 0.6), expected, atol=1e-15)


def test_triangular_shoulders():
    np.testing.assert_allclose(triangular([0.0, 0.125, 0.25], 0.0, 0.0, 0.25), [1, 0.5, 0])
    np.testing.assert_allclose(triangular([0.75, 0.875, 1.0], 0.75, 1.0, 1.0), [0, 0.5, 1])


def test_partition_memberships_sum_to_one_and_match_triangles():
    part = TriangularPartition.from_interior((0.1, 0.55, 0.8))
    x = np.random.default_rng(0).random(5000)
    mu = part.memberships(x)
    np.testing.assert_allclose(mu.sum(axis=-1), 1.0, atol=1e-12)
    assert ((mu > 0).sum(axis=-1) <= 2).all()
    for j in range(part.size):
        np.testing.assert_allclose(mu[:, j], triangular(x, *part.set_function(j)), atol=1e-12)


def test_partition_default_peaks_at_quarters():
    part = TriangularPartition.from_interior((0.25, 0.5, 0.75))
    np.testing.assert_allclose(part.memberships(0.3), [0, 0.8, 0.2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(part.memberships(1.0), [0, 0, 0, 0, 1])


@pytest.mark.parametrize(
    "peaks",
    [
        (0.5, 0.25, 0.75),
        (0.0, 0.5, 0.75),
        (0.25, 0.5, 1.0),
        (0.25, 0.25, 0.75),
        (0.25, float("nan"), 0.75),
    ],
)
def test_invalid_interior_peaks_name_the_variable(peaks):
    with pytest.raises(ValueError, match=r"r_lim.*0 < p1 < p2 < p3 < 1"):
        TriangularPartition.from_interior(peaks, "r_lim")


def test_partition_rejects_bad_full_peaks():
    with pytest.raises(ValueError, match="start at 0"):
        TriangularPartition((0.1, 0.5, 1.0))
    with pytest.raises(ValueError, match="at least 2"):
        TriangularPartition((0.0,))
