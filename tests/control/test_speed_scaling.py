"""Speed scaling (eq. 31-32): Jacobian, feed-forward and the offline s*."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.control.speed_scaling import (
    SpeedScaling,
    compute_s_star,
    scaled_field,
    tracking_acceleration,
)


def _random_band_state(
    rng: np.random.Generator, n: int, count: int, lo: float, hi: float
) -> tuple[np.ndarray, np.ndarray]:
    r = rng.normal(size=(count, n))
    r *= (rng.uniform(lo, hi, count) / np.linalg.norm(r, axis=1))[:, None]
    p = rng.normal(size=(count, n))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return r, p


@pytest.mark.parametrize("n", [2, 3])
def test_jacobian_matches_finite_differences(n: int) -> None:
    rng = np.random.default_rng(3)
    scaling = SpeedScaling(np.array([20.0]), 1.0, 2.5)
    r, p = _random_band_state(rng, n, 200, 0.06, 0.16)
    # stay away from the lambda switch and from head-on, where the field is not smooth
    pr = np.einsum("ni,ni->n", r, p) / np.linalg.norm(r, axis=1)
    keep = (np.abs(pr) > 0.05) & (np.abs(pr) < 0.95)
    r, p = r[keep], p[keep]
    which = np.zeros(len(r), dtype=int)
    _, dref = scaled_field(r, p, scaling, which)
    h = 1e-7
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        fp, _ = scaled_field(r + e, p, scaling, which)
        fm, _ = scaled_field(r - e, p, scaling, which)
        np.testing.assert_allclose(dref[:, :, i], (fp - fm) / (2 * h), atol=2e-5, rtol=1e-5)


@pytest.mark.parametrize("n", [2, 3])
def test_feed_forward_is_time_derivative_along_motion(n: int) -> None:
    rng = np.random.default_rng(4)
    scaling = SpeedScaling(np.array([15.0]), 1.0, 10.0)
    r, p = _random_band_state(rng, n, 100, 0.06, 0.16)
    pr = np.einsum("ni,ni->n", r, p) / np.linalg.norm(r, axis=1)
    keep = (np.abs(pr) > 0.05) & (np.abs(pr) < 0.95)
    r, p = r[keep], p[keep]
    v = rng.normal(size=r.shape)
    which = np.zeros(len(r), dtype=int)
    _, dref = scaled_field(r, p, scaling, which)
    ff = np.einsum("nij,nj->ni", dref, v)
    h = 1e-7
    fp, _ = scaled_field(r + h * v, p, scaling, which)
    fm, _ = scaled_field(r - h * v, p, scaling, which)
    np.testing.assert_allclose(ff, (fp - fm) / (2 * h), atol=5e-5, rtol=1e-5)


def test_scaling_value_and_cap() -> None:
    sc = SpeedScaling(np.array([10.0, 20.0]), 2.0, 1.5)
    s, slope = sc.value_and_slope(np.array([0.05, 0.05, 0.5]), np.array([0, 1, 1]))
    np.testing.assert_allclose(s[:2], [10 * 0.05 / 1.1, 20 * 0.05 / 1.1])
    np.testing.assert_allclose(slope[:2], [10 / 1.1**2, 20 / 1.1**2])
    assert s[2] == 1.5 and slope[2] == 0.0


@pytest.mark.parametrize("n", [2, 3])
def test_s_star_keeps_exact_tracking_within_budget(n: int) -> None:
    keep, infl = np.array([0.06, 0.11]), np.array([0.11, 0.16])
    f_max, share = 100.0, 0.5
    s_star = compute_s_star(keep, infl, f_max, 1.0, share=share)
    assert np.all(s_star > 0)
    rng = np.random.default_rng(7)
    for i in range(2):
        r, p = _random_band_state(rng, n, 5000, keep[i], infl[i])
        sc = SpeedScaling(s_star, 1.0, np.inf)
        acc = tracking_acceleration(r, p, sc, np.full(len(r), i))
        limit = share * f_max
        assert acc.max() <= limit * (1 + 1e-9)
        assert acc.max() >= 0.9 * limit  # and s* is not needlessly small
    # larger budget, larger s* (acceleration scales with s*^2)
    s2 = compute_s_star(keep, infl, 4 * f_max, 1.0, share=share)
    np.testing.assert_allclose(s2, 2 * s_star, rtol=1e-12)
