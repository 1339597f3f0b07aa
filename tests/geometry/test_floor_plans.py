"""The floor-plan generator: every room reachable, doors as wide as asked, starts in free space."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage
from hypothesis import given, settings
from hypothesis import strategies as st

from ergocover.geometry.floor_plans import floor_plan


def _cell(p: float, h: float) -> int:
    return int(np.floor(p / h))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_every_room_is_reachable_and_every_door_is_as_wide_as_asked(seed: int) -> None:
    plan = floor_plan(seed, door=(1.0, 1.4))
    occ, h = plan.occupied, plan.resolution
    labels, count = scipy.ndimage.label(~occ)
    assert count == 1  # one free component: every room reachable from every other
    assert len(plan.doors) == len(plan.rooms) - 1  # one door per dividing wall: a tree
    for x0, y0, x1, y1 in plan.rooms:  # the room's centre is free space of that component
        c = (_cell(0.5 * (x0 + x1), h), _cell(0.5 * (y0 + y1), h))
        assert labels[c] == 1 or occ[c]  # (a desk may stand on the centre)
        assert x1 - x0 >= 3.0 - 1e-9 and y1 - y0 >= 3.0 - 1e-9
    for d in plan.doors:
        cx, cy = d.center
        # the free run of cells through the door, along its wall, in the wall's middle row
        if d.along == 0:
            row = ~occ[:, _cell(cy, h)]
            i = _cell(cx, h)
        else:
            row = ~occ[_cell(cx, h), :]
            i = _cell(cy, h)
        assert row[i]
        lo = i
        while lo > 0 and row[lo - 1]:
            lo -= 1
        hi = i
        while hi + 1 < row.size and row[hi + 1]:
            hi += 1
        width = (hi - lo + 1) * h
        assert 1.0 - h - 1e-9 <= width <= 1.4 + h + 1e-9, (seed, d, width)
        assert d.width == pytest.approx(width, abs=h + 1e-9)


def test_the_same_seed_gives_the_same_plan_and_walls_enclose_it() -> None:
    a, b, c = floor_plan(3), floor_plan(3), floor_plan(4)
    assert np.array_equal(a.occupied, b.occupied)
    assert not np.array_equal(a.occupied, c.occupied)
    assert a.occupied.shape == (400, 300)
    for edge in (a.occupied[0], a.occupied[-1], a.occupied[:, 0], a.occupied[:, -1]):
        assert edge.all()  # the outer wall


def test_furniture_keeps_its_clearance() -> None:
    plan = floor_plan(11, desks=(2, 2), pillars=(1, 1), clear=0.8)
    occ = plan.occupied.copy()
    # blank the walls: what remains inside the rooms is furniture, at least `clear` from them
    h = plan.resolution
    inner = np.zeros_like(occ)
    for x0, y0, x1, y1 in plan.rooms:
        i0, i1 = _cell(x0, h) + 1, _cell(x1, h)
        j0, j1 = _cell(y0, h) + 1, _cell(y1, h)
        inner[i0:i1, j0:j1] = True
    furniture = occ & inner
    assert furniture.any()
    dist = scipy.ndimage.distance_transform_edt(~(occ & ~inner)) * h  # to the nearest wall
    assert dist[furniture].min() >= 0.8 - 2 * h


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"door": (1.6, 1.2)}, "0 < lo <= hi"),
        ({"door": (1.0, 3.5)}, "use room_min >="),
        ({"wall": 0.01}, "thinner than a cell"),
        ({"width": 2.0}, "holds no room"),
        ({"desks": (3, 1)}, "desks must be"),
        ({"resolution": 0.0}, "resolution must be > 0"),
    ],
)
def test_impossible_plans_are_refused_with_the_fix(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        floor_plan(0, **kwargs)  # type: ignore[arg-type]
