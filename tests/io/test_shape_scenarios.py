"""Scenarios with shapes and maps: random accepted worlds are safe; the built-ins do their job."""

from __future__ import annotations

import functools
import os
import runpy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from ergocover.core.errors import ScenarioError
from ergocover.geometry.maps import GridShape
from ergocover.io.build import build_problem
from ergocover.io.loading import builtin_dir, load_scenario, scenario_from_dict
from ergocover.io.map_files import load_map, read_pgm
from ergocover.sim.engine import simulate
from ergocover.sim.results import Result

ROOT = Path(__file__).resolve().parents[2]


def _star(rng: np.random.Generator, center: np.ndarray, size: float) -> list[list[float]]:
    """A random star-shaped (so simple, often non-convex) polygon."""
    k = int(rng.integers(3, 9))
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    ang += np.linspace(0, 0.3, k)  # distinct angles
    rad = size * rng.uniform(0.4, 1.0, k)
    pts = center + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    return pts.round(6).tolist()


def _obstacle_2d(rng: np.random.Generator) -> dict[str, Any]:
    c = rng.uniform(0.25, 0.75, 2)
    size = float(rng.uniform(0.05, 0.14))
    kind = rng.choice(["circle", "ellipse", "rectangle", "polygon"])
    if kind == "circle":
        return {"center": c.tolist(), "radius": size}
    if kind == "ellipse":
        return {
            "shape": "ellipse",
            "center": c.tolist(),
            "axes": [size, size * float(rng.uniform(0.3, 1.0))],
            "angle": float(rng.uniform(-3, 3)),
        }
    if kind == "rectangle":
        return {
            "shape": "rectangle",
            "center": c.tolist(),
            "size": [2 * size, 2 * size * float(rng.uniform(0.2, 1.0))],
            "angle": float(rng.uniform(-3, 3)),
        }
    return {"shape": "polygon", "vertices": _star(rng, c, size)}


def _obstacle_3d(rng: np.random.Generator) -> dict[str, Any]:
    c = rng.uniform(0.3, 0.7, 3)
    size = float(rng.uniform(0.06, 0.14))
    kind = rng.choice(["sphere", "ellipsoid", "box"])
    base: dict[str, Any] = {"center": c.tolist(), "margin": 0.02, "band": 0.06}
    if kind == "sphere":
        return {**base, "shape": "sphere", "radius": size}
    if kind == "ellipsoid":
        return {**base, "shape": "ellipsoid", "axes": (size * rng.uniform(0.4, 1.0, 3)).tolist()}
    return {**base, "shape": "box", "size": (2 * size * rng.uniform(0.3, 1.0, 3)).tolist()}


def _scenario(seed: int, ndim: int, order: str) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    make = _obstacle_2d if ndim == 2 else _obstacle_3d
    obstacles = [make(rng) for _ in range(int(rng.integers(1, 4)))]
    agents: dict[str, Any] = {"count": int(rng.integers(1, 4)), "dynamics": order}
    if order == "first-order":
        agents["u_max"] = 2.0
    else:
        agents["f_max"] = 40.0
    return {
        "name": f"random-{ndim}d-{order}-{seed}",
        "domain": {"lengths": [1.0] * ndim},
        "basis": {"modes": 8 if ndim == 2 else 5},
        "target": {"resolution": 24 if ndim == 2 else 10},
        "agents": agents,
        "obstacles": obstacles,
        "simulation": {"dt": 0.004, "duration": 0.8, "seed": seed},
    }


def _check_safe(res: Result, problem: Any) -> None:
    s = res.summary
    assert s.samples_inside_obstacles == 0
    assert s.samples_outside_domain == 0
    pos = res.positions.reshape(-1, res.positions.shape[-1])
    pos = pos[np.all(np.isfinite(pos), axis=1)]
    assert np.all((pos >= 0) & (pos <= 1))
    if problem.shapes is not None:
        d, _ = problem.shapes.distance_normal(pos)
        assert d.min() >= 0.0
        assert (d - problem.shapes.margins[None]).min() >= -1e-9


@pytest.mark.parametrize("order", ["first-order", "second-order"])
@given(seed=st.integers(0, 10_000))
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_2d_worlds_with_mixed_shapes_are_safe(order: str, seed: int) -> None:
    data = _scenario(seed, 2, order)
    try:
        problem = build_problem(scenario_from_dict(data))
    except ScenarioError:
        reject()  # refused worlds (e.g. no free space) are not what this test is about
    _check_safe(simulate(problem), problem)


@pytest.mark.parametrize(
    "order", ["first-order", pytest.param("second-order", marks=pytest.mark.long)]
)
@given(seed=st.integers(0, 10_000))
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_3d_worlds_with_boxes_ellipsoids_spheres_are_safe(order: str, seed: int) -> None:
    data = _scenario(seed, 3, order)
    try:
        problem = build_problem(scenario_from_dict(data))
    except ScenarioError:
        reject()
    _check_safe(simulate(problem), problem)


