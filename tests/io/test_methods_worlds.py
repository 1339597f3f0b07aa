"""Every method of the registry is safe on every kind of world (issue 27, section 1).

The registry (:data:`ergocover.io.methods.METHODS`, so also methods added later) times the
obstacle kinds: circles, shapes (a non-convex polygon, a rotated ellipse, a rotated rectangle), an
occupancy map, and moving circles and shapes. Each pair runs a short simulation; the recorded
positions and controls are then checked here, from the geometry, not from the engine's counters:
no position inside an obstacle's keep-out margin or a wall's, none outside the domain, no two
agents closer than the keep-out, no control above its bound. Then seeded random worlds of
polygons, ellipses and rotated rectangles (hypothesis draws the seed) for each peer method: a few
small ones here, many longer ones behind ``@pytest.mark.long``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from ergocover.core.errors import ScenarioError
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict
from ergocover.io.methods import METHODS
from ergocover.sim.engine import simulate
from ergocover.sim.problem import Problem
from ergocover.sim.results import Result

WORLDS = ("circles", "shapes", "map", "moving")
#: Relative slack of the distance checks (the filters keep their margins up to rounding).
TOL = 1e-9

_CIRCLES: list[dict[str, Any]] = [
    {"center": [0.5, 0.5], "radius": 0.12, "margin": 0.02},
    {"center": [0.25, 0.72], "radius": 0.07, "margin": 0.02},
]
_SHAPES: list[dict[str, Any]] = [
    {  # an L: non-convex
        "shape": "polygon",
        "vertices": [
            [0.12, 0.5],
            [0.36, 0.5],
            [0.36, 0.58],
            [0.2, 0.58],
            [0.2, 0.85],
            [0.12, 0.85],
        ],
        "margin": 0.02,
    },
    {"shape": "ellipse", "center": [0.62, 0.3], "axes": [0.14, 0.05], "angle": 0.6, "margin": 0.02},
    {
        "shape": "rectangle",
        "center": [0.7, 0.72],
        "size": [0.22, 0.07],
        "angle": -0.8,
        "margin": 0.02,
    },
]
_MOVING: list[dict[str, Any]] = [
    {
        "center": [0.5, 0.35],
        "radius": 0.07,
        "margin": 0.02,
        "motion": {"kind": "sinusoid", "amplitude": [0.15, 0.0], "period": [1.0, 1.0]},
    },
    {
        "shape": "rectangle",
        "center": [0.5, 0.75],
        "size": [0.16, 0.06],
        "angle": 0.4,
        "margin": 0.02,
        "motion": {"kind": "waypoints", "points": [[0.3, 0.7]], "speed": 0.3},
    },
]
_STARTS = [[0.06, 0.06], [0.94, 0.06], [0.06, 0.94], [0.94, 0.94], [0.35, 0.06]]


def _office_grid(path: Path) -> Path:
    """A 1 m x 1 m occupancy grid (ROS integers, ``[ix, iy]``, 2.5 cm cells): a wall with a door
    and a free-standing block, written to ``path``."""
    cells = np.zeros((40, 40), dtype=np.int8)
    cells[19:21, :26] = 100  # a wall from the south, a door above it
    cells[28:33, 28:33] = 100  # a block
    cells[6:10, 14:18] = 100  # a pillar
    np.save(path, cells)
    return path


def _scenario(world: str, method: str, tmp_path: Path) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": f"{method}-{world}",
        "basis": {"modes": 8},
        "target": {"resolution": 24},
        "agents": {"dynamics": "first-order", "positions": _STARTS, "u_max": 2.0},
        "sensor": {"radius": 0.08},
        "method": method,
        "simulation": {"dt": 0.004, "duration": 0.6, "seed": 3},
    }
    if world == "circles":
        data["obstacles"] = _CIRCLES
    elif world == "shapes":
        data["obstacles"] = _SHAPES
    elif world == "moving":
        data["obstacles"] = _MOVING
    else:
        grid = _office_grid(tmp_path / "office.npy")
        data["map"] = {"path": str(grid), "resolution": 0.025}
    return data


def _pair_distances(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(S,)`` smallest centre distance between two agents at each record."""
    d = x[:, :, None, :] - x[:, None, :, :]
    dist = np.sqrt(np.einsum("tijk,tijk->tij", d, d))
    n = x.shape[1]
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return np.asarray(dist.min(axis=(1, 2)))


