"""Team safety (issue 10): no two agents closer than the keep-out distance, at any step.

The keep-out distance between agent centres is ``D = agent_radius + agent_margin``. Every check
here is computed from the recorded positions and activity (``record_every: 1``, so the records
are every step), independently of the engine's own bookkeeping, which is asserted on too.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from ergocover.control.safety.braking import brake_velocity
from ergocover.control.safety.team import (
    contact_fraction,
    first_order_team_filter,
    nearest_distances,
    second_order_team_filter,
    segment_distance,
)
from ergocover.core.errors import ScenarioError, UnsafeStateWarning
from ergocover.io.build import build_problem
from ergocover.io.loading import load_scenario, scenario_from_dict
from ergocover.sim.engine import simulate
from ergocover.sim.results import Result

FloatArray = NDArray[np.float64]
SLOW = bool(os.environ.get("ERGOCOVER_SLOW"))
FAST_SETTINGS = settings(
    deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much]
)
UPPER = np.array([1.0, 1.0])


# ----------------------------------------------------------------------------- helpers
def brute_segment_min(r: FloatArray, w: FloatArray, samples: int = 4001) -> FloatArray:
    """``min |r + tau w|`` over ``samples`` values of ``tau`` in ``[0, 1]``, per row."""
    tau = np.linspace(0.0, 1.0, samples)
    pts = r[:, None, :] + tau[None, :, None] * w[:, None, :]
    return np.asarray(np.sqrt((pts**2).sum(axis=-1)).min(axis=1))


def spaced_points(rng: np.random.Generator, count: int, keep: float) -> FloatArray:
    """``count`` random points around the middle of the unit square, pairwise >= ``keep`` apart.

    The square they are drawn from grows with ``count`` so that it is far from jammed.
    """
    half = min(0.45, max(0.15, 2.0 * keep * np.sqrt(count)))
    out: list[FloatArray] = []
    for _ in range(100 * count):
        p = rng.uniform(0.5 - half, 0.5 + half, 2)
        if all(np.linalg.norm(p - q) >= keep for q in out):
            out.append(p)
            if len(out) == count:
                return np.array(out)
    raise AssertionError(f"no room for {count} points {keep} apart")


def all_pair_segments(x: FloatArray, step: FloatArray) -> FloatArray:
    """Minimum over every pair of the distance along the relative segment of one step."""
    a, b = np.triu_indices(x.shape[0], k=1)
    return segment_distance(x[a] - x[b], step[a] - step[b])


def braking_positions(x: FloatArray, v: FloatArray, f_max: float, dt: float) -> FloatArray:
    """``(K, N, n)`` positions of agents braking at full force from ``(x, v)`` until at rest."""
    path = [x]
    # full braking stops within ceil(|v| / (F dt)) steps; more would be a bug, not a long path
    limit = int(np.ceil(np.abs(v).sum(axis=1).max(initial=0.0) / (f_max * dt))) + 2
    while np.any(v != 0.0):
        assert len(path) <= limit, "braking does not come to rest"
        x = x + v * dt
        v = brake_velocity(v, f_max, dt)
        path.append(x)
    path.append(x)
    return np.array(path)


def pairwise_braking_min(x: FloatArray, v: FloatArray, f_max: float, dt: float) -> float:
    """Smallest distance of any pair along both braking paths (segments between steps too)."""
    path = braking_positions(x, v, f_max, dt)
    a, b = np.triu_indices(x.shape[0], k=1)
    rel = path[:, a] - path[:, b]
    start = rel[:-1].reshape(-1, x.shape[1])
    seg = (rel[1:] - rel[:-1]).reshape(-1, x.shape[1])
    return float(segment_distance(start, seg).min())


def team_distances(res: Result) -> FloatArray:
    """Per record, the smallest distance of an active/active or active/failed pair (own check).

    Failed agents are those inactive but already placed (finite position); agents that have
    not joined yet have NaN positions.
    """
    x = res.positions
    n_rec, n_agents, _ = x.shape
    active = np.ones((n_rec, n_agents), bool) if res.agent_active is None else res.agent_active
    placed = np.isfinite(x[..., 0])
    failed = placed & ~active
    out = np.full(n_rec, np.inf)
    if n_agents < 2:
        return out
    a, b = np.triu_indices(n_agents, k=1)
    for lo in range(0, n_rec, 256):  # (records, pairs) in chunks: 64 agents give 2016 pairs
        hi = min(lo + 256, n_rec)
        act, fail = active[lo:hi], failed[lo:hi]
        pair = (act[:, a] & act[:, b]) | (act[:, a] & fail[:, b]) | (fail[:, a] & act[:, b])
        d = np.sqrt(((x[lo:hi, a] - x[lo:hi, b]) ** 2).sum(axis=-1))
        out[lo:hi] = np.where(pair, d, np.inf).min(axis=1)
    return out


def assert_team_safe(
    res: Result,
    keep: float,
    bound: float,
    lengths: FloatArray,
    reported: bool = False,
    obstacles_reported: bool = False,
) -> None:
    """Every step: pairs >= keep, active agents outside obstacles and in the domain, bounds.

    Among moving obstacles (``reported``) the guarantee has a documented limit (docs/method.md,
    "Team safety", moving obstacles): an agent cornered by a moving obstacle keeps its escape, and
    the pairs this leaves closer than ``keep`` must be *reported* (``pair_conflicts`` and
    ``samples_below_agent_keepout`` both positive), never silent. With ``obstacles_reported``
    (second order among moving obstacles, a limit of the obstacle braking filter) a sample
    inside an obstacle must come with a positive ``cornered`` count.
    """
    s = res.summary
    d = team_distances(res)
    if reported and s["pair_conflicts"] > 0:
        event("moving obstacles: pair conflicts reported")
        assert d.min() >= keep or s["samples_below_agent_keepout"] > 0
    else:
        assert d.min() >= keep, (float(d.min()), int(np.argmin(d)), keep)
    # the engine's own record agrees with the independent one where both are defined
    assert res.agent_distance is not None
    finite = np.isfinite(d)
    np.testing.assert_allclose(res.agent_distance[finite], d[finite], rtol=1e-12, atol=0)
    active = (
        np.ones(res.positions.shape[:2], bool) if res.agent_active is None else res.agent_active
    )
    x = res.positions
    if res.obstacle_radii.size:
        diff = x[:, :, None, :] - res.obstacle_centers[:, None, :, :]
        clear = np.sqrt((diff**2).sum(axis=-1)) - res.obstacle_radii
        clear = np.where(active[:, :, None], clear, np.inf)
        if obstacles_reported and s["cornered"] > 0:
            if clear.min() < 0.0:
                event("second order among moving obstacles: cornered, inside reported")
            assert clear.min() >= 0.0 or s["samples_inside_obstacles"] > 0
        else:
            assert clear.min() >= 0.0, float(clear.min())
    xa = x[active]
    assert np.all(xa >= 0.0) and np.all(xa <= lengths)
    u = res.controls[active[1:]]
    assert np.sqrt((u**2).sum(axis=-1)).max(initial=0.0) <= bound * (1 + 1e-12)
    if not (obstacles_reported and s["cornered"] > 0):
        # only a failed (parked) agent can be inside: a moving obstacle may run over an agent
        # that cannot move, and the engine counts it (docs/method.md); per step, and the
        # records are a subset of the steps
        parked_inside = 0
        if res.obstacle_radii.size:
            gap = np.sqrt((diff**2).sum(axis=-1)) - res.obstacle_radii
            parked = (~active & np.all(np.isfinite(x), axis=2))[:, :, None]
            parked_inside = int((parked & (gap < 0))[1:].any(axis=2).sum())
        assert s["samples_inside_obstacles"] >= parked_inside
        if parked_inside == 0 and s["samples_inside_obstacles"]:
            assert not active.all()  # between records, a failed agent
            event("a failed agent run over by a moving obstacle, counted")
        every_step = res.t.size > 1 and np.allclose(np.diff(res.t), res.t[1] - res.t[0])
        if every_step and res.t[1] - res.t[0] <= 1.0001 * res.summary["dt"]:
            assert s["samples_inside_obstacles"] == parked_inside
    assert s["samples_outside_domain"] == 0
    assert s["agent_keepout"] == pytest.approx(keep)
    if not (reported and s["pair_conflicts"] > 0):
        assert s["samples_below_agent_keepout"] == 0
        assert s["pair_conflicts"] == 0
        if s["min_agent_distance"] is not None:
            assert s["min_agent_distance"] >= keep
    assert np.all(np.isfinite(res.phi[1:]))


def run_dict(data: dict[str, Any]) -> tuple[Result, float, float, FloatArray]:
    """Build and run a scenario dict; returns the result, ``D``, the control bound, the sides."""
    s = scenario_from_dict(data)
    res = simulate(build_problem(s))
    keep = s.avoidance.agent_radius + s.avoidance.agent_margin
    bound = s.agents.u_max if s.agents.dynamics == "first-order" else s.agents.f_max
    return res, keep, bound, np.asarray(s.domain.lengths)


# ----------------------------------------------------------------------------- contact / segment
vec = st.lists(st.floats(-1.0, 1.0, allow_subnormal=False), min_size=2, max_size=2)


@FAST_SETTINGS
@given(st.lists(st.tuples(vec, vec), min_size=1, max_size=8), st.floats(0.005, 0.5))
def test_contact_fraction_against_sampling(rows: list[Any], keep: float) -> None:
    r = np.array([row[0] for row in rows])
    w = np.array([row[1] for row in rows])
    norm = np.linalg.norm(r, axis=1)
    # the precondition: every pair starts outside the keep-out ball (or at it)
    r = np.where((norm < keep)[:, None], r / np.maximum(norm, 1e-300)[:, None] * keep, r)
    assume(np.all(np.linalg.norm(r, axis=1) >= keep))
    gamma = contact_fraction(r, w, keep)
    assert gamma.shape == (len(rows),)
    assert np.all((gamma >= 0.0) & (gamma <= 1.0))
    scale = 1.0 + np.linalg.norm(r, axis=1) + np.linalg.norm(w, axis=1)
    # up to the first contact the segment keeps the distance ...
    assert np.all(brute_segment_min(r, gamma[:, None] * w) >= keep - 1e-9 * scale)
    # ... and it stops only where the full segment would really enter the ball, at contact
    short = gamma < 1.0
    if short.any():
        assert np.all(segment_distance(r[short], w[short]) < keep * (1 + 1e-9))
        at = np.linalg.norm(r[short] + gamma[short, None] * w[short], axis=1)
        np.testing.assert_allclose(at, keep, rtol=1e-6)
    # where it does not stop, the whole segment is clear
    assert np.all(brute_segment_min(r[~short], w[~short]) >= keep - 1e-9 * scale[~short])


def test_contact_fraction_cases() -> None:
    keep = 0.02
    r = np.array([[0.04, 0.0], [0.04, 0.0], [0.02, 0.0], [0.02, 0.0], [0.0, 0.02], [0.05, 0.0]])
    w = np.array([[-0.04, 0.0], [0.04, 0.0], [-0.01, 0.0], [0.0, 0.01], [0.1, 0.0], [0, 0]])
    gamma = contact_fraction(r, w, keep)
    # head-on: contact after half of it; receding: 1; at contact and approaching: 0;
    # at contact, moving tangentially (then away): 1; standing still: 1
    np.testing.assert_allclose(gamma, [0.5, 1.0, 0.0, 1.0, 1.0, 1.0])


@FAST_SETTINGS
@given(st.lists(st.tuples(vec, vec), min_size=1, max_size=8))
def test_segment_distance_against_sampling(rows: list[Any]) -> None:
    r = np.array([row[0] for row in rows])
    w = np.array([row[1] for row in rows])
    d = segment_distance(r, w)
    brute = brute_segment_min(r, w)
    assert np.all(d <= brute + 1e-12)
    # the sampling is at most half a sample spacing from the true minimum
    assert np.all(brute <= d + 0.5 * np.linalg.norm(w, axis=1) / 4000 + 1e-12)
    np.testing.assert_allclose(segment_distance(np.array([[3.0, 4.0]]), np.zeros((1, 2))), [5.0])


# ----------------------------------------------------------------------------- first order filter
@st.composite
def first_order_crowds(draw: st.DrawFn) -> tuple[FloatArray, FloatArray, float, float]:
    seed = draw(st.integers(0, 2**32 - 1))
    keep = draw(st.sampled_from([0.01, 0.02, 0.05]))
    count = draw(st.integers(2, 80 if keep < 0.05 else 20))  # above 48: the cell grid
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):
        x = spaced_points(rng, count, keep)
    else:  # a lattice at exactly the keep-out distance: every neighbour at contact
        side = int(np.ceil(np.sqrt(count)))
        g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)
        x = 0.3 + keep * g[:count].astype(float)
        keep = min(keep, float(nearest_distances(x).min()))  # rounding: contact is contact
    u_max = 5.0
    u = rng.normal(size=x.shape)
    u *= (u_max * rng.uniform(0, 1, count) / np.linalg.norm(u, axis=1))[:, None]
    dt = draw(st.sampled_from([0.001, 0.004, 0.01]))
    return x, u, dt, keep


@FAST_SETTINGS
@given(first_order_crowds())
def test_first_order_filter_properties(case: tuple[FloatArray, FloatArray, float, float]) -> None:
    x, u, dt, keep = case
    assert nearest_distances(x).min() >= keep
    res = first_order_team_filter(x, u, dt, keep, UPPER)
    out = res.controls
    # never longer, never another direction: out = alpha u with alpha in [0, 1]
    alpha = np.einsum("ni,ni->n", out, u) / np.maximum(np.einsum("ni,ni->n", u, u), 1e-300)
    assert np.all((alpha >= 0.0) & (alpha <= 1.0 + 1e-12))
    np.testing.assert_allclose(out, alpha[:, None] * u, atol=1e-15)
    # every pair keeps D along the whole relative segment of the step
    assert all_pair_segments(x, out * dt).min() >= keep
    assert res.conflicts == 0
    # bookkeeping: acted = shortened, held = stopped
    np.testing.assert_array_equal(res.acted, np.any(out != u, axis=1))
    np.testing.assert_array_equal(res.held[res.acted], alpha[res.acted] == 0.0)


def test_first_order_filter_leaves_free_steps_alone() -> None:
    x = np.array([[0.2, 0.2], [0.8, 0.8], [0.2, 0.8]])
    u = np.array([[1.0, 0.0], [0.0, -1.0], [3.0, 4.0]])
    res = first_order_team_filter(x, u, 0.001, 0.02, UPPER)
    assert res.controls is u and not res.acted.any() and not res.held.any()


def test_first_order_filter_is_reciprocal() -> None:
    """A symmetric head-on pair gives way equally and ends exactly at contact."""
    x = np.array([[0.47, 0.5], [0.53, 0.5]])  # 0.06 apart
    u = np.array([[5.0, 0.0], [-5.0, 0.0]])
    dt = 0.008  # each would move 0.04: the relative step 0.08 crosses the ball
    res = first_order_team_filter(x, u, dt, 0.02, UPPER)
    # contact after (0.06 - 0.02) / 0.08 = 1/2 of the step, for both
    np.testing.assert_allclose(res.controls, 0.5 * u, rtol=1e-8)
    np.testing.assert_array_equal(res.controls[0], -res.controls[1])
    end = x + res.controls * dt
    assert np.linalg.norm(end[0] - end[1]) >= 0.02
    np.testing.assert_allclose(np.linalg.norm(end[0] - end[1]), 0.02, rtol=1e-8)
    assert res.acted.all() and not res.held.any()


def test_first_order_filter_respects_parked_agents() -> None:
    x = np.array([[0.45, 0.5], [0.2, 0.2]])
    parked = np.array([[0.5, 0.5], [0.2, 0.3]])
    u = np.array([[5.0, 0.0], [0.0, 5.0]])
    dt = 0.01  # 0.05 per step: the first would pass through the parked agent ahead
    res = first_order_team_filter(x, u, dt, 0.02, UPPER, parked)
    assert res.controls.shape == (2, 2)
    a = np.repeat(np.arange(2), 2)
    b = np.tile(np.arange(2), 2)
    d = segment_distance(x[a] - parked[b], res.controls[a] * dt)
    assert d.min() >= 0.02
    # the parked agent does not give way: the mover stops exactly at contact, alone
    np.testing.assert_allclose(res.controls[0], [3.0, 0.0], rtol=1e-7)  # 0.03 in 0.01
    np.testing.assert_allclose(res.controls[1], [0.0, 5.0])  # 0.08 away from its parked one
    assert res.acted.tolist() == [True, False]


def test_first_order_filter_locked_agents_do_not_give_way() -> None:
    x = np.array([[0.47, 0.5], [0.53, 0.5]])
    u = np.array([[5.0, 0.0], [-5.0, 0.0]])
    locked = np.array([True, False])
    res = first_order_team_filter(x, u, 0.004, 0.02, UPPER, locked=locked)
    np.testing.assert_array_equal(res.controls[0], u[0])
    # the free partner alone closes at most 0.06 - 0.02 - 0.02 (what the locked one moves)
    end = x + res.controls * 0.004
    assert np.linalg.norm(end[0] - end[1]) >= 0.02
    assert res.controls[1, 0] > -5.0


@FAST_SETTINGS
@given(first_order_crowds(), st.integers(0, 2**16))
def test_first_order_filter_with_parked_crowd(
    case: tuple[FloatArray, FloatArray, float, float], split: int
) -> None:
    x, u, dt, keep = case
    k = 1 + split % max(1, x.shape[0] - 1)  # the first k move, the others are parked
    res = first_order_team_filter(x[:k], u[:k], dt, keep, UPPER, x[k:] if k < len(x) else None)
    steps = np.concatenate([res.controls * dt, np.zeros((len(x) - k, 2))])
    a, b = np.triu_indices(len(x), k=1)
    mover = a < k
    d = segment_distance(x[a[mover]] - x[b[mover]], steps[a[mover]] - steps[b[mover]])
    assert d.min(initial=np.inf) >= keep


# ----------------------------------------------------------------------------- second order filter
@st.composite
def second_order_teams(draw: st.DrawFn) -> tuple[FloatArray, FloatArray, int, float, float]:
    seed = draw(st.integers(0, 2**32 - 1))
    count = draw(st.integers(2, 60))
    f_max = draw(st.sampled_from([20.0, 100.0]))
    dt = draw(st.sampled_from([0.002, 0.005, 0.01]))
    rng = np.random.default_rng(seed)
    x = spaced_points(rng, count, 0.02)
    return x, np.zeros_like(x), seed, f_max, dt


@FAST_SETTINGS
@given(second_order_teams(), st.integers(5, 25))
def test_second_order_filter_keeps_pairwise_braking_invariant(
    case: tuple[FloatArray, FloatArray, int, float, float], steps: int
) -> None:
    """From rest, random bounded forces, filtered: the invariant holds after every step."""
    x, v, seed, f_max, dt = case
    keep = 0.02
    rng = np.random.default_rng(seed + 1)
    # convergent pushes (towards the middle) so that pairs actually approach each other
    for _ in range(steps):
        u = (0.5 - x) + 0.3 * rng.normal(size=x.shape)
        u *= (f_max / np.maximum(np.linalg.norm(u, axis=1), 1e-12))[:, None]
        res = second_order_team_filter(x, v, u, f_max, dt, keep, UPPER)
        out = res.controls
        assert np.linalg.norm(out, axis=1).max() <= f_max * (1 + 1e-12)
        # braking agents get exactly the braking control
        vb = brake_velocity(v, f_max, dt)
        np.testing.assert_allclose(v[res.held] + out[res.held] * dt, vb[res.held], atol=1e-12)
        np.testing.assert_array_equal(out[~res.held], u[~res.held])
        # the step itself keeps D (x -> x + v dt is fixed by the state) ...
        assert all_pair_segments(x, v * dt).min() >= keep
        x, v = x + v * dt, v + out * dt
        # ... and from the new state, braking both keeps D
        assert pairwise_braking_min(x, v, f_max, dt) >= keep
    assert nearest_distances(x).min() >= keep


def test_second_order_head_on_pair_brakes_both() -> None:
    f_max, dt, keep = 100.0, 0.005, 0.02
    x = np.array([[0.4, 0.5], [0.6, 0.5]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert pairwise_braking_min(x, v, f_max, dt) >= keep
    for _ in range(200):
        u = np.array([[f_max, 0.0], [-f_max, 0.0]])  # full throttle at each other
        res = second_order_team_filter(x, v, u, f_max, dt, keep, UPPER)
        x, v = x + v * dt, v + res.controls * dt
        assert np.linalg.norm(x[0] - x[1]) >= keep
    # symmetric: both give way the same, and they end at rest facing each other
    np.testing.assert_allclose(x[0] - 0.5, 0.5 - x[1], atol=1e-12)
    assert np.linalg.norm(v) < 1.0


def test_second_order_respects_parked_agents() -> None:
    f_max, dt, keep = 100.0, 0.005, 0.02
    x = np.array([[0.3, 0.5]])
    v = np.array([[0.0, 0.0]])
    parked = np.array([[0.5, 0.5]])
    closest = np.inf
    for _ in range(300):
        u = np.array([[f_max, 0.0]])
        res = second_order_team_filter(x, v, u, f_max, dt, keep, UPPER, parked)
        x, v = x + v * dt, v + res.controls * dt
        closest = min(closest, float(np.linalg.norm(x[0] - parked[0])))
    assert keep <= closest < 2 * keep  # it came close, and stopped in time


# ----------------------------------------------------------------------------- random scenarios
MOTIONS = ("static", "constant_velocity", "sinusoid", "waypoints", "random_walk")


@st.composite
def team_scenarios(draw: st.DrawFn, max_agents: int = 64, max_steps: int = 160) -> dict[str, Any]:
    second = draw(st.booleans())
    lengths = [draw(st.floats(0.6, 1.4)) for _ in range(2)]
    radius = draw(st.sampled_from([0.0, 0.005, 0.01, 0.02]))
    margin = draw(st.sampled_from([0.005, 0.01, 0.02]))
    keep = radius + margin
    obstacles: list[dict[str, Any]] = []
    if second:
        f_max = draw(st.sampled_from([30.0, 100.0, 200.0]))
        dt = draw(st.sampled_from([0.002, 0.005, 0.01]))
        speed_scale = 0.5  # the validator's escape check keeps obstacles slow
    else:
        u_max = draw(st.floats(0.5, 6.0))
        dt = draw(st.sampled_from([0.001, 0.002, 0.005]))
        speed_scale = 0.8 * u_max
    for _ in range(draw(st.integers(0, 5))):
        r = draw(st.floats(0.03, 0.15))
        om = draw(st.sampled_from([0.005, 0.01, 0.02]))
        band = draw(st.floats(0.02, 0.08))
        kind = draw(st.sampled_from(MOTIONS))
        # a moving obstacle keeps its keep-out ball in the domain (else the validator refuses)
        lo = 0.0 if kind == "static" else r + om
        c = [draw(st.floats(lo, L - lo)) for L in lengths]
        o: dict[str, Any] = {"center": c, "radius": r, "margin": om, "band": band}
        speed = draw(st.floats(0.05, 1.0)) * speed_scale
        if kind == "constant_velocity":
            angle = draw(st.floats(0, 2 * np.pi))
            o["motion"] = {"kind": kind, "velocity": [speed * np.cos(angle), speed * np.sin(angle)]}
        elif kind == "sinusoid":
            room = [min(ci - lo, L - lo - ci) for ci, L in zip(c, lengths)]
            amp = [draw(st.floats(0.0, 1.0)) * min(0.2, max(q, 0.0)) for q in room]
            period = [draw(st.floats(0.5, 4.0)) for _ in range(2)]
            o["motion"] = {"kind": kind, "amplitude": amp, "period": period}
        elif kind == "waypoints":
            n_pts = draw(st.integers(1, 3))
            pts = [[draw(st.floats(lo, L - lo)) for L in lengths] for _ in range(n_pts)]
            o["motion"] = {"kind": kind, "points": pts, "speed": speed}
        elif kind == "random_walk":
            o["motion"] = {"kind": kind, "speed": speed, "turn": draw(st.floats(0.0, 5.0))}
        if all(
            np.linalg.norm(np.subtract(c, q["center"])) > r + q["radius"] + 0.05 for q in obstacles
        ):
            obstacles.append(o)
    count = draw(st.integers(2, max_agents))
    agents: dict[str, Any] = {"count": count}
    layout = draw(st.sampled_from(["random", "random", "lattice"]))
    if layout == "lattice":
        # a crowd at (just above) the keep-out distance, in a corner of the domain
        spacing = keep * draw(st.sampled_from([1.0, 1.0 + 1e-9, 1.2, 2.0]))
        side = int(np.ceil(np.sqrt(count)))
        g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:count]
        origin = [draw(st.floats(0.0, 0.3)) for _ in range(2)]
        pos = np.asarray(origin) + spacing * g
        for o in obstacles:  # the crowd flows around the obstacles (at t = 0)
            gap = np.linalg.norm(pos - np.asarray(o["center"]), axis=1)
            pos = pos[gap >= o["radius"] + o["margin"]]
        assume(pos.shape[0] >= 2)
        count = pos.shape[0]
        agents = {"positions": pos.tolist()}
    if second:
        agents.update(dynamics="second-order", f_max=f_max)
    else:
        agents["u_max"] = u_max
    steps = draw(st.integers(40, max_steps))
    duration = steps * dt
    events: list[dict[str, Any]] = []
    failed: set[int] = set()
    for _ in range(draw(st.integers(0, 3))):
        t = draw(st.integers(0, steps)) * dt
        if draw(st.booleans()):
            agent = draw(st.integers(0, count - 1))
            if agent not in failed:
                failed.add(agent)
                events.append({"time": t, "kind": "fail", "agent": agent})
        else:
            join: dict[str, Any] = {"time": t, "kind": "join"}
            if draw(st.booleans()):
                join["position"] = [draw(st.floats(0.0, L)) for L in lengths]
            events.append(join)
    return {
        "domain": {"lengths": lengths},
        "basis": {"modes": 8},
        "target": {"resolution": 16, "mask_obstacles": draw(st.booleans())},
        "agents": agents,
        "obstacles": obstacles,
        "avoidance": {
            "bump": draw(st.sampled_from(["linear_b", "linear", "quadratic", "exponential"])),
            "inter_agent": True,
            "agent_radius": radius,
            "agent_margin": margin,
        },
        "events": events,
        "simulation": {
            "dt": dt,
            "duration": duration,
            "record_every": 1,
            "seed": draw(st.integers(0, 2**16)),
            # short stuck windows so that escapes (and their interplay with the pairs) happen
            "stuck_window": draw(st.sampled_from([20, 50, 10_000])) * dt,
        },
    }


def check_random_scenario(data: dict[str, Any]) -> Result:
    try:
        res, keep, bound, lengths = run_dict(data)
    except ScenarioError:
        assume(False)
        raise
    moving = any(o.get("motion", {}).get("kind", "static") != "static" for o in data["obstacles"])
    second = data["agents"].get("dynamics") == "second-order"
    event(f"{'second' if second else 'first'} order, {'moving' if moving else 'static'} obstacles")
    assert_team_safe(res, keep, bound, lengths, moving, obstacles_reported=second and moving)
    return res


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(team_scenarios(max_agents=24, max_steps=80))
def test_random_team_scenarios_are_safe(data: dict[str, Any]) -> None:
    check_random_scenario(data)


@pytest.mark.slow
@settings(
    max_examples=400,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(team_scenarios(max_agents=64, max_steps=300))
def test_random_team_scenarios_are_safe_deep(data: dict[str, Any]) -> None:
    check_random_scenario(data)


@pytest.mark.long
def test_known_case_a_slide_towards_a_partner_outside_the_proposals_reach() -> None:
    # found by the deep run: the slide of agent 55 turned its proposal and sped it up, towards
    # agent 13, whose pair the candidate search (sized by the proposals' reach) had left out;
    # they ended 0.004 apart at keep-out 0.005. Candidates now use the reach of any velocity
    # within the force bound.
    data = {
        "domain": {"lengths": [0.875, 0.625]},
        "basis": {"modes": 8},
        "target": {"resolution": 16, "mask_obstacles": False},
        "agents": {"count": 63, "dynamics": "second-order", "f_max": 30.0},
        "obstacles": [],
        "avoidance": {
            "bump": "linear_b",
            "inter_agent": True,
            "agent_radius": 0.0,
            "agent_margin": 0.005,
        },
        "events": [],
        "simulation": {
            "dt": 0.01,
            "duration": 1.26,
            "record_every": 1,
            "seed": 0,
            "stuck_window": 0.2,
        },
    }
    res, keep, bound, lengths = run_dict(data)
    assert_team_safe(res, keep, bound, lengths)


def test_known_case_steering_out_of_a_margin_keeps_the_speed_cap() -> None:
    # found by the deep run: two agents beside an obstacle moving at 0.5 escaped at full force
    # (f_max dt = 2) and were then steered out of the margin at full force again, reaching 4
    # above the cap 2.8; the next step's guard refused the state (moved 0.01 off the wall
    # since, as moving obstacles now keep an agent's step from the walls)
    data = {
        "domain": {"lengths": [1.0, 1.0]},
        "basis": {"modes": 8},
        "target": {"resolution": 16, "mask_obstacles": False},
        "agents": {
            "positions": [[0.155, 0.25], [0.145, 0.26]],
            "dynamics": "second-order",
            "f_max": 200.0,
        },
        "obstacles": [
            {"center": [0.0, 0.0], "radius": 0.0625, "margin": 0.005, "band": 0.0625},
            {
                "center": [0.10375, 0.203125],
                "radius": 0.0625,
                "margin": 0.005,
                "band": 0.03125,
                "motion": {"kind": "constant_velocity", "velocity": [0.5, 0.0]},
            },
        ],
        "avoidance": {
            "bump": "linear_b",
            "inter_agent": True,
            "agent_radius": 0.0,
            "agent_margin": 0.005,
        },
        "events": [],
        "simulation": {
            "dt": 0.01,
            "duration": 0.4,
            "record_every": 1,
            "seed": 0,
            "stuck_window": 0.2,
        },
    }
    res, keep, bound, lengths = run_dict(data)
    assert_team_safe(res, keep, bound, lengths, True, obstacles_reported=True)
    assert res.velocities is not None
    speeds = np.sqrt((res.velocities**2).sum(axis=-1))
    assert speeds.max() <= 2.8125 * (1 + 1e-9)  # the guard's tolerance on the cap


POCKET_CASE: dict[str, Any] = {
    "domain": {"lengths": [0.9609326064640111, 0.9693201191169841]},
    "basis": {"modes": 8},
    "target": {"resolution": 16, "mask_obstacles": False},
    "agents": {
        "positions": [
            [0.0, 0.08732634580683946],
            [0.012, 0.08732634580683946],
            [0.024, 0.08732634580683946],
            [0.036000000000000004, 0.08732634580683946],
            [0.048, 0.08732634580683946],
            [0.06, 0.08732634580683946],
            [0.07200000000000001, 0.08732634580683946],
            [0.084, 0.08732634580683946],
            [0.0, 0.09932634580683945],
            [0.012, 0.09932634580683945],
            [0.024, 0.09932634580683945],
            [0.036000000000000004, 0.09932634580683945],
            [0.048, 0.09932634580683945],
            [0.06, 0.09932634580683945],
            [0.07200000000000001, 0.09932634580683945],
            [0.084, 0.09932634580683945],
            [0.0, 0.11132634580683945],
            [0.012, 0.11132634580683945],
            [0.024, 0.11132634580683945],
            [0.036000000000000004, 0.11132634580683945],
            [0.048, 0.11132634580683945],
            [0.06, 0.11132634580683945],
            [0.07200000000000001, 0.11132634580683945],
            [0.084, 0.11132634580683945],
            [0.0, 0.12332634580683946],
            [0.012, 0.12332634580683946],
            [0.024, 0.12332634580683946],
            [0.036000000000000004, 0.12332634580683946],
            [0.048, 0.12332634580683946],
            [0.06, 0.12332634580683946],
            [0.07200000000000001, 0.12332634580683946],
            [0.084, 0.12332634580683946],
            [0.0, 0.13532634580683944],
            [0.012, 0.13532634580683944],
            [0.024, 0.13532634580683944],
            [0.036000000000000004, 0.13532634580683944],
            [0.048, 0.13532634580683944],
            [0.06, 0.13532634580683944],
            [0.07200000000000001, 0.13532634580683944],
            [0.084, 0.13532634580683944],
            [0.0, 0.14732634580683945],
            [0.012, 0.14732634580683945],
            [0.024, 0.14732634580683945],
            [0.036000000000000004, 0.14732634580683945],
            [0.048, 0.14732634580683945],
            [0.06, 0.14732634580683945],
            [0.07200000000000001, 0.14732634580683945],
            [0.084, 0.14732634580683945],
            [0.0, 0.15932634580683946],
            [0.012, 0.15932634580683946],
            [0.024, 0.15932634580683946],
            [0.036000000000000004, 0.15932634580683946],
            [0.048, 0.15932634580683946],
            [0.06, 0.15932634580683946],
            [0.07200000000000001, 0.15932634580683946],
            [0.084, 0.15932634580683946],
            [0.0, 0.17132634580683948],
            [0.012, 0.17132634580683948],
            [0.024, 0.17132634580683948],
            [0.036000000000000004, 0.17132634580683948],
            [0.048, 0.17132634580683948],
        ],
        "u_max": 4.0563901238217674,
    },
    "obstacles": [
        {"center": [0.0, 0.0], "radius": 0.06309292454683388, "margin": 0.005, "band": 0.03},
        {
            "center": [0.5, 0.5],
            "radius": 0.08499999999999999,
            "margin": 0.005,
            "band": 0.02,
            "motion": {
                "kind": "sinusoid",
                "amplitude": [0.0, 0.0],
                "period": [3.1022741863933163, 0.5],
            },
        },
        {
            "center": [0.12159863841617344, 0.7400631162359613],
            "radius": 0.06929530534723913,
            "margin": 0.005,
            "band": 0.03211923367079247,
            "motion": {
                "kind": "constant_velocity",
                "velocity": [-0.7343579839657989, -2.8638951229303764],
            },
        },
    ],
    "avoidance": {
        "bump": "linear_b",
        "inter_agent": True,
        "agent_radius": 0.0,
        "agent_margin": 0.01,
    },
    "events": [
        {"time": 0.001, "kind": "fail", "agent": 1},
        {"time": 0.0, "kind": "fail", "agent": 47},
        {"time": 0.0, "kind": "join"},
    ],
    "simulation": {
        "dt": 0.001,
        "duration": 0.092,
        "record_every": 1,
        "seed": 0,
        "stuck_window": 0.05,
    },
}


def test_known_case_a_crowd_packed_in_a_closing_pocket_keeps_the_obstacles() -> None:
    # found by a deep run (a strict xfail until fe8591c): 64 agents packed in a corner pocket
    # between the walls, a static obstacle and an obstacle moving at 0.73 u_max; one agent was
    # cornered and ended 0.0004 inside an obstacle. Agents pushed apart there now take the
    # moving-obstacle filter's step, and the case keeps every margin; what is left between
    # agents is counted (the documented exception among moving obstacles)
    s = run_dict(POCKET_CASE)[0].summary
    assert s["samples_inside_obstacles"] == 0
    assert s["min_clearance"] >= 0.005 * (1 - 1e-9)  # every obstacle's margin
    assert s["samples_below_agent_keepout"] == 0 or s["pair_conflicts"] > 0


# ----------------------------------------------------------------------------- hard cases
# an exactly representable keep-out distance, so that "exactly at contact" is exact
HALF = 0.0078125
EXACT = 2 * HALF  # 0.015625


def hard_case(
    positions: list[list[float]],
    second: bool,
    *,
    peak: list[float] | None = None,
    events: list[dict[str, Any]] | None = None,
    duration: float = 0.6,
    half: float = HALF,
) -> dict[str, Any]:
    """A scenario without obstacles whose target (a narrow Gaussian at ``peak``) draws the team."""
    density: dict[str, Any] = {"kind": "uniform"}
    if peak is not None:
        cov = [[0.002, 0.0], [0.0, 0.002]]
        density = {"kind": "gaussian_mixture", "components": [{"mean": peak, "cov": cov}]}
    agents: dict[str, Any] = {"positions": positions}
    if second:
        agents.update(dynamics="second-order", f_max=100.0)
    dt = 0.005 if second else 0.001
    return {
        "basis": {"modes": 16},
        "target": {"density": density, "resolution": 40},
        "agents": agents,
        "obstacles": [],
        "avoidance": {"agent_radius": half, "agent_margin": half},
        "events": events or [],
        "simulation": {"dt": dt, "duration": duration, "record_every": 1, "stuck_window": 0.1},
    }


def stuck_count(res: Result, window: int, radius: float = 0.005) -> int:
    """The stuck events recomputed from the positions: agents active at a window's end that
    moved less than ``radius`` over it (the engine's definition, from the record)."""
    x = res.positions
    active = np.ones(x.shape[:2], bool) if res.agent_active is None else res.agent_active
    ends = np.arange(window, x.shape[0], window)
    moved = np.linalg.norm(x[ends] - x[ends - window], axis=-1)
    return int((active[ends] & (moved < radius)).sum())


def ring(count: int, radius: float = 0.3) -> list[list[float]]:
    a = np.arange(count) * (2 * np.pi / count)
    return (0.5 + radius * np.stack([np.cos(a), np.sin(a)], axis=1)).tolist()


BOX = [[0.5, 0.5], [0.5 + EXACT, 0.5], [0.5 - EXACT, 0.5], [0.5, 0.5 + EXACT], [0.5, 0.5 - EXACT]]

HARD: dict[str, dict[str, Any]] = {
    # on the axis of symmetry the gradient has no y part: the two drive straight at each other
    "head-on pair": dict(positions=[[0.3, 0.5], [0.7, 0.5]], peak=[0.5, 0.5]),
    "ring of 12 converging": dict(positions=ring(12), peak=[0.5, 0.5]),
    "ring of 16 converging": dict(positions=ring(16, 0.2), peak=[0.5, 0.5]),
    "two at the keep-out exactly": dict(
        positions=[[0.5, 0.5], [0.5 + EXACT, 0.5]], peak=[0.5078125, 0.5]
    ),
    "boxed in by four": dict(positions=BOX, peak=[0.5, 0.5]),
}


@pytest.mark.parametrize("second", [False, True], ids=["first-order", "second-order"])
@pytest.mark.parametrize("case", list(HARD), ids=list(HARD))
def test_hard_cases_are_safe(case: str, second: bool) -> None:
    data = hard_case(second=second, **HARD[case])
    assert scenario_from_dict(data).avoidance.team_keepout == EXACT
    res, keep, bound, lengths = run_dict(data)
    assert_team_safe(res, keep, bound, lengths)
    s = res.summary
    # the cases are hard: the team really comes to (near) contact; the stuck count is true
    assert team_distances(res).min() < 1.5 * EXACT
    dt = data["simulation"]["dt"]
    assert s["stuck_events"] == stuck_count(res, int(round(0.1 / dt)))
    if case == "two at the keep-out exactly":
        assert team_distances(res)[0] == EXACT


@pytest.mark.parametrize("second", [False, True], ids=["first-order", "second-order"])
def test_boxed_in_by_four_failed_agents(second: bool) -> None:
    """Four agents fail at t = 0 around a fifth: it cannot pass between them (the gaps are
    sqrt(2) D wide, it needs 2 D), so it is held for the whole run, safely, and reported stuck
    in every stuck window."""
    events = [{"time": 0.0, "kind": "fail", "agent": k} for k in range(1, 5)]
    data = hard_case(BOX, second, peak=[0.9, 0.9], events=events, duration=0.5)
    res, keep, bound, lengths = run_dict(data)
    assert_team_safe(res, keep, bound, lengths)
    assert res.agent_active is not None and res.agent_active[:, 0].all()
    assert not res.agent_active[:, 1:].any()
    # it never leaves the box: within D of the centre at every step
    assert np.linalg.norm(res.positions[:, 0] - 0.5, axis=1).max() < EXACT
    dt = data["simulation"]["dt"]
    window = int(round(0.1 / dt))
    s = res.summary
    assert s["stuck_events"] == stuck_count(res, window) == res.positions.shape[0] // window
    assert s["pair_filter_acted"] + s["safety_filter_acted"] > 0


@pytest.mark.parametrize("second", [False, True], ids=["first-order", "second-order"])
def test_failure_while_moving_is_safe(second: bool) -> None:
    """An agent fails while heading for another (second order: at speed, so it brakes to rest
    instead of stopping at once); nobody comes closer than D, and the failed agent is avoided."""
    t_fail = 0.005 if second else 0.001  # after one step
    events = [{"time": t_fail, "kind": "fail", "agent": 0}]
    # the target lies just beside the failed agent: the other one is drawn to it
    data = hard_case([[0.45, 0.5], [0.55, 0.5]], second, peak=[0.47, 0.5], events=events)
    if second:  # heading for each other at 2 (the braking paths keep 0.05 apart)
        data["agents"]["velocities"] = [[2.0, 0.0], [-2.0, 0.0]]
    res, keep, bound, lengths = run_dict(data)
    assert_team_safe(res, keep, bound, lengths)
    x0 = res.positions[:, 0]
    step = 1
    assert res.agent_active is not None and not res.agent_active[step:, 0].any()
    if second:
        assert res.velocities is not None
        assert np.linalg.norm(res.velocities[step, 0]) > 1.0  # it failed at speed ...
        assert x0[step + 1, 0] > x0[step, 0]  # ... and coasts while braking, to rest
        assert np.all(res.velocities[step + 4 :, 0] == 0.0)
    else:
        assert np.all(x0[step:] == x0[step])  # a first-order agent stops at once
    assert team_distances(res).min() < 2.0 * EXACT  # the other one came close, and kept D


def test_join_waits_for_a_free_place() -> None:
    """A join at an occupied place waits until the agent there has moved away (join_delays)."""
    events = [{"time": 0.001, "kind": "join", "position": [0.5, 0.5]}]
    data = hard_case([[0.5, 0.5], [0.2, 0.2]], False, peak=[0.9, 0.9], events=events)
    res, keep, bound, lengths = run_dict(data)
    assert_team_safe(res, keep, bound, lengths)
    s = res.summary
    assert s["join_delays"] > 0
    joined = np.flatnonzero(res.agent_active[:, 2])  # type: ignore[index]
    assert joined[0] == 1 + s["join_delays"]  # one delay per step of waiting
    np.testing.assert_array_equal(res.positions[joined[0], 2], [0.5, 0.5])


def test_agent_failure_scenario_keeps_distance_from_failed_agents() -> None:
    """The CLI-level agent-failure scenario: active agents keep D from the failed ones."""
    s = load_scenario("agent-failure", ["simulation.record_every=1"])  # every step recorded
    assert s.simulation.record_every == 1
    res = simulate(build_problem(s))
    keep = s.avoidance.team_keepout
    assert keep == pytest.approx(0.02)
    assert_team_safe(res, keep, s.agents.u_max, np.asarray(s.domain.lengths))
    # the failed agents (0 and 1, from t = 2) are measured against every active agent
    assert res.agent_active is not None
    x, act = res.positions, res.agent_active
    failed = ~act[:, :2]
    assert failed[2001:].all()
    gaps = np.linalg.norm(x[:, :, None] - x[:, None, :2], axis=-1)  # (T, N, 2)
    valid = act[:, :, None] & failed[:, None, :]
    assert gaps[valid].min() >= keep


# ----------------------------------------------------------------------------- built-in swarms
@pytest.mark.parametrize(
    ("name", "engine"),
    [
        ("swarm-32", "numpy"),
        ("swarm-32", "numba"),
        ("swarm-16-second-order", "numpy"),
        ("swarm-16-second-order", "numba"),
    ],
)
def test_swarm_scenarios_are_safe(name: str, engine: str) -> None:
    if engine == "numba":
        pytest.importorskip("numba")
    duration = 10.0 if SLOW else 0.5
    s = load_scenario(
        name,
        [
            f"simulation.duration={duration}",
            "simulation.record_every=1",
            f"simulation.engine={engine}",  # the default (auto) is numba for both orders
        ],
    )
    assert s.description
    assert s.agents.positions is None and s.agents.count == (32 if name == "swarm-32" else 16)
    res = simulate(build_problem(s))
    bound = s.agents.u_max if s.agents.dynamics == "first-order" else s.agents.f_max
    assert_team_safe(res, s.avoidance.team_keepout, bound, np.asarray(s.domain.lengths))
    if SLOW or name == "swarm-32":
        assert res.summary["pair_filter_acted"] > 0  # the swarm is dense enough to need it


@pytest.mark.long
@pytest.mark.parametrize(
    ("name", "seed", "engine"),
    [("paper-dynamic", 3, "numba"), ("dynamic-random", 1, "numpy")],
)
def test_known_case_crowds_among_moving_obstacles_keep_the_obstacle_margin(
    name: str, seed: int, engine: str
) -> None:
    # found by a fresh-clone trial: 60 agents among moving obstacles. Agents pushed apart
    # (closer than the keep-out) took a static filter's step against the next centres, and
    # the pair filter then shortened other agents' steps without asking where the obstacles
    # would be: an agent ended 0.0008 inside a keep-out ball (clearance 0.0077-0.0092
    # against a margin of 0.01). Obstacle safety is never traded for a pair.
    pytest.importorskip("numba")
    from ergocover.api import prepare

    # whether this chaotic run has a pair conflict differs across CPUs: the property is that
    # obstacle safety holds, and that a pair left close is counted and warned about
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnsafeStateWarning)
        problem = prepare(
            name,
            [
                "agents.positions=null",
                "agents.count=60",
                "simulation.duration=1.5",
                f"simulation.seed={seed}",
                f"simulation.engine={engine}",
            ],
        )
        result = simulate(problem)
    s = result.summary
    assert s.samples_inside_obstacles == 0
    assert s.samples_outside_domain == 0
    margin = float(problem.obstacles.margins.min())
    assert s.min_clearance is not None and s.min_clearance >= margin * (1 - 1e-9)
    # what is left between agents is counted (the documented exception), never silent
    assert s.samples_below_agent_keepout == 0 or s.pair_conflicts > 0


def test_close_pairs_are_described_with_failed_agents_and_a_count_of_the_rest() -> None:
    from ergocover.control.safety.team import describe_close_pairs

    a = np.arange(7)
    b = np.array([1, 2, 3, 4, 9, 8, 8])
    d = np.full(7, 0.015)
    text = describe_close_pairs(a, b, d, 8)
    assert text.startswith("0 and 1 (0.015 apart), 1 and 2 (0.015 apart)")
    assert "4 and failed agent 1 (0.015 apart)" in text and text.endswith(" and 2 more pairs")