# ---------------------------------------------------------------------------- built-ins
OFFICE_ROOMS = runpy.run_path(str(ROOT / "tools" / "make_office_map.py"))["ROOMS"]


def test_the_shipped_office_map_is_the_generators() -> None:
    gen = runpy.run_path(str(ROOT / "tools" / "make_office_map.py"))
    pixels, maxval = read_pgm(builtin_dir() / "maps" / "office.pgm")
    assert maxval == 255
    assert np.array_equal(pixels, gen["office_pixels"]())
    grid = load_map(builtin_dir() / "maps" / "office.yaml")
    assert grid.resolution == 0.05
    assert grid.lengths == (20.0, 15.0)
    assert grid.origin.tolist() == [-10.0, -7.5]


def test_map_office_frame_occupancy_and_density() -> None:
    s = load_scenario("map-office", ["simulation.duration=2"])
    assert s.domain.lengths == [20.0, 15.0]
    problem = build_problem(s)
    assert problem.origin is not None and problem.origin.tolist() == [-10.0, -7.5]
    res = simulate(problem)
    # results are in the map's frame
    pos = res.positions.reshape(-1, 2)
    assert np.all(pos >= [-10.0, -7.5]) and np.all(pos <= [10.0, 7.5])
    assert res.origin is not None and res.origin.tolist() == [-10.0, -7.5]
    grid = load_map(builtin_dir() / "maps" / "office.yaml")
    assert not grid.blocked_at(pos).any()
    # the target is zero on blocked cells (sampled at the DCT grid's centres)
    dens = problem.density_grid
    axes = problem.domain.cell_centres(dens.shape)
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2) + grid.origin
    blocked = grid.blocked_at(mesh).reshape(dens.shape)
    assert blocked.any() and np.all(dens[blocked] == 0) and np.all(dens[~blocked] > 0)
    assert problem.shapes is not None and isinstance(problem.shapes.items[-1].shape, GridShape)


@functools.cache
def _office_run() -> Any:
    return simulate(build_problem(load_scenario("map-office")))


@pytest.mark.skipif(not os.environ.get("ERGOCOVER_SLOW"), reason="deep run: use --slow")
@pytest.mark.slow
def test_map_office_no_sample_in_an_occupied_cell_and_every_room_visited() -> None:
    res = _office_run()
    grid = load_map(builtin_dir() / "maps" / "office.yaml")
    pos = res.positions.reshape(-1, 2)
    assert not grid.blocked_at(pos).any()
    for name, (x0, y0, x1, y1) in OFFICE_ROOMS.items():
        inside = (pos[:, 0] > x0) & (pos[:, 0] < x1) & (pos[:, 1] > y0) & (pos[:, 1] < y1)
        assert inside.any(), f"{name} was never visited"


@pytest.mark.parametrize("order", ["first-order", "second-order"])
def test_moving_shapes_in_a_scenario_are_avoided_and_recorded(order: str) -> None:
    data: dict[str, Any] = {
        "name": f"moving-shapes-{order}",
        "basis": {"modes": 10},
        "target": {"resolution": 40},
        "agents": {"positions": [[0.1, 0.1], [0.9, 0.9], [0.1, 0.9]], "dynamics": order},
        "obstacles": [
            {
                "shape": "rectangle",
                "center": [0.5, 0.5],
                "size": [0.2, 0.08],
                "angle": 0.4,
                "margin": 0.02,
                "motion": {"kind": "sinusoid", "amplitude": [0.2, 0.0], "period": [2.0, 1.0]},
            },
            {
                "shape": "polygon",
                "vertices": [[0.7, 0.2], [0.8, 0.2], [0.75, 0.3]],
                "margin": 0.02,
                "motion": {"kind": "waypoints", "points": [[0.3, 0.3]], "speed": 0.2},
            },
        ],
        "simulation": {"dt": 0.004, "duration": 1.6},
    }
    if order == "first-order":
        data["agents"]["u_max"] = 2.0
    problem = build_problem(scenario_from_dict(data))
    res = simulate(problem)
    assert res.shape_offsets is not None and res.shape_offsets.shape == (401, 2, 2)
    assert np.ptp(res.shape_offsets[:, 0, 0]) > 0.3  # the rectangle swept 0.4 to and fro
    assert problem.shapes is not None
    worst = np.inf
    for k in range(res.t.size):
        d, _ = problem.shapes.distance_normal(res.positions[k], res.shape_offsets[k])
        worst = min(worst, float((d - problem.shapes.margins[None]).min()))
    assert worst >= -1e-9
    assert res.summary.samples_inside_obstacles == 0 and res.summary.moving_obstacles