def check_recorded_safety(res: Result, problem: Problem, keepout: float) -> None:
    """Every recorded position and control keeps the promises of the safety layer.

    Parameters
    ----------
    res
        The run's result.
    problem
        The problem it ran.
    keepout
        The agents' keep-out distance the pair filter keeps.
    """
    x = res.positions
    assert np.all(np.isfinite(x))
    upper = np.asarray(problem.domain.upper)
    assert np.all(x >= 0.0) and np.all(x <= upper), "a position outside the domain"
    obs = problem.obstacles
    if len(obs):
        r = x[:, :, None, :] - res.obstacle_centers[:, None, :, :]
        gap = np.sqrt(np.einsum("tnmk,tnmk->tnm", r, r)) - obs.keepout[None, None]
        assert gap.min() >= -TOL, f"a position inside a circle's margin ({gap.min():.3g})"
    shapes = problem.shapes
    if shapes is not None:
        worst = np.inf
        for k in range(x.shape[0]):
            off = None if res.shape_offsets is None else res.shape_offsets[k]
            d, _ = shapes.distance_normal(x[k], off)
            worst = min(worst, float((d - shapes.margins[None]).min()))
        assert worst >= -TOL, f"a position inside a shape's or a wall's margin ({worst:.3g})"
    if keepout > 0 and x.shape[1] > 1:
        closest = float(_pair_distances(x).min())
        assert closest >= keepout * (1 - TOL), f"agents {closest:.4g} apart, keep-out {keepout}"
    norms = np.sqrt(np.einsum("tnk,tnk->tn", res.controls, res.controls))
    bound = float(problem.controller.bound)
    assert norms.max() <= bound * (1 + 1e-12), f"control {norms.max()} above {bound}"


@pytest.mark.parametrize("world", WORLDS)
@pytest.mark.parametrize("method", METHODS)
def test_every_method_is_safe_on_every_kind_of_world(
    method: str, world: str, tmp_path: Path
) -> None:
    s = scenario_from_dict(_scenario(world, method, tmp_path))
    problem = build_problem(s)
    if world == "map":
        assert problem.shapes is not None and not len(problem.obstacles)
    if world == "moving":
        assert problem.moving and problem.shapes is not None
    _run_and_check(problem, s.avoidance.team_keepout)


@pytest.mark.parametrize("world", WORLDS)
@pytest.mark.parametrize("method", METHODS)
def test_every_method_is_safe_with_the_free_space_basis(
    method: str, world: str, tmp_path: Path
) -> None:
    # the same worlds with the Neumann eigenfunctions of the free space (hedac then solves on
    # the free space itself): the basis changes the law, never the safety layer
    data = _scenario(world, method, tmp_path)
    data["basis"] = {"kind": "free-space", "modes": 16, "cell": 0.025}
    s = scenario_from_dict(data)
    problem = build_problem(s)
    assert type(problem.basis).__name__ == "FreeSpaceBasis"
    _run_and_check(problem, s.avoidance.team_keepout)


def _run_and_check(problem: Problem, keepout: float) -> None:
    """Run ``problem`` and check its records, then the engine's own counters agree."""
    res = simulate(problem)
    assert res.summary.complete
    check_recorded_safety(res, problem, keepout)
    for key in ("samples_inside_obstacles", "samples_outside_domain"):
        assert res.summary[key] == 0, key
    assert res.summary.samples_below_agent_keepout == 0


