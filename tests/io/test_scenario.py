"""Scenario models, loading, overrides and validation messages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from ergocover.core.errors import ErgocoverError, ScenarioError
from ergocover.io.loading import (
    apply_overrides,
    builtin_descriptions,
    builtin_names,
    dump_scenario,
    load_scenario,
    parse_yaml,
    scenario_from_dict,
)
from ergocover.io.schema import ImageSpec


def base() -> dict[str, Any]:
    return {
        "agents": {"positions": [[0.1, 0.1], [0.9, 0.9]], "u_max": 5.0},
        "obstacles": [{"center": [0.5, 0.5], "radius": 0.1}],
        "simulation": {"dt": 0.001, "duration": 0.1},
        "basis": {"modes": 10},
        "target": {"resolution": 40},
    }


def test_builtins_listed_with_descriptions() -> None:
    names = builtin_names()
    assert {"paper-fig3", "paper-fig4", "paper-fig9"} <= set(names)
    desc = builtin_descriptions()
    assert all(desc[n] for n in names)
    # a whole sentence, never a wrapped line cut off in the middle
    assert desc["quadrotor-3d"].endswith("(a pillar and a beam).")


def test_paper_fig3_parameters_match_the_sheet() -> None:
    s = load_scenario("paper-fig3")
    assert s.agents.positions == [[0.35, 0.70], [0.05, 0.30], [0.10, 0.95], [0.83, 0.03]]
    assert [(o.center, o.radius, o.margin, o.band) for o in s.obstacles] == [
        ([0.5, 0.5], 0.10, 0.01, 0.05),
        ([0.2, 0.3], 0.05, 0.01, 0.05),
        ([0.7, 0.2], 0.08, 0.01, 0.05),
        ([0.3, 0.8], 0.05, 0.01, 0.05),
    ]
    assert (s.agents.u_max, s.simulation.dt, s.simulation.duration) == (5.0, 0.001, 5.0)
    assert s.basis.modes == 50 and s.avoidance.inter_agent and s.avoidance.bump == "linear_b"
    assert not load_scenario("paper-fig4").avoidance.enabled
    assert load_scenario("paper-fig9").target.density.kind == "boxes"


def test_valid_dict() -> None:
    s = scenario_from_dict(base())
    assert s.simulation.steps == 100
    assert s.ndim == 2


@pytest.mark.parametrize(
    ("patch", "fragment"),
    [
        ({"agents": {"positions": [[0.5, 0.5]]}}, "inside the margin of obstacles[0]"),
        ({"agents": {"positions": [[0.5, 0.605]]}}, "inside the margin of obstacles[0]"),
        ({"agents": {"positions": [[1.5, 0.5]]}}, "outside the domain"),
        ({"obstacles": [{"center": [0.5, 0.5], "radius": -0.1}]}, "obstacles[0].radius"),
        ({"obstacles": [{"center": [1.5, 0.5], "radius": 0.1}]}, "outside the domain"),
        ({"simulation": {"dt": 0.02, "duration": 1}}, "longer than margin + band"),
        ({"simulation": {"dt": -0.1}}, "simulation.dt"),
        ({"domain": {"lengths": [1, 1, 1, 1]}}, "2-D or 3-D"),
        ({"domain": {"lengths": [1, -1]}}, "side lengths must be > 0"),
        ({"basis": {"modes": 1}}, "basis.modes"),
        ({"agents": {"positions": [[0.1, 0.1], [0.1, 0.1]]}}, "are all the point"),
        ({"agents": {"u_max": float("nan"), "positions": [[0.1, 0.1]]}}, "agents.u_max"),
        ({"simulation": {"duration": 1e9, "dt": 1e-3}}, "above the cap"),
        ({"agentz": {}}, "did you mean 'agents'"),
        ({"agents": {"positons": [[0.1, 0.1]]}}, "did you mean 'positions'"),
        ({"agents": {"positions": []}}, "at least one agent"),
        ({"obstacles": [{"center": [0.5, 0.5], "radius": 2.0}]}, "covers the whole domain"),
    ],
)
def test_invalid_dicts_name_the_problem(patch: dict[str, Any], fragment: str) -> None:
    data = base()
    for key, value in patch.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data)
    assert fragment in str(info.value)


def test_baseline_only_requires_start_outside_obstacle() -> None:
    data = base()
    data["avoidance"] = {"enabled": False}
    data["agents"]["positions"] = [[0.5, 0.605]]
    assert scenario_from_dict(data).agents.n_agents == 1


def test_yaml_syntax_error_has_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("agents:\n  positions: [[0.1, 0.1]\nsimulation: {dt: 0.001}\n")
    with pytest.raises(ScenarioError, match=r"YAML syntax error at line \d+"):
        load_scenario(p)


def test_empty_and_missing_files(tmp_path: Path) -> None:
    p = tmp_path / "empty.yaml"
    p.write_text("\n")
    with pytest.raises(ScenarioError, match="empty"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="no such file, and not a built-in"):
        load_scenario(tmp_path / "nope.yaml")


def test_missing_required_field() -> None:
    with pytest.raises(ScenarioError, match="agents: required field is missing"):
        scenario_from_dict({"simulation": {"dt": 0.001}})


def test_overrides() -> None:
    data: dict[str, Any] = {"a": {"b": 1}, "l": [{"x": 1}, {"x": 2}]}
    out = apply_overrides(data, ["a.b=2.5", "l.1.x=[1, 2]", "a.c=hello"])
    assert out == {"a": {"b": 2.5, "c": "hello"}, "l": [{"x": 1}, {"x": [1, 2]}]}
    assert data["a"]["b"] == 1  # not mutated
    with pytest.raises(ScenarioError, match="not a valid index"):
        apply_overrides(data, ["l.5.x=1"])
    with pytest.raises(ScenarioError, match="expected key=value"):
        apply_overrides(data, ["nonsense"])


def test_dump_roundtrip() -> None:
    s = load_scenario("paper-fig9")
    again = scenario_from_dict(yaml.safe_load(dump_scenario(s)))
    assert again == s


def test_relative_image_path_resolved(tmp_path: Path) -> None:
    import numpy as np

    np.save(tmp_path / "map.npy", np.ones((40, 40)))
    data = base()
    data["target"] = {"density": {"kind": "image", "path": "map.npy"}, "resolution": 40}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    s = load_scenario(p)
    assert isinstance(s.target.density, ImageSpec)
    assert Path(s.target.density.path) == (tmp_path / "map.npy").resolve()


# ---------------------------------------------------------------- inputs that used to pass silently
def _invalid(data: dict[str, Any]) -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data)
    return str(info.value)


@pytest.mark.parametrize(
    ("section", "key", "value", "where"),
    [
        ("agents", "count", True, "agents.count"),
        ("agents", "u_max", True, "agents.u_max"),
        ("agents", "positions", [[True, 0.1]], "agents.positions[0][0]"),
        ("basis", "modes", False, "basis.modes"),
        ("simulation", "record_every", True, "simulation.record_every"),
    ],
)
def test_booleans_are_not_numbers(section: str, key: str, value: Any, where: str) -> None:
    data = base()
    data[section] = {**data[section], key: value}
    if key == "count":
        del data["agents"]["positions"]
    flag = value if isinstance(value, bool) else True
    assert f"{where}: Input should be a number, not true/false (got {flag})" in _invalid(data)


def test_integral_floats_still_count() -> None:
    data = base()
    data["basis"] = {"modes": 10.0}
    assert scenario_from_dict(data).basis.modes == 10


def test_duplicate_keys_are_refused_with_both_lines(tmp_path: Path) -> None:
    p = tmp_path / "dup.yaml"
    p.write_text(
        "agents:\n  positions: [[0.1, 0.1]]\n  u_max: 5\n  u_max: 3\nsimulation: {dt: 0.001}\n"
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value).startswith(
        f"{p}: duplicate key 'u_max' at line 4 (already given at line 3)"
    )
    # '<<' merge keys override on purpose and stay allowed
    assert parse_yaml("a: &d {x: 1, y: 1}\nb:\n  <<: *d\n  x: 2\n") == {
        "a": {"x": 1, "y": 1},
        "b": {"x": 2, "y": 1},
    }
    with pytest.raises(ScenarioError, match="the value repeats the key 'count'"):
        apply_overrides({}, ["agents={count: 1, count: 2}"])


def test_failing_an_agent_twice_is_refused_also_for_joined_agents() -> None:
    data = base()
    data["events"] = [
        {"time": 0.01, "kind": "join", "position": [0.2, 0.8]},
        {"time": 0.02, "kind": "fail", "agent": 2},
        {"time": 0.03, "kind": "fail", "agent": 0},
    ]
    assert len(scenario_from_dict(data).events) == 3
    data["events"].append({"time": 0.04, "kind": "fail", "agent": 2})
    assert "events (at t = 0.04): agent 2 already failed at t = 0.02" in _invalid(data)


@pytest.mark.parametrize(
    ("lower", "upper", "outside"),
    [
        ([1.0, 0.2], [2.0, 0.4], True),  # touches x = L1 only: no cell inside
        ([-1.0, -1.0], [0.0, 0.5], True),
        ([0.9, 0.9], [2.0, 2.0], False),  # partly inside
    ],
)
def test_density_box_outside_the_domain(
    lower: list[float], upper: list[float], outside: bool
) -> None:
    data = base()
    box = {"kind": "boxes", "boxes": [{"lower": lower, "upper": upper}]}
    data["target"] = {"resolution": 40, "density": {"kind": "product", "factors": [box]}}
    if outside:
        assert "target.density.factors[0].boxes[0]" in _invalid(data)
        assert "lies entirely outside the domain [1.0, 1.0]" in _invalid(data)
    else:
        scenario_from_dict(data)


def test_velocities_only_for_second_order_agents() -> None:
    data = base()
    data["agents"]["velocities"] = [[0.0, 0.0], [0.0, 0.0]]
    assert "agents.velocities: first-order agents have no velocity" in _invalid(data)
    data["agents"]["dynamics"] = "second-order"
    assert scenario_from_dict(data).agents.velocities == [[0.0, 0.0], [0.0, 0.0]]


@pytest.mark.parametrize(("side", "ok"), [(1e9, False), (1e-4, False), (1e3, True), (1e-3, True)])
def test_domain_scale_bounds(side: float, ok: bool) -> None:
    from ergocover.io.schema import DomainSpec

    if ok:
        assert DomainSpec(lengths=[side, 1.0]).lengths == [side, 1.0]
    else:
        data = base()
        data["domain"] = {"lengths": [side, 1.0]}
        assert "side lengths must lie between 0.001 and 1000" in _invalid(data)


def test_record_every_at_most_the_steps() -> None:
    data = base()  # 100 steps
    data["simulation"] = {**data["simulation"], "record_every": 100}
    assert scenario_from_dict(data).simulation.record_every == 100
    data["simulation"]["record_every"] = 101
    assert "record_every = 101 is larger than the 100 steps of the run" in _invalid(data)


def test_vectors_of_the_wrong_dimension_name_field_and_dimension() -> None:
    data = base()
    good = {"mean": [0.5, 0.5], "cov": [[0.1, 0], [0, 0.1]]}
    bad = {"mean": [0.5, 0.5], "cov": [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]}
    data["target"] = {
        "resolution": 40,
        "density": {
            "kind": "sum",
            "terms": [
                {"kind": "uniform"},
                {"kind": "gaussian_mixture", "components": [good, bad]},
            ],
        },
    }
    assert "target.density.terms[1].components[1].cov must be a 2 x 2 matrix" in _invalid(data)
    data = base()
    data["obstacles"][0]["motion"] = {
        "kind": "waypoints",
        "speed": 0.5,
        "points": [[0.3, 0.3, 0.3]],
    }
    msg = _invalid(data)
    assert "obstacles[0].motion: points[0] [0.3, 0.3, 0.3] has 3 coordinates, need 2" in msg
    assert "lies outside" not in msg
    data = base()
    data["events"] = [{"time": 0.01, "kind": "join", "position": [0.2, 0.2, 0.2]}]
    assert "join position [0.2, 0.2, 0.2] has 3 coordinates, need 2" in _invalid(data)


def test_count_against_positions_says_the_fix_and_the_fix_works() -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-fig3", ["agents.count=16"])
    assert str(info.value).endswith(
        "agents.count is 16 but 4 positions are given; set agents.positions=null (e.g. --set "
        "agents.positions=null) to draw 16 random starts, or drop agents.count"
    )
    fixed = load_scenario("paper-fig3", ["agents.count=16", "agents.positions=null"])
    assert fixed.agents.n_agents == 16


def test_a_file_without_a_name_is_named_after_the_file(tmp_path: Path) -> None:
    from ergocover.io.build import build_problem

    p = tmp_path / "survey.yaml"
    p.write_text(yaml.safe_dump(base()))
    s = load_scenario(p)
    assert s.name == "survey.yaml"
    assert scenario_from_dict(yaml.safe_load(dump_scenario(s))) == s
    p.write_text(yaml.safe_dump({**base(), "name": "mine"}))
    assert load_scenario(p).name == "mine"
    assert load_scenario("paper-fig3").name == "paper-fig3"
    # errors found while building (here the density file) name the file, not "custom"
    data = base()
    data["target"] = {"resolution": 40, "density": {"kind": "image", "path": "missing.npy"}}
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ErgocoverError) as info:
        build_problem(load_scenario(p))
    assert str(info.value).startswith("survey.yaml: target.density: density file ")


@pytest.mark.parametrize("key", ["\r", "a\nb", "\x00", "\u2028"])
def test_keys_with_control_characters_cannot_break_the_message_into_lines(key: str) -> None:
    """A damaged file can hold any key: the message escapes it, one line per problem."""
    from ergocover.io.loading import scenario_from_dict

    with pytest.raises(ScenarioError) as info:
        scenario_from_dict({"agents": {}, key: None}, "damaged.yaml")
    lines = str(info.value).splitlines()
    assert lines[0] == "damaged.yaml: invalid scenario"
    assert all(line.startswith("  - ") for line in lines[1:])
    assert any("unknown key" in line for line in lines[1:])


def test_a_step_too_long_for_several_obstacles_is_one_message() -> None:
    data = base()
    data["obstacles"] = [
        {"center": [0.3, 0.3], "radius": 0.1, "band": 0.02},
        {"center": [0.7, 0.7], "radius": 0.1},
    ]
    data["simulation"] = {"dt": 0.02, "duration": 1}
    msg = _invalid(data)
    lines = [line for line in msg.splitlines() if "could not act in time" in line]
    assert len(lines) == 1
    assert "obstacles[0], obstacles[1]" in lines[0] and "as small as 0.03" in lines[0]
    assert "use dt <= 0.006" in lines[0]
