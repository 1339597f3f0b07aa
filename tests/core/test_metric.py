"""Tests of the spectral ergodic metric (eq. 2-4, 8)."""

from __future__ import annotations

import numpy as np
import pytest

from ergocover.core.basis import FourierBasis
from ergocover.core.densities import GaussianMixture, mu_coefficients
from ergocover.core.domain import Domain
from ergocover.core.metric import ErgodicMetric, phi_from_trajectory


def _setup(lengths: tuple[float, ...], modes: int) -> tuple[FourierBasis, np.ndarray]:
    basis = FourierBasis(Domain(lengths), modes)
    n = len(lengths)
    dens = GaussianMixture(
        means=np.asarray(lengths)[None, :] * 0.4,
        covariances=np.eye(n) * 0.1,
        weights=np.array([1.0]),
    )
    return basis, mu_coefficients(dens, basis, resolution=4 * modes)


def _random_walk(
    rng: np.random.Generator, lengths: tuple[float, ...], steps: int, agents: int
) -> np.ndarray:
    upper = np.asarray(lengths)
    x0 = rng.uniform(0.1, 0.9, size=(agents, len(lengths))) * upper
    inc = rng.normal(scale=0.01, size=(steps, agents, len(lengths)))
    traj = np.concatenate([x0[None], x0[None] + np.cumsum(inc, axis=0)])
    return np.clip(traj, 0.0, upper)


def test_phi_nan_at_t0() -> None:
    basis, mu = _setup((2.0, 1.5), 5)
    metric = ErgodicMetric(basis, mu)
    assert np.isnan(metric.phi())
    assert np.all(np.isnan(metric.coefficients()))
    metric.accumulate(basis.sum_f(basis.tables([[0.3, 0.4]])), 1, 0.01)
    assert np.isfinite(metric.phi())
    metric.reset()
    assert np.isnan(metric.phi())
    assert metric.time == 0.0 and metric.agent_time == 0.0
    assert np.all(metric.trajectory_sum == 0.0)


@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5)])
def test_phi_equals_hand_sum(lengths: tuple[float, ...]) -> None:
    basis, mu = _setup(lengths, 4)
    metric = ErgodicMetric(basis, mu)
    rng = np.random.default_rng(0)
    traj = _random_walk(rng, lengths, 6, 3)
    dt = 0.02
    for x in traj[:-1]:
        metric.accumulate(basis.sum_f(basis.tables(x)), 3, dt)
    # by hand: c_k = (1 / (N t)) sum_{steps, agents} f_k(x) dt
    n = len(lengths)
    ks = basis.wavenumbers()
    total = 0.0
    t = 6 * dt
    for k in ks:
        h = np.sqrt(np.prod(lengths) * np.prod([0.5 if ki else 1.0 for ki in k]))
        fk = np.prod(np.cos(k * np.pi * traj[:-1] / np.asarray(lengths)), axis=-1) / h
        ck = fk.sum() * dt / (3 * t)
        lam = (1.0 + float(k @ k)) ** (-(n + 1) / 2)
        total += lam * (ck - mu[tuple(k)]) ** 2
    assert metric.phi() == pytest.approx(total, rel=1e-12)
    assert metric.time == pytest.approx(t, rel=1e-14)
    assert metric.agent_time == pytest.approx(3 * t, rel=1e-14)
    np.testing.assert_allclose(
        metric.coefficients(), metric.trajectory_sum / (3 * t), rtol=1e-14, atol=0
    )


