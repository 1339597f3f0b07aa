"""Every row of docs/errors.md: one clear message, exit code 2, no traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from ergocover.cli import app
from ergocover.core.errors import ErgocoverError
from ergocover.io.build import build_problem
from ergocover.io.loading import scenario_from_dict

BASE: dict[str, Any] = {
    "agents": {"positions": [[0.1, 0.1], [0.9, 0.9]], "u_max": 5.0},
    "obstacles": [{"center": [0.5, 0.5], "radius": 0.1}],
    "basis": {"modes": 8},
    "target": {"resolution": 16},
    "simulation": {"dt": 0.001, "duration": 0.01},
}


def patched(**changes: Any) -> dict[str, Any]:
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for dotted, value in changes.items():
        node = data
        *parents, last = dotted.split("__")
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return data


# (case, scenario text or dict, expected fragment of the message) -- the rows of docs/errors.md
CASES: list[tuple[str, Any, str]] = [
    ("yaml syntax error", "agents:\n  count: 2\n    oops: 1\n", "YAML syntax error at line 3"),
    ("unknown key", patched(simulaton={"dt": 0.1}), "did you mean 'simulation'?"),
    ("unknown nested key", patched(agents__umax=3), "did you mean 'u_max'?"),
    ("wrong type", patched(agents__u_max="fast"), "agents.u_max: Input should be a valid number"),
    ("missing required field", {"simulation": {"dt": 0.001}}, "agents: required field is missing"),
    ("not a mapping", "- 1\n- 2\n", "must be a mapping"),
    ("non-positive side", patched(domain={"lengths": [1.0, 0.0]}), "side lengths must be > 0"),
    ("dimension 4", patched(domain={"lengths": [1, 1, 1, 1]}), "must be 2-D or 3-D"),
    (
        "free space below a grid cell",
        patched(
            obstacles=[{"center": [0.5, 0.5], "radius": 0.69}], agents={"positions": [[0.0, 0.0]]}
        ),
        "free space",
    ),
    ("no agents", patched(agents={"positions": []}), "at least one agent"),
    ("zero agent count", patched(agents={"count": 0}), "agents.count"),
    ("start outside domain", patched(agents__positions=[[1.2, 0.5]]), "outside the domain"),
    ("start inside obstacle", patched(agents__positions=[[0.5, 0.5]]), "inside the margin"),
    ("start inside margin", patched(agents__positions=[[0.5, 0.605]]), "inside the margin"),
    (
        "two agents at one point",
        patched(agents__positions=[[0.2, 0.2], [0.2, 0.2]]),
        "are all the point",
    ),
    (
        "two agents closer than the keep-out",
        patched(agents__positions=[[0.2, 0.2], [0.21, 0.2]]),
        "are 0.01 apart, closer than the agents' keep-out distance",
    ),
    (
        "second-order starts that cannot brake apart",
        patched(
            agents={
                "dynamics": "second-order",
                "positions": [[0.1, 0.2], [0.2, 0.2]],
                "velocities": [[3.0, 0.0], [-3.0, 0.0]],
            }
        ),
        "cannot both brake before coming closer than their keep-out distance",
    ),
    (
        "random start impossible",
        patched(
            agents={"count": 1000},
            target={"resolution": 1000},
            obstacles=[{"center": [0.5, 0.5], "radius": 0.695}],
        ),
        "could not find free space",
    ),
    (
        # found by a trial: 10,000 agents were told the obstacles cover the domain; the
        # agents' keep-out is what does not fit, and its smaller value the fix
        "random starts that do not fit their keep-out",
        patched(agents={"count": 2000}, avoidance={"agent_margin": 0.04}),
        "the agents' keep-out distance (avoidance.agent_radius + avoidance.agent_margin = 0.05) "
        "leaves room for about",
    ),
    ("negative radius", patched(obstacles__0__radius=-0.1), "obstacles[0].radius"),
    ("zero radius", patched(obstacles__0__radius=0.0), "obstacles[0].radius"),
    ("centre outside domain", patched(obstacles__0__center=[1.5, 0.5]), "outside the domain"),
    ("obstacle covers domain", patched(obstacles__0__radius=2.0), "covers the whole domain"),
    ("NaN", patched(agents__u_max=float("nan")), "finite number"),
    ("inf", patched(simulation__duration=float("inf")), "finite number"),
    ("NaN in a list", patched(agents__positions=[[float("nan"), 0.1]]), "finite number"),
    ("dt <= 0", patched(simulation__dt=0.0), "simulation.dt"),
    ("T <= 0", patched(simulation__duration=-1.0), "simulation.duration"),
    ("too many steps", patched(simulation__duration=1e6), "above the cap"),
    (
        "dt too large for margin and band",
        patched(simulation__dt=0.02, simulation__duration=1.0),
        "margin + band",
    ),
    ("u_max <= 0", patched(agents__u_max=0.0), "agents.u_max"),
    ("F_max <= 0", patched(agents__dynamics="second-order", agents__f_max=-1.0), "agents.f_max"),
    ("modes < 2", patched(basis__modes=1), "basis.modes"),
    (
        "too many modes",
        patched(basis__modes=200, domain={"lengths": [1, 1, 1]}, agents={"count": 1}, obstacles=[]),
        "above the cap",
    ),
    (
        "zero density on free space",
        patched(
            target={
                "resolution": 16,
                "density": {
                    "kind": "boxes",
                    "boxes": [{"lower": [0, 0], "upper": [1, 1]}],
                    "weight": 0,
                },
            }
        ),
        "zero everywhere on the free space",
    ),
    (
        "non-PD covariance",
        patched(
            target={
                "resolution": 16,
                "density": {
                    "kind": "gaussian_mixture",
                    "components": [{"mean": [0.5, 0.5], "cov": [[1, 0], [0, -1]]}],
                },
            }
        ),
        "not positive definite",
    ),
    (
        "second-order speed cap too high",
        patched(agents__dynamics="second-order", agents__v_max=10.0, simulation__dt=0.005),
        "braking distance",
    ),
    (
        "moving obstacle too fast",
        patched(obstacles__0__motion={"kind": "constant_velocity", "velocity": [4.5, 0.0]}),
        "could not escape",
    ),
    (
        "moving obstacles that close on each other",
        patched(
            obstacles=[
                {"center": [0.3, 0.5], "radius": 0.1, "motion": {"kind": "static"}},
                {
                    "center": [0.7, 0.5],
                    "radius": 0.1,
                    "motion": {"kind": "constant_velocity", "velocity": [-2.0, 0.0]},
                },
            ],
            simulation__duration=0.2,
        ),
        "obstacles[0] and obstacles[1] (at least one moving) bring their keep-out balls",
    ),
    (
        "moving obstacle that would pin agents against a wall",
        patched(
            obstacles__0__center=[0.5, 0.11],
            obstacles__0__motion={"kind": "sinusoid", "amplitude": [0.2, 0.0], "period": [1, 1]},
        ),
        "an agent's step 0.005 from the walls",
    ),
    (
        "obstacle leaves domain",
        patched(
            obstacles__0__motion={"kind": "sinusoid", "amplitude": [0.6, 0.0], "period": [1.0, 1.0]}
        ),
        "may not leave",
    ),
    (
        "fail event for unknown agent",
        patched(events=[{"time": 0.005, "kind": "fail", "agent": 7}]),
        "does not exist",
    ),
    (
        "count given as true",
        patched(agents={"count": True}),
        "agents.count: Input should be a number, not true/false",
    ),
    (
        "duplicate key",
        "agents:\n  count: 2\nagents:\n  count: 3\n",
        "duplicate key 'agents' at line 3 (already given at line 1)",
    ),
    (
        "count disagrees with the positions",
        patched(agents__count=3),
        "set agents.positions=null (e.g. --set agents.positions=null)",
    ),
    (
        "agent fails twice",
        patched(
            events=[
                {"time": 0.002, "kind": "fail", "agent": 1},
                {"time": 0.005, "kind": "fail", "agent": 1},
            ]
        ),
        "agent 1 already failed at t = 0.002",
    ),
    (
        "join inside an obstacle",
        patched(events=[{"time": 0.005, "kind": "join", "position": [0.5, 0.5]}]),
        "scenario.yaml: the agent joining at t = 0.005",
    ),
    (
        "3-D join position in 2-D",
        patched(events=[{"time": 0.005, "kind": "join", "position": [0.2, 0.2, 0.2]}]),
        "join position [0.2, 0.2, 0.2] has 3 coordinates, need 2",
    ),
    (
        "velocities for first-order agents",
        patched(agents__velocities=[[0.0, 0.0], [0.0, 0.0]]),
        "first-order agents have no velocity",
    ),
    (
        "box density outside the domain",
        patched(
            target={
                "resolution": 16,
                "density": {"kind": "boxes", "boxes": [{"lower": [2, 2], "upper": [3, 3]}]},
            }
        ),
        "target.density.boxes[0] [2.0, 2.0]..[3.0, 3.0] lies entirely outside the domain",
    ),
    (
        "3-D Gaussian mean in 2-D",
        patched(
            target={
                "resolution": 16,
                "density": {
                    "kind": "gaussian_mixture",
                    "components": [{"mean": [0.5, 0.5, 0.5], "cov": [[1, 0], [0, 1]]}],
                },
            }
        ),
        "target.density.components[0].mean [0.5, 0.5, 0.5] has 3 coordinates, need 2",
    ),
    (
        "3-D waypoint in 2-D",
        patched(
            obstacles__0__motion={"kind": "waypoints", "speed": 0.5, "points": [[0.3, 0.3, 0.3]]}
        ),
        "points[0] [0.3, 0.3, 0.3] has 3 coordinates, need 2",
    ),
    (
        "domain of size 1e9",
        patched(domain={"lengths": [1e9, 1e9]}),
        "must lie between 0.001 and 1000",
    ),
    (
        "record_every above the steps",
        patched(simulation__record_every=100),
        "record_every = 100 is larger than the 10 steps",
    ),
    (
        "self-intersecting polygon",
        patched(
            obstacles=[
                {"shape": "polygon", "vertices": [[0.3, 0.3], [0.7, 0.7], [0.7, 0.3], [0.3, 0.7]]}
            ]
        ),
        "obstacles[0] (polygon): the polygon is self-intersecting: edge 0",
    ),
    (
        "non-positive ellipse axis",
        patched(obstacles=[{"shape": "ellipse", "center": [0.5, 0.5], "axes": [0.2, 0.0]}]),
        "axes of an ellipse must all be > 0",
    ),
    (
        "start inside a shape",
        patched(
            obstacles=[
                {"shape": "rectangle", "center": [0.5, 0.5], "size": [0.9, 0.1], "angle": 0.5}
            ],
            agents__positions=[[0.1, 0.1], [0.5, 0.52]],
        ),
        "agents.positions[1] [0.5, 0.52] starts inside the margin of obstacles[0] (rectangle)",
    ),
    (
        "ellipse in 3-D",
        patched(
            domain={"lengths": [1, 1, 1]},
            agents={"positions": [[0.1, 0.1, 0.1]]},
            obstacles=[{"shape": "ellipse", "center": [0.5, 0.5, 0.5], "axes": [0.2, 0.1]}],
        ),
        "an ellipse is 2-D but the domain is 3-D; use shape: ellipsoid",
    ),
    (
        "shape without its keys",
        patched(obstacles=[{"shape": "rectangle", "center": [0.5, 0.5]}]),
        "a rectangle needs center and size; size missing",
    ),
    (
        "key of another shape",
        patched(
            obstacles=[
                {
                    "shape": "polygon",
                    "vertices": [[0.3, 0.3], [0.7, 0.3], [0.5, 0.7]],
                    "radius": 0.1,
                }
            ]
        ),
        "'radius' does not apply to a polygon",
    ),
    ("missing map file", patched(map={"path": "nowhere.yaml"}), "the map file"),
    ("unknown basis kind", patched(basis={"kind": "spectral"}), "'cosine' or 'free-space'"),
    ("a cell for the cosine basis", patched(basis={"cell": 0.1}), "remove it or set kind"),
    (
        "more eigenfunctions than free cells",
        patched(basis={"kind": "free-space", "modes": 400, "cell": 0.05}),
        "a free-space basis of 400 modes needs more than 400 free cells",
    ),
    (
        "a free-space grid too fine",
        patched(basis={"kind": "free-space", "modes": 10, "cell": 0.0005}),
        "above the cap",
    ),
    (
        "a map file and a floor plan",
        patched(map={"path": "office.yaml", "floor_plan": {"seed": 1}}),
        "exactly one of path (a file) or floor_plan",
    ),
    (
        "floor-plan doors wider than rooms",
        patched(map={"floor_plan": {"seed": 1, "door": [1.0, 3.5]}}, obstacles=[]),
        "map.floor_plan: floor plan: a door of 3.5 does not fit a room of 3",
    ),
    (
        "floor-plan doors the margin closes",
        patched(map={"floor_plan": {"seed": 1, "door": [0.05, 0.1]}}, obstacles=[]),
        "closes them",
    ),
    (
        # found by a trial: a sphere in 2-D was run as a circle
        "a sphere in 2-D",
        patched(obstacles=[{"shape": "sphere", "center": [0.5, 0.5], "radius": 0.1}]),
        "obstacles[0] (sphere): a sphere is 3-D but the domain is 2-D; use shape: circle",
    ),
    (
        # found by a trial: a circle in 3-D was run as a sphere
        "a circle in 3-D",
        patched(
            domain={"lengths": [1, 1, 1]},
            agents={"positions": [[0.1, 0.1, 0.1]]},
            obstacles=[{"shape": "circle", "center": [0.5, 0.5, 0.5], "radius": 0.1}],
        ),
        "obstacles[0] (circle): a circle is 2-D but the domain is 3-D; use shape: sphere",
    ),
    (
        # found by a trial: the force bound of first-order agents was ignored
        "force bound for first-order agents",
        patched(agents__f_max=50.0),
        "agents.f_max applies to second-order agents only",
    ),
    (
        "damping for first-order agents",
        patched(agents__damping=1.0),
        "agents.damping applies to second-order agents only",
    ),
    (
        # found by a trial: the string "yes" was read as true
        "a switch given as a string",
        patched(target={"resolution": 16, "mask_obstacles": "yes"}),
        "target.mask_obstacles: Input should be true or false (without quotes)",
    ),
    (
        "a switch given as a number",
        patched(avoidance={"inter_agent": 1}),
        "avoidance.inter_agent: Input should be true or false",
    ),
]


def write(tmp_path: Path, spec: Any) -> Path:
    p = tmp_path / "scenario.yaml"
    p.write_text(spec if isinstance(spec, str) else yaml.safe_dump(spec))
    return p


@pytest.mark.parametrize(("case", "spec", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_error_table(tmp_path: Path, case: str, spec: Any, fragment: str) -> None:
    path = write(tmp_path, spec)
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, (case, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert fragment in result.output, (case, result.output)
    assert "Traceback" not in result.output
    assert result.output.startswith("error: ")
    # the message names the file (a file without a name is named after it), never "custom"
    assert "custom" not in result.output
    if case != "random start impossible":  # build.py: random_free_positions has no label
        assert "scenario.yaml" in result.output


DOCS = Path(__file__).resolve().parents[2] / "docs" / "errors.md"
TABLE_HEAD = "| case | the test looks for | full message |\n|---|---|---|\n"


def docs_table(tmp_path: Path) -> str:
    """The table of docs/errors.md: every case of CASES with the message the CLI prints."""
    rows = []
    for case, spec, fragment in CASES:
        output = CliRunner().invoke(app, ["validate", str(write(tmp_path, spec))]).output
        message = output.strip().replace(str(tmp_path) + os.sep, "").replace("\n", "<br>")
        rows.append(f"| {case} | `{fragment}` | {message} |\n")
    return TABLE_HEAD + "".join(rows)


def test_docs_table_is_the_test_table(tmp_path: Path) -> None:
    """docs/errors.md lists exactly these cases and messages; ERGOCOVER_WRITE_DOCS=1 rewrites it."""
    table = docs_table(tmp_path)
    text = DOCS.read_text()
    start = text.index(TABLE_HEAD)
    end = text.index("\n\n", start) + 1
    if os.environ.get("ERGOCOVER_WRITE_DOCS"):
        DOCS.write_text(text[:start] + table + text[end:])
        return
    assert text[start:end] == table, (
        "docs/errors.md is out of date: "
        "ERGOCOVER_WRITE_DOCS=1 pytest tests/cli/test_errors.py -k docs"
    )


def test_file_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    r = runner.invoke(app, ["validate", str(tmp_path / "missing.yaml")])
    assert r.exit_code == 2 and "no such file" in r.output
    empty = tmp_path / "empty.yaml"
    empty.write_text("   \n")
    r = runner.invoke(app, ["validate", str(empty)])
    assert r.exit_code == 2 and "is empty" in r.output
    bad_img = tmp_path / "map.png"
    bad_img.write_bytes(b"not a png")
    spec = patched(target={"resolution": 16, "density": {"kind": "image", "path": "map.png"}})
    r = runner.invoke(app, ["validate", str(write(tmp_path, spec))])
    assert r.exit_code == 2 and "cannot be read" in r.output
    assert "scenario.yaml: target.density: density image" in r.output
    np.save(tmp_path / "neg.npy", -np.ones((16, 16)))
    spec = patched(target={"resolution": 16, "density": {"kind": "image", "path": "neg.npy"}})
    r = runner.invoke(app, ["validate", str(write(tmp_path, spec))])
    assert r.exit_code == 2 and "values must be >= 0" in r.output
    assert "scenario.yaml: target.density: grid density" in r.output


def test_output_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = runner.invoke(
        app,
        ["run", "paper-fig3", "--out", str(blocker / "sub"), "--set", "simulation.duration=0.01"],
    )
    assert r.exit_code == 2 and "cannot write there" in r.output
    out = tmp_path / "res"
    r = runner.invoke(
        app,
        [
            "run",
            "paper-fig3",
            "--out",
            str(out),
            "-q",
            "--no-plots",
            "--set",
            "simulation.duration=0.01",
        ],
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        app, ["run", "paper-fig3", "--out", str(out), "-q", "--set", "simulation.duration=0.01"]
    )
    assert r.exit_code == 2 and "--force" in r.output


CLI = [sys.executable, "-m", "ergocover"]


@pytest.mark.parametrize(
    ("text", "args", "message"),
    [
        (
            "agents:\n  count: 2\nbasis: {modes: 8}\nagents:\n  count: 3\n",
            [],
            "error: scenario.yaml: duplicate key 'agents' at line 4 (already given at line 1); "
            "YAML would silently keep only the last one, so merge the two or remove one\n",
        ),
        (
            "agents: {count: true}\n",
            [],
            "error: scenario.yaml: invalid scenario\n"
            "  - agents.count: Input should be a number, not true/false (got True)\n",
        ),
        (
            None,
            ["--set", "agents.count=16"],
            "error: paper-fig3: invalid scenario\n  - agents: agents.count is 16 but 4 positions "
            "are given; set agents.positions=null (e.g. --set agents.positions=null) to draw 16 "
            "random starts, or drop agents.count\n",
        ),
        (
            "agents: {count: 2}\nsimulation: {duration: 0.01, record_every: 50}\n",
            ["--no-plots"],
            "error: scenario.yaml: invalid scenario\n  - simulation.record_every = 50 is larger "
            "than the 10 steps of the run, so only the start and the end would be recorded; use "
            "record_every <= 10\n",
        ),
    ],
    ids=["duplicate key", "count true", "count vs positions", "record_every"],
)
def test_real_cli_refuses(tmp_path: Path, text: str | None, args: list[str], message: str) -> None:
    """The installed command, in a subprocess: exit code 2, exactly one message, no traceback."""
    target = "paper-fig3"
    if text is not None:
        (tmp_path / "scenario.yaml").write_text(text)
        target = "scenario.yaml"
    command = "run" if "--no-plots" in args else "validate"
    r = subprocess.run(
        [*CLI, command, target, *args], cwd=tmp_path, capture_output=True, text=True, check=False
    )
    assert (r.returncode, r.stderr, r.stdout) == (2, message, "")
    assert not (tmp_path / "out").exists()


def test_bad_override() -> None:
    r = CliRunner().invoke(app, ["validate", "paper-fig3", "--set", "nonsense"])
    assert r.exit_code == 2 and "expected key=value" in r.output


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-5, 5)
    | st.floats(allow_nan=True)
    | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=10,
)
keys = st.sampled_from(
    [
        "domain",
        "basis",
        "target",
        "agents",
        "obstacles",
        "avoidance",
        "simulation",
        "events",
        "name",
        "bogus",
    ]
)


@settings(
    max_examples=150 if os.environ.get("ERGOCOVER_SLOW") else 60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(st.dictionaries(keys, json_values, max_size=6), st.booleans())
def test_random_dicts_never_crash(data: dict[str, Any], with_agents: bool) -> None:
    if with_agents:
        data = {**BASE, **data}
    try:
        s = scenario_from_dict(data)
        build_problem(s)
    except ErgocoverError as err:
        assert str(err)
