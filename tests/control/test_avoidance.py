"""Tests of the blend of eq. 25/29 and the fallback direction."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ergocover.control.avoidance import AvoidanceOptions, blend, fallback_direction
from ergocover.geometry.bumps import BUMP_NAMES, bump
from ergocover.geometry.fields import unit_field

SETTINGS = settings(max_examples=50, deadline=None, database=None, derandomize=True)

CENTERS_2D = np.array([[0.5, 0.5], [0.2, 0.3], [0.7, 0.2], [0.3, 0.8]])
RADII_2D = np.array([0.10, 0.05, 0.08, 0.05])
CENTERS_3D = np.array([[0.5, 0.5, 0.25], [0.2, 1.4, 0.2], [0.8, 1.0, 0.3]])
RADII_3D = np.array([0.12, 0.1, 0.08])
MARGIN, BAND = 0.01, 0.05


def _geometry(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centers, radii = (CENTERS_2D, RADII_2D) if n == 2 else (CENTERS_3D, RADII_3D)
    inner = radii + MARGIN
    return centers, inner, inner + BAND


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("n", [2, 3])
def test_far_from_obstacles_is_v_opt_exactly(n: int) -> None:
    centers, inner, outer = _geometry(n)
    rng = np.random.default_rng(0)
    if n == 2:
        x = np.array([[0.9, 0.9], [0.05, 0.05], [0.95, 0.5]])
    else:
        x = np.array([[0.05, 0.05, 0.45], [0.9, 1.9, 0.05], [0.1, 0.5, 0.45]])
    v_opt = _unit(rng.normal(size=x.shape))
    for name in BUMP_NAMES:
        bl = blend(x, v_opt, -v_opt, centers, inner, outer, name)
        np.testing.assert_array_equal(bl.direction, v_opt)
        np.testing.assert_array_equal(bl.alpha, np.ones(3))
        assert not bl.active.any()


@pytest.mark.parametrize("n", [2, 3])
def test_blend_formula(n: int) -> None:
    # V* = (prod alpha_i) V_opt + sum_i (1 - alpha_i) F_hat_i, checked term by term
    centers, inner, outer = _geometry(n)
    rng = np.random.default_rng(1)
    x = centers[:1] + np.concatenate([[inner[0] + 0.02], np.zeros(n - 1)])[None, :]
    x = np.concatenate([x, centers[1:2] + 0.5 * (inner[1] + outer[1]) / np.sqrt(n)])
    p = _unit(rng.normal(size=x.shape))
    bl = blend(x, -p, p, centers, inner, outer, "cubic")
    for j in range(x.shape[0]):
        d = np.linalg.norm(x[j] - centers, axis=1)
        a = bump("cubic", d, inner, outer)
        f = unit_field((x[j] - centers)[None], p[j : j + 1])[0]
        expected = np.prod(a) * (-p[j]) + ((1 - a)[:, None] * f).sum(axis=0)
        np.testing.assert_allclose(bl.direction[j], expected, rtol=1e-13, atol=1e-15)
        assert bl.alpha[j] == pytest.approx(np.prod(a), rel=1e-14)
        assert 0.0 < bl.alpha[j] < 1.0
    assert bl.active.all()


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("name", ["linear_b", "cubic"])
def test_eq28_bracket_non_positive(n: int, name: str) -> None:
    centers, inner, outer = _geometry(n)

    @SETTINGS
    @given(
        obstacle=st.integers(0, centers.shape[0] - 1),
        dist=st.floats(0.0, 1.0),
        direction=st.lists(st.floats(-1, 1), min_size=n, max_size=n),
        b=st.lists(st.floats(-1, 1), min_size=n, max_size=n),
    )
    def check(obstacle: int, dist: float, direction: list[float], b: list[float]) -> None:
        u = np.array(direction)
        bb = np.array(b)
        assume(np.linalg.norm(u) > 1e-3 and np.linalg.norm(bb) > 1e-6)
        # a state in the band (or the margin) of one obstacle
        d = inner[obstacle] + dist * (outer[obstacle] - inner[obstacle] + 0.01)
        x = (centers[obstacle] + d * u / np.linalg.norm(u))[None, :]
        bvec = bb[None, :]
        p = bvec / np.linalg.norm(bvec)
        bl = blend(x, -p, p, centers, inner, outer, name)
        assert float(bvec[0] @ bl.direction[0]) <= 1e-12
        # each obstacle's term is a descent direction on its own, too
        f = unit_field(x[:, None, :] - centers[None], p)
        assert np.einsum("i,mi->m", bvec[0], f[0]).max() <= 1e-12

    check()


@pytest.mark.parametrize("n", [2, 3])
def test_eq28_bracket_random_agents(n: int) -> None:
    # many random agents at once, including inside the margin and near several obstacles
    centers, inner, outer = _geometry(n)
    rng = np.random.default_rng(2)
    upper = np.array([1.0, 1.0]) if n == 2 else np.array([1.0, 2.0, 0.5])
    x = rng.uniform(size=(4000, n)) * upper
    b = rng.normal(size=x.shape) * rng.uniform(1e-6, 10.0, size=(4000, 1))
    p = _unit(b)
    for name in BUMP_NAMES:
        bl = blend(x, -p, p, centers, inner, outer, name)
        assert np.einsum("ni,ni->n", b, bl.direction).max() <= 1e-12 * max(1.0, np.abs(b).max())
        assert bl.active.sum() > 50  # the sample does exercise the fields


@pytest.mark.parametrize("n", [2, 3])
def test_keepout_radius_has_no_v_opt_component(n: int) -> None:
    # exactly representable geometry: obstacle at the origin, agent at distance 0.25
    centers = np.zeros((1, n))
    inner = np.array([0.25])
    outer = np.array([0.3])
    x = np.zeros((1, n))
    x[0, 0] = 0.25
    p = _unit(np.array([[0.3, -0.8] + [0.5] * (n - 2)]))
    for name in BUMP_NAMES:
        bl = blend(x, -p, p, centers, inner, outer, name)
        assert bl.alpha[0] == 0.0
        np.testing.assert_allclose(
            bl.direction, unit_field(x[:, None, :] - centers[None], p)[:, 0], atol=1e-15
        )
    # with a second obstacle farther out, only the fields are summed: no V_opt at all
    centers2 = np.concatenate([centers, x + np.eye(n)[1] * 0.2])
    inner2 = np.array([0.25, 0.1])
    outer2 = np.array([0.3, 0.3])
    bl = blend(x, -p, p, centers2, inner2, outer2)
    a2 = bump("linear_b", np.linalg.norm(x[0] - centers2[1]), 0.1, 0.3)
    assert 0.0 < a2 < 1.0
    f = unit_field(x[:, None, :] - centers2[None], p)[0]
    np.testing.assert_allclose(bl.direction[0], f[0] + (1 - a2) * f[1], atol=1e-15)


def test_near_head_on_blend_keeps_descent() -> None:
    # An agent on the keep-out surface whose B is 5e-10 rad off the outward normal: the
    # bracket of eq. 28 must still be <= 0.
    x = np.array([[0.5, 0.61]])
    centers = np.array([[0.5, 0.5]])
    p = np.array([[-5e-10, 1.0]])
    bl = blend(x, -p, p, centers, np.array([0.11]), np.array([0.16]))
    assert np.linalg.norm(bl.direction[0]) == pytest.approx(1.0, abs=1e-12)
    assert float(p[0] @ bl.direction[0]) <= 1e-12


def test_exclude_self_ignores_diagonal() -> None:
    x = np.array([[0.3, 0.3], [0.8, 0.8], [0.31, 0.3]])
    p = _unit(np.array([[1.0, 0.2], [-0.3, 1.0], [0.5, -0.5]]))
    keep = 0.02
    inner = np.full(3, keep)
    outer = np.full(3, keep + 0.05)
    with_self = blend(x, -p, p, x.copy(), inner, outer, exclude_self=False)
    assert np.all(with_self.alpha == 0.0)  # every agent sits on its own centre
    bl = blend(x, -p, p, x.copy(), inner, outer, exclude_self=True)
    # agent 1 is far from the others: pure V_opt
    np.testing.assert_array_equal(bl.direction[1], -p[1])
    assert bl.alpha[1] == 1.0
    # agents 0 and 2 (0.01 apart) see only each other
    for j, other in ((0, 2), (2, 0)):
        d = np.linalg.norm(x[j] - x[other])
        a = bump("linear_b", d, keep, keep + 0.05)
        f = unit_field((x[j] - x[other])[None, None], p[j : j + 1])[0, 0]
        np.testing.assert_allclose(bl.direction[j], a * (-p[j]) + (1 - a) * f, atol=1e-15)
        assert bl.alpha[j] == a


def test_exclude_self_with_static_obstacles() -> None:
    static = np.array([[0.5, 0.5]])
    x = np.array([[0.9, 0.1], [0.1, 0.9]])
    p = _unit(np.array([[1.0, 1.0], [1.0, -1.0]]))
    centers = np.concatenate([static, x])
    inner = np.array([0.11, 0.02, 0.02])
    outer = np.array([0.16, 0.07, 0.07])
    bl = blend(x, -p, p, centers, inner, outer, exclude_self=True)
    np.testing.assert_array_equal(bl.direction, -p)
    # the static obstacle (column 0) is not excluded
    y = np.array([[0.5, 0.62], [0.1, 0.9]])
    bl2 = blend(y, -p, p, np.concatenate([static, y]), inner, outer, exclude_self=True)
    assert bl2.alpha[0] < 1.0 and bl2.alpha[1] == 1.0


@pytest.mark.parametrize("n", [2, 3])
def test_fallback_direction(n: int) -> None:
    centers, inner, _ = _geometry(n)
    rng = np.random.default_rng(3)
    upper = np.array([1.0, 1.0]) if n == 2 else np.array([1.0, 2.0, 0.5])
    x = rng.uniform(size=(200, n)) * upper
    p = _unit(rng.normal(size=x.shape))
    t = fallback_direction(x, p, centers, inner)
    assert t.shape == x.shape
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-14)
    assert np.einsum("ni,ni->n", p, t).max() <= 1e-15
    r = x[:, None, :] - centers[None]
    gap = np.linalg.norm(r, axis=2) - inner[None]
    rn = r[np.arange(200), gap.argmin(axis=1)]
    # tangent to the nearest keep-out surface (not just the nearest centre)
    assert np.abs(np.einsum("ni,ni->n", t, rn)).max() <= 1e-14 * np.abs(rn).max()
    # it differs from the nearest-centre rule for some points (radii differ)
    assert np.any(gap.argmin(axis=1) != np.linalg.norm(r, axis=2).argmin(axis=1))
    # deterministic
    np.testing.assert_array_equal(t, fallback_direction(x.copy(), p.copy(), centers, inner))


def test_fallback_direction_explicit_2d() -> None:
    centers = np.array([[0.5, 0.5]])
    inner = np.array([0.11])
    x = np.array([[0.7, 0.5], [0.7, 0.5]])
    p = np.array([[0.0, 1.0], [0.0, -1.0]])
    t = fallback_direction(x, p, centers, inner)
    # tangent to r = (0.2, 0) is +-(0, 1); sign chosen so that p . t <= 0
    np.testing.assert_allclose(t, [[0.0, -1.0], [0.0, 1.0]], atol=1e-15)


def test_fallback_without_obstacles() -> None:
    t = fallback_direction(np.zeros((2, 3)), np.ones((2, 3)), np.zeros((0, 3)), np.zeros(0))
    np.testing.assert_allclose(t, np.full((2, 3), 1 / np.sqrt(3)), atol=1e-15)


@pytest.mark.parametrize(
    "kwargs",
    [{"bump": "nope"}, {"agent_radius": -0.1}, {"agent_margin": np.nan}, {"agent_band": -1.0}],
)
def test_avoidance_options_validation(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        AvoidanceOptions(**kwargs)  # type: ignore[arg-type]
