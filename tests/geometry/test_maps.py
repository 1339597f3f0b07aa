"""Occupancy maps: ROS map_server files, frames, occupancy and the signed distance field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ergocover.core.errors import ScenarioError
from ergocover.geometry.maps import (
    DISTANCE_ERROR_CELLS,
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridShape,
    OccupancyGrid,
    ros_cells,
)
from ergocover.io.map_files import load_map, read_pgm, write_pgm


def _write_map(folder: Path, pixels: np.ndarray, **meta: object) -> Path:
    write_pgm(folder / "room.pgm", pixels)
    lines = ["image: room.pgm"] + [f"{k}: {v}" for k, v in meta.items()]
    path = folder / "room.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_ros_map_loads_with_its_extent_frame_and_occupancy(tmp_path: Path) -> None:
    # 8 columns x 5 rows; with negate: 1 a *bright* pixel is occupied (p = value / 255)
    px = np.zeros((5, 8), dtype=np.uint8)
    px[0, :] = 255  # top row of the image: occupied
    px[4, 6] = 255  # bottom row, column 6: occupied
    px[2, 3] = 128  # p = 0.50: between the thresholds, unknown
    path = _write_map(
        tmp_path,
        px,
        resolution=0.25,
        origin="[-3.0, 1.5, 0.0]",
        negate=1,
        occupied_thresh=0.65,
        free_thresh=0.196,
    )
    grid = load_map(path)
    assert grid.shape == (8, 5)  # [ix, iy]
    assert grid.lengths == (2.0, 1.25)
    assert grid.origin.tolist() == [-3.0, 1.5]
    assert grid.upper.tolist() == [-1.0, 2.75]
    # the top image row is the largest y; the bottom row is iy = 0
    assert np.all(grid.cells[:, 4] == OCCUPIED)
    assert grid.cells[6, 0] == OCCUPIED
    assert grid.cells[3, 2] == UNKNOWN
    assert int((grid.cells == FREE).sum()) == 8 * 5 - 8 - 1 - 1
    # frame: a map-frame point falls in the cell its coordinates say
    centre_of_6_0 = grid.origin + (np.array([6, 0]) + 0.5) * 0.25
    assert grid.blocked_at(centre_of_6_0[None])[0]
    assert not grid.blocked_at((centre_of_6_0 + np.array([0.25, 0.0]))[None])[0]
    # unknown counts as occupied unless told otherwise
    centre_of_3_2 = grid.origin + (np.array([3, 2]) + 0.5) * 0.25
    assert grid.blocked_at(centre_of_3_2[None])[0]
    assert not grid.blocked_at(centre_of_3_2[None], unknown="free")[0]
    # the same picture with negate: 0 swaps occupied and free
    flipped = load_map(_write_map(tmp_path, 255 - px, resolution=0.25, origin="[-3.0, 1.5, 0]"))
    assert np.array_equal(flipped.cells, grid.cells)


def test_pgm_round_trip_ascii_and_16_bit(tmp_path: Path) -> None:
    px = np.arange(12).reshape(3, 4) * 20
    write_pgm(tmp_path / "a.pgm", px)
    got, maxval = read_pgm(tmp_path / "a.pgm")
    assert maxval == 255 and np.array_equal(got, px)
    write_pgm(tmp_path / "b.pgm", px * 100, max_value=60000)
    got, maxval = read_pgm(tmp_path / "b.pgm")
    assert maxval == 60000 and np.array_equal(got, px * 100)
    (tmp_path / "c.pgm").write_text("P2\n# a comment\n3 2\n255\n0 255 10\n20 30 40\n")
    got, _ = read_pgm(tmp_path / "c.pgm")
    assert got.tolist() == [[0, 255, 10], [20, 30, 40]]


def test_png_and_npy_maps(tmp_path: Path) -> None:
    from PIL import Image

    px = np.full((4, 6), 254, dtype=np.uint8)
    px[1, 2] = 0
    Image.fromarray(px).save(tmp_path / "m.png")
    (tmp_path / "m.yaml").write_text(
        "image: m.png\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    grid = load_map(tmp_path / "m.yaml")
    assert grid.cells[2, 2] == OCCUPIED and int((grid.cells == OCCUPIED).sum()) == 1
    # a bare .npy grid: ROS occupancy integers, [ix, iy]
    arr = np.zeros((5, 3), dtype=np.int8)
    arr[4, 0] = 100
    arr[0, 2] = -1
    np.save(tmp_path / "g.npy", arr)
    g = load_map(tmp_path / "g.npy", resolution=0.5, origin=[1.0, 2.0])
    assert g.lengths == (2.5, 1.5) and g.cells[4, 0] == OCCUPIED and g.cells[0, 2] == UNKNOWN


@pytest.mark.parametrize(
    ("yaml_text", "needle"),
    [
        ("image: room.pgm\nresolution: 0.1\n", "lacks origin"),
        ("image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n", "yaw 0.5 is not supported"),
        ("image: nope.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n", "does not exist"),
        ("image: room.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution must be > 0"),
        ("image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nmode: fancy\n", "map mode"),
        ("image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0]\ncolour: red\n", "unknown keys"),
    ],
)
def test_bad_map_files(tmp_path: Path, yaml_text: str, needle: str) -> None:
    write_pgm(tmp_path / "room.pgm", np.full((4, 4), 254))
    (tmp_path / "bad.yaml").write_text(yaml_text)
    with pytest.raises(ScenarioError, match=needle):
        load_map(tmp_path / "bad.yaml")


def test_ros_cells_modes() -> None:
    px = np.array([[0, 100, 200, 254]])
    px = np.vstack([px, px])
    tri = ros_cells(px, negate=False)  # p = (255 - v)/255: 1.0, 0.61, 0.22, 0.004
    assert tri[:, 0].tolist() == [OCCUPIED, UNKNOWN, UNKNOWN, FREE]
    scale = ros_cells(px, mode="scale")
    assert scale[:, 0].tolist() == [OCCUPIED, FREE, FREE, FREE]


def _exact_distance(grid: OccupancyGrid, x: np.ndarray, unknown: str = "occupied") -> np.ndarray:
    """Brute force: distance to the union of blocked squares (negative inside one)."""
    h = grid.resolution
    cells = np.argwhere(grid.blocked(unknown))
    lo = grid.origin + cells * h
    hi = lo + h
    gap = np.maximum(np.maximum(lo[None] - x[:, None], 0.0), x[:, None] - hi[None])
    out = np.sqrt((gap**2).sum(axis=-1)).min(axis=1)
    free_cells = np.argwhere(~grid.blocked(unknown))
    flo = grid.origin + free_cells * h
    fhi = flo + h
    fgap = np.maximum(np.maximum(flo[None] - x[:, None], 0.0), x[:, None] - fhi[None])
    inside = grid.blocked_at(x, unknown)
    return np.where(inside, -np.sqrt((fgap**2).sum(axis=-1)).min(axis=1), out)


def _office_like_grid() -> OccupancyGrid:
    cells = np.zeros((60, 40), dtype=np.int8)
    cells[10:20, 5:30] = OCCUPIED
    cells[30:32, :] = OCCUPIED
    cells[30:32, 15:18] = FREE  # a door
    cells[45:50, 30:35] = UNKNOWN
    cells[40, 10] = OCCUPIED  # a single-cell post
    return OccupancyGrid(cells, 0.05, np.array([-1.0, 2.0]))


def test_map_distance_against_a_brute_force_grid() -> None:
    grid = _office_like_grid()
    shape = GridShape(grid)
    rng = np.random.default_rng(9)
    x = grid.origin + rng.uniform(0, 1, size=(4000, 2)) * np.asarray(grid.lengths)
    d = shape.distance(x)
    ref = _exact_distance(grid, x)
    h = grid.resolution
    assert np.abs(d - ref).max() <= DISTANCE_ERROR_CELLS * h
    # a margin of one cell keeps points with d >= margin out of every blocked cell
    assert not grid.blocked_at(x[d >= h]).any()
    # unknown cells are obstacles unless unknown: free
    probe = grid.origin + (np.array([[47, 32]]) + 0.5) * h
    assert shape.distance(probe)[0] < 0
    assert GridShape(grid, unknown="free").distance(probe)[0] > 0


def test_map_normal_points_away_from_a_wall() -> None:
    cells = np.zeros((20, 20), dtype=np.int8)
    cells[:, :5] = OCCUPIED  # a wall along the bottom
    shape = GridShape(OccupancyGrid(cells, 0.1, np.array([2.0, -1.0])))
    x = np.array([[3.0, -0.2], [3.3, 0.1]])
    d, n = shape.distance_normal(x)
    assert d == pytest.approx([0.3, 0.6], abs=1e-12)  # exact for a straight wall on the grid
    assert n == pytest.approx(np.array([[0.0, 1.0], [0.0, 1.0]]))
    h = shape.hessian(x)
    assert np.abs(h).max() < 1e-12  # a straight wall does not curve the field


def test_map_first_contact_is_exact() -> None:
    grid = _office_like_grid()
    shape = GridShape(grid)
    rng = np.random.default_rng(10)
    x = grid.origin + rng.uniform(0, 1, size=(3000, 2)) * np.asarray(grid.lengths)
    level = 0.06
    x = x[shape.distance(x) > level][:400]
    w = rng.normal(size=x.shape) * 0.2
    s = shape.first_contact(x, w, level)
    grid_s = np.linspace(0, 1, 2001)
    vals = np.stack([shape.distance(x + si * w) for si in grid_s], axis=1)
    below = vals < level
    ref = np.where(below.any(axis=1), grid_s[np.argmax(below, axis=1)], 1.0)
    assert np.all(s <= ref + 1e-12)
    assert np.all(ref - s <= 1.0 / 2000 + 1e-9)
    assert np.any(s < 1)
    # sliding along a straight wall exactly at the level is not a contact
    cells = np.zeros((20, 20), dtype=np.int8)
    cells[:, :5] = OCCUPIED
    wall = GridShape(OccupancyGrid(cells, 0.1, np.zeros(2)))
    start = np.array([[0.7, 0.5 + 0.15]])
    assert wall.first_contact(start, np.array([[0.3, 0.0]]), 0.15)[0] == 1.0


def test_messages_of_a_map_scenario_quote_the_maps_frame() -> None:
    from ergocover.core.errors import ScenarioError
    from ergocover.io.build import build_problem
    from ergocover.io.loading import load_scenario

    def message(overrides: list[str]) -> str:
        with pytest.raises(ScenarioError) as err:
            build_problem(load_scenario("map-office", ["simulation.duration=0.1", *overrides]))
        return str(err.value)

    msg = message(["agents.positions=[[-10.0, 0.0], [30, 0.0]]"])
    assert "agents.positions[1] [30.0, 0.0] is outside the map ([-10.0, -7.5]..[10.0, 7.5])" in msg
    assert "agents.positions[0] [-10.0, 0.0] starts inside the margin of the map" in msg
    assert "agents.positions[1] [30.0, 0.0] starts" not in msg  # outside: said once, as that
    msg = message(["events=[{time: 0.05, kind: join, position: [-9.99, 0.0]}]"])
    assert "joining at t = 0.05 at [-9.99, 0.0]" in msg
    msg = message(["obstacles=[{center: [15, 0], radius: 0.3}]"])
    assert "obstacles[0].center [15.0, 0.0] lies outside the map" in msg
