"""The braking invariant of force-bounded agents."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ergocover.control.safety.braking import (
    braking_distance,
    braking_filter,
    max_safe_speed,
    segment_safe,
)
from ergocover.core.domain import Domain


def simulate_braking(w: np.ndarray, f_max: float, dt: float) -> float:
    """Distance covered from the next position on, starting with velocity ``w`` there."""
    x = np.zeros_like(w)
    v = w.copy()
    for _ in range(100000):
        speed = float(np.linalg.norm(v))
        if speed == 0:
            break
        u = -min(f_max, speed / dt) * v / speed
        x = x + v * dt
        v = v + u * dt
    return float(np.linalg.norm(x))


def test_braking_distance_matches_euler() -> None:
    for speed in [0.0, 0.1, 0.5, 0.49999, 0.5001, 1.0, 3.2, 7.77]:
        w = np.array([speed * 0.6, speed * 0.8])
        sim = simulate_braking(w, 100.0, 0.005)
        assert abs(float(braking_distance(speed, 100.0, 0.005)) - sim) < 1e-12
    assert float(braking_distance(0.0, 100.0, 0.005)) == 0.0
    # continuous limit v^2 / (2 F)
    assert abs(float(braking_distance(3.0, 100.0, 1e-6)) - 9 / 200) < 1e-5


def test_max_safe_speed_inverts_distance() -> None:
    for room in [0.01, 0.06, 0.2]:
        v = max_safe_speed(room, 100.0, 0.005)
        assert float(braking_distance(v, 100.0, 0.005)) <= room
        assert float(braking_distance(v * (1 + 1e-6), 100.0, 0.005)) > room


def test_segment_safe_cases() -> None:
    dom = Domain((1.0, 1.0))
    centers = np.array([[0.5, 0.5]])
    keep = np.array([0.1])
    start = np.array([[0.35, 0.5], [0.35, 0.5], [0.35, 0.5], [0.95, 0.5]])
    vel = np.array([[3.0, 0.0], [0.5, 0.0], [0.0, 3.0], [3.0, 0.0]])
    ok = segment_safe(start, vel, 100.0, 0.005, dom, centers, keep)
    # fast towards the obstacle: no; slow: yes; tangent: yes; towards the wall: no
    assert ok.tolist() == [False, True, True, False]
    # exactly on the keep-out surface (0.25 is exact in binary): away or tangent yes, in no
    on = np.array([[0.25, 0.5]] * 3)
    vel = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    ok = segment_safe(on, vel, 100.0, 0.005, dom, centers, np.array([0.25]))
    assert ok.tolist() == [True, True, False]


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.floats(10.0, 200.0),
    st.floats(0.001, 0.01),
)
def test_filter_keeps_invariant(seed: int, f_max: float, dt: float) -> None:
    rng = np.random.default_rng(seed)
    dom = Domain((1.0, 1.0))
    centers = np.array([[0.5, 0.5], [0.2, 0.8]])
    keep = np.array([0.12, 0.06])
    v_max = max_safe_speed(0.06, f_max, dt)
    # random states satisfying the invariant
    x = rng.uniform(0, 1, size=(400, 2))
    v = rng.normal(size=(400, 2)) * v_max / 2
    sp = np.linalg.norm(v, axis=1)
    v[sp > v_max] *= (v_max / sp[sp > v_max])[:, None]
    ok = segment_safe(x, np.zeros_like(x), f_max, dt, dom, centers, keep)
    ok &= segment_safe(x + v * dt, v, f_max, dt, dom, centers, keep)
    x, v = x[ok], v[ok]
    u = rng.normal(size=x.shape)
    u *= (f_max / np.linalg.norm(u, axis=1))[:, None]
    for _ in range(30):
        res = braking_filter(x, v, u, f_max, v_max, dt, dom, centers, keep)
        assert np.linalg.norm(res.controls, axis=1).max() <= f_max * (1 + 1e-12)
        x, v = x + v * dt, v + res.controls * dt
        d = np.linalg.norm(x[:, None] - centers[None], axis=-1)
        assert np.all(d >= keep - 1e-12)
        assert np.all((x >= 0) & (x <= 1))
        assert np.linalg.norm(v, axis=1).max() <= v_max * (1 + 1e-12)
        u = rng.normal(size=x.shape)
        u *= (f_max / np.linalg.norm(u, axis=1))[:, None]


def test_braking_stops_speeds_whose_square_underflows() -> None:
    """|v| = 1e-200 squares to 0: it must still stop (not brake by 0 forever: a braking loop of
    the pair filter, or a test's, hung on such a velocity)."""
    from ergocover.control.safety.braking import brake_velocity

    v = np.array([[1.2e-201, -1.3e-201], [3e-310, 0.0], [0.5, 0.0], [0.0, 0.0]])
    out = brake_velocity(v, 20.0, 0.002)
    assert np.all(out[[0, 1, 3]] == 0.0)
    np.testing.assert_allclose(out[2], [0.46, 0.0], rtol=1e-12)
