"""Tests of sweep files: axes, random worlds and the expansion into points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ergocover.core.errors import ScenarioError
from ergocover.io.loading import scenario_from_dict
from ergocover.io.sweep import (
    SweepError,
    WorldSpec,
    axis_values,
    builtin_sweep_names,
    expand,
    load_sweep,
    random_world,
    sweep_from_dict,
)


def _spec(**kw: object):  # type: ignore[no-untyped-def]
    data = {"base": "paper-fig3", "set": {"simulation.duration": 0.1}, **kw}
    return sweep_from_dict(data, "test sweep")


# ---------------------------------------------------------------------------- axes
def test_axis_forms() -> None:
    assert axis_values("a", [1, 2, 3]) == [1, 2, 3]
    assert axis_values("a", 7) == [7]
    assert axis_values("a", {"from": 0, "to": 4}) == [0, 1, 2, 3, 4]
    assert axis_values("a", {"from": 1, "to": 5, "step": 2}) == [1, 3, 5]
    assert axis_values("a", {"from": 0.5, "to": 1.0, "step": 0.25}) == [0.5, 0.75, 1.0]
    assert axis_values("a", {"from": 5, "to": 1, "step": -2}) == [5, 3, 1]
    assert axis_values("a", {"from": 0, "to": 1, "num": 5}) == [0.0, 0.25, 0.5, 0.75, 1.0]
    u = axis_values("a", {"uniform": [2.0, 3.0], "count": 50}, seed=1)
    assert len(u) == 50 and 2.0 <= min(u) and max(u) <= 3.0 and len(set(u)) == 50
    i = axis_values("a", {"integers": [1, 3], "count": 200}, seed=1)
    assert set(i) == {1, 2, 3}
    c = axis_values("a", {"choice": ["x", "y"], "count": 20}, seed=1)
    assert set(c) == {"x", "y"}


def test_random_draws_are_seeded_per_axis() -> None:
    a = axis_values("agents.u_max", {"uniform": [1, 5], "count": 4}, seed=3)
    assert a == axis_values("agents.u_max", {"uniform": [1, 5], "count": 4}, seed=3)
    assert a != axis_values("agents.u_max", {"uniform": [1, 5], "count": 4}, seed=4)
    assert a != axis_values("other", {"uniform": [1, 5], "count": 4}, seed=3)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ([], "empty"),
        ({"from": 0, "to": 5, "step": -1}, "does not lead"),
        ({"from": 0}, "range is"),
        ({"uniform": [3, 1], "count": 2}, "low <= high"),
        ({"uniform": [0, 1]}, "count must be"),
        ({"uniform": [0, 1], "choice": [1], "count": 2}, "one of"),
        ({"steps": 3}, "unknown axis form"),
        ({"from": 0, "to": 1e9, "step": 1}, "above the cap"),
        # random draws and num were not capped: count 1e9 grew to 24 GB before a word
        ({"uniform": [1, 5], "count": 1_000_000_000}, "1000000000 values, above the cap"),
        ({"integers": [1, 5], "count": 100_001}, "use a smaller count, or split the sweep"),
        ({"choice": [1, 2], "count": 10**12}, "above the cap of 100000 values per axis"),
        ({"from": 0, "to": 1, "num": 10**9}, "use a smaller num"),
        ({"from": 0, "to": 1, "num": True}, "num must be an integer"),
    ],
)
def test_bad_axes_have_clear_messages(spec: object, message: str) -> None:
    with pytest.raises(SweepError, match=message):
        axis_values("agents.u_max", spec)


# ---------------------------------------------------------------------------- worlds
def test_random_worlds_are_seeded_non_overlapping_and_leave_agents_free() -> None:
    world = WorldSpec.model_validate(
        {"seed": 5, "count": 10, "obstacles": {"count": [3, 6], "radius": [0.05, 0.1]}}
    )
    counts = set()
    for i in range(10):
        obs, agents, seed = random_world(world, i, [1.0, 1.0], 6)
        assert seed == 5
        assert (obs, agents) == random_world(world, i, [1.0, 1.0], 6)[:2]
        counts.add(len(obs))
        c = np.array([o["center"] for o in obs])
        k = np.array([o["radius"] + o["margin"] for o in obs])
        assert np.all((0.05 <= k - 0.01) & (k - 0.01 <= 0.1))
        d = np.linalg.norm(c[:, None] - c[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert np.all(d >= k[:, None] + k[None] + 0.02)
        assert np.all((c - k[:, None] >= 0) & (c + k[:, None] <= 1.0))
        a = np.array(agents)
        assert a.shape == (6, 2)
        assert np.all(np.linalg.norm(a[:, None] - c[None], axis=-1) >= k + 0.02)
        da = np.linalg.norm(a[:, None] - a[None], axis=-1)
        assert da[np.triu_indices(6, 1)].min() >= 0.05
    assert len(counts) > 1  # the count is drawn per world
    other = random_world(world.model_copy(update={"seed": 6}), 0, [1.0, 1.0], 6)
    assert other[:2] != random_world(world, 0, [1.0, 1.0], 6)[:2]


def test_an_impossible_world_is_a_clear_error() -> None:
    world = WorldSpec.model_validate({"obstacles": {"count": 40, "radius": 0.2}})
    with pytest.raises(SweepError, match="could not place 40 obstacles"):
        random_world(world, 0, [1.0, 1.0], 2)


# ---------------------------------------------------------------------------- expansion
def test_expansion_count_values_and_seeds() -> None:
    spec = _spec(
        world={"seed": 11, "count": 3, "obstacles": {"count": 2, "radius": 0.05}},
        axes={
            "method": ["ergodic", "hedac"],
            "agents.u_max": {"from": 1, "to": 3},
            "simulation.seed": [0, 1],
        },
    )
    points = expand(spec)
    assert len(points) == 3 * 2 * 3 * 2
    assert [p.index for p in points] == list(range(36))
    assert len({p.run_id for p in points}) == 36
    # worlds outermost, then the axes in the file's order
    first = points[0].params
    assert first == {
        "method": "ergodic",
        "agents.u_max": 1,
        "simulation.seed": 0,
        "world": 0,
        "world_seed": 11,
    }
    assert points[1].params["simulation.seed"] == 1
    assert points[2].params["agents.u_max"] == 2
    assert points[12].params["world"] == 1
    for p in points:
        s = p.scenario
        assert s["agents"]["u_max"] == p.params["agents.u_max"]
        assert s["simulation"]["seed"] == p.params["simulation.seed"]
        assert s["simulation"]["duration"] == 0.1
        assert p.method == p.params["method"] == s["method"]
        assert s["sensor"] == {"radius": 0.05}
        assert len(s["obstacles"]) == 2
        assert len(s["agents"]["positions"]) == 4  # the base scenario's team
    # the same world for every point of one world, different worlds otherwise
    worlds = {p.params["world"]: p.scenario["obstacles"] for p in points}
    assert all(p.scenario["obstacles"] == worlds[p.params["world"]] for p in points)
    assert worlds[0] != worlds[1] != worlds[2]
    # every scenario is valid
    for p in points[::7]:
        scenario_from_dict(p.scenario)


def test_expansion_is_deterministic_and_ids_follow_the_content() -> None:
    spec = _spec(axes={"agents.u_max": [1.0, 2.0]})
    a, b = expand(spec), expand(spec)
    assert [p.run_id for p in a] == [p.run_id for p in b]
    changed = expand(_spec(axes={"agents.u_max": [1.0, 2.5]}))
    assert changed[0].run_id == a[0].run_id and changed[1].run_id != a[1].run_id
    other_metric = expand(_spec(axes={"agents.u_max": [1.0, 2.0]}, sensor={"radius": 0.1}))
    assert other_metric[0].run_id != a[0].run_id


def test_zip_mode_walks_axes_together() -> None:
    spec = _spec(mode="zip", axes={"agents.u_max": [1, 2, 3], "simulation.seed": [7, 8, 9]})
    pts = expand(spec)
    assert [(p.params["agents.u_max"], p.params["simulation.seed"]) for p in pts] == [
        (1, 7),
        (2, 8),
        (3, 9),
    ]
    with pytest.raises(SweepError, match="one length"):
        expand(_spec(mode="zip", axes={"agents.u_max": [1, 2], "simulation.seed": [1]}))


def test_special_axes() -> None:
    spec = _spec(
        world={"count": 1, "obstacles": {"count": 1, "radius": 0.05}},
        axes={
            "agents.count": [2, 5],
            "world.obstacles.count": [1, 3],
            "sensor.radius": [0.02],
            "methods.hedac.beta": [0.02],
        },
        method="hedac",
    )
    pts = expand(spec)
    assert len(pts) == 4
    assert [len(p.scenario["agents"]["positions"]) for p in pts] == [2, 2, 5, 5]
    assert [len(p.scenario["obstacles"]) for p in pts] == [1, 3, 1, 3]
    assert all(p.sensor_radius == 0.02 and p.method == "hedac" for p in pts)
    assert pts[0].method_options == {"beta": 0.02}
    assert pts[0].scenario["method_options"] == {"beta": 0.02}
    assert pts[0].scenario["sensor"]["radius"] == 0.02


def test_method_and_sensor_default_to_the_base_scenario(tmp_path: Path) -> None:
    (tmp_path / "base.yaml").write_text(
        "agents: {positions: [[0.2, 0.2]]}\nsimulation: {duration: 0.1}\n"
        "method: random-walk\nmethod_options: {turn: 1.0}\nsensor: {radius: 0.07}\n"
    )
    (tmp_path / "s.yaml").write_text("base: base.yaml\naxes: {simulation.seed: [1, 2]}\n")
    spec, base = load_sweep(tmp_path / "s.yaml")
    pts = expand(spec, base)
    assert [p.method for p in pts] == ["random-walk"] * 2
    assert pts[0].method_options == {"turn": 1.0} and pts[0].sensor_radius == 0.07


def test_agent_count_without_a_world_gives_random_starts() -> None:
    pts = expand(_spec(axes={"agents.count": [3, 6]}))
    assert "positions" not in pts[0].scenario["agents"]
    assert scenario_from_dict(pts[1].scenario).agents.n_agents == 6


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"axes": {"method": ["ergodic", "boids"]}}, "unknown method"),
        ({"method": "boids"}, "unknown method"),
        ({"axes": {"world.seed": [1]}}, "there is no world"),
        ({"axes": {"methods.hedac": [1]}}, "methods.<method>.<option>"),
        ({"axes": {"agents.u_max": [-1.0]}}, "agents.u_max"),
        ({"axes": {"obstacles.9.radius": [0.1]}}, "not a valid index"),
        ({"sensor": {"radius": 0}}, "sensor.radius"),
        ({"bases": "x"}, "bases"),
        ({"metrics": {"phi_times": [-1.0]}}, "phi_times.0: Input should be greater than"),
        # a time after the end was phi(T) under the name phi_at_100
        (
            {"metrics": {"phi_times": [0.05, 100.0]}, "axes": {"agents.u_max": [4.0, 5.0]}},
            r"phi_times: 100 after the end of the run at sweep point 0 \(agents.u_max=4.0\), "
            r"whose simulation.duration is 0.1; use times <= 0.1",
        ),
        (
            {"metrics": {"phi_times": [0.5]}, "axes": {"simulation.duration": [1.0, 0.2]}},
            r"point 1 .* simulation.duration is 0.2",
        ),
        (
            {"mode": "zip", "world": {"count": 1_000_000}, "axes": {"agents.u_max": [1.0] * 11}},
            "more than 10000000 points",
        ),
    ],
)
def test_bad_sweeps_have_clear_messages(kw: dict[str, object], message: str) -> None:
    with pytest.raises(SweepError, match=message):
        expand(_spec(**kw))


def test_a_bad_point_names_itself() -> None:
    with pytest.raises(ScenarioError, match=r"point 1 \(agents.u_max=-1.0\): invalid scenario"):
        expand(_spec(axes={"agents.u_max": [1.0, -1.0]}))


def test_builtin_sweeps_expand(tmp_path: Path) -> None:
    assert {"compare-100", "tiny"} <= set(builtin_sweep_names())
    spec, base = load_sweep("compare-100")
    pts = expand(spec, base, validate=False)
    assert len(pts) == 500
    assert {p.method for p in pts} == {"ergodic", "hedac", "mezic2011", "lawnmower", "random-walk"}
    assert {p.params["world"] for p in pts} == set(range(100))
    assert all(len(p.scenario["agents"]["positions"]) == 4 for p in pts)
    assert all(p.scenario["simulation"]["duration"] == 5.0 for p in pts)
    tiny, _ = load_sweep("tiny")
    assert len(expand(tiny)) == 10


def test_sweep_files_with_a_relative_base(tmp_path: Path) -> None:
    (tmp_path / "base.yaml").write_text(
        "agents: {positions: [[0.2, 0.2]], u_max: 1.0}\nsimulation: {duration: 0.1}\n"
    )
    (tmp_path / "s.yaml").write_text("base: base.yaml\naxes: {agents.u_max: [1, 2]}\n")
    spec, base = load_sweep(tmp_path / "s.yaml")
    pts = expand(spec, base)
    assert [p.scenario["agents"]["u_max"] for p in pts] == [1, 2]
    with pytest.raises(SweepError, match="no such file"):
        load_sweep(tmp_path / "missing.yaml")


def test_notes_say_when_seeds_change_nothing_and_when_a_world_replaces_the_base() -> None:
    from ergocover.io.sweep import expand, sweep_from_dict, sweep_notes

    fixed = sweep_from_dict(
        {"name": "s", "base": "paper-fig3", "axes": {"simulation.seed": [0, 1]}}
    )
    notes = sweep_notes(fixed, expand(fixed))
    assert len(notes) == 1 and "every seed gives the same run" in notes[0]
    random_starts = sweep_from_dict(
        {
            "name": "s",
            "base": "paper-fig3",
            "set": {"agents.positions": None, "agents.count": 4},
            "axes": {"simulation.seed": [0, 1]},
        }
    )
    assert sweep_notes(random_starts, expand(random_starts)) == []
    walks = sweep_from_dict(
        {"name": "s", "base": "dynamic-random", "axes": {"simulation.seed": [0, 1]}}
    )
    assert sweep_notes(walks, expand(walks)) == []  # its random walks follow the seed
    world = sweep_from_dict({"name": "s", "base": "paper-fig3", "world": {"count": 2}})
    notes = sweep_notes(world, expand(world))
    assert notes == [
        "note: world replaces the base scenario's 4 obstacles and its agent starts with those "
        "of each random world"
    ]


def test_floor_plan_worlds_give_each_world_its_plan() -> None:
    spec, base = load_sweep("floorplans-50")
    pts = expand(spec, base, validate=False)
    assert len(pts) == 50 * 4 * 2
    seeds = {p.params["world"]: p.scenario["map"]["floor_plan"]["seed"] for p in pts}
    assert len(set(seeds.values())) == 50  # one plan per world, the same for all its runs
    for p in pts:
        assert p.scenario["map"]["floor_plan"]["seed"] == seeds[p.params["world"]]
        assert p.scenario["map"]["margin"] == 0.1  # the base map's margins kept
        assert "positions" not in p.scenario["agents"] and p.scenario["agents"]["count"] == 6
        assert "domain" not in p.scenario
    kinds = {(p.method, p.scenario["basis"]["kind"]) for p in pts}
    assert len(kinds) == 8
    again = expand(spec, base, validate=False)
    assert [p.run_id for p in again] == [p.run_id for p in pts]  # reproducible
    small = sweep_from_dict(
        {
            "base": str(base / "bases" / "floorplan.yaml") if base else "",
            "set": {"simulation.duration": 0.1},
            "world": {"kind": "floor-plan", "count": 2, "plan": {"size": [10.0, 8.0]}},
        },
        "small",
    )
    checked = expand(small, base)  # validated: the plans build as maps
    assert len(checked) == 2
