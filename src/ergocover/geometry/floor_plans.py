"""Random floor plans: rooms by recursive division, one door per dividing wall, desks, pillars.

The generator of the floor-plan worlds of a study (``map: {floor_plan: {...}}``, the sweep's
``world: {kind: floor-plan}``, ``ergocover floor-plan``). A plan is an occupancy grid ``[ix,
iy]`` (true = occupied) of a ``width x height`` box:

* an outer wall of thickness ``wall`` all round;
* rooms by recursive division: a rectangle whose sides allow it is cut by a wall across its
  longer side (at a uniform position that leaves both parts at least ``room_min`` wide), and the
  wall gets one door, a gap of width drawn from ``door`` at a uniform place along it; a later
  wall never ends inside an earlier wall's door;
* in each room a few desks (rectangles) and pillars (squares), each at least ``clear`` from the
  room's walls and from each other, and at least ``clear`` plus half a door from every door's
  centre, so that every room stays connected and every door passable.

Every room is reachable from every other (the doors of a division form a tree); the generator
checks it on the grid and :func:`floor_plan` raises if not, rather than return a plan with a
closed room.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage
from numpy.typing import NDArray

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Door:
    """A door of a dividing wall.

    Parameters
    ----------
    center
        The centre of its gap.
    width
        The gap's width.
    along
        The axis its wall runs along (0: x, 1: y).
    """

    center: tuple[float, float]
    width: float
    along: int


@dataclass(frozen=True)
class FloorPlan:
    """A generated plan (see the module).

    Parameters
    ----------
    occupied
        ``[ix, iy]`` cells, true where occupied.
    resolution
        Cell size.
    rooms
        The rooms' interiors, ``(x0, y0, x1, y1)``.
    doors
        The doors of the dividing walls.
    """

    occupied: BoolArray
    resolution: float
    rooms: tuple[tuple[float, float, float, float], ...]
    doors: tuple[Door, ...]


def floor_plan(
    seed: int,
    width: float = 20.0,
    height: float = 15.0,
    resolution: float = 0.05,
    wall: float = 0.1,
    room_min: float = 3.0,
    door: tuple[float, float] = (1.0, 1.4),
    desks: tuple[int, int] = (0, 2),
    pillars: tuple[int, int] = (0, 1),
    clear: float = 0.8,
) -> FloorPlan:
    """A random floor plan (see the module), the same for the same arguments.

    Parameters
    ----------
    seed
        Seeds the generator.
    width, height
        The box.
    resolution
        Cell size of the grid.
    wall
        Wall thickness (at least one cell).
    room_min
        Smallest side of a room.
    door
        ``(lo, hi)`` door widths.
    desks, pillars
        ``(lo, hi)`` counts per room.
    clear
        Free space kept around desks and pillars (and in front of doors).

    Returns
    -------
    FloorPlan
        The plan.

    Raises
    ------
    ValueError
        For arguments no plan satisfies (a door wider than a room, a wall thinner than a cell,
        a box smaller than a room), named with the fix.
    """
    _check(width, height, resolution, wall, room_min, door, desks, pillars, clear)
    rng = np.random.default_rng(seed)
    nx, ny = round(width / resolution), round(height / resolution)
    occ = np.zeros((nx, ny), dtype=bool)
    painter = _Painter(occ, resolution)
    painter.box(0, 0, width, wall)
    painter.box(0, height - wall, width, height)
    painter.box(0, 0, wall, height)
    painter.box(width - wall, 0, width, height)
    rooms: list[tuple[float, float, float, float]] = []
    doors: list[Door] = []
    _divide(
        rng, (wall, wall, width - wall, height - wall), wall, room_min, door, painter, rooms, doors
    )
    for room in rooms:
        _furnish(rng, room, doors, desks, pillars, clear, painter)
    if not _connected(occ):
        raise ValueError(  # pragma: no cover - the construction keeps rooms connected
            f"floor plan {seed}: a room is closed off; report this seed"
        )
    return FloorPlan(occ, float(resolution), tuple(rooms), tuple(doors))


def _check(
    width: float,
    height: float,
    resolution: float,
    wall: float,
    room_min: float,
    door: tuple[float, float],
    desks: tuple[int, int],
    pillars: tuple[int, int],
    clear: float,
) -> None:
    if not (resolution > 0 and np.isfinite(resolution)):
        raise ValueError(f"floor plan: resolution must be > 0, got {resolution}")
    if wall < resolution:
        raise ValueError(f"floor plan: wall {wall} is thinner than a cell ({resolution})")
    if not 0 < door[0] <= door[1]:
        raise ValueError(f"floor plan: door widths must be 0 < lo <= hi, got {list(door)}")
    if door[1] + 2 * wall > room_min:
        raise ValueError(
            f"floor plan: a door of {door[1]} does not fit a room of {room_min}; use "
            f"room_min >= {door[1] + 2 * wall:g}"
        )
    if min(width, height) < room_min + 2 * wall:
        raise ValueError(
            f"floor plan: a {width} x {height} box holds no room of {room_min}; use a smaller "
            "room_min"
        )
    for name, (lo, hi) in (("desks", desks), ("pillars", pillars)):
        if not 0 <= lo <= hi:
            raise ValueError(f"floor plan: {name} must be 0 <= lo <= hi, got {[lo, hi]}")
    if clear < 0:
        raise ValueError(f"floor plan: clear must be >= 0, got {clear}")


class _Painter:
    """Marks axis-aligned boxes of a grid occupied (or free)."""

    def __init__(self, occ: BoolArray, h: float) -> None:
        self.occ = occ
        self.h = h

    def box(self, x0: float, y0: float, x1: float, y1: float, value: bool = True) -> None:
        """Cells whose centre lies in ``[x0, x1] x [y0, y1]``."""
        h = self.h
        i0, i1 = int(np.ceil(x0 / h - 0.5)), int(np.floor(x1 / h - 0.5)) + 1
        j0, j1 = int(np.ceil(y0 / h - 0.5)), int(np.floor(y1 / h - 0.5)) + 1
        self.occ[max(i0, 0) : i1, max(j0, 0) : j1] = value


def _divide(
    rng: np.random.Generator,
    rect: tuple[float, float, float, float],
    wall: float,
    room_min: float,
    door: tuple[float, float],
    painter: _Painter,
    rooms: list[tuple[float, float, float, float]],
    doors: list[Door],
) -> None:
    """Cut ``rect`` (a room's interior) recursively; leaves go to ``rooms``."""
    x0, y0, x1, y1 = rect
    sides = (x1 - x0, y1 - y0)
    axis = int(np.argmax(sides))  # cut across the longer side: the wall is normal to `axis`
    lo, hi = (x0, x1) if axis == 0 else (y0, y1)
    # a wall at [p, p + wall] leaves both parts at least room_min wide; it may not end inside a
    # door of the walls around the rectangle
    allowed = _allowed(lo + room_min, hi - room_min - wall, axis, rect, doors, wall)
    if sides[axis] < 2 * room_min + wall or not allowed:
        rooms.append(rect)
        return
    a, b = allowed[int(rng.integers(len(allowed)))]
    p = float(rng.uniform(a, b))
    w = float(rng.uniform(*door))
    if axis == 0:
        painter.box(p, y0, p + wall, y1)
        start = float(rng.uniform(y0, y1 - w))
        painter.box(p, start, p + wall, start + w, value=False)
        doors.append(Door((p + 0.5 * wall, start + 0.5 * w), w, 1))
        parts = [(x0, y0, p, y1), (p + wall, y0, x1, y1)]
    else:
        painter.box(x0, p, x1, p + wall)
        start = float(rng.uniform(x0, x1 - w))
        painter.box(start, p, start + w, p + wall, value=False)
        doors.append(Door((start + 0.5 * w, p + 0.5 * wall), w, 0))
        parts = [(x0, y0, x1, p), (x0, p + wall, x1, y1)]
    for part in parts:
        _divide(rng, part, wall, room_min, door, painter, rooms, doors)


def _allowed(
    lo: float,
    hi: float,
    axis: int,
    rect: tuple[float, float, float, float],
    doors: list[Door],
    wall: float,
) -> list[tuple[float, float]]:
    """Sub-intervals of ``[lo, hi]`` where a wall normal to ``axis`` misses every door on the
    rectangle's sides (with a wall's thickness and a cell to spare)."""
    if hi < lo:
        return []
    x0, y0, x1, y1 = rect
    cuts: list[tuple[float, float]] = []
    for d in doors:
        cx, cy = d.center
        if d.along != axis:  # a door in a wall parallel to the new one cannot be hit by it
            continue
        on_side = (
            (abs(cy - (y0 - 0.5 * wall)) < 1e-9 or abs(cy - (y1 + 0.5 * wall)) < 1e-9)
            if axis == 0
            else (abs(cx - (x0 - 0.5 * wall)) < 1e-9 or abs(cx - (x1 + 0.5 * wall)) < 1e-9)
        )
        if not on_side:
            continue
        c = cx if axis == 0 else cy
        cuts.append((c - 0.5 * d.width - 2 * wall, c + 0.5 * d.width + wall))
    out = [(lo, hi)]
    for a, b in cuts:
        nxt = []
        for u, v in out:
            if b <= u or a >= v:
                nxt.append((u, v))
                continue
            if a > u:
                nxt.append((u, a))
            if b < v:
                nxt.append((b, v))
        out = nxt
    return [(u, v) for u, v in out if v > u]


def _furnish(
    rng: np.random.Generator,
    room: tuple[float, float, float, float],
    doors: list[Door],
    desks: tuple[int, int],
    pillars: tuple[int, int],
    clear: float,
    painter: _Painter,
) -> None:
    """Desks and pillars in ``room``, clear of its walls, its doors and each other."""
    x0, y0, x1, y1 = room
    placed: list[tuple[float, float, float, float]] = []
    items = [("desk", None)] * int(rng.integers(desks[0], desks[1] + 1))
    items += [("pillar", None)] * int(rng.integers(pillars[0], pillars[1] + 1))
    for kind, _ in items:
        for _try in range(50):
            if kind == "desk":
                a, b = (1.2, 0.6) if rng.random() < 0.5 else (0.6, 1.2)
            else:
                a = b = 0.4
            if x1 - x0 < a + 2 * clear or y1 - y0 < b + 2 * clear:
                break
            cx = float(rng.uniform(x0 + clear + 0.5 * a, x1 - clear - 0.5 * a))
            cy = float(rng.uniform(y0 + clear + 0.5 * b, y1 - clear - 0.5 * b))
            box = (cx - 0.5 * a, cy - 0.5 * b, cx + 0.5 * a, cy + 0.5 * b)
            if any(_gap(box, q) < clear for q in placed):
                continue
            if any(_point_gap(box, d.center) < clear + 0.5 * d.width for d in doors):
                continue
            placed.append(box)
            painter.box(*box)
            break


def _gap(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Distance between two axis-aligned boxes."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return float(np.hypot(dx, dy))


def _point_gap(a: tuple[float, ...], p: tuple[float, float]) -> float:
    """Distance from a box to a point."""
    dx = max(a[0] - p[0], p[0] - a[2], 0.0)
    dy = max(a[1] - p[1], p[1] - a[3], 0.0)
    return float(np.hypot(dx, dy))


def _connected(occ: BoolArray) -> bool:
    """Whether the free cells are one face-connected component."""
    _, count = scipy.ndimage.label(~occ)
    return bool(count == 1)