@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5)])
def test_fixed_point_S_grows_linearly(lengths: tuple[float, ...]) -> None:
    basis, mu = _setup(lengths, 4)
    metric = ErgodicMetric(basis, mu)
    x = np.asarray(lengths)[None, :] * 0.37
    f = basis.evaluate(x)[0]
    dt = 0.01
    for i in range(1, 21):
        metric.accumulate(basis.sum_f(basis.tables(x)), 1, dt)
        t = i * dt
        np.testing.assert_allclose(metric.S(), t * (f - mu), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(
            metric.weighted_S(), basis.lambdas * t * (f - mu), rtol=1e-12, atol=1e-14
        )
    # phi of a stationary agent is constant: c_k = f_k(x)
    assert metric.phi() == pytest.approx(float(np.sum(basis.lambdas * (f - mu) ** 2)), rel=1e-12)


@pytest.mark.parametrize("lengths", [(2.0, 1.5), (1.0, 2.0, 0.5)])
def test_phi_from_trajectory_matches_incremental(lengths: tuple[float, ...]) -> None:
    modes = 8 if len(lengths) == 2 else 5
    basis, mu = _setup(lengths, modes)
    rng = np.random.default_rng(1)
    steps, agents, dt = 40, 3, 0.005
    traj = _random_walk(rng, lengths, steps, agents)
    metric = ErgodicMetric(basis, mu)
    incremental = []
    for x in traj[:-1]:
        metric.accumulate(basis.sum_f(basis.tables(x)), agents, dt)
        incremental.append(metric.phi())
    ref = phi_from_trajectory(basis, mu, traj, dt)
    assert ref.shape == (steps,)
    np.testing.assert_allclose(ref, np.array(incremental), rtol=1e-12, atol=1e-15)
    # and the values are not degenerate
    assert np.ptp(ref) > 1e-3 * ref.max()


def test_active_mask_normalises_by_agent_time() -> None:
    lengths = (2.0, 1.5)
    basis, mu = _setup(lengths, 8)
    rng = np.random.default_rng(2)
    steps, agents, dt = 30, 3, 0.01
    traj = _random_walk(rng, lengths, steps, agents)
    active = np.ones((steps + 1, agents), dtype=bool)
    active[10:, 1] = False  # agent 1 fails at step 10
    active[:5, 2] = False  # agent 2 joins at step 5
    ref = phi_from_trajectory(basis, mu, traj, dt, active=active)

    metric = ErgodicMetric(basis, mu)
    incremental = []
    for x, a in zip(traj[:-1], active[:-1]):
        metric.accumulate(basis.sum_f(basis.tables(x[a])), int(a.sum()), dt)
        incremental.append(metric.phi())
    np.testing.assert_allclose(ref, np.array(incremental), rtol=1e-12, atol=1e-15)

    # by hand at the end: c = sum over active agent-steps of f dt / (active agent-steps * dt)
    f = basis.evaluate(traj[:-1].reshape(-1, 2)).reshape(steps, agents, -1)
    weights = active[:-1].astype(float)
    c = np.einsum("snk,sn->k", f, weights) * dt / (weights.sum() * dt)
    expected = float(np.sum(basis.lambdas.ravel() * (c - mu.ravel()) ** 2))
    assert ref[-1] == pytest.approx(expected, rel=1e-12)
    assert metric.agent_time == pytest.approx(weights.sum() * dt, rel=1e-14)
    # normalising by N t instead would give a different number
    wrong_c = np.einsum("snk,sn->k", f, weights) * dt / (agents * steps * dt)
    wrong = float(np.sum(basis.lambdas.ravel() * (wrong_c - mu.ravel()) ** 2))
    assert abs(wrong - expected) > 1e-3 * expected


def test_state_roundtrip() -> None:
    basis, mu = _setup((2.0, 1.5), 5)
    a = ErgodicMetric(basis, mu)
    a.accumulate(basis.sum_f(basis.tables([[0.3, 0.4], [1.2, 0.9]])), 2, 0.01)
    b = ErgodicMetric(basis, mu)
    b.load_state(a.state())
    assert b.phi() == a.phi()
    np.testing.assert_array_equal(b.S(), a.S())
    assert (b.time, b.agent_time) == (a.time, a.agent_time)


def test_mu_shape_mismatch_raises() -> None:
    basis = FourierBasis(Domain((1.0, 1.0)), 5)
    with pytest.raises(ValueError, match="shape"):
        ErgodicMetric(basis, np.zeros((4, 5)))
