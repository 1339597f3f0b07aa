"""The free-space basis in scenarios: the key, the cache, the build, and walls it respects."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ergocover.control.first_order import FirstOrderController
from ergocover.core.basis import FourierBasis
from ergocover.core.domain import Domain
from ergocover.core.errors import ConfigurationError, ScenarioError
from ergocover.core.free_space import FreeSpaceBasis
from ergocover.geometry.obstacles import ObstacleSet
from ergocover.io.build import build_problem
from ergocover.io.free_space import cache_dir, free_cells, free_space_basis
from ergocover.io.loading import scenario_from_dict
from ergocover.sim.engine import simulate


def _rooms(path: Path) -> Path:
    """Two rooms of a 4 m x 2 m plan (5 cm cells), a wall at x = 2 m with a door at the top."""
    cells = np.zeros((80, 40), dtype=np.int8)
    cells[39:41, :30] = 100
    np.save(path, cells)
    return path


def _scenario(tmp_path: Path, kind: str, **extra: Any) -> dict[str, Any]:
    basis: dict[str, Any] = {"kind": kind, "modes": 40 if kind == "free-space" else 16}
    if kind == "free-space":
        basis["cell"] = 0.05
    data: dict[str, Any] = {
        "name": f"rooms-{kind}",
        "map": {"path": str(_rooms(tmp_path / "rooms.npy")), "resolution": 0.05},
        "basis": basis,
        "target": {
            "resolution": 80,
            # 50 times denser in the east room
            "density": {
                "kind": "boxes",
                "boxes": [{"lower": [2.2, 0.0], "upper": [4.0, 2.0]}],
                "weight": 50.0,
            },
        },
        "agents": {"dynamics": "first-order", "positions": [[1.7, 0.3]], "u_max": 1.0},
        "simulation": {"dt": 0.01, "duration": 0.05},
    }
    data.update(extra)
    return data


def test_the_law_does_not_point_through_the_wall(tmp_path: Path) -> None:
    # an agent in the west room next to the wall, the target all in the east room: the box's
    # cosines pull it straight into the wall; the free space's eigenfunctions do not
    pushes = {}
    for kind in ("cosine", "free-space"):
        problem = build_problem(scenario_from_dict(_scenario(tmp_path, kind)))
        ctrl = problem.controller
        assert isinstance(ctrl, FirstOrderController)
        x = np.array([[1.93, 0.3]])  # 3 cm from the wall's face (x = 1.95)
        ctrl.metric.accumulate(np.zeros(problem.basis.shape), 1, 1e-3)  # A > 0, no coverage
        b = ctrl.gradient_B(x)[0]
        pushes[kind] = -b[0] / np.linalg.norm(b)  # the law's x-component (towards +x: the wall)
    assert type(problem.basis) is FreeSpaceBasis
    assert pushes["cosine"] > 0.5  # through the wall, towards the target
    assert abs(pushes["free-space"]) < 1e-9  # along the wall (to the door), never into it


def test_a_run_with_the_free_space_basis_keeps_its_walls(tmp_path: Path) -> None:
    data = _scenario(tmp_path, "free-space")
    data["simulation"] = {"dt": 0.01, "duration": 3.0}
    data["agents"]["positions"] = [[1.0, 0.5], [0.5, 1.5], [3.0, 1.0]]
    problem = build_problem(scenario_from_dict(data))
    res = simulate(problem)
    assert res.summary.samples_inside_obstacles == 0
    assert res.summary.samples_outside_domain == 0
    assert problem.shapes is not None
    d, _ = problem.shapes.distance_normal(res.positions.reshape(-1, 2))
    assert (d - problem.shapes.margins[None]).min() >= -1e-9
    assert np.all(np.isfinite(res.phi[1:]))
    assert res.summary.phi_final < res.phi[1]  # the deficit of the first record is covered
    # phi is another metric in this basis: the summary and the figure say which
    assert res.summary["basis"] == "free-space" and res.summary["basis_modes"] == 40
    from ergocover.viz.figures import plot_metric

    artists = plot_metric(res, pyplot=False)
    assert artists.ax.get_ylabel().endswith("free-space basis")


def test_the_eigenpairs_are_cached_and_a_damaged_cache_is_rebuilt(tmp_path: Path) -> None:
    domain = Domain((2.0, 1.0))
    free = np.ones((20, 10), dtype=bool)
    free[9:11, :6] = False
    cache = tmp_path / "cache"
    first = free_space_basis(domain, free, 6, [[0.2, 0.2]], cache)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    again = free_space_basis(domain, free, 6, [[0.2, 0.2]], cache)
    assert np.array_equal(again.vectors, first.vectors)
    assert np.array_equal(again.eigenvalues, first.eigenvalues)
    files[0].write_bytes(b"not an npz")  # damaged: rebuilt and rewritten, never trusted
    rebuilt = free_space_basis(domain, free, 6, [[0.2, 0.2]], cache)
    assert np.array_equal(rebuilt.eigenvalues, first.eigenvalues)
    with np.load(files[0]) as data:
        assert data["eigenvalues"].size == 6
    other = free.copy()
    other[0, 0] = False  # another plan: another key
    free_space_basis(domain, other, 6, [[0.2, 0.2]], cache)
    assert len(list(cache.glob("*.npz"))) == 2
    with pytest.raises(ValueError, match=r"needs about .* MB"):
        free_space_basis(domain, np.ones((3000, 3000), dtype=bool), 10, None, cache)
    # a solve the cache lacks is announced before it runs (the command line prints the line)
    import ergocover.io.free_space as fs

    heard: list[str] = []
    fs.on_build = heard.append
    try:
        free_space_basis(domain, free, 7, [[0.2, 0.2]], cache)  # not cached: announced
        free_space_basis(domain, free, 7, [[0.2, 0.2]], cache)  # cached: silent
    finally:
        fs.on_build = None
    assert len(heard) == 1 and "7 eigenfunctions of 188 free cells" in heard[0]
    # an unwritable cache only costs the cache
    blocked = tmp_path / "file"
    blocked.write_text("x")
    assert free_space_basis(domain, free, 6, None, blocked / "sub").modes == 6


def test_the_cache_folder_follows_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ERGOCOVER_CACHE_DIR", "/some/where")
    assert cache_dir() == Path("/some/where/free-space")
    monkeypatch.delenv("ERGOCOVER_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", "/xdg")
    assert cache_dir() == Path("/xdg/ergocover/free-space")


def test_free_cells_of_circles() -> None:
    domain = Domain((1.0, 1.0))
    obs = ObstacleSet(
        np.array([[0.5, 0.5]]), np.array([0.2]), np.array([0.01]), np.array([0.05]), 2
    )
    free = free_cells(domain, 0.01, obs, None)
    assert free.shape == (100, 100)
    assert (~free).sum() * 1e-4 == pytest.approx(np.pi * 0.21**2, rel=0.02)  # the keep-out ball


@pytest.mark.parametrize(
    ("basis", "message"),
    [
        ({"kind": "free-space", "modes": 1}, "greater than or equal to 2"),
        ({"kind": "cosine", "cell": 0.1}, "kind is cosine"),
        ({"kind": "cosine", "modes": 600}, "must be <= 512"),
        ({"kind": "spectral"}, "'cosine' or 'free-space'"),
        ({"kind": "free-space", "cell": -1.0}, "greater than 0"),
    ],
)
def test_bad_basis_keys_say_what_is_wrong(
    tmp_path: Path, basis: dict[str, Any], message: str
) -> None:
    data = _scenario(tmp_path, "cosine")
    data["basis"] = basis
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(data)


def test_impossible_bases_are_refused_with_the_fix(tmp_path: Path) -> None:
    data = _scenario(tmp_path, "free-space")
    data["basis"] = {"kind": "free-space", "modes": 4000, "cell": 0.05}
    with pytest.raises(ScenarioError, match="more than 4000 free cells"):
        build_problem(scenario_from_dict(data))
    data["basis"] = {"kind": "free-space", "modes": 10, "cell": 0.0005}
    with pytest.raises(ScenarioError, match="above the cap"):
        build_problem(scenario_from_dict(data))
    data = _scenario(tmp_path, "free-space", simulation={"engine": "numba", "duration": 0.05})
    data.pop("map")  # circles only: the kernel refuses the basis itself
    data["domain"] = {"lengths": [4.0, 2.0]}
    pytest.importorskip("numba")
    with pytest.raises((ScenarioError, ConfigurationError), match="cosine basis of the box"):
        build_problem(scenario_from_dict(data))


def test_auto_engine_takes_numpy_and_the_cosine_default_is_unchanged(tmp_path: Path) -> None:
    data = _scenario(tmp_path, "free-space")
    data.pop("map")
    problem = build_problem(scenario_from_dict(data | {"domain": {"lengths": [4.0, 2.0]}}))
    assert isinstance(problem.controller, FirstOrderController)
    assert problem.controller.kernel == "numpy"
    data = _scenario(tmp_path, "cosine")
    data["basis"] = {}
    problem = build_problem(scenario_from_dict(data))
    assert isinstance(problem.basis, FourierBasis) and problem.basis.modes == 50
