"""Tests of the bump functions alpha(d) (eq. 25)."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.geometry.bumps import BUMP_NAMES, bump

INNER, OUTER = 0.11, 0.16


def test_bump_names() -> None:
    assert set(BUMP_NAMES) == {"linear_b", "linear", "quadratic", "cubic", "exponential"}


@pytest.mark.parametrize("name", BUMP_NAMES)
def test_bump_limits_range_and_monotone(name: str) -> None:
    d_in = np.array([0.0, 0.05, 0.1, INNER])
    np.testing.assert_array_equal(bump(name, d_in, INNER, OUTER), np.zeros(4))
    d_out = np.array([OUTER, 0.17, 0.5, 10.0])
    np.testing.assert_array_equal(bump(name, d_out, INNER, OUTER), np.ones(4))
    d = np.linspace(0.0, 0.3, 30001)
    a = bump(name, d, INNER, OUTER)
    assert a.shape == d.shape
    assert np.all(np.isfinite(a))
    assert a.min() >= 0.0 and a.max() <= 1.0
    assert np.all(np.diff(a) >= 0.0)
    # strictly between 0 and 1 inside the band
    band = (d > INNER + 1e-2) & (d < OUTER - 1e-2)
    assert np.all((a[band] > 0.0) & (a[band] < 1.0))


@pytest.mark.parametrize("name", BUMP_NAMES)
def test_bump_broadcasts_per_obstacle(name: str) -> None:
    # (N, M) distances against per-obstacle radii, as the blend calls it
    d = np.array([[0.05, 0.3], [0.2, 0.12]])
    inner = np.array([0.1, 0.2])[None, :]
    outer = np.array([0.15, 0.25])[None, :]
    a = bump(name, d, inner, outer)
    assert a.shape == (2, 2)
    assert a[0, 0] == 0.0 and a[0, 1] == 1.0 and a[1, 0] == 1.0 and a[1, 1] == 0.0


def test_linear_b_is_linear_in_d_squared() -> None:
    d = np.linspace(INNER, OUTER, 101)
    a = bump("linear_b", d, INNER, OUTER)
    expected = (d**2 - INNER**2) / (OUTER**2 - INNER**2)
    np.testing.assert_allclose(a, expected, rtol=0, atol=1e-14)
    # linear in B = d^2: exact fit by a line in d^2, not in d
    coef = np.polyfit(d**2, a, 1)
    assert np.abs(np.polyval(coef, d**2) - a).max() < 1e-13
    coef_d = np.polyfit(d, a, 1)
    assert np.abs(np.polyval(coef_d, d) - a).max() > 1e-4


def test_linear_and_quadratic_values() -> None:
    d = np.array([0.12, 0.135, 0.15])
    s = (d - INNER) / (OUTER - INNER)
    np.testing.assert_allclose(bump("linear", d, INNER, OUTER), s, rtol=1e-13)
    np.testing.assert_allclose(bump("quadratic", d, INNER, OUTER), s**2, rtol=1e-13)


def test_cubic_values_and_zero_slope_at_ends() -> None:
    d = np.array([0.12, 0.135, 0.15])
    sb = (d**2 - INNER**2) / (OUTER**2 - INNER**2)
    np.testing.assert_allclose(bump("cubic", d, INNER, OUTER), 3 * sb**2 - 2 * sb**3, rtol=1e-13)
    # one-sided differences at the ends; the O(h) truncation error is f'' h / 2 ~ 2e-5
    h = 1e-8
    for end in (INNER, OUTER):
        inside = end + h if end == INNER else end - h
        one_sided = (bump("cubic", inside, INNER, OUTER) - bump("cubic", end, INNER, OUTER)) / h
        assert abs(float(one_sided)) < 1e-3
    # while the linear bump has a clearly non-zero slope at both ends
    slope_in = (bump("linear_b", INNER + h, INNER, OUTER) - 0.0) / h
    slope_out = (1.0 - bump("linear_b", OUTER - h, INNER, OUTER)) / h
    assert float(slope_in) > 10.0 and float(slope_out) > 10.0
    # the mid-band slope of the cubic is large
    mid = 0.5 * (INNER + OUTER)
    slope_mid = (bump("cubic", mid + h, INNER, OUTER) - bump("cubic", mid - h, INNER, OUTER)) / (
        2 * h
    )
    assert float(slope_mid) > 10.0


def test_exponential_values() -> None:
    d = np.array([0.12, 0.135, 0.15])
    s = (d - INNER) / (OUTER - INNER)
    e = np.exp(-1.0 / s)
    e1 = np.exp(-1.0 / (1.0 - s))
    np.testing.assert_allclose(bump("exponential", d, INNER, OUTER), e / (e + e1), rtol=1e-12)
    # symmetric about the middle of the band
    assert float(bump("exponential", 0.5 * (INNER + OUTER), INNER, OUTER)) == pytest.approx(0.5)


def test_unknown_bump_raises() -> None:
    with pytest.raises(ValueError, match="unknown bump"):
        bump("gaussian", np.array([0.1]), INNER, OUTER)


@pytest.mark.parametrize("name", BUMP_NAMES)
def test_bump_from_table_same_bits(name: str) -> None:
    from ergocover.geometry.bumps import bump_from_table, bump_table

    rng = np.random.default_rng(0)
    inner = np.array([0.11, 0.06, 0.02])
    outer = inner + np.array([0.05, 0.05, 0.03])
    d = rng.uniform(0.0, 0.25, size=(40, 3))
    direct = bump(name, d, inner[None, :], outer[None, :])
    # pair-list form: gather the per-obstacle constants for each (agent, obstacle) entry
    agents, obstacles = np.nonzero(np.ones_like(d, dtype=bool))
    table = bump_table(inner, outer)[:, obstacles]
    pairs = bump_from_table(name, d[agents, obstacles], table)
    np.testing.assert_array_equal(pairs, direct[agents, obstacles])
    assert np.any((direct > 0.0) & (direct < 1.0))