# ---------------------------------------------------------------------------- random worlds
PEERS = tuple(m for m in METHODS if m != "ergodic")


def _star(rng: np.random.Generator, center: NDArray[np.float64], size: float) -> list[list[float]]:
    """A random star-shaped (so simple, often non-convex) polygon."""
    k = int(rng.integers(3, 9))
    ang = np.sort(rng.uniform(0, 2 * np.pi, k)) + np.linspace(0, 0.3, k)  # distinct angles
    rad = size * rng.uniform(0.4, 1.0, k)
    pts = center + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    return [[float(a), float(b)] for a, b in pts.round(6)]


def _random_shape(rng: np.random.Generator) -> dict[str, Any]:
    """A polygon, an ellipse or a rotated rectangle somewhere in the middle of the square."""
    c = rng.uniform(0.2, 0.8, 2)
    size = float(rng.uniform(0.04, 0.13))
    margin = float(rng.uniform(0.005, 0.03))
    kind = str(rng.choice(["ellipse", "rectangle", "polygon"]))
    if kind == "ellipse":
        axes = [size, size * float(rng.uniform(0.3, 1.0))]
        angle = float(rng.uniform(-3, 3))
        return {"shape": kind, "center": c.tolist(), "axes": axes, "angle": angle, "margin": margin}
    if kind == "rectangle":
        dims = [2 * size, 2 * size * float(rng.uniform(0.2, 1.0))]
        angle = float(rng.uniform(-3, 3))
        return {"shape": kind, "center": c.tolist(), "size": dims, "angle": angle, "margin": margin}
    return {"shape": kind, "vertices": _star(rng, c, size), "margin": margin}


def random_world(seed: int, method: str, duration: float) -> dict[str, Any]:
    """A seeded scenario: 1 to 4 shapes, 2 to 5 agents from random free starts, a random speed.

    Parameters
    ----------
    seed
        Seeds the world, the starts and the random walk.
    method
        The method that drives the agents.
    duration
        Simulated time (s).

    Returns
    -------
    dict
        The scenario, as for :func:`~ergocover.io.loading.scenario_from_dict`.
    """
    rng = np.random.default_rng(seed)
    obstacles = [_random_shape(rng) for _ in range(int(rng.integers(1, 5)))]
    return {
        "name": f"random-{method}-{seed}",
        "basis": {"modes": 8},
        "target": {"resolution": 24},
        "agents": {
            "dynamics": "first-order",
            "count": int(rng.integers(2, 6)),
            "u_max": float(rng.choice([0.5, 2.0, 5.0])),
        },
        "sensor": {"radius": float(rng.uniform(0.04, 0.12))},
        "obstacles": obstacles,
        "method": method,
        "simulation": {"dt": 0.002, "duration": duration, "seed": seed},
    }


def _run_random_world(seed: int, method: str, duration: float) -> None:
    try:
        s = scenario_from_dict(random_world(seed, method, duration))
        problem = build_problem(s)
    except ScenarioError:
        reject()  # refused worlds (overlapping shapes, no free start) are not the point here
    res = simulate(problem)
    assert res.summary.complete
    check_recorded_safety(res, problem, s.avoidance.team_keepout)


@pytest.mark.parametrize("method", PEERS)
@given(seed=st.integers(0, 100_000))
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_peers_are_safe_in_random_shape_worlds(method: str, seed: int) -> None:
    _run_random_world(seed, method, duration=0.2)


@pytest.mark.long
@pytest.mark.parametrize("method", PEERS)
@given(seed=st.integers(0, 100_000))
# 12 worlds per peer in CI's long run (about 3 minutes on 2 cores), 60 with --slow
@settings(
    max_examples=60 if os.environ.get("ERGOCOVER_SLOW") else 12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
def test_peers_are_safe_in_many_longer_random_shape_worlds(method: str, seed: int) -> None:
    _run_random_world(seed, method, duration=1.0)
